"""Docstring examples and the API list.

Every name in ``optionrl.__all__`` has an ``Examples:`` block with ``>>>`` lines in its own
docstring; every docstring example of the modules defining the public API (``optionrl.modules``,
``optionrl.objectives``, ``optionrl.transforms``, ``optionrl.keys``) passes under ``doctest``;
and ``docs/api.md`` lists exactly ``optionrl.__all__``.
"""

import doctest
import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

import optionrl
import optionrl.modules
import optionrl.objectives

API_DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"
OPTIONFLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _own_docstring(obj) -> str:
    # obj.__doc__, not inspect.getdoc: a class without a docstring must not pass on its base's.
    return obj.__doc__ or ""


def _defining_module(obj) -> str:
    return obj.__name__ if inspect.ismodule(obj) else obj.__module__


def _modules_with_public_names() -> set[str]:
    return {_defining_module(getattr(optionrl, name)) for name in optionrl.__all__}


def _modules_to_doctest() -> list[str]:
    names = set(_modules_with_public_names())
    for package in (optionrl.modules, optionrl.objectives):
        prefix = package.__name__ + "."
        names |= {info.name for info in pkgutil.iter_modules(package.__path__, prefix)}
    names |= {"optionrl.transforms", "optionrl.keys"}
    names |= {"optionrl.train.evaluation", "optionrl.train.coefficients"}
    return sorted(names)


@pytest.mark.parametrize("name", optionrl.__all__)
def test_every_public_name_has_an_examples_block(name):
    doc = _own_docstring(getattr(optionrl, name))
    assert "Examples:" in doc, f"optionrl.{name} has no 'Examples:' section in its docstring"
    examples = doc.split("Examples:", 1)[1]
    assert ">>>" in examples, f"the 'Examples:' section of optionrl.{name} has no '>>>' lines"


@pytest.mark.parametrize("module_name", _modules_to_doctest())
def test_docstring_examples_run(module_name):
    module = importlib.import_module(module_name)
    result = doctest.testmod(module, optionflags=OPTIONFLAGS, report=True)
    assert result.failed == 0, f"{result.failed} docstring example(s) of {module_name} failed"
    if module_name in _modules_with_public_names():
        assert result.attempted > 0, f"{module_name} defines public names but no examples ran"


def test_every_public_example_is_found_by_doctest():
    """Each public name's own docstring yields a doctest (so the run above covers it)."""
    finder = doctest.DocTestFinder(recurse=False)
    for name in optionrl.__all__:
        obj = getattr(optionrl, name)
        tests = finder.find(obj, name, globs={})
        assert any(t.examples for t in tests), f"doctest finds no example in optionrl.{name}"


def _api_doc_names() -> list[str]:
    return re.findall(r"^- `([A-Za-z_][A-Za-z0-9_]*)` — \S", API_DOC.read_text(), flags=re.M)


def test_api_doc_lists_exactly_the_public_names():
    listed = _api_doc_names()
    assert len(listed) == len(set(listed)), f"docs/api.md lists a name twice: {sorted(listed)}"
    missing = sorted(set(optionrl.__all__) - set(listed))
    extra = sorted(set(listed) - set(optionrl.__all__))
    assert not missing, f"in optionrl.__all__ but not in docs/api.md: {missing}"
    assert not extra, f"in docs/api.md but not in optionrl.__all__: {extra}"
    for name in optionrl.__all__:
        assert hasattr(optionrl, name), f"optionrl.__all__ names {name!r}, which is not defined"


def test_the_generated_reference_covers_every_public_name():
    reference = API_DOC.parent / "reference" / "index.md"
    documented = re.findall(
        r"^::: optionrl\.([A-Za-z_][A-Za-z0-9_]*)$", reference.read_text(), re.M
    )
    assert sorted(documented) == sorted(optionrl.__all__)
