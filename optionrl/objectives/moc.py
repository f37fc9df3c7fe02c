"""MOC: multi-updates option-critic (Klissarov & Precup 2021), in the PPOC form.

Every option is updated from every transition, in proportion to the probability that it was the
option in force (the "multi-updates" of the paper); the PPO machinery is PPOC's
(:class:`~optionrl.objectives.PPOCLoss`), the form the paper's continuous-control MOC builds on.
Notation as in :mod:`optionrl.objectives.base`, K options, eta in [0, 1].

Option occupancy (call-and-return: keep w_{t-1} unless it terminates, then draw from pi_Omega):

    pi^H(w | s_t, w_{t-1}) = (1 - beta(s_t, w_{t-1})) 1[w = w_{t-1}]
                             + beta(s_t, w_{t-1}) pi_Omega(w | s_t)

with beta := 1 where ``is_init`` (the first option of an episode is drawn from pi_Omega). The
posterior of the option given the action it produced (Bayes' rule over the K options):

    P_t(w) = pi^H(w | s_t, w_{t-1}) pi_old(a_t | s_t, w)
             / sum_w' pi^H(w' | s_t, w_{t-1}) pi_old(a_t | s_t, w')

(``option_posterior``), so sum_w P_t(w) = 1. The update weights mix it with the sampled option:

    m_t(w) = eta P_t(w) + (1 - eta) 1[w = w_t]

eta = 0 updates only the sampled option (PPOC exactly), eta = 1 every option by its posterior.

Per-option targets, with U(s', w) = (1 - beta(s', w)) Q(s', w) + beta(s', w) V(s') as in
:class:`~optionrl.objectives.OptionGAE` (including its stage overrides):

    G_t(w)   = r_t + gamma (1 - terminated_{t+1}) U(s_{t+1}, w)     for w != w_t
    G_t(w_t) = value_target_t of OptionGAE (the GAE lambda-return of the option that acted)
    A_t(w)   = G_t(w) - Q(s_t, w)          (``multi_advantage``; ``multi_value_target`` = G_t)

For w != w_t only the first step is evidence about w (from s_{t+1} on the trajectory followed
w_t's continuation), so the target is the one-step intra-option target of Sutton, Precup & Singh
1999 (intra-option Q-learning, which the paper extends): it needs no estimate beyond Q, beta and
pi_Omega, and its posterior-weighted expectation is the intra-option Bellman backup of Q(s_t, w).
The option that acted keeps PPOC's lambda-return.

Loss terms (scalars; their sum is the total loss), with the ratio of every option
rho_t(w) = pi(a_t | s_t, w) / pi_old(a_t | s_t, w):

* ``loss_objective``   = mean_t sum_w m_t(w) -min(rho_t(w) A_t(w), clip(rho_t(w)) A_t(w)),
  clip to [1 - eps, 1 + eps];
* ``loss_entropy``     = -c_H mean_t sum_w m_t(w) H(pi(. | s_t, w));
* ``loss_critic``      = c_Q mean_t sum_w m_t(w) d(Q(s_t, w), G_t(w));
* ``loss_termination`` = c_beta mean_{t: not is_init} sum_w m'_t(w) beta(s_t, w) (Q(s_t, w) - V(s_t)
  + xi), m'_t(w) = eta P_{t-1}(w) + (1 - eta) 1[w = w_{t-1}] (``prev_option_posterior`` P_{t-1};
  the option in force at t-1 is the one whose termination is evaluated at s_t, and s_t depends
  on it only through a_{t-1}; at a rollout's first step P_{t-1} := 1[w = w_{t-1}]);
* ``loss_option_policy``, ``loss_option_entropy``: PPOC's, unchanged (pi_Omega learns from the
  steps where it chose, on A^Omega_t = Q(s_t, w_t) - V(s_t)).

With ``normalize_advantage`` A is standardised with its m-weighted mean and (frequency-weighted,
unbiased) standard deviation over the minibatch, which is ``terms.standardize`` at eta = 0.

Reductions (``tests/test_moc_loss.py``): eta = 0 gives m_t = 1[w = w_t], and K = 1 gives
P_t = 1; either way every term is PPOCLoss's, and with one option TorchRL's ``ClipPPOLoss``.

Old log-probabilities: rho_t(w) needs pi_old(a_t | s_t, w) for every w under the policy that
collected the batch, which is gone after the first optimiser step. :class:`MOCEstimator` (the
loss's ``value_estimator``) therefore evaluates the intra-option policy on all K options once, on
the whole batch before the epochs, and stores ``multi_action_log_prob`` [*B, K]; its w_t column
is the stored ``action_log_prob`` itself, so the sampled option's ratio is PPOC's exactly. The
posteriors (P_t, P_{t-1}) and targets are computed in the same pass, under the behaviour
(``agent.executor``'s ``stage_behaviour`` overrides are honoured, as in OptionGAE: the rules
of :class:`~optionrl.modules.behaviour.StageBehaviour`), and stay fixed during the epochs like
the advantages.

Choices checked against the authors' code (github mklissa/MOC). Their PPO code
(``continuous_control/baselines/ppoc_int/pposgd_simple.py``, ``traj_segment_generator`` and the
surrogate; ``vision_miniworld/baselines/ppo2_options/model.py``) weights option w by
pi^H(w | s_t, w_{t-1}) times the importance ratio pi(a_t | s_t, w) / pi(a_t | s_t, w_t) (and,
as they reuse w_t's advantage for every w, a ratio for the next option choice), and draws one
Bernoulli(eta) per update to choose between that and the sampled option alone; their
tabular code (``diagnostic_experiments/main.py``) uses the mixture eta pi^H + (1 - eta) 1[w = w_t]
directly. Here m_t is that mixture (the expectation of the Bernoulli choice), and P_t is the
conditional expectation of their weight given a_t over w_t ~ P_t: sum_{w_t} P_t(w_t) pi^H(w)
pi(a_t|w) / pi(a_t|w_t) = P_t(w). It has the same mean and, by Rao-Blackwell, no more variance;
it is bounded by 1 and sums to 1, so the loss keeps PPOC's scale for every eta. Their code
updates only the sampled option's termination; here the terminations get the multi-update too
(m'_t), which eta = 0 turns off. Their critic regresses every option's value on w_t's
lambda-return, weighted by the same ratio times pi^H(w); here an option w != w_t is regressed on
its own one-step target r_t + gamma U(s_{t+1}, w) weighted by m_t(w), which in expectation is
option w's on-policy intra-option backup (its P_t-weighted share of the evidence that it acted).

Reference: M. Klissarov, D. Precup, "Flexible Option Learning", NeurIPS 2021 (arXiv:2112.03097).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives.utils import distance_loss

from optionrl import keys
from optionrl.modules.agent import OptionAgent
from optionrl.modules.protocols import (
    IntraOptionPart,
    check_part,
)
from optionrl.objectives import terms
from optionrl.objectives.base import OptionLossBase
from optionrl.objectives.diversity import policy_observation_keys
from optionrl.objectives.ppoc import PPOCLoss
from optionrl.objectives.value import (
    Behaviour,
    OptionGAE,
    StateValueMode,
    continuation_value,
    gather_option,
    state_value,
    unique_keys,
)

#: log pi_old(a_t | s_t, w) for every option w, [*B, K].
MULTI_ACTION_LOG_PROB = "multi_action_log_prob"
#: P_t(w) = P(w_t = w | s_t, w_{t-1}, a_t), [*B, K].
OPTION_POSTERIOR = "option_posterior"
#: P_{t-1}(w), the posterior of the option in force at t-1 (one-hot at a rollout's start), [*B, K].
PREV_OPTION_POSTERIOR = "prev_option_posterior"
#: A_t(w) = G_t(w) - Q(s_t, w) for every option w, [*B, K].
MULTI_ADVANTAGE = "multi_advantage"
#: G_t(w), the critic target of every option, [*B, K].
MULTI_VALUE_TARGET = "multi_value_target"


def option_grid(batch_size: torch.Size, n_options: int, device: torch.device) -> torch.Tensor:
    """[*B, K] int64 tensor whose last dim is 0, ..., K - 1 (every option at every step)."""
    return torch.arange(n_options, device=device).expand(*batch_size, n_options)


def expand_options(
    tensordict: TensorDictBase, entries: Sequence[NestedKey], n_options: int
) -> TensorDictBase:
    """The ``entries`` of a [*B] tensordict repeated over a trailing option dim: [*B, K]."""
    return tensordict.select(*entries).unsqueeze(-1).expand(*tensordict.batch_size, n_options)


def all_options_dist(
    policy: IntraOptionPart, tensordict: TensorDictBase, action_key: str
) -> tuple[torch.distributions.Distribution, torch.Tensor]:
    """pi(. | s_t, w) for every option w (batch [*B, K]) and the action a_t repeated over w."""
    n_options = policy.n_options
    expanded = expand_options(tensordict, [*policy_observation_keys(policy), action_key], n_options)
    device = tensordict.get(action_key).device
    expanded.set(policy.option_key, option_grid(tensordict.batch_size, n_options, device))
    return policy.get_dist(expanded), expanded.get(action_key)


def mix_weights(posterior: torch.Tensor, option: torch.Tensor, eta: float) -> torch.Tensor:
    """m(w) = eta P(w) + (1 - eta) 1[w = option], [*B, K]."""
    sampled = torch.nn.functional.one_hot(option, posterior.shape[-1]).to(posterior.dtype)
    return eta * posterior + (1.0 - eta) * sampled


def weighted_sum(weights: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """sum_w m(w) x(w) over the last dim; entries of weight 0 are skipped (not 0 * x, which is
    NaN for an infinite x such as the log-probability of an impossible action)."""
    return torch.where(weights > 0, weights * values, 0.0).sum(-1)


def weighted_standardize(values: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """(A - mu) / max(sigma, eps) with the m-weighted mean mu and unbiased std sigma.

    mu = sum m A / sum m, sigma^2 = sum m (A - mu)^2 / (sum m - 1) (frequency weights); for
    one-hot weights this is :func:`terms.standardize` of the selected entries (same eps).
    """
    total = weights.sum()
    mean = weighted_sum(weights, values).sum() / total
    variance = weighted_sum(weights, (values - mean) ** 2).sum() / (total - 1.0)
    eps = torch.finfo(torch.float).resolution
    return (values - mean) / variance.sqrt().clamp_min(eps)


class MOCEstimator(OptionGAE):
    """OptionGAE plus the per-option quantities of MOC (see the module docstring).

    On a [*B, T] batch (time last) it writes, besides OptionGAE's ``advantage``,
    ``value_target`` and ``option_advantage`` (unchanged), the [*B, T, K] entries
    ``multi_action_log_prob`` log pi_old(a_t | s_t, .), ``option_posterior`` P_t,
    ``prev_option_posterior`` P_{t-1}, ``multi_advantage`` A_t(.) and ``multi_value_target``
    G_t(.). Run it once on the whole batch before the PPO epochs (the losses' minibatches then
    carry these entries); :class:`MOCLoss` builds it as its ``value_estimator``.

    Args:
        gamma, lmbda, critic, termination, option_policy, state_value, behaviour, value_terms:
            as :class:`OptionGAE`.
        policy: the intra-option policy pi(a | s, w) whose log-probabilities are stored.

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import build_option_agent, make_option_transforms
        >>> from optionrl.objectives.moc import MOCEstimator
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(3))
        >>> agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 3,
        ...                            hidden=(8,))
        >>> with torch.no_grad():
        ...     rollout = env.rollout(6, agent.executor)
        >>> estimator = MOCEstimator.from_agent(agent, gamma=0.99, lmbda=0.95)
        >>> rollout = estimator(rollout)
        >>> rollout["option_posterior"].shape, rollout["multi_advantage"].shape
        (torch.Size([6, 3]), torch.Size([6, 3]))
        >>> torch.allclose(rollout["option_posterior"].sum(-1), torch.ones(6))
        True
        >>> sampled = rollout["multi_advantage"].gather(-1, rollout["option"][:, None])
        >>> torch.equal(sampled, rollout["advantage"])  # the acting option keeps its GAE
        True
    """

    @dataclass
    class _AcceptedKeys(OptionGAE._AcceptedKeys):
        """OptionGAE's keys and MOC's, with their defaults.

        Attributes:
            prev_option: w_{t-1}, read. Defaults to ``"prev_option"``.
            is_init: an episode's first step, read. Defaults to ``"is_init"``.
            action: a_t, read. Defaults to the policy's ``action_key`` (``"action"``).
            sample_log_prob: log pi_old(a_t | s_t, w_t), read. Defaults to the policy's
                ``log_prob_key`` (``"action_log_prob"``).
            multi_action_log_prob, option_posterior, prev_option_posterior, multi_advantage,
                multi_value_target: the [*B, K] entries of the class docstring, written.
                Default to their names.
        """

        prev_option: NestedKey = keys.PREV_OPTION
        is_init: NestedKey = keys.IS_INIT
        action: NestedKey = keys.ACTION
        sample_log_prob: NestedKey = keys.ACTION_LOG_PROB
        multi_action_log_prob: NestedKey = MULTI_ACTION_LOG_PROB
        option_posterior: NestedKey = OPTION_POSTERIOR
        prev_option_posterior: NestedKey = PREV_OPTION_POSTERIOR
        multi_advantage: NestedKey = MULTI_ADVANTAGE
        multi_value_target: NestedKey = MULTI_VALUE_TARGET

    default_keys = _AcceptedKeys

    def __init__(self, *, policy: IntraOptionPart, **kwargs: Any):
        super().__init__(policy=policy, **kwargs)
        check_part(policy, IntraOptionPart, "policy")
        if policy.n_options != self.terms.critic.n_options:
            raise ValueError(
                f"the intra-option policy has n_options={policy.n_options}, the critic "
                f"{self.terms.critic.n_options}; all option modules must agree"
            )
        self.set_keys(action=policy.action_key, sample_log_prob=policy.log_prob_key)

    @classmethod
    def from_agent(
        cls,
        agent: OptionAgent,
        *,
        gamma: float,
        lmbda: float,
        state_value: StateValueMode = "policy",
        behaviour: Behaviour = None,
    ) -> MOCEstimator:
        """The estimator over all of ``agent``'s parts."""
        return cls(
            gamma=gamma,
            lmbda=lmbda,
            policy=agent.policy,
            critic=agent.critic,
            termination=agent.termination,
            option_policy=agent.option_policy,
            state_value=state_value,
            behaviour=behaviour,
        )

    def _read_keys(self) -> tuple[list[NestedKey], list[NestedKey]]:
        """OptionGAE's entries, and the posteriors' and log-probabilities': w_{t-1}, is_init,
        a_t, its stored log-probability, the inputs of pi(. | s_t, w) and beta(s_t, .)."""
        now, later = super()._read_keys()
        tk = self.tensor_keys
        return [
            *now,
            tk.prev_option,
            tk.is_init,
            tk.action,
            tk.sample_log_prob,
            *policy_observation_keys(self.policy),
            *self.terms.termination.observation_keys,
        ], later

    @property
    def out_keys(self) -> list[NestedKey]:
        """OptionGAE's entries and the five per-option ones."""
        tk = self.tensor_keys
        return unique_keys(
            [
                *super().out_keys,
                tk.multi_action_log_prob,
                tk.option_posterior,
                tk.prev_option_posterior,
                tk.multi_advantage,
                tk.multi_value_target,
            ]
        )

    def _behaviour_option_probs(self, tensordict: TensorDictBase, q: torch.Tensor) -> torch.Tensor:
        """pi_Omega(. | s) of the behaviour
        (:meth:`~optionrl.modules.behaviour.StageBehaviour.option_probs`)."""
        return self.stage_behaviour.option_probs(
            lambda: self.terms.option_dist(tensordict, q).probs,
            q.shape[:-1],
            q.shape[-1],
            device=q.device,
            dtype=q.dtype,
        )

    def _multi_log_prob(self, tensordict: TensorDictBase, option: torch.Tensor) -> torch.Tensor:
        """log pi(a_t | s_t, w) for every w; column w_t = the stored behaviour log-probability."""
        tk = self.tensor_keys
        dist, action = all_options_dist(self.policy, tensordict, tk.action)
        log_prob = dist.log_prob(action)
        stored = tensordict.get(tk.sample_log_prob).reshape(option.shape).to(log_prob.dtype)
        return log_prob.scatter(-1, option.unsqueeze(-1), stored.unsqueeze(-1))

    def _posteriors(
        self, tensordict: TensorDictBase, q: torch.Tensor, log_prob: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(P_t, P_{t-1}), both [*B, T, K]; P_{t-1} is one-hot on w_{t-1} at t = 0 and is_init."""
        tk = self.tensor_keys
        n_options = q.shape[-1]
        is_init = tensordict.get(tk.is_init).reshape(tensordict.batch_size).bool()
        prev = torch.where(is_init, 0, tensordict.get(tk.prev_option))
        beta = torch.where(is_init, 1.0, self._behaviour_beta(tensordict, prev)).unsqueeze(-1)
        stay = torch.nn.functional.one_hot(prev, n_options).to(q.dtype)
        occupancy = (1.0 - beta) * stay + beta * self._behaviour_option_probs(tensordict, q)
        posterior = torch.softmax(occupancy.log() + log_prob, dim=-1)
        shifted = torch.cat([stay[..., :1, :], posterior[..., :-1, :]], dim=-2)
        return posterior, torch.where(is_init.unsqueeze(-1), stay, shifted)

    def _multi_targets(
        self, tensordict: TensorDictBase, q: torch.Tensor, option: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(A_t(.), G_t(.)): one-step U-based targets, the w_t column replaced by OptionGAE's."""
        tk = self.tensor_keys
        batch_size = tensordict.batch_size
        n_options = q.shape[-1]
        next_td = tensordict.get("next")
        q_next = self.terms.q_values(next_td)
        every = option_grid(batch_size, n_options, option.device)
        obs_keys = list(self.terms.termination.observation_keys)
        beta_next = self._behaviour_beta(expand_options(next_td, obs_keys, n_options), every)
        v_next = self._behaviour_state_value(next_td, q_next).unsqueeze(-1)
        u_next = continuation_value(q_next, v_next, beta_next, self.deliberation_cost)
        reward = self.shaped_reward(tensordict).reshape(batch_size).unsqueeze(-1)
        bootstrap = (~next_td.get(tk.terminated).reshape(batch_size)).unsqueeze(-1).to(q.dtype)
        target = reward + self.gamma * bootstrap * u_next
        index = option.unsqueeze(-1)
        advantage = (target - q).scatter(
            -1, index, tensordict.get(tk.advantage).reshape(index.shape).to(q.dtype)
        )
        target = target.scatter(
            -1, index, tensordict.get(tk.value_target).reshape(index.shape).to(q.dtype)
        )
        return advantage, target

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = super().forward(tensordict)
        tk = self.tensor_keys
        option = tensordict.get(tk.option)
        q = self.terms.q_values(tensordict)
        log_prob = self._multi_log_prob(tensordict, option)
        posterior, prev_posterior = self._posteriors(tensordict, q, log_prob)
        advantage, target = self._multi_targets(tensordict, q, option)
        tensordict.set(tk.multi_action_log_prob, log_prob)
        tensordict.set(tk.option_posterior, posterior)
        tensordict.set(tk.prev_option_posterior, prev_posterior)
        tensordict.set(tk.multi_advantage, advantage)
        tensordict.set(tk.multi_value_target, target)
        return tensordict


class MOCLoss(PPOCLoss):
    """Multi-updates option-critic loss (Klissarov & Precup 2021) on PPOC; see the module
    docstring for every term.

    Each PPOC term of the intra-option policy, the critic and the terminations becomes a sum over
    all K options weighted by m_t(w) = eta P_t(w) + (1 - eta) 1[w = w_t], P_t the posterior of
    the option given (s_t, w_{t-1}, a_t); e.g. the surrogate is
    L = mean_t sum_w m_t(w) -min(rho_t(w) A_t(w), clip(rho_t(w), 1 - eps, 1 + eps) A_t(w)).
    eta = 0 is :class:`PPOCLoss` exactly. The per-option inputs come from :class:`MOCEstimator`
    (``loss.value_estimator``), which must see the whole batch before the PPO epochs; the loss
    runs it itself on an input that lacks ``multi_advantage``.

    Args:
        agent: an :class:`OptionAgent` (or pass ``policy``, ``termination``, ``option_policy``,
            ``critic``) with a softmax :class:`PolicyOverOptions`.
        eta: weight of the all-options update, in [0, 1] (default 0.9, the value of the
            authors' continuous-control command, README of github mklissa/MOC).
        **kwargs: every other argument of :class:`PPOCLoss`, with its defaults and meaning
            (``normalize_advantage`` standardises A_t(w) with m-weighted statistics;
            ``termination_objective`` must stay ``"advantage"``: MOC updates every option's
            termination by its posterior).
        gamma, lmbda: not accepted (``TypeError``): call
            ``loss.make_value_estimator(gamma=..., lmbda=...)`` (default gamma 0.99, lmbda 0.95,
            as PPOC's).

    The defaults are those of ``optionrl-train algo=moc`` (``tests/test_defaults.py``).

    Besides the ``loss_*`` terms the output has PPOC's diagnostics (``clip_fraction``,
    ``kl_approx``, ``entropy``, ``termination_prob``, ``option_entropy``, all m-weighted) and
    ``sampled_option_posterior`` = mean_t P_t(w_t), how sure the posterior is of the option
    that acted.

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import build_option_agent, make_option_transforms
        >>> from optionrl.objectives.moc import MOCLoss
        >>> _ = torch.manual_seed(0)
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                            hidden=(8,))
        >>> loss = MOCLoss(agent, eta=0.9, clip_epsilon=0.2, termination_margin=0.01)
        >>> loss = loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        >>> with torch.no_grad():  # as in a Collector: the stored actions carry no graph
        ...     batch = env.rollout(8, agent.executor)
        >>> batch = loss.value_estimator(batch)  # on the whole batch, before the epochs
        >>> batch["multi_action_log_prob"].shape, batch["option_posterior"].shape
        (torch.Size([8, 2]), torch.Size([8, 2]))
        >>> out = loss(batch.reshape(-1)[:4])  # a minibatch carries every per-option entry
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective', 'loss_option_entropy',
         'loss_option_policy', 'loss_termination']
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> out["clip_fraction"].item()  # the batch was just collected: rho = 1 for every w
        0.0
        >>> MOCLoss(agent, eta=1.5)
        Traceback (most recent call last):
        ...
        ValueError: eta must be in [0, 1], got 1.5
    """

    @dataclass
    class _AcceptedKeys(OptionLossBase._AcceptedKeys):
        """Configurable tensordict keys (``set_keys(name=key)``), PPOC's and the per-option
        ones of :class:`MOCEstimator` (each defaults to its name)."""

        multi_action_log_prob: NestedKey = MULTI_ACTION_LOG_PROB
        option_posterior: NestedKey = OPTION_POSTERIOR
        prev_option_posterior: NestedKey = PREV_OPTION_POSTERIOR
        multi_advantage: NestedKey = MULTI_ADVANTAGE
        multi_value_target: NestedKey = MULTI_VALUE_TARGET

    default_keys = _AcceptedKeys
    value_estimator_class: ClassVar[type[OptionGAE]] = MOCEstimator

    def __init__(self, agent: OptionAgent | None = None, *, eta: float = 0.9, **kwargs: Any):
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"eta must be in [0, 1], got {eta}")
        if kwargs.get("termination_objective", "advantage") != "advantage":
            raise ValueError(
                "MOCLoss updates every option's termination by its posterior and advantage; "
                "termination_objective='diversity' (TDEOC) is PPOCLoss's and "
                "OptionCriticLoss's"
            )
        super().__init__(agent, **kwargs)
        self.eta = eta

    @property
    def needs_behaviour_weights(self) -> bool:
        """Whether the batch must be learned with the weights that collected it (eta > 0): the
        estimator evaluates pi(a_t | s_t, w) for w != w_t and the posteriors with the learner's
        weights before the epochs, which are the behaviour's only then (not with
        ``collector.overlap=true``, one update behind). eta = 0 reads stored probabilities only."""
        return self.eta > 0

    def _loss_in_keys(self) -> list[NestedKey]:
        """PPOC's entries and the five per-option ones."""
        tk = self.tensor_keys
        return [
            *super()._loss_in_keys(),
            tk.multi_action_log_prob,
            tk.option_posterior,
            tk.prev_option_posterior,
            tk.multi_advantage,
            tk.multi_value_target,
        ]

    @property
    def out_keys(self) -> list[str]:
        """PPOC's entries (all m-weighted) and ``sampled_option_posterior``."""
        return [*super().out_keys, "sampled_option_posterior"]

    def _per_option(self, tensordict: TensorDictBase, key: str) -> torch.Tensor:
        """Entry ``key`` of shape [*B, K] (written by :class:`MOCEstimator`)."""
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(
                f"{key!r} not found in the loss input; run loss.value_estimator (MOCEstimator) "
                f"on the whole batch before the epochs, or set the key with loss.set_keys(...)"
            )
        expected = (*tensordict.batch_size, self.policy.n_options)
        if tuple(value.shape) != expected:
            raise ValueError(f"{key!r} must have shape {expected}, got {tuple(value.shape)}")
        return value

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        tensordict = tensordict.clone(False)
        tk = self.tensor_keys
        if tk.multi_advantage not in tensordict.keys(True):
            self.value_estimator(tensordict)
        out = TensorDict({}, batch_size=[])
        option = tensordict.get(tk.option)
        posterior = self._per_option(tensordict, tk.option_posterior)
        weights = mix_weights(posterior, option, self.eta)
        advantage = self._per_option(tensordict, tk.multi_advantage)
        if self.normalize_advantage:
            advantage = weighted_standardize(advantage, weights)

        if tensordict.get(tk.action).requires_grad:
            raise RuntimeError(f"stored {tk.action!r} requires grad")
        dist, action = all_options_dist(self.policy, tensordict, tk.action)
        log_prob = dist.log_prob(action)
        old_log_prob = self._per_option(tensordict, tk.multi_action_log_prob)
        loss, clipped = terms.clipped_surrogate(
            log_prob, old_log_prob, advantage, self.clip_epsilon
        )
        out.set("loss_objective", weighted_sum(weights, loss).mean())
        out.set("clip_fraction", weighted_sum(weights, clipped.to(weights.dtype)).mean())
        out.set("kl_approx", weighted_sum(weights, (old_log_prob - log_prob).detach()).mean())
        entropy = weighted_sum(weights, terms.entropy(dist))
        out.set("entropy", entropy.detach().mean())
        out.set("loss_entropy", -self.entropy_coeff * entropy.mean())
        out.set("sampled_option_posterior", gather_option(posterior, option).mean())

        q = self.values.q_values(tensordict)
        option_dist = self.values.option_dist(tensordict, None)
        v = state_value(q.detach(), option_dist.probs.detach(), self.state_value)
        self._multi_critic_terms(tensordict, q, weights, out)
        self._multi_termination_terms(tensordict, q, v, out)
        self._option_policy_terms(tensordict, option_dist, out)
        self._usage_balance_terms(option_dist.probs, out)
        return out

    def _multi_critic_terms(
        self, tensordict: TensorDictBase, q: torch.Tensor, weights: torch.Tensor, out: TensorDict
    ) -> None:
        """c_Q mean_t sum_w m_t(w) d(Q(s_t, w), G_t(w)); ``q`` = Q(s_t, .) with gradient."""
        target = self._per_option(tensordict, self.tensor_keys.multi_value_target)
        loss = distance_loss(target.detach(), q, loss_function=self.loss_critic_type)
        out.set("loss_critic", self.critic_coeff * weighted_sum(weights, loss).mean())

    def _multi_termination_terms(
        self, tensordict: TensorDictBase, q: torch.Tensor, v: torch.Tensor, out: TensorDict
    ) -> None:
        """c_beta mean_{not is_init} sum_w m'_t(w) beta(s_t, w) (Q(s_t, w) - V(s_t) + xi).

        ``q`` = Q(s_t, .) and ``v`` = V(s_t) are held constant (detached here).
        """
        tk = self.tensor_keys
        is_init = self._per_step(tensordict, tk.is_init).bool()
        prev = torch.where(is_init, 0, tensordict.get(tk.prev_option))
        prev_posterior = self._per_option(tensordict, tk.prev_option_posterior)
        weights = mix_weights(prev_posterior, prev, self.eta)
        n_options = q.shape[-1]
        obs_keys = list(self.termination.observation_keys)
        every = option_grid(tensordict.batch_size, n_options, q.device)
        beta = self.values.beta(expand_options(tensordict, obs_keys, n_options), every)
        advantage = q.detach() - v.detach().unsqueeze(-1)
        per_option = terms.termination_objective(beta, advantage, self.termination_margin)
        per_step = weighted_sum(weights, per_option)
        out.set("loss_termination", self.termination_coeff * terms.masked_mean(per_step, ~is_init))
        # (with gradient only for the rate penalty: off, no graph is built for it)
        rated = beta if self.termination_rate_coeff > 0 else beta.detach()
        acting_beta = weighted_sum(weights, rated)
        out.set("termination_prob", terms.masked_mean(acting_beta.detach(), ~is_init))
        self._termination_rate_terms(acting_beta, ~is_init, out)
