"""Checkpoints: atomic writes, RNG state capture, and clear errors for bad files.

A checkpoint is one ``torch.save`` file holding a dict with at least ``format_version`` and the
sections written by the trainer (model, optimiser, stage schedule, counters, RNG and env task
state).
Writes go to ``<path>.tmp`` first and are renamed over ``path`` (atomic on POSIX), so a run killed
mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt or does not fit the current configuration."""


def rng_state() -> dict[str, Any]:
    """RNG states of python ``random``, numpy's global generator and torch (CPU)."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002 - global state used by libraries
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` (plus ``format_version``) to ``path`` atomically; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format_version": FORMAT_VERSION, **state}, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | os.PathLike, required: tuple[str, ...] = ()) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint`; check version and ``required`` keys.

    Raises :class:`CheckpointError` naming the file and what to do when the file is missing,
    unreadable (truncated or not a checkpoint), from another format version or lacks a section.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist; pass the path of a .pt file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises several types for corrupt files
        raise CheckpointError(
            f"checkpoint {path} is corrupt or not a torch checkpoint ({type(err).__name__}: "
            f"{err}); use an earlier checkpoint or start a fresh run"
        ) from err
    if not isinstance(state, dict) or "format_version" not in state:
        raise CheckpointError(
            f"checkpoint {path} is not an optionrl checkpoint (no format_version); "
            "pass a file written by optionrl-train"
        )
    if state["format_version"] != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {state['format_version']}, this optionrl "
            f"reads version {FORMAT_VERSION}; use the optionrl version that wrote it"
        )
    missing = [k for k in required if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks sections {missing}; it is incomplete")
    return state
