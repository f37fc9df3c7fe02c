"""A one-option agent and a batch it just acted on, for the tests that reduce an option loss
to TorchRL's ``ClipPPOLoss`` (PPOC, DAC)."""

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl.modules import build_option_agent


def single_option_batch(distribution: str, seed: int = 0, n: int = 64):
    """``(agent, batch)``: a 1-option agent over 5-d observations (4 discrete actions, or a 3-d
    box) and ``n`` steps it sampled, with the behaviour log-probs perturbed so that some ratios
    are clipped, and random ``advantage`` and ``value_target``."""
    torch.manual_seed(seed)
    spec = Categorical(4) if distribution == "categorical" else Bounded(-2, 2, shape=(3,))
    agent = build_option_agent(5, spec, 1, hidden=(32, 32), distribution=distribution)
    td = TensorDict(
        {
            "observation": torch.randn(n, 5),
            "prev_option": torch.zeros(n, dtype=torch.int64),
            "is_init": torch.rand(n, 1) < 0.1,
        },
        batch_size=[n],
    )
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        agent.executor(td)
    td["action_log_prob"] = td["action_log_prob"] + 0.4 * torch.randn(n)
    td["advantage"] = torch.randn(n, 1)
    td["value_target"] = torch.randn(n, 1)
    return agent, td.exclude("next")
