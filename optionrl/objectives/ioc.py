"""Interest-option-critic (IOC; Khetarpal et al. 2020): learning interest functions I_w(s).

The agent chooses options from the interest-weighted policy over options
(:mod:`optionrl.modules.interest`)

    pi_{I,Omega}(w | s) = I_w(s) pi_Omega(w | s) / sum_w' I_w'(s) pi_Omega(w' | s),

and V(s) = sum_w pi_{I,Omega}(w | s) Q(s, w) in the critic targets and the termination advantage.
The interest function gradient theorem (Khetarpal et al. 2020, Theorem 1) gives, for the
parameters z of I,

    dJ/dz = E_{(s_t, w_{t-1}) ~ mu_Omega} [ beta(s_t, w_{t-1})
                                            sum_w d pi_{I,Omega}(w | s_t)/dz Q(s_t, w) ],

mu_Omega the discounted state / previous-option occupancy: a new option is drawn where the previous
one terminates, with probability beta(s_t, w_{t-1}), and the gradient is that of the choice. Two
sample forms, unbiased as sums over M = {t : is_init_t or b_t}, the steps where w_t was drawn
(b_t ~ Bernoulli(beta(s_t, w_{t-1})), so E[1[t in M] | s_t, w_{t-1}] = beta(s_t, w_{t-1}), and
the episode's first choice is included):

* :class:`InterestPPOCLoss` (the PPOC-based IOC of the paper's continuous experiments): since
  given t in M, w_t ~ pi_{I,Omega}(. | s_t) and sum_w d pi_{I,Omega}(w | s)/dz = 0,

      E[1[t in M] d log pi_{I,Omega}(w_t | s_t)/dz (Q(s_t, w_t) - V(s_t))] = the theorem's term,

  which is exactly :class:`PPOCLoss`'s option-policy term on pi_{I,Omega} (PPO-clipped by
  default; at ratio 1 its gradient is the plain score function). The same expression is the
  policy-over-options gradient for pi_Omega's parameters, so one term trains both, as in the
  authors' code (they give I and pi_Omega different step sizes; optionrl's trainer puts the
  interest in the group of ``algo.lr``, a custom loop may use its own parameter groups).
* :class:`InterestOptionCriticLoss` (option-critic with an epsilon-greedy pi_Omega, which has no
  parameters): the theorem's inner sum over options exactly,
  ``loss_interest`` = -c_I mean_{t in M} sum_w pi_{I,Omega}(w | s_t) Q(s_t, w), Q held constant.

Both average over the steps in M, as PPOCLoss averages its option-policy term, rather than sum
over M and divide by all T steps of the batch: the sample gradient has the theorem's direction
and T / |M| times the scale of the plain estimate, so the interest's effective step size grows
as the options get longer (fewer choices per batch).

The authors' released code (github.com/kkhetarpal/ioc, ``control/.../pposgd_simple.py`` and
``tabular/interestoptioncritic_tabular_fr.py``) instead ascends sum_t beta(s_t, w')
pi_{I,Omega}(w_t | s_t) A_t over every step, w' the option before the last switch, without the
log and without PPO clipping, A_t = (Q - V)(s_t, w_t) in the tabular code and a GAE of
V_{I}(s) = sum_w pi_{I,Omega}(w | s) Q(s, w) in the control code: the score-function estimate
scaled by pi_{I,Omega}(w_t | s_t), which is biased for the theorem; both forms here are unbiased
(``clip_option_policy=False`` gives InterestPPOCLoss the plain, unclipped score function). Their
unbiasedness rests on M: InterestPPOCLoss refuses ``option_policy_steps="all"``, where w_t was
mostly carried over, not drawn from pi_{I,Omega}.

Reference: K. Khetarpal, M. Klissarov, M. Chevalier-Boisvert, P.-L. Bacon, D. Precup, "Options of
Interest: Temporal Abstraction with Interest Functions", AAAI 2020 (arXiv:2001.00271).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from optionrl.modules.agent import OptionAgent
from optionrl.modules.interest import (
    InterestEpsilonGreedyOptionPolicy,
    InterestFunction,
    InterestPolicyOverOptions,
)
from optionrl.objectives import terms
from optionrl.objectives.option_critic import OptionCriticLoss
from optionrl.objectives.ppoc import PPOCLoss
from optionrl.objectives.value import StateValueMode, observations


def _interest_out_keys(n_options: int) -> list[str]:
    """The entries :func:`_interest_stats` writes for ``n_options`` options."""
    return ["interest", *(f"interest/{w}" for w in range(n_options))]


def _interest_stats(
    interest: InterestFunction, obs: Sequence[torch.Tensor], out: TensorDict
) -> None:
    """Write ``interest`` = mean_{t, w} I_w(s_t) and ``interest/w`` = mean_t I_w(s_t) (no grad)."""
    with torch.no_grad():
        value = interest(*obs).reshape(-1, interest.n_options)
    out.set("interest", value.mean())
    for w, mean in enumerate(value.mean(0)):
        out.set(f"interest/{w}", mean)


class InterestPPOCLoss(PPOCLoss):
    """PPOC on an interest-weighted policy over options; see the module docstring.

    Every :class:`PPOCLoss` term, with pi_Omega replaced by pi_{I,Omega} (an
    :class:`~optionrl.modules.interest.InterestPolicyOverOptions`):

    * ``loss_option_policy`` = c_Omega mean_{t in M} -min(r_t A^Omega_t, clip(r_t) A^Omega_t),
      r_t = pi_{I,Omega}(w_t | s_t) / pi_{I,Omega,old}(w_t | s_t), A^Omega_t = Q(s_t, w_t) - V(s_t):
      the interest function gradient (and pi_Omega's);
    * V(s) = sum_w pi_{I,Omega}(w | s) Q(s, w) in ``loss_termination`` and the OptionGAE targets;
    * ``loss_option_entropy`` = -c_HOmega mean_{t in M} H(pi_Omega(. | s_t)), the entropy of the
      policy over options *before* the reweighting (as in the authors' code), so the bonus keeps
      pi_Omega exploratory without pulling the interests towards 1 / pi_Omega.

    Diagnostics: ``option_entropy`` H(pi_Omega), ``interest_option_entropy`` H(pi_{I,Omega})
    (both over M), ``interest`` = mean_{t, w} I_w(s_t) and ``interest/w`` = mean_t I_w(s_t).
    With equal interests for every option, pi_{I,Omega} = pi_Omega and every term equals
    PPOCLoss's (``tests/test_interest_option_critic.py``).

    Args:
        agent: an :class:`OptionAgent` whose ``option_policy`` is an
            :class:`~optionrl.modules.interest.InterestPolicyOverOptions` (or pass the parts).
        **kwargs: every keyword argument of :class:`PPOCLoss`, with the same defaults.

    The defaults are those of ``optionrl-train algo=ioc`` (``tests/test_defaults.py``).

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import OptionAgent, build_option_agent, make_option_transforms
        >>> from optionrl.modules import ObservationMLP
        >>> from optionrl.modules.interest import InterestFunction, with_interest
        >>> from optionrl.objectives.ioc import InterestPPOCLoss
        >>> _ = torch.manual_seed(0)
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> base = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                           hidden=(8,))
        >>> interest = InterestFunction(ObservationMLP(3, 2, hidden=(8,)), 2)
        >>> agent = OptionAgent(base.policy, base.termination,
        ...                     with_interest(base.option_policy, interest), base.critic)
        >>> loss = InterestPPOCLoss(agent, clip_epsilon=0.2).make_value_estimator(gamma=0.99)
        >>> with torch.no_grad():  # as in a Collector: the stored actions carry no graph
        ...     batch = loss.value_estimator(env.rollout(8, agent.executor))
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective', 'loss_option_entropy',
         'loss_option_policy', 'loss_termination']
        >>> sorted(k for k in out.keys() if k.startswith("interest"))
        ['interest', 'interest/0', 'interest/1', 'interest_option_entropy']
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> interest.net.body[0].weight.grad is not None
        True
        >>> InterestPPOCLoss(base)
        Traceback (most recent call last):
        ...
        ValueError: InterestPPOCLoss needs an InterestPolicyOverOptions ...
    """

    def __init__(self, agent: OptionAgent | None = None, **kwargs: Any):
        super().__init__(agent, **kwargs)
        if self.option_policy_steps != "switch":
            raise ValueError(
                "InterestPPOCLoss needs option_policy_steps='switch': the interest gradient is "
                "unbiased over the steps where w_t was drawn from the interest-weighted policy "
                f"(is_init or termination), got {self.option_policy_steps!r}"
            )
        if not isinstance(self.option_policy, InterestPolicyOverOptions):
            raise ValueError(
                "InterestPPOCLoss needs an InterestPolicyOverOptions as the policy over options, "
                f"got {type(self.option_policy).__name__} (see optionrl.modules.interest)"
            )

    @property
    def out_keys(self) -> list[str]:
        """PPOC's entries, ``interest_option_entropy`` and the interests'."""
        return [
            *super().out_keys,
            "interest_option_entropy",
            *_interest_out_keys(self.option_policy.n_options),
        ]

    def _option_policy_terms(
        self, tensordict: TensorDictBase, dist: torch.distributions.Categorical, out: TensorDict
    ) -> None:
        """PPOC's pi_{I,Omega} surrogate; the entropy bonus on pi_Omega; interest diagnostics."""
        super()._option_policy_terms(tensordict, dist, out)
        mask = self._option_policy_mask(tensordict)
        obs = observations(tensordict, self.option_policy.observation_keys)
        entropy = self.option_policy.base_dist(obs).entropy()
        out.set("interest_option_entropy", out.get("option_entropy"))
        out.set("option_entropy", terms.masked_mean(entropy.detach(), mask))
        out.set(
            "loss_option_entropy", -self.option_entropy_coeff * terms.masked_mean(entropy, mask)
        )
        _interest_stats(self.option_policy.interest, obs, out)


class InterestOptionCriticLoss(OptionCriticLoss):
    """Option-critic plus the interest function gradient; see the module docstring.

    Every :class:`OptionCriticLoss` term, V(s) = sum_w pi_{I,Omega}(w | s) Q(s, w) by default,
    and

        ``loss_interest`` = -c_I mean_{t in M} sum_w pi_{I,Omega}(w | s_t) Q(s_t, w),

    M = {t : is_init_t or termination_t}, Q held constant: its gradient,
    -c_I mean_{t in M} sum_w d pi_{I,Omega}(w | s_t)/dz Q(s_t, w), is the interest function
    gradient theorem with the beta(s_t, w_{t-1}) weighting sampled by the termination. The policy
    over options must be an
    :class:`~optionrl.modules.interest.InterestEpsilonGreedyOptionPolicy` (its pi_Omega has no
    parameters, so this term trains the interest function only; ``epsilon=1`` is the authors'
    tabular setting, a fixed uniform pi_Omega). Diagnostics: ``interest`` and ``interest/w``.

    Args:
        agent: an :class:`OptionAgent` (or pass the parts, see :class:`OptionCriticLoss`).
        interest_coeff: c_I (default 1.0).
        state_value: ``"policy"`` (default, as OptionCriticLoss's: V under pi_{I,Omega}, as in
            the authors' critic) or ``"max"`` (max_w Q, which ignores the interests).
        **kwargs: every other keyword argument of :class:`OptionCriticLoss`, same defaults.

    The defaults are those of ``optionrl-train algo=ioc_oc`` (``tests/test_defaults.py``).

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import OptionAgent, build_option_agent, make_option_transforms
        >>> from optionrl.modules import ObservationMLP
        >>> from optionrl.modules.interest import InterestFunction, with_interest
        >>> from optionrl.objectives.ioc import InterestOptionCriticLoss
        >>> _ = torch.manual_seed(0)
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> base = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                           hidden=(8,), option_policy="epsilon_greedy")
        >>> interest = InterestFunction(ObservationMLP(3, 2, hidden=(8,)), 2)
        >>> agent = OptionAgent(base.policy, base.termination,
        ...                     with_interest(base.option_policy, interest), base.critic)
        >>> loss = InterestOptionCriticLoss(agent, interest_coeff=0.5)
        >>> loss = loss.make_value_estimator(gamma=0.99, lmbda=1.0)
        >>> with torch.no_grad():
        ...     batch = loss.value_estimator(env.rollout(8, agent.executor))
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_interest', 'loss_objective', 'loss_termination']
        >>> out["loss_interest"].backward()
        >>> interest.net.body[0].weight.grad.abs().sum() > 0
        tensor(True)
    """

    def __init__(
        self,
        agent: OptionAgent | None = None,
        *,
        interest_coeff: float = 1.0,
        state_value: StateValueMode = "policy",
        **kwargs: Any,
    ):
        super().__init__(agent, state_value=state_value, **kwargs)
        if not isinstance(self.option_policy, InterestEpsilonGreedyOptionPolicy):
            raise ValueError(
                "InterestOptionCriticLoss needs an InterestEpsilonGreedyOptionPolicy as the policy "
                f"over options, got {type(self.option_policy).__name__} (for a softmax pi_Omega "
                "use InterestPPOCLoss)"
            )
        self.interest_coeff = interest_coeff

    def _loss_in_keys(self) -> list[NestedKey]:
        """Option-critic's entries and b_t (the interest term's steps M)."""
        return [*super()._loss_in_keys(), self.tensor_keys.termination]

    @property
    def out_keys(self) -> list[str]:
        """Option-critic's entries, ``loss_interest`` and the interests'."""
        return [
            *super().out_keys,
            "loss_interest",
            *_interest_out_keys(self.option_policy.n_options),
        ]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        out = super().forward(tensordict)
        is_init = self._per_step(tensordict, self.tensor_keys.is_init).bool()
        switch = is_init | self._per_step(tensordict, self.tensor_keys.termination).bool()
        with torch.no_grad():
            q = self.values.q_values(tensordict)
        probs = self.values.option_dist(tensordict, q).probs
        per_step = -(probs * q).sum(-1)
        out.set("loss_interest", self.interest_coeff * terms.masked_mean(per_step, switch))
        obs = observations(tensordict, self.option_policy.observation_keys)
        _interest_stats(self.option_policy.interest, obs, out)
        return out
