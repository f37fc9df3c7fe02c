"""Shared pytest setup: headless MuJoCo rendering and fixtures used by several test files."""

import importlib
import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(name: str):
    """``examples/<name>.py`` imported as a module (with its ``_common`` helpers)."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        yield importlib.import_module(name)
    finally:
        sys.path.remove(str(EXAMPLES))


@pytest.fixture(scope="module")
def trajectory_script():
    """``examples/trajectory.py`` as a module."""
    yield from _example("trajectory")


@pytest.fixture(scope="module")
def options_study_script():
    """``examples/options_study.py`` as a module."""
    yield from _example("options_study")


@pytest.fixture(scope="module")
def runs_module():
    """``examples/_runs.py`` (the studies' job queue) as a module."""
    yield from _example("_runs")


@pytest.fixture(autouse=True)
def _one_script_run_per_test():
    """A figure script's ``--quick`` marks the outputs of the rest of its process
    (``examples/_common.py``, ``_QuickRun``: one script run per process); tests run many in one,
    so each test starts as a fresh process would, unmarked."""
    yield
    common = sys.modules.get("_common")
    if common is not None:
        common._QuickRun.active = False
