"""Task curriculum for goal tracking (paper Sec. V-A, Fig. curriculumlvlup).

At level ``i`` a goal is sampled uniformly in a fan in front of the robot: polar angle within
``±fan_angle_i / 2`` of the head direction and distance in ``[rho_i^l, rho_i^u]``. The goal is
reached when the head is closer than ``r_i``. The paper orders the levels so that each one is
harder than the last:

    r_i < r_{i-1},  theta_i > theta_{i-1},  rho_i^u > rho_{i-1}^u,
    rho_i^u - rho_i^l < rho_{i-1}^u - rho_{i-1}^l,

and the learner moves from level ``i`` to ``i + 1`` once the success rate over the last ``n``
tasks reaches ``sigma_i`` (paper: ``n = 100``).

The level is shared by every robot of a batch: the paper's curriculum measures one learner, and
all robots of a batch run the same policy, so their tasks feed one success window.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from optionrl_envs.checks import check_int, check_number

TAU = 2 * np.pi
LEVEL_KEYS = "goal_radius, fan_angle_deg, distance_low, distance_high, success_rate"


@dataclass(frozen=True)
class CurriculumLevel:
    """One row of the curriculum table (paper Sec. V-A).

    Attributes:
        goal_radius: ``r_i`` in metres; the goal is reached when the head is closer than this.
        fan_angle: ``theta_i`` in radians, the full opening angle of the sampling fan.
        distance_low: ``rho_i^l`` in metres, the nearest a goal is sampled.
        distance_high: ``rho_i^u`` in metres, the farthest a goal is sampled.
        success_rate: ``sigma_i``, the success rate over the window that passes the level.
    """

    goal_radius: float
    fan_angle: float
    distance_low: float
    distance_high: float
    success_rate: float

    def __post_init__(self) -> None:
        """Every field finite and in range, and ``goal_radius < distance_high``: a larger radius
        holds every goal sampled, so each task would count as reached before the robot moves."""
        check_number(
            "goal_radius", self.goal_radius, "give the radius in metres", 0.0, low_open=True
        )
        check_number("fan_angle", self.fan_angle, "give the fan's full angle in radians", 0.0, TAU)
        check_number("distance_low", self.distance_low, "give the nearest goal in metres", 0.0)
        check_number(
            "distance_high",
            self.distance_high,
            "give the farthest goal in metres, beyond distance_low",
            self.distance_low,
            low_open=True,
        )
        check_number(
            "success_rate",
            self.success_rate,
            "give the fraction of the window's tasks that passes the level",
            0.0,
            1.0,
            low_open=True,
        )
        check_number(
            "goal_radius",
            self.goal_radius,
            "goals are sampled at most distance_high away: shrink goal_radius",
            high=self.distance_high,
            high_open=True,
        )


@dataclass(frozen=True)
class Curriculum:
    """An ordered table of :class:`CurriculumLevel` and the success window ``n``."""

    levels: tuple[CurriculumLevel, ...]
    window: int = 100
    check_ordering: bool = True

    def __post_init__(self) -> None:
        if not self.levels:
            raise ValueError("a curriculum needs at least one level")
        for i, level in enumerate(self.levels):
            if not isinstance(level, CurriculumLevel):
                raise ValueError(
                    f"curriculum level {i} must be a CurriculumLevel, got "
                    f"{type(level).__name__}; build tables of mappings with Curriculum.from_config"
                )
        check_int("window", self.window, 1, "give the number of tasks in the success window")
        if self.check_ordering:
            self._check_ordering()

    @classmethod
    def from_config(cls, levels: Iterable[Mapping[str, Any]], **kwargs: Any) -> Curriculum:
        """Build from a list of mappings (e.g. a Hydra list); angles are given in degrees.

        A bad value is reported with its level index, e.g. ``curriculum level 2: goal_radius
        must be a finite number > 0, got nan; ...``.
        """
        return cls(
            levels=tuple(_level_from_config(i, row) for i, row in enumerate(levels)), **kwargs
        )

    def _check_ordering(self) -> None:
        for i in range(1, len(self.levels)):
            prev, cur = self.levels[i - 1], self.levels[i]
            checks = {
                "goal_radius must shrink": cur.goal_radius < prev.goal_radius,
                "fan_angle must widen": cur.fan_angle > prev.fan_angle,
                "distance_high must grow": cur.distance_high > prev.distance_high,
                "distance range must narrow": (cur.distance_high - cur.distance_low)
                < (prev.distance_high - prev.distance_low),
            }
            broken = [rule for rule, ok in checks.items() if not ok]
            if broken:
                raise ValueError(
                    f"curriculum level {i} breaks the paper's ordering: {', '.join(broken)} "
                    "(Sec. V-A); fix the table or pass check_ordering=False"
                )

    @property
    def radii(self) -> np.ndarray:
        """``r_k`` for every level, as used by the reward's indicator sum."""
        return np.array([level.goal_radius for level in self.levels])

    def __len__(self) -> int:
        return len(self.levels)


def _level_from_config(index: int, row: Mapping[str, Any]) -> CurriculumLevel:
    """Level ``index`` of a config table (``fan_angle_deg`` in degrees); errors name the level."""
    if not isinstance(row, Mapping):
        raise ValueError(
            f"curriculum level {index} must be a mapping with keys {LEVEL_KEYS}, got {row!r}; "
            "write each level as {goal_radius: ..., fan_angle_deg: ..., ...}"
        )
    row = dict(row)
    try:
        fan_deg = check_number(
            "fan_angle_deg",
            row.pop("fan_angle_deg"),
            "give the fan's full angle in degrees",
            0,
            360,
        )
        return CurriculumLevel(fan_angle=float(np.deg2rad(fan_deg)), **row)
    except (KeyError, TypeError) as err:
        raise ValueError(
            f"curriculum level {index} is malformed ({err}); expected keys {LEVEL_KEYS}"
        ) from err
    except ValueError as err:
        raise ValueError(f"curriculum level {index}: {err}") from err


class CurriculumTracker:
    """The learner's current level and its success window (paper Sec. V-A).

    ``record`` takes the outcomes of the tasks that ended this step, in order; the level goes up
    when the window is full and its success rate reaches ``sigma_i``. The window restarts at every
    new level so that each level is judged on its own tasks.
    """

    def __init__(self, curriculum: Curriculum) -> None:
        self.curriculum = curriculum
        self.level = 0
        self.passed_final = False
        self._outcomes: deque[bool] = deque(maxlen=curriculum.window)

    @property
    def current(self) -> CurriculumLevel:
        return self.curriculum.levels[self.level]

    @property
    def success_rate(self) -> float:
        """Success rate over the window so far (0 when no task has ended at this level)."""
        return float(np.mean(self._outcomes)) if self._outcomes else 0.0

    def record(self, outcomes: Iterable[bool]) -> bool:
        """Add finished tasks' outcomes; return True when the level went up."""
        advanced = False
        for outcome in outcomes:
            self._outcomes.append(bool(outcome))
            full = len(self._outcomes) == self._outcomes.maxlen
            if full and self.success_rate >= self.current.success_rate:
                if self.level + 1 < len(self.curriculum):
                    self.level += 1
                    advanced = True
                else:
                    self.passed_final = True
                self._outcomes.clear()
        return advanced

    def state_dict(self) -> dict[str, Any]:
        return {
            "level": self.level,
            "passed_final": self.passed_final,
            "outcomes": list(self._outcomes),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.start_at(int(state["level"]))
        self.passed_final = bool(state["passed_final"])
        self._outcomes = deque(state["outcomes"], maxlen=self.curriculum.window)

    def start_at(self, level: int) -> None:
        """Go to ``level`` with an empty success window, not yet passed (what a run started
        from another run's checkpoint takes of its curriculum)."""
        if not 0 <= level < len(self.curriculum):
            raise ValueError(
                f"checkpointed curriculum level {level} does not exist in this curriculum "
                f"({len(self.curriculum)} levels); was the curriculum config changed?"
            )
        self.level = level
        self.passed_final = False
        self._outcomes.clear()


def sample_goals(
    rng: np.random.Generator,
    head_position: np.ndarray,
    heading: np.ndarray,
    level: CurriculumLevel,
) -> np.ndarray:
    """Goals uniform (by area) in the level's fan ahead of each robot.

    With ``phi ~ U(-theta/2, theta/2)`` and ``rho = sqrt(U(rho_l^2, rho_u^2))`` the goal is
    ``h + rho [cos(psi + phi), sin(psi + phi)]`` for head position ``h`` and heading ``psi``;
    the square root makes the density uniform over the fan's area, not its radius.

    Args:
        rng: random generator.
        head_position: ``(k, 2)`` head positions in metres.
        heading: ``(k,)`` head directions in radians.
        level: the curriculum level to sample from.
    """
    head_position = np.asarray(head_position, dtype=float)
    heading = np.asarray(heading, dtype=float)
    if head_position.ndim != 2 or head_position.shape[1] != 2:
        raise ValueError(f"head_position must have shape (k, 2), got {head_position.shape}")
    if heading.shape != head_position.shape[:1]:
        raise ValueError(f"heading must have shape {head_position.shape[:1]}, got {heading.shape}")
    k = head_position.shape[0]
    phi = rng.uniform(-level.fan_angle / 2, level.fan_angle / 2, size=k)
    rho = np.sqrt(rng.uniform(level.distance_low**2, level.distance_high**2, size=k))
    angle = heading + phi
    return head_position + rho[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
