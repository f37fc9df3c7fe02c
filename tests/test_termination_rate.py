"""The termination-rate penalty, optionrl's own remedy against dithering and never-ending options:
c_rate (beta_bar - 1/D)^2 with beta_bar = mean_{t: not is_init} beta(s_t, w_{t-1}), by hand; it
trains the termination head only; c_rate = 0 is today's loss exactly (PPOC, OC, MOC)."""

import pytest
import torch
from option_batches import acted_batch, moc_input
from torchrl.data import Bounded

from optionrl import DACLoss, MOCLoss, OptionCriticLoss, PPOCLoss, build_option_agent
from optionrl.objectives.terms import termination_rate_penalty

COEFF, D = 0.7, 4.0


def test_the_penalty_by_hand():
    assert termination_rate_penalty(torch.tensor(0.25), 4.0).item() == 0.0
    assert termination_rate_penalty(torch.tensor(0.75), 4.0).item() == pytest.approx(0.25)
    assert termination_rate_penalty(torch.tensor(0.0), 10.0).item() == pytest.approx(0.01)
    rate = torch.tensor(0.5, requires_grad=True)
    termination_rate_penalty(rate, 4.0).backward()
    assert rate.grad.item() == pytest.approx(2 * (0.5 - 0.25))  # d/dx (x - 1/D)^2


def agent_for(loss_class=PPOCLoss):
    """A 3-option agent with the policy over options ``loss_class`` trains: softmax, or
    epsilon-greedy for option-critic."""
    torch.manual_seed(1)
    option_policy = "epsilon_greedy" if loss_class is OptionCriticLoss else "softmax"
    return build_option_agent(
        5, Bounded(-1.0, 1.0, shape=(2,)), 3, hidden=(16,), option_policy=option_policy
    )


@pytest.fixture
def agent():
    return agent_for()


@pytest.mark.parametrize("loss_class", [PPOCLoss, OptionCriticLoss])
def test_the_term_is_c_times_the_squared_gap_and_trains_the_termination_only(loss_class):
    agent = agent_for(loss_class)
    td = acted_batch(agent, obs_dim=5, n=48, seed=0)
    loss = loss_class(agent, termination_rate_coeff=COEFF, target_duration=D)
    out = loss(td)
    is_init = td["is_init"].reshape(-1)
    prev = td["prev_option"].reshape(-1).masked_fill(is_init, 0)
    with torch.no_grad():
        beta = loss.values.beta(td, prev).reshape(-1)
    beta_bar = beta[~is_init].mean().item()
    assert 0 < (~is_init).sum() < len(is_init)  # the mask matters in this batch
    expected = COEFF * (beta_bar - 1 / D) ** 2
    assert out["loss_termination_rate"].item() == pytest.approx(expected, rel=1e-5)
    assert out["termination_prob"].item() == pytest.approx(beta_bar, rel=1e-5)
    agent.zero_grad()
    out["loss_termination_rate"].backward()
    for part in ("intra_option_policy", "option_policy", "critic"):
        grads = [p.grad for p in agent.parameters_of(part) if p.grad is not None]
        assert all(g.abs().max() == 0 for g in grads), part
    assert any(p.grad.abs().max() > 0 for p in agent.parameters_of("termination"))


def test_moc_penalises_its_posterior_weighted_termination(agent):
    loss = MOCLoss(agent, eta=0.5, termination_rate_coeff=COEFF, target_duration=D)
    loss.make_value_estimator(gamma=0.9, lmbda=0.9)
    out = loss(moc_input(agent, obs_dim=5, n=48, seed=0))
    rate = out["termination_prob"].item()  # MOC's acting rate: the posterior-weighted beta
    assert out["loss_termination_rate"].item() == pytest.approx(
        COEFF * (rate - 1 / D) ** 2, rel=1e-5
    )


@pytest.mark.parametrize("loss_class", [PPOCLoss, OptionCriticLoss])
def test_off_is_todays_loss_exactly(loss_class):
    agent = agent_for(loss_class)
    td = acted_batch(agent, obs_dim=5, n=48, seed=0)
    torch.manual_seed(2)  # (the tanh-normal entropy is a one-sample estimate)
    default = loss_class(agent)(td.clone())
    torch.manual_seed(2)
    off = loss_class(agent, termination_rate_coeff=0.0, target_duration=3.0)(td.clone())
    assert set(off.keys()) == set(default.keys())
    assert "loss_termination_rate" not in off.keys()
    for key in default.keys():
        assert torch.equal(off[key], default[key]), key


def test_dac_has_no_termination_term_to_regulate(agent):
    with pytest.raises(TypeError, match="termination_rate_coeff"):
        DACLoss(agent, termination_rate_coeff=0.1)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"termination_rate_coeff": -1.0}, "termination_rate_coeff must be >= 0"),
        ({"target_duration": 0.5}, "target_duration must be >= 1"),
    ],
)
def test_bad_values_are_refused(agent, kwargs, message):
    with pytest.raises(ValueError, match=message):
        PPOCLoss(agent, **kwargs)
