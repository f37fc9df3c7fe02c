"""The protocol every snake task implements (:class:`SnakeTask`, :class:`TaskStep`, the divergence
contract) and the default task, :class:`ForwardLocomotion`; the goal-tracking tasks of the paper
are the package :mod:`optionrl_envs.tasks`.

Batched task hooks shared by the dm_control, TorchRL and Gymnasium faces.

A task turns the simulator state into observations, rewards and terminations for all B snakes
at once, and keeps its own per-snake state (e.g. goals). Every face calls the same two hooks
(:meth:`SnakeTask.reset` at an episode start, :meth:`SnakeTask.step` after each control step) and
only converts what they give, so a goal-tracking task with curricula and per-snake randomisation
plugs in without new env code.

Divergence contract (one place for every face and task: :func:`restart_diverged` and
:meth:`TaskStep.assemble`): a snake whose simulation diverged in the step (already reset by
:meth:`SnakeSim.end_step`) starts a new task episode, gets reward 0, is terminated, reports its
fresh state and the ``"diverged"`` event.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.simulator import SnakeSim

#: Event every :class:`TaskStep` carries: the snake's simulation diverged in this step.
DIVERGED = "diverged"


@dataclass(frozen=True)
class TaskStep:
    """A task's result for one control step of all B snakes (numpy, batched).

    Attributes:
        reward: (B,) float64 reward of the step (0 for a diverged snake).
        terminated: (B,) bool: the episode ended inside the task (always for a diverged snake).
        truncated: (B,) bool: the task cut the episode short (time limits live outside).
        observation: key -> (B, *shape) observation after the step (a diverged snake's fresh
            state).
        events: name -> (B,) bool flags of what happened in the step: :data:`DIVERGED` and the
            task's own events.
    """

    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    observation: Mapping[str, np.ndarray]
    events: Mapping[str, np.ndarray]

    @classmethod
    def assemble(
        cls,
        reward: np.ndarray,
        observation: Mapping[str, np.ndarray],
        diverged: np.ndarray,
        events: Mapping[str, np.ndarray] | None = None,
        done: np.ndarray | None = None,
    ) -> TaskStep:
        """The step's result with the divergence contract applied: reward 0 and terminated
        where ``diverged``, ``done`` (default none) the task's own terminations, no truncation,
        ``events`` extended by :data:`DIVERGED`."""
        diverged = np.asarray(diverged, dtype=bool)
        terminated = diverged if done is None else np.asarray(done, dtype=bool) | diverged
        return cls(
            reward=np.where(diverged, 0.0, reward),
            terminated=terminated,
            truncated=np.zeros_like(diverged),
            observation=observation,
            events={**(events or {}), DIVERGED: diverged},
        )


class SnakeTask(Protocol):
    """Batched task interface used by :class:`~optionrl_envs.snake.suite.OpenLoopLocomotion`,
    :class:`~optionrl_envs.snake.torchrl_env.SnakeEnv` and the Gymnasium goal face."""

    def observation_shapes(self, config: SnakeConfig) -> dict[str, tuple[int, ...]]:
        """Per-snake shape of every observation key returned by :meth:`observe`."""

    def reset(self, sim: SnakeSim, rows: np.ndarray, rng: np.random.Generator | None) -> None:
        """Start new episodes for snakes ``rows`` (integer indices; the sim is already reset)."""

    def observe(self, sim: SnakeSim) -> dict[str, np.ndarray]:
        """Current observations of all snakes, each (B, *shape); reads only (e.g. after
        :meth:`reset`)."""

    def step(self, sim: SnakeSim) -> TaskStep:
        """Account for the control step the simulator just made (``sim.diverged`` marks the
        snakes it reset): restart diverged snakes, advance the task once, observe."""


def restart_diverged(task: SnakeTask, sim: SnakeSim) -> np.ndarray:
    """Start new task episodes for the snakes that diverged in this step and return the (B,)
    mask. The simulator reset them without CPG noise (:meth:`SnakeSim.end_step`), so the task's
    reset gets no generator either."""
    diverged = sim.diverged.copy()
    if diverged.any():
        task.reset(sim, np.flatnonzero(diverged), None)
    return diverged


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
        """Remember the heading of snakes ``rows`` as their forward direction."""
        if self.start_heading.shape != (sim.batch_size,):
            self.start_heading = np.zeros(sim.batch_size)
        self.start_heading[rows] = sim.sensors()["heading"][rows, 0]

    def observe(self, sim: SnakeSim) -> dict[str, np.ndarray]:
        return dict(sim.sensors())

    def step(self, sim: SnakeSim) -> TaskStep:
        """Reward ``r_t`` of every snake (see the class docstring), sensors as observation."""
        diverged = restart_diverged(self, sim)
        direction = np.stack((np.cos(self.start_heading), np.sin(self.start_heading)), axis=1)
        reward = (sim.sensors()["head_velocity"] * direction).sum(axis=1)
        return TaskStep.assemble(reward, self.observe(sim), diverged)
