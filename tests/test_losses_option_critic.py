"""OptionCriticLoss (A2OC form): hand-computed terms and gradient routing."""

import numpy as np
import pytest
import torch
from test_losses import (
    ACTIONS,
    ADVANTAGE,
    IS_INIT,
    OPTION,
    PREV,
    STATES,
    VALUE_TARGET,
    _batch,
    _entropy,
    _sigmoid,
    _softmax,
    _tables,
)
from test_modules_tabular import tabular_agent
from torchrl.data import Bounded

from optionrl.modules import PART_NAMES, build_option_agent
from optionrl.objectives import OptionCriticLoss

COEFFS = dict(entropy_coeff=0.02, critic_coeff=0.5, termination_coeff=1.5, termination_margin=0.05)


@pytest.mark.parametrize("state_value", ["max", "policy"])
def test_option_critic_terms_match_hand_computation(state_value):
    tables = _tables(4)
    pi, beta_logits, q, omega = tables
    agent = tabular_agent(*tables)
    out = OptionCriticLoss(agent, state_value=state_value, **COEFFS)(_batch(tables))
    probs = _softmax(pi[STATES, OPTION])
    log_pi = np.log(probs[np.arange(len(STATES)), ACTIONS])
    v = q.max(-1) if state_value == "max" else (_softmax(omega) * q).sum(-1)
    beta = _sigmoid(beta_logits[STATES, PREV])
    termination = beta * (q[STATES, PREV] - v[STATES] + COEFFS["termination_margin"])
    expected = {
        "loss_objective": (-log_pi * ADVANTAGE).mean(),
        "loss_entropy": -COEFFS["entropy_coeff"] * _entropy(probs).mean(),
        "loss_critic": COEFFS["critic_coeff"] * ((q[STATES, OPTION] - VALUE_TARGET) ** 2).mean(),
        "loss_termination": COEFFS["termination_coeff"] * termination[~IS_INIT].mean(),
    }
    assert sorted(k for k in out.keys() if k.startswith("loss_")) == sorted(expected)
    for key, value in expected.items():
        np.testing.assert_allclose(out[key].item(), value, rtol=1e-5, err_msg=key)


TERM_TO_PART = {
    "loss_objective": "intra_option_policy",
    "loss_entropy": "intra_option_policy",
    "loss_critic": "critic",
    "loss_termination": "termination",
}


@pytest.mark.parametrize("term", list(TERM_TO_PART))
def test_option_critic_terms_move_only_their_part(term):
    torch.manual_seed(0)
    agent = build_option_agent(
        3, Bounded(-1, 1, shape=(2,)), 2, hidden=(16,), option_policy="epsilon_greedy"
    )
    tables = _tables(5)
    batch = _batch(tables)
    batch["action"] = torch.rand(len(STATES), 2) * 1.8 - 0.9
    OptionCriticLoss(agent, **COEFFS)(batch)[term].backward()
    for part in PART_NAMES:
        moved = any(
            p.grad is not None and p.grad.abs().sum() > 0 for p in agent.parameters_of(part)
        )
        assert moved == (part == TERM_TO_PART[term]), (term, part)


def test_gamma_and_lmbda_go_to_make_value_estimator_only():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, hidden=(8,))
    for kwargs in (dict(gamma=0.9), dict(lmbda=1.0), dict(gamma=0.9, lmbda=1.0)):
        with pytest.raises(TypeError, match=r"loss\.make_value_estimator\(gamma=\.\.\."):
            OptionCriticLoss(agent, **kwargs)
    loss = OptionCriticLoss(agent)
    # the default estimator (built on first use) keeps A2OC's n-step returns
    assert (loss.value_estimator.gamma, loss.value_estimator.lmbda) == (0.99, 1.0)
    assert loss.value_estimator.state_value == "policy"  # the loss's rule
    loss.make_value_estimator(gamma=0.9, state_value="max")
    assert (loss.value_estimator.gamma, loss.value_estimator.lmbda) == (0.9, 1.0)
    # one OptionValueTerms per loss, shared by the estimator whatever its V(s) rule
    assert loss.value_estimator.terms is loss.values
    assert loss.state_value == "policy" and loss.value_estimator.state_value == "max"
