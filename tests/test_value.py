"""OptionGAE against an independent python loop (done / truncated handling) and TorchRL's GAE."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from test_modules_tabular import one_hot, tabular_agent
from torchrl.data import Bounded
from torchrl.objectives.value import GAE

from optionrl.modules import StageBehaviour, build_option_agent
from optionrl.objectives import OptionGAE

S, K, A = 5, 3, 2


def _softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def _rollout(rng, batch, time):
    states = rng.integers(0, S, size=(batch, time))
    next_states = rng.integers(0, S, size=(batch, time))
    options = rng.integers(0, K, size=(batch, time))
    rewards = rng.normal(size=(batch, time))
    # env 0: terminated at t=2, truncated at t=4; env 1: truncated at t=1, last step terminated.
    terminated = np.zeros((batch, time), dtype=bool)
    truncated = np.zeros((batch, time), dtype=bool)
    terminated[0, 2] = True
    truncated[0, 4] = True
    truncated[1, 1] = True
    terminated[1, time - 1] = True
    return states, next_states, options, rewards, terminated, truncated


def _contiguous(rollout):
    """The rollout as a collector records it: s_t = s'_{t-1} except after an episode's end,
    where s_t is a reset state (the random draw, moved off s'_{t-1} if it fell on it)."""
    states, next_states, *rest = rollout
    terminated, truncated = rest[-2:]
    states = states.copy()
    done = terminated | truncated
    for t in range(1, states.shape[1]):
        before = next_states[:, t - 1]
        reset = np.where(states[:, t] == before, (before + 1) % S, states[:, t])
        states[:, t] = np.where(done[:, t - 1], reset, before)
    return (states, next_states, *rest)


def _as_tensordict(states, next_states, options, rewards, terminated, truncated):
    batch, time = states.shape
    done = terminated | truncated
    return TensorDict(
        {
            "observation": one_hot(states, S),
            "option": torch.as_tensor(options),
            "next": {
                "observation": one_hot(next_states, S),
                "reward": torch.as_tensor(rewards, dtype=torch.float32).unsqueeze(-1),
                "done": torch.as_tensor(done).unsqueeze(-1),
                "terminated": torch.as_tensor(terminated).unsqueeze(-1),
                "truncated": torch.as_tensor(truncated).unsqueeze(-1),
            },
        },
        batch_size=[batch, time],
    )


def _reference(
    tables,
    rollout,
    gamma,
    lmbda,
    mode,
    behaviour_beta=None,
    behaviour_option=None,
    option_probs=None,
):
    """Plain loop: delta = r + g (1-term) U(s', w) - Q(s, w); A = delta + g l (1-done) A'.

    ``behaviour_beta`` replaces beta in U; ``behaviour_option`` makes V(s') = Q(s', option);
    ``option_probs`` [S, K] replaces softmax(omega) as the policy over options in V.
    """
    _, beta_logits, q, omega = tables
    states, next_states, options, rewards, terminated, truncated = rollout
    beta = 1 / (1 + np.exp(-beta_logits)) if behaviour_beta is None else behaviour_beta
    pi_omega = _softmax(omega) if option_probs is None else option_probs

    def v(s):
        return q[s].max() if mode == "max" else (pi_omega[s] * q[s]).sum()

    def v_behaviour(s):
        return v(s) if behaviour_option is None else q[s, behaviour_option]

    batch, time = states.shape
    adv = np.zeros((batch, time))
    opt_adv = np.zeros((batch, time))
    for b in range(batch):
        running = 0.0
        for t in reversed(range(time)):
            s, s1, w = states[b, t], next_states[b, t], options[b, t]
            u = (1 - beta[s1, w]) * q[s1, w] + beta[s1, w] * v_behaviour(s1)
            delta = rewards[b, t] + gamma * (0.0 if terminated[b, t] else u) - q[s, w]
            done = terminated[b, t] or truncated[b, t]
            running = delta + (0.0 if done else gamma * lmbda * running)
            adv[b, t] = running
            opt_adv[b, t] = q[s, w] - v(s)
    target = adv + q[states, options]
    return adv, target, opt_adv


@pytest.mark.parametrize("contiguous", [False, True], ids=["any_states", "collector_layout"])
@pytest.mark.parametrize("lmbda", [0.0, 0.8, 1.0])
@pytest.mark.parametrize("mode", ["policy", "max"])
def test_option_gae_matches_python_loop(mode, lmbda, contiguous):
    # any_states: s_t drawn apart from s'_{t-1} (equal by chance only); collector_layout: the
    # states repeat but after resets, so Q and pi_Omega at s_t come from the next-state pass
    rng = np.random.default_rng(1)
    tables = (
        rng.normal(size=(S, K, A)),
        rng.normal(size=(S, K)),
        rng.normal(size=(S, K)),
        rng.normal(size=(S, K)),
    )
    agent = tabular_agent(*tables)
    rollout = _rollout(rng, batch=2, time=7)
    if contiguous:
        rollout = _contiguous(rollout)
    td = _as_tensordict(*rollout)
    gamma = 0.9
    estimator = OptionGAE.from_agent(
        agent,
        gamma=gamma,
        lmbda=lmbda,
        state_value=mode,
    )
    estimator(td)
    adv, target, opt_adv = _reference(tables, rollout, gamma, lmbda, mode)
    np.testing.assert_allclose(td["advantage"].squeeze(-1), adv, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["value_target"].squeeze(-1), target, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["option_advantage"].squeeze(-1), opt_adv, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("fixed_option", [None, 2])
@pytest.mark.parametrize("termination_enabled", [True, False])
def test_option_gae_honours_the_behaviour_overrides(termination_enabled, fixed_option):
    """Stage 1 (beta = 0, fixed option): U(s', w) = Q(s', w) and V(s') = Q(s', fixed); an
    option w != fixed is overridden at s' (beta(s', w) = 1): U(s', w) = Q(s', fixed)."""
    rng = np.random.default_rng(3)
    tables = tuple(rng.normal(size=shape) for shape in [(S, K, A), (S, K), (S, K), (S, K)])
    agent = tabular_agent(*tables)
    agent.executor.termination_enabled = termination_enabled
    agent.executor.fixed_option = fixed_option
    rollout = _rollout(rng, batch=2, time=7)
    td = _as_tensordict(*rollout)
    OptionGAE.from_agent(
        agent,
        gamma=0.9,
        lmbda=0.7,
        behaviour=agent.executor,
    )(td)
    beta = 1 / (1 + np.exp(-tables[1])) if termination_enabled else np.zeros((S, K))
    if fixed_option is not None:
        beta[:, np.arange(K) != fixed_option] = 1.0
    adv, _, _ = _reference(
        tables, rollout, 0.9, 0.7, "policy", behaviour_beta=beta, behaviour_option=fixed_option
    )
    np.testing.assert_allclose(td["advantage"].squeeze(-1), adv, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("fixed_option", [None, 2])
@pytest.mark.parametrize("termination_enabled", [True, False])
def test_option_gae_takes_a_stage_behaviour_or_reads_the_executors(
    termination_enabled, fixed_option
):
    """behaviour=StageBehaviour(...) gives the targets of an executor in that stage, bit for
    bit; an estimator built over the executor reads its stage at each call."""
    rng = np.random.default_rng(4)
    tables = tuple(rng.normal(size=shape) for shape in [(S, K, A), (S, K), (S, K), (S, K)])
    agent = tabular_agent(*tables)
    td = _as_tensordict(*_rollout(rng, batch=2, time=7))
    stage = StageBehaviour(fixed_option, termination_enabled)
    fixed = OptionGAE.from_agent(agent, gamma=0.9, lmbda=0.7, behaviour=stage)
    assert fixed.stage_behaviour is stage
    given = fixed(td.clone())
    live = OptionGAE.from_agent(agent, gamma=0.9, lmbda=0.7, behaviour=agent.executor)
    assert live.stage_behaviour == StageBehaviour()
    agent.executor.stage_behaviour = stage  # after the estimator was built
    assert live.stage_behaviour == stage
    read = live(td.clone())
    for key in ("advantage", "value_target", "option_advantage"):
        assert torch.equal(given[key], read[key]), key


class _RowCounter(torch.nn.Module):
    """Wraps a part's network to record how many rows each call evaluates."""

    def __init__(self, module):
        super().__init__()
        self.module, self.rows = module, []

    def forward(self, *inputs):
        self.rows.append(inputs[0].shape[:-1].numel())
        return self.module(*inputs)


def test_option_gae_evaluates_the_networks_once_per_distinct_state(monkeypatch):
    # collector layout, 2 envs x 7 steps, 3 episode ends (env 0 at t = 2 and 4, env 1 at t = 1):
    # the current states needing their own pass are t = 0 (2 rows) and the 3 after the ends
    rng = np.random.default_rng(4)
    tables = tuple(rng.normal(size=shape) for shape in [(S, K, A), (S, K), (S, K), (S, K)])
    agent = tabular_agent(*tables)
    rollout = _contiguous(_rollout(rng, batch=2, time=7))
    critic = _RowCounter(agent.critic.module)
    option_policy = _RowCounter(agent.option_policy.module)
    monkeypatch.setattr(agent.critic, "module", critic)
    monkeypatch.setattr(agent.option_policy, "module", option_policy)
    td = OptionGAE.from_agent(agent, gamma=0.9, lmbda=0.8)(_as_tensordict(*rollout))
    assert critic.rows == [14, 5] and option_policy.rows == [14, 5]  # next states, fresh ones
    adv, target, opt_adv = _reference(tables, rollout, 0.9, 0.8, "policy")
    np.testing.assert_allclose(td["advantage"].squeeze(-1), adv, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["value_target"].squeeze(-1), target, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["option_advantage"].squeeze(-1), opt_adv, rtol=1e-5, atol=1e-6)
    # a state that differs from the stored next state by one feature is evaluated on its own
    td = _as_tensordict(*rollout)
    td["observation"][1, 3, 0] += 0.5
    critic.rows.clear()
    OptionGAE.from_agent(agent, gamma=0.9, lmbda=0.8)(td)
    assert critic.rows == [14, 6]


def test_truncation_bootstraps_but_termination_does_not():
    """Same data, one step flipped from terminated to truncated: only delta at that step moves."""
    rng = np.random.default_rng(2)
    tables = (rng.normal(size=(S, K, A)), rng.normal(size=(S, K)), rng.normal(size=(S, K)), None)
    agent = tabular_agent(*tables)
    rollout = _rollout(rng, batch=2, time=7)
    estimator = OptionGAE.from_agent(
        agent,
        gamma=0.9,
        lmbda=0.0,
    )
    td_term = estimator(_as_tensordict(*rollout))
    states, next_states, options, rewards, terminated, truncated = rollout
    terminated, truncated = terminated.copy(), truncated.copy()
    terminated[0, 2], truncated[0, 2] = False, True
    td_trunc = estimator(
        _as_tensordict(states, next_states, options, rewards, terminated, truncated)
    )
    diff = (td_trunc["advantage"] - td_term["advantage"]).squeeze(-1)
    assert diff[0, 2] != 0
    diff[0, 2] = 0
    assert torch.count_nonzero(diff) == 0


def test_single_option_reduces_to_torchrl_gae():
    """K = 1: U(s', w) = Q(s', w) for any beta, so OptionGAE is TorchRL's GAE on Q."""
    torch.manual_seed(0)
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 1, hidden=(16, 16))
    batch, time = 3, 9
    done = torch.zeros(batch, time, 1, dtype=torch.bool)
    terminated = torch.zeros_like(done)
    done[0, 3] = terminated[0, 3] = True
    done[1, 5] = True  # truncation
    td = TensorDict(
        {
            "observation": torch.randn(batch, time, 4),
            "option": torch.zeros(batch, time, dtype=torch.int64),
            "next": {
                "observation": torch.randn(batch, time, 4),
                "reward": torch.randn(batch, time, 1),
                "done": done,
                "terminated": terminated,
            },
        },
        batch_size=[batch, time],
    )
    ours = OptionGAE.from_agent(
        agent,
        gamma=0.97,
        lmbda=0.9,
    )(td.clone())
    value_net = TensorDictModule(
        agent.critic.module, in_keys=["observation"], out_keys=["state_value"]
    )
    theirs = GAE(gamma=0.97, lmbda=0.9, value_network=value_net)(td.clone())
    torch.testing.assert_close(ours["advantage"], theirs["advantage"], rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(ours["value_target"], theirs["value_target"], rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(ours["option_advantage"], torch.zeros(batch, time, 1))


def test_option_gae_rejects_bad_inputs():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 2, hidden=(8,))
    with pytest.raises(ValueError, match="gamma"):
        OptionGAE.from_agent(
            agent,
            gamma=1.5,
            lmbda=0.9,
        )
    estimator = OptionGAE.from_agent(
        agent,
        gamma=0.9,
        lmbda=0.9,
    )
    with pytest.raises(ValueError, match="time dimension"):
        estimator(TensorDict({"observation": torch.zeros(4)}, batch_size=[]))
    with pytest.raises(ValueError, match="not an accepted key"):
        estimator.set_keys(rewards="r")
