"""DACLoss and DACGAE: hand-computed master policy, values, advantages and surrogate; the exact
reduction to TorchRL's ClipPPOLoss / GAE with one option; gradient routing; stage overrides;
both network layouts on a batched Pendulum rollout."""

import math
import statistics

import numpy as np
import pytest
import torch
from option_batches import policy_and_critic_gradients, single_option_batch, torchrl_clip_ppo
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from test_modules_tabular import one_hot, tabular_agent
from torchrl.data import Bounded
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.value import GAE

from optionrl import make_option_transforms
from optionrl.modules import PART_NAMES, StageBehaviour, build_option_agent
from optionrl.objectives.dac import DACGAE, DACLoss, acting_option_choice, master_policy

# ---------------------------------------------------------------------------------------------
# A hand-made batch: 3 one-hot states, K = 2 options, B = 2 rows of T = 3 steps.
# Row 0 runs one episode (init, continue with w = 1, switch to w = 0); row 1 terminates at t = 1
# and starts a new episode at t = 2.
# ---------------------------------------------------------------------------------------------
Q = [[1.0, -0.5], [0.2, 0.8], [-1.0, 2.0]]
BETA = [[0.2, 0.6], [0.5, 0.25], [0.9, 0.4]]  # beta(s, w)
OMEGA = [[0.3, 0.7], [0.6, 0.4], [0.5, 0.5]]  # pi_Omega(w | s)
STATES = [[0, 1, 2], [2, 0, 1]]
NEXT_STATES = [[1, 2, 0], [0, 2, 2]]
IS_INIT = [[True, False, False], [True, False, True]]
PREV = [[1, 1, 1], [1, 0, 0]]  # the entries at is_init steps must be ignored
OPTIONS = [[1, 1, 0], [0, 0, 1]]
REWARDS = [[1.0, -0.5, 2.0], [0.5, 1.5, -1.0]]
TERMINATED = [[False, False, False], [False, True, False]]
# what the executor stored at collection (an older policy): beta_old(s_t, w_{t-1}) and
# pi_Omega,old(w_t | s_t); the termination_prob of is_init steps must be ignored
OLD_BETA = [[0.99, 0.3, 0.5], [0.7, 0.1, 0.2]]
OLD_OMEGA = [[0.5, 0.6, 0.45], [0.4, 0.35, 0.8]]
B, T, S, K, A = 2, 3, 3, 2, 2
EPS, MASTER_COEFF, MASTER_ENTROPY_COEFF = 0.2, 1.5, 0.3


def _logit(p):
    return math.log(p / (1 - p))


def _hand_agent():
    rng = np.random.default_rng(0)
    beta_logits = np.array([[_logit(b) for b in row] for row in BETA])
    omega_logits = np.log(np.array(OMEGA))
    return tabular_agent(rng.normal(size=(S, K, A)), beta_logits, np.array(Q), omega_logits)


def _hand_batch() -> TensorDict:
    f32 = torch.float32
    return TensorDict(
        {
            "observation": one_hot(STATES, S),
            "prev_option": torch.tensor(PREV),
            "option": torch.tensor(OPTIONS),
            "is_init": torch.tensor(IS_INIT).unsqueeze(-1),
            "termination_prob": torch.tensor(OLD_BETA, dtype=f32),
            "option_log_prob": torch.tensor(OLD_OMEGA, dtype=f32).log(),
            "action": torch.zeros(B, T, dtype=torch.int64),
            "action_log_prob": torch.full((B, T), -0.7),
            "next": {
                "observation": one_hot(NEXT_STATES, S),
                "reward": torch.tensor(REWARDS, dtype=f32).unsqueeze(-1),
                "done": torch.tensor(TERMINATED).unsqueeze(-1),
                "terminated": torch.tensor(TERMINATED).unsqueeze(-1),
            },
        },
        batch_size=[B, T],
    )


def _pi_high(beta, omega, s, prev, init, w):
    """pi^H(w | s, prev): pi_Omega at is_init, else continue w.p. 1 - beta or redraw."""
    if init:
        return omega[s][w]
    return (1 - beta[s][prev]) * (w == prev) + beta[s][prev] * omega[s][w]


def _reference_advantages(q, beta, omega, rollout, gamma, lmbda):
    """Plain loops, with U(s', w) = (1 - beta(s', w)) Q(s', w) + beta(s', w) V(s'),
    V(s') = sum_k pi_Omega(k | s') Q(s', k): delta^L = r + g U - Q(s, w) and
    delta^H = r + g U - sum_k pi^H(k | s, prev) Q(s, k), each summed with weights (g lambda)^n."""
    states, next_states, is_init, prev, options, rewards, terminated, done = rollout
    n_options = len(q[0])
    adv_low = [[0.0] * len(row) for row in states]
    adv_high = [[0.0] * len(row) for row in states]
    for b in range(len(states)):
        run_low = run_high = 0.0
        for t in reversed(range(len(states[b]))):
            s, s1, w = states[b][t], next_states[b][t], options[b][t]
            v1 = sum(omega[s1][k] * q[s1][k] for k in range(n_options))
            u = (1 - beta[s1][w]) * q[s1][w] + beta[s1][w] * v1
            v_high = sum(
                _pi_high(beta, omega, s, prev[b][t], is_init[b][t], k) * q[s][k]
                for k in range(n_options)
            )
            bootstrap = 0.0 if terminated[b][t] else gamma * u
            decay = 0.0 if done[b][t] else gamma * lmbda
            run_low = rewards[b][t] + bootstrap - q[s][w] + decay * run_low
            run_high = rewards[b][t] + bootstrap - v_high + decay * run_high
            adv_low[b][t], adv_high[b][t] = run_low, run_high
    return adv_low, adv_high


def _hand_rollout():
    return STATES, NEXT_STATES, IS_INIT, PREV, OPTIONS, REWARDS, TERMINATED, TERMINATED


def _hand_loss(gamma, lmbda, normalize):
    """loss_master, loss_master_entropy, master_clip_fraction and termination_prob by hand."""
    _, adv_high = _reference_advantages(Q, BETA, OMEGA, _hand_rollout(), gamma, lmbda)
    adv = [a for row in adv_high for a in row]
    if normalize:
        mean, std = statistics.mean(adv), statistics.stdev(adv)
        adv = [(a - mean) / std for a in adv]
    surrogate, entropies, clipped, betas = [], [], 0, []
    for i, (b, t) in enumerate((b, t) for b in range(B) for t in range(T)):
        s, prev, init, w = STATES[b][t], PREV[b][t], IS_INIT[b][t], OPTIONS[b][t]
        new = _pi_high(BETA, OMEGA, s, prev, init, w)
        old_omega, old_beta = OLD_OMEGA[b][t], OLD_BETA[b][t]
        old = old_omega if init else (1 - old_beta) * (w == prev) + old_beta * old_omega
        ratio = new / old
        clipped += not 1 - EPS <= ratio <= 1 + EPS
        surrogate.append(-min(ratio * adv[i], min(max(ratio, 1 - EPS), 1 + EPS) * adv[i]))
        probs = [_pi_high(BETA, OMEGA, s, prev, init, k) for k in range(K)]
        entropies.append(-sum(p * math.log(p) for p in probs))
        if not init:
            betas.append(BETA[s][prev])
    return {
        "loss_master": MASTER_COEFF * statistics.mean(surrogate),
        "loss_master_entropy": -MASTER_ENTROPY_COEFF * statistics.mean(entropies),
        "master_clip_fraction": clipped / (B * T),
        "termination_prob": statistics.mean(betas),
    }


def _hand_loss_module(agent, normalize=False):
    return DACLoss(
        agent,
        clip_epsilon=EPS,
        master_coeff=MASTER_COEFF,
        master_entropy_coeff=MASTER_ENTROPY_COEFF,
        normalize_advantage=normalize,
    )


def test_master_policy_matches_hand_computation():
    agent = _hand_agent()
    td = _hand_batch()
    is_init = td["is_init"].squeeze(-1)
    prev = torch.where(is_init, 0, td["prev_option"])
    loss = _hand_loss_module(agent)
    beta, probs = acting_option_choice(loss.values, td, prev, agent.executor)
    stay = torch.nn.functional.one_hot(prev, K).float()
    pi_high = master_policy(beta.unsqueeze(-1), stay, probs, is_init.unsqueeze(-1))
    expected = [
        [[_pi_high(BETA, OMEGA, STATES[b][t], PREV[b][t], IS_INIT[b][t], w) for w in range(K)]]
        for b in range(B)
        for t in range(T)
    ]
    np.testing.assert_allclose(pi_high.detach().reshape(B * T, 1, K), expected, rtol=1e-6)
    # e.g. row 0, t = 1: continue option 1 w.p. (1 - 0.25) + 0.25 * 0.4 = 0.85
    assert pi_high[0, 1, 1].item() == pytest.approx(0.85, rel=1e-6)


@pytest.mark.parametrize("lmbda", [0.0, 0.8])
def test_dac_gae_matches_hand_computation(lmbda):
    gamma = 0.9
    loss = _hand_loss_module(_hand_agent()).make_value_estimator(gamma=gamma, lmbda=lmbda)
    td = loss.value_estimator(_hand_batch())
    adv_low, adv_high = _reference_advantages(Q, BETA, OMEGA, _hand_rollout(), gamma, lmbda)
    np.testing.assert_allclose(td["master_advantage"].squeeze(-1), adv_high, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["advantage"].squeeze(-1), adv_low, rtol=1e-5, atol=1e-6)
    # spelled out for row 0, t = 2 (s = 2, w_{t-1} = 1, w_t = 0, s' = 0, last step):
    # V^H = (1 - 0.4) Q(2, 1) + 0.4 (0.5 Q(2, 0) + 0.5 Q(2, 1)) = 1.2 + 0.2 = 1.4
    # U(s' = 0, w = 0) = (1 - 0.2) 1.0 + 0.2 (0.3 * 1.0 + 0.7 * -0.5) = 0.79
    expected = 2.0 + gamma * 0.79 - 1.4
    assert td["master_advantage"][0, 2, 0].item() == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("lmbda", [0.0, 0.8])
def test_dac_gae_bootstraps_through_a_truncation_with_two_options(lmbda):
    """Row 0 truncated after t = 1 (a time limit, not a terminal state), a new episode at t = 2:
    both TD errors at t = 1 still bootstrap from U(s', w_t), and neither trace crosses it."""
    gamma = 0.9
    truncated = [[False, True, False], [False, False, False]]
    done = [[True if (b, t) == (0, 1) else TERMINATED[b][t] for t in range(T)] for b in range(B)]
    is_init = [[True, False, True], [True, False, True]]
    td = _hand_batch()
    td["is_init"] = torch.tensor(is_init).unsqueeze(-1)
    td["next", "done"] = torch.tensor(done).unsqueeze(-1)
    td["next", "truncated"] = torch.tensor(truncated).unsqueeze(-1)
    loss = _hand_loss_module(_hand_agent()).make_value_estimator(gamma=gamma, lmbda=lmbda)
    out = loss.value_estimator(td)
    rollout = (STATES, NEXT_STATES, is_init, PREV, OPTIONS, REWARDS, TERMINATED, done)
    adv_low, adv_high = _reference_advantages(Q, BETA, OMEGA, rollout, gamma, lmbda)
    np.testing.assert_allclose(out["master_advantage"].squeeze(-1), adv_high, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out["advantage"].squeeze(-1), adv_low, rtol=1e-5, atol=1e-6)
    # row 0, t = 1 (s = 1, w_{t-1} = w_t = 1, s' = 2): r + gamma U(2, 1) - Q(1, 1), no trace;
    # U(2, 1) = (1 - 0.4) 2.0 + 0.4 (0.5 * -1.0 + 0.5 * 2.0) = 1.4
    assert out["advantage"][0, 1, 0].item() == pytest.approx(-0.5 + gamma * 1.4 - 0.8, rel=1e-5)


@pytest.mark.parametrize("normalize", [False, True])
def test_master_surrogate_entropy_and_diagnostics_match_hand_computation(normalize):
    gamma, lmbda = 0.9, 0.8
    loss = _hand_loss_module(_hand_agent(), normalize).make_value_estimator(
        gamma=gamma, lmbda=lmbda
    )
    out = loss(loss.value_estimator(_hand_batch()))
    expected = _hand_loss(gamma, lmbda, normalize)
    assert expected["master_clip_fraction"] == 0.5  # ratios 1.4, 1.25 and 0.5 leave [0.8, 1.2]
    for key, value in expected.items():
        assert out[key].item() == pytest.approx(value, rel=1e-5), key


def test_master_surrogate_clips_on_the_hand_batch():
    """The hand batch exercises the clip: without it the master loss would differ."""
    gamma, lmbda = 0.9, 0.8
    loss = _hand_loss_module(_hand_agent()).make_value_estimator(gamma=gamma, lmbda=lmbda)
    out = loss(loss.value_estimator(_hand_batch()))
    wide = _hand_loss_module(_hand_agent())
    wide.clip_epsilon = 0.99
    out_wide = wide.make_value_estimator(gamma=gamma, lmbda=lmbda)(_hand_batch())
    assert abs(out["loss_master"].item() - out_wide["loss_master"].item()) > 1e-3


# ---------------------------------------------------------------------------------------------
# One option: DAC is TorchRL's PPO.
# ---------------------------------------------------------------------------------------------
def _single_option_setup(distribution, seed=0):
    agent, td = single_option_batch(distribution, seed)
    td["master_advantage"] = torch.randn(td.shape[0], 1)
    return agent, td


@pytest.mark.parametrize("normalize_advantage", [False, True])
@pytest.mark.parametrize("distribution", ["normal", "categorical", "tanh_normal"])
def test_single_option_dac_equals_torchrl_clip_ppo(distribution, normalize_advantage):
    """K = 1: pi^H = 1, so the low terms are ClipPPOLoss's and the master terms are constants
    (loss_master = -mean A^H, zero entropy) with zero gradient; total gradients agree."""
    agent, td = _single_option_setup(distribution)
    entropy = distribution != "tanh_normal"  # TanhNormal entropy is a random MC estimate
    ours = DACLoss(
        agent,
        clip_epsilon=0.2,
        entropy_coeff=0.01 if entropy else 0.0,
        critic_coeff=1.0,
        normalize_advantage=normalize_advantage,
    )
    theirs = torchrl_clip_ppo(agent, entropy, normalize_advantage)
    out_ours, out_theirs = ours(td), theirs(td)
    assert out_theirs["clip_fraction"] > 0
    for key in ["loss_objective", "loss_critic", "clip_fraction"] + (
        ["loss_entropy"] if entropy else []
    ):
        torch.testing.assert_close(out_ours[key], out_theirs[key], rtol=1e-6, atol=1e-7)
    master_advantage = td["master_advantage"].squeeze(-1)
    if normalize_advantage:
        master_advantage = (master_advantage - master_advantage.mean()) / master_advantage.std()
    torch.testing.assert_close(out_ours["loss_master"], -master_advantage.mean())
    assert abs(out_ours["loss_master_entropy"].item()) < 1e-8
    assert out_ours["master_clip_fraction"].item() == 0.0

    agent.zero_grad()
    (out_ours["loss_master"] + out_ours["loss_master_entropy"]).backward()
    for name, param in agent.named_parameters():
        assert param.grad is None or param.grad.abs().max() < 1e-10, name

    grads = policy_and_critic_gradients
    for g_ours, g_theirs in zip(grads(agent, ours(td)), grads(agent, theirs(td)), strict=True):
        torch.testing.assert_close(g_ours, g_theirs, rtol=1e-5, atol=1e-7)


def test_single_option_dac_gae_is_torchrl_gae():
    """K = 1: V^H = U = Q, so A^H = A^L = TorchRL's GAE advantage on Q (episode ends included)."""
    torch.manual_seed(0)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 1, hidden=(16, 16))
    batch, time = 3, 9
    done = torch.zeros(batch, time, 1, dtype=torch.bool)
    terminated = torch.zeros_like(done)
    done[0, 3] = terminated[0, 3] = True
    done[1, 5] = True  # truncation
    is_init = torch.zeros_like(done)
    is_init[:, 0] = True
    is_init[0, 4] = is_init[1, 6] = True
    td = TensorDict(
        {
            "observation": torch.randn(batch, time, 4),
            "option": torch.zeros(batch, time, dtype=torch.int64),
            "prev_option": torch.zeros(batch, time, dtype=torch.int64),
            "is_init": is_init,
            "next": {
                "observation": torch.randn(batch, time, 4),
                "reward": torch.randn(batch, time, 1),
                "done": done,
                "terminated": terminated,
            },
        },
        batch_size=[batch, time],
    )
    ours = DACGAE.from_agent(agent, gamma=0.97, lmbda=0.9)(td.clone())
    value_net = TensorDictModule(
        agent.critic.module, in_keys=["observation"], out_keys=["state_value"]
    )
    theirs = GAE(gamma=0.97, lmbda=0.9, value_network=value_net)(td.clone())
    torch.testing.assert_close(ours["advantage"], theirs["advantage"], rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(ours["master_advantage"], theirs["advantage"], rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(ours["value_target"], theirs["value_target"], rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Gradient routing, both network layouts.
# ---------------------------------------------------------------------------------------------
TERM_TO_PARTS = {
    "loss_objective": {"intra_option_policy"},
    "loss_entropy": {"intra_option_policy"},
    "loss_critic": {"critic"},
    "loss_master": {"termination", "option_policy"},
    "loss_master_entropy": {"termination", "option_policy"},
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
    td["master_advantage"] = torch.randn(n, 1)
    td["value_target"] = torch.randn(n, 1)
    return td.exclude("next")


@pytest.mark.parametrize("parameterisation", ["shared", "per_option_heads"])
@pytest.mark.parametrize("term", list(TERM_TO_PARTS))
def test_each_term_moves_only_its_parts(term, parameterisation):
    torch.manual_seed(0)
    agent = build_option_agent(
        4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16, 16), parameterisation=parameterisation
    )
    out = DACLoss(agent, entropy_coeff=0.01)(_mlp_batch(agent))  # c_H > 0: loss_entropy moves pi
    out[term].backward()
    for part in PART_NAMES:
        grads = [p.grad for p in agent.parameters_of(part)]
        moved = any(g is not None and g.abs().sum() > 0 for g in grads)
        assert moved == (part in TERM_TO_PARTS[term]), (term, part)


# ---------------------------------------------------------------------------------------------
# Stage overrides of the executor.
# ---------------------------------------------------------------------------------------------
def _override_rollout(agent, fixed_option, seed=0, held=True):
    """A [2, 6] batch acted by the executor (with its overrides) on random one-hot states;
    ``held=False``: the fixed option takes over from random w_{t-1} (a fixed stage that begins
    mid-episode)."""
    rng = np.random.default_rng(seed)
    n_states, n_options, (batch, time) = 4, agent.n_options, (2, 6)
    states = rng.integers(0, n_states, size=(batch, time))
    next_states = rng.integers(0, n_states, size=(batch, time))
    is_init = rng.random((batch, time)) < 0.2
    is_init[:, 0] = True
    prev = rng.integers(0, n_options, size=(batch, time))
    if fixed_option is not None and held:
        prev[:] = fixed_option  # an episode acted with a fixed option only ever held it
    terminated = np.zeros((batch, time), dtype=bool)
    terminated[0, 2] = True
    rewards = rng.normal(size=(batch, time))
    td = TensorDict(
        {
            "observation": one_hot(states, n_states),
            "prev_option": torch.as_tensor(prev),
            "is_init": torch.as_tensor(is_init).unsqueeze(-1),
        },
        batch_size=[batch, time],
    )
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        agent.executor(td)
    td["next", "observation"] = one_hot(next_states, n_states)
    td["next", "reward"] = torch.as_tensor(rewards, dtype=torch.float32).unsqueeze(-1)
    td["next", "done"] = torch.as_tensor(terminated).unsqueeze(-1)
    td["next", "terminated"] = torch.as_tensor(terminated).unsqueeze(-1)
    rollout = (
        states.tolist(),
        next_states.tolist(),
        is_init.tolist(),
        prev.tolist(),
        td["option"].tolist(),
        rewards.tolist(),
        terminated.tolist(),
        terminated.tolist(),
    )
    return td, rollout


def _override_case(seed, termination_enabled, fixed_option, rollout_seed=0, held=True):
    """Random tables of 4 states x 3 options ((beta logits, Q, pi_Omega logits) returned), the
    tabular agent acting with the overrides, and its batch (:func:`_override_rollout`)."""
    rng = np.random.default_rng(seed)
    pi, beta_logits, q, omega_logits = (
        rng.normal(size=(4, 3, 2)),
        rng.normal(size=(4, 3)),
        rng.normal(size=(4, 3)),
        rng.normal(size=(4, 3)),
    )
    agent = tabular_agent(pi, beta_logits, q, omega_logits)
    agent.executor.termination_enabled = termination_enabled
    agent.executor.fixed_option = fixed_option
    td, rollout = _override_rollout(agent, fixed_option, seed=rollout_seed, held=held)
    return (beta_logits, q, omega_logits), agent, td, rollout


def _assert_reference_advantages(agent, td, rollout, q, beta, omega):
    """DACLoss's estimator gives the python reference's A^L and A^H with the behaviour's
    ``beta`` and ``omega`` tables; returns the loss."""
    loss = DACLoss(agent).make_value_estimator(gamma=0.9, lmbda=0.7)
    loss.value_estimator(td)
    adv_low, adv_high = _reference_advantages(
        q.tolist(), beta.tolist(), omega.tolist(), rollout, 0.9, 0.7
    )
    np.testing.assert_allclose(td["master_advantage"].squeeze(-1), adv_high, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["advantage"].squeeze(-1), adv_low, rtol=1e-5, atol=1e-6)
    return loss


@pytest.mark.parametrize(
    ("termination_enabled", "fixed_option"), [(True, None), (False, None), (True, 1), (False, 1)]
)
def test_stage_overrides_follow_the_behaviour(termination_enabled, fixed_option):
    """Disabled termination: beta = 0; fixed option: pi_Omega = 1[w = fixed]. V^H, U and pi^H
    use the overrides, the stored pi^H_old reproduces the behaviour exactly (ratio 1), and the
    master terms move only the parts the behaviour actually used."""
    (beta_logits, q, omega_logits), agent, td, rollout = _override_case(
        4, termination_enabled, fixed_option
    )
    n_states, n_options = q.shape
    beta = 1 / (1 + np.exp(-beta_logits)) if termination_enabled else np.zeros_like(beta_logits)
    omega = np.exp(omega_logits) / np.exp(omega_logits).sum(-1, keepdims=True)
    if fixed_option is not None:
        omega = np.eye(n_options)[[fixed_option] * n_states]
    loss = _assert_reference_advantages(agent, td, rollout, q, beta, omega)

    out = loss(td)
    assert out["master_clip_fraction"].item() == 0.0
    assert abs(out["master_kl_approx"].item()) < 1e-6
    master = out["loss_master"] + out["loss_master_entropy"]
    if master.requires_grad:  # not with a fixed option and no termination: pi^H is constant
        master.backward()
    moved = {
        part: any(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.parameters_of(part))
        for part in ("termination", "option_policy")
    }
    assert moved == {
        "termination": termination_enabled and fixed_option is None,
        "option_policy": fixed_option is None,
    }


@pytest.mark.parametrize(
    ("termination_enabled", "fixed_option"), [(True, None), (False, None), (True, 1), (False, 1)]
)
def test_acting_option_choice_is_the_stage_behaviours(termination_enabled, fixed_option):
    """acting_option_choice under a StageBehaviour: the termination head's beta and pi_Omega
    with the stage's overrides (StageBehaviour.termination_prob and .option_probs), the same
    as under an executor in that stage."""
    _, agent, td, _ = _override_case(4, termination_enabled, fixed_option)
    loss = DACLoss(agent)
    is_init = td["is_init"].squeeze(-1)
    prev = torch.where(is_init, 0, td["prev_option"])
    stage = StageBehaviour(fixed_option, termination_enabled)
    beta, probs = acting_option_choice(loss.values, td, prev, stage)
    head_beta = loss.values.beta(td, prev)
    head_probs = loss.values.option_dist(td, None).probs
    assert torch.equal(beta, stage.termination_prob(prev, lambda: head_beta))
    assert torch.equal(probs, stage.option_probs(lambda: head_probs, prev.shape, 3))
    held = torch.ones_like(prev, dtype=torch.bool) if fixed_option is None else prev == fixed_option
    if fixed_option is not None:
        assert (probs[..., fixed_option] == 1).all() and probs.sum().item() == prev.numel()
        assert (beta[~held] == 1).all()  # a forced switch
    if not termination_enabled:
        assert (beta[held] == 0).all()
    else:
        assert torch.equal(beta[held], head_beta[held])
    by_executor = acting_option_choice(loss.values, td, prev, agent.executor)
    assert torch.equal(by_executor[0], beta) and torch.equal(by_executor[1], probs)


@pytest.mark.parametrize("termination_enabled", [True, False])
def test_a_fixed_option_overriding_another_is_a_forced_switch(termination_enabled):
    """A fixed stage that begins mid-episode: where w_{t-1} != fixed off is_init the executor
    stores beta = 1 and b = True, and V^H, U and pi^H take beta(s, w) = 1 for every w != fixed:
    the advantages of the python reference with that beta, a ratio of 1 and finite losses
    (pi^H(fixed | s, w_{t-1}) = 0 would make the master ratio 0/0)."""
    fixed = 1
    (beta_logits, q, _), agent, td, rollout = _override_case(
        5, termination_enabled, fixed, rollout_seed=1, held=False
    )
    n_states, n_options = q.shape
    is_init, prev = np.array(rollout[2]), np.array(rollout[3])
    switched = ~is_init & (prev != fixed)
    assert switched.any() and (~is_init & (prev == fixed)).any()
    termination = td["termination"].numpy()
    assert termination[switched].all() and not termination[is_init].any()
    if not termination_enabled:  # then the switches are the only terminations
        np.testing.assert_array_equal(termination, switched)
    assert (td["termination_prob"][torch.as_tensor(switched)] == 1).all()

    beta = 1 / (1 + np.exp(-beta_logits)) if termination_enabled else np.zeros_like(beta_logits)
    beta[:, np.arange(n_options) != fixed] = 1.0  # the forced switch
    omega = np.eye(n_options)[[fixed] * n_states]
    loss = _assert_reference_advantages(agent, td, rollout, q, beta, omega)
    out = loss(td)
    assert all(torch.isfinite(value).all() for value in out.values())
    assert out["master_clip_fraction"].item() == 0.0
    assert abs(out["master_kl_approx"].item()) < 1e-6


# ---------------------------------------------------------------------------------------------
# Batched [B, T] rollouts of a real environment, both layouts.
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("parameterisation", ["shared", "per_option_heads"])
def test_batched_pendulum_rollout_both_layouts(parameterisation):
    torch.manual_seed(0)
    env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(3))
    env.set_seed(0)
    agent = build_option_agent(
        env.observation_spec,
        env.action_spec_unbatched,
        3,
        hidden=(16,),
        parameterisation=parameterisation,
    )
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch = torch.stack([env.rollout(10, agent.executor) for _ in range(2)])  # [B=2, T=10]
    loss = DACLoss(agent, normalize_advantage=True).make_value_estimator(gamma=0.99, lmbda=0.95)
    full = loss.value_estimator(batch.clone())
    assert full["master_advantage"].shape == (2, 10, 1)
    rows = torch.stack([loss.value_estimator(batch[i].clone()) for i in range(2)])
    for key in ("master_advantage", "advantage", "value_target"):
        torch.testing.assert_close(full[key], rows[key])

    minibatch = full.reshape(-1)[torch.randperm(20)[:8]]  # the trainer's layout
    for data in (full, minibatch):
        out = loss(data)
        assert out["master_clip_fraction"].item() == 0.0
        assert abs(out["master_kl_approx"].item()) < 1e-6
        agent.zero_grad()
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        for part in PART_NAMES:
            grads = [p.grad for p in agent.parameters_of(part)]
            assert any(g is not None and g.abs().sum() > 0 for g in grads), part
            assert all(torch.isfinite(g).all() for g in grads if g is not None), part


# ---------------------------------------------------------------------------------------------
# Construction, keys and the value estimator.
# ---------------------------------------------------------------------------------------------
def test_dac_validates_arguments_and_inputs():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, hidden=(8,))
    with pytest.raises(TypeError, match=r"make_value_estimator\(gamma=\.\.\., lmbda=\.\.\.\)"):
        DACLoss(agent, gamma=0.9)
    with pytest.raises(ValueError, match="clip_epsilon"):
        DACLoss(agent, clip_epsilon=1.5)
    with pytest.raises(ValueError, match="not both"):
        DACLoss(agent, critic=agent.critic)
    eps_agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, option_policy="epsilon_greedy")
    with pytest.raises(ValueError, match="softmax"):
        DACLoss(eps_agent)
    loss = DACLoss(agent)
    with pytest.raises(ValueError, match="state_value"):
        loss.make_value_estimator(state_value="max")
    with pytest.raises(ValueError, match="not supported"):
        loss.make_value_estimator("gae")
    with pytest.raises(KeyError, match="master_advantage"):
        loss(_mlp_batch(agent).exclude("master_advantage"))
    with pytest.raises(KeyError, match="termination_prob"):
        loss(_mlp_batch(agent).exclude("termination_prob"))


def test_default_estimator_and_set_keys_reach_dac_gae():
    agent = _hand_agent()
    loss = _hand_loss_module(agent)
    estimator = loss.value_estimator  # built on first use, as in TorchRL
    assert isinstance(estimator, DACGAE)
    assert (estimator.gamma, estimator.lmbda) == (0.99, 0.95)
    assert estimator.terms is loss.values and estimator.behaviour is agent.executor
    expected = loss(_hand_batch())  # the estimator runs inside the loss when "advantage" is absent
    loss.set_keys(master_advantage="adv_high", termination_prob="beta_old")
    assert loss.value_estimator.tensor_keys.master_advantage == "adv_high"
    renamed = _hand_batch().rename_key_("termination_prob", "beta_old")
    written = loss.value_estimator(renamed.clone()).keys()
    assert "adv_high" in written and "master_advantage" not in written
    torch.testing.assert_close(loss(renamed)["loss_master"], expected["loss_master"])
