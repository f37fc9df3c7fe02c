"""End-to-end learning checks (slow): collector -> OptionGAE -> loss -> Adam actually learns."""

import pytest
import torch
from test_executor import MatchBitEnv
from torchrl.collectors import Collector
from torchrl.data import Categorical
from torchrl.envs import TransformedEnv

from optionrl import make_option_transforms
from optionrl.modules import build_option_agent
from optionrl.objectives import (
    DACLoss,
    InterestOptionCriticLoss,
    InterestPPOCLoss,
    MOCLoss,
    OptionCriticLoss,
    PPOCLoss,
)


def _train(
    loss_cls, option_policy, iterations=12, value_kwargs=None, interest=False, **loss_kwargs
):
    torch.manual_seed(0)
    env = TransformedEnv(MatchBitEnv(), make_option_transforms(2))
    agent = build_option_agent(
        2, Categorical(2), 2, hidden=(32,), option_policy=option_policy, interest=interest
    )
    loss = loss_cls(agent, **loss_kwargs)
    loss.make_value_estimator(**(value_kwargs or {}))
    optim = torch.optim.Adam(agent.parameters(), lr=1e-2)
    collector = Collector(env, agent.executor, frames_per_batch=256, total_frames=256 * iterations)
    rewards = []
    for batch in collector:
        rewards.append(batch["next", "reward"].mean().item())
        loss.value_estimator(batch)
        flat = batch.reshape(-1)
        for _ in range(4):
            for minibatch in flat[torch.randperm(flat.numel())].split(64):
                out = loss(minibatch)
                optim.zero_grad()
                sum(v for k, v in out.items() if k.startswith("loss_")).backward()
                optim.step()
    collector.shutdown()
    return rewards


@pytest.mark.slow
def test_ppoc_learns_to_match_the_bit():
    rewards = _train(
        PPOCLoss, "softmax", value_kwargs=dict(gamma=0.9, lmbda=0.95), entropy_coeff=0.001
    )
    assert rewards[0] < 0.7  # the untrained policy's batch: near chance (0.5)
    assert sum(rewards[-3:]) / 3 > 0.9, rewards


@pytest.mark.slow
def test_option_critic_learns_to_match_the_bit():
    rewards = _train(
        OptionCriticLoss, "epsilon_greedy", value_kwargs=dict(gamma=0.9), entropy_coeff=0.001
    )
    assert sum(rewards[-3:]) / 3 > 0.9, rewards


@pytest.mark.slow
@pytest.mark.parametrize(
    ("loss_cls", "option_policy", "interest", "extra"),
    [
        (DACLoss, "softmax", False, {}),
        (MOCLoss, "softmax", False, {"eta": 0.9}),
        (InterestPPOCLoss, "softmax", True, {}),
        (InterestOptionCriticLoss, "epsilon_greedy", True, {}),
    ],
)
def test_dac_moc_and_interest_losses_learn_to_match_the_bit(
    loss_cls, option_policy, interest, extra
):
    value_kwargs = (
        dict(gamma=0.9) if option_policy == "epsilon_greedy" else dict(gamma=0.9, lmbda=0.95)
    )
    rewards = _train(
        loss_cls,
        option_policy,
        value_kwargs=value_kwargs,
        interest=interest,
        entropy_coeff=0.001,
        **extra,
    )
    assert sum(rewards[-3:]) / 3 > 0.9, rewards
