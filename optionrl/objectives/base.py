"""Shared machinery of the option-critic losses: keys, modules, and the common loss terms.

Notation (per step t of a rollout): s_t observation, w_{t-1} ``prev_option``, w_t ``option``,
a_t ``action``, ``is_init`` the first step of an episode. Terms shared by PPOC and option-critic:

* critic:      c_Q * d(Q(s_t, w_t), value_target_t), d = smooth-L1 / L2 / L1 (TorchRL names);
* termination: c_beta * mean_{t: not is_init} beta(s_t, w_{t-1}) (Q(s_t, w_{t-1}) - V(s_t) + xi)
  (Bacon et al. 2017, termination gradient theorem; margin xi as in Harb et al. 2018);
* entropy:     -c_H * mean_t H(pi(. | s_t, w_t)).

As in TorchRL, the discount and the GAE lambda are not constructor arguments: the losses build
their :class:`OptionGAE` with ``loss.make_value_estimator(gamma=..., lmbda=...)`` (or on first use
with ``default_value_hyperparams``). Q, beta and pi_Omega at explicit states come from one
:class:`OptionValueTerms`, built in the constructor and shared with that estimator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from optionrl import keys
from optionrl.modules.agent import OptionAgent
from optionrl.modules.protocols import (
    CriticPart,
    IntraOptionPart,
    OptionPolicyPart,
    TerminationPart,
    check_part,
)
from optionrl.objectives import terms
from optionrl.objectives.diversity import option_diversity
from optionrl.objectives.value import (
    DEFAULT_GAMMA,
    OptionGAE,
    OptionValueTerms,
    StateValueMode,
    check_state_value_mode,
    gather_option,
    unique_keys,
)

LOSS_CRITIC_TYPES: tuple[str, ...] = ("l1", "l2", "smooth_l1")
#: What the termination gradient follows: the advantage of the option that ends (Bacon et al.
#: 2017) or the options' diversity at the state (TDEOC, :mod:`~optionrl.objectives.diversity`).
TerminationObjective = Literal["advantage", "diversity"]
TERMINATION_OBJECTIVES: tuple[str, ...] = ("advantage", "diversity")

#: The mean option execution D (steps) the termination-rate penalty aims at when on
#: (``termination_rate_coeff`` > 0): two HalfCheetah strides of about 5 steps each
#: (docs/benchmarks.md), twice the 5 steps docs/option_health.md calls "extended".
DEFAULT_TARGET_DURATION = 10.0


def reject_ctor_value_hyperparams(loss_name: str, gamma: object, lmbda: object) -> None:
    """TorchRL's rule: gamma / lmbda go to ``make_value_estimator``, not to the loss."""
    given = [name for name, value in (("gamma", gamma), ("lmbda", lmbda)) if value is not None]
    if given:
        raise TypeError(
            f"{loss_name} does not take {' / '.join(given)} in its constructor (as TorchRL's "
            f"losses, e.g. ClipPPOLoss, refuse them); configure the option-aware GAE with "
            f"loss.make_value_estimator(gamma=..., lmbda=...)"
        )


class OptionLossBase(LossModule):
    """Base for :class:`PPOCLoss` and :class:`OptionCriticLoss` (not used directly)."""

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (``set_keys(name=key)``), with their defaults; those the
        value estimator accepts too are forwarded to it.

        Attributes:
            advantage: A_t, the estimator's output. Defaults to ``"advantage"``.
            value_target: the critic's target. Defaults to ``"value_target"``.
            option_advantage: Q(s_t, w_t) - V(s_t). Defaults to ``"option_advantage"``.
            action: a_t. Defaults to the policy's ``action_key`` (``"action"``).
            sample_log_prob: log pi_old(a_t | s_t, w_t). Defaults to the policy's
                ``log_prob_key`` (``"action_log_prob"``).
            option: w_t. Defaults to ``"option"``.
            prev_option: w_{t-1}. Defaults to ``"prev_option"``.
            is_init: an episode's first step. Defaults to ``"is_init"``.
            termination: b_t, whether w_{t-1} terminated at s_t. Defaults to ``"termination"``.
            option_log_prob: log pi_Omega,old(w_t | s_t). Defaults to ``"option_log_prob"``.
            reward, done, terminated: read under ``"next"`` by the estimator. Default to
                ``"reward"``, ``"done"``, ``"terminated"``.
            option_diversity: D(s_{t+1}) of the estimator's diversity bonus, under ``"next"``.
                Defaults to ``"option_diversity"``.
        """

        advantage: NestedKey = keys.ADVANTAGE
        value_target: NestedKey = keys.VALUE_TARGET
        option_advantage: NestedKey = keys.OPTION_ADVANTAGE
        action: NestedKey = keys.ACTION
        sample_log_prob: NestedKey = keys.ACTION_LOG_PROB
        option: NestedKey = keys.OPTION
        prev_option: NestedKey = keys.PREV_OPTION
        is_init: NestedKey = keys.IS_INIT
        termination: NestedKey = keys.TERMINATION
        option_log_prob: NestedKey = keys.OPTION_LOG_PROB
        reward: NestedKey = keys.REWARD
        done: NestedKey = keys.DONE
        terminated: NestedKey = keys.TERMINATED
        option_diversity: NestedKey = keys.OPTION_DIVERSITY

    default_keys = _AcceptedKeys
    default_value_estimator = "option_gae"
    #: ``value_type`` names :meth:`make_value_estimator` accepts (TorchRL's convention).
    SUPPORTED_VALUE_ESTIMATORS: ClassVar[tuple[str, ...]] = ("option_gae",)
    #: What :meth:`make_value_estimator` builds.
    value_estimator_class: ClassVar[type[OptionGAE]] = OptionGAE
    #: OptionGAE hyperparameters when ``make_value_estimator`` does not set them.
    default_value_hyperparams: ClassVar[dict[str, float]] = {"gamma": DEFAULT_GAMMA, "lmbda": 0.95}

    def __init__(
        self,
        agent: OptionAgent | None,
        *,
        policy: IntraOptionPart | None,
        termination: TerminationPart | None,
        option_policy: OptionPolicyPart | None,
        critic: CriticPart | None,
        entropy_coeff: float,
        critic_coeff: float,
        termination_coeff: float,
        termination_margin: float,
        loss_critic_type: str,
        normalize_advantage: bool,
        state_value: StateValueMode,
        option_balance_coeff: float = 0.0,
        termination_objective: TerminationObjective = "advantage",
        termination_rate_coeff: float = 0.0,
        target_duration: float = DEFAULT_TARGET_DURATION,
        gamma: None = None,
        lmbda: None = None,
    ):
        reject_ctor_value_hyperparams(type(self).__name__, gamma, lmbda)
        if not termination_rate_coeff >= 0.0:
            raise ValueError(f"termination_rate_coeff must be >= 0, got {termination_rate_coeff}")
        if not target_duration >= 1.0:
            raise ValueError(f"target_duration must be >= 1 step, got {target_duration}")
        if termination_objective not in TERMINATION_OBJECTIVES:
            raise ValueError(
                f"termination_objective must be one of {TERMINATION_OBJECTIVES}, got "
                f"{termination_objective!r}"
            )
        if not option_balance_coeff >= 0.0:
            raise ValueError(f"option_balance_coeff must be >= 0, got {option_balance_coeff}")
        super().__init__()
        if agent is not None:
            given = [p for p in (policy, termination, option_policy, critic) if p is not None]
            if given:
                raise ValueError("pass either an OptionAgent or the four modules, not both")
            policy, termination = agent.policy, agent.termination
            option_policy, critic = agent.option_policy, agent.critic
        if None in (policy, termination, option_policy, critic):
            raise ValueError(
                "an option loss needs policy, termination, option_policy and critic "
                "(or an OptionAgent holding them)"
            )
        check_part(policy, IntraOptionPart, "policy")
        check_state_value_mode(state_value)
        if loss_critic_type not in LOSS_CRITIC_TYPES:
            raise ValueError(
                f"loss_critic_type must be one of {LOSS_CRITIC_TYPES}, got {loss_critic_type!r}"
            )
        self.behaviour = agent.executor if agent is not None else None
        self.policy = policy
        self.set_keys(action=policy.action_key, sample_log_prob=policy.log_prob_key)
        self.termination = termination
        self.option_policy = option_policy
        self.critic = critic
        self.values = OptionValueTerms(critic, termination, option_policy)
        self.entropy_coeff = entropy_coeff
        self.critic_coeff = critic_coeff
        self.termination_coeff = termination_coeff
        self.termination_margin = termination_margin
        self.loss_critic_type = loss_critic_type
        self.normalize_advantage = normalize_advantage
        self.state_value = state_value
        self.option_balance_coeff = option_balance_coeff
        self.termination_objective = termination_objective
        self.termination_rate_coeff = termination_rate_coeff
        self.target_duration = float(target_duration)

    # -- value estimator -------------------------------------------------------------------
    def make_value_estimator(
        self, value_type: str | None = None, **hyperparams: Any
    ) -> OptionLossBase:
        """Build the value estimator used when the input has no advantage: the one dispatcher
        of every option loss, building :attr:`value_estimator_class` (``OptionGAE``, or a
        loss's subclass of it) over the loss's :class:`OptionValueTerms` and tensordict keys.

        Args:
            value_type: ``None`` or one of :attr:`SUPPORTED_VALUE_ESTIMATORS`.
            gamma, lmbda: discount and GAE lambda (default ``default_value_hyperparams``).
            state_value: V(s) rule of the targets (default: the loss's ``state_value``).
            behaviour: the acting executor whose stage overrides the targets follow (default:
                ``agent.executor`` when the loss was built from an agent).
            deliberation_cost: c >= 0 charged at each termination inside the return (Harb et
                al. 2018; default 0, none): :func:`~optionrl.objectives.value.continuation_value`.
            diversity_bonus: eta >= 0, DEOC's pseudo-reward eta D(s_{t+1}) added to r_t
                (default 0, none): :meth:`~optionrl.objectives.value.OptionGAE.shaped_reward`.

        Examples:
            >>> from torchrl.data import Bounded
            >>> from optionrl import PPOCLoss, build_option_agent
            >>> agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
            >>> loss = PPOCLoss(agent).make_value_estimator(gamma=0.9, lmbda=0.8)
            >>> loss.value_estimator.gamma, loss.value_estimator.lmbda
            (0.9, 0.8)
            >>> loss.value_estimator.terms is loss.values
            True
            >>> loss.make_value_estimator("td0")
            Traceback (most recent call last):
            ...
            ValueError: value_type='td0' is not supported: PPOCLoss builds ('option_gae',)
        """
        if value_type not in (None, *self.SUPPORTED_VALUE_ESTIMATORS):
            raise ValueError(
                f"value_type={value_type!r} is not supported: {type(self).__name__} builds "
                f"{self.SUPPORTED_VALUE_ESTIMATORS}"
            )
        hyperparams.pop("device", None)
        defaults = self.default_value_hyperparams
        kwargs = {
            "gamma": hyperparams.pop("gamma", defaults["gamma"]),
            "lmbda": hyperparams.pop("lmbda", defaults["lmbda"]),
            "state_value": hyperparams.pop("state_value", self.state_value),
            "behaviour": hyperparams.pop("behaviour", self.behaviour),
            "deliberation_cost": hyperparams.pop("deliberation_cost", 0.0),
            "diversity_bonus": hyperparams.pop("diversity_bonus", 0.0),
        }
        if hyperparams:
            raise ValueError(
                f"unknown {self.value_estimator_class.__name__} hyperparameters: "
                f"{sorted(hyperparams)}"
            )
        self._value_estimator = self.value_estimator_class(
            value_terms=self.values, **kwargs, **self._estimator_parts()
        )
        self._forward_value_estimator_keys()
        return self

    def _estimator_parts(self) -> dict[str, Any]:
        """Modules besides the value terms that :attr:`value_estimator_class` takes: the
        intra-option policy (MOC's per-option log-probabilities, the diversity bonus)."""
        return {"policy": self.policy}

    def _forward_value_estimator_keys(self, **kwargs: Any) -> None:
        """Forward the loss's keys that the estimator accepts to it."""
        if self._value_estimator is not None:
            accepted = type(self._value_estimator)._AcceptedKeys.__dataclass_fields__
            self._value_estimator.set_keys(**{k: getattr(self.tensor_keys, k) for k in accepted})

    # -- declared keys -----------------------------------------------------------------------
    @property
    def in_keys(self) -> list[NestedKey]:
        """Every entry :meth:`forward` reads from a rollout the value estimator has not seen
        (it runs then): the estimator's ``in_keys`` and the loss's own inputs, but those the
        estimator writes (given the estimator's outputs, its ``("next", ...)`` inputs are not
        read). Building it builds the default estimator if none was made, as a forward does."""
        estimator = self.value_estimator
        written = set(estimator.out_keys)
        own = [key for key in unique_keys(self._loss_in_keys()) if key not in written]
        return unique_keys([*estimator.in_keys, *own])

    def _loss_in_keys(self) -> list[NestedKey]:
        """The entries the loss's terms read (estimator outputs included): here those every
        option loss reads, the policy's and the other networks' inputs, a_t, w_t, w_{t-1} and
        is_init; a loss extends the list with its own."""
        tk = self.tensor_keys
        return [
            *self.policy.in_keys,
            *self.critic.observation_keys,
            *self.option_policy.observation_keys,
            *self.termination.observation_keys,
            tk.action,
            tk.option,
            tk.prev_option,
            tk.is_init,
        ]

    @property
    def out_keys(self) -> list[str]:
        """The entries of the output: the ``loss_*`` terms and the logged diagnostics."""
        raise NotImplementedError(f"{type(self).__name__} does not declare its out_keys")

    def _entropy_critic_out_keys(self) -> list[str]:
        """The entries of :meth:`_entropy_terms` and :meth:`_critic_terms`."""
        return ["entropy", "loss_entropy", "loss_critic"]

    def _usage_balance_out_keys(self) -> list[str]:
        """The entries of :meth:`_usage_balance_terms` (none when c_bal = 0)."""
        return ["option_usage_kl", "loss_option_balance"] if self.option_balance_coeff > 0 else []

    def _termination_out_keys(self) -> list[str]:
        """The entries of :meth:`_termination_terms` (and :meth:`_termination_rate_terms`)."""
        diversity = ["option_diversity"] if self.termination_objective == "diversity" else []
        rate = ["loss_termination_rate"] if self.termination_rate_coeff > 0 else []
        return ["loss_termination", "termination_prob", *diversity, *rate]

    # -- inputs ------------------------------------------------------------------------------
    def _per_step(self, tensordict: TensorDictBase, key: str) -> torch.Tensor:
        """Entry ``key`` reshaped to the batch shape (drops a trailing singleton dim)."""
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(
                f"{key!r} not found in the loss input; run the OptionExecutor / the value "
                f"estimator first or set the key with loss.set_keys(...)"
            )
        return value.reshape(tensordict.batch_size)

    def _advantage(self, tensordict: TensorDictBase) -> torch.Tensor:
        if self.tensor_keys.advantage not in tensordict.keys(True):
            self.value_estimator(tensordict)
        advantage = self._per_step(tensordict, self.tensor_keys.advantage)
        return terms.standardize(advantage) if self.normalize_advantage else advantage

    # -- shared terms ------------------------------------------------------------------------
    def _intra_option_dist(self, tensordict: TensorDictBase) -> torch.distributions.Distribution:
        action = tensordict.get(self.tensor_keys.action)
        if action.requires_grad:
            raise RuntimeError(f"stored {self.tensor_keys.action!r} requires grad")
        return self.policy.get_dist(tensordict)

    def _entropy_terms(self, dist: torch.distributions.Distribution, out: TensorDict) -> None:
        entropy = terms.entropy(dist).mean()
        out.set("entropy", entropy.detach())
        out.set("loss_entropy", -self.entropy_coeff * entropy)

    def _critic_terms(self, tensordict: TensorDictBase, q: torch.Tensor, out: TensorDict) -> None:
        """c_Q d(Q(s_t, w_t), value_target_t); ``q`` = Q(s_t, .) with gradient."""
        target = self._per_step(tensordict, self.tensor_keys.value_target)
        q_taken = gather_option(q, tensordict.get(self.tensor_keys.option))
        loss = distance_loss(target.detach(), q_taken, loss_function=self.loss_critic_type)
        out.set("loss_critic", self.critic_coeff * loss.mean())

    def _usage_balance_terms(self, probs: torch.Tensor, out: TensorDict) -> None:
        """c_bal KL(u_bar || uniform) of pi_Omega's marginal usage over the batch's states
        (:func:`~optionrl.objectives.terms.usage_balance`); nothing when c_bal = 0."""
        if self.option_balance_coeff > 0:
            balance = terms.usage_balance(probs)
            out.set("option_usage_kl", balance.detach())
            out.set("loss_option_balance", self.option_balance_coeff * balance)

    def _termination_terms(
        self, tensordict: TensorDictBase, q: torch.Tensor, v: torch.Tensor, out: TensorDict
    ) -> None:
        """c_beta mean_{not is_init} beta(s_t, w_{t-1}) (Q(s_t, w_{t-1}) - V(s_t) + xi), or
        with ``termination_objective="diversity"`` (TDEOC) -c_beta mean_{not is_init}
        beta(s_t, w_{t-1}) D_hat(s_t) (:mod:`~optionrl.objectives.diversity`).

        ``q`` = Q(s_t, .) and ``v`` = V(s_t) are held constant (detached here), as is D.
        """
        is_init = self._per_step(tensordict, self.tensor_keys.is_init).bool()
        prev = tensordict.get(self.tensor_keys.prev_option).masked_fill(is_init, 0)
        beta = self.values.beta(tensordict, prev)
        if self.termination_objective == "diversity":
            diversity = option_diversity(self.policy, tensordict).reshape(beta.shape)
            standardized = torch.zeros_like(diversity)
            standardized[~is_init] = terms.standardize(diversity[~is_init])
            per_step = -beta * standardized
            out.set("option_diversity", diversity.mean())
        else:
            advantage = gather_option(q.detach(), prev) - v.detach()
            per_step = terms.termination_objective(beta, advantage, self.termination_margin)
        loss, prob = terms.masked_means(~is_init, per_step, beta.detach())
        out.set("loss_termination", self.termination_coeff * loss)
        out.set("termination_prob", prob)
        self._termination_rate_terms(beta, ~is_init, out)

    def _termination_rate_terms(
        self, beta: torch.Tensor, not_init: torch.Tensor, out: TensorDict
    ) -> None:
        """c_rate (mean_{not is_init} beta(s_t, w_{t-1}) - 1/D)^2, the acting termination rate
        held near that of D-step executions (:func:`~optionrl.objectives.terms.
        termination_rate_penalty`; optionrl's own remedy against dithering and never-ending
        options, docs/option_health.md); nothing when c_rate = 0. ``beta`` carries the
        termination head's gradient."""
        if self.termination_rate_coeff > 0:
            rate = terms.masked_mean(beta, not_init)
            penalty = terms.termination_rate_penalty(rate, self.target_duration)
            out.set("loss_termination_rate", self.termination_rate_coeff * penalty)
