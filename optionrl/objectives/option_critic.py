"""Classic on-policy option-critic (Bacon et al. 2017), in the A2OC form of Harb et al. 2018.

Loss terms (scalars in the output TensorDict; their sum is the total loss):

* ``loss_objective``   = mean_t -log pi(a_t | s_t, w_t) A_t, with A_t = G_t - Q(s_t, w_t) from
  :class:`~optionrl.objectives.OptionGAE` (``lmbda=1``: n-step returns to the rollout end,
  bootstrapped with U(s', w)) — the intra-option policy gradient theorem;
* ``loss_entropy``     = -c_H mean_t H(pi(. | s_t, w_t));
* ``loss_critic``      = c_Q mean_t d(Q(s_t, w_t), G_t) (squared error by default);
* ``loss_termination`` = c_beta mean_{t: not is_init} beta(s_t, w_{t-1})
  (Q(s_t, w_{t-1}) - V(s_t) + xi), V(s) = max_w Q(s, w) by default — the termination gradient
  theorem, with xi the deliberation cost (margin) of Harb et al. 2018.

The policy over options is epsilon-greedy over Q_Omega (no parameters); a softmax policy over
options is accepted for V(s) but not trained by this loss (use :class:`PPOCLoss` for that).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from optionrl.modules.agent import OptionAgent
from optionrl.modules.critic import OptionValueCritic
from optionrl.modules.intra_option import IntraOptionPolicy
from optionrl.modules.option_policy import EpsilonGreedyOptionPolicy, PolicyOverOptions
from optionrl.modules.termination import TerminationHead
from optionrl.objectives import terms
from optionrl.objectives.base import OptionLossBase
from optionrl.objectives.value import StateValueMode


class OptionCriticLoss(OptionLossBase):
    """A2OC-style option-critic loss; see the module docstring for every term.

    Args:
        agent: an :class:`OptionAgent` (or pass ``policy``, ``termination``, ``option_policy``,
            ``critic``).
        entropy_coeff, critic_coeff, termination_coeff: c_H, c_Q, c_beta.
        termination_margin: xi, the deliberation cost.
        loss_critic_type: ``"l2"`` (default), ``"smooth_l1"`` or ``"l1"``.
        state_value: V(s) = max_w Q(s, w) (``"max"``, default) or E_{pi_Omega} Q (``"policy"``).
        gamma, lmbda: for the default :class:`OptionGAE` (``lmbda=1`` gives A2OC's n-step
            returns); built from an agent it honours ``agent.executor``'s stage overrides.
    """

    def __init__(
        self,
        agent: OptionAgent | None = None,
        *,
        policy: IntraOptionPolicy | None = None,
        termination: TerminationHead | None = None,
        option_policy: EpsilonGreedyOptionPolicy | PolicyOverOptions | None = None,
        critic: OptionValueCritic | None = None,
        entropy_coeff: float = 0.01,
        critic_coeff: float = 0.5,
        termination_coeff: float = 1.0,
        termination_margin: float = 0.01,
        loss_critic_type: str = "l2",
        normalize_advantage: bool = False,
        state_value: StateValueMode = "max",
        gamma: float = 0.99,
        lmbda: float = 1.0,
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
            gamma=gamma,
            lmbda=lmbda,
        )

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
            v = self.values.v_value(tensordict, q.detach())
        self._critic_terms(tensordict, q, out)
        self._termination_terms(tensordict, q, v, out)
        return out
