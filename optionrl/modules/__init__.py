"""Option-critic modules: networks, intra-option policy, termination, policies over options,
option-value critic, option executor and its stage behaviour, the agent factory and the parts'
protocols."""

from optionrl.modules.agent import PART_NAMES, OptionAgent, build_option_agent, freeze
from optionrl.modules.behaviour import StageBehaviour, stage_behaviour_of
from optionrl.modules.critic import OptionValueCritic
from optionrl.modules.executor import OptionExecutor
from optionrl.modules.feature import OptionFeature
from optionrl.modules.interest import (
    InterestEpsilonGreedyOptionPolicy,
    InterestFunction,
    InterestPolicyOverOptions,
    with_interest,
)
from optionrl.modules.intra_option import IntraOptionPolicy
from optionrl.modules.networks import (
    ObservationMLP,
    OptionConditionedMLP,
    OptionEncoding,
    check_option_index,
)
from optionrl.modules.option_policy import EpsilonGreedyOptionPolicy, PolicyOverOptions
from optionrl.modules.protocols import (
    CriticPart,
    IntraOptionPart,
    OptionPolicyPart,
    TerminationPart,
    check_part,
)
from optionrl.modules.termination import TerminationHead

__all__ = [
    "PART_NAMES",
    "CriticPart",
    "EpsilonGreedyOptionPolicy",
    "InterestEpsilonGreedyOptionPolicy",
    "InterestFunction",
    "InterestPolicyOverOptions",
    "IntraOptionPart",
    "IntraOptionPolicy",
    "ObservationMLP",
    "OptionAgent",
    "OptionConditionedMLP",
    "OptionEncoding",
    "OptionExecutor",
    "OptionFeature",
    "OptionPolicyPart",
    "OptionValueCritic",
    "PolicyOverOptions",
    "StageBehaviour",
    "TerminationHead",
    "TerminationPart",
    "build_option_agent",
    "check_option_index",
    "check_part",
    "freeze",
    "stage_behaviour_of",
    "with_interest",
]
