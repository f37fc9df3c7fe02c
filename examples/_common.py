"""Shared helpers of the figure scripts in ``examples/``: CLI, figure and metrics IO, and the
locomotion measurements on sampled trajectories (paper Sec. IV)."""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

import optionrl_envs
from optionrl_envs.snake.config import PRESETS

DPI = 150
REPO = Path(__file__).resolve().parents[1]
#: What every ``--quick`` output says of itself: the metrics JSON (``quick_run``), the figures
#: (stamped) and the console. A quick run checks that the script works end to end; its settings
#: (seconds of simulation, a few thousand frames) are too small for any number to be read as the
#: full run's, and some come out with the opposite sign.
QUICK_NOTE = (
    "--quick: a smoke test of the script, not a measurement; its numbers may differ from the "
    "full run's in size and sign"
)


class _QuickRun:
    """Whether the script this process runs was started with ``--quick`` (set by
    :class:`FigureScriptParser` each time it parses: one script run per process, as
    ``python examples/<script>.py``; the tests reset it between tests, tests/conftest.py)."""

    active = False


class FigureScriptParser(argparse.ArgumentParser):
    """The figure scripts' parser: parsing ``--quick`` marks the run's outputs as a smoke test
    (:data:`QUICK_NOTE`, in :func:`write_metrics`, :func:`save_figure` and on stderr)."""

    def parse_args(self, *args: Any, **kwargs: Any) -> argparse.Namespace:
        parsed = super().parse_args(*args, **kwargs)
        _QuickRun.active = bool(getattr(parsed, "quick", False))
        if _QuickRun.active:
            print(QUICK_NOTE, file=sys.stderr)
        return parsed


def make_parser(name: str, description: str, quick: bool = True) -> argparse.ArgumentParser:
    """Parser with the options the figure scripts share: ``--out`` and (if ``quick``, for the
    scripts that compute something) ``--quick``."""
    parser = FigureScriptParser(prog=f"{name}.py", description=description)
    parser.add_argument("--out", type=Path, default=Path("outputs") / name, help="output directory")
    if quick:
        parser.add_argument(
            "--quick", action="store_true", help=f"tiny run for tests ({QUICK_NOTE})"
        )
    return parser


def add_snake_argument(parser: argparse.ArgumentParser) -> None:
    """``--snake NAME``: the snake preset (:data:`~optionrl_envs.snake.config.PRESETS`), by
    default ``paper_kf``, the configs' default snake."""
    parser.add_argument(
        "--snake",
        default="paper_kf",
        choices=sorted(PRESETS),
        help="snake preset: paper_kf (the configs' default) or lagged (the first calibration)",
    )


def save_figure(fig: plt.Figure, path: Path) -> None:
    """Write ``fig`` as a PNG at :data:`DPI` with a tight layout and close it; a ``--quick``
    run's figure is stamped with :data:`QUICK_NOTE`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    if _QuickRun.active:
        fig.text(
            0.5,
            0.5,
            "--quick: not a measurement",
            ha="center",
            va="center",
            fontsize=28,
            color="red",
            alpha=0.35,
            rotation=20,
        )
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    """Write a script's output ``metrics`` with :func:`write_json`; a ``--quick`` run's carry
    ``quick_run`` = :data:`QUICK_NOTE` first. (Data the scripts read back, a study's records or
    caches, go through :func:`write_json` itself: they are not outputs.)"""
    if _QuickRun.active:
        metrics = {"quick_run": QUICK_NOTE, **metrics}
    write_json(path, metrics)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (non-finite floats become null), atomically: a reader
    (or a process killed mid-write) sees the old file or the new one, never a truncated one."""

    def clean(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value

    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(json.dumps(clean(data), indent=2) + "\n")
    os.replace(partial, path)


def source_revision(paths: tuple[str, ...] = ("envs/snake", "envs/cpg")) -> dict[str, Any]:
    """Git HEAD commit of the repository, whether ``paths`` have uncommitted changes (the
    figures depend on the working tree the script imported) and where ``envs`` was imported
    from (a snapshot outside the repository makes the working-tree status moot); None values
    if git is missing."""

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", *args], cwd=REPO, capture_output=True, text=True, check=True
            )
        except (OSError, subprocess.CalledProcessError):
            return None
        return done.stdout.strip()

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--", *paths)
    return {
        "commit": commit,
        "paths": list(paths),
        "uncommitted_changes": None if status is None else bool(status),
        "envs_imported_from": str(Path(optionrl_envs.__file__).resolve().parent),
    }


def print_summary(metrics: dict[str, Any], keys: tuple[str, ...]) -> None:
    """Print ``key: value`` for the headline metrics of a run."""
    for key in keys:
        print(f"{key}: {metrics[key]}")


def whole_period_velocity(
    t: np.ndarray, x: np.ndarray, start: float, window: float, period: np.ndarray | float
) -> np.ndarray:
    """Average velocity of the positions ``x`` (T, B) over whole CPG periods.

    For sample b with period P_b the window is [start, start + N_b P_b] with
    N_b = floor(window / P_b), so the undulation averages out exactly:
    v_b = (x_b(start + N_b P_b) - x_b(start)) / (N_b P_b), positions linearly interpolated.
    """
    period = np.broadcast_to(np.asarray(period, dtype=np.float64), (x.shape[1],))
    if np.any(period <= 0) or np.any(period > window):
        raise ValueError(
            f"every period must lie in (0, window={window}] s, got {period.min()}..{period.max()};"
            " use a longer --window."
        )
    if start < t[0] or start + window > t[-1] + 1e-9:
        raise ValueError(
            f"window [{start}, {start + window}] s is outside the trajectory [{t[0]}, {t[-1]}] s."
        )
    span = np.floor(window / period + 1e-9) * period
    out = np.empty(x.shape[1])
    for b in range(x.shape[1]):
        x0, x1 = np.interp([start, start + span[b]], t, x[:, b])
        out[b] = (x1 - x0) / span[b]
    return out
