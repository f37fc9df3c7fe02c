"""Load a script of ``examples/`` as a module, the way the example tests need it."""

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load_example(script: str) -> ModuleType:
    """``examples/<script>`` as a module named after it. The script's folder joins ``sys.path``,
    as ``python examples/<script>`` puts it there (the scripts import their neighbours:
    ``_common`` and ``_runs``, the recipes' ``_loop``), and the module joins ``sys.modules``
    (dataclasses and pickling look their module up there)."""
    path = EXAMPLES / script
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    name = f"{path.stem}_example"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
