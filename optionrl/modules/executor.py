"""OptionExecutor: the call-and-return option execution used as the acting policy.

For every environment in the batch at step t (Bacon et al. 2017, Alg. 1; paper Sec. VI):

    beta_t = beta(s_t, w_{t-1})                      (0 if termination is disabled)
    b_t    ~ Bernoulli(beta_t), b_t = False where is_init
    w_t    ~ pi_Omega(. | s_t) where is_init or b_t, else w_t = w_{t-1}
    a_t    ~ pi(. | s_t, w_t)

A stage's overrides (``stage_behaviour``, a :class:`~optionrl.modules.behaviour.StageBehaviour`)
change beta_t and the choice of w_t by the rules of :mod:`optionrl.modules.behaviour`: a fixed
option w* replaces pi_Omega by a point mass on w*; where it takes over from an option
w_{t-1} != w* still executing (a fixed stage that starts mid-episode) the behaviour switches for
certain: beta_t = 1, b_t = True, so that the stored (beta_t, w_t) is a choice the behaviour could
make.

It writes ``option``, ``termination``, ``termination_prob``, ``option_log_prob``
(log pi_Omega(w_t | s_t)), ``option_values`` Q_Omega(s_t, .) (when ``write_option_values``;
by default only for the epsilon-greedy policy over options, which reads it), the action keys of the
intra-option policy, and ``("next", prev_option) = w_t`` so ``step_mdp`` carries the option
forward like a recurrent state.

Deterministic mode (``set_exploration_type(ExplorationType.DETERMINISTIC)``, also TorchRL's
default outside collectors): b_t = [beta_t > 0.5], w_t = argmax pi_Omega, a_t = mode of pi.
"""

from __future__ import annotations

from dataclasses import replace

import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModuleBase, interaction_type

from optionrl import keys
from optionrl.modules.behaviour import FREE, StageBehaviour
from optionrl.modules.networks import check_option_index
from optionrl.modules.option_policy import EpsilonGreedyOptionPolicy
from optionrl.modules.protocols import (
    CriticPart,
    IntraOptionPart,
    OptionPolicyPart,
    TerminationPart,
    check_part,
)

_DETERMINISTIC = (InteractionType.DETERMINISTIC, InteractionType.MODE, InteractionType.MEAN)


def is_deterministic() -> bool:
    """True unless RANDOM exploration is set (TorchRL's default for actors is DETERMINISTIC)."""
    current = interaction_type()
    return current is None or current in _DETERMINISTIC


def sample_categorical(logits: torch.Tensor) -> torch.Tensor:
    """w ~ softmax(logits) by the Gumbel-max trick: argmax_w (logits_w - log(-log u_w)), u ~ U[0,1).

    Same law as ``Categorical.sample`` at a fraction of its cost for small batches.
    """
    return (logits - torch.rand_like(logits).log_().neg_().log_()).argmax(-1)


class OptionExecutor(TensorDictModuleBase):
    """Acting policy over options; see the module docstring for the per-step equations.

    Attributes:
        stage_behaviour: the stage's overrides, a
            :class:`~optionrl.modules.behaviour.StageBehaviour` (default: none); set it to
            change stage. The estimators and losses built from this executor read it at each
            call, and multi-process collectors send it to their workers as data.
        fixed_option: ``stage_behaviour.fixed_option`` (read/write): if not None, w_t is always
            this option (pi_Omega is not sampled and ``option_log_prob`` is 0, since the
            behaviour choice is deterministic); where it overrides another option still
            executing, beta_t = 1 and b_t = True.
        termination_enabled: ``stage_behaviour.termination_enabled`` (read/write): if False,
            beta is treated as 0: the option never terminates.

    ``write_option_values`` (default: only if ``option_policy`` is epsilon-greedy) runs the
    critic on every step to write ``option_values``; a softmax pi_Omega does not need them, and
    skipping that network pass makes PPOC's acting step ~10% cheaper
    (``python -m benchmarks.losses``).

    The parts are used through their tensor-level interface (:mod:`optionrl.modules.protocols`);
    a part that lacks a member raises ``TypeError`` here, at construction.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from optionrl import OptionExecutor, build_option_agent
        >>> agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
        >>> executor = OptionExecutor(agent.policy, agent.termination, agent.option_policy)
        >>> executor.termination_enabled = False  # beta = 0: an option runs until is_init
        >>> td = TensorDict(
        ...     observation=torch.zeros(4, 3),
        ...     prev_option=torch.tensor([1, 1, 0, 0]),
        ...     is_init=torch.tensor([[True], [False], [False], [False]]),
        ...     batch_size=[4],
        ... )
        >>> td = executor(td)
        >>> td["option"][1:].tolist(), td["termination"].tolist()  # w_t = w_{t-1} off is_init
        ([1, 0, 0], [False, False, False, False])
        >>> td["action"].shape, torch.equal(td["next", "prev_option"], td["option"])
        (torch.Size([4, 1]), True)
        >>> executor.fixed_option = 1  # e.g. stage 1 of the paper's schedule
        >>> executor(td)["option"].tolist()
        [1, 1, 1, 1]
        >>> OptionExecutor(agent.policy, object(), agent.option_policy)
        Traceback (most recent call last):
        ...
        TypeError: termination: object does not implement TerminationPart; missing: ...
    """

    def __init__(
        self,
        policy: IntraOptionPart,
        termination: TerminationPart,
        option_policy: OptionPolicyPart,
        critic: CriticPart | None = None,
        *,
        prev_option_key: str = keys.PREV_OPTION,
        option_key: str = keys.OPTION,
        is_init_key: str = keys.IS_INIT,
        termination_key: str = keys.TERMINATION,
        termination_prob_key: str = keys.TERMINATION_PROB,
        option_log_prob_key: str = keys.OPTION_LOG_PROB,
        option_values_key: str = keys.OPTION_VALUES,
        write_option_values: bool | None = None,
    ):
        super().__init__()
        check_part(policy, IntraOptionPart, "policy")
        check_part(termination, TerminationPart, "termination")
        check_part(option_policy, OptionPolicyPart, "option_policy")
        if critic is not None:
            check_part(critic, CriticPart, "critic")
        n_options = policy.n_options
        named = [("termination", termination), ("option_policy", option_policy)]
        if critic is not None:
            named.append(("critic", critic))
        for name, module in named:
            if module.n_options != n_options:
                raise ValueError(
                    f"{name} has n_options={module.n_options}, the intra-option policy has "
                    f"{n_options}; all option modules must agree"
                )
        greedy = isinstance(option_policy, EpsilonGreedyOptionPolicy)
        if greedy and critic is None:
            raise ValueError("an epsilon-greedy policy over options needs the critic")
        if write_option_values is None:
            write_option_values = greedy
        if write_option_values and critic is None:
            raise ValueError("write_option_values=True needs the critic")
        if greedy and not write_option_values:
            raise ValueError("an epsilon-greedy policy over options reads option_values")
        if policy.option_key != option_key:
            raise ValueError(
                f"the intra-option policy reads {policy.option_key!r} but the executor writes "
                f"the option to {option_key!r}"
            )
        self.policy = policy
        self.termination = termination
        self.option_policy = option_policy
        self.critic = critic
        self.n_options = n_options
        self.prev_option_key = prev_option_key
        self.option_key = option_key
        self.is_init_key = is_init_key
        self.termination_key = termination_key
        self.termination_prob_key = termination_prob_key
        self.option_log_prob_key = option_log_prob_key
        self.option_values_key = option_values_key
        self.write_option_values = bool(write_option_values)
        self._stage_behaviour = FREE
        obs_keys = [*termination.observation_keys, *option_policy.observation_keys]
        obs_keys += [k for k in policy.in_keys if k != option_key]
        if self.write_option_values:
            obs_keys += critic.observation_keys
        self.in_keys = list(dict.fromkeys([*obs_keys, prev_option_key, is_init_key]))
        self.out_keys = [
            option_key,
            termination_key,
            termination_prob_key,
            option_log_prob_key,
            *([option_values_key] if self.write_option_values else []),
            *policy.out_keys,
            ("next", prev_option_key),
        ]

    @property
    def stage_behaviour(self) -> StageBehaviour:
        return self._stage_behaviour

    @stage_behaviour.setter
    def stage_behaviour(self, value: StageBehaviour) -> None:
        if not isinstance(value, StageBehaviour):
            raise TypeError(f"stage_behaviour must be a StageBehaviour, got {value!r}")
        self._stage_behaviour = value.checked(self.n_options)

    @property
    def fixed_option(self) -> int | None:
        return self._stage_behaviour.fixed_option

    @fixed_option.setter
    def fixed_option(self, value: int | None) -> None:
        try:
            self.stage_behaviour = replace(self._stage_behaviour, fixed_option=value)
        except ValueError:
            raise ValueError(
                f"fixed_option must be None or an int in [0, {self.n_options - 1}], got {value!r}"
            ) from None

    @property
    def termination_enabled(self) -> bool:
        return self._stage_behaviour.termination_enabled

    @termination_enabled.setter
    def termination_enabled(self, value: bool) -> None:
        self.stage_behaviour = replace(self._stage_behaviour, termination_enabled=bool(value))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        prev = tensordict.get(self.prev_option_key, None)
        is_init = tensordict.get(self.is_init_key, None)
        if prev is None or is_init is None:
            raise KeyError(
                f"OptionExecutor needs {self.prev_option_key!r} and {self.is_init_key!r} in the "
                "input; append optionrl.make_option_transforms(n_options) to the environment"
            )
        is_init = is_init.reshape(prev.shape)
        prev = prev.masked_fill(is_init, 0)  # the primer's reset value is ignored anyway
        check_option_index(prev, self.n_options)
        deterministic = is_deterministic()

        q = None
        if self.write_option_values:
            q = self.critic.values([tensordict.get(k) for k in self.critic.observation_keys])
            tensordict.set(self.option_values_key, q)

        stage = self._stage_behaviour
        obs = [tensordict.get(k) for k in self.termination.observation_keys]
        # (an episode start keeps its beta: b_0 = False, no option is overridden there)
        beta = stage.termination_prob(
            prev, lambda: self.termination.prob(obs, prev), episode_start=is_init
        )
        b = (beta > 0.5) if deterministic else torch.bernoulli(beta)
        terminate = b > is_init  # b_t, False where is_init

        def draw() -> tuple[torch.Tensor, torch.Tensor]:
            option_obs = [tensordict.get(k) for k in self.option_policy.observation_keys]
            dist = self.option_policy.dist(option_obs, q)
            log_probs = dist.logits  # log pi_Omega(. | s_t), normalised by Categorical
            drawn = dist.mode if deterministic else sample_categorical(log_probs)
            option = torch.where(is_init | terminate, drawn, prev)
            # = dist.log_prob(option), without its broadcasting
            return option, log_probs.gather(-1, option.unsqueeze(-1)).squeeze(-1)

        option, option_log_prob = stage.choose_option(prev, draw, beta.dtype)

        tensordict.set(self.termination_prob_key, beta)
        tensordict.set(self.termination_key, terminate)
        tensordict.set(self.option_key, option)
        tensordict.set(self.option_log_prob_key, option_log_prob)
        tensordict = self.policy(tensordict)
        tensordict.set(("next", self.prev_option_key), option)
        return tensordict
