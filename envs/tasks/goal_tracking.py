"""Goal tracking with changing goals for a batch of planar robots (paper Sec. II and V).

Per robot and control step the task measures (paper Sec. II, Fig. coordinate):

- ``rho_g``: distance from the head ``h`` to the goal ``g``;
- ``v_g = v . (g - h) / rho_g``: the robot's planar velocity projected on the goal direction;
- ``theta_g``: signed angle from the velocity direction to the goal direction, in ``(-pi, pi]``
  (the head direction stands in for the velocity direction while the robot is nearly still);
- ``d rho_g / dt`` and ``d theta_g / dt`` by finite differences over the control interval
  (zero on the first step after a new goal).

The reward (paper Sec. V-B) is

    R(v_g, theta_g) = c_v |v_g| + c_g cos(theta_g) sum_{k=0}^{i} (1 / r_k) I(l_g < r_k),

with ``i`` the current curriculum level and ``l_g = rho_g``. The paper's text says the first term
"encourages movement toward the goal", which ``|v_g|`` does not: it pays as much for running away
(for up to ``miss_steps`` steps, after which a new goal arrives and the running pays again). By
default the velocity term is therefore signed, ``c_v v_g`` (``velocity_term="signed"``); the
printed equation is ``velocity_term="absolute"``. ``docs/snake_results.md`` shows what each
taught the snake.

A *task* is one goal. It ends when the head comes within ``r_i`` of the goal (success), when the
robot starves (its speed stays below ``starve_speed`` for ``starve_time`` seconds) or misses the
goal (``v_g < 0`` for more than ``miss_steps`` control steps) — both failures, as in the paper —
or after ``max_task_time`` seconds (a failure too). Every ended task is recorded in the shared
curriculum window and a new goal is sampled at the (possibly new) level from the robot's current
pose: the body keeps moving, only the goal changes. The paper's "episodes" are these tasks.

Evaluation hooks: :meth:`GoalTracking.hold_level` holds the curriculum at one level,
:meth:`GoalTracking.supply_goals` replaces the goal sampler (e.g. a moving target, paper Sec. VI)
and :meth:`GoalTracking.move_goals` moves goals without starting new tasks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from optionrl_envs.checks import check_int, check_number
from optionrl_envs.tasks.curriculum import Curriculum, CurriculumTracker, sample_goals

TASK_OUTCOMES = ("reached", "starved", "missed", "timed_out")
VELOCITY_TERMS = ("signed", "absolute")
#: Window of a held tracker (:meth:`GoalTracking.hold_level`): never filled, the level never moves.
_NEVER = 2**62

#: Supplies the goals of new tasks: ``source(index (k,), head_position (k, 2), heading (k,))``
#: returns the goals ``(k, 2)`` of robots ``index`` (see :meth:`GoalTracking.supply_goals`).
GoalSource = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class GoalTrackingConfig:
    """Reward weights and failure criteria (paper Sec. V-B and VI).

    Attributes:
        reward_velocity: ``c_v``.
        reward_goal: ``c_g``.
        velocity_term: ``"signed"`` pays ``c_v v_g`` (default: moving away from the goal costs),
            ``"absolute"`` pays ``c_v |v_g|`` (the paper's equation as printed).
        starve_speed: speed (m/s) below which the robot counts as not moving. The default,
            0.002 m/s, never fired in a probe of 4 DR snakes slithering with a = 0 for 15 s
            (their COM speed's 1st percentile was 0.005 m/s, the median 0.017 m/s).
        starve_time: seconds below ``starve_speed`` that end a task (paper: 60 ms).
        miss_steps: a task fails once ``v_g < 0`` for more than this many control steps (paper: 30).
        max_task_time: seconds after which an unfinished task fails.
        still_speed: below this speed (m/s) the head direction replaces the velocity direction
            in ``theta_g``.
    """

    reward_velocity: float = 1.0
    reward_goal: float = 1.0
    velocity_term: str = "signed"
    starve_speed: float = 0.002
    starve_time: float = 0.06
    miss_steps: int = 30
    max_task_time: float = 60.0
    still_speed: float = 1e-3

    def __post_init__(self) -> None:
        """Weights and speeds finite and >= 0 (a NaN or infinite weight makes every reward
        non-finite, so every update would be skipped), times finite and > 0 (they are counted in
        control steps: a large finite time stands for "never"), ``miss_steps`` an int >= 1."""
        for name in ("reward_velocity", "reward_goal"):
            check_number(name, getattr(self, name), "give a finite weight, 0 drops the term", 0.0)
        for name in ("starve_speed", "still_speed"):
            check_number(name, getattr(self, name), "give a speed in m/s", 0.0)
        for name in ("starve_time", "max_task_time"):
            check_number(
                name, getattr(self, name), "give a finite duration in s", 0.0, low_open=True
            )
        if self.velocity_term not in VELOCITY_TERMS:
            raise ValueError(
                f"velocity_term must be one of {VELOCITY_TERMS}, got {self.velocity_term!r}; "
                "use 'signed' (moving away costs) or 'absolute' (the paper's equation)"
            )
        check_int("miss_steps", self.miss_steps, 1, "give a number of control steps")


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Map angles to ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def goal_reward(
    v_g: np.ndarray,
    theta_g: np.ndarray,
    distance: np.ndarray,
    radii: np.ndarray,
    level: int,
    reward_velocity: float,
    reward_goal: float,
    velocity_term: str = "signed",
) -> np.ndarray:
    """Paper Sec. V-B: ``c_v |v_g| + c_g cos(theta_g) sum_{k<=i} I(l_g < r_k) / r_k``, with
    ``v_g`` in place of ``|v_g|`` when ``velocity_term == "signed"`` (see the module docstring)."""
    r = np.asarray(radii[: level + 1], dtype=float)
    inside = np.asarray(distance, dtype=float)[..., None] < r
    bonus = (inside / r).sum(axis=-1)
    speed_term = np.abs(v_g) if velocity_term == "absolute" else np.asarray(v_g, dtype=float)
    return reward_velocity * speed_term + reward_goal * np.cos(theta_g) * bonus


class GoalTracking:
    """Batched goal-tracking task: goals, task outcomes, reward and goal-relative observations.

    The body model is not known here: each step takes the head position, the robot's planar
    velocity and the head direction of every robot, so the same task drives the dm_control,
    TorchRL and Gymnasium faces of any planar robot.

    Args:
        curriculum: the level table.
        config: reward weights and failure criteria.
        batch_size: number of robots ``B``.
        control_dt: seconds per control step.
        seed: seed of the goal sampler.
    """

    def __init__(
        self,
        curriculum: Curriculum,
        config: GoalTrackingConfig,
        batch_size: int,
        control_dt: float,
        seed: int | None = None,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if control_dt <= 0:
            raise ValueError(f"control_dt must be > 0 s, got {control_dt}")
        self.config = config
        self.batch_size = batch_size
        self.control_dt = control_dt
        self.tracker = CurriculumTracker(curriculum)
        self.rng = np.random.default_rng(seed)
        self._goal_source: GoalSource | None = None
        self._starve_limit = int(np.ceil(config.starve_time / control_dt - 1e-9))
        self._timeout_limit = int(np.ceil(config.max_task_time / control_dt - 1e-9))
        self.goal = np.zeros((batch_size, 2))
        self._prev_distance = np.zeros(batch_size)
        self._prev_theta = np.zeros(batch_size)
        self._fresh = np.ones(batch_size, dtype=bool)
        self._slow_steps = np.zeros(batch_size, dtype=np.int64)
        self._away_steps = np.zeros(batch_size, dtype=np.int64)
        self._task_steps = np.zeros(batch_size, dtype=np.int64)
        self.counts = dict.fromkeys(TASK_OUTCOMES, 0)

    @property
    def level(self) -> int:
        """The current curriculum level (the held one inside :meth:`hold_level`)."""
        return self.tracker.level

    @contextmanager
    def hold_level(self, level: int) -> Iterator[None]:
        """Hold the curriculum at ``level`` inside the block: a tracker whose success window never
        fills stands in for the learner's, which is back, untouched, on exit (outcome counts
        still accumulate)."""
        curriculum = self.tracker.curriculum
        if not 0 <= level < len(curriculum):
            raise ValueError(f"level must be in [0, {len(curriculum) - 1}], got {level}")
        held = CurriculumTracker(dataclasses.replace(curriculum, window=_NEVER))
        held.level = level
        learner, self.tracker = self.tracker, held
        try:
            yield
        finally:
            self.tracker = learner

    @contextmanager
    def supply_goals(self, source: GoalSource) -> Iterator[None]:
        """Inside the block every new task (episode start, ended task) takes its goal from
        ``source`` instead of the curriculum sampler; the generator is then not used for goals."""
        previous, self._goal_source = self._goal_source, source
        try:
            yield
        finally:
            self._goal_source = previous

    def move_goals(self, goals: np.ndarray, index: np.ndarray | None = None) -> None:
        """Move the goals of robots ``index`` (default all) to ``goals`` without starting new
        tasks: counters and derivative memory stay, so ``d rho_g / dt`` includes the motion."""
        self.goal[slice(None) if index is None else np.asarray(index, dtype=np.int64)] = goals

    def new_goals(self, index: np.ndarray, head_position: np.ndarray, heading: np.ndarray) -> None:
        """Start a new task for robots ``index`` from their current pose: a goal from the
        curriculum sampler (paper Sec. V-A) or the supplied source, fresh counters."""
        index = np.asarray(index, dtype=np.int64)
        if index.size == 0:
            return
        if self._goal_source is None:
            goals = sample_goals(
                self.rng, head_position[index], heading[index], self.tracker.current
            )
        else:
            goals = self._goal_source(index, head_position[index], heading[index])
        self.goal[index] = goals
        self._fresh[index] = True
        self._slow_steps[index] = 0
        self._away_steps[index] = 0
        self._task_steps[index] = 0

    def measure(
        self, head_position: np.ndarray, velocity: np.ndarray, heading: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Goal-relative quantities for every robot (no state change)."""
        to_goal = self.goal - head_position
        distance = np.linalg.norm(to_goal, axis=1)
        goal_dir = to_goal / np.maximum(distance, 1e-9)[:, None]
        speed = np.linalg.norm(velocity, axis=1)
        v_g = np.einsum("bi,bi->b", velocity, goal_dir)
        motion_angle = np.where(
            speed > self.config.still_speed, np.arctan2(velocity[:, 1], velocity[:, 0]), heading
        )
        theta_g = wrap_angle(np.arctan2(goal_dir[:, 1], goal_dir[:, 0]) - motion_angle)
        return {"distance": distance, "v_g": v_g, "theta_g": theta_g, "speed": speed}

    def step(
        self,
        head_position: np.ndarray,
        velocity: np.ndarray,
        heading: np.ndarray,
        active: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Advance every robot's task by one control step.

        Returns a dict with ``reward`` and the observation parts ``rho_g``, ``rho_g_dot``,
        ``theta_g``, ``theta_g_dot`` (measured against the goal in force during the step, before
        any resampling), boolean ``reached``, ``starved``, ``missed``, ``timed_out``, and
        ``task_done`` (any of them).

        ``active`` (B,) bool, default all: robots outside it are not advanced (their counters,
        derivative memory and goal stay as they are, all their flags are False); e.g. a robot
        whose body was just reset after a simulator divergence.
        """
        active = (
            np.ones(self.batch_size, dtype=bool) if active is None else np.asarray(active, bool)
        )
        if active.shape != (self.batch_size,):
            raise ValueError(f"active must have shape ({self.batch_size},), got {active.shape}")
        m = self.measure(head_position, velocity, heading)
        dt = self.control_dt
        rho_dot = np.where(self._fresh, 0.0, (m["distance"] - self._prev_distance) / dt)
        theta_dot = np.where(self._fresh, 0.0, wrap_angle(m["theta_g"] - self._prev_theta) / dt)
        level = self.tracker.level
        reward = goal_reward(
            m["v_g"],
            m["theta_g"],
            m["distance"],
            self.tracker.curriculum.radii,
            level,
            self.config.reward_velocity,
            self.config.reward_goal,
            self.config.velocity_term,
        )
        self._task_steps += active
        slow = np.where(m["speed"] < self.config.starve_speed, self._slow_steps + 1, 0)
        away = np.where(m["v_g"] < 0, self._away_steps + 1, 0)
        self._slow_steps = np.where(active, slow, self._slow_steps)
        self._away_steps = np.where(active, away, self._away_steps)
        reached = active & (m["distance"] < self.tracker.current.goal_radius)
        starved = active & ~reached & (self._slow_steps >= self._starve_limit)
        missed = active & ~reached & ~starved & (self._away_steps > self.config.miss_steps)
        timed_out = (
            active & ~reached & ~starved & ~missed & (self._task_steps >= self._timeout_limit)
        )
        task_done = reached | starved | missed | timed_out
        for name, flags in zip(TASK_OUTCOMES, (reached, starved, missed, timed_out), strict=True):
            self.counts[name] += int(flags.sum())

        self._prev_distance = np.where(active, m["distance"], self._prev_distance)
        self._prev_theta = np.where(active, m["theta_g"], self._prev_theta)
        self._fresh &= ~active
        ended = np.flatnonzero(task_done)
        self.tracker.record(reached[ended])
        self.new_goals(ended, head_position, heading)
        return {
            "reward": reward,
            "rho_g": m["distance"],
            "rho_g_dot": rho_dot,
            "theta_g": m["theta_g"],
            "theta_g_dot": theta_dot,
            "v_g": m["v_g"],
            "reached": reached,
            "starved": starved,
            "missed": missed,
            "timed_out": timed_out,
            "task_done": task_done,
        }

    def metrics(self) -> dict[str, float]:
        """Scalar task statistics for loggers (``task_*`` names)."""
        total = sum(self.counts.values())
        out = {
            "task_level": float(self.tracker.level),
            "task_success_rate_window": self.tracker.success_rate,
            "task_count": float(total),
            "task_passed_final": float(self.tracker.passed_final),
        }
        out.update({f"task_{name}": float(n) for name, n in self.counts.items()})
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "tracker": self.tracker.state_dict(),
            "counts": dict(self.counts),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.tracker.load_state_dict(state["tracker"])
        self.counts = {name: int(state["counts"].get(name, 0)) for name in TASK_OUTCOMES}
        self.rng.bit_generator.state = state["rng"]

    def load_warm_start_state(self, state: Mapping[str, Any]) -> None:
        """From another run's :meth:`state_dict`: its curriculum level only (this run counts
        its own tasks, passes the level itself and draws its own goals)."""
        self.tracker.start_at(int(state["tracker"]["level"]))
