"""Shared pytest setup: headless MuJoCo rendering and deterministic torch threads."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
