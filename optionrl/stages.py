"""Staged training: which agent parts learn, fixed behaviour, and when a stage ends.

The paper (Sec. VI-A) trains in two stages: stage 1 fixes the option at K_f = 1.0 with termination
probability beta = 0 and trains the intra-option policy (and the critic); "when both the task level
and the reward cannot increase anymore" stage 2 lets termination and the policy over options learn
too. A :class:`StageSchedule` is a list of :class:`Stage` s, each with an exit condition: a frame
budget, an episode budget, a named metric reaching a value (e.g. ``task_passed_final`` = 1: stage 1
already passed the whole curriculum), or the plateau of one or more named metrics (all must
plateau).

Plateau rule (:class:`PlateauTracker`): the tracked value is the mean of the last ``window``
reported values, m_k = mean(x_{k-window+1..k}). The best value is updated whenever
m_k > best + min_delta (``mode="max"``; m_k < best - min_delta for ``mode="min"``); the metric has
plateaued once ``patience`` consecutive reports brought no such improvement.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from optionrl.modules.agent import PART_NAMES
from optionrl.modules.behaviour import StageBehaviour

log = logging.getLogger(__name__)


class StageableAgent(Protocol):
    """What a stage needs from the agent: part switches and an executor whose
    ``stage_behaviour`` (a :class:`~optionrl.modules.behaviour.StageBehaviour`) it sets."""

    executor: Any

    def set_trainable(self, name: str, trainable: bool) -> None: ...


@dataclass(frozen=True)
class PlateauSpec:
    """Exit when ``metric`` stops improving; see the module docstring for the rule."""

    metric: str
    patience: int = 10
    min_delta: float = 0.0
    window: int = 1
    mode: str = "max"

    def __post_init__(self) -> None:
        if self.patience < 1:
            raise ValueError(f"plateau patience must be >= 1, got {self.patience}")
        if self.window < 1:
            raise ValueError(f"plateau window must be >= 1, got {self.window}")
        if self.min_delta < 0:
            raise ValueError(f"plateau min_delta must be >= 0, got {self.min_delta}")
        if self.mode not in ("max", "min"):
            raise ValueError(f"plateau mode must be 'max' or 'min', got {self.mode!r}")


class PlateauTracker:
    """Online plateau detector for one metric (see the module docstring)."""

    def __init__(self, spec: PlateauSpec) -> None:
        self.spec = spec
        self.values: deque[float] = deque(maxlen=spec.window)
        self.best: float | None = None
        self.reports_without_improvement = 0

    def update(self, value: float) -> bool:
        """Add one report; return True once the metric has plateaued."""
        self.values.append(float(value))
        if len(self.values) < self.spec.window:
            return False
        smoothed = sum(self.values) / len(self.values)
        sign = 1.0 if self.spec.mode == "max" else -1.0
        if self.best is None or sign * (smoothed - self.best) > self.spec.min_delta:
            self.best = smoothed
            self.reports_without_improvement = 0
        else:
            self.reports_without_improvement += 1
        return self.plateaued

    @property
    def plateaued(self) -> bool:
        return self.reports_without_improvement >= self.spec.patience

    def state_dict(self) -> dict[str, Any]:
        return {
            "values": list(self.values),
            "best": self.best,
            "reports_without_improvement": self.reports_without_improvement,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.values = deque(state["values"], maxlen=self.spec.window)
        self.best = state["best"]
        self.reports_without_improvement = int(state["reports_without_improvement"])


@dataclass(frozen=True)
class Stage:
    """One training stage.

    ``train`` lists the agent parts that learn; every other part of :data:`PART_NAMES` is frozen.
    ``fixed_option`` forces the executor to one option index (the policy over options is not
    sampled); ``fixed_option_feature`` names that option by its feature value instead (e.g. K_f =
    1.0) and is resolved against the option feature table with :meth:`StageSchedule.resolve`.
    ``termination_enabled=False`` makes the executor treat beta as 0. The two make the stage's
    :attr:`behaviour`, the one object the executor, the estimators and the losses consult (the
    rules are :class:`~optionrl.modules.behaviour.StageBehaviour`'s). Exit conditions are counted
    from the start of the stage; the stage ends when any of ``max_frames`` / ``max_episodes`` is
    reached, any metric of ``until`` (name -> value) is reported at or above its value, or all
    ``plateau`` metrics have plateaued. A stage without exit condition is final.
    """

    name: str
    train: tuple[str, ...] = PART_NAMES
    fixed_option: int | None = None
    fixed_option_feature: float | None = None
    termination_enabled: bool = True
    max_frames: int | None = None
    max_episodes: int | None = None
    until: Mapping[str, float] = field(default_factory=dict)
    plateau: tuple[PlateauSpec, ...] = ()

    def __post_init__(self) -> None:
        unknown = set(self.train) - set(PART_NAMES)
        if unknown:
            raise ValueError(
                f"stage {self.name!r} trains unknown parts {sorted(unknown)}; "
                f"valid parts are {list(PART_NAMES)}"
            )
        if self.fixed_option is not None and self.fixed_option_feature is not None:
            raise ValueError(
                f"stage {self.name!r}: give fixed_option or fixed_option_feature, not both"
            )
        if self.fixed_option is not None and self.fixed_option < 0:
            raise ValueError(
                f"stage {self.name!r}: fixed_option must be >= 0, got {self.fixed_option}"
            )
        for budget in ("max_frames", "max_episodes"):
            value = getattr(self, budget)
            if value is not None and value < 1:
                raise ValueError(f"stage {self.name!r}: {budget} must be >= 1, got {value}")
        for metric, value in self.until.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(
                    f"stage {self.name!r}: until.{metric} must be a number, got {value!r}"
                )

    @property
    def behaviour(self) -> StageBehaviour:
        """What the stage changes in the acting policy (``ValueError`` while the fixed option is
        named by a feature value not yet resolved with :meth:`StageSchedule.resolve`)."""
        if self.fixed_option_feature is not None:
            raise ValueError(
                f"stage {self.name!r} names its fixed option by feature value "
                f"{self.fixed_option_feature}; resolve the schedule against the option table first"
            )
        return StageBehaviour(self.fixed_option, self.termination_enabled)

    @property
    def frozen(self) -> tuple[str, ...]:
        return tuple(p for p in PART_NAMES if p not in self.train)

    @property
    def is_final(self) -> bool:
        return (
            self.max_frames is None
            and self.max_episodes is None
            and not self.until
            and not self.plateau
        )

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> Stage:
        """Build from a plain mapping (e.g. a Hydra ``DictConfig`` converted to a dict)."""
        cfg = dict(cfg)
        plateau = cfg.pop("plateau", None) or ()
        if isinstance(plateau, Mapping):
            plateau = [plateau]
        cfg["plateau"] = tuple(PlateauSpec(**dict(p)) for p in plateau)
        if "train" in cfg:
            cfg["train"] = tuple(cfg["train"])
        if "until" in cfg:
            cfg["until"] = dict(cfg["until"] or {})
        try:
            return cls(**cfg)
        except TypeError as err:
            raise ValueError(f"bad stage config {cfg}: {err}") from err


@dataclass
class StageSchedule:
    """Runs a list of stages in order; state is serialisable for checkpoint/resume."""

    stages: list[Stage]
    index: int = 0
    start_frames: int = 0
    start_episodes: int = 0
    transitions: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.stages:
            raise ValueError("a stage schedule needs at least one stage")
        names = [s.name for s in self.stages]
        if len(set(names)) != len(names):
            raise ValueError(f"stage names must be unique, got {names}")
        self._trackers = self._make_trackers()

    @classmethod
    def from_config(cls, stages: Iterable[Mapping[str, Any]]) -> StageSchedule:
        return cls([Stage.from_config(s) for s in stages])

    @property
    def current(self) -> Stage:
        return self.stages[self.index]

    def _make_trackers(self) -> list[PlateauTracker]:
        return [PlateauTracker(p) for p in self.current.plateau]

    def resolve(self, option_table: Sequence[float] | None, n_options: int) -> None:
        """Turn ``fixed_option_feature`` into an index of ``option_table``; check index range."""
        resolved = []
        for stage in self.stages:
            if stage.fixed_option_feature is not None:
                if option_table is None:
                    raise ValueError(
                        f"stage {stage.name!r} fixes the option by feature value "
                        f"{stage.fixed_option_feature} but the env config has no option table"
                    )
                matches = [
                    i
                    for i, v in enumerate(option_table)
                    if abs(float(v) - stage.fixed_option_feature) < 1e-9
                ]
                if not matches:
                    raise ValueError(
                        f"stage {stage.name!r}: option feature {stage.fixed_option_feature} is not "
                        f"in the option table {list(option_table)}; add it or change the stage"
                    )
                stage = Stage(
                    **{
                        **stage.__dict__,
                        "fixed_option": matches[0],
                        "fixed_option_feature": None,
                    }
                )
            if stage.fixed_option is not None and stage.fixed_option >= n_options:
                raise ValueError(
                    f"stage {stage.name!r}: fixed_option {stage.fixed_option} is not a valid "
                    f"option index for n_options={n_options}"
                )
            resolved.append(stage)
        self.stages = resolved

    def apply(self, agent: StageableAgent, index: int | None = None) -> None:
        """Set trainable parts and the executor's ``stage_behaviour`` of the current stage (or
        of stage ``index``) on ``agent``."""
        stage = self.current if index is None else self.stages[index]
        for part in PART_NAMES:
            agent.set_trainable(part, part in stage.train)
        agent.executor.stage_behaviour = stage.behaviour

    def update(self, frames: int, episodes: int, metrics: Mapping[str, float]) -> bool:
        """Report progress (total counters) and metrics; advance the stage if its exit is met.

        Returns True when a transition happened (the caller then re-applies the stage).
        Plateau metrics missing from ``metrics`` are not updated this time (e.g. no episode has
        finished yet).
        """
        stage = self.current
        if stage.is_final:
            return False
        reasons = []
        if stage.max_frames is not None and frames - self.start_frames >= stage.max_frames:
            reasons.append(f"{frames - self.start_frames} frames")
        if stage.max_episodes is not None and episodes - self.start_episodes >= stage.max_episodes:
            reasons.append(f"{episodes - self.start_episodes} episodes")
        for metric, value in stage.until.items():
            if metrics.get(metric, float("-inf")) >= value:
                reasons.append(f"{metric} = {metrics[metric]:g}")
        if self._trackers:
            for tracker in self._trackers:
                value = metrics.get(tracker.spec.metric)
                if value is not None:
                    tracker.update(value)
            if all(t.plateaued for t in self._trackers):
                reasons.append("plateau of " + ", ".join(t.spec.metric for t in self._trackers))
        if not reasons or self.index + 1 >= len(self.stages):
            return False
        self.index += 1
        self.start_frames, self.start_episodes = frames, episodes
        self._trackers = self._make_trackers()
        event = {
            "from": stage.name,
            "to": self.current.name,
            "frames": frames,
            "episodes": episodes,
            "reason": "; ".join(reasons),
        }
        self.transitions.append(event)
        log.info("stage %(from)s -> %(to)s at %(frames)d frames (%(reason)s)", event)
        return True

    def state_dict(self) -> dict[str, Any]:
        return {
            "stage_names": [s.name for s in self.stages],
            "index": self.index,
            "start_frames": self.start_frames,
            "start_episodes": self.start_episodes,
            "transitions": list(self.transitions),
            "trackers": [t.state_dict() for t in self._trackers],
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        names = [s.name for s in self.stages]
        if list(state["stage_names"]) != names:
            raise ValueError(
                f"checkpoint stage schedule {list(state['stage_names'])} does not match the "
                f"configured schedule {names}; resume with the same stage config"
            )
        self.index = int(state["index"])
        self.start_frames = int(state["start_frames"])
        self.start_episodes = int(state["start_episodes"])
        self.transitions = list(state["transitions"])
        self._trackers = self._make_trackers()
        for tracker, tracker_state in zip(self._trackers, state["trackers"], strict=True):
            tracker.load_state_dict(tracker_state)
