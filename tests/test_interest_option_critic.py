"""Interest-option-critic: pi_{I,Omega} and the interest gradient against hand computations, the
exact reduction to PPOC / option-critic with equal interests, sampling by the executor, and
batched Pendulum rollouts with both network layouts."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from test_losses import (
    ACTION_OFFSET,
    ACTIONS,
    ADVANTAGE,
    COEFFS,
    IS_INIT,
    OPTION,
    OPTION_ADVANTAGE,
    OPTION_OFFSET,
    PREV,
    STATES,
    TERMINATION,
    VALUE_TARGET,
    _batch,
    _clip_loss,
    _entropy,
    _mlp_batch,
    _sigmoid,
    _softmax,
    _tables,
)
from test_modules_tabular import one_hot, set_state_table, tabular_agent
from test_value import A, K, S, _as_tensordict, _reference, _rollout
from torch import nn
from torchrl.data import Bounded
from torchrl.envs import GymEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl import make_option_transforms
from optionrl.modules import (
    PART_NAMES,
    EpsilonGreedyOptionPolicy,
    ObservationMLP,
    OptionAgent,
    OptionConditionedMLP,
    build_option_agent,
)
from optionrl.modules.interest import (
    InterestEpsilonGreedyOptionPolicy,
    InterestFunction,
    InterestPolicyOverOptions,
    with_interest,
)
from optionrl.objectives import OptionCriticLoss, PPOCLoss
from optionrl.objectives.ioc import InterestOptionCriticLoss, InterestPPOCLoss

INTEREST_LAYOUTS = ["observation", "shared", "per_option_heads"]


def _interest(obs_dim, n_options, layout, hidden=(8,)) -> InterestFunction:
    if layout == "observation":
        net = ObservationMLP(obs_dim, n_options, hidden=hidden)
    else:
        net = OptionConditionedMLP(obs_dim, n_options, 1, hidden=hidden, parameterisation=layout)
    return InterestFunction(net, n_options)


def _set_constant_interest(interest: InterestFunction, value) -> None:
    """I_w(s) = value (or value[w]): zero the last layer's weights, bias = logit(value)."""
    last = [m for m in interest.net.modules() if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.logit(torch.as_tensor(value, dtype=torch.float32)))


def _with_interest(agent: OptionAgent, interest: InterestFunction) -> OptionAgent:
    policy = with_interest(agent.option_policy, interest)
    return OptionAgent(agent.policy, agent.termination, policy, agent.critic)


def _tabular_interest(u_table: np.ndarray) -> InterestFunction:
    """I(s) = sigmoid(u_table[s]) for one-hot states."""
    n_states, n_options = u_table.shape
    interest = InterestFunction(ObservationMLP(n_states, n_options, hidden=()), n_options)
    set_state_table(interest.net, torch.as_tensor(u_table, dtype=torch.float32))
    return interest


def _weighted(pi_omega: np.ndarray, interest: np.ndarray) -> np.ndarray:
    """The paper's equation: I_w pi_Omega(w) / sum_w' I_w' pi_Omega(w')."""
    weighted = interest * pi_omega
    return weighted / weighted.sum(-1, keepdims=True)


def _grads(loss_fn, params):
    for p in params:
        p.grad = None
    loss_fn().backward()
    return [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]


# ------------------------------------------------------------------ pi_{I,Omega} by hand
def test_softmax_interest_policy_matches_plain_arithmetic():
    g, u = [0.0, 1.0, -0.5], [2.0, -1.0, 0.3]
    z = sum(math.exp(x) for x in g)
    pi_omega = [math.exp(x) / z for x in g]
    interest = [1 / (1 + math.exp(-x)) for x in u]
    norm = sum(i * p for i, p in zip(interest, pi_omega, strict=True))
    expected = [i * p / norm for i, p in zip(interest, pi_omega, strict=True)]

    policy = InterestPolicyOverOptions(
        ObservationMLP(2, 3, hidden=()), InterestFunction(ObservationMLP(2, 3, hidden=()), 3), 3
    )
    with torch.no_grad():
        for net, bias in ((policy.module.option_net, g), (policy.interest.net, u)):
            net.body[0].weight.zero_()
            net.body[0].bias.copy_(torch.tensor(bias))
    obs = torch.randn(4, 2)
    dist = policy.dist([obs])
    torch.testing.assert_close(dist.probs, torch.tensor([expected] * 4))
    torch.testing.assert_close(policy.base_dist([obs]).probs, torch.tensor([pi_omega] * 4))
    torch.testing.assert_close(policy.interest(obs), torch.tensor([interest] * 4))
    log_expected = torch.tensor([math.log(expected[w]) for w in (0, 2, 1, 1)])
    torch.testing.assert_close(dist.log_prob(torch.tensor([0, 2, 1, 1])), log_expected)
    # the TensorDict form writes logits whose softmax is pi_{I,Omega}
    td = policy(TensorDict(observation=obs, batch_size=[4]))
    torch.testing.assert_close(td["option_logits"].softmax(-1), dist.probs)


@pytest.mark.parametrize("epsilon", [0.3, 0.0, 1.0])
def test_epsilon_greedy_interest_policy_matches_plain_arithmetic(epsilon):
    q, u = [0.2, 1.5, -1.0], [2.0, -1.0, 0.3]
    pi_omega = [epsilon / 3 + (1 - epsilon) * (w == 1) for w in range(3)]
    interest = [1 / (1 + math.exp(-x)) for x in u]
    norm = sum(i * p for i, p in zip(interest, pi_omega, strict=True))
    expected = [i * p / norm for i, p in zip(interest, pi_omega, strict=True)]

    net = ObservationMLP(2, 3, hidden=())
    with torch.no_grad():
        net.body[0].weight.zero_()
        net.body[0].bias.copy_(torch.tensor(u))
    policy = InterestEpsilonGreedyOptionPolicy(3, InterestFunction(net, 3), epsilon)
    obs, q_t = torch.randn(2, 2), torch.tensor([q, q])
    dist = policy.dist([obs], q_t)
    torch.testing.assert_close(dist.probs, torch.tensor([expected] * 2))
    if epsilon == 0.0:  # pi_Omega = 0 stays 0; the interest gradient is still finite
        assert (dist.probs[:, [0, 2]] == 0).all()
        (dist.probs * q_t).sum().backward()
        assert torch.isfinite(net.body[0].bias.grad).all()
    td = TensorDict(observation=obs, option_values=q_t, batch_size=[2])
    torch.testing.assert_close(policy(td)["option_probs"], dist.probs)
    with pytest.raises(ValueError, match="option_values"):
        policy.dist([obs])


@pytest.mark.parametrize("layout", INTEREST_LAYOUTS)
def test_equal_interests_give_pi_omega_and_unequal_ones_do_not(layout):
    torch.manual_seed(0)
    obs, q = torch.randn(16, 4), torch.randn(16, 3)
    softmax = InterestPolicyOverOptions(
        ObservationMLP(4, 3, hidden=(8,)), _interest(4, 3, layout), 3
    )
    greedy = InterestEpsilonGreedyOptionPolicy(3, _interest(4, 3, layout), epsilon=0.4)
    plain_greedy = EpsilonGreedyOptionPolicy(3, epsilon=0.4)
    for policy, base in (
        (softmax, softmax.base_dist([obs]).probs),
        (greedy, plain_greedy.probs(q)),
    ):
        assert not torch.allclose(policy.dist([obs], q).probs, base)  # random interests
        _set_constant_interest(policy.interest, 0.3)
        torch.testing.assert_close(policy.interest(obs), torch.full((16, 3), 0.3))
        torch.testing.assert_close(policy.dist([obs], q).probs, base)
    if layout == "observation":  # constant in s but not in w: reweights pi_Omega
        _set_constant_interest(softmax.interest, [0.9, 0.1, 0.5])
        pi_omega = softmax.base_dist([obs]).probs.detach().numpy()
        probs = _weighted(pi_omega, np.array([0.9, 0.1, 0.5], dtype=np.float32))
        torch.testing.assert_close(softmax.dist([obs]).probs, torch.as_tensor(probs))


# ------------------------------------------------------------------ reduction to PPOC / OC
def _loss_keys_and_grads(make_loss, batch, params):
    out = make_loss()(batch)
    grads = {
        key: _grads(lambda key=key: make_loss()(batch)[key], params)
        for key in out.keys()
        if key.startswith("loss_")
    }
    return out, grads


@pytest.mark.parametrize("layout", INTEREST_LAYOUTS)
@pytest.mark.parametrize("parameterisation", ["shared", "per_option_heads"])
def test_equal_interests_reduce_interest_ppoc_to_ppoc(parameterisation, layout):
    torch.manual_seed(0)
    plain = build_option_agent(
        4,
        Bounded(-1, 1, shape=(2,)),
        3,
        hidden=(16, 16),
        parameterisation=parameterisation,
        distribution="normal",
    )
    interest = _interest(4, 3, layout)
    _set_constant_interest(interest, 0.7)
    ioc = _with_interest(plain, interest)
    batch = _mlp_batch(plain)
    batch["option_log_prob"] = batch["option_log_prob"] + 0.3 * torch.randn(32)  # some clipped
    params = list(plain.parameters())
    ref, ref_grads = _loss_keys_and_grads(lambda: PPOCLoss(plain, **COEFFS), batch, params)
    out, grads = _loss_keys_and_grads(lambda: InterestPPOCLoss(ioc, **COEFFS), batch, params)
    assert sorted(grads) == sorted(ref_grads)
    for key in ref.keys():
        torch.testing.assert_close(out[key], ref[key], msg=key)
    torch.testing.assert_close(out["interest_option_entropy"], ref["option_entropy"])
    torch.testing.assert_close(out["interest"], torch.tensor(0.7))
    for key, expected in ref_grads.items():
        for g, g_ref in zip(grads[key], expected, strict=True):
            torch.testing.assert_close(g, g_ref, msg=key)
    # the option-policy term is also the interest's learning signal, even at equal interests
    loss = InterestPPOCLoss(ioc, **COEFFS)
    moved = _grads(lambda: loss(batch)["loss_option_policy"], list(interest.parameters()))
    assert any(g.abs().sum() > 0 for g in moved)


@pytest.mark.parametrize("state_value", ["policy", "max"])
def test_equal_interests_reduce_interest_option_critic_to_option_critic(state_value):
    torch.manual_seed(0)
    plain = build_option_agent(
        4,
        Bounded(-1, 1, shape=(2,)),
        3,
        hidden=(16,),
        option_policy="epsilon_greedy",
        epsilon=0.2,
        distribution="normal",
    )
    interest = _interest(4, 3, "observation")
    _set_constant_interest(interest, 0.4)
    ioc = _with_interest(plain, interest)
    batch = _mlp_batch(plain)
    params = list(plain.parameters())
    kwargs = dict(state_value=state_value, entropy_coeff=0.02, termination_margin=0.05)
    ref, ref_grads = _loss_keys_and_grads(lambda: OptionCriticLoss(plain, **kwargs), batch, params)
    out, grads = _loss_keys_and_grads(
        lambda: InterestOptionCriticLoss(ioc, **kwargs), batch, params
    )
    assert sorted(grads) == sorted([*ref_grads, "loss_interest"])
    for key in ref.keys():
        torch.testing.assert_close(out[key], ref[key], msg=key)
    for key, expected in ref_grads.items():
        for g, g_ref in zip(grads[key], expected, strict=True):
            torch.testing.assert_close(g, g_ref, msg=key)
    # loss_interest reaches the interest function only
    assert all((g == 0).all() for g in grads["loss_interest"])
    loss = InterestOptionCriticLoss(ioc, **kwargs)
    moved = _grads(lambda: loss(batch)["loss_interest"], list(interest.parameters()))
    assert any(g.abs().sum() > 0 for g in moved)


def test_equal_interests_give_the_same_option_gae_targets():
    torch.manual_seed(0)
    env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(3))
    plain = build_option_agent(env.observation_spec, env.action_spec_unbatched, 3, hidden=(8,))
    interest = _interest(3, 3, "shared")
    _set_constant_interest(interest, 0.25)
    ioc = _with_interest(plain, interest)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        rollout = env.rollout(12, plain.executor)
    ref = PPOCLoss(plain).value_estimator(rollout.clone())
    out = InterestPPOCLoss(ioc).value_estimator(rollout.clone())
    for key in ("advantage", "value_target", "option_advantage"):
        torch.testing.assert_close(out[key], ref[key], msg=key)


def test_option_gae_values_states_under_the_interest_weighted_policy():
    """Unequal interests: V(s) = sum_w pi_{I,Omega}(w | s) Q(s, w) in every target (the plain
    loop of tests/test_value.py with pi_{I,Omega} as the policy over options), and not the
    targets of V under pi_Omega."""
    rng = np.random.default_rng(3)
    tables = tuple(rng.normal(size=shape) for shape in ((S, K, A), (S, K), (S, K), (S, K)))
    u = rng.normal(size=(S, K)) * 2
    agent = _with_interest(tabular_agent(*tables), _tabular_interest(u))
    rollout = _rollout(rng, batch=2, time=7)
    out = (
        InterestPPOCLoss(agent)
        .make_value_estimator(gamma=0.9, lmbda=0.8)
        .value_estimator(_as_tensordict(*rollout))
    )
    pi_i = _weighted(_softmax(tables[3]), _sigmoid(u))
    expected = _reference(tables, rollout, 0.9, 0.8, "policy", option_probs=pi_i)
    plain = _reference(tables, rollout, 0.9, 0.8, "policy")
    for key, want, other in zip(
        ("advantage", "value_target", "option_advantage"), expected, plain, strict=True
    ):
        got = out[key].squeeze(-1).numpy()
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6, err_msg=key)
        assert not np.allclose(got, other, atol=1e-3), key


# ------------------------------------------------------------------ hand-computed losses
def test_every_interest_ppoc_term_matches_hand_computation():
    tables = _tables(4)
    pi, beta_logits, q, omega = tables
    u = np.random.default_rng(1).normal(size=omega.shape) * 2
    agent = _with_interest(tabular_agent(*tables), _tabular_interest(u))
    pi_omega, interest = _softmax(omega), _sigmoid(u)
    pi_i = _weighted(pi_omega, interest)
    batch = _batch(tables)
    log_pi_i = np.log(pi_i[STATES, OPTION]) + OPTION_OFFSET
    batch["option_log_prob"] = torch.as_tensor(log_pi_i, dtype=torch.float32)
    out = InterestPPOCLoss(agent, **COEFFS)(batch)

    c, eps = COEFFS, COEFFS["clip_epsilon"]
    v = (pi_i * q).sum(-1)  # V under pi_{I,Omega}
    beta = _sigmoid(beta_logits[STATES, PREV])
    termination = beta * (q[STATES, PREV] - v[STATES] + c["termination_margin"])
    switch = IS_INIT | TERMINATION
    option_loss = _clip_loss(np.exp(-OPTION_OFFSET), OPTION_ADVANTAGE, eps)
    err = q[STATES, OPTION] - VALUE_TARGET
    expected = {
        "loss_objective": _clip_loss(np.exp(-ACTION_OFFSET), ADVANTAGE, eps).mean(),
        "loss_entropy": -c["entropy_coeff"] * _entropy(_softmax(pi[STATES, OPTION])).mean(),
        "loss_critic": c["critic_coeff"]
        * np.where(abs(err) < 1, 0.5 * err**2, abs(err) - 0.5).mean(),
        "loss_termination": c["termination_coeff"] * termination[~IS_INIT].mean(),
        "loss_option_policy": c["option_policy_coeff"] * option_loss[switch].mean(),
        "loss_option_entropy": -c["option_entropy_coeff"]
        * _entropy(pi_omega[STATES])[switch].mean(),
        "option_entropy": _entropy(pi_omega[STATES])[switch].mean(),
        "interest_option_entropy": _entropy(pi_i[STATES])[switch].mean(),
        "interest": interest[STATES].mean(),
        **{f"interest/{w}": interest[STATES, w].mean() for w in range(omega.shape[1])},
    }
    for key, value in expected.items():
        np.testing.assert_allclose(out[key].item(), value, rtol=1e-5, err_msg=key)


def _step_batch(states, option, is_init, option_advantage, agent, n_states) -> TensorDict:
    """Steps at known states / options whose stored log-probs are the current ones (ratio 1)."""
    n = len(states)
    obs = one_hot(states, n_states)
    option = torch.as_tensor(option)
    with torch.no_grad():
        option_log_prob = agent.option_policy.dist([obs]).log_prob(option)
        action = torch.zeros(n, dtype=torch.int64)
        action_log_prob = agent.policy.get_dist(
            TensorDict(observation=obs, option=option, batch_size=[n])
        ).log_prob(action)
    return TensorDict(
        {
            "observation": obs,
            "prev_option": torch.zeros(n, dtype=torch.int64),
            "option": option,
            "is_init": torch.as_tensor(is_init).unsqueeze(-1),
            "termination": torch.zeros(n, dtype=torch.bool),
            "action": action,
            "action_log_prob": action_log_prob,
            "option_log_prob": option_log_prob,
            "advantage": torch.zeros(n, 1),
            "value_target": torch.zeros(n, 1),
            "option_advantage": torch.as_tensor(option_advantage, dtype=torch.float32)[:, None],
        },
        batch_size=[n],
    )


@pytest.mark.parametrize("clip_option_policy", [True, False])
def test_interest_gradient_of_one_option_choice_matches_hand_derivation(clip_option_policy):
    """One choice of w at s with advantage A (and a non-switch step that must not count):
    dL/du_k(s) = -c A (1[k = w] - pi_I(k|s)) (1 - I_k(s)) and dL/dg_k(s) = -c A (1[k = w] -
    pi_I(k|s)), u the interest logits and g pi_Omega's (the score of pi_{I,Omega})."""
    rng = np.random.default_rng(2)
    n_states, k, s, w, a, c = 2, 3, 1, 2, 0.8, 1.5
    pi, beta, q, omega = (rng.normal(size=shape) for shape in ((2, 3, 2), (2, 3), (2, 3), (2, 3)))
    u = rng.normal(size=(n_states, k))
    agent = _with_interest(tabular_agent(pi, beta, q, omega), _tabular_interest(u))
    batch = _step_batch([s, 0], [w, 1], [True, False], [a, -3.0], agent, n_states)
    loss = InterestPPOCLoss(
        agent, option_policy_coeff=c, clip_option_policy=clip_option_policy, clip_epsilon=0.2
    )
    loss(batch)["loss_option_policy"].backward()
    pi_i = _weighted(_softmax(omega[s]), _sigmoid(u[s]))
    score = np.eye(k)[w] - pi_i
    du = agent.option_policy.interest.net.body[0].weight.grad  # [K, S]
    dg = agent.option_policy.module.option_net.body[0].weight.grad
    np.testing.assert_allclose(du[:, s], -c * a * score * (1 - _sigmoid(u[s])), rtol=1e-5)
    np.testing.assert_allclose(dg[:, s], -c * a * score, rtol=1e-5)
    assert (du[:, 0] == 0).all() and (dg[:, 0] == 0).all()  # the non-switch step


@pytest.mark.parametrize("epsilon", [0.2, 1.0])
def test_interest_option_critic_terms_and_gradient_match_hand_computation(epsilon):
    """loss_interest = -c mean_{t in M} sum_w pi_I(w|s_t) Q(s_t, w) and dL/du_k(s) =
    -c / |M| sum_{t in M, s_t = s} (1 - I_k(s)) pi_I(k|s) (Q(s, k) - V_I(s))."""
    tables = _tables(5)
    pi, beta_logits, q, _ = tables
    u = np.random.default_rng(3).normal(size=q.shape) * 2
    base = tabular_agent(pi, beta_logits, q, option_policy="epsilon_greedy", epsilon=epsilon)
    agent = _with_interest(base, _tabular_interest(u))
    coeffs = dict(interest_coeff=0.7, termination_margin=0.05, entropy_coeff=0.02)
    out = InterestOptionCriticLoss(agent, **coeffs)(_batch(tables))

    n_options = q.shape[1]
    pi_omega = epsilon / n_options + (1 - epsilon) * np.eye(n_options)[q.argmax(-1)]
    interest = _sigmoid(u)
    pi_i = _weighted(pi_omega, interest)
    v = (pi_i * q).sum(-1)
    switch = IS_INIT | TERMINATION
    beta = _sigmoid(beta_logits[STATES, PREV])
    termination = beta * (q[STATES, PREV] - v[STATES] + coeffs["termination_margin"])
    probs = _softmax(pi[STATES, OPTION])
    expected = {
        "loss_interest": -coeffs["interest_coeff"] * (pi_i * q).sum(-1)[STATES][switch].mean(),
        "loss_termination": termination[~IS_INIT].mean(),
        "loss_objective": (-np.log(probs[np.arange(len(STATES)), ACTIONS]) * ADVANTAGE).mean(),
        "loss_critic": 0.5 * ((q[STATES, OPTION] - VALUE_TARGET) ** 2).mean(),
        "interest": interest[STATES].mean(),
    }
    for key, value in expected.items():
        np.testing.assert_allclose(out[key].item(), value, rtol=1e-5, err_msg=key)

    out["loss_interest"].backward()
    expected_grad = np.zeros_like(u)
    for t in np.flatnonzero(switch):
        s = STATES[t]
        expected_grad[s] += (1 - interest[s]) * pi_i[s] * (q[s] - v[s])
    expected_grad *= -coeffs["interest_coeff"] / switch.sum()
    grad = agent.option_policy.interest.net.body[0].weight.grad  # [K, S]
    np.testing.assert_allclose(grad.T.numpy(), expected_grad, rtol=1e-5, atol=1e-7)


# ------------------------------------------------------------------ acting
def _executor_agent(option_policy):
    torch.manual_seed(0)
    agent = build_option_agent(
        4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16,), option_policy=option_policy, epsilon=0.3
    )
    if option_policy == "epsilon_greedy":  # option 0 is greedy everywhere: pi_Omega(0) = 0.8
        last = agent.critic.module.body[-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.copy_(torch.tensor([1.0, 0.0, 0.0]))
    interest = _interest(4, 3, "observation")
    _set_constant_interest(interest, [1e-13, 0.5, 0.99])
    return _with_interest(agent, interest)


@pytest.mark.parametrize("option_policy", ["softmax", "epsilon_greedy"])
def test_executor_samples_options_from_the_interest_weighted_policy(option_policy):
    agent = _executor_agent(option_policy)
    n = 6000
    obs = torch.randn(n, 4)
    td = TensorDict(
        observation=obs,
        prev_option=torch.randint(0, 3, (n,)),
        is_init=(torch.arange(n) < n // 2).unsqueeze(-1),  # half the steps must switch
        batch_size=[n],
    )
    agent.executor.termination_enabled = False  # the other half keeps w_{t-1}
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        out = agent.executor(td.clone())
    with torch.no_grad():
        q = agent.critic.values([obs])
        if option_policy == "softmax":
            pi_omega = agent.option_policy.base_dist([obs]).probs
        else:
            pi_omega = EpsilonGreedyOptionPolicy(3, 0.3).probs(q)
        interest = agent.option_policy.interest(obs)
    pi_i = interest.double() * pi_omega / (interest.double() * pi_omega).sum(-1, keepdim=True)
    switch = td["is_init"].squeeze(-1)
    chosen = out["option"][switch]
    assert pi_omega[:, 0].mean() > 0.25  # pi_Omega alone would pick option 0 often
    assert (chosen != 0).all()
    freq = torch.bincount(chosen, minlength=3).double() / switch.sum()
    torch.testing.assert_close(
        freq, pi_i[switch].mean(0), atol=4 * (0.25 / switch.sum()) ** 0.5, rtol=0
    )
    assert torch.equal(out["option"][~switch], td["prev_option"][~switch])
    log_pi_i = pi_i.gather(-1, out["option"][:, None]).squeeze(-1).log()
    torch.testing.assert_close(out["option_log_prob"], log_pi_i.float())
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = agent.executor(td.clone())["option"][switch]
    assert torch.equal(greedy, pi_i[switch].argmax(-1))


# ------------------------------------------------------------------ rollouts and parts
@pytest.mark.parametrize("option_policy", ["softmax", "epsilon_greedy"])
@pytest.mark.parametrize("parameterisation", ["shared", "per_option_heads"])
def test_batched_pendulum_rollout_trains_the_interest(parameterisation, option_policy):
    torch.manual_seed(0)
    env = TransformedEnv(SerialEnv(2, lambda: GymEnv("Pendulum-v1")), make_option_transforms(3))
    base = build_option_agent(
        env.observation_spec,
        env.action_spec_unbatched,
        3,
        hidden=(8,),
        parameterisation=parameterisation,
        option_policy=option_policy,
    )
    interest = _interest(3, 3, parameterisation)  # the interest follows the agent's layout
    agent = _with_interest(base, interest)
    if option_policy == "softmax":
        loss = InterestPPOCLoss(agent)
    else:
        loss = InterestOptionCriticLoss(agent)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch = loss.value_estimator(env.rollout(10, agent.executor))
    env.close()
    assert batch.batch_size == (2, 10)
    with torch.no_grad():
        q = agent.critic.values([batch["observation"]])
        dist = agent.option_policy.dist([batch["observation"]], q)
    torch.testing.assert_close(batch["option_log_prob"], dist.log_prob(batch["option"]))
    out = loss(batch.reshape(-1))
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    assert torch.isfinite(total) and 0 < out["interest"] < 1
    total.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in interest.parameters())
    # the interest function is part of "option_policy" and is frozen with it
    option_params = {id(p) for p in agent.parameters_of("option_policy")}
    assert {id(p) for p in interest.parameters()} <= option_params
    agent.set_trainable("option_policy", False)
    assert not any(p.requires_grad for p in interest.parameters())


TERM_TO_PARTS = {
    "loss_objective": {"intra_option_policy"},
    "loss_entropy": {"intra_option_policy"},
    "loss_critic": {"critic"},
    "loss_termination": {"termination"},
    "loss_option_policy": {"option_policy", "interest"},
    "loss_option_entropy": {"option_policy"},  # H(pi_Omega): not the interest
    "loss_interest": {"interest"},
}


@pytest.mark.parametrize("option_policy", ["softmax", "epsilon_greedy"])
def test_each_term_moves_only_its_parameters(option_policy):
    torch.manual_seed(0)
    base = build_option_agent(
        4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16,), option_policy=option_policy
    )
    interest = _interest(4, 3, "shared")
    agent = _with_interest(base, interest)
    loss_cls = InterestPPOCLoss if option_policy == "softmax" else InterestOptionCriticLoss
    loss = loss_cls(agent, entropy_coeff=0.01)  # c_H > 0: loss_entropy moves pi
    batch = _mlp_batch(agent)
    interest_ids = {id(p) for p in interest.parameters()}
    groups = {name: list(agent.parameters_of(name)) for name in PART_NAMES}
    groups["option_policy"] = [p for p in groups["option_policy"] if id(p) not in interest_ids]
    groups["interest"] = list(interest.parameters())
    terms = [k for k in loss(batch).keys() if k.startswith("loss_")]
    assert ("loss_interest" in terms) == (option_policy == "epsilon_greedy")
    for term in terms:
        agent.zero_grad()
        loss(batch)[term].backward()
        moved = {
            name
            for name, params in groups.items()
            if any(p.grad is not None and p.grad.abs().sum() > 0 for p in params)
        }
        assert moved == TERM_TO_PARTS[term], term


def test_invalid_configurations_are_rejected():
    softmax = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, hidden=(8,))
    greedy = build_option_agent(
        4, Bounded(-1, 1, shape=(2,)), 2, hidden=(8,), option_policy="epsilon_greedy"
    )
    with pytest.raises(ValueError, match="needs an InterestPolicyOverOptions"):
        InterestPPOCLoss(softmax)
    with pytest.raises(ValueError, match="option_policy_steps='switch'"):
        interested = _with_interest(softmax, _interest(4, 2, "observation"))
        InterestPPOCLoss(interested, option_policy_steps="all")
    with pytest.raises(ValueError, match="needs an InterestEpsilonGreedyOptionPolicy"):
        InterestOptionCriticLoss(greedy)
    with pytest.raises(ValueError, match="use InterestPPOCLoss"):
        InterestOptionCriticLoss(_with_interest(softmax, _interest(4, 2, "observation")))
    with pytest.raises(ValueError, match="OptionCriticLoss"):  # PPOCLoss's own check still holds
        InterestPPOCLoss(_with_interest(greedy, _interest(4, 2, "observation")))
    wrapped = with_interest(softmax.option_policy, _interest(4, 2, "observation"))
    with pytest.raises(ValueError, match="already interest-weighted"):
        with_interest(wrapped, _interest(4, 2, "observation"))
    with pytest.raises(ValueError, match="reads its keys"):
        with_interest(softmax.option_policy, _interest(4, 2, "observation"), in_keys=["goal"])
    with pytest.raises(TypeError, match="PolicyOverOptions or an EpsilonGreedyOptionPolicy"):
        with_interest(softmax.critic, _interest(4, 2, "observation"))
    with pytest.raises(ValueError, match="out_dim=1"):
        InterestFunction(OptionConditionedMLP(4, 2, 2, hidden=(8,)), 2)
    with pytest.raises(ValueError, match="n_options"):
        InterestFunction(OptionConditionedMLP(4, 3, 1, hidden=(8,)), 2)
    with pytest.raises(ValueError, match="expected n_options=3"):
        InterestFunction(ObservationMLP(4, 2, hidden=(8,)), 3)(torch.zeros(1, 4))
    with pytest.raises(ValueError, match="n_options"):
        with_interest(softmax.option_policy, _interest(4, 3, "observation"))
