"""Gymnasium face of the snake goal task: one snake (B = 1), flat observation and action.

``gymnasium.make("optionrl/SoftSnakeGoal-v0")`` (registered by ``import optionrl_envs.tasks``)
builds it with the paper's curriculum and Table II domain randomisation, and a 1000-step time
limit.

- Observation ``Box((4 + 2n,))`` float32: ``[rho_g, d rho_g/dt, theta_g, d theta_g/dt,
  kappa_1..kappa_n, u^e_1..u^e_n of the previous action]`` (paper Sec. IV-C; see
  :mod:`optionrl_envs.tasks.snake_goal`).
- Action ``Box((n + 1,))``: ``[a_1..a_n, K_f]`` with a in ``[-action_bound, action_bound]``
  (default :data:`~optionrl_envs.snake.actuation.ACTION_BOUND` = 3, as on the TorchRL and
  dm_control faces) and K_f in ``[kf_min, kf_max]`` (values outside are clipped).
- ``step`` converts the task's :class:`~optionrl_envs.snake.task_protocol.TaskStep`: ``terminated``
  only when the simulation diverged (the snake was reset, reward 0); goal tasks end and restart
  inside the episode. ``info`` carries the goal, head position, curriculum level, the step's
  events (``goal_reached``, ``goal_starved``, ``goal_missed``, ``goal_timed_out``, ``diverged``)
  and the task metrics.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from optionrl_envs.snake.actuation import ACTION_BOUND, check_action_bound
from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.simulator import SnakeSim
from optionrl_envs.snake.task_protocol import DIVERGED
from optionrl_envs.tasks.curriculum import Curriculum
from optionrl_envs.tasks.domain_randomization import DomainRandomizationConfig
from optionrl_envs.tasks.goal_tracking import GoalTrackingConfig
from optionrl_envs.tasks.snake_goal import (
    EVENT_KEYS,
    POLICY_KEYS,
    SnakeGoalTask,
    curriculum_from_config,
    load_curriculum,
)


class SoftSnakeGoalEnv(gym.Env):
    """A single soft snake tracking goals (paper Sec. V) as a Gymnasium env.

    Args:
        curriculum: a :class:`Curriculum`, a mapping ``{levels, window}`` or the name of a table
            in ``conf/curriculum`` (default ``"paper"``).
        task: :class:`GoalTrackingConfig` or its fields as a mapping.
        domain_randomization: :class:`DomainRandomizationConfig` or mapping (default Table II).
        snake: :class:`SnakeConfig` or its fields as a mapping.
        action_bound: bound of the CPG action a.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        curriculum: Curriculum | Mapping[str, Any] | str = "paper",
        task: GoalTrackingConfig | Mapping[str, Any] | None = None,
        domain_randomization: DomainRandomizationConfig | Mapping[str, Any] | None = None,
        snake: SnakeConfig | Mapping[str, Any] | None = None,
        action_bound: float = ACTION_BOUND,
    ) -> None:
        action_bound = check_action_bound(action_bound)
        config = snake if isinstance(snake, SnakeConfig) else SnakeConfig(**dict(snake or {}))
        if isinstance(curriculum, str):
            curriculum = load_curriculum(curriculum)
        if not isinstance(task, GoalTrackingConfig):
            task = GoalTrackingConfig(**dict(task or {}))
        if not isinstance(domain_randomization, DomainRandomizationConfig):
            domain_randomization = (
                DomainRandomizationConfig()
                if domain_randomization is None
                else DomainRandomizationConfig.from_config(domain_randomization)
            )
        self.config = config
        self.sim = SnakeSim(config, batch_size=1)
        self.task = SnakeGoalTask(
            curriculum_from_config(curriculum),
            batch_size=1,
            snake_config=config,
            config=task,
            domain_randomization=domain_randomization,
        )
        n = config.n_links
        self.action_space = gym.spaces.Box(
            low=np.array([-action_bound] * n + [config.kf_min], dtype=np.float32),
            high=np.array([action_bound] * n + [config.kf_max], dtype=np.float32),
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4 + 2 * n,), np.float32)

    def _convert(
        self, obs: Mapping[str, np.ndarray], events: Mapping[str, np.ndarray]
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The flat policy observation and the info dict of the (only) snake."""
        flat = np.concatenate([obs[key][0] for key in POLICY_KEYS]).astype(np.float32)
        info = {key: obs[key][0].copy() for key in ("goal", "head_position")}
        info["curriculum_level"] = int(obs["curriculum_level"][0, 0])
        info |= {key: bool(flags[0]) for key, flags in events.items()}
        return flat, info | {"metrics": self.task.metrics()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.task.seed(seed)
        self.sim.reset()
        self.task.reset(self.sim, np.arange(1), None)
        no_events = dict.fromkeys((*EVENT_KEYS, DIVERGED), np.zeros(1, dtype=bool))
        return self._convert(self.task.observe(self.sim), no_events)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape} = [a_1..a_n, K_f], "
                f"got {action.shape}"
            )
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self.sim.step(action[None, :-1], action[None, -1])
        result = self.task.step(self.sim)
        obs, info = self._convert(result.observation, result.events)
        reward = float(result.reward[0])
        return obs, reward, bool(result.terminated[0]), bool(result.truncated[0]), info
