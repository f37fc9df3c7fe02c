"""DEOC's diversity and TDEOC's termination objective (optionrl/objectives/diversity.py): the
diversity against an independent computation, the termination term by hand, off = today's loss."""

import pytest
import torch
from option_batches import acted_batch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical

from optionrl import OptionCriticLoss, PPOCLoss, build_option_agent
from optionrl.objectives.diversity import option_diversity


def _probs(agent, observation, option):
    td = TensorDict(
        observation=observation,
        option=torch.full((len(observation),), option),
        batch_size=[len(observation)],
    )
    return agent.policy.get_dist(td).probs


def test_categorical_diversity_is_the_mean_symmetric_kl_over_option_pairs():
    torch.manual_seed(0)
    agent = build_option_agent(4, Categorical(5), 3, hidden=(16,))
    observation = torch.randn(7, 4)
    with torch.no_grad():
        probs = [_probs(agent, observation, w) for w in range(3)]

    def kl(p, q):  # sum_a p(a) log(p(a) / q(a)), written out
        return (p * (p / q).log()).sum(-1)

    pairs = [(0, 1), (0, 2), (1, 2)]
    expected = sum(0.5 * (kl(probs[i], probs[j]) + kl(probs[j], probs[i])) for i, j in pairs) / 3
    diversity = option_diversity(agent.policy, TensorDict(observation=observation, batch_size=[7]))
    assert torch.allclose(diversity, expected, atol=1e-6)
    assert not diversity.requires_grad  # held constant by the objectives


def test_tanh_normal_diversity_is_the_kl_of_the_base_normals():
    torch.manual_seed(1)
    agent = build_option_agent(4, Bounded(-1.0, 1.0, shape=(2,)), 2, hidden=(16,))
    observation = torch.randn(5, 4)
    dists = []
    for w in (0, 1):
        td = TensorDict(observation=observation, option=torch.full((5,), w), batch_size=[5])
        base = agent.policy.get_dist(td).base_dist.base_dist  # Independent(Normal) -> Normal
        dists.append((base.loc.detach(), base.scale.detach()))
    (m0, s0), (m1, s1) = dists

    def kl(ma, sa, mb, sb):  # KL(N(ma, sa) || N(mb, sb)) per dim, summed over the 2 dims
        return ((sb / sa).log() + (sa**2 + (ma - mb) ** 2) / (2 * sb**2) - 0.5).sum(-1)

    expected = 0.5 * (kl(m0, s0, m1, s1) + kl(m1, s1, m0, s0))
    diversity = option_diversity(agent.policy, TensorDict(observation=observation, batch_size=[5]))
    assert torch.allclose(diversity, expected, atol=1e-5)


def test_one_option_has_no_diversity():
    agent = build_option_agent(4, Categorical(3), 1, hidden=(8,))
    td = TensorDict(observation=torch.randn(3, 4), batch_size=[3])
    assert torch.equal(option_diversity(agent.policy, td), torch.zeros(3))


def _batch(agent):
    return acted_batch(agent, obs_dim=4, n=40, seed=3)


@pytest.mark.parametrize("loss_class", [PPOCLoss, OptionCriticLoss])
def test_tdeoc_termination_term_by_hand_and_it_trains_the_termination_only(loss_class):
    torch.manual_seed(2)
    option_policy = "softmax" if loss_class is PPOCLoss else "epsilon_greedy"
    agent = build_option_agent(4, Categorical(5), 3, hidden=(16,), option_policy=option_policy)
    td = _batch(agent)
    loss = loss_class(agent, termination_objective="diversity", termination_coeff=2.0)
    out = loss(td)
    is_init = td["is_init"].squeeze(-1)
    prev = td["prev_option"].masked_fill(is_init, 0)
    with torch.no_grad():
        beta = agent.termination.prob([td["observation"]], prev)
    d = option_diversity(agent.policy, td)
    d_hat = (d[~is_init] - d[~is_init].mean()) / d[~is_init].std()
    expected = -2.0 * (beta[~is_init] * d_hat).mean()
    assert out["loss_termination"].item() == pytest.approx(expected.item(), rel=1e-5)
    assert out["option_diversity"].item() == pytest.approx(d.mean().item(), rel=1e-6)
    agent.zero_grad()
    out["loss_termination"].backward()
    assert any(p.grad.abs().max() > 0 for p in agent.parameters_of("termination"))
    for part in ("intra_option_policy", "critic"):
        assert all(p.grad is None or p.grad.abs().max() == 0 for p in agent.parameters_of(part))


def test_the_advantage_objective_is_todays_loss_exactly():
    torch.manual_seed(2)
    agent = build_option_agent(4, Categorical(5), 3, hidden=(16,))
    td = _batch(agent)
    default, explicit = (
        PPOCLoss(agent)(td.clone()),
        PPOCLoss(agent, termination_objective="advantage")(td.clone()),
    )
    assert set(default.keys()) == set(explicit.keys()) and "option_diversity" not in default.keys()
    for key in default.keys():
        assert torch.equal(default[key], explicit[key]), key
    with pytest.raises(ValueError, match="termination_objective must be one of"):
        PPOCLoss(agent, termination_objective="novelty")


def test_moc_refuses_the_diversity_objective():
    from optionrl import MOCLoss

    agent = build_option_agent(4, Categorical(5), 3, hidden=(8,))
    with pytest.raises(ValueError, match="MOCLoss updates every option's termination"):
        MOCLoss(agent, termination_objective="diversity")
