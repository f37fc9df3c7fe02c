"""The tensor-level interface the executor, the value estimator and the losses need from the parts.

Each part of an option agent is used in two ways: as a TensorDict module (``module(td)``) and,
inside :class:`~optionrl.modules.OptionExecutor`, :class:`~optionrl.objectives.OptionGAE` and the
losses, through explicit tensors at chosen states (s_t, s_{t+1}, w_{t-1}, w_t). The second use is
this module's protocols; the built-in parts implement them, and a custom part must too:

* :class:`IntraOptionPart` pi(a | s, w): ``n_options``, ``option_key``, ``action_key``,
  ``log_prob_key``, ``in_keys``, ``out_keys``, ``__call__(td)`` (writes the action and its
  log-probability) and ``get_dist(td)``;
* :class:`TerminationPart` beta(s, w): ``n_options``, ``observation_keys`` and
  ``prob(observations, option)``;
* :class:`OptionPolicyPart` pi_Omega(w | s): ``n_options``, ``observation_keys`` (``[]`` if it
  reads no observation, e.g. epsilon-greedy over Q) and ``dist(observations, option_values)``;
* :class:`CriticPart` Q_Omega(s, .): ``n_options``, ``observation_keys`` and
  ``values(observations)``.

``observations`` is the list ``[td[k] for k in part.observation_keys]``. :func:`check_part` is
called at construction by the executor, the agent, the estimator and the losses, so that a part
missing a member fails there with the list of what is missing, not deep inside a rollout.

Your own network inside a built-in part (``examples/recipes/custom_network.py``) needs fewer
members: :class:`~optionrl.modules.IntraOptionPolicy` ``(net)`` and
:class:`~optionrl.modules.TerminationHead` ``(net)`` call ``net(*observations, option)`` (the
observation tensors in the part's key order, the int64 option index last) and read
``net.n_options`` and ``net.out_dim`` (2 x the action width for a Gaussian policy, the number of
actions for a categorical one, 1 for the termination's logit);
:class:`~optionrl.modules.OptionValueCritic` ``(net, n_options)`` and
:class:`~optionrl.modules.PolicyOverOptions` ``(net, n_options)`` call ``net(*observations)`` ->
[*B, n_options] (Q values, logits).
"""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Integral
from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase


@runtime_checkable
class IntraOptionPart(Protocol):
    """pi(a | s, w): a TensorDict actor reading the observations and ``option_key``.

    Calling it on a tensordict writes ``action_key`` and ``log_prob_key``; ``get_dist(td)``
    returns the distribution the losses differentiate.

    Examples:
        >>> from torchrl.data import Bounded
        >>> from optionrl import IntraOptionPart, build_option_agent
        >>> agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
        >>> isinstance(agent.policy, IntraOptionPart)
        True
        >>> isinstance(agent.critic, IntraOptionPart)
        False
    """

    n_options: int
    option_key: str
    action_key: str
    log_prob_key: str
    in_keys: Sequence[Any]
    out_keys: Sequence[Any]

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase: ...

    def get_dist(self, tensordict: TensorDictBase) -> torch.distributions.Distribution: ...


@runtime_checkable
class TerminationPart(Protocol):
    """beta(s, w) in [0, 1] for explicit tensors: ``prob(observations, option) -> [*B]``.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> from optionrl import TerminationPart, build_option_agent
        >>> agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
        >>> isinstance(agent.termination, TerminationPart)
        True
        >>> beta = agent.termination.prob([torch.zeros(4, 3)], torch.tensor([0, 1, 1, 0]))
        >>> beta.shape, bool(((beta > 0) & (beta < 1)).all())
        (torch.Size([4]), True)
    """

    n_options: int
    observation_keys: Sequence[str]

    def prob(self, observations: Sequence[torch.Tensor], option: torch.Tensor) -> torch.Tensor: ...


@runtime_checkable
class OptionPolicyPart(Protocol):
    """pi_Omega(. | s): ``dist(observations, option_values) -> Categorical`` over the K options.

    ``option_values`` is Q_Omega(s, .) when the executor / estimator has it (an epsilon-greedy
    policy needs it, a softmax policy ignores it).

    Examples:
        >>> from torchrl.data import Bounded
        >>> from optionrl import EpsilonGreedyOptionPolicy, OptionPolicyPart, build_option_agent
        >>> agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
        >>> isinstance(agent.option_policy, OptionPolicyPart)
        True
        >>> isinstance(EpsilonGreedyOptionPolicy(2), OptionPolicyPart)
        True
    """

    n_options: int
    observation_keys: Sequence[str]

    def dist(
        self, observations: Sequence[torch.Tensor], option_values: torch.Tensor | None = None
    ) -> torch.distributions.Categorical: ...


@runtime_checkable
class CriticPart(Protocol):
    """Q_Omega(s, .) for every option: ``values(observations) -> [*B, n_options]``.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> from optionrl import CriticPart, build_option_agent
        >>> agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
        >>> isinstance(agent.critic, CriticPart)
        True
        >>> agent.critic.values([torch.zeros(4, 3)]).shape
        torch.Size([4, 2])
    """

    n_options: int
    observation_keys: Sequence[str]

    def values(self, observations: Sequence[torch.Tensor]) -> torch.Tensor: ...


PART_PROTOCOLS: dict[str, type] = {
    "intra_option_policy": IntraOptionPart,
    "termination": TerminationPart,
    "option_policy": OptionPolicyPart,
    "critic": CriticPart,
}


def protocol_members(protocol: type) -> list[str]:
    """The attribute and method names a part must have to satisfy ``protocol``."""
    names = set(getattr(protocol, "__annotations__", {}))
    for name, value in vars(protocol).items():
        if callable(value) and (not name.startswith("_") or name == "__call__"):
            names.add(name)
    return sorted(names)


def check_part(part: object, protocol: type, role: str) -> None:
    """Raise ``TypeError`` naming ``role`` and the missing members if ``part`` lacks any.

    Examples:
        >>> from optionrl.modules import CriticPart, check_part
        >>> check_part(object(), CriticPart, "critic")
        Traceback (most recent call last):
        ...
        TypeError: critic: object does not implement CriticPart; missing: n_options,
        observation_keys, values (see optionrl.modules.protocols)
    """
    missing = [name for name in protocol_members(protocol) if not hasattr(part, name)]
    if missing:
        raise TypeError(
            f"{role}: {type(part).__name__} does not implement {protocol.__name__}; missing: "
            f"{', '.join(missing)} (see optionrl.modules.protocols)"
        )
    observation_keys = getattr(part, "observation_keys", None)
    if isinstance(observation_keys, str | bytes):
        raise TypeError(
            f"{role}: observation_keys must be a sequence of keys, got the string "
            f"{observation_keys!r} (use [{observation_keys!r}])"
        )
    n_options = part.n_options
    if isinstance(n_options, bool) or not isinstance(n_options, Integral) or n_options < 1:
        raise TypeError(f"{role}: n_options must be a positive int, got {n_options!r}")
