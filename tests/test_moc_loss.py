"""MOCLoss / MOCEstimator: exact reductions to PPOC (and TorchRL's ClipPPOLoss), posterior
weights and every weighted term against plain arithmetic, gradient routing to the non-sampled
options, the behaviour overrides, and batched Pendulum rollouts with both network layouts."""

import math

import numpy as np
import pytest
import torch
from option_batches import torchrl_clip_ppo
from tensordict import TensorDict
from test_modules_tabular import one_hot, set_option_table, set_state_table
from torchrl.data import Bounded, Categorical, Unbounded
from torchrl.envs import GymEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl import make_option_transforms
from optionrl.modules import StageBehaviour, build_option_agent
from optionrl.objectives import PPOCLoss
from optionrl.objectives.moc import MOCEstimator, MOCLoss, mix_weights

COEFFS = dict(
    clip_epsilon=0.2,
    entropy_coeff=0.03,
    option_entropy_coeff=0.07,
    critic_coeff=0.5,
    termination_coeff=2.0,
    option_policy_coeff=1.5,
    termination_margin=0.1,
)
MULTI_KEYS = [
    "multi_action_log_prob",
    "option_posterior",
    "prev_option_posterior",
    "multi_advantage",
    "multi_value_target",
]


def _rollout(agent, obs_dim, batch=2, time=9, seed=0, fixed_option=None):
    """A [batch, time] trajectory acted by ``agent.executor`` (prev_option_t = option_{t-1}),
    with a termination at [0, 3] (reset at [0, 4]) and a truncation at [1, 5] (reset at [1, 6])."""
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(batch, time + 1, obs_dim, generator=gen)
    is_init = torch.zeros(batch, time, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[0, 4] = is_init[1, 6] = True
    terminated = torch.zeros(batch, time, dtype=torch.bool)
    terminated[0, 3] = True
    done = terminated.clone()
    done[1, 5] = True
    agent.executor.fixed_option = fixed_option
    steps, prev = [], torch.zeros(batch, dtype=torch.int64)
    torch.manual_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for t in range(time):
            td = TensorDict(
                observation=obs[:, t],
                prev_option=prev,
                is_init=is_init[:, t, None],
                batch_size=[batch],
            )
            agent.executor(td)
            prev = td["option"]
            steps.append(td.exclude("next"))
    agent.executor.fixed_option = None
    rollout = torch.stack(steps, dim=1)
    rollout["next"] = TensorDict(
        observation=obs[:, 1:],
        reward=torch.randn(batch, time, 1, generator=gen),
        done=done.unsqueeze(-1),
        terminated=terminated.unsqueeze(-1),
        batch_size=[batch, time],
    )
    return rollout


def _loss_keys(out):
    return sorted(k for k in out.keys() if k.startswith("loss_"))


def _grads(agent, loss):
    agent.zero_grad()
    loss.backward(retain_graph=True)
    return [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in agent.parameters()]


def _assert_same_terms_and_grads(agent, ours, theirs, keys):
    for key in keys:
        torch.testing.assert_close(ours[key], theirs[key], rtol=1e-6, atol=1e-7, msg=key)
    for key in _loss_keys(theirs):
        for g_ours, g_theirs in zip(
            _grads(agent, ours[key]), _grads(agent, theirs[key]), strict=True
        ):
            torch.testing.assert_close(g_ours, g_theirs, rtol=1e-5, atol=1e-7, msg=key)


# -- 1. exact reductions ---------------------------------------------------------------------


@pytest.mark.parametrize("normalize_advantage", [False, True])
@pytest.mark.parametrize("distribution", ["normal", "categorical", "tanh_normal"])
def test_single_option_moc_equals_ppoc_and_torchrl_clip_ppo(distribution, normalize_advantage):
    """K = 1: P_t = 1 for any eta, so every MOC term is PPOC's, which is ClipPPOLoss's."""
    torch.manual_seed(0)
    spec = Categorical(4) if distribution == "categorical" else Bounded(-2, 2, shape=(3,))
    agent = build_option_agent(5, spec, 1, hidden=(32, 32), distribution=distribution)
    td = _rollout(agent, 5, batch=4, time=16)
    td["action_log_prob"] += 0.4 * torch.randn(td.shape)  # some ratios clip
    entropy = distribution != "tanh_normal"  # TanhNormal entropy is a random MC estimate
    kwargs = dict(
        clip_epsilon=0.2,
        entropy_coeff=0.01 if entropy else 0.0,
        critic_coeff=1.0,
        termination_margin=0.0,
        normalize_advantage=normalize_advantage,
    )
    moc = MOCLoss(agent, eta=0.7, **kwargs).make_value_estimator(gamma=0.97, lmbda=0.9)
    flat = moc.value_estimator(td).reshape(-1)
    torch.testing.assert_close(flat["option_posterior"], torch.ones(flat.numel(), 1))
    ours = moc(flat)
    ppoc = PPOCLoss(agent, **kwargs)(flat)
    assert _loss_keys(ours) == _loss_keys(ppoc)
    diagnostics = ["clip_fraction", "kl_approx", "termination_prob"]
    keys = _loss_keys(ppoc) + diagnostics + (["entropy"] if entropy else [])
    if not entropy:
        keys.remove("loss_entropy")
    _assert_same_terms_and_grads(agent, ours, ppoc, keys)

    theirs = torchrl_clip_ppo(agent, entropy, normalize_advantage)(flat)
    for key in ["loss_objective", "loss_critic"] + (["loss_entropy"] if entropy else []):
        torch.testing.assert_close(ours[key], theirs[key], rtol=1e-6, atol=1e-7, msg=key)
    for key in ["loss_termination", "loss_option_policy", "loss_option_entropy"]:
        assert ours[key].abs().item() < 1e-7, key
    ours_total = sum(v for k, v in ours.items() if k.startswith("loss_"))
    theirs_total = sum(v for k, v in theirs.items() if k.startswith("loss_"))
    for g_ours, g_theirs in zip(
        _grads(agent, ours_total), _grads(agent, theirs_total), strict=True
    ):
        torch.testing.assert_close(g_ours, g_theirs, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("normalize_advantage", [False, True])
@pytest.mark.parametrize("parameterisation", ["shared", "per_option_heads"])
def test_eta_zero_equals_ppoc_with_several_options(parameterisation, normalize_advantage):
    """eta = 0: m_t = 1[w = w_t], so every term, diagnostic and gradient is PPOC's (K = 3)."""
    torch.manual_seed(1)
    agent = build_option_agent(
        4,
        Bounded(-1, 1, shape=(2,)),
        3,
        hidden=(16,),
        parameterisation=parameterisation,
        distribution="normal",
    )
    td = _rollout(agent, 4, batch=3, time=12, seed=1)
    td["action_log_prob"] += 0.4 * torch.randn(td.shape)
    td["option_log_prob"] += 0.3 * torch.randn(td.shape)
    moc = MOCLoss(agent, eta=0.0, normalize_advantage=normalize_advantage, **COEFFS)
    flat = moc.make_value_estimator(gamma=0.95, lmbda=0.8).value_estimator(td).reshape(-1)
    ppoc = PPOCLoss(agent, normalize_advantage=normalize_advantage, **COEFFS)
    ours, theirs = moc(flat), ppoc(flat)
    assert _loss_keys(ours) == _loss_keys(theirs)
    assert set(theirs.keys()) <= set(ours.keys())
    _assert_same_terms_and_grads(agent, ours, theirs, list(theirs.keys()))
    # and the reduction is not vacuous: with eta > 0 the option terms move
    mixed = MOCLoss(agent, eta=0.5, normalize_advantage=normalize_advantage, **COEFFS)(flat)
    for key in ["loss_objective", "loss_critic", "loss_termination"]:
        assert not torch.isclose(mixed[key], theirs[key], rtol=1e-4), key


# -- 2. hand-computed weights and terms ------------------------------------------------------

S, K = 3, 2
STATES = np.array([0, 1, 2, 2, 1])
NEXT_STATES = np.array([1, 2, 2, 1, 0])
PREV = np.array([0, 0, 1, 1, 0])  # prev_option_t = option_{t-1}; ignored at is_init
OPTION = np.array([0, 1, 1, 0, 0])
IS_INIT = np.array([True, False, False, False, False])
TERMINATED = np.array([False, False, False, False, True])
ACTIONS = np.array([0.3, -1.2, 0.8, 0.1, -0.5])
REWARDS = np.array([1.0, -0.5, 0.2, 0.0, 2.0])
LOC = np.array([[0.5, -1.0], [-0.8, 0.4], [1.1, 0.0]])  # mean of pi(. | s, w), scale 1
NEW_LOC = LOC + np.array([[0.6, -0.1], [0.0, -0.7], [0.2, 0.5]])  # after an update
BETA_LOGITS = np.array([[0.3, -1.0], [1.2, -0.4], [-0.6, 0.9]])
Q = np.array([[1.0, -0.5], [0.3, 0.8], [-0.2, 0.6]])
OMEGA_LOGITS = np.array([[0.2, -0.3], [-1.0, 0.5], [0.4, 0.4]])
GAMMA, ETA = 0.9, 0.6


def _sigmoid(x):
    return 1 / (1 + np.exp(-x))


def _softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def _normal_log_pdf(a, mean):
    return -0.5 * (a - mean) ** 2 - 0.5 * math.log(2 * math.pi)


def _gaussian_agent(loc):
    """One-hot states, K = 2, 1-d ``normal`` actions of mean loc[s, w] and scale 1 (the scale
    input is 0, which NormalParamExtractor's biased softplus maps to 1)."""
    agent = build_option_agent(
        S,
        Unbounded(shape=(1,)),
        K,
        hidden=(),
        parameterisation="per_option_heads",
        distribution="normal",
    )
    set_policy_loc(agent, loc)
    set_option_table(
        agent.termination.module.net, torch.tensor(BETA_LOGITS, dtype=torch.float32)[..., None]
    )
    set_state_table(agent.critic.module, torch.tensor(Q, dtype=torch.float32))
    set_state_table(agent.option_policy.module, torch.tensor(OMEGA_LOGITS, dtype=torch.float32))
    return agent


def set_policy_loc(agent, loc):
    table = torch.stack([torch.tensor(loc), torch.zeros(S, K, dtype=torch.float64)], -1)
    set_option_table(agent.policy[0].module.net, table.float())


def _hand_batch():
    f32 = torch.float32
    log_pi = _normal_log_pdf(ACTIONS, LOC[STATES, OPTION])
    return TensorDict(
        {
            "observation": one_hot(STATES, S),
            "prev_option": torch.as_tensor(PREV),
            "option": torch.as_tensor(OPTION),
            "is_init": torch.as_tensor(IS_INIT).unsqueeze(-1),
            "termination": torch.tensor([False, True, False, True, False]),
            "option_log_prob": torch.as_tensor(
                np.log(_softmax(OMEGA_LOGITS))[STATES, OPTION], dtype=f32
            ),
            "action": torch.as_tensor(ACTIONS, dtype=f32).unsqueeze(-1),
            "action_log_prob": torch.as_tensor(log_pi, dtype=f32),
            "next": {
                "observation": one_hot(NEXT_STATES, S),
                "reward": torch.as_tensor(REWARDS, dtype=f32).unsqueeze(-1),
                "done": torch.as_tensor(TERMINATED).unsqueeze(-1),
                "terminated": torch.as_tensor(TERMINATED).unsqueeze(-1),
            },
        },
        batch_size=[len(STATES)],
    ).unsqueeze(0)  # [B = 1, T = 5]


def _hand_posterior():
    """P_t(w) = pi^H(w | s_t, w_{t-1}) N(a_t; loc[s_t, w], 1) / sum over w, in plain numpy."""
    pi_omega = _softmax(OMEGA_LOGITS)
    posterior = np.zeros((len(STATES), K))
    for t, (s, prev, a) in enumerate(zip(STATES, PREV, ACTIONS, strict=True)):
        beta = 1.0 if IS_INIT[t] else _sigmoid(BETA_LOGITS[s, prev])
        for w in range(K):
            occupancy = (1 - beta) * (w == prev) + beta * pi_omega[s, w]
            posterior[t, w] = occupancy * math.exp(_normal_log_pdf(a, LOC[s, w]))
        posterior[t] /= posterior[t].sum()
    return posterior


def _hand_advantages(lmbda):
    """A_t(w) = r_t + gamma (1 - term) U(s', w) - Q(s_t, w); the w_t column is the GAE."""
    v = (_softmax(OMEGA_LOGITS) * Q).sum(-1)
    beta = _sigmoid(BETA_LOGITS)
    u = (1 - beta) * Q + beta * v[:, None]  # U(s', w) for every s', w
    target = REWARDS[:, None] + GAMMA * (~TERMINATED)[:, None] * u[NEXT_STATES]
    advantage = target - Q[STATES]
    running = 0.0
    for t in reversed(range(len(STATES))):
        running = advantage[t, OPTION[t]] + GAMMA * lmbda * (not TERMINATED[t]) * running
        advantage[t, OPTION[t]] = running
    return advantage, advantage + Q[STATES]


def test_posterior_weights_match_hand_computation():
    agent = _gaussian_agent(LOC)
    td = MOCEstimator.from_agent(agent, gamma=GAMMA, lmbda=0.0)(_hand_batch())
    posterior = _hand_posterior()
    np.testing.assert_allclose(td["option_posterior"][0].numpy(), posterior, rtol=1e-5)
    # P_{t-1}: one-hot on w_{t-1} at the first (is_init) step, else the previous posterior
    expected_prev = np.vstack([np.eye(K)[PREV[:1]], posterior[:-1]])
    np.testing.assert_allclose(td["prev_option_posterior"][0].numpy(), expected_prev, rtol=1e-5)
    old = np.stack([_normal_log_pdf(ACTIONS, LOC[STATES, w]) for w in range(K)], -1)
    np.testing.assert_allclose(td["multi_action_log_prob"][0].numpy(), old, rtol=1e-5)
    weights = mix_weights(td["option_posterior"], td["option"], ETA)[0].numpy()
    np.testing.assert_allclose(weights, ETA * posterior + (1 - ETA) * np.eye(K)[OPTION], 1e-5)


@pytest.mark.parametrize("lmbda", [0.0, 0.9])
def test_per_option_targets_match_hand_computation(lmbda):
    agent = _gaussian_agent(LOC)
    td = MOCEstimator.from_agent(agent, gamma=GAMMA, lmbda=lmbda)(_hand_batch())
    advantage, target = _hand_advantages(lmbda)
    np.testing.assert_allclose(td["multi_advantage"][0].numpy(), advantage, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["multi_value_target"][0].numpy(), target, rtol=1e-5, atol=1e-6)


def _clip_loss(ratio, adv, eps):
    return -np.minimum(ratio * adv, np.clip(ratio, 1 - eps, 1 + eps) * adv)


@pytest.mark.parametrize("normalize_advantage", [False, True])
def test_weighted_terms_match_hand_computation(normalize_advantage):
    """After an update of the intra-option means (old log-probs stored by the estimator), the
    surrogate, critic, termination and entropy terms are the m-weighted sums over options."""
    agent = _gaussian_agent(LOC)
    c = COEFFS
    loss = MOCLoss(agent, eta=ETA, normalize_advantage=normalize_advantage, **c)
    loss.make_value_estimator(gamma=GAMMA, lmbda=0.9)
    batch = loss.value_estimator(_hand_batch()).reshape(-1)
    set_policy_loc(agent, NEW_LOC)
    out = loss(batch)

    weights = ETA * _hand_posterior() + (1 - ETA) * np.eye(K)[OPTION]
    advantage, target = _hand_advantages(0.9)
    if normalize_advantage:
        mean = (weights * advantage).sum() / weights.sum()
        std = np.sqrt((weights * (advantage - mean) ** 2).sum() / (weights.sum() - 1))
        advantage = (advantage - mean) / std
    new = np.stack([_normal_log_pdf(ACTIONS, NEW_LOC[STATES, w]) for w in range(K)], -1)
    old = np.stack([_normal_log_pdf(ACTIONS, LOC[STATES, w]) for w in range(K)], -1)
    ratio = np.exp(new - old)
    assert ((ratio < 1 - c["clip_epsilon"]) | (ratio > 1 + c["clip_epsilon"])).any()
    expected_objective = (weights * _clip_loss(ratio, advantage, c["clip_epsilon"])).sum(-1).mean()
    smooth_l1 = np.where(abs(Q[STATES] - target) < 1, 0.5 * (Q[STATES] - target) ** 2, 0)
    smooth_l1 += np.where(abs(Q[STATES] - target) >= 1, abs(Q[STATES] - target) - 0.5, 0)
    expected_critic = c["critic_coeff"] * (weights * smooth_l1).sum(-1).mean()
    prev_weights = ETA * np.vstack([np.eye(K)[:1], _hand_posterior()[:-1]])
    prev_weights += (1 - ETA) * np.eye(K)[PREV]
    v = (_softmax(OMEGA_LOGITS) * Q).sum(-1)
    termination = _sigmoid(BETA_LOGITS[STATES]) * (
        Q[STATES] - v[STATES, None] + c["termination_margin"]
    )
    expected_termination = c["termination_coeff"] * (prev_weights * termination).sum(-1)[1:].mean()
    gaussian_entropy = 0.5 * math.log(2 * math.pi * math.e)  # scale 1, every option
    expected = {
        "loss_objective": expected_objective,
        "loss_critic": expected_critic,
        "loss_termination": expected_termination,
        "loss_entropy": -c["entropy_coeff"] * gaussian_entropy,
        "kl_approx": (weights * (old - new)).sum(-1).mean(),
        "sampled_option_posterior": _hand_posterior()[np.arange(len(OPTION)), OPTION].mean(),
    }
    for key, value in expected.items():
        np.testing.assert_allclose(out[key].item(), value, rtol=1e-5, atol=1e-7, err_msg=key)


# -- 3. weights sum to one; gradient routing to the non-sampled options ----------------------


def test_weights_sum_to_one_and_follow_the_trajectory():
    torch.manual_seed(2)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 4, hidden=(16,))
    td = MOCEstimator.from_agent(agent, gamma=0.99, lmbda=0.95)(_rollout(agent, 4, seed=2))
    for key in ["option_posterior", "prev_option_posterior"]:
        torch.testing.assert_close(td[key].sum(-1), torch.ones(td.shape), msg=key)
        assert (td[key] >= 0).all(), key
    for eta in [0.0, 0.3, 1.0]:
        for key, option in [
            ("option_posterior", "option"),
            ("prev_option_posterior", "prev_option"),
        ]:
            mixed = mix_weights(td[key], td[option], eta)
            torch.testing.assert_close(mixed.sum(-1), torch.ones(td.shape))
    is_init = td["is_init"].squeeze(-1)
    inside = ~is_init[:, 1:]
    torch.testing.assert_close(
        td["prev_option_posterior"][:, 1:][inside], td["option_posterior"][:, :-1][inside]
    )
    starts = one_hot(torch.where(is_init, 0, td["prev_option"]), 4)
    torch.testing.assert_close(td["prev_option_posterior"][is_init], starts[is_init])
    sampled = td["multi_action_log_prob"].gather(-1, td["option"][..., None]).squeeze(-1)
    assert torch.equal(sampled, td["action_log_prob"])  # the PPO denominator of w_t is PPOC's
    # a batch that starts mid-episode: P_{t-1} at its first step is one-hot on w_{t-1}
    late = MOCEstimator.from_agent(agent, gamma=0.99, lmbda=0.95)(td[:, 2:].exclude(*MULTI_KEYS))
    assert not late["is_init"][:, 0].any()
    torch.testing.assert_close(
        late["prev_option_posterior"][:, 0], one_hot(late["prev_option"][:, 0], 4)
    )
    torch.testing.assert_close(late["option_posterior"], td["option_posterior"][:, 2:])


def _heads_grad_rows(agent, option):
    """|grad| of the per-option output rows of option ``option`` in pi, beta and Q."""
    policy_heads = agent.policy[0].module.net.heads.weight.grad
    out_dim = agent.policy[0].module.net.out_dim
    termination_heads = agent.termination.module.net.heads.weight.grad
    critic_out = agent.critic.module.body[-1].weight.grad
    return {
        "intra_option_policy": policy_heads[option * out_dim : (option + 1) * out_dim].abs().sum(),
        "termination": termination_heads[option].abs().sum(),
        "critic": critic_out[option].abs().sum(),
    }


@pytest.mark.parametrize("eta", [0.0, 0.5])
def test_gradient_reaches_non_sampled_options_only_when_eta_positive(eta):
    """Every step acted with option 0 (the estimator sees a free behaviour, so P_t(1) > 0):
    option 1's heads get no gradient at eta = 0 and some at eta > 0."""
    torch.manual_seed(3)
    agent = build_option_agent(
        4, Bounded(-1, 1, shape=(2,)), 2, hidden=(16,), parameterisation="per_option_heads"
    )
    td = _rollout(agent, 4, seed=3, fixed_option=0)
    assert (td["option"] == 0).all()
    loss = MOCLoss(agent, eta=eta, **COEFFS).make_value_estimator(gamma=0.99, lmbda=0.95)
    batch = loss.value_estimator(td).reshape(-1)
    assert (batch["option_posterior"][:, 1] > 0).all()
    out = loss(batch)
    agent.zero_grad()
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    for part, grad in _heads_grad_rows(agent, 1).items():
        assert (grad > 0) == (eta > 0), (part, grad)
    for part, grad in _heads_grad_rows(agent, 0).items():
        assert grad > 0, part


# -- behaviour overrides, keys, errors -------------------------------------------------------


def test_posterior_follows_the_behaviour_overrides():
    """fixed_option: pi^H is the point mass, so P_t = 1[w = fixed]; termination disabled:
    pi^H(. | s_t, w_{t-1}) = 1[w = w_{t-1}] off is_init."""
    torch.manual_seed(4)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(8,))
    estimator = MOCEstimator.from_agent(agent, gamma=0.9, lmbda=0.9, behaviour=agent.executor)
    td = _rollout(agent, 4, seed=4, fixed_option=2)
    agent.executor.fixed_option = 2
    posterior = estimator(td)["option_posterior"]
    torch.testing.assert_close(posterior, one_hot(torch.full(td.shape, 2), 3))
    agent.executor.fixed_option = None
    agent.executor.termination_enabled = False
    td = _rollout(agent, 4, seed=4)
    posterior = estimator(td)["option_posterior"]
    inside = ~td["is_init"].squeeze(-1)
    torch.testing.assert_close(posterior[inside], one_hot(td["prev_option"][inside], 3))
    assert (posterior[~inside] < 1).all()


def test_estimator_given_a_stage_behaviour_matches_the_executor_in_that_stage():
    """behaviour=StageBehaviour(...): the posteriors and multi-option targets of an estimator
    over an executor in that stage, bit for bit (the rules are StageBehaviour's)."""
    torch.manual_seed(7)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(8,))
    td = _rollout(agent, 4, seed=7, fixed_option=2)
    stage = StageBehaviour(fixed_option=2, termination_enabled=False)
    given = MOCEstimator.from_agent(agent, gamma=0.9, lmbda=0.9, behaviour=stage)(td.clone())
    agent.executor.stage_behaviour = stage
    live = MOCEstimator.from_agent(agent, gamma=0.9, lmbda=0.9, behaviour=agent.executor)
    read = live(td.clone())
    agent.executor.stage_behaviour = StageBehaviour()
    for key in MULTI_KEYS:
        assert torch.equal(given[key], read[key]), key
    torch.testing.assert_close(given["option_posterior"], one_hot(torch.full(td.shape, 2), 3))


def test_a_fixed_option_overriding_another_takes_the_whole_posterior():
    """A fixed stage that begins mid-episode (w_{t-1} != fixed at a step that is not an
    episode start): the behaviour switches for certain (beta = 1), so P_t = 1[w = fixed] there
    too, not the point mass on w_{t-1} of a never-terminating option; the losses stay finite."""
    torch.manual_seed(6)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(8,))
    agent.executor.termination_enabled = False
    td = _rollout(agent, 4, seed=6, fixed_option=2)
    td["prev_option"][:, 0] = torch.tensor([0, 1])  # the free stage's last options
    td["is_init"][:, 0] = False
    agent.executor.fixed_option = 2
    loss = MOCLoss(agent, **COEFFS).make_value_estimator(gamma=0.9, lmbda=0.9)
    loss.value_estimator(td)
    torch.testing.assert_close(td["option_posterior"], one_hot(torch.full(td.shape, 2), 3))
    assert all(torch.isfinite(value).all() for value in loss(td).values())


def test_keys_estimator_on_demand_and_errors():
    torch.manual_seed(5)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, hidden=(8,))
    td = _rollout(agent, 4, seed=5)
    loss = MOCLoss(agent, **COEFFS).make_value_estimator(gamma=0.9, lmbda=0.9)
    expected = loss(td.clone())  # runs the MOCEstimator itself
    assert all(key not in td.keys() for key in MULTI_KEYS)
    renamed = loss.value_estimator(td.clone()).rename_key_("option_posterior", "posterior")
    loss.set_keys(option_posterior="posterior")
    assert loss.value_estimator.tensor_keys.option_posterior == "posterior"
    out = loss(renamed)
    torch.testing.assert_close(out["loss_objective"], expected["loss_objective"])
    with pytest.raises(KeyError, match="MOCEstimator"):
        loss(renamed.exclude("posterior"))
    with pytest.raises(ValueError, match="eta"):
        MOCLoss(agent, eta=-0.1)
    with pytest.raises(TypeError, match="make_value_estimator"):
        MOCLoss(agent, gamma=0.9)
    with pytest.raises(ValueError, match="not supported"):
        MOCLoss(agent).make_value_estimator("td0")


# -- 4. both layouts on a batched Pendulum rollout -------------------------------------------


@pytest.mark.parametrize("parameterisation", ["shared", "per_option_heads"])
def test_batched_pendulum_rollout_with_both_layouts(parameterisation):
    torch.manual_seed(6)
    env = TransformedEnv(SerialEnv(2, lambda: GymEnv("Pendulum-v1")), StepCounter(max_steps=5))
    env.append_transform(make_option_transforms(3))
    env.set_seed(6)
    agent = build_option_agent(
        env.observation_spec,
        env.action_spec_unbatched,
        3,
        hidden=(16,),
        parameterisation=parameterisation,
    )
    loss = MOCLoss(agent, eta=0.9, normalize_advantage=True, **COEFFS)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch = env.rollout(12, agent.executor, break_when_any_done=False)
    env.close()
    assert batch.shape == (2, 12) and batch["is_init"][:, 1:].any()  # resets inside the batch
    batch = loss.value_estimator(batch)
    for key in MULTI_KEYS:
        assert batch[key].shape == (2, 12, 3) and torch.isfinite(batch[key]).all(), key
    torch.testing.assert_close(batch["option_posterior"].sum(-1), torch.ones(2, 12))
    flat = batch.reshape(-1)
    for index in torch.randperm(flat.numel()).split(8):
        out = loss(flat[index])
        agent.zero_grad()
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        grads = [p.grad for p in agent.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads)
    out = loss(flat)
    assert out["clip_fraction"].item() == 0.0 and abs(out["kl_approx"].item()) < 1e-6
