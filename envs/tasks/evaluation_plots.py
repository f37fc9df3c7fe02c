"""Figures of the goal-tracking evaluation scenarios (paper Sec. VI), drawn from their results.

The evaluators in :mod:`optionrl_envs.tasks.evaluation` compute metrics and traces without
matplotlib and call these functions as their last step:

- :func:`plot_moving_target`: head and moving target in the plane, head-target distance over
  time (:class:`~optionrl_envs.tasks.evaluation.MovingTarget`);
- :func:`plot_heldout_physics`: success rate and COM speed per physics variant
  (:class:`~optionrl_envs.tasks.evaluation.HeldoutPhysics`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from optionrl_envs.tasks.evaluation import Trace


def _save(fig: Figure, path: Path) -> None:
    """Lay ``fig`` out tightly and write it to ``path`` at 150 dpi."""
    fig.tight_layout()
    fig.savefig(path, dpi=150)


def plot_moving_target(trace: Trace, path: Path) -> None:
    """Every snake's head path with its target's (dashed, same colour) above, and the
    head-target distance over time below."""
    error = np.linalg.norm(trace.head - trace.goal, axis=-1)
    fig = Figure(figsize=(6, 7))
    ax_xy, ax_err = fig.subplots(2, 1, height_ratios=[2, 1])
    for b in range(error.shape[1]):
        (line,) = ax_xy.plot(*trace.head[:, b].T, lw=1, label=f"head {b}")
        ax_xy.plot(*trace.goal[:, b].T, "--", color=line.get_color(), lw=1)
        ax_err.plot(trace.time, error[:, b], color=line.get_color(), lw=1)
    ax_xy.set(xlabel="x (m)", ylabel="y (m)", title="moving target (dashed) and head")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_err.set(xlabel="t (s)", ylabel="head-target distance (m)")
    _save(fig, path)


def plot_heldout_physics(metrics: Mapping[str, float], variants: Sequence[str], path: Path) -> None:
    """Bars of ``<variant>/all/success_rate`` and ``<variant>/all/speed_mps`` for every
    variant, top to bottom in the given order."""
    names = list(variants)
    fig = Figure(figsize=(8, 0.4 * len(names) + 1.2))
    ax_rate, ax_speed = fig.subplots(1, 2, sharey=True)
    ax_rate.barh(names, [metrics[f"{n}/all/success_rate"] for n in names])
    ax_speed.barh(names, [metrics[f"{n}/all/speed_mps"] for n in names])
    ax_rate.set(xlabel="success rate", xlim=(0, 1))
    ax_speed.set(xlabel="mean COM speed (m/s)")
    ax_rate.invert_yaxis()
    _save(fig, path)
