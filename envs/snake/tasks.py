"""Batched task hooks shared by the dm_control and TorchRL faces.

A task turns the simulator state into observations, rewards and terminations for all B snakes
at once, and keeps its own per-snake state (e.g. goals). Both faces call the same hooks, so a
goal-tracking task with curricula and per-snake randomisation plugs in without new env code.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.simulator import SnakeSim


class SnakeTask(Protocol):
    """Batched task interface used by :class:`~optionrl_envs.snake.suite.OpenLoopLocomotion` and
    :class:`~optionrl_envs.snake.torchrl_env.SnakeEnv`."""

    def observation_shapes(self, config: SnakeConfig) -> dict[str, tuple[int, ...]]:
        """Per-snake shape of every observation key returned by :meth:`observe`."""

    def reset(self, sim: SnakeSim, rows: np.ndarray, rng: np.random.Generator | None) -> None:
        """Start new episodes for snakes ``rows`` (integer indices; the sim is already reset)."""

    def observe(self, sim: SnakeSim) -> dict[str, np.ndarray]:
        """Observations of all snakes, each (B, *shape)."""

    def reward(self, sim: SnakeSim) -> np.ndarray:
        """Reward of the last control step, (B,)."""

    def done(self, sim: SnakeSim) -> np.ndarray:
        """Task termination flags, (B,) bool."""


class ForwardLocomotion:
    """Open-loop locomotion: reward is the head velocity along the heading at episode start.

    r_t = v_head(t) . (cos theta_0, sin theta_0), never terminates (add a time limit outside).
    Observations are the simulator's sensors (:meth:`SnakeSim.sensors`).
    """

    def __init__(self) -> None:
        self.start_heading = np.zeros(0)

    def observation_shapes(self, config: SnakeConfig) -> dict[str, tuple[int, ...]]:
        return SnakeSim.sensor_shapes(config)

    def reset(self, sim: SnakeSim, rows: np.ndarray, rng: np.random.Generator | None) -> None:
        if self.start_heading.shape != (sim.batch_size,):
            self.start_heading = np.zeros(sim.batch_size)
        self.start_heading[rows] = sim.sensors()["heading"][rows, 0]

    def observe(self, sim: SnakeSim) -> dict[str, np.ndarray]:
        return dict(sim.sensors())

    def reward(self, sim: SnakeSim) -> np.ndarray:
        direction = np.stack((np.cos(self.start_heading), np.sin(self.start_heading)), axis=1)
        return (sim.sensors()["head_velocity"] * direction).sum(axis=1)

    def done(self, sim: SnakeSim) -> np.ndarray:
        return np.zeros(sim.batch_size, dtype=bool)
