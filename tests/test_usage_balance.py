"""The usage-balance regulariser: c_bal KL(u_bar || uniform) with u_bar = mean_t pi_Omega(. | s_t),
by hand; it trains pi_Omega only; c_bal = 0 is today's loss exactly (PPOC, MOC, DAC)."""

import math

import pytest
import torch
from option_batches import acted_batch, moc_input
from torchrl.data import Bounded

from optionrl import DACLoss, MOCLoss, OptionCriticLoss, PPOCLoss, build_option_agent
from optionrl.objectives.terms import usage_balance

COEFF = 0.5


def test_usage_balance_by_hand():
    probs = torch.tensor([[0.7, 0.2, 0.1], [0.5, 0.3, 0.2]])
    u = [0.6, 0.25, 0.15]
    expected = sum(x * math.log(3 * x) for x in u)
    assert usage_balance(probs).item() == pytest.approx(expected, rel=1e-6)
    assert usage_balance(torch.full((4, 3), 1 / 3)).item() == pytest.approx(0.0, abs=1e-7)
    one = torch.tensor([[1.0, 0.0, 0.0]] * 2)
    assert usage_balance(one).item() == pytest.approx(math.log(3), rel=1e-6)
    # [*B, T, K]: the mean runs over every batch dim
    assert usage_balance(probs.reshape(1, 2, 3)).item() == pytest.approx(expected, rel=1e-6)


def _batch(agent):
    return acted_batch(agent, obs_dim=5, n=48, seed=0)


@pytest.fixture
def agent():
    torch.manual_seed(1)
    return build_option_agent(5, Bounded(-1.0, 1.0, shape=(2,)), 3, hidden=(16,))


@pytest.mark.parametrize("loss_class", [PPOCLoss, DACLoss])
def test_the_term_is_c_kl_of_pi_omegas_marginal_and_trains_pi_omega_only(agent, loss_class):
    td = _batch(agent)
    out = loss_class(agent, option_balance_coeff=COEFF)(td)
    with torch.no_grad():
        probs = agent.option_policy.dist([td["observation"]], None).probs
    u = probs.mean(0)
    expected = COEFF * float((u * (3 * u).log()).sum())
    assert out["loss_option_balance"].item() == pytest.approx(expected, rel=1e-5)
    assert out["option_usage_kl"].item() == pytest.approx(expected / COEFF, rel=1e-5)
    agent.zero_grad()
    out["loss_option_balance"].backward()
    for part in ("intra_option_policy", "termination", "critic"):
        grads = [p.grad for p in agent.parameters_of(part) if p.grad is not None]
        assert all(g.abs().max() == 0 for g in grads), part
    assert any(p.grad.abs().max() > 0 for p in agent.parameters_of("option_policy"))


def test_moc_adds_the_same_term(agent):
    loss = MOCLoss(agent, eta=0.5, option_balance_coeff=COEFF)
    loss.make_value_estimator(gamma=0.9, lmbda=0.9)
    td = moc_input(agent, obs_dim=5, n=48, seed=0)
    out = loss(td)
    with torch.no_grad():
        probs = agent.option_policy.dist([td["observation"]], None).probs
    assert out["option_usage_kl"].item() == pytest.approx(usage_balance(probs).item(), rel=1e-5)


@pytest.mark.parametrize("loss_class", [PPOCLoss, DACLoss])
def test_off_is_todays_loss_exactly(agent, loss_class):
    td = _batch(agent)
    torch.manual_seed(2)  # (the tanh-normal entropy is a one-sample estimate)
    default = loss_class(agent)(td.clone())
    torch.manual_seed(2)
    off = loss_class(agent, option_balance_coeff=0.0)(td.clone())
    assert set(off.keys()) == set(default.keys())
    assert "loss_option_balance" not in off.keys()
    for key in default.keys():
        assert torch.equal(off[key], default[key]), key


def test_option_critic_has_no_trainable_policy_over_options_to_balance():
    agent = build_option_agent(
        5, Bounded(-1.0, 1.0, shape=(2,)), 3, hidden=(16,), option_policy="epsilon_greedy"
    )
    with pytest.raises(TypeError, match="option_balance_coeff"):
        OptionCriticLoss(agent, option_balance_coeff=0.1)


def test_a_negative_coefficient_is_refused(agent):
    with pytest.raises(ValueError, match="option_balance_coeff must be >= 0"):
        PPOCLoss(agent, option_balance_coeff=-1.0)
