"""Goal-tracking evaluation scenarios of a trained snake policy (paper Sec. VI).

Every scenario is a callable built by Hydra from ``conf/scenario/<name>.yaml``::

    metrics: dict[str, float] = evaluator(env, policy, out_dir)

with ``env`` the TorchRL goal-tracking env built from a checkpoint's config (option transforms
appended) and ``policy`` the trained policy, run in deterministic mode (the mode of every
distribution). Each writes ``metrics.json`` (and a PNG) into ``out_dir``: ``evaluate`` computes
the metrics (and traces) through the task's public hooks only (held level, supplied goals, held
physics); ``__call__`` then writes them and, as a separate last step, draws the figure with
:mod:`optionrl_envs.tasks.evaluation_plots` (the only code here that needs matplotlib).

- :class:`FixedGoals`: per curriculum level ``i`` (held fixed, the tracker cannot advance),
  goals drawn by the task's generator from a fixed seed: success rate, mean time to goal and
  the mean COM speed while tracking (paper Sec. VI: 0.083 m/s in simulation, 0.092 m/s real).
- :class:`MovingTarget`: the goal moves slowly along a line or circle arc ("the policy can also
  follow the slowly moving target", paper Sec. VI); the head-to-target distance over time.
- :class:`HeldoutPhysics`: :class:`FixedGoals` with the physics set explicitly to named
  variants at and beyond the Table II bounds (ground friction, max pressure, masses).

The one-step trace of a rollout (:func:`rollout_trace`) is shared with ``examples/trajectory.py``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl_envs.tasks.goal_tracking import TASK_OUTCOMES
from optionrl_envs.tasks.snake_goal import EVENT_KEYS, SnakeGoalEnv

Policy = Callable[[Any], Any]


def goal_env(env: EnvBase) -> SnakeGoalEnv:
    """The :class:`SnakeGoalEnv` under ``env``'s ``TransformedEnv`` layers."""
    base = env
    while isinstance(base, TransformedEnv):
        base = base.base_env
    if not isinstance(base, SnakeGoalEnv):
        raise ValueError(
            f"the goal-tracking evaluators need a natively batched SnakeGoalEnv under the "
            f"transforms, got {type(base).__name__}; use env.batching=native"
        )
    return base


@dataclass
class Trace:
    """Per-step record of a rollout, arrays (T, B[, 2]); step ``k`` runs from ``k dt`` to
    ``(k + 1) dt`` and its entries are the state at its end, the goal in force during it.

    ``head`` head position, ``goal`` goal (m); ``rho`` the task's rho_g; ``speed`` COM speed
    (m/s); ``reward``; ``kf`` and ``option`` the policy's K_f and option; ``kf_applied`` the K_f
    the CPG ran at during the step, whoever set it (an option, a fixed K_f, a flat policy's
    K_f action, ...); ``psi1`` the CPG output
    psi_1 read from the simulator after the step (after the auto-reset at an episode end);
    ``events`` outcome name -> task ended so; ``done`` the physical episode ended.
    """

    dt: float
    head: np.ndarray
    goal: np.ndarray
    rho: np.ndarray
    speed: np.ndarray
    reward: np.ndarray
    kf: np.ndarray
    option: np.ndarray
    kf_applied: np.ndarray
    psi1: np.ndarray
    events: dict[str, np.ndarray]
    done: np.ndarray

    @property
    def time(self) -> np.ndarray:
        """End time of every step, (T,) seconds."""
        return self.dt * np.arange(1, len(self.head) + 1)


def _numpy(td: Any, key: str, shape: tuple[int, ...]) -> np.ndarray:
    value = td.get(key, None)
    if value is None:
        return np.full(shape, np.nan)
    return value.detach().cpu().numpy().astype(np.float64).reshape(shape)


def rollout_trace(
    env: EnvBase,
    policy: Policy,
    steps: int,
    before_step: Callable[[int], None] | None = None,
) -> Trace:
    """Reset ``env`` and run ``policy`` deterministically for ``steps`` control steps.

    ``before_step(k)`` runs before the policy acts at step ``k`` (e.g. to move the goal).
    ``kf`` and ``option`` are NaN when the policy does not output them (flat PPO, fixed K_f).
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    base = goal_env(env)
    task, sim, b = base.task, base.sim, base.task.batch_size
    rows: dict[str, list[np.ndarray]] = {}

    def log(name: str, value: np.ndarray) -> None:
        rows.setdefault(name, []).append(value)

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        for k in range(steps):
            if before_step is not None:
                before_step(k)
            log("goal", task.tracking.goal.copy())
            td = policy(td)
            log("kf", _numpy(td, "kf", (b,)))
            log("option", _numpy(td, "option", (b,)))
            out, td = env.step_and_maybe_reset(td)
            nxt = out.get("next")
            log("head", _numpy(nxt, "head_position", (b, 2)))
            log("rho", _numpy(nxt, "goal_state", (b, 4))[:, 0])
            log("speed", np.linalg.norm(_numpy(nxt, "com_velocity", (b, 2)), axis=1))
            log("reward", _numpy(nxt, "reward", (b,)))
            log("done", _numpy(nxt, "done", (b,)) > 0.5)
            log("kf_applied", sim.drive.kf.copy())
            log("psi1", np.array(sim.drive.psi[:, 0], dtype=np.float64))
            for name, key in zip(TASK_OUTCOMES, EVENT_KEYS, strict=True):
                log(name, _numpy(nxt, key, (b,)) > 0.5)
    arrays = {name: np.stack(values) for name, values in rows.items()}
    events = {name: arrays.pop(name) for name in TASK_OUTCOMES}
    return Trace(dt=task.tracking.control_dt, events=events, **arrays)


def task_outcomes(events: Mapping[str, np.ndarray], done: np.ndarray) -> list[tuple[str, int]]:
    """``(outcome, duration in steps)`` of every goal task that ended in the trace.

    A task starts at step 0 or right after the previous task of that snake ended; one cut by an
    episode end (``done`` without an event) is abandoned and not listed."""
    ended = np.zeros(done.shape, dtype=object)
    for name in TASK_OUTCOMES:
        ended[np.asarray(events[name], bool)] = name
    out = []
    for b in range(done.shape[1]):
        start = 0
        for k in range(done.shape[0]):
            if ended[k, b]:
                out.append((str(ended[k, b]), k + 1 - start))
            if ended[k, b] or done[k, b]:
                start = k + 1
    return out


def tracking_metrics(trace: Trace) -> dict[str, float]:
    """Success rate of the ended tasks, mean time to goal (s) of the reached ones, the mean COM
    speed (m/s) over all steps (a goal is always in force) and the outcome counts."""
    outcomes = task_outcomes(trace.events, trace.done)
    reached = [n for name, n in outcomes if name == "reached"]
    counts = {name: sum(1 for o, _ in outcomes if o == name) for name in TASK_OUTCOMES}
    return {
        "tasks": float(len(outcomes)),
        "success_rate": len(reached) / len(outcomes) if outcomes else math.nan,
        "mean_time_to_goal_s": trace.dt * float(np.mean(reached)) if reached else math.nan,
        "speed_mps": float(np.mean(trace.speed)),
    } | {name: float(n) for name, n in counts.items()}


def write_json(path: Path, metrics: Mapping[str, float]) -> None:
    """``metrics`` as indented JSON; NaN (undefined, e.g. no task reached) becomes null."""
    path.parent.mkdir(parents=True, exist_ok=True)
    clean = {k: (v if math.isfinite(v) else None) for k, v in metrics.items()}
    path.write_text(json.dumps(clean, indent=2) + "\n")


@dataclass
class FixedGoals:
    """Success rate, mean time to goal and speed per curriculum level on seeded goals.

    Each level runs ``steps`` control steps from a reset with the level held fixed. The goal
    generator is reseeded per level; goals are drawn in the level's fan relative to the snake's
    pose (paper Sec. V-A), so the goal set is reproducible for a given policy and physics.
    Success rate = reached / ended tasks (a task still open at the end is not counted).

    Args:
        steps: control steps per level.
        levels: levels to evaluate (default: all).
        seed: level ``i`` reseeds the env with ``seed + i``, so its goals are reproducible.
    """

    steps: int = 600
    levels: Sequence[int] | None = None
    seed: int = 0

    def evaluate(self, env: EnvBase, policy: Policy) -> dict[str, float]:
        """``level{i}/<metric>`` for every level and their mean ``all/<metric>``."""
        task = goal_env(env).task
        levels = self.levels
        if levels is None:
            levels = range(len(task.tracking.tracker.curriculum))
        out: dict[str, float] = {}
        for level in levels:
            trace = self.level_trace(env, policy, int(level))
            out |= {f"level{level}/{k}": v for k, v in tracking_metrics(trace).items()}
        for name in ("success_rate", "mean_time_to_goal_s", "speed_mps"):
            values = [v for k, v in out.items() if k.endswith(f"/{name}") and math.isfinite(v)]
            out[f"all/{name}"] = float(np.mean(values)) if values else math.nan
        return out

    def level_trace(self, env: EnvBase, policy: Policy, level: int) -> Trace:
        """The rollout of ``level``: ``steps`` steps from a reset seeded ``seed + level``, the
        curriculum held at ``level``."""
        env.set_seed(self.seed + level)
        with goal_env(env).task.tracking.hold_level(level):
            return rollout_trace(env, policy, self.steps)

    def __call__(self, env: EnvBase, policy: Policy, out_dir: Path) -> dict[str, float]:
        metrics = self.evaluate(env, policy)
        write_json(Path(out_dir) / "metrics.json", metrics)
        return metrics


def target_path(
    kind: str, start: np.ndarray, direction: float, speed: float, t: float, radius: float
) -> np.ndarray:
    """Target position at time ``t`` moving at ``speed`` from ``start`` (2,) with initial
    direction angle ``direction``: ``line`` p = start + v t (cos d, sin d); ``arc`` (turning
    left on radius R) p = c + R (sin(d + v t / R), -cos(d + v t / R)), c = start + R(-sin d, cos d).
    """
    if kind == "line":
        return start + speed * t * np.array([math.cos(direction), math.sin(direction)])
    if kind == "arc":
        centre = start + radius * np.array([-math.sin(direction), math.cos(direction)])
        phase = direction + speed * t / radius
        return centre + radius * np.array([math.sin(phase), -math.cos(phase)])
    raise ValueError(f"path must be 'line' or 'arc', got {kind!r}")


@dataclass
class MovingTarget:
    """Track a goal moving along a line or arc: the target is every snake's goal at all times.

    The target starts ``start_distance`` ahead of each snake's head at the reset (``p(0)``, the
    first observation's goal) and moves at ``speed`` in the head direction (+ ``turn_deg``).
    During step ``k`` the goal is ``p((k + 1) dt)``, so the error at the step's end is
    ``|h((k + 1) dt) - p((k + 1) dt)|``. The policy sees it one step late (its observation is
    measured during the previous step: ``speed * dt``, 1.5 mm at 0.03 m/s). The target is the
    task's goal source for the run (:meth:`GoalTracking.supply_goals`), so neither reaching it
    nor a reset moves it off the path; between steps it moves without starting a new task
    (:meth:`GoalTracking.move_goals`). The curriculum is held at ``level`` (default: the
    task's).
    """

    path: str = "arc"
    speed: float = 0.03
    start_distance: float = 0.3
    radius: float = 1.0
    turn_deg: float = 0.0
    steps: int = 1200
    level: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        target_path(self.path, np.zeros(2), 0.0, self.speed, 0.0, 1.0)  # validates the kind
        if self.speed < 0 or self.start_distance < 0:
            raise ValueError(
                f"speed and start_distance must be >= 0, got {self.speed}, {self.start_distance}"
            )
        if self.radius <= 0:
            raise ValueError(f"radius must be > 0 m, got {self.radius}")

    def evaluate(self, env: EnvBase, policy: Policy) -> tuple[Trace, dict[str, float]]:
        """The rollout's trace and the head-to-target error (mean, final, max, initial; m) with
        the mean COM speed and the target speed (m/s)."""
        tracking = goal_env(env).task.tracking
        dt, clock = tracking.control_dt, [0.0]
        starts: dict[int, tuple[np.ndarray, float]] = {}  # snake -> path start and direction

        def target(snakes: list[int]) -> np.ndarray:
            return np.array(
                [
                    target_path(self.path, *starts[b], self.speed, clock[0], self.radius)
                    for b in snakes
                ]
            )

        def on_path(index: np.ndarray, head: np.ndarray, heading: np.ndarray) -> np.ndarray:
            """Goals of new tasks: the target now; a snake's first task starts its path."""
            for b, h, psi in zip(index.tolist(), head, heading, strict=True):
                if b not in starts:
                    ahead = np.array([math.cos(psi), math.sin(psi)])
                    starts[b] = (h + self.start_distance * ahead, psi + math.radians(self.turn_deg))
            return target(index.tolist())

        def move(k: int) -> None:
            clock[0] = (k + 1) * dt
            snakes = list(starts)
            tracking.move_goals(target(snakes), np.array(snakes))

        env.set_seed(self.seed)
        level = tracking.level if self.level is None else self.level
        with tracking.hold_level(level), tracking.supply_goals(on_path):
            trace = rollout_trace(env, policy, self.steps, before_step=move)
        error = np.linalg.norm(trace.head - trace.goal, axis=-1)
        metrics = {
            "mean_error_m": float(error.mean()),
            "final_error_m": float(error[-1].mean()),
            "max_error_m": float(error.max()),
            "initial_error_m": float(error[0].mean()),
            "speed_mps": float(trace.speed.mean()),
            "target_speed_mps": float(self.speed),
        }
        return trace, metrics

    def __call__(self, env: EnvBase, policy: Policy, out_dir: Path) -> dict[str, float]:
        """Evaluate, write ``metrics.json``, then draw ``moving_target.png``."""
        trace, metrics = self.evaluate(env, policy)
        out_dir = Path(out_dir)
        write_json(out_dir / "metrics.json", metrics)
        from optionrl_envs.tasks.evaluation_plots import plot_moving_target  # figures only

        plot_moving_target(trace, out_dir / "moving_target.png")
        return metrics


#: Physics at and beyond the Table II bounds (paper Sec. VI); unnamed parameters stay nominal.
DEFAULT_VARIANTS: dict[str, dict[str, float]] = {
    "nominal": {},
    "ground_friction_0.1": {"ground_friction": 0.1},
    "ground_friction_1.5": {"ground_friction": 1.5},
    "max_pressure_5psi": {"max_pressure": 5.0},
    "light": {"module_mass": 0.035, "head_mass": 0.075, "tail_mass": 0.065},
    "heavy": {"module_mass": 0.075, "head_mass": 0.125, "tail_mass": 0.085},
}


@dataclass
class HeldoutPhysics:
    """:class:`FixedGoals` metrics on each named physics variant (DR off, values exact);
    ``<variant>/model/<parameter>`` records the values read back from the first snake's model."""

    variants: Mapping[str, Mapping[str, float]] = dataclasses.field(
        default_factory=lambda: dict(DEFAULT_VARIANTS)
    )
    steps: int = 600
    levels: Sequence[int] | None = None
    seed: int = 0

    def evaluate(self, env: EnvBase, policy: Policy) -> dict[str, float]:
        """``<variant>/<FixedGoals metric>`` and ``<variant>/model/<parameter>`` per variant."""
        base = goal_env(env)
        randomizer = base.task.randomizer
        fixed_goals = FixedGoals(steps=self.steps, levels=self.levels, seed=self.seed)
        out: dict[str, float] = {}
        for name, values in self.variants.items():
            with randomizer.hold(dict(values)):
                metrics = fixed_goals.evaluate(env, policy)
                model = randomizer.read_back(base.sim.models[0])
            out |= {f"{name}/{k}": v for k, v in metrics.items()}
            out |= {f"{name}/model/{k}": v for k, v in model.items()}
        return out

    def __call__(self, env: EnvBase, policy: Policy, out_dir: Path) -> dict[str, float]:
        """Evaluate, write ``metrics.json``, then draw ``heldout_physics.png``."""
        metrics = self.evaluate(env, policy)
        out_dir = Path(out_dir)
        write_json(out_dir / "metrics.json", metrics)
        from optionrl_envs.tasks.evaluation_plots import plot_heldout_physics  # figures only

        plot_heldout_physics(metrics, list(self.variants), out_dir / "heldout_physics.png")
        return metrics
