"""Tabular option agents (one-hot states, no hidden layers) whose outputs the tests set exactly.

Also the helpers the loss / value tests import: ``tabular_agent`` builds an agent from tables
pi_logits[S, K, A], beta_logits[S, K], q[S, K], omega_logits[S, K].
"""

import numpy as np
import torch
from torchrl.data import Categorical

from optionrl.modules import OptionAgent, build_option_agent


def set_option_table(net, table: torch.Tensor) -> None:
    """Make a per_option_heads net with hidden=() output table[s, w] for one-hot state s."""
    n_states, n_options, out_dim = table.shape
    with torch.no_grad():
        net.heads.weight.copy_(table.permute(1, 2, 0).reshape(n_options * out_dim, n_states))
        net.heads.bias.zero_()


def set_state_table(net, table: torch.Tensor) -> None:
    """Make an ObservationMLP with hidden=() output table[s] for one-hot state s."""
    with torch.no_grad():
        net.body[0].weight.copy_(table.T)
        net.body[0].bias.zero_()


def tabular_agent(
    pi_logits: np.ndarray,
    beta_logits: np.ndarray,
    q: np.ndarray,
    omega_logits: np.ndarray | None = None,
    **kwargs,
) -> OptionAgent:
    """Agent over one-hot states with exactly the given tables (categorical actions)."""
    n_states, n_options, n_actions = pi_logits.shape
    agent = build_option_agent(
        n_states,
        Categorical(n_actions),
        n_options,
        hidden=(),
        parameterisation="per_option_heads",
        **kwargs,
    )
    set_option_table(agent.policy[0].module, torch.as_tensor(pi_logits, dtype=torch.float32))
    set_option_table(
        agent.termination.module.net,
        torch.as_tensor(beta_logits, dtype=torch.float32).unsqueeze(-1),
    )
    set_state_table(agent.critic.module, torch.as_tensor(q, dtype=torch.float32))
    if omega_logits is not None:
        set_state_table(
            agent.option_policy.module, torch.as_tensor(omega_logits, dtype=torch.float32)
        )
    return agent


def one_hot(states, n_states: int) -> torch.Tensor:
    return torch.nn.functional.one_hot(torch.as_tensor(states), n_states).float()


def test_tabular_agent_reproduces_its_tables():
    rng = np.random.default_rng(0)
    pi, beta, q, omega = (
        rng.normal(size=(3, 2, 4)),
        rng.normal(size=(3, 2)),
        rng.normal(size=(3, 2)),
        rng.normal(size=(3, 2)),
    )
    agent = tabular_agent(pi, beta, q, omega)
    obs = one_hot([0, 2, 1], 3)
    option = torch.tensor([1, 0, 1])
    logits = agent.policy[0].module(obs, option)
    np.testing.assert_allclose(logits.detach(), pi[[0, 2, 1], [1, 0, 1]], rtol=1e-6)
    np.testing.assert_allclose(
        agent.termination.prob([obs], option).detach(),
        1 / (1 + np.exp(-beta[[0, 2, 1], [1, 0, 1]])),
        rtol=1e-6,
    )
    np.testing.assert_allclose(agent.critic.values([obs]).detach(), q[[0, 2, 1]], rtol=1e-6)
    np.testing.assert_allclose(
        agent.option_policy.dist([obs]).logits.detach(),
        omega[[0, 2, 1]] - np.log(np.exp(omega[[0, 2, 1]]).sum(-1, keepdims=True)),
        rtol=1e-5,
    )
