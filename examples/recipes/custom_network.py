"""Recipe: your own networks inside the option agent's policy, termination, critic.

optionrl's parts wrap plain ``nn.Module`` networks; a network of yours fits if it has the
members the part reads (``optionrl.modules.protocols`` states them too):

- intra-option policy pi(a | s, w), ``IntraOptionPolicy(net, ...)``: ``net(*observations,
  option) -> [*B, out_dim]``, the observation tensors of the policy's ``in_keys`` in order and
  the int64 option index last; ``net.n_options``; ``net.out_dim`` = 2 x the action width for a
  Gaussian policy (loc and scale), the number of actions for a categorical one;
- termination beta(s, w), ``TerminationHead(net)``: the same call, ``out_dim == 1`` (a logit,
  sigmoid-ed into beta) and ``n_options``;
- critic Q_Omega(s, .), ``OptionValueCritic(net, n_options)``: ``net(*observations) ->
  [*B, n_options]``, one value per option;
- policy over options pi_Omega(w | s), ``PolicyOverOptions(net, n_options)``: the same call,
  returning the options' logits.

Here ``OptionGatedMLP`` (one hidden layer whose units each option gates by a learned mask) is the
policy's and the termination's network, and a plain ``nn.Sequential`` (one input: one
observation key) is the critic's and pi_Omega's. Any part can be replaced outright too: an
object that implements its protocol (``IntraOptionPart``, ``TerminationPart``,
``OptionPolicyPart``, ``CriticPart``) goes into ``OptionAgent``, which checks the members.

    python examples/recipes/custom_network.py [--quick]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import torch
from _loop import option_env, train_ppoc
from own_env import EPISODE_STEPS, FollowCue
from torch import nn

from optionrl import (
    IntraOptionPolicy,
    OptionAgent,
    OptionValueCritic,
    PolicyOverOptions,
    PPOCLoss,
    TerminationHead,
)

N_OPTIONS = 2


class OptionGatedMLP(nn.Module):
    """f(s, w) = W_out (tanh(W_in s) * sigmoid(g_w)) + b: one hidden layer, gated per option.

    The members the parts need: ``forward(*observations, option)``, ``n_options``, ``out_dim``.
    """

    def __init__(self, obs_dim: int, n_options: int, out_dim: int, hidden: int = 32):
        super().__init__()
        self.n_options, self.out_dim = n_options, out_dim
        self.inp = nn.Linear(obs_dim, hidden)
        self.gates = nn.Embedding(n_options, hidden)  # g_w, one row per option
        self.out = nn.Linear(hidden, out_dim)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        *observations, option = inputs
        features = torch.tanh(self.inp(torch.cat(observations, -1)))
        return self.out(features * torch.sigmoid(self.gates(option)))


def observation_net(obs_dim: int, out_dim: int) -> nn.Module:
    """g(s) -> [*B, out_dim] for one observation key."""
    return nn.Sequential(nn.Linear(obs_dim, 32), nn.Tanh(), nn.Linear(32, out_dim))


def custom_agent(obs_dim: int, action_dim: int) -> OptionAgent:
    """An option agent for actions in [-1, 1]^action_dim (tanh-normal) made of the networks
    above."""
    return OptionAgent(
        policy=IntraOptionPolicy(OptionGatedMLP(obs_dim, N_OPTIONS, 2 * action_dim)),
        termination=TerminationHead(OptionGatedMLP(obs_dim, N_OPTIONS, 1)),
        option_policy=PolicyOverOptions(observation_net(obs_dim, N_OPTIONS), N_OPTIONS),
        critic=OptionValueCritic(observation_net(obs_dim, N_OPTIONS), N_OPTIONS),
    )


def parameters(net: nn.Module) -> torch.Tensor:
    """A copy of ``net``'s parameters as one vector."""
    return nn.utils.parameters_to_vector(net.parameters()).detach().clone()


def main(argv: Sequence[str] | None = None) -> dict[str, object]:
    """Train the custom agent with PPOC on ``FollowCue``; return the records and how far each
    custom network's parameters moved."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 batches instead of 8")
    args = parser.parse_args(argv)
    env = option_env(FollowCue(), N_OPTIONS, EPISODE_STEPS, seed=0)
    agent = custom_agent(obs_dim=1, action_dim=1)
    networks = {name: agent.part(name) for name in ("intra_option_policy", "termination", "critic")}
    before = {name: parameters(net) for name, net in networks.items()}
    loss = PPOCLoss(agent)
    loss.make_value_estimator(gamma=0.9, lmbda=0.95)
    records = train_ppoc(env, agent, loss, batches=3 if args.quick else 8)
    moved = {
        name: (parameters(net) - before[name]).abs().max().item() for name, net in networks.items()
    }
    print(
        f"reward/step {records[0]['reward']:.2f} -> {records[-1]['reward']:.2f}; largest "
        "parameter change: " + ", ".join(f"{name} {value:.2e}" for name, value in moved.items())
    )
    return {"records": records, "moved": moved}


if __name__ == "__main__":
    main()
