"""Loss coefficients that change over training: ``algo.coefficient_schedule``.

A schedule sets a float attribute of the loss (``option_entropy_coeff``, ``entropy_coeff``,
``termination_margin``, ...) from the run's frame count before each update, linearly from
``start`` to ``end`` over the first ``frames`` frames, then ``end``:

    c(n) = start + (end - start) min(n / frames, 1)

For example a strong entropy on the policy over options early on, against its collapse, decayed
to the usual value (PPOC's original code uses 0.1, MOC and DAC 0.01)::

    optionrl-train experiment=mujoco_ppoc \
        '+algo.coefficient_schedule={option_entropy_coeff: {start: 0.1, end: 0.01, frames: 300000}}'

The value is a function of the frame count only, so a resumed run continues it exactly; the
trainer logs it as ``coeff/<name>``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from torch import nn


@dataclass(frozen=True)
class LinearSchedule:
    """c(n) = start + (end - start) min(n / frames, 1).

    Examples:
        >>> schedule = LinearSchedule(start=0.1, end=0.01, frames=1000)
        >>> [round(schedule.value(n), 4) for n in (0, 500, 1000, 5000)]
        [0.1, 0.055, 0.01, 0.01]
    """

    start: float
    end: float
    frames: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start) and math.isfinite(self.end)):
            raise ValueError(f"start and end must be finite, got {self.start}, {self.end}")
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")

    def value(self, frames: int) -> float:
        return self.start + (self.end - self.start) * min(frames / self.frames, 1.0)


def coefficient_schedules(
    loss: nn.Module, config: Mapping[str, Mapping[str, Any]] | None
) -> dict[str, LinearSchedule]:
    """``{attribute: schedule}`` of ``config`` (``{name: {start, end, frames}}``), each name a
    float attribute of ``loss``; a ``ValueError`` naming the key otherwise."""
    schedules = {}
    for name, spec in (config or {}).items():
        current = getattr(loss, name, None)
        if isinstance(current, bool) or not isinstance(current, int | float):
            raise ValueError(
                f"algo.coefficient_schedule.{name}: {type(loss).__name__} has no float "
                f"coefficient {name!r}; schedule one of its coefficients, e.g. "
                "option_entropy_coeff or entropy_coeff"
            )
        missing = {"start", "end", "frames"} - set(spec)
        if missing or set(spec) - {"start", "end", "frames"}:
            raise ValueError(
                f"algo.coefficient_schedule.{name} needs exactly start, end and frames, got "
                f"{sorted(spec)}"
            )
        try:
            schedules[name] = LinearSchedule(
                float(spec["start"]), float(spec["end"]), int(spec["frames"])
            )
        except ValueError as err:
            raise ValueError(f"algo.coefficient_schedule.{name}: {err}") from err
    return schedules


def apply_coefficient_schedules(
    loss: nn.Module, schedules: Mapping[str, LinearSchedule], frames: int
) -> dict[str, float]:
    """Set each scheduled coefficient of ``loss`` for a run at ``frames``; return them as
    ``coeff/<name>`` metrics."""
    values = {name: schedule.value(frames) for name, schedule in schedules.items()}
    for name, value in values.items():
        setattr(loss, name, value)
    return {f"coeff/{name}": value for name, value in values.items()}
