"""Shared machinery of the option-critic losses: keys, modules, and the common loss terms.

Notation (per step t of a rollout): s_t observation, w_{t-1} ``prev_option``, w_t ``option``,
a_t ``action``, ``is_init`` the first step of an episode. Terms shared by PPOC and option-critic:

* critic:      c_Q * d(Q(s_t, w_t), value_target_t), d = smooth-L1 / L2 / L1 (TorchRL names);
* termination: c_beta * mean_{t: not is_init} beta(s_t, w_{t-1}) (Q(s_t, w_{t-1}) - V(s_t) + xi)
  (Bacon et al. 2017, termination gradient theorem; margin xi as in Harb et al. 2018);
* entropy:     -c_H * mean_t H(pi(. | s_t, w_t)).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from optionrl import keys
from optionrl.modules.agent import OptionAgent
from optionrl.modules.critic import OptionValueCritic
from optionrl.modules.intra_option import IntraOptionPolicy
from optionrl.modules.option_policy import EpsilonGreedyOptionPolicy, PolicyOverOptions
from optionrl.modules.termination import TerminationHead
from optionrl.objectives import terms
from optionrl.objectives.value import (
    OptionGAE,
    OptionValueTerms,
    StateValueMode,
    gather_option,
)

LOSS_CRITIC_TYPES: tuple[str, ...] = ("l1", "l2", "smooth_l1")


class OptionLossBase(LossModule):
    """Base for :class:`PPOCLoss` and :class:`OptionCriticLoss` (not used directly)."""

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (``set_keys(name=key)``)."""

        advantage: str = keys.ADVANTAGE
        value_target: str = keys.VALUE_TARGET
        option_advantage: str = keys.OPTION_ADVANTAGE
        action: str = keys.ACTION
        sample_log_prob: str = keys.ACTION_LOG_PROB
        option: str = keys.OPTION
        prev_option: str = keys.PREV_OPTION
        is_init: str = keys.IS_INIT
        termination: str = keys.TERMINATION
        option_log_prob: str = keys.OPTION_LOG_PROB
        reward: str = keys.REWARD
        done: str = keys.DONE
        terminated: str = keys.TERMINATED

    default_keys = _AcceptedKeys
    default_value_estimator = "option_gae"
    _value_estimator_keys = tuple(OptionGAE._AcceptedKeys.__dataclass_fields__)

    def __init__(
        self,
        agent: OptionAgent | None,
        *,
        policy: IntraOptionPolicy | None,
        termination: TerminationHead | None,
        option_policy: PolicyOverOptions | EpsilonGreedyOptionPolicy | None,
        critic: OptionValueCritic | None,
        entropy_coeff: float,
        critic_coeff: float,
        termination_coeff: float,
        termination_margin: float,
        loss_critic_type: str,
        normalize_advantage: bool,
        state_value: StateValueMode,
        gamma: float,
        lmbda: float,
    ):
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
        self.values = OptionValueTerms(critic, termination, option_policy, state_value)
        self.entropy_coeff = entropy_coeff
        self.critic_coeff = critic_coeff
        self.termination_coeff = termination_coeff
        self.termination_margin = termination_margin
        self.loss_critic_type = loss_critic_type
        self.normalize_advantage = normalize_advantage
        self.state_value = state_value
        self.gamma = gamma
        self.lmbda = lmbda

    # -- value estimator -------------------------------------------------------------------
    def make_value_estimator(self, value_type=None, **hyperparams) -> OptionLossBase:
        """Build the :class:`OptionGAE` estimator (``gamma``/``lmbda`` override the ctor)."""
        if value_type not in (None, self.default_value_estimator):
            raise ValueError(
                f"option losses use OptionGAE; value_type={value_type!r} is not supported"
            )
        hyperparams.pop("device", None)
        self._value_estimator = OptionGAE(
            gamma=hyperparams.pop("gamma", self.gamma),
            lmbda=hyperparams.pop("lmbda", self.lmbda),
            critic=self.critic,
            termination=self.termination,
            option_policy=self.option_policy,
            state_value=hyperparams.pop("state_value", self.state_value),
            behaviour=hyperparams.pop("behaviour", self.behaviour),
        )
        if hyperparams:
            raise ValueError(f"unknown OptionGAE hyperparameters: {sorted(hyperparams)}")
        self._forward_value_estimator_keys()
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                **{k: getattr(self.tensor_keys, k) for k in self._value_estimator_keys}
            )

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
        entropy = terms.entropy(dist)
        out.set("entropy", entropy.detach().mean())
        out.set("loss_entropy", -self.entropy_coeff * entropy.mean())

    def _critic_terms(self, tensordict: TensorDictBase, q: torch.Tensor, out: TensorDict) -> None:
        """c_Q d(Q(s_t, w_t), value_target_t); ``q`` = Q(s_t, .) with gradient."""
        target = self._per_step(tensordict, self.tensor_keys.value_target)
        q_taken = gather_option(q, tensordict.get(self.tensor_keys.option))
        loss = distance_loss(target.detach(), q_taken, loss_function=self.loss_critic_type)
        out.set("loss_critic", self.critic_coeff * loss.mean())

    def _termination_terms(
        self, tensordict: TensorDictBase, q: torch.Tensor, v: torch.Tensor, out: TensorDict
    ) -> None:
        """c_beta mean_{not is_init} beta(s_t, w_{t-1}) (Q(s_t, w_{t-1}) - V(s_t) + xi).

        ``q`` = Q(s_t, .) and ``v`` = V(s_t) are held constant (detached here).
        """
        is_init = self._per_step(tensordict, self.tensor_keys.is_init).bool()
        prev = torch.where(is_init, 0, tensordict.get(self.tensor_keys.prev_option))
        beta = self.values.beta(tensordict, prev)
        advantage = gather_option(q.detach(), prev) - v.detach()
        per_step = terms.termination_objective(beta, advantage, self.termination_margin)
        out.set("loss_termination", self.termination_coeff * terms.masked_mean(per_step, ~is_init))
        out.set("termination_prob", terms.masked_mean(beta.detach(), ~is_init))
