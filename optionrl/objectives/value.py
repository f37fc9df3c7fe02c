"""Option-aware generalised advantage estimation (Bacon et al. 2017; Klissarov et al. 2017).

With Q = Q_Omega, beta, pi_Omega evaluated with the current networks (no gradient):

    V(s)       = sum_w pi_Omega(w | s) Q(s, w)              (``state_value="policy"``)
               = max_w Q(s, w)                              (``state_value="max"``)
    U(s', w)   = (1 - beta(s', w)) Q(s', w) + beta(s', w) (V(s') - c)   (:func:`continuation_value`)
    delta_t    = r_t + gamma (1 - terminated_{t+1}) U(s_{t+1}, w_t) - Q(s_t, w_t)
    A_t        = delta_t + gamma lambda (1 - done_{t+1}) A_{t+1}   (GAE, cut at episode ends)
    value_target_t     = A_t + Q(s_t, w_t)
    option_advantage_t = Q(s_t, w_t) - V(s_t)

With the deliberation cost c = 0 (the default) U is Bacon et al. 2017's eq. 3; c > 0 charges c
at each termination inside the return, Harb et al. 2018's deliberation cost in its reward form
(their Q_U: the value of a switch is V(s') - c), so Q, the targets and every advantage price
the switches in; the margin xi of the termination loss is its counterpart in the termination
gradient.

Stage overrides of the behaviour (``behaviour`` = the acting :class:`OptionExecutor`, whose
``stage_behaviour`` is read at each call, or a
:class:`~optionrl.modules.behaviour.StageBehaviour`): U is formed with the behaviour's beta^b and
V^b (:mod:`optionrl.modules.behaviour`, where the rules live). With termination disabled the
behaviour never terminates, so beta(s', w) = 0 and U = Q; with a fixed option pi_Omega is a point
mass, so V(s') = Q(s', fixed), and an option w != fixed is overridden at once: beta(s', w) = 1,
U(s', w) = Q(s', fixed). The targets then evaluate the policy that actually acted (paper
Sec. VI-A stage 1: K_f fixed, beta = 0).

A truncated (done, not terminated) step still bootstraps from U(s_{t+1}, w_t), where s_{t+1}
is the ``("next", obs)`` entry. The recursion is TorchRL's GAE recursion with
``state_value = Q(s_t, w_t)`` and ``next_state_value = U(s_{t+1}, w_t)``, evaluated by
:func:`gae_scan`; with one option it is TorchRL's GAE up to float round-off (V = Q, so U = Q
for any beta).

In a collector's rollout the state of step t is the next state of step t - 1, except at t = 0
and after a reset, so Q and pi_Omega are evaluated once per distinct state
(:func:`fresh_steps`, :func:`from_next_states`), as TorchRL's ``shifted`` value estimation
does, but with the repetition checked (exact comparison of the stored observations) rather
than assumed: 3 network passes over the rollout instead of 5.

Input: a tensordict whose last batch dimension is time (TorchRL collector layout).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn

from optionrl import keys
from optionrl.modules.agent import OptionAgent
from optionrl.modules.behaviour import StageBehaviour, stage_behaviour_of
from optionrl.modules.executor import OptionExecutor
from optionrl.modules.protocols import (
    CriticPart,
    IntraOptionPart,
    OptionPolicyPart,
    TerminationPart,
    check_part,
)
from optionrl.objectives.diversity import option_diversity, policy_observation_keys

#: The discount of every option loss's estimator unless ``make_value_estimator(gamma=...)`` says
#: otherwise, and the default of ``algo.gamma``: 0.99, the value of PPO's MuJoCo runs (Schulman
#: et al. 2017, Table 3), of A3C and A2OC (Mnih et al. 2016; Harb et al. 2018) and of TorchRL's
#: estimators, an effective horizon of 1 / (1 - gamma) = 100 steps.
DEFAULT_GAMMA: float = 0.99

StateValueMode = Literal["policy", "max"]
STATE_VALUE_MODES: tuple[str, ...] = ("policy", "max")


def gather_option(values: torch.Tensor, option: torch.Tensor) -> torch.Tensor:
    """values[..., w] for values [*B, K] and option [*B] -> [*B]."""
    return values.gather(-1, option.unsqueeze(-1)).squeeze(-1)


def continuation_value(
    q: torch.Tensor, v: torch.Tensor, beta: torch.Tensor, deliberation_cost: float = 0.0
) -> torch.Tensor:
    """U_c(s', w) = (1 - beta(s', w)) Q(s', w) + beta(s', w) (V(s') - c): the value of arriving
    in s' under option w, which continues with probability 1 - beta and otherwise pays the
    deliberation cost c and re-chooses (Bacon et al. 2017 eq. 3 at c = 0, bit for bit;
    Harb et al. 2018 for c > 0). Every estimator forms U here.

    Examples:
        >>> continuation_value(torch.tensor(2.0), torch.tensor(1.0), torch.tensor(0.25), 0.5)
        tensor(1.6250)
    """
    return (1.0 - beta) * q + beta * (v - deliberation_cost)


def gae_scan(
    gamma: float,
    lmbda: float,
    value: torch.Tensor,
    next_value: torch.Tensor,
    reward: torch.Tensor,
    done: torch.Tensor,
    terminated: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(A, A + value) of GAE for [*B, T, 1] inputs, time at dim -2:

        delta_t = r_t + gamma (1 - terminated_t) next_value_t - value_t
        A_t     = delta_t + c_t A_{t+1},   c_t = gamma lambda (1 - done_t),   A_T = 0

    (``done`` / ``terminated`` / ``reward`` are the ``("next", ...)`` entries of step t). The
    linear recursion is evaluated as a log-depth scan: with C_t the product of c over the s
    steps from t, the pass with shift s = 1, 2, 4, ... sets A_t += C_t A_{t+s} and
    C_t <- C_t C_{t+s}, so after it A_t sums the deltas up to t + 2s - 1. Each A_t has the terms
    of TorchRL's ``generalized_advantage_estimate`` loop, combined in another order (float
    round-off only), in ceil(log2 T) vectorised passes instead of T Python steps; unlike
    ``vec_generalized_advantage_estimate`` it does not cut the discount filter at 1e-7 and
    needs no special case for lmbda = 0.
    """
    shapes = [tuple(x.shape) for x in (value, next_value, reward, done, terminated)]
    if len(set(shapes)) > 1 or shapes[0][-1:] != (1,):
        raise ValueError(
            "GAE needs value, next value, reward, done and terminated of one shape [*B, T, 1]; "
            f"got {shapes}"
        )
    dtype = value.dtype
    advantage = (reward + gamma * (~terminated).to(dtype) * next_value - value).squeeze(-1)
    coef = (gamma * lmbda) * (~done).to(dtype).squeeze(-1)
    steps = advantage.shape[-1]
    shift = 1
    while shift < steps:
        advantage[..., : steps - shift] += coef[..., : steps - shift] * advantage[..., shift:]
        rest = steps - 2 * shift  # the products still needed by the next pass
        if rest > 0:
            coef = coef[..., :rest] * coef[..., shift : shift + rest]
        shift *= 2
    advantage = advantage.unsqueeze(-1)
    return advantage, advantage + value


def fresh_steps(tensordict: TensorDictBase, obs_keys: Sequence[str]) -> torch.Tensor:
    """Boolean mask [*B, T]: True where s_t is not s'_{t-1}, the next state stored one step
    earlier (compared exactly over every entry of ``obs_keys``), and at t = 0.

    Time is the last batch dimension. In a collector's rollout only t = 0 and the steps after a
    reset are fresh; in shuffled or hand-made data any step may be.
    """
    batch = tensordict.batch_size
    time_dim, steps = len(batch) - 1, batch[-1]
    keys = list(dict.fromkeys(obs_keys))
    device = tensordict.get(keys[0]).device if keys else tensordict.device
    fresh = torch.ones(batch, dtype=torch.bool, device=device)
    if steps < 2:
        return fresh
    repeated = torch.ones_like(fresh.narrow(time_dim, 1, steps - 1))
    next_td = tensordict.get("next")
    for key in keys:
        now = tensordict.get(key).narrow(time_dim, 1, steps - 1)
        before = next_td.get(key).narrow(time_dim, 0, steps - 1)
        repeated &= (now == before).reshape(*repeated.shape, -1).all(-1)
    fresh.narrow(time_dim, 1, steps - 1).copy_(~repeated)
    return fresh


def from_next_states(
    next_values: torch.Tensor,
    fresh: torch.Tensor,
    evaluate: Callable[[torch.Tensor], torch.Tensor],
) -> torch.Tensor:
    """f(s_t) [*B, T, ...] from ``next_values`` = f(s'_t): f(s'_{t-1}) where the state repeats,
    ``evaluate(fresh)`` (f at the rows ``fresh`` selects, in order) where it does not.

    Equal to evaluating f at every s_t up to float round-off (a network's output for one row
    does not depend on the rest of its batch but for the order of a sum).
    """
    time_dim = fresh.ndim - 1
    steps = fresh.shape[-1]
    values = torch.empty_like(next_values)
    if steps > 1:
        values.narrow(time_dim, 1, steps - 1).copy_(next_values.narrow(time_dim, 0, steps - 1))
    values[fresh] = evaluate(fresh).to(values.dtype)
    return values


def check_state_value_mode(mode: str) -> None:
    """Raise ``ValueError`` unless ``mode`` is one of ``STATE_VALUE_MODES``."""
    if mode not in STATE_VALUE_MODES:
        raise ValueError(f"state_value must be one of {STATE_VALUE_MODES}, got {mode!r}")


def state_value(q: torch.Tensor, probs: torch.Tensor, mode: StateValueMode) -> torch.Tensor:
    """V(s) = sum_w pi_Omega(w|s) Q(s, w) (``"policy"``) or max_w Q(s, w) (``"max"``)."""
    if mode == "policy":
        return (probs * q).sum(-1)
    if mode == "max":
        return q.max(-1).values
    raise ValueError(f"state_value must be one of {STATE_VALUE_MODES}, got {mode!r}")


def observations(tensordict: TensorDictBase, obs_keys: Sequence[str]) -> list[torch.Tensor]:
    return [tensordict.get(k) for k in obs_keys]


def unique_keys(entries: Iterable[NestedKey]) -> list[NestedKey]:
    """``entries`` unravelled (``("next", ("a", "b"))`` -> ``("next", "a", "b")``), each once,
    in first-seen order: the form of a module's ``in_keys`` / ``out_keys``.

    Examples:
        >>> unique_keys(["option", ("next", "reward"), ("next", ("reward",)), "option"])
        ['option', ('next', 'reward')]
    """
    return list(dict.fromkeys(unravel_key(key) for key in entries))


def next_keys(entries: Iterable[NestedKey]) -> list[NestedKey]:
    """``entries`` under the ``"next"`` sub-tensordict (s_{t+1}'s step)."""
    return [("next", key) for key in entries]


def check_set_keys(owner: object, accepted: type, given: dict[str, NestedKey]) -> None:
    """Raise ``ValueError`` unless every name in ``given`` is a field of the ``accepted``
    dataclass and every value a tensordict key (a string or a tuple of strings)."""
    names = [field.name for field in fields(accepted)]
    for name, value in given.items():
        if name not in names:
            raise ValueError(
                f"{name} is not an accepted key of {type(owner).__name__}; accepted: {names}"
            )
        nested = isinstance(value, tuple) and bool(value) and all(isinstance(p, str) for p in value)
        if not (isinstance(value, str) or nested):
            raise ValueError(f"{name}: a tensordict key is a str or a tuple of str, got {value!r}")


class OptionValueTerms(nn.Module):
    """Q(s,.), beta(s, w), pi_Omega(.|s) and V(s) from the agent's networks at explicit states.

    Built once per loss and shared with that loss's :class:`OptionGAE` (``value_terms=``); it
    holds no configuration, so the V(s) rule is an argument of :meth:`v_value`.
    """

    def __init__(
        self,
        critic: CriticPart,
        termination: TerminationPart,
        option_policy: OptionPolicyPart,
    ):
        super().__init__()
        check_part(critic, CriticPart, "critic")
        check_part(termination, TerminationPart, "termination")
        check_part(option_policy, OptionPolicyPart, "option_policy")
        self.critic = critic
        self.termination = termination
        self.option_policy = option_policy

    def q_values(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self.critic.values(observations(tensordict, self.critic.observation_keys))

    def beta(self, tensordict: TensorDictBase, option: torch.Tensor) -> torch.Tensor:
        return self.termination.prob(
            observations(tensordict, self.termination.observation_keys), option
        )

    def option_dist(
        self, tensordict: TensorDictBase, q: torch.Tensor | None
    ) -> torch.distributions.Categorical:
        obs_keys = self.option_policy.observation_keys
        return self.option_policy.dist(observations(tensordict, obs_keys), q)

    def v_value(
        self,
        tensordict: TensorDictBase,
        q: torch.Tensor,
        mode: StateValueMode,
        probs: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """V(s) held constant (no gradient), from ``q`` = Q(s, .) at the same states and
        ``probs`` = pi_Omega(. | s) (evaluated here if not given)."""
        q = q.detach()
        if mode == "max":
            return q.max(-1).values
        if probs is None:
            probs = self.option_dist(tensordict, q).probs
        return state_value(q, probs.detach(), mode)


#: What an estimator or loss takes as ``behaviour``: the acting executor (its current
#: ``stage_behaviour``), a :class:`~optionrl.modules.behaviour.StageBehaviour`, or ``None`` (none).
Behaviour = OptionExecutor | StageBehaviour | None


def behaviour_beta(
    terms: OptionValueTerms,
    tensordict: TensorDictBase,
    option: torch.Tensor,
    behaviour: Behaviour,
) -> torch.Tensor:
    """beta(s, w) of the acting policy: the termination head's beta(s, w) under ``behaviour``'s
    stage overrides (:meth:`~optionrl.modules.behaviour.StageBehaviour.termination_prob`)."""
    return stage_behaviour_of(behaviour).termination_prob(
        option, lambda: terms.beta(tensordict, option)
    )


class OptionGAE(TensorDictModuleBase):
    """Option-aware GAE; see the module docstring for the equations.

    Writes ``advantage`` A_t, ``value_target`` A_t + Q(s_t, w_t) and ``option_advantage``
    Q(s_t, w_t) - V(s_t) (all [*B, T, 1]) into the input, in place, as TorchRL's ``GAE`` does.
    The losses build it with ``loss.make_value_estimator(gamma=..., lmbda=...)``.

    A TensorDict module as TorchRL's estimators (``ValueEstimatorBase``): :attr:`in_keys` are
    the entries it reads (the networks' observations at s_t and s_{t+1}, the option, the
    ``("next", ...)`` reward, done and terminated), :attr:`out_keys` those it writes; both follow
    :meth:`set_keys`.

    Args:
        gamma: discount.
        lmbda: GAE lambda (1.0 gives Monte-Carlo returns bootstrapped at the rollout end).
        critic, termination, option_policy: the agent's networks (evaluated without gradient).
        state_value: how V(s) is formed, ``"policy"`` (PPOC) or ``"max"`` (option-critic).
        behaviour: the acting executor (or a ``StageBehaviour``); its stage overrides are
            honoured in U(s', w) (see the module docstring).
        value_terms: an :class:`OptionValueTerms` to share (a loss passes its own) instead of
            ``critic``, ``termination`` and ``option_policy``.
        deliberation_cost: c >= 0 charged at each termination inside the return (default 0:
            none; see the module docstring).

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import OptionGAE, build_option_agent, make_option_transforms
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                            hidden=(8,))
        >>> rollout = env.rollout(6, agent.executor)
        >>> estimator = OptionGAE.from_agent(agent, gamma=0.99, lmbda=0.95,
        ...                                  behaviour=agent.executor)
        >>> rollout = estimator(rollout)
        >>> rollout["advantage"].shape, rollout["option_advantage"].shape
        (torch.Size([6, 1]), torch.Size([6, 1]))
        >>> q = agent.critic.values([rollout["observation"]]).gather(-1, rollout["option"][:, None])
        >>> torch.allclose(rollout["value_target"], rollout["advantage"] + q)
        True
    """

    @dataclass
    class _AcceptedKeys:
        """The tensordict keys :meth:`set_keys` configures, with their defaults.

        Attributes:
            advantage: A_t, written. Defaults to ``"advantage"``.
            value_target: A_t + Q(s_t, w_t), the critic's target, written. Defaults to
                ``"value_target"``.
            option_advantage: Q(s_t, w_t) - V(s_t), written. Defaults to
                ``"option_advantage"``.
            option: w_t, read. Defaults to ``"option"``.
            reward, done, terminated: read under ``"next"``. Default to ``"reward"``,
                ``"done"``, ``"terminated"``.
            option_diversity: D(s_{t+1}) of the diversity bonus, written under ``"next"`` (and
                reused if present) when ``diversity_bonus`` > 0. Defaults to
                ``"option_diversity"``.
        """

        advantage: NestedKey = keys.ADVANTAGE
        value_target: NestedKey = keys.VALUE_TARGET
        option_advantage: NestedKey = keys.OPTION_ADVANTAGE
        option: NestedKey = keys.OPTION
        reward: NestedKey = keys.REWARD
        done: NestedKey = keys.DONE
        terminated: NestedKey = keys.TERMINATED
        option_diversity: NestedKey = keys.OPTION_DIVERSITY

    default_keys = _AcceptedKeys

    def __init__(
        self,
        *,
        gamma: float,
        lmbda: float,
        critic: CriticPart | None = None,
        termination: TerminationPart | None = None,
        option_policy: OptionPolicyPart | None = None,
        state_value: StateValueMode = "policy",
        behaviour: Behaviour = None,
        value_terms: OptionValueTerms | None = None,
        deliberation_cost: float = 0.0,
        diversity_bonus: float = 0.0,
        policy: IntraOptionPart | None = None,
    ):
        super().__init__()
        if not diversity_bonus >= 0.0:
            raise ValueError(f"diversity_bonus must be >= 0, got {diversity_bonus}")
        if diversity_bonus > 0 and policy is None:
            raise ValueError(
                "diversity_bonus needs the intra-option policy (policy=...): the bonus is the "
                "options' diversity D(s') of their action distributions"
            )
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        if not 0.0 <= lmbda <= 1.0:
            raise ValueError(f"lmbda must be in [0, 1], got {lmbda}")
        if not deliberation_cost >= 0.0:
            raise ValueError(f"deliberation_cost must be >= 0, got {deliberation_cost}")
        check_state_value_mode(state_value)
        parts = {"critic": critic, "termination": termination, "option_policy": option_policy}
        if value_terms is None:
            missing = [name for name, part in parts.items() if part is None]
            if missing:
                raise ValueError(
                    f"OptionGAE needs critic, termination and option_policy (or value_terms); "
                    f"missing: {missing}"
                )
            value_terms = OptionValueTerms(critic, termination, option_policy)
        else:
            shared = {n: getattr(value_terms, n) for n in parts}
            other = [n for n, p in parts.items() if p is not None and p is not shared[n]]
            if other:
                raise ValueError(f"{other} differ from the modules of the given value_terms")
        self.gamma = gamma
        self.lmbda = lmbda
        self.deliberation_cost = float(deliberation_cost)
        self.diversity_bonus = float(diversity_bonus)
        self.policy = policy
        self.state_value = state_value
        self.terms = value_terms
        self.behaviour = behaviour
        self.tensor_keys = self._AcceptedKeys()

    @classmethod
    def from_agent(
        cls,
        agent: OptionAgent,
        *,
        gamma: float,
        lmbda: float,
        state_value: StateValueMode = "policy",
        behaviour: Behaviour = None,
    ) -> OptionGAE:
        """The estimator over ``agent``'s critic, termination head and policy over options."""
        return cls(
            gamma=gamma,
            lmbda=lmbda,
            critic=agent.critic,
            termination=agent.termination,
            option_policy=agent.option_policy,
            state_value=state_value,
            behaviour=behaviour,
        )

    def set_keys(self, **kwargs: NestedKey) -> None:
        """Rename entries (``name=key``, names of :class:`_AcceptedKeys`); checked first, so a
        bad name or key changes nothing."""
        check_set_keys(self, self._AcceptedKeys, kwargs)
        for name, value in kwargs.items():
            setattr(self.tensor_keys, name, unravel_key(value))

    def _read_keys(self) -> tuple[list[NestedKey], list[NestedKey]]:
        """(entries read at s_t's step, entries read under ``"next"``): what :attr:`in_keys`
        lists; an estimator that reads more extends both."""
        tk, terms = self.tensor_keys, self.terms
        now = [tk.option, *terms.critic.observation_keys, *terms.option_policy.observation_keys]
        later = [
            *terms.critic.observation_keys,
            *terms.option_policy.observation_keys,
            *terms.termination.observation_keys,
            tk.reward,
            tk.done,
            tk.terminated,
        ]
        if self.diversity_bonus > 0:
            later += policy_observation_keys(self.policy)
        return now, later

    @property
    def in_keys(self) -> list[NestedKey]:
        """Every entry :meth:`forward` reads, s_{t+1}'s as ``("next", key)``."""
        now, later = self._read_keys()
        return unique_keys([*now, *next_keys(later)])

    @property
    def out_keys(self) -> list[NestedKey]:
        """Every entry :meth:`forward` writes: advantage, value target, option advantage and,
        with a diversity bonus, ``("next", option_diversity)``."""
        tk = self.tensor_keys
        written = [tk.advantage, tk.value_target, tk.option_advantage]
        if self.diversity_bonus > 0:
            written += next_keys([tk.option_diversity])
        return unique_keys(written)

    def _behaviour_beta(self, tensordict: TensorDictBase, option: torch.Tensor) -> torch.Tensor:
        """beta(s, w) of the behaviour (:func:`behaviour_beta`)."""
        return behaviour_beta(self.terms, tensordict, option, self.behaviour)

    @property
    def stage_behaviour(self) -> StageBehaviour:
        """The behaviour's current stage overrides (none without a behaviour)."""
        return stage_behaviour_of(self.behaviour)

    def _behaviour_state_value(
        self, tensordict: TensorDictBase, q: torch.Tensor, probs: torch.Tensor | None = None
    ) -> torch.Tensor:
        """V(s) of the behaviour (:meth:`~optionrl.modules.behaviour.StageBehaviour.state_value`:
        Q(s, fixed) where it has a fixed option)."""
        return self.stage_behaviour.state_value(
            q, lambda: self.terms.v_value(tensordict, q, self.state_value, probs)
        )

    def _values(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, ...]:
        """Q(s_t, .), Q(s_{t+1}, .), V(s_t) and the behaviour's V(s_{t+1}), each network
        evaluated at the next states and at the fresh current states only."""
        next_td = tensordict.get("next")
        critic, option_policy = self.terms.critic, self.terms.option_policy
        q_next = self.terms.q_values(next_td)
        # pi_Omega(. | s) may read Q(s, .) (epsilon-greedy): its states include the critic's
        fresh = fresh_steps(tensordict, [*critic.observation_keys, *option_policy.observation_keys])

        def rows(obs_keys: Sequence[str], mask: torch.Tensor) -> list[torch.Tensor]:
            return [tensordict.get(k)[mask] for k in obs_keys]

        q = from_next_states(
            q_next, fresh, lambda mask: critic.values(rows(critic.observation_keys, mask))
        )
        probs = probs_next = None
        if self.state_value == "policy":
            probs_next = self.terms.option_dist(next_td, q_next).probs
            probs = from_next_states(
                probs_next,
                fresh,
                lambda mask: (
                    option_policy.dist(rows(option_policy.observation_keys, mask), q[mask]).probs
                ),
            )
        v = self.terms.v_value(tensordict, q, self.state_value, probs)
        v_next = self._behaviour_state_value(next_td, q_next, probs_next)
        return q, q_next, v, v_next

    def shaped_reward(self, tensordict: TensorDictBase) -> torch.Tensor:
        """r_t, plus eta D(s_{t+1}) with ``diversity_bonus`` eta > 0: DEOC's pseudo-reward
        (Kamat & Precup 2020) inside every target and advantage, D the options' diversity at
        the next state (:func:`~optionrl.objectives.diversity.option_diversity`). DEOC mixes
        (1 - tau) r + tau D; this adds eta D to r, the same up to the return's scale 1 / (1 -
        tau) (eta = tau / (1 - tau)). D(s_{t+1}) is computed once and kept in the input as
        ``("next", option_diversity)``."""
        reward = tensordict.get(("next", self.tensor_keys.reward))
        if self.diversity_bonus == 0:
            return reward
        diversity_key = ("next", self.tensor_keys.option_diversity)
        diversity = tensordict.get(diversity_key, None)
        if diversity is None:
            diversity = option_diversity(self.policy, tensordict.get("next"))
            diversity = diversity.reshape(reward.shape).to(reward.dtype)
            tensordict.set(diversity_key, diversity)
        return reward + self.diversity_bonus * diversity

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims < 1:
            raise ValueError(
                "OptionGAE needs a tensordict with a time dimension (last batch dim), "
                f"got batch_size={tuple(tensordict.batch_size)}"
            )
        tk = self.tensor_keys
        next_td = tensordict.get("next")
        option = tensordict.get(tk.option)
        q, q_next, v, v_next = self._values(tensordict)
        beta_next = self._behaviour_beta(next_td, option)
        u_next = continuation_value(
            gather_option(q_next, option), v_next, beta_next, self.deliberation_cost
        )
        q_taken = gather_option(q, option)

        reward = self.shaped_reward(tensordict)
        feature_shape = reward.shape[tensordict.batch_dims :]
        if feature_shape != (1,):
            raise ValueError(
                f"OptionGAE expects a scalar reward of shape [*B, T, 1], got {tuple(reward.shape)}"
            )
        advantage, value_target = gae_scan(
            self.gamma,
            self.lmbda,
            q_taken.unsqueeze(-1),
            u_next.unsqueeze(-1).to(reward.dtype),
            reward,
            next_td.get(tk.done),
            next_td.get(tk.terminated),
        )
        option_advantage = q_taken - v
        tensordict.set(tk.advantage, advantage)
        tensordict.set(tk.value_target, value_target)
        tensordict.set(tk.option_advantage, option_advantage.unsqueeze(-1))
        return tensordict
