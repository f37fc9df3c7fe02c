"""PPOCLoss: every term against hand-computed values, gradient routing, known pitfalls,
frozen parts, and the exact reduction to TorchRL's ClipPPOLoss with a single option."""

import numpy as np
import pytest
import torch
from option_batches import policy_and_critic_gradients, single_option_batch, torchrl_clip_ppo
from tensordict import TensorDict
from test_modules_tabular import one_hot, tabular_agent
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl.modules import PART_NAMES, build_option_agent
from optionrl.objectives import OptionGAE, PPOCLoss

S, K, A = 3, 2, 3
STATES = np.array([0, 1, 2, 2, 1])
PREV = np.array([0, 0, 1, 1, 0])
OPTION = np.array([0, 1, 1, 0, 0])
IS_INIT = np.array([True, False, False, False, False])
TERMINATION = np.array([False, True, False, True, False])
ACTIONS = np.array([2, 0, 1, 1, 2])
ADVANTAGE = np.array([1.0, -2.0, 0.5, 3.0, -0.7])
OPTION_ADVANTAGE = np.array([0.5, -1.0, 2.0, 0.3, 1.1])
VALUE_TARGET = np.array([0.2, -1.5, 3.0, 0.1, 2.5])
# behaviour log-probs = current log-prob + offset, so the ratios are exp(-offset)
ACTION_OFFSET = np.array([0.0, 0.5, -0.5, 0.1, -0.15])
OPTION_OFFSET = np.array([0.2, 0.0, -0.3, 0.0, 0.4])


def _softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def _sigmoid(x):
    return 1 / (1 + np.exp(-x))


def _tables(seed=0):
    rng = np.random.default_rng(seed)
    return (
        rng.normal(size=(S, K, A)),
        rng.normal(size=(S, K)),
        rng.normal(size=(S, K)),
        rng.normal(size=(S, K)),
    )


def _batch(tables) -> TensorDict:
    pi, _, _, omega = tables
    log_pi = np.log(_softmax(pi))[STATES, OPTION, ACTIONS]
    log_omega = np.log(_softmax(omega))[STATES, OPTION]
    f32 = torch.float32
    return TensorDict(
        {
            "observation": one_hot(STATES, S),
            "prev_option": torch.as_tensor(PREV),
            "option": torch.as_tensor(OPTION),
            "is_init": torch.as_tensor(IS_INIT).unsqueeze(-1),
            "termination": torch.as_tensor(TERMINATION),
            "action": torch.as_tensor(ACTIONS),
            "action_log_prob": torch.as_tensor(log_pi + ACTION_OFFSET, dtype=f32),
            "option_log_prob": torch.as_tensor(log_omega + OPTION_OFFSET, dtype=f32),
            "advantage": torch.as_tensor(ADVANTAGE, dtype=f32).unsqueeze(-1),
            "option_advantage": torch.as_tensor(OPTION_ADVANTAGE, dtype=f32).unsqueeze(-1),
            "value_target": torch.as_tensor(VALUE_TARGET, dtype=f32).unsqueeze(-1),
        },
        batch_size=[len(STATES)],
    )


def _clip_loss(ratio, adv, eps):
    return -np.minimum(ratio * adv, np.clip(ratio, 1 - eps, 1 + eps) * adv)


def _entropy(p):
    return -(p * np.log(p)).sum(-1)


COEFFS = dict(
    clip_epsilon=0.2,
    entropy_coeff=0.03,
    option_entropy_coeff=0.07,
    critic_coeff=0.5,
    termination_coeff=2.0,
    option_policy_coeff=1.5,
    termination_margin=0.1,
    normalize_advantage=False,  # the hand computations use the raw advantage
)


@pytest.mark.parametrize("loss_critic_type", ["l2", "smooth_l1"])
def test_every_ppoc_term_matches_hand_computation(loss_critic_type):
    tables = _tables()
    pi, beta_logits, q, omega = tables
    loss = PPOCLoss(tabular_agent(*tables), loss_critic_type=loss_critic_type, **COEFFS)
    out = loss(_batch(tables))
    c = COEFFS
    eps = c["clip_epsilon"]

    ratio = np.exp(-ACTION_OFFSET)
    expected_objective = _clip_loss(ratio, ADVANTAGE, eps).mean()
    expected_entropy = -c["entropy_coeff"] * _entropy(_softmax(pi[STATES, OPTION])).mean()
    err = q[STATES, OPTION] - VALUE_TARGET
    dist = (
        err**2 if loss_critic_type == "l2" else np.where(abs(err) < 1, 0.5 * err**2, abs(err) - 0.5)
    )
    expected_critic = c["critic_coeff"] * dist.mean()
    pi_omega = _softmax(omega)
    v = (pi_omega * q).sum(-1)
    beta = _sigmoid(beta_logits[STATES, PREV])
    term = beta * (q[STATES, PREV] - v[STATES] + c["termination_margin"])
    expected_termination = c["termination_coeff"] * term[~IS_INIT].mean()
    switch = IS_INIT | TERMINATION
    omega_loss = _clip_loss(np.exp(-OPTION_OFFSET), OPTION_ADVANTAGE, eps)
    expected_option_policy = c["option_policy_coeff"] * omega_loss[switch].mean()
    expected_option_entropy = -c["option_entropy_coeff"] * _entropy(pi_omega[STATES])[switch].mean()

    for key, expected in [
        ("loss_objective", expected_objective),
        ("loss_entropy", expected_entropy),
        ("loss_critic", expected_critic),
        ("loss_termination", expected_termination),
        ("loss_option_policy", expected_option_policy),
        ("loss_option_entropy", expected_option_entropy),
    ]:
        np.testing.assert_allclose(out[key].item(), expected, rtol=1e-5, err_msg=key)


def test_option_policy_all_steps_and_unclipped_variant():
    tables = _tables(1)
    _, _, _, omega = tables
    loss = PPOCLoss(
        tabular_agent(*tables), option_policy_steps="all", clip_option_policy=False, **COEFFS
    )
    out = loss(_batch(tables))
    log_omega = np.log(_softmax(omega))[STATES, OPTION]
    expected = COEFFS["option_policy_coeff"] * (-log_omega * OPTION_ADVANTAGE).mean()
    np.testing.assert_allclose(out["loss_option_policy"].item(), expected, rtol=1e-5)


def test_termination_gradient_uses_s_t_and_previous_option():
    """d loss / d beta_logit[s, w] = c/N sum_{t: s_t=s, w_{t-1}=w, not init} b(1-b)(A + xi)."""
    tables = _tables(2)
    _, beta_logits, q, omega = tables
    agent = tabular_agent(*tables)
    out = PPOCLoss(agent, **COEFFS)(_batch(tables))
    out["loss_termination"].backward()
    v = (_softmax(omega) * q).sum(-1)
    expected = np.zeros((S, K))
    valid = ~IS_INIT
    for t in np.flatnonzero(valid):
        s, w = STATES[t], PREV[t]
        b = _sigmoid(beta_logits[s, w])
        expected[s, w] += b * (1 - b) * (q[s, w] - v[s] + COEFFS["termination_margin"])
    expected *= COEFFS["termination_coeff"] / valid.sum()
    weight_grad = agent.termination.module.net.heads.weight.grad  # [K, S] for out_dim=1
    np.testing.assert_allclose(weight_grad.T.numpy(), expected, rtol=1e-5, atol=1e-7)


def test_option_policy_term_uses_every_sample_of_the_minibatch():
    """Pitfall: using only the first sample. Changing the last switch sample must matter."""
    tables = _tables(3)
    agent = tabular_agent(*tables)
    loss = PPOCLoss(agent, **COEFFS)
    batch = _batch(tables)
    base = loss(batch)["loss_option_policy"]
    last_switch = int(np.flatnonzero(IS_INIT | TERMINATION)[-1])
    batch["option_advantage"][last_switch] += 5.0
    assert not torch.isclose(loss(batch)["loss_option_policy"], base)
    # and the gradient reaches the option-policy logits of that sample's state
    agent.zero_grad()
    loss(batch)["loss_option_policy"].backward()
    grad = agent.option_policy.module.body[0].weight.grad  # [K, S]
    assert grad[:, STATES[last_switch]].abs().sum() > 0


TERM_TO_PART = {
    "loss_objective": "intra_option_policy",
    "loss_entropy": "intra_option_policy",
    "loss_critic": "critic",
    "loss_termination": "termination",
    "loss_option_policy": "option_policy",
    "loss_option_entropy": "option_policy",
}


def _mlp_batch(agent, n=32, obs_dim=4):
    torch.manual_seed(0)
    td = TensorDict(
        {
            "observation": torch.randn(n, obs_dim),
            "prev_option": torch.randint(0, agent.n_options, (n,)),
            "is_init": torch.rand(n, 1) < 0.2,
        },
        batch_size=[n],
    )
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        agent.executor(td)
    td["advantage"] = torch.randn(n, 1)
    td["option_advantage"] = torch.randn(n, 1)
    td["value_target"] = torch.randn(n, 1)
    td["termination"][:4] = True  # make sure switch steps exist
    return td.exclude("next")


@pytest.mark.parametrize("term", list(TERM_TO_PART))
def test_each_term_moves_only_its_part(term):
    torch.manual_seed(0)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16, 16))
    out = PPOCLoss(agent, **COEFFS)(_mlp_batch(agent))
    out[term].backward()
    for part in PART_NAMES:
        grads = [p.grad for p in agent.parameters_of(part)]
        moved = any(g is not None and g.abs().sum() > 0 for g in grads)
        assert moved == (part == TERM_TO_PART[term]), (term, part)


def test_frozen_parts_get_no_gradient_and_do_not_change():
    torch.manual_seed(0)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16, 16))
    agent.set_trainable("termination", False)
    agent.set_trainable("option_policy", False)
    frozen = {
        name: [p.detach().clone() for p in agent.parameters_of(name)]
        for name in ("termination", "option_policy")
    }
    before = [p.detach().clone() for p in agent.parameters_of("critic")]
    optim = torch.optim.Adam(agent.parameters(), lr=1e-2)
    out = PPOCLoss(agent, **COEFFS)(_mlp_batch(agent))
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    optim.step()
    for name, old in frozen.items():
        for p, p0 in zip(agent.parameters_of(name), old, strict=True):
            assert p.grad is None
            assert torch.equal(p, p0)
    critic_now = list(agent.parameters_of("critic"))
    assert any(not torch.equal(p, p0) for p, p0 in zip(critic_now, before, strict=True))
    agent.set_trainable("termination", True)
    assert all(p.requires_grad for p in agent.parameters_of("termination"))


def _single_option_setup(distribution, seed=0):
    agent, td = single_option_batch(distribution, seed)
    td["option_advantage"] = torch.zeros(td.shape[0], 1)
    return agent, td


@pytest.mark.parametrize("normalize_advantage", [False, True])
@pytest.mark.parametrize("distribution", ["normal", "categorical", "tanh_normal"])
def test_single_option_ppoc_equals_torchrl_clip_ppo(distribution, normalize_advantage):
    """K = 1, margin 0: PPOC's objective, entropy and critic terms are ClipPPOLoss's and the
    option terms vanish, so total losses and gradients agree to float precision."""
    agent, td = _single_option_setup(distribution)
    entropy = distribution != "tanh_normal"  # TanhNormal entropy is a random MC estimate
    ours = PPOCLoss(
        agent,
        clip_epsilon=0.2,
        entropy_coeff=0.01 if entropy else 0.0,
        critic_coeff=1.0,
        termination_margin=0.0,
        normalize_advantage=normalize_advantage,
    )
    theirs = torchrl_clip_ppo(agent, entropy, normalize_advantage)
    out_ours, out_theirs = ours(td), theirs(td)
    keys = ["loss_objective", "loss_critic"] + (["loss_entropy"] if entropy else [])
    for key in keys:
        torch.testing.assert_close(out_ours[key], out_theirs[key], rtol=1e-6, atol=1e-7)
    for key in ["loss_termination", "loss_option_policy", "loss_option_entropy"]:
        assert out_ours[key].abs().item() < 1e-7, key

    grads = policy_and_critic_gradients
    for g_ours, g_theirs in zip(grads(agent, ours(td)), grads(agent, theirs(td)), strict=True):
        torch.testing.assert_close(g_ours, g_theirs, rtol=1e-5, atol=1e-7)


def test_ppoc_computes_advantage_when_missing_and_validates_arguments():
    torch.manual_seed(0)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, hidden=(8,))
    td = _mlp_batch(agent, n=6).exclude("advantage", "value_target", "option_advantage")
    td = td.unsqueeze(0)  # [B=1, T=6]
    td["next"] = TensorDict(
        {
            "observation": torch.randn(1, 6, 4),
            "reward": torch.randn(1, 6, 1),
            "done": torch.zeros(1, 6, 1, dtype=torch.bool),
            "terminated": torch.zeros(1, 6, 1, dtype=torch.bool),
        },
        batch_size=[1, 6],
    )
    loss = PPOCLoss(agent).make_value_estimator(gamma=0.9, lmbda=0.9)
    out = loss(td)
    assert torch.isfinite(out["loss_objective"])
    with pytest.raises(TypeError, match=r"make_value_estimator\(gamma=\.\.\., lmbda=\.\.\.\)"):
        PPOCLoss(agent, gamma=0.9, lmbda=0.9)
    with pytest.raises(ValueError, match="clip_epsilon"):
        PPOCLoss(agent, clip_epsilon=1.5)
    with pytest.raises(ValueError, match="option_policy_steps"):
        PPOCLoss(agent, option_policy_steps="sometimes")
    with pytest.raises(ValueError, match="not both"):
        PPOCLoss(agent, critic=agent.critic)
    eps_agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, option_policy="epsilon_greedy")
    with pytest.raises(ValueError, match="OptionCriticLoss"):
        PPOCLoss(eps_agent)
    with pytest.raises(KeyError, match="termination"):
        PPOCLoss(agent)(_mlp_batch(agent).exclude("termination"))


def test_set_keys_renames_inputs_and_reaches_the_value_estimator():
    tables = _tables(6)
    loss = PPOCLoss(tabular_agent(*tables), **COEFFS)
    expected = loss(_batch(tables))
    renamed = _batch(tables).rename_key_("option_advantage", "adv_omega")
    renamed.rename_key_("termination", "switched")
    loss.set_keys(option_advantage="adv_omega", termination="switched")
    out = loss(renamed)
    torch.testing.assert_close(out["loss_option_policy"], expected["loss_option_policy"])
    loss.make_value_estimator(gamma=0.5)
    assert loss.value_estimator.gamma == 0.5
    assert loss.value_estimator.behaviour is loss.behaviour is not None
    assert loss.value_estimator.tensor_keys.option_advantage == "adv_omega"
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(optoin="w")


def test_value_terms_are_built_once_and_shared_with_the_estimator():
    from optionrl.objectives.value import OptionValueTerms

    agent = tabular_agent(*_tables(7))
    loss = PPOCLoss(agent, **COEFFS)
    assert (loss.value_estimator.gamma, loss.value_estimator.lmbda) == (0.99, 0.95)
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    built = [m for m in loss.modules() if isinstance(m, OptionValueTerms)]
    assert built == [loss.values] and loss.value_estimator.terms is loss.values
    with pytest.raises(ValueError, match="value_terms"):
        OptionGAE(gamma=0.9, lmbda=0.9, critic=agent.policy, value_terms=loss.values)
