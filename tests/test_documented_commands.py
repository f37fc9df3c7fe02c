"""Every ``optionrl-train`` / ``optionrl-eval`` command in README.md and docs/*.md composes.

The commands in the docs' shell blocks are read as written (line continuations joined, trailing
comments and ``&& ...`` dropped) and their overrides composed with the app's own config: a
renamed key, a removed preset or a wrong type in a documented command fails here instead of on
a reader's machine. Launcher settings (``hydra/launcher=...``, ``hydra.*``) need their plugins
and belong to Hydra, not to optionrl's config, so they are left out; a sweep (``-m``) is
composed at the first value of each swept key; ``$NAME`` is replaced by the block's own
``NAME="..."``. A command with a placeholder (``$VAR``, ``<x>``, ``...``) in an override other
than the checkpoint's path cannot be composed: it is reported as skipped, with the command.
"""

import re
import shlex

import pytest
from doc_commands import ROOT, shell_lines

from optionrl.apps.train import compose_config

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
COMMAND = re.compile(r"(?:^|\s|/)(optionrl-(train|eval))(\s|$)")
PLACEHOLDER = re.compile(r"\$|<[a-z]|\.\.\.")
#: config groups: ``experiment=mujoco_ppo`` selects a file, it sets no key
GROUPS = {path.name for path in (ROOT / "conf").iterdir() if path.is_dir()}


def documented_commands() -> list[tuple[str, str, str]]:
    """(doc name, app, the command's argument string) for every documented app command."""
    found = []
    for doc in DOCS:
        for line in shell_lines(doc):
            match = COMMAND.search(line)
            if match is None:
                continue
            args = line[match.end(1) :].split("&&")[0]
            args = re.split(r"\s#", args)[0]
            found.append((doc.name, match.group(2), args.strip()))
    return found


def overrides_of(args: str) -> list[str] | None:
    """The composable overrides of a command line (None if one holds a placeholder). A
    checkpoint's path is not read by the composition, so a placeholder there stands for a file."""
    tokens = shlex.split(args)
    sweep = "-m" in tokens or "--multirun" in tokens
    overrides = []
    for token in tokens:
        if token.startswith("-") or token == "job" or "=" not in token:
            continue  # flags (-m, --cfg job)
        key, value = token.split("=", 1)
        if key.lstrip("+").startswith(("hydra.", "hydra/")):
            continue
        if sweep and "," in value and not value.startswith(("[", "{", "'", '"')):
            value = value.split(",")[0]
        if PLACEHOLDER.search(token):
            if key != "checkpoint":
                return None
            value = "placeholder.pt"
        overrides.append(f"{key}={value}")
    return overrides


COMMANDS = documented_commands()


def test_the_docs_hold_commands():
    assert len(COMMANDS) >= 30  # (40 when this test was written)


@pytest.mark.parametrize(
    "doc, app, args", COMMANDS, ids=[f"{d}:{a}:{i}" for i, (d, a, _) in enumerate(COMMANDS)]
)
def test_documented_command_composes(doc, app, args):
    overrides = overrides_of(args)
    if overrides is None:
        pytest.skip(f"placeholder in {doc}: {args}")
    cfg = compose_config(overrides, config_name=app)
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+")
        if key not in GROUPS and "@" not in key and "/" not in key and not key.startswith("~"):
            assert _selected(cfg, key), f"{doc}: {override} did not reach the config"


def _selected(cfg, key: str) -> bool:
    from omegaconf import OmegaConf

    missing = object()
    return OmegaConf.select(cfg, key, default=missing) is not missing
