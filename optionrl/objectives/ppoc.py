"""PPOC: proximal policy optimisation option-critic (Klissarov et al. 2017; paper Sec. IV-C, VI).

Loss terms, each a scalar entry of the output TensorDict (their sum is the total loss):

* ``loss_objective``  = mean_t -min(rho_t A_t, clip(rho_t, 1 - eps, 1 + eps) A_t),
  rho_t = pi(a_t | s_t, w_t) / pi_old(a_t | s_t, w_t), A_t the option-conditioned advantage of
  :class:`~optionrl.objectives.OptionGAE` (baseline Q(s_t, w_t));
* ``loss_entropy``    = -c_H mean_t H(pi(. | s_t, w_t));
* ``loss_critic``     = c_Q mean_t d(Q(s_t, w_t), value_target_t);
* ``loss_termination`` = c_beta mean_{t: not is_init} beta(s_t, w_{t-1})
  (Q(s_t, w_{t-1}) - V(s_t) + xi);
* ``loss_option_policy`` = c_Omega mean_{t in M} -min(r_t A^Omega_t, clip(r_t) A^Omega_t)
  with r_t = pi_Omega(w_t | s_t) / pi_Omega,old(w_t | s_t), A^Omega_t = Q(s_t, w_t) - V(s_t)
  (or -log pi_Omega(w_t | s_t) A^Omega_t when ``clip_option_policy=False``);
* ``loss_option_entropy`` = -c_HOmega mean_{t in M} H(pi_Omega(. | s_t));
* ``loss_option_balance`` (only with ``option_balance_coeff`` c_bal > 0; optionrl's own remedy
  against collapse) = c_bal KL(u_bar || uniform), u_bar = mean_t pi_Omega(. | s_t) over every
  step of the batch: the usage the policy over options implies, pulled towards even use.
* ``loss_termination_rate`` (only with ``termination_rate_coeff`` c_rate > 0; optionrl's own
  remedy against dithering and never-ending options) = c_rate (beta_bar - 1/D)^2, beta_bar =
  mean_{t: not is_init} beta(s_t, w_{t-1}) with gradient: the termination rate held near that of
  executions of D steps, where they end left to the termination objective.

M (``option_policy_steps``): ``"switch"`` (default) keeps only the steps where w_t was actually
drawn from pi_Omega (``is_init`` or ``termination``), the on-policy choice: elsewhere w_t = w_{t-1}
whatever pi_Omega says. ``"all"`` uses every step (as in some public PPOC code).

Reference: M. Klissarov, P.-L. Bacon, J. Harb, D. Precup, "Learnings Options End-to-End for
Continuous Action Tasks", NIPS 2017 Hierarchical RL workshop (arXiv:1712.00004).
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from optionrl.modules.agent import OptionAgent
from optionrl.modules.option_policy import PolicyOverOptions
from optionrl.modules.protocols import CriticPart, IntraOptionPart, TerminationPart
from optionrl.objectives import terms
from optionrl.objectives.base import DEFAULT_TARGET_DURATION, OptionLossBase, TerminationObjective
from optionrl.objectives.value import StateValueMode, gather_option, state_value

OptionPolicySteps = Literal["switch", "all"]


class PPOCLoss(OptionLossBase):
    """PPOC loss (Klissarov et al. 2017); see the module docstring for every term.

    The intra-option term is PPO's clipped surrogate on the option-conditioned advantage,
    L = mean_t -min(rho_t A_t, clip(rho_t, 1 - eps, 1 + eps) A_t), and the policy over options
    gets the same clipped surrogate on A^Omega_t = Q(s_t, w_t) - V(s_t); with one option PPOC is
    exactly TorchRL's ``ClipPPOLoss`` (``tests/test_losses.py``).

    Args:
        agent: an :class:`OptionAgent` (or pass ``policy``, ``termination``, ``option_policy``,
            ``critic``). The policy over options must be a softmax :class:`PolicyOverOptions`.
        clip_epsilon: PPO clip range eps for both ratios (default 0.2: Schulman et al. 2017,
            Sec. 6.1, and TorchRL's ``ClipPPOLoss``).
        entropy_coeff: c_H (default 0.0, no entropy bonus on pi: PPO's MuJoCo setting,
            Schulman et al. 2017 Sec. 6.1 "we don't use an entropy bonus"; TorchRL's
            ``ClipPPOLoss`` defaults to 0.01; optionrl takes the literature's value, that of
            ``algo=ppoc`` and ``algo=ppo``, ``conf/algo/_ppo_base.yaml``).
        option_entropy_coeff: c_HOmega (default 0.01, optionrl's: a small bonus that keeps
            pi_Omega from collapsing onto one option early).
        critic_coeff, termination_coeff, option_policy_coeff: c_Q, c_beta, c_Omega (default
            1.0 each; c_Q = 1.0 is TorchRL's ``ClipPPOLoss`` default).
        termination_margin: xi (deliberation cost, Harb et al. 2018; default 0.01).
        option_policy_steps: ``"switch"`` (default) or ``"all"`` (see module docstring).
        clip_option_policy: PPO-clip the option-policy ratio (needs ``option_log_prob``;
            default True).
        loss_critic_type: ``"smooth_l1"`` (default, TorchRL's PPO default), ``"l2"`` or
            ``"l1"``.
        normalize_advantage: standardise A_t over each minibatch (default True: the PPO
            implementations of the literature standardise, OpenAI baselines over the batch,
            as the PPOC authors' code, and CleanRL's ``norm_adv`` per minibatch; TorchRL's
            ``ClipPPOLoss`` defaults to False; optionrl takes the literature's value, per
            minibatch as TorchRL's rule, that of ``algo=ppoc`` and ``algo=ppo``).
        state_value: V(s) = E_{pi_Omega} Q (``"policy"``, default) or max_w Q (``"max"``).
        option_balance_coeff: c_bal of ``loss_option_balance`` (default 0.0: off).
        termination_objective: ``"advantage"`` (default, Bacon et al. 2017) or
            ``"diversity"`` (TDEOC, Kamat & Precup 2020).
        termination_rate_coeff, target_duration: c_rate and D of ``loss_termination_rate`` =
            c_rate (mean_{not is_init} beta(s_t, w_{t-1}) - 1/D)^2, optionrl's own remedy against
            dithering and never-ending options (default c_rate 0.0: off; D 10 steps,
            ``DEFAULT_TARGET_DURATION``).
        gamma, lmbda: not accepted (``TypeError``), as in TorchRL: call
            ``loss.make_value_estimator(gamma=..., lmbda=...)`` to configure the
            :class:`OptionGAE` used when the input has no advantage (default gamma 0.99,
            lmbda 0.95: Schulman et al. 2017, Table 3, and ``algo=ppoc``); built from an agent
            it honours ``agent.executor``'s stage overrides.

    The defaults are those of ``optionrl-train algo=ppoc`` (``tests/test_defaults.py``).

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import PPOCLoss, build_option_agent, make_option_transforms
        >>> _ = torch.manual_seed(0)
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                            hidden=(8,))
        >>> loss = PPOCLoss(agent, clip_epsilon=0.2, termination_margin=0.01)
        >>> loss = loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        >>> with torch.no_grad():  # as in a Collector: the stored actions carry no graph
        ...     batch = env.rollout(8, agent.executor)
        >>> batch = loss.value_estimator(batch)  # advantage, value_target, option_advantage
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective', 'loss_option_entropy',
         'loss_option_policy', 'loss_termination']
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> out["clip_fraction"].item()  # the batch was just collected: rho = 1
        0.0
        >>> PPOCLoss(agent, gamma=0.9)
        Traceback (most recent call last):
        ...
        TypeError: PPOCLoss does not take gamma in its constructor ...
    """

    def __init__(
        self,
        agent: OptionAgent | None = None,
        *,
        policy: IntraOptionPart | None = None,
        termination: TerminationPart | None = None,
        option_policy: PolicyOverOptions | None = None,
        critic: CriticPart | None = None,
        clip_epsilon: float = 0.2,
        entropy_coeff: float = 0.0,
        option_entropy_coeff: float = 0.01,
        critic_coeff: float = 1.0,
        termination_coeff: float = 1.0,
        option_policy_coeff: float = 1.0,
        termination_margin: float = 0.01,
        option_policy_steps: OptionPolicySteps = "switch",
        clip_option_policy: bool = True,
        loss_critic_type: str = "smooth_l1",
        normalize_advantage: bool = True,
        state_value: StateValueMode = "policy",
        option_balance_coeff: float = 0.0,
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
            option_balance_coeff=option_balance_coeff,
            termination_objective=termination_objective,
            termination_rate_coeff=termination_rate_coeff,
            target_duration=target_duration,
            gamma=gamma,
            lmbda=lmbda,
        )
        if not isinstance(self.option_policy, PolicyOverOptions):
            raise ValueError(
                "PPOCLoss trains a softmax policy over options; got "
                f"{type(self.option_policy).__name__} (use OptionCriticLoss for epsilon-greedy)"
            )
        if not 0.0 < clip_epsilon < 1.0:
            raise ValueError(f"clip_epsilon must be in (0, 1), got {clip_epsilon}")
        if option_policy_steps not in ("switch", "all"):
            raise ValueError(
                f"option_policy_steps must be 'switch' or 'all', got {option_policy_steps!r}"
            )
        self.clip_epsilon = clip_epsilon
        self.option_entropy_coeff = option_entropy_coeff
        self.option_policy_coeff = option_policy_coeff
        self.option_policy_steps = option_policy_steps
        self.clip_option_policy = clip_option_policy

    def _loss_in_keys(self) -> list[NestedKey]:
        """Every option loss's entries, the surrogate's (A_t, log pi_old), the critic's target,
        and the option-policy term's: A^Omega_t, b_t (steps ``"switch"``), log pi_Omega,old
        (when clipped)."""
        tk = self.tensor_keys
        switch = [tk.termination] if self.option_policy_steps == "switch" else []
        clipped = [tk.option_log_prob] if self.clip_option_policy else []
        return [
            *super()._loss_in_keys(),
            tk.advantage,
            tk.sample_log_prob,
            tk.value_target,
            tk.option_advantage,
            *switch,
            *clipped,
        ]

    @property
    def out_keys(self) -> list[str]:
        """The surrogate's entries (with its clip fraction and approximate KL), the entropy,
        critic, termination and option-policy ones, and the usage balance's when c_bal > 0."""
        return [
            "loss_objective",
            "clip_fraction",
            "kl_approx",
            *self._entropy_critic_out_keys(),
            *self._termination_out_keys(),
            "loss_option_policy",
            "option_entropy",
            "loss_option_entropy",
            *self._usage_balance_out_keys(),
        ]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        tensordict = tensordict.clone(False)
        advantage = self._advantage(tensordict)
        out = TensorDict({}, batch_size=[])

        dist = self._intra_option_dist(tensordict)
        log_prob = dist.log_prob(tensordict.get(self.tensor_keys.action))
        old_log_prob = self._per_step(tensordict, self.tensor_keys.sample_log_prob)
        loss, clipped = terms.clipped_surrogate(
            log_prob, old_log_prob, advantage, self.clip_epsilon
        )
        out.set("loss_objective", loss.mean())
        out.set("clip_fraction", clipped.float().mean())
        out.set("kl_approx", (old_log_prob - log_prob.detach()).mean())
        self._entropy_terms(dist, out)
        q = self.values.q_values(tensordict)
        option_dist = self.values.option_dist(tensordict, None)
        v = state_value(q.detach(), option_dist.probs.detach(), self.state_value)
        self._critic_terms(tensordict, q, out)
        self._termination_terms(tensordict, q, v, out)
        self._option_policy_terms(tensordict, option_dist, out)
        self._usage_balance_terms(option_dist.probs, out)
        return out

    def _option_policy_mask(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        if self.option_policy_steps == "all":
            return None
        is_init = self._per_step(tensordict, self.tensor_keys.is_init).bool()
        return is_init | self._per_step(tensordict, self.tensor_keys.termination).bool()

    def _option_policy_terms(
        self, tensordict: TensorDictBase, dist: torch.distributions.Categorical, out: TensorDict
    ) -> None:
        """PPO-clipped (or plain) policy gradient for pi_Omega on A^Omega = Q(s,w) - V(s)."""
        mask = self._option_policy_mask(tensordict)
        option = tensordict.get(self.tensor_keys.option)
        option_advantage = self._per_step(tensordict, self.tensor_keys.option_advantage).detach()
        log_prob = gather_option(dist.logits, option)  # = dist.log_prob(option)
        if self.clip_option_policy:
            old = self._per_step(tensordict, self.tensor_keys.option_log_prob)
            per_step, _ = terms.clipped_surrogate(
                log_prob, old, option_advantage, self.clip_epsilon
            )
        else:
            per_step = terms.policy_gradient(log_prob, option_advantage)
        loss, entropy = terms.masked_means(mask, per_step, dist.entropy())
        out.set("loss_option_policy", self.option_policy_coeff * loss)
        out.set("option_entropy", entropy.detach())
        out.set("loss_option_entropy", -self.option_entropy_coeff * entropy)
