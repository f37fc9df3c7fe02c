"""Open-loop rollouts of the batched snake with prescribed tonic inputs (paper Sec. IV-A/B).

Used for calibration (``tests/test_snake_calibration.py``) and the steering / speed figures.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from optionrl_envs.snake.simulator import SnakeSim

TonicSchedule = np.ndarray | Callable[[int], np.ndarray]


def rollout_tonic(
    sim: SnakeSim, tonic: TonicSchedule, kf: np.ndarray | float, n_steps: int
) -> dict[str, np.ndarray]:
    """Run ``n_steps`` control steps with raw tonic inputs (B, 2n), or a function of the step
    index returning them, at frequency ratio ``kf``. Returns time series (T, B, ...) of
    ``head_position``, ``heading`` and ``psi`` after every step, and the ``diverged`` count."""
    kf = np.broadcast_to(np.asarray(kf, dtype=np.float64), (sim.batch_size,))
    schedule = tonic if callable(tonic) else (lambda _: tonic)
    positions, headings, psis, diverged = [], [], [], 0
    for t in range(n_steps):
        sim.begin_step(
            None, kf, tonic=np.broadcast_to(schedule(t), (sim.batch_size, 2 * sim.config.n_links))
        )
        sim.step_physics()
        diverged += int(sim.end_step().sum())
        obs = sim.sensors()
        positions.append(obs["head_position"])
        headings.append(obs["heading"][:, 0])
        psis.append(obs["psi"])
    return {
        "head_position": np.asarray(positions),
        "heading": np.unwrap(np.asarray(headings), axis=0),
        "psi": np.asarray(psis),
        "diverged": np.asarray(diverged),
    }


def mean_velocity(head_position: np.ndarray, dt: float, skip: int = 0) -> np.ndarray:
    """Average planar head velocity (B, 2) from step ``skip`` to the end of a (T, B, 2) series."""
    span = (head_position.shape[0] - 1 - skip) * dt
    return (head_position[-1] - head_position[skip]) / span


def forward_and_sideways(
    head_position: np.ndarray, heading: np.ndarray, dt: float, skip: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Mean head velocity from step ``skip`` on (:func:`mean_velocity`) resolved along and across
    the mean unwrapped heading of the same steps, (B,) each; forward > 0 is head-first travel.
    The mean heading, not the instantaneous one: at low ground friction the head swings by up to
    +-2 rad within a CPG period."""
    v = mean_velocity(head_position, dt, skip)
    h = heading[skip:].mean(axis=0)
    return v[:, 0] * np.cos(h) + v[:, 1] * np.sin(h), v[:, 1] * np.cos(h) - v[:, 0] * np.sin(h)


def heading_change(heading: np.ndarray, window: int, skip: int = 0) -> np.ndarray:
    """Signed turn (rad, > 0 counter-clockwise) of an unwrapped (T, B) heading series: the mean
    over the last ``window`` steps minus the mean over ``window`` steps from ``skip`` (averaging
    over whole CPG periods removes the undulation of the head)."""
    return heading[-window:].mean(axis=0) - heading[skip : skip + window].mean(axis=0)
