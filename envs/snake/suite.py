"""dm_control face of the soft snake: a ``control.Task`` on the shared batched core with B = 1.

Physics and task are kept apart (dm_control ``suite/swimmer.py`` style): :class:`SnakePhysics`
is the compiled MJCF model; :class:`OpenLoopLocomotion` drives it through the CPG with a
batched :class:`~optionrl_envs.snake.task_protocol.SnakeTask` (default
:class:`ForwardLocomotion`): ``after_step`` calls the task's ``step`` once and ``get_reward`` /
``get_observation`` / ``get_termination`` only convert its
:class:`~optionrl_envs.snake.task_protocol.TaskStep` (B = 1), so dm_control's own call order
does not matter. A terminated step (e.g. a diverged snake) is LAST
with discount 0, a truncated one LAST with discount 1.

Action: one array ``[a_1, ..., a_n, K_f]`` with a in ``[-action_bound, action_bound]`` (default
:data:`~optionrl_envs.snake.actuation.ACTION_BOUND` = 3; values outside are clipped; decoded by
paper eq. (decoder)) and K_f in ``[kf_min, kf_max]`` (values outside are an error).
"""

from __future__ import annotations

import collections

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from optionrl_envs.cpg import MatsuokaParams
from optionrl_envs.snake.actuation import ACTION_BOUND, check_action_bound, snake_cpg_params
from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.model import build_mjcf
from optionrl_envs.snake.simulator import SnakeSim
from optionrl_envs.snake.task_protocol import ForwardLocomotion, SnakeTask, TaskStep


class SnakePhysics(mujoco.Physics):
    """Soft snake physics. Instability warnings are logged instead of raised so that the task's
    shared divergence check (:meth:`SnakeSim.end_step`) handles them."""

    @classmethod
    def from_config(cls, config: SnakeConfig) -> SnakePhysics:
        root = build_mjcf(config)
        return cls.from_xml_string(root.to_xml_string(), root.get_assets())

    def step(self, nstep: int = 1) -> None:
        with self.suppress_physics_errors():
            super().step(nstep)


class OpenLoopLocomotion(base.Task):
    """CPG-driven snake task with B = 1 on the shared core (:class:`SnakeSim`); the CPG action a
    is declared and clipped to ``[-action_bound, action_bound]``."""

    def __init__(
        self,
        config: SnakeConfig,
        task: SnakeTask | None = None,
        cpg_params: MatsuokaParams | None = None,
        randomize_cpg: bool = False,
        random: np.random.RandomState | int | None = None,
        action_bound: float = ACTION_BOUND,
    ) -> None:
        super().__init__(random=random)
        self.action_bound = check_action_bound(action_bound)
        self.config = config
        self.task = task if task is not None else ForwardLocomotion()
        self.cpg_params = snake_cpg_params(config, cpg_params)
        self.randomize_cpg = randomize_cpg
        self.sim: SnakeSim | None = None
        self.last_step: TaskStep | None = None  # the task's result (None after a reset)

    def _rng(self) -> np.random.Generator | None:
        return np.random.default_rng(self.random.randint(2**31)) if self.randomize_cpg else None

    def initialize_episode(self, physics: SnakePhysics) -> None:
        if self.sim is None or self.sim.datas[0] is not physics.data.ptr:
            self.sim = SnakeSim(
                self.config,
                models=[physics.model.ptr],
                datas=[physics.data.ptr],
                cpg_params=self.cpg_params,
            )
        rng = self._rng()
        self.sim.reset(None, rng)
        self.task.reset(self.sim, np.arange(1), rng)
        self.last_step = None
        # Not delegated: base.Task.initialize_episode only calls after_step (for reward colours,
        # not drawn here), and after_step here accounts for a control step, which must not run
        # at an episode start.

    def observation_spec(self, physics: SnakePhysics) -> collections.OrderedDict:
        return collections.OrderedDict(
            (key, specs.Array(shape=shape, dtype=np.float64, name=key))
            for key, shape in self.task.observation_shapes(self.config).items()
        )

    def action_spec(self, physics: SnakePhysics) -> specs.BoundedArray:
        n, bound = self.config.n_links, self.action_bound
        return specs.BoundedArray(
            shape=(n + 1,),
            dtype=np.float64,
            minimum=[-bound] * n + [self.config.kf_min],
            maximum=[bound] * n + [self.config.kf_max],
            name="action_and_kf",
        )

    def before_step(self, action: np.ndarray, physics: SnakePhysics) -> None:
        action = np.asarray(action, dtype=np.float64)
        n = self.config.n_links
        if action.shape != (n + 1,):
            raise ValueError(
                f"action must have shape ({n + 1},) = [a_1..a_{n}, K_f], got {action.shape}."
            )
        a = np.clip(action[None, :n], -self.action_bound, self.action_bound)
        self.sim.begin_step(a, action[n:])

    def after_step(self, physics: SnakePhysics) -> None:
        """Finish the control step (divergence check) and let the task account for it."""
        self.sim.end_step()
        self.last_step = self.task.step(self.sim)

    def get_observation(self, physics: SnakePhysics) -> collections.OrderedDict:
        """The last step's observation, or the task's after a reset."""
        step = self.last_step
        obs = self.task.observe(self.sim) if step is None else step.observation
        return collections.OrderedDict((k, v[0]) for k, v in obs.items())

    def get_reward(self, physics: SnakePhysics) -> float:
        return float(self.last_step.reward[0])

    def get_termination(self, physics: SnakePhysics) -> float | None:
        """Discount of a last step: 0 when terminated, 1 when truncated, else None."""
        if self.last_step.terminated[0]:
            return 0.0
        return 1.0 if self.last_step.truncated[0] else None


def load(
    config: SnakeConfig | None = None,
    task: SnakeTask | None = None,
    time_limit: float = float("inf"),
    cpg_params: MatsuokaParams | None = None,
    randomize_cpg: bool = False,
    random: np.random.RandomState | int | None = None,
    action_bound: float = ACTION_BOUND,
) -> control.Environment:
    """dm_control environment of the soft snake (control step ``config.control_timestep``)."""
    config = config or SnakeConfig()
    loco = OpenLoopLocomotion(config, task, cpg_params, randomize_cpg, random, action_bound)
    physics = SnakePhysics.from_config(config)
    return control.Environment(
        physics, loco, time_limit=time_limit, control_timestep=config.control_timestep
    )
