"""OptionAgent: the four option-critic parts plus the executor, built in one call.

Parts (names used by ``parameters_of`` / ``set_trainable`` and the stage schedule):
``"intra_option_policy"`` pi(a|s,w), ``"termination"`` beta(s,w), ``"option_policy"``
pi_Omega(w|s), ``"critic"`` Q_Omega(s,.). Defaults follow the paper (Sec. IV-C, VI): 2x128 tanh
MLPs, one shared intra-option and one shared termination network taking the option as input.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Literal

import torch
from torch import nn
from torchrl.data import Composite, TensorSpec

from optionrl import keys
from optionrl.modules.critic import OptionValueCritic
from optionrl.modules.executor import OptionExecutor
from optionrl.modules.interest import InterestFunction, with_interest
from optionrl.modules.intra_option import (
    CONTINUOUS_DISTRIBUTIONS,
    Distribution,
    IntraOptionPolicy,
    action_layout,
)
from optionrl.modules.networks import (
    DEFAULT_HIDDEN,
    ObservationMLP,
    OptionConditionedMLP,
    Parameterisation,
)
from optionrl.modules.option_policy import EpsilonGreedyOptionPolicy, PolicyOverOptions
from optionrl.modules.protocols import (
    PART_PROTOCOLS,
    CriticPart,
    IntraOptionPart,
    OptionPolicyPart,
    TerminationPart,
    check_part,
)
from optionrl.modules.termination import TerminationHead

PART_NAMES: tuple[str, ...] = ("intra_option_policy", "termination", "option_policy", "critic")


def freeze(module: nn.Module, trainable: bool = False) -> nn.Module:
    """Set ``requires_grad = trainable`` on every parameter of ``module`` (default: freeze).

    Returns ``module``. ``agent.set_trainable(part, trainable)`` does this for a named part.

    Examples:
        >>> from torch import nn
        >>> from optionrl import freeze
        >>> net = freeze(nn.Linear(3, 2))
        >>> [p.requires_grad for p in net.parameters()]
        [False, False]
        >>> [p.requires_grad for p in freeze(net, trainable=True).parameters()]
        [True, True]
    """
    for param in module.parameters():
        param.requires_grad_(trainable)
    return module


class OptionAgent(nn.Module):
    """Holds ``policy``, ``termination``, ``option_policy``, ``critic`` and ``executor``.

    Args:
        policy, termination, option_policy, critic: the four parts pi(a|s,w), beta(s,w),
            pi_Omega(w|s), Q_Omega(s,.); each must implement its protocol of
            :mod:`optionrl.modules.protocols` (``TypeError`` otherwise).
        executor: the acting :class:`OptionExecutor` (default: built over the four parts).

    Usually built by :func:`build_option_agent`. The losses and :class:`OptionGAE` read the parts
    from the agent, and the stage schedule freezes them by name (``PART_NAMES``).

    Examples:
        >>> from torchrl.data import Bounded
        >>> from optionrl import OptionAgent, build_option_agent
        >>> built = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
        >>> agent = OptionAgent(built.policy, built.termination, built.option_policy, built.critic)
        >>> agent.n_options, type(agent.executor).__name__
        (2, 'OptionExecutor')
        >>> agent.set_trainable("critic", False)
        >>> any(p.requires_grad for p in agent.parameters_of("critic"))
        False
        >>> agent.part("intra_option_policy") is agent.policy
        True
    """

    def __init__(
        self,
        policy: IntraOptionPart,
        termination: TerminationPart,
        option_policy: OptionPolicyPart,
        critic: CriticPart,
        executor: OptionExecutor | None = None,
    ):
        super().__init__()
        parts = (policy, termination, option_policy, critic)
        for name, part in zip(PART_NAMES, parts, strict=True):
            check_part(part, PART_PROTOCOLS[name], name)
        self.policy = policy
        self.termination = termination
        self.option_policy = option_policy
        self.critic = critic
        if executor is None:
            executor = OptionExecutor(policy, termination, option_policy, critic)
        self.executor = executor
        self.n_options = policy.n_options

    def part(self, name: str) -> nn.Module:
        """The module of a part by name (see ``PART_NAMES``)."""
        if name not in PART_NAMES:
            raise ValueError(f"unknown agent part {name!r}; expected one of {PART_NAMES}")
        return self.policy if name == "intra_option_policy" else getattr(self, name)

    def parameters_of(self, name: str) -> Iterator[nn.Parameter]:
        return self.part(name).parameters()

    def set_trainable(self, name: str, trainable: bool) -> None:
        freeze(self.part(name), trainable)


def _observation_dim(observation: int | TensorSpec, observation_keys: Sequence[str]) -> int:
    if isinstance(observation, int):
        if observation < 1:
            raise ValueError(f"obs_dim must be a positive int, got {observation}")
        return observation
    if isinstance(observation, Composite):
        missing = [k for k in observation_keys if k not in observation.keys(True)]
        if missing:
            raise ValueError(
                f"observation keys {missing} not in the observation spec "
                f"(keys: {list(observation.keys(True, True))})"
            )
        return sum(int(observation[k].shape[-1]) for k in observation_keys)
    return int(observation.shape[-1])


def _check_float32(observation: int | TensorSpec, observation_keys: Sequence[str]) -> None:
    """The networks are float32: a float64 observation would fail deep in a matmul."""
    if isinstance(observation, int):
        return
    specs = (
        {k: observation[k] for k in observation_keys}
        if isinstance(observation, Composite)
        else {"observation": observation}
    )
    double = sorted(str(k) for k, spec in specs.items() if spec.dtype == torch.float64)
    if double:
        raise ValueError(
            f"observation entries {double} are float64 and the networks are float32; cast "
            "the env first: env = optionrl.prepare_env(env) (TorchRL's DoubleToFloat)"
        )


def build_option_agent(
    observation: int | TensorSpec,
    action_spec: TensorSpec,
    n_options: int,
    *,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    parameterisation: Parameterisation = "shared",
    option_features: Sequence[float] | torch.Tensor | None = None,
    observation_keys: Sequence[str] = (keys.OBSERVATION,),
    action_key: str = keys.ACTION,
    distribution: Distribution = "tanh_normal",
    option_policy: Literal["softmax", "epsilon_greedy"] = "softmax",
    epsilon: float = 0.05,
    interest: bool = False,
    activation: type[nn.Module] = nn.Tanh,
) -> OptionAgent:
    """Build every option-critic part for an environment.

    Args:
        observation: observation width, or an observation spec (a ``Composite`` is read at
            ``observation_keys``, whose last dims are concatenated).
        action_spec: the spec of the entry at ``action_key`` (per env, unbatched):
            ``Bounded``/``Unbounded`` (Gaussian policy); ``Categorical`` (index) or ``OneHot``
            (one-hot code: ``GymEnv``'s default for a Gymnasium ``Discrete``), a categorical
            policy that writes the encoding the spec declares; ``MultiCategorical``, ``Binary``
            or ``MultiOneHot`` (Gymnasium ``MultiDiscrete``/``MultiBinary``), independent
            categoricals. Any other spec is refused naming it
            (:func:`~optionrl.modules.intra_option.action_layout`).
        n_options: number of options K.
        option_features: a [K] or [K, d] table fed to the shared networks instead of a one-hot
            code (the paper feeds K_f).
        distribution: for continuous actions, ``"tanh_normal"`` (squashed into the spec bounds)
            or ``"normal"`` (the environment clips); a discrete spec sets its own.
        option_policy: ``"softmax"`` (PPOC) or ``"epsilon_greedy"`` over Q_Omega (option-critic).
        interest: reweight the policy over options by a learned interest function I_w(s)
            (:func:`~optionrl.modules.interest.with_interest`; Khetarpal et al. 2020), whose
            network is laid out as the termination head's (``parameterisation``, features).

    Examples:
        >>> from torchrl.data import Bounded, Categorical, Composite, Unbounded
        >>> from optionrl import build_option_agent
        >>> agent = build_option_agent(3, Bounded(-2.0, 2.0, shape=(1,)), 4, hidden=(8,))
        >>> agent.n_options, agent.policy.distribution, type(agent.option_policy).__name__
        (4, 'tanh_normal', 'PolicyOverOptions')
        >>> spec = Composite(observation=Unbounded(shape=(3,)), goal=Unbounded(shape=(2,)))
        >>> agent = build_option_agent(
        ...     spec, Categorical(5), 2, hidden=(8,), observation_keys=("observation", "goal"),
        ...     option_policy="epsilon_greedy",
        ... )
        >>> agent.policy.distribution, agent.critic.observation_keys, agent.option_policy.epsilon
        ('categorical', ['observation', 'goal'], 0.05)
        >>> from torchrl.data import OneHot
        >>> build_option_agent(3, OneHot(5), 2, hidden=(8,)).policy.distribution
        'one_hot'
    """
    if n_options < 1:
        raise ValueError(f"n_options must be >= 1, got {n_options}")
    obs_dim = _observation_dim(observation, observation_keys)
    _check_float32(observation, observation_keys)
    layout = action_layout(action_spec)
    width, low, high = layout.width, layout.low, layout.high
    if layout.distribution is not None:
        distribution = layout.distribution
    elif distribution not in CONTINUOUS_DISTRIBUTIONS:
        raise ValueError(
            f"distribution={distribution!r} needs a discrete action spec (a Categorical action "
            f"spec, or OneHot, MultiCategorical, MultiOneHot, Binary); the spec is "
            f"{type(action_spec).__name__}, continuous: use one of {CONTINUOUS_DISTRIBUTIONS}"
        )

    def conditioned(out_dim: int) -> OptionConditionedMLP:
        return OptionConditionedMLP(
            obs_dim,
            n_options,
            out_dim,
            hidden=hidden,
            parameterisation=parameterisation,
            option_features=option_features,
            activation=activation,
        )

    policy_kwargs = {} if low is None else {"action_low": low, "action_high": high}
    if layout.distribution not in (None, "categorical"):  # the encodings with their own dtype
        policy_kwargs.update(action_nvec=layout.nvec, action_dtype=layout.dtype)
    policy = IntraOptionPolicy(
        conditioned(width),
        distribution=distribution,
        in_keys=observation_keys,
        action_key=action_key,
        **policy_kwargs,
    )
    termination = TerminationHead(conditioned(1), in_keys=observation_keys)
    critic = OptionValueCritic(
        ObservationMLP(obs_dim, n_options, hidden=hidden, activation=activation),
        n_options,
        in_keys=observation_keys,
    )
    if option_policy == "softmax":
        over_options = PolicyOverOptions(
            ObservationMLP(obs_dim, n_options, hidden=hidden, activation=activation),
            n_options,
            in_keys=observation_keys,
        )
    elif option_policy == "epsilon_greedy":
        over_options = EpsilonGreedyOptionPolicy(n_options, epsilon)
    else:
        raise ValueError(
            f"option_policy must be 'softmax' or 'epsilon_greedy', got {option_policy!r}"
        )
    if interest:
        over_options = with_interest(
            over_options, InterestFunction(conditioned(1), n_options), in_keys=observation_keys
        )
    return OptionAgent(policy, termination, over_options, critic)
