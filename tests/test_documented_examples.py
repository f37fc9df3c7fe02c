"""Every ``python examples/<script>.py ...`` command in README.md, docs/*.md and
envs/snake/README.md parses with that script's own argparse.

The commands are read from the shell blocks and from the inline code of prose and tables
(doc_commands.py), up to a ``&&``, ``;``, ``|`` or a trailing comment; an optional part written
as in a usage line (``[--quick] [--seeds 0 1 2]``) is read as given. Each script is loaded as a
module (example_loader.py) and its ``main`` run on the documented argv until its parser has
parsed it: ``argparse.ArgumentParser.parse_args`` is wrapped to stop there, so the work (hours,
for some) is not done. A renamed option, a dropped subcommand or a value of the wrong type in a
documented command fails here with argparse's own message instead of on a reader's machine; what
only the work can check (that a path exists) is not checked.
"""

import argparse
import inspect
import re
import shlex
import sys

import pytest
from doc_commands import ROOT, shell_lines
from example_loader import EXAMPLES, load_example

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "envs/snake/README.md"]
COMMAND = re.compile(r"(?:^|\s|/)python\s+examples/(\S+\.py)")
#: shell tokens that end a command: the next command of the line, or a pipe
COMMAND_END = {"&&", "||", ";", "|", "&"}
#: an optional part of a usage line, ``[--seeds 0 1 2]``
OPTIONAL = re.compile(r"\[(--[^\[\]]*)\]")


def _argv(args: str) -> list[str]:
    """The arguments of a command as the shell splits them, up to the end of the command (a
    ``&&``, ``;`` or ``|`` outside quotes) or a comment."""
    lexer = shlex.shlex(OPTIONAL.sub(r"\1", args), posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    argv = []
    for token in lexer:
        if token in COMMAND_END:
            break
        argv.append(token)
    return argv


def documented_examples() -> list[tuple[str, str, list[str]]]:
    """(doc, script under examples/, argv) for every documented example command."""
    found = []
    for doc in DOCS:
        for line in shell_lines(doc, inline=True):
            for match in COMMAND.finditer(line):
                argv = _argv(line[match.end() :])
                found.append((doc.relative_to(ROOT).as_posix(), match.group(1), argv))
    return found


EXAMPLE_COMMANDS = documented_examples()


class _Parsed(Exception):
    """The documented argv parsed: raised to stop ``main`` before its work."""

    def __init__(self, namespace: argparse.Namespace):
        super().__init__()
        self.namespace = namespace


def test_the_docs_hold_example_commands():
    assert len(EXAMPLE_COMMANDS) >= 50  # (56 when this test was written)
    documented = {script for _, script, _ in EXAMPLE_COMMANDS}
    assert {"steering.py", "training_curves.py", "recipes/own_env.py"} <= documented
    assert all((EXAMPLES / script).is_file() for script in documented), documented


@pytest.mark.parametrize(
    "doc, script, argv",
    EXAMPLE_COMMANDS,
    ids=[f"{d}:{s}:{i}" for i, (d, s, _) in enumerate(EXAMPLE_COMMANDS)],
)
def test_documented_example_command_parses(monkeypatch, capsys, doc, script, argv):
    module = load_example(script)
    parse_args = argparse.ArgumentParser.parse_args

    def parse_and_stop(self, args=None, namespace=None):
        raise _Parsed(parse_args(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_and_stop)
    monkeypatch.setattr(sys, "argv", [f"examples/{script}", *argv])
    main_argv = (argv,) if inspect.signature(module.main).parameters else ()  # or sys.argv
    with pytest.raises((_Parsed, SystemExit)) as stopped:
        module.main(*main_argv)
    if stopped.type is SystemExit and stopped.value.code not in (0, None):  # --help exits 0
        error = capsys.readouterr().err.strip().splitlines()[-1]
        pytest.fail(f"{doc}: python examples/{script} {shlex.join(argv)}: {error}")
