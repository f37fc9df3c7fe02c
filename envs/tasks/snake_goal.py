"""The soft snake's goal-tracking task (paper Sec. II, IV-C, V, VI) on the batched snake core.

:class:`SnakeGoalTask` implements the :class:`~optionrl_envs.snake.task_protocol.SnakeTask`
hooks with :class:`~optionrl_envs.tasks.goal_tracking.GoalTracking`, so the TorchRL face
(:class:`SnakeGoalEnv`, :func:`make_snake_goal_env`), the dm_control face
(``optionrl_envs.snake.load(task=...)``) and the Gymnasium face
(:mod:`optionrl_envs.tasks.snake_gym`) share one implementation.

Step contract. After every control step each face calls :meth:`SnakeGoalTask.step` once and
only converts the :class:`~optionrl_envs.snake.task_protocol.TaskStep` it returns; ``step``
restarts the snakes that diverged, advances every other goal task exactly once and then
observes, so no face can get the order wrong. ``observe`` only reads: after ``reset`` (episode
start) and in the step of a diverged snake it reports the fresh goal with zero derivatives.

Velocity. ``v`` in ``v_g`` and ``theta_g`` is the planar velocity of the snake's centre of mass,
averaged over the control interval: ``v_t = (c_t - c_{t-1}) / dt`` with ``c`` the MuJoCo subtree
COM of the head body (the whole snake). MuJoCo computes it at the start of the last physics
substep, so ``c`` lags the final state by one substep (2 ms of a 50 ms control step) at both ends
of the difference. The head velocity swings sideways with
every undulation; the COM average is the "velocity of the robot" the paper means and keeps the
starving and missing-goal rules from firing on the lateral wiggle.

Observations (per snake):

- ``goal_state`` (4,) = ``[rho_g, d rho_g / dt, theta_g, d theta_g / dt]`` (paper Sec. IV-C);
- ``curvature`` (n,) = ``kappa_i = delta_i / l_i`` (paper Sec. II);
- ``prev_action`` (n,): the previous action in decoded form ``u^e = sigmoid(a)`` (paper eq.
  (decoder)), i.e. the extensor tonic inputs the CPG last received (a bijection of a, bounded in
  [0, 1]); 0.5 (a = 0) after a reset;
- for plotting and evaluation: ``goal`` (2,), ``head_position`` (2,), ``com_velocity`` (2,),
  ``curriculum_level`` (1,) and the step's task events ``goal_reached``, ``goal_starved``,
  ``goal_missed``, ``goal_timed_out`` (1,) as 0/1.

Episodes. ``done`` is always False: a goal *task* ends (reach, starve, miss, time-out) and the next
goal is drawn from the current pose while the body keeps moving; the physical episode ends only at
the time limit (a ``StepCounter``) or when the simulation diverges. The paper's "episodes" are the
goal tasks: count them with the ``task_count`` metric (:meth:`SnakeGoalTask.metrics`). A task cut
short by an episode reset is abandoned (neither success nor failure). A diverged snake (reset by
the simulator) gets a new goal and is counted in ``task_diverged``; divergences do not enter the
curriculum window (they measure the simulator, not the learner).

Domain randomisation (paper Table II): every reset draws new physical parameters for the reset
snakes (:mod:`optionrl_envs.tasks.domain_randomization`). All randomness (goals, parameters)
comes from the task's own seeded generator; the ``rng`` the faces pass (CPG-state noise) is not
used here.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.envs import CatTensors, Compose, StepCounter, TransformedEnv

from optionrl_envs.checks import check_int
from optionrl_envs.snake import sensors
from optionrl_envs.snake.action_filter import tonic_filter_from_config
from optionrl_envs.snake.actuation import ACTION_BOUND
from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.goal_view import GoalView
from optionrl_envs.snake.model import build_model
from optionrl_envs.snake.simulator import SnakeSim
from optionrl_envs.snake.task_protocol import TaskStep, restart_diverged
from optionrl_envs.snake.torchrl_env import SnakeEnv
from optionrl_envs.tasks.action_transforms import AppendedAction, ConstantAction
from optionrl_envs.tasks.curriculum import Curriculum
from optionrl_envs.tasks.domain_randomization import (
    PARAMETERS,
    DomainRandomizationConfig,
    DomainRandomizer,
)
from optionrl_envs.tasks.goal_tracking import TASK_OUTCOMES, GoalTracking, GoalTrackingConfig

#: Observation keys concatenated into the learner's ``"observation"`` (paper Sec. IV-C).
POLICY_KEYS = ("goal_state", "curvature", "prev_action")
EVENT_KEYS = tuple(f"goal_{name}" for name in TASK_OUTCOMES)
NEUTRAL_TONIC = 0.5  # u^e = sigmoid(0)


class SnakeGoalTask:
    """Goal tracking with a curriculum, failures and domain randomisation for B snakes.

    Args:
        curriculum: the level table (paper Sec. V-A).
        batch_size: number of snakes B (must match the simulator).
        snake_config: the nominal snake (control step, DR nominal values).
        config: reward weights and failure rules (paper Sec. V-B, VI).
        domain_randomization: Table II ranges and switch (default: off).
        seed: seed of the task's generator (goals and DR draws).
    """

    def __init__(
        self,
        curriculum: Curriculum,
        batch_size: int,
        snake_config: SnakeConfig,
        config: GoalTrackingConfig | None = None,
        domain_randomization: DomainRandomizationConfig | None = None,
        seed: int | None = None,
    ) -> None:
        self.snake_config = snake_config
        self.tracking = GoalTracking(
            curriculum,
            config or GoalTrackingConfig(),
            batch_size=batch_size,
            control_dt=snake_config.control_timestep,
            seed=seed,
        )
        self.randomizer = DomainRandomizer(
            snake_config,
            domain_randomization or DomainRandomizationConfig(enabled=False),
            build_model(snake_config),
        )
        b = batch_size
        self.dr_values = {name: np.zeros(b) for name in (*PARAMETERS, "gravity_direction")}
        self.diverged_count = 0
        self._prev_com = np.zeros((b, 2))
        shapes = self.observation_shapes(snake_config)
        self._obs = {key: np.zeros((b, *shape)) for key, shape in shapes.items()}
        self._obs["prev_action"][:] = NEUTRAL_TONIC

    @property
    def batch_size(self) -> int:
        return self.tracking.batch_size

    @property
    def dr_config(self) -> DomainRandomizationConfig:
        """The domain randomisation in force (a held one inside ``randomizer.hold``)."""
        return self.randomizer.config

    def seed(self, seed: int | None) -> None:
        """Reseed the task's generator (goals and DR draws)."""
        self.tracking.rng = np.random.default_rng(seed)

    # ------------------------------------------------------------- SnakeTask hooks
    def observation_shapes(self, config: SnakeConfig) -> dict[str, tuple[int, ...]]:
        n = config.n_links
        shapes = {
            "goal_state": (4,),
            "curvature": (n,),
            "prev_action": (n,),
            "goal": (2,),
            "head_position": (2,),
            "com_velocity": (2,),
            "curriculum_level": (1,),
        }
        return shapes | dict.fromkeys(EVENT_KEYS, (1,))

    def reset(self, sim: SnakeSim, rows: np.ndarray, rng: np.random.Generator | None) -> None:
        """New episode for snakes ``rows``: DR draw, fresh goal; a diverged snake is counted."""
        if sim.batch_size != self.batch_size:
            raise ValueError(
                f"SnakeGoalTask was built for {self.batch_size} snakes but the simulator has "
                f"{sim.batch_size}; pass batch_size={sim.batch_size}"
            )
        rows = np.asarray(rows, dtype=np.int64)
        self.diverged_count += int(sim.diverged[rows].sum())
        for i in rows:
            values = self.randomizer.sample(self.tracking.rng)
            self.randomizer.apply(sim.models[i], sim.datas[i], values)
            for name, value in values.items():
                self.dr_values[name][i] = value
        head, heading = sensors.head_position(sim.qpos), sensors.heading(sim.qpos)
        self.tracking.new_goals(rows, head, heading)
        self._prev_com[rows] = sensors.com_position(sim.datas)[rows]
        m = self.tracking.measure(head, np.zeros_like(head), heading)
        obs = self._obs
        obs["goal_state"][rows] = 0.0
        obs["goal_state"][rows, 0] = m["distance"][rows]
        obs["goal_state"][rows, 2] = m["theta_g"][rows]
        obs["prev_action"][rows] = NEUTRAL_TONIC
        obs["com_velocity"][rows] = 0.0
        for key in EVENT_KEYS:
            obs[key][rows] = 0.0
        self._fill_common(head)

    def step(self, sim: SnakeSim) -> TaskStep:
        """Account for the control step ``sim`` just made, in order: restart the snakes that
        diverged (:meth:`reset`: new DR draw and goal, counted in ``task_diverged``, reward 0),
        advance every other snake's goal task once, then observe. The reward is

            R = c_v |v_g| + c_g cos(theta_g) sum_{k=0}^{i} I(l_g < r_k) / r_k   (paper Sec. V-B)

        with ``v_g`` the COM velocity on the goal direction and ``l_g = rho_g``. Events: the
        task outcomes :data:`EVENT_KEYS` and ``diverged``; the task never terminates an episode
        (goal tasks end inside it, see the module docstring), only a divergence does.
        """
        diverged = restart_diverged(self, sim)
        out = self._advance(sim, active=~diverged)
        events = {key: out[name] for name, key in zip(TASK_OUTCOMES, EVENT_KEYS, strict=True)}
        return TaskStep.assemble(out["reward"], self.observe(sim), diverged, events)

    def _advance(self, sim: SnakeSim, active: np.ndarray) -> dict[str, np.ndarray]:
        """One :meth:`GoalTracking.step` of the ``active`` snakes from the COM velocity over the
        control interval; record its observation parts. Returns the tracking step's output."""
        head, heading = sensors.head_position(sim.qpos), sensors.heading(sim.qpos)
        com = sensors.com_position(sim.datas)
        velocity = (com - self._prev_com) / self.tracking.control_dt
        self._prev_com = com
        out = self.tracking.step(head, velocity, heading, active=active)
        obs, rows = self._obs, np.flatnonzero(active)
        state = np.stack([out[k] for k in ("rho_g", "rho_g_dot", "theta_g", "theta_g_dot")], 1)
        obs["goal_state"][rows] = state[rows]
        obs["com_velocity"][rows] = velocity[rows]
        obs["prev_action"][rows] = sim.drive.tonic[rows, 0::2]
        for name, key in zip(TASK_OUTCOMES, EVENT_KEYS, strict=True):
            obs[key][:, 0] = out[name]
        self._fill_common(head)
        return out

    def observe(self, sim: SnakeSim) -> dict[str, np.ndarray]:
        """Copies of the observations (see the module docstring) of the last reset or step,
        with the curvatures read from ``sim``; changes nothing."""
        obs = {key: value.copy() for key, value in self._obs.items()}
        obs["curvature"] = sensors.curvatures(sim.qpos, sim.layout)
        return obs

    def _fill_common(self, head: np.ndarray) -> None:
        self._obs["goal"][:] = self.tracking.goal
        self._obs["head_position"][:] = head
        self._obs["curriculum_level"][:] = self.tracking.level

    # ------------------------------------------------------- metrics and checkpoints
    def metrics(self) -> dict[str, float]:
        """``task_*`` counts and curriculum state, plus the mean DR draw of the snakes."""
        out = self.tracking.metrics() | {"task_diverged": float(self.diverged_count)}
        if self.dr_config.enabled:
            out |= {f"dr_{name}": float(np.mean(v)) for name, v in self.dr_values.items()}
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"tracking": self.tracking.state_dict(), "diverged": self.diverged_count}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        missing = {"tracking", "diverged"} - set(state)
        if missing:
            raise ValueError(f"SnakeGoalTask state is missing keys {sorted(missing)}")
        self.tracking.load_state_dict(state["tracking"])
        self.diverged_count = int(state["diverged"])

    def load_warm_start_state(self, state: Mapping[str, Any]) -> None:
        """From another run's :meth:`state_dict`: its curriculum level (``GoalTracking``)."""
        self.tracking.load_warm_start_state(state["tracking"])


class SnakeGoalEnv(SnakeEnv):
    """:class:`~optionrl_envs.snake.torchrl_env.SnakeEnv` with a :class:`SnakeGoalTask` and the
    trainer's task hooks (``task_state`` / ``load_task_state`` / ``metrics``, see
    ``optionrl.train.task_hooks``); ``set_seed`` also reseeds the task."""

    def __init__(self, task: SnakeGoalTask, **kwargs: Any) -> None:
        super().__init__(config=task.snake_config, batch_size=task.batch_size, task=task, **kwargs)
        self._view: GoalView | None = None  # made on the first render_frame()

    def task_state(self) -> dict[str, Any]:
        return self.task.state_dict()

    def load_task_state(self, state: dict[str, Any]) -> None:
        self.task.load_state_dict(state)

    def load_warm_start_state(self, state: dict[str, Any]) -> None:
        self.task.load_warm_start_state(state)

    def metrics(self) -> dict[str, float]:
        return self.task.metrics()

    def render_frame(self) -> np.ndarray:
        """Top-down RGB frame of the first snake with its goal marked (the ``render_frame``
        hook of ``optionrl.train.video``; needs an offscreen GL backend, ``MUJOCO_GL=egl``)."""
        if self._view is None:
            self._view = GoalView()
        head = sensors.head_position(self.sim.qpos)[0]
        sim = self.sim
        return self._view.frame(sim.models[0], sim.datas[0], head, self.task.tracking.goal[0])

    def _set_seed(self, seed: int | None) -> None:
        super()._set_seed(seed)
        self.task.seed(seed)


def _as(cls: type, value: Any, builder: Any = None) -> Any:
    """``value`` if already a ``cls``, else built from a mapping (None = defaults)."""
    if isinstance(value, cls):
        return value
    if builder is not None:
        return builder(value)
    return cls(**dict(value or {}))


def curriculum_from_config(cfg: Curriculum | Mapping[str, Any]) -> Curriculum:
    """A :class:`Curriculum` from ``{levels: [...], window: n, check_ordering: bool}``."""
    if isinstance(cfg, Curriculum):
        return cfg
    if cfg is None or "levels" not in cfg:
        raise ValueError(
            f"curriculum config needs a 'levels' list (see conf/curriculum/paper.yaml), got {cfg!r}"
        )
    cfg = dict(cfg)
    levels = cfg.pop("levels")
    return Curriculum.from_config(levels, **cfg)


def load_curriculum(name: str) -> Curriculum:
    """A curriculum table shipped in ``conf/curriculum/<name>.yaml`` (e.g. ``"paper"``)."""
    path = resources.files("optionrl.conf") / "curriculum" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no curriculum table {name!r}: {path} does not exist")
    return curriculum_from_config(OmegaConf.to_container(OmegaConf.create(path.read_text())))


def make_snake_goal_env(
    num_envs: int,
    curriculum: Curriculum | Mapping[str, Any],
    task: GoalTrackingConfig | Mapping[str, Any] | None = None,
    domain_randomization: DomainRandomizationConfig | Mapping[str, Any] | None = None,
    snake: SnakeConfig | Mapping[str, Any] | None = None,
    max_steps: int = 1000,
    seed: int | None = None,
    action_bound: float = ACTION_BOUND,
    fixed_kf: float | None = None,
    kf_action: bool = False,
    tonic_filter: Mapping[str, Any] | None = None,
    randomize_cpg: bool = False,
    physics_threads: int = 1,
    device: torch.device | str = "cpu",
) -> TransformedEnv:
    """Batched TorchRL goal-tracking env of ``num_envs`` snakes.

    ``SnakeGoalEnv`` (a in ``[-action_bound, action_bound]``, clipped; 3 gives tonic inputs
    sigmoid(3) = 0.95 at most) + optional rhythm filter of a (``tonic_filter``: None = off,
    ``{mode: hold, hold_fraction: h}`` or ``{mode: lowpass, cutoff_hz: f_c}``, see
    :mod:`optionrl_envs.snake.action_filter`) + optional :class:`ConstantAction` (``fixed_kf``:
    the ``kf`` action disappears and K_f is held at that value, e.g. flat PPO with K_f = 1.0) or
    :class:`AppendedAction` (``kf_action``: K_f becomes the last component of ``action``, in
    [-action_bound, action_bound] mapped onto [kf_min, kf_max], e.g. flat PPO choosing K_f) +
    ``CatTensors`` of :data:`POLICY_KEYS` into ``"observation"`` (keys kept) +
    ``StepCounter(max_steps)`` (the physical episode's time limit). ``physics_threads`` threads
    step the snakes' physics in parallel (``SnakeSim``; results do not depend on it).
    """
    num_envs = check_int("num_envs", num_envs, 1, "give the number of snakes stepped as one batch")
    check_int("max_steps", max_steps, 1, "give the control steps of a physical episode")
    snake_config = _as(SnakeConfig, snake)
    if fixed_kf is not None and not snake_config.kf_min <= fixed_kf <= snake_config.kf_max:
        raise ValueError(
            f"fixed_kf={fixed_kf} is outside the env's range "
            f"[{snake_config.kf_min}, {snake_config.kf_max}]; give a K_f in that range, or null "
            "to keep K_f as an action"
        )
    if fixed_kf is not None and kf_action:
        raise ValueError(
            f"fixed_kf={fixed_kf} and kf_action=true both set K_f; hold it fixed (fixed_kf) or "
            "let the policy's action set it (kf_action), not both"
        )
    goal_task = SnakeGoalTask(
        curriculum_from_config(curriculum),
        batch_size=num_envs,
        snake_config=snake_config,
        config=_as(GoalTrackingConfig, task),
        domain_randomization=_as(
            DomainRandomizationConfig, domain_randomization, DomainRandomizationConfig.from_config
        ),
        seed=seed,
    )
    base = SnakeGoalEnv(
        goal_task,
        randomize_cpg=randomize_cpg,
        n_threads=physics_threads,
        action_bound=action_bound,
        device=device,
    )
    rhythm = tonic_filter_from_config(
        tonic_filter,
        snake_config.control_timestep,
        action_bound,
        base.sim.drive.params,
        snake_config.cpg_dt,
    )
    # the filter comes first: inverse transforms run last to first, so it sees fixed_kf's K_f
    transforms = [rhythm] if rhythm is not None else []
    transforms += [ConstantAction("kf", fixed_kf)] if fixed_kf is not None else []
    transforms += [AppendedAction("kf", bound=action_bound)] if kf_action else []
    transforms += [
        CatTensors(list(POLICY_KEYS), out_key="observation", del_keys=False, sort=False),
        StepCounter(max_steps),
    ]
    env = TransformedEnv(base, Compose(*transforms))
    if seed is not None:
        env.set_seed(seed)
    return env
