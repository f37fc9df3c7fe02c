"""optionrl: option-critic algorithms (PPOC, option-critic) for TorchRL.

Never imports ``envs``: environments plug in through TorchRL specs and transforms.
"""

from optionrl import keys
from optionrl.modules import (
    EpsilonGreedyOptionPolicy,
    IntraOptionPolicy,
    OptionAgent,
    OptionExecutor,
    OptionFeature,
    OptionValueCritic,
    PolicyOverOptions,
    TerminationHead,
    build_option_agent,
    freeze,
)
from optionrl.objectives import OptionCriticLoss, OptionGAE, PPOCLoss
from optionrl.transforms import make_option_transforms

__all__ = [
    "EpsilonGreedyOptionPolicy",
    "IntraOptionPolicy",
    "OptionAgent",
    "OptionCriticLoss",
    "OptionExecutor",
    "OptionFeature",
    "OptionGAE",
    "OptionValueCritic",
    "PPOCLoss",
    "PolicyOverOptions",
    "TerminationHead",
    "build_option_agent",
    "freeze",
    "keys",
    "make_option_transforms",
]
