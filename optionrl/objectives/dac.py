"""DAC: the double actor-critic architecture for learning options (Zhang & Whiteson 2019).

DAC reads call-and-return option execution as two augmented MDPs that share one option-value
critic Q(s, w) (paper Sec. 3 and its Algorithm 1; both MDPs' state values are expressed through
Q, so one critic suffices):

* high MDP: state (s_t, w_{t-1}), action w_t, master policy

      pi^H(w | s_t, w_{t-1}) = (1 - b_t) 1[w = w_{t-1}] + b_t pi_Omega(w | s_t)
      with b_t = beta(s_t, w_{t-1}),

  and pi^H(w | s_t) = pi_Omega(w | s_t) where ``is_init``. Its value is
  V^H(s_t, w_{t-1}) = sum_w pi^H(w | s_t, w_{t-1}) Q(s_t, w), which is Bacon et al.'s
  U(s_t, w_{t-1}) = (1 - beta) Q(s_t, w_{t-1}) + beta V(s_t) with V(s) = sum_w pi_Omega(w|s) Q(s, w)
  (V(s_t) itself where ``is_init``);
* low MDP: state (s_t, w_t), action a_t, policy pi(a | s_t, w_t), value Q(s_t, w_t).

:class:`DACGAE` (all values with the networks before the update, no gradient; the ``(1 -
terminated)`` / ``(1 - done)`` factors are those of :class:`~optionrl.objectives.OptionGAE`):

    delta^L_t = r_t + gamma (1 - terminated_{t+1}) U(s_{t+1}, w_t) - Q(s_t, w_t)
    delta^H_t = r_t + gamma (1 - terminated_{t+1}) U(s_{t+1}, w_t) - V^H(s_t, w_{t-1})
    A^X_t     = delta^X_t + gamma lambda (1 - done_{t+1}) A^X_{t+1},   X in {L, H}
    value_target_t = A^L_t + Q(s_t, w_t)

Both TD errors bootstrap from U(s_{t+1}, w_t) = V^H(s_{t+1}, w_t), the expectation of
Q(s_{t+1}, w_{t+1}) under pi^H (the DeepRL code, ``ASquaredC_PPO_agent.py`` on its ``DAC``
branch, bootstraps the low MDP from the sampled Q(s_{t+1}, w_{t+1}), the same expectation).
A^L, ``value_target`` and ``option_advantage`` are OptionGAE's; A^H is written to
``master_advantage``.

:class:`DACLoss` terms (scalars of the output TensorDict; their sum is the total loss):

* ``loss_objective``      = mean_t -min(rho_t A^L_t, clip(rho_t, 1 - eps, 1 + eps) A^L_t),
  rho_t = pi(a_t | s_t, w_t) / pi_old(a_t | s_t, w_t);
* ``loss_master``         = c_M mean_t -min(rho^H_t A^H_t, clip(rho^H_t, 1 - eps, 1 + eps) A^H_t),
  rho^H_t = pi^H(w_t | s_t, w_{t-1}) / pi^H_old(w_t | s_t, w_{t-1}), over every step (continuing
  the option is an action of pi^H too); its gradient reaches beta and pi_Omega;
* ``loss_entropy``        = -c_H mean_t H(pi(. | s_t, w_t));
* ``loss_master_entropy`` = -c_HM mean_t H(pi^H(. | s_t, w_{t-1}));
* ``loss_critic``         = c_Q mean_t d(Q(s_t, w_t), value_target_t).

pi^H_old is rebuilt from what the :class:`~optionrl.modules.OptionExecutor` stored at collection,
``termination_prob`` = beta_old(s_t, w_{t-1}) and ``option_log_prob`` = log pi_Omega,old(w_t | s_t):

    pi^H_old(w_t) = p_t                                        where is_init
                  = (1 - b_t) 1[w_t = w_{t-1}] + b_t p_t       elsewhere,
    b_t = termination_prob_t,  p_t = exp(option_log_prob_t)

the behaviour's own probability, as PPO uses the stored ``action_log_prob`` (and DeepRL stores
pi^H at collection), so the ratio is right even if the learner's weights moved since collection.

Stage overrides of the acting executor (``behaviour``, as in OptionGAE; the rules are
:class:`~optionrl.modules.behaviour.StageBehaviour`'s): with termination disabled beta = 0 (the
executor stores ``termination_prob`` = 0), with a fixed option pi_Omega is a point mass on it (the
executor stores ``option_log_prob`` = 0), and where it overrides an option w_{t-1} != fixed still
executing (a fixed stage that begins mid-episode) beta = 1 (stored as such). V^H, U and the loss's
pi^H use the same rules (:func:`acting_option_choice`), so the master term trains the policy that
acted: beta gets no gradient while termination is disabled, and with a fixed option
pi^H(w_t) = 1 gives no master gradient at all.

With one option pi^H = 1, V^H = Q and A^H = A^L: the master terms are constants with zero
gradient (``loss_master`` = -mean_t A^H_t) and the others are TorchRL's ``ClipPPOLoss``.

Where this differs from the DeepRL code: both surrogates are summed in every minibatch (DeepRL's
DAC+A2C sums them too; its DAC+PPO runs one PPO phase per MDP); the critic regresses Q(s_t, w_t)
on the low MDP's GAE target only (TorchRL's PPO target; DeepRL also fits the pi^H-mixture V^H of
the same Q to the high MDP's return, and uses lambda = 1 returns as targets); advantages are
standardised per minibatch (TorchRL's rule; DeepRL standardises over the whole batch). As in
DeepRL's DAC+PPO, the intra-option policies get no entropy bonus by default (``entropy_coeff``
c_H = 0, as PPOC's) and the entropy weight is on pi^H (``master_entropy_coeff`` 0.01).

Reference: S. Zhang, S. Whiteson, "DAC: The Double Actor-Critic Architecture for Learning
Options", NeurIPS 2019 (arXiv:1904.12691).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch.distributions import Categorical
from torch.nn.functional import one_hot

from optionrl import keys
from optionrl.modules.agent import OptionAgent
from optionrl.modules.behaviour import stage_behaviour_of
from optionrl.modules.option_policy import PolicyOverOptions
from optionrl.modules.protocols import (
    CriticPart,
    IntraOptionPart,
    TerminationPart,
)
from optionrl.objectives import terms
from optionrl.objectives.base import OptionLossBase
from optionrl.objectives.value import (
    Behaviour,
    OptionGAE,
    OptionValueTerms,
    StateValueMode,
    behaviour_beta,
    gae_scan,
    gather_option,
    unique_keys,
)

#: A^H_t, the GAE advantage of the high MDP (written by :class:`DACGAE`).
MASTER_ADVANTAGE = "master_advantage"


def master_policy(
    beta: torch.Tensor, stay: torch.Tensor, option_probs: torch.Tensor, is_init: torch.Tensor
) -> torch.Tensor:
    """pi^H = pi_Omega where ``is_init``, else (1 - beta) stay + beta pi_Omega (elementwise).

    ``stay`` = 1[w = w_{t-1}]: a one-hot [*B, K] with ``option_probs`` [*B, K] (and ``beta``,
    ``is_init`` [*B, 1]) for the whole distribution, or [*B] tensors for one option per step.

    Examples:
        >>> import torch
        >>> from optionrl.objectives.dac import master_policy
        >>> probs = torch.tensor([[0.3, 0.7], [0.3, 0.7]])
        >>> stay = torch.tensor([[1.0, 0.0], [1.0, 0.0]])  # w_{t-1} = 0
        >>> beta, is_init = torch.tensor([[0.5], [0.5]]), torch.tensor([[False], [True]])
        >>> master_policy(beta, stay, probs, is_init)
        tensor([[0.6500, 0.3500],
                [0.3000, 0.7000]])
    """
    return torch.where(is_init, option_probs, (1.0 - beta) * stay + beta * option_probs)


def acting_option_choice(
    values: OptionValueTerms,
    tensordict: TensorDictBase,
    prev_option: torch.Tensor,
    behaviour: Behaviour,
    option_values: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(beta(s, w_{t-1}) [*B], pi_Omega(. | s) [*B, K]) of the policy that acts: the networks'
    under ``behaviour``'s stage overrides
    (:meth:`~optionrl.modules.behaviour.StageBehaviour.termination_prob` and
    :meth:`~optionrl.modules.behaviour.StageBehaviour.option_probs`, as in :class:`OptionGAE`).
    ``option_values`` Q(s, .) is passed to the policy over options (an epsilon-greedy one needs
    it).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from optionrl import build_option_agent
        >>> from optionrl.objectives.dac import acting_option_choice
        >>> from optionrl.objectives.value import OptionValueTerms
        >>> agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
        >>> values = OptionValueTerms(agent.critic, agent.termination, agent.option_policy)
        >>> td = TensorDict(observation=torch.zeros(4, 3), batch_size=[4])
        >>> agent.executor.termination_enabled, agent.executor.fixed_option = False, 1
        >>> prev = torch.tensor([1, 1, 0, 0])  # option 1 overrides option 0: a forced switch
        >>> beta, probs = acting_option_choice(values, td, prev, agent.executor)
        >>> beta.tolist(), probs[0].tolist()
        ([0.0, 0.0, 1.0, 1.0], [0.0, 1.0])
    """
    stage = stage_behaviour_of(behaviour)
    probs = stage.option_probs(
        lambda: values.option_dist(tensordict, option_values).probs,
        prev_option.shape,
        values.option_policy.n_options,
        device=prev_option.device,
    )
    return behaviour_beta(values, tensordict, prev_option, stage), probs


class DACGAE(OptionGAE):
    """OptionGAE plus the high-MDP advantage A^H of DAC; see the module docstring.

    Writes OptionGAE's ``advantage`` A^L_t, ``value_target`` and ``option_advantage``, and
    ``master_advantage`` A^H_t (all [*B, T, 1]), in place. Reads ``prev_option`` and ``is_init``
    besides OptionGAE's inputs. The behaviour's stage overrides apply to V^H and U alike.

    Args:
        gamma, lmbda, critic, termination, option_policy, behaviour, value_terms: as
            :class:`OptionGAE`.
        state_value: must be ``"policy"``: DAC's values are expectations under pi^H.

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import build_option_agent, make_option_transforms
        >>> from optionrl.objectives.dac import DACGAE
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                            hidden=(8,))
        >>> rollout = env.rollout(6, agent.executor)
        >>> estimator = DACGAE.from_agent(agent, gamma=0.99, lmbda=0.95, behaviour=agent.executor)
        >>> rollout = estimator(rollout)
        >>> rollout["master_advantage"].shape, rollout["advantage"].shape
        (torch.Size([6, 1]), torch.Size([6, 1]))
        >>> DACGAE.from_agent(agent, gamma=0.99, lmbda=0.95, state_value="max")
        Traceback (most recent call last):
        ...
        ValueError: DACGAE needs state_value='policy' ...
    """

    @dataclass
    class _AcceptedKeys(OptionGAE._AcceptedKeys):
        """OptionGAE's keys and DAC's, with their defaults.

        Attributes:
            master_advantage: A^H_t, written. Defaults to ``"master_advantage"``.
            prev_option: w_{t-1}, read. Defaults to ``"prev_option"``.
            is_init: an episode's first step, read. Defaults to ``"is_init"``.
        """

        master_advantage: NestedKey = MASTER_ADVANTAGE
        prev_option: NestedKey = keys.PREV_OPTION
        is_init: NestedKey = keys.IS_INIT

    default_keys = _AcceptedKeys

    def __init__(self, *, state_value: StateValueMode = "policy", **kwargs: Any):
        if state_value != "policy":
            raise ValueError(
                f"DACGAE needs state_value='policy' (V^H and U are expectations under the master "
                f"policy), got {state_value!r}"
            )
        super().__init__(state_value=state_value, **kwargs)

    def _read_keys(self) -> tuple[list[NestedKey], list[NestedKey]]:
        """OptionGAE's entries, and V^H(s_t, w_{t-1})'s: w_{t-1}, is_init, beta(s_t, .)'s input."""
        now, later = super()._read_keys()
        tk = self.tensor_keys
        return [*now, tk.prev_option, tk.is_init, *self.terms.termination.observation_keys], later

    @property
    def out_keys(self) -> list[NestedKey]:
        """OptionGAE's entries and ``master_advantage``."""
        return unique_keys([*super().out_keys, self.tensor_keys.master_advantage])

    def master_value(
        self, tensordict: TensorDictBase, prev_option: torch.Tensor, is_init: torch.Tensor
    ) -> torch.Tensor:
        """V^H(s, w_{t-1}) = sum_w pi^H(w | s, w_{t-1}) Q(s, w) - c beta(s, w_{t-1}) 1[not
        is_init] of the acting policy, [*B]: the master policy's value, the deliberation cost c
        paid where it terminates w_{t-1} (= U_c(s, w_{t-1}) of :func:`continuation_value`; an
        episode's first choice is no switch)."""
        q = self.terms.q_values(tensordict)
        beta, probs = acting_option_choice(self.terms, tensordict, prev_option, self.behaviour, q)
        stay = one_hot(prev_option, probs.shape[-1]).to(probs.dtype)
        pi_high = master_policy(beta.unsqueeze(-1), stay, probs, is_init.unsqueeze(-1))
        cost = self.deliberation_cost * beta * (~is_init).to(beta.dtype)
        return (pi_high * q).sum(-1) - cost

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = super().forward(tensordict)
        tk = self.tensor_keys
        next_td = tensordict.get("next")
        option = tensordict.get(tk.option)
        is_init = tensordict.get(tk.is_init).reshape(option.shape).bool()
        prev = torch.where(is_init, 0, tensordict.get(tk.prev_option))
        v_high = self.master_value(tensordict, prev, is_init)
        u_next = self.master_value(next_td, option, torch.zeros_like(is_init))
        reward = self.shaped_reward(tensordict)
        master_advantage, _ = gae_scan(  # the same GAE recursion as OptionGAE's A^L
            self.gamma,
            self.lmbda,
            v_high.unsqueeze(-1).to(reward.dtype),
            u_next.unsqueeze(-1).to(reward.dtype),
            reward,
            next_td.get(tk.done),
            next_td.get(tk.terminated),
        )
        tensordict.set(tk.master_advantage, master_advantage)
        return tensordict


class DACLoss(OptionLossBase):
    """DAC with PPO on both augmented MDPs (Zhang & Whiteson 2019); see the module docstring.

    The low MDP's term is PPO's clipped surrogate for pi(a | s, w) on A^L,
    L = mean_t -min(rho_t A^L_t, clip(rho_t, 1 - eps, 1 + eps) A^L_t); the high MDP's is the same
    surrogate for the master policy pi^H(w_t | s_t, w_{t-1}) = (1 - beta) 1[w_t = w_{t-1}] +
    beta pi_Omega(w_t | s_t) on A^H, trained through beta and pi_Omega together. One critic
    Q(s, w) serves both MDPs. With one option DAC is TorchRL's ``ClipPPOLoss`` plus constant
    master terms (``tests/test_dac_loss.py``).

    Args:
        agent: an :class:`OptionAgent` (or pass ``policy``, ``termination``, ``option_policy``,
            ``critic``). The policy over options must be a softmax :class:`PolicyOverOptions`.
        clip_epsilon: PPO clip range eps for both ratios (default 0.2, PPOC's and DeepRL's).
        entropy_coeff: c_H, entropy of pi (default 0.0: DeepRL's DAC+PPO has no entropy bonus
            on the low MDP; PPOC's default, see :class:`PPOCLoss` for TorchRL's 0.01).
        master_entropy_coeff: c_HM, entropy of pi^H (default 0.01, DeepRL's
            ``entropy_weight``).
        critic_coeff, master_coeff: c_Q, c_M (default 1.0 each).
        loss_critic_type: ``"smooth_l1"`` (default, TorchRL's PPO default), ``"l2"`` or
            ``"l1"``.
        normalize_advantage: standardise A^L and A^H, each over the minibatch (default True,
            as DeepRL's DAC and PPOC's; TorchRL's ``ClipPPOLoss`` defaults to False).
        option_balance_coeff: c_bal of ``loss_option_balance`` (default 0.0: off).
        gamma, lmbda: not accepted (``TypeError``), as in TorchRL: call
            ``loss.make_value_estimator(gamma=..., lmbda=...)`` to configure the
            :class:`DACGAE` used when the input has no advantage (default gamma 0.99,
            lmbda 0.95, as PPOC's); built from an agent it honours ``agent.executor``'s stage
            overrides.

    The defaults are those of ``optionrl-train algo=dac`` (``tests/test_defaults.py``).

    Outputs, besides the ``loss_*`` terms: ``clip_fraction`` / ``kl_approx`` (low ratio),
    ``master_clip_fraction`` / ``master_kl_approx`` (high ratio), ``entropy``,
    ``master_entropy`` and ``termination_prob`` (mean beta(s_t, w_{t-1}) off ``is_init``).

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import build_option_agent, make_option_transforms
        >>> from optionrl.objectives.dac import DACLoss
        >>> _ = torch.manual_seed(0)
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(2))
        >>> agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2,
        ...                            hidden=(8,))
        >>> loss = DACLoss(agent, clip_epsilon=0.2).make_value_estimator(gamma=0.99, lmbda=0.95)
        >>> with torch.no_grad():  # as in a Collector: the stored actions carry no graph
        ...     batch = env.rollout(8, agent.executor)
        >>> batch = loss.value_estimator(batch)  # advantage, value_target, master_advantage
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_master', 'loss_master_entropy', 'loss_objective']
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> out["master_clip_fraction"].item()  # the batch was just collected: rho^H = 1
        0.0
        >>> DACLoss(agent, lmbda=0.9)
        Traceback (most recent call last):
        ...
        TypeError: DACLoss does not take lmbda in its constructor ...
    """

    @dataclass
    class _AcceptedKeys(OptionLossBase._AcceptedKeys):
        """Configurable tensordict keys (``set_keys(name=key)``): every option loss's and

        Attributes:
            master_advantage: A^H_t, :class:`DACGAE`'s. Defaults to ``"master_advantage"``.
            termination_prob: beta_old(s_t, w_{t-1}) stored by the executor. Defaults to
                ``"termination_prob"``.
        """

        master_advantage: NestedKey = MASTER_ADVANTAGE
        termination_prob: NestedKey = keys.TERMINATION_PROB

    default_keys = _AcceptedKeys
    default_value_estimator = "dac_gae"
    SUPPORTED_VALUE_ESTIMATORS: ClassVar[tuple[str, ...]] = ("dac_gae",)
    value_estimator_class: ClassVar[type[OptionGAE]] = DACGAE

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
        master_entropy_coeff: float = 0.01,
        critic_coeff: float = 1.0,
        master_coeff: float = 1.0,
        loss_critic_type: str = "smooth_l1",
        normalize_advantage: bool = True,
        option_balance_coeff: float = 0.0,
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
            # DAC has no termination-gradient term: beta learns through pi^H in loss_master
            termination_coeff=0.0,
            termination_margin=0.0,
            loss_critic_type=loss_critic_type,
            normalize_advantage=normalize_advantage,
            state_value="policy",
            option_balance_coeff=option_balance_coeff,
            gamma=gamma,
            lmbda=lmbda,
        )
        if not isinstance(self.option_policy, PolicyOverOptions):
            raise ValueError(
                "DACLoss trains a softmax policy over options through pi^H; got "
                f"{type(self.option_policy).__name__}"
            )
        if not 0.0 < clip_epsilon < 1.0:
            raise ValueError(f"clip_epsilon must be in (0, 1), got {clip_epsilon}")
        self.clip_epsilon = clip_epsilon
        self.master_entropy_coeff = master_entropy_coeff
        self.master_coeff = master_coeff

    def _loss_in_keys(self) -> list[NestedKey]:
        """Every option loss's entries, the low surrogate's (A^L_t, log pi_old), the critic's
        target, and the master term's: A^H_t and the stored beta_old, log pi_Omega,old."""
        tk = self.tensor_keys
        return [
            *super()._loss_in_keys(),
            tk.advantage,
            tk.sample_log_prob,
            tk.value_target,
            tk.master_advantage,
            tk.termination_prob,
            tk.option_log_prob,
        ]

    @property
    def out_keys(self) -> list[str]:
        """Both surrogates' entries (clip fractions, approximate KLs), the entropies, the
        critic's, ``termination_prob`` and the usage balance's when c_bal > 0."""
        return [
            "loss_objective",
            "clip_fraction",
            "kl_approx",
            *self._entropy_critic_out_keys(),
            *self._usage_balance_out_keys(),
            "loss_master",
            "master_clip_fraction",
            "master_kl_approx",
            "master_entropy",
            "loss_master_entropy",
            "termination_prob",
        ]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        tensordict = tensordict.clone(False)
        advantage = self._advantage(tensordict)
        master_advantage = self._per_step(tensordict, self.tensor_keys.master_advantage)
        if self.normalize_advantage:
            master_advantage = terms.standardize(master_advantage)
        out = TensorDict({}, batch_size=[])

        dist = self._intra_option_dist(tensordict)
        log_prob = dist.log_prob(tensordict.get(self.tensor_keys.action))
        old_log_prob = self._per_step(tensordict, self.tensor_keys.sample_log_prob)
        self._surrogate_terms(log_prob, old_log_prob, advantage, 1.0, "loss_objective", "", out)
        self._entropy_terms(dist, out)
        self._critic_terms(tensordict, self.values.q_values(tensordict), out)
        self._master_terms(tensordict, master_advantage, out)
        return out

    def _surrogate_terms(
        self,
        log_prob: torch.Tensor,
        old_log_prob: torch.Tensor,
        advantage: torch.Tensor,
        coeff: float,
        loss_key: str,
        prefix: str,
        out: TensorDict,
    ) -> None:
        """coeff * PPO clipped surrogate, with its clip fraction and approximate KL."""
        loss, clipped = terms.clipped_surrogate(
            log_prob, old_log_prob, advantage, self.clip_epsilon
        )
        out.set(loss_key, coeff * loss.mean())
        out.set(prefix + "clip_fraction", clipped.float().mean())
        out.set(prefix + "kl_approx", (old_log_prob - log_prob).detach().mean())

    def _master_terms(
        self, tensordict: TensorDictBase, advantage: torch.Tensor, out: TensorDict
    ) -> None:
        """PPO on pi^H(w_t | s_t, w_{t-1}) with the behaviour's stored pi^H_old, and H(pi^H)."""
        tk = self.tensor_keys
        is_init = self._per_step(tensordict, tk.is_init).bool()
        option = tensordict.get(tk.option)
        prev = torch.where(is_init, 0, tensordict.get(tk.prev_option))
        beta, probs = acting_option_choice(self.values, tensordict, prev, self.behaviour)
        stay = one_hot(prev, probs.shape[-1]).to(probs.dtype)
        pi_high = master_policy(beta.unsqueeze(-1), stay, probs, is_init.unsqueeze(-1))
        self._usage_balance_terms(probs, out)
        log_prob = gather_option(pi_high, option).log()
        old_prob = master_policy(
            self._per_step(tensordict, tk.termination_prob),
            (option == prev).to(probs.dtype),
            self._per_step(tensordict, tk.option_log_prob).exp(),
            is_init,
        )
        self._surrogate_terms(
            log_prob, old_prob.log(), advantage, self.master_coeff, "loss_master", "master_", out
        )
        # a Categorical clamps p log p at p = 0 (pi^H is one-hot while termination is disabled)
        entropy = terms.entropy(Categorical(probs=pi_high, validate_args=False))
        out.set("master_entropy", entropy.detach().mean())
        out.set("loss_master_entropy", -self.master_entropy_coeff * entropy.mean())
        out.set("termination_prob", terms.masked_mean(beta.detach(), ~is_init))
