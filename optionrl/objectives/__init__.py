"""Option-critic objectives: option-aware GAE, PPOC and classic option-critic losses."""

from optionrl.objectives.option_critic import OptionCriticLoss
from optionrl.objectives.ppoc import PPOCLoss
from optionrl.objectives.value import OptionGAE, gather_option, state_value

__all__ = ["OptionCriticLoss", "OptionGAE", "PPOCLoss", "gather_option", "state_value"]
