"""Classic on-policy option-critic (Bacon et al. 2017), in the A2OC form of Harb et al. 2018.

Loss terms (scalars in the output TensorDict; their sum is the total loss):

* ``loss_objective``   = mean_t -log pi(a_t | s_t, w_t) A_t, with A_t = G_t - Q(s_t, w_t) from
  :class:`~optionrl.objectives.OptionGAE` (``lmbda=1``: n-step returns to the rollout end,
  bootstrapped with U(s', w)) — the intra-option policy gradient theorem;
* ``loss_entropy``     = -c_H mean_t H(pi(. | s_t, w_t));
* ``loss_critic``      = c_Q mean_t d(Q(s_t, w_t), G_t) (squared error by default);
* ``loss_termination`` = c_beta mean_{t: not is_init} beta(s_t, w_{t-1})
  (Q(s_t, w_{t-1}) - V(s_t) + xi), V(s) = sum_w pi_Omega(w | s) Q(s, w) by default — the
  termination gradient theorem, with xi the deliberation cost (margin) of Harb et al. 2018.

The policy over options is epsilon-greedy over Q_Omega (no parameters); a softmax policy over
options is accepted for V(s) but not trained by this loss (use :class:`PPOCLoss` for that).

References: P.-L. Bacon, J. Harb, D. Precup, "The Option-Critic Architecture", AAAI 2017
(arXiv:1609.05140); J. Harb, P.-L. Bacon, M. Klissarov, D. Precup, "When Waiting is Not an
Option: Learning Options with a Deliberation Cost", AAAI 2018 (arXiv:1709.04571).
"""

from __future__ import annotations

from typing import ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from optionrl.modules.agent import OptionAgent
from optionrl.modules.protocols import (
    CriticPart,
    IntraOptionPart,
    OptionPolicyPart,
    TerminationPart,
)
from optionrl.objectives import terms
from optionrl.objectives.base import DEFAULT_TARGET_DURATION, OptionLossBase, TerminationObjective
from optionrl.objectives.value import DEFAULT_GAMMA, StateValueMode


class OptionCriticLoss(OptionLossBase):
    """A2OC-style option-critic loss (Bacon et al. 2017); see the module docstring for every term.

    The intra-option policy gradient theorem gives L = mean_t -log pi(a_t | s_t, w_t) A_t and the
    termination gradient theorem gives c_beta mean_t beta(s_t, w_{t-1}) (Q(s_t, w_{t-1}) - V(s_t)
    + xi), with Q, V held constant.

    Args:
        agent: an :class:`OptionAgent` (or pass ``policy``, ``termination``, ``option_policy``,
            ``critic``).
        entropy_coeff: c_H (default 0.01, A3C's entropy weight, Mnih et al. 2016, on which
            A2OC builds).
        critic_coeff: c_Q (default 0.5, A2C's value-loss weight, OpenAI baselines' ``vf_coef``).
        termination_coeff: c_beta (default 1.0).
        termination_margin: xi, the deliberation cost (default 0.01).
        loss_critic_type: ``"l2"`` (default: A2OC's squared TD error), ``"smooth_l1"`` or
            ``"l1"``.
        normalize_advantage: standardise A_t over the batch (default False: A2OC's advantage
            is the raw n-step return minus Q).
        state_value: V(s) = E_{pi_Omega} Q (``"policy"``, default: Bacon et al. 2017's
            V_Omega(s) = sum_w pi_Omega(w | s) Q_Omega(s, w), exact for the epsilon-greedy
            pi_Omega) or max_w Q(s, w) (``"max"``, the greedy approximation of V_Omega).
        termination_objective: ``"advantage"`` (default) or ``"diversity"`` (TDEOC).
        termination_rate_coeff, target_duration: c_rate and D of ``loss_termination_rate`` =
            c_rate (mean_{not is_init} beta(s_t, w_{t-1}) - 1/D)^2, optionrl's own remedy against
            dithering and never-ending options (default c_rate 0.0: off; D 10 steps,
            ``DEFAULT_TARGET_DURATION``).
        gamma, lmbda: not accepted (``TypeError``), as in TorchRL: call
            ``loss.make_value_estimator(gamma=..., lmbda=...)`` to configure the
            :class:`OptionGAE` (default gamma 0.99, ``lmbda=1``: A2OC's n-step returns); built
            from an agent it honours ``agent.executor``'s stage overrides.

    The defaults are those of ``optionrl-train algo=oc`` (``tests/test_defaults.py``).

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import OptionCriticLoss, build_option_agent, make_option_transforms
        >>> _ = torch.manual_seed(0)
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                            hidden=(8,), option_policy="epsilon_greedy")
        >>> loss = OptionCriticLoss(agent).make_value_estimator(gamma=0.99, lmbda=1.0)
        >>> with torch.no_grad():  # as in a Collector: the stored actions carry no graph
        ...     batch = loss.value_estimator(env.rollout(8, agent.executor))
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective', 'loss_termination']
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> OptionCriticLoss(agent, lmbda=1.0)
        Traceback (most recent call last):
        ...
        TypeError: OptionCriticLoss does not take lmbda in its constructor ...
    """

    default_value_hyperparams: ClassVar[dict[str, float]] = {"gamma": DEFAULT_GAMMA, "lmbda": 1.0}

    def __init__(
        self,
        agent: OptionAgent | None = None,
        *,
        policy: IntraOptionPart | None = None,
        termination: TerminationPart | None = None,
        option_policy: OptionPolicyPart | None = None,
        critic: CriticPart | None = None,
        entropy_coeff: float = 0.01,
        critic_coeff: float = 0.5,
        termination_coeff: float = 1.0,
        termination_margin: float = 0.01,
        loss_critic_type: str = "l2",
        normalize_advantage: bool = False,
        state_value: StateValueMode = "policy",
        termination_objective: TerminationObjective = "advantage",
        termination_rate_coeff: float = 0.0,
        target_duration: float = DEFAULT_TARGET_DURATION,
        gamma: None = None,
        lmbda: None = None,
    ):
        super().__init__(
            agent,
            policy=policy,
            termination=termination,
            option_policy=option_policy,
            critic=critic,
            entropy_coeff=entropy_coeff,
            critic_coeff=critic_coeff,
            termination_coeff=termination_coeff,
            termination_margin=termination_margin,
            loss_critic_type=loss_critic_type,
            normalize_advantage=normalize_advantage,
            state_value=state_value,
            termination_objective=termination_objective,
            termination_rate_coeff=termination_rate_coeff,
            target_duration=target_duration,
            gamma=gamma,
            lmbda=lmbda,
        )

    def _loss_in_keys(self) -> list[NestedKey]:
        """Every option loss's entries, A_t and the critic's target."""
        return [*super()._loss_in_keys(), self.tensor_keys.advantage, self.tensor_keys.value_target]

    @property
    def out_keys(self) -> list[str]:
        """The policy-gradient, entropy, critic and termination entries."""
        return ["loss_objective", *self._entropy_critic_out_keys(), *self._termination_out_keys()]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        tensordict = tensordict.clone(False)
        advantage = self._advantage(tensordict)
        out = TensorDict({}, batch_size=[])
        dist = self._intra_option_dist(tensordict)
        log_prob = dist.log_prob(tensordict.get(self.tensor_keys.action))
        out.set("loss_objective", terms.policy_gradient(log_prob, advantage).mean())
        self._entropy_terms(dist, out)
        q = self.values.q_values(tensordict)
        with torch.no_grad():
            v = self.values.v_value(tensordict, q, self.state_value)
        self._critic_terms(tensordict, q, out)
        self._termination_terms(tensordict, q, v, out)
        return out
