"""What the trainer trains (:class:`Algorithm`): the acting policy, the loss, the advantage
estimator and the optimiser groups of one run, as typed objects; the apps build it from a config
(:mod:`optionrl.apps.algorithms`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import LossModule

from optionrl.modules import OptionAgent
from optionrl.train.coefficients import LinearSchedule


@dataclass
class Algorithm:
    """Everything one training iteration needs.

    ``model`` holds every learnable module (it is what checkpoints store); ``param_groups`` are
    the optimiser groups (critic with its own step size, paper Sec. VI); ``agent`` is the option
    agent stage schedules act on (None for flat PPO).
    """

    name: str
    policy: nn.Module
    model: nn.Module
    loss: LossModule
    advantage: Callable[[TensorDictBase], TensorDictBase]
    param_groups: list[dict[str, Any]]
    agent: OptionAgent | None = None
    n_options: int | None = None
    #: loss coefficients set from the frame count before each update (``coefficients.py``)
    coefficient_schedules: dict[str, LinearSchedule] = field(default_factory=dict)
