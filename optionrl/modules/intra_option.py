"""Intra-option policy pi(a | s, w) (Bacon et al. 2017; paper Sec. IV-C).

A ``ProbabilisticTensorDictSequential`` (the same kind of actor TorchRL's ``ClipPPOLoss`` takes):
a network reads ``[*in_keys, option_key]`` and writes the distribution parameters, then the
action is drawn and its log-probability stored under ``log_prob_key``.

Distributions:

* ``"tanh_normal"``: a = low + (high - low) (tanh(u) + 1) / 2, u ~ N(loc, scale) (squashed);
* ``"normal"``: a ~ N(loc, scale) per dimension, unbounded. For a *clipped* Gaussian append
  ``torchrl.envs.ClipTransform(in_keys_inv=["action"], low=..., high=...)`` to the env: the env
  receives the clipped action while the tensordict keeps the sampled one, so the stored
  log-probability stays exact (the usual PPO practice, e.g. OpenAI Baselines' PPOC);
* ``"categorical"``: a ~ Categorical(softmax(logits)) over ``n_actions`` (an integer index, the
  action of a TorchRL ``Categorical`` spec, e.g. ``GymEnv(..., categorical_action_encoding=True)``);
* ``"one_hot"``: the same law, the action written one-hot (TorchRL ``OneHotCategorical``; the
  action of a ``OneHot`` spec, what ``GymEnv`` gives a Gymnasium ``Discrete`` space by default);
* ``"multi_categorical"`` / ``"multi_one_hot"``: independent categoricals over ``action_nvec``
  (:class:`MultiCategorical`; the actions of ``MultiCategorical``/``Binary`` and ``MultiOneHot``
  specs, i.e. Gymnasium ``MultiDiscrete`` and ``MultiBinary``).

:func:`action_layout` reads which of them an action spec needs (the option agent and flat PPO
both use it); a spec no policy here can represent is refused naming it and what to use instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import torch
from tensordict.nn import (
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
)
from torch import nn
from torchrl.data import (
    Binary,
    Bounded,
    Categorical,
    MultiOneHot,
    OneHot,
    TensorSpec,
    Unbounded,
)
from torchrl.data import MultiCategorical as MultiCategoricalSpec
from torchrl.modules import IndependentNormal, NormalParamExtractor, OneHotCategorical, TanhNormal

from optionrl import keys
from optionrl.modules.networks import OptionConditionedMLP
from optionrl.modules.squashed_gaussian import SampledActingStep, SquashedGaussianSampler

Distribution = Literal[
    "tanh_normal", "normal", "categorical", "one_hot", "multi_categorical", "multi_one_hot"
]
CONTINUOUS_DISTRIBUTIONS: tuple[str, ...] = ("tanh_normal", "normal")
DISCRETE_DISTRIBUTIONS: tuple[str, ...] = (
    "categorical",
    "one_hot",
    "multi_categorical",
    "multi_one_hot",
)
DISTRIBUTIONS: tuple[str, ...] = (*CONTINUOUS_DISTRIBUTIONS, *DISCRETE_DISTRIBUTIONS)
_SUPPORTED_SPECS = (
    "Bounded/Unbounded (float, continuous: Gaussian), Categorical, OneHot, MultiCategorical, "
    "MultiOneHot or Binary (discrete)"
)


class MultiCategorical(torch.distributions.Distribution):
    """Independent categoricals, one per action dimension i with ``nvec[i]`` choices.

    ``logits`` [..., sum(nvec)] are split per dimension. The action is the stacked indices
    [..., len(nvec)] or (``one_hot=True``) the concatenated one-hot codes [..., sum(nvec)], in
    ``dtype``; ``log_prob`` and ``entropy`` sum over the dimensions, ``mode`` takes each argmax.

    Examples:
        >>> import torch
        >>> from optionrl.modules.intra_option import MultiCategorical
        >>> dist = MultiCategorical(torch.zeros(4, 5), nvec=(3, 2))
        >>> dist.sample().shape, dist.log_prob(dist.sample()).shape
        (torch.Size([4, 2]), torch.Size([4]))
        >>> round(float(dist.entropy()[0].exp()), 4)  # 3 x 2 equally likely joint actions
        6.0
        >>> MultiCategorical(torch.zeros(5), nvec=(3, 2), one_hot=True).mode
        tensor([1, 0, 0, 1, 0])
    """

    arg_constraints: ClassVar[dict] = {}
    has_rsample = False

    def __init__(
        self,
        logits: torch.Tensor,
        nvec: Sequence[int],
        *,
        one_hot: bool = False,
        dtype: torch.dtype = torch.int64,
        validate_args: bool | None = False,
    ):
        self.nvec = tuple(int(n) for n in nvec)
        if logits.shape[-1] != sum(self.nvec):
            raise ValueError(
                f"logits have {logits.shape[-1]} entries, nvec {self.nvec} needs {sum(self.nvec)}"
            )
        self.logits = logits
        self.one_hot = one_hot
        self.dtype = dtype
        self._parts = [
            torch.distributions.Categorical(logits=part, validate_args=False)
            for part in logits.split(self.nvec, dim=-1)
        ]
        width = sum(self.nvec) if one_hot else len(self.nvec)
        super().__init__(logits.shape[:-1], torch.Size([width]), validate_args=validate_args)

    def _encode(self, indices: Sequence[torch.Tensor]) -> torch.Tensor:
        if self.one_hot:
            codes = [nn.functional.one_hot(i, n) for i, n in zip(indices, self.nvec, strict=True)]
            return torch.cat(codes, dim=-1).to(self.dtype)
        return torch.stack(list(indices), dim=-1).to(self.dtype)

    def _decode(self, value: torch.Tensor) -> list[torch.Tensor]:
        if self.one_hot:
            return [part.long().argmax(-1) for part in value.split(self.nvec, dim=-1)]
        return list(value.long().unbind(-1))

    def sample(self, sample_shape: torch.Size | Sequence[int] = ()) -> torch.Tensor:
        with torch.no_grad():
            return self._encode([part.sample(torch.Size(sample_shape)) for part in self._parts])

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        indices = self._decode(value)
        return sum(part.log_prob(i) for part, i in zip(self._parts, indices, strict=True))

    def entropy(self) -> torch.Tensor:
        return sum(part.entropy() for part in self._parts)

    @property
    def mode(self) -> torch.Tensor:
        return self._encode([part.logits.argmax(-1) for part in self._parts])

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode


class OneHotCategoricalAs(OneHotCategorical):
    """TorchRL's ``OneHotCategorical`` whose samples and mode are cast to ``dtype`` (the dtype
    of the ``OneHot`` spec: int64 for ``GymEnv``, bool for a bare ``OneHot(n)``)."""

    def __init__(self, logits: torch.Tensor, dtype: torch.dtype = torch.int64, **kwargs: Any):
        super().__init__(logits=logits, **kwargs)
        self.dtype = dtype

    def sample(self, sample_shape: torch.Size | Sequence[int] | None = None) -> torch.Tensor:
        return super().sample(sample_shape).to(self.dtype)

    @property
    def mode(self) -> torch.Tensor:
        return super().mode.to(self.dtype)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return super().log_prob(value.long())


@dataclass(frozen=True)
class ActionLayout:
    """What a policy needs to know of an action spec (:func:`action_layout`).

    ``distribution`` is the discrete distribution the spec forces, or None for a continuous spec
    (the caller chooses ``"tanh_normal"`` or ``"normal"``); ``width`` is the network's output
    width (logits, or 2 x action_dim for a Gaussian); ``low``/``high`` the bounds of a
    continuous spec; ``nvec`` the choices per dimension and ``dtype`` the action dtype of the
    multi-discrete distributions.
    """

    distribution: str | None
    width: int
    low: Any = None
    high: Any = None
    nvec: tuple[int, ...] | None = None
    dtype: torch.dtype = torch.int64


def _nvec(spec: TensorSpec) -> tuple[int, ...]:
    nvec = spec.nvec
    values = nvec.reshape(-1).tolist() if isinstance(nvec, torch.Tensor) else list(nvec)
    return tuple(int(n) for n in values)


def _refuse(spec: TensorSpec, why: str) -> ValueError:
    return ValueError(
        f"{type(spec).__name__} action spec of shape {tuple(spec.shape)} is not supported: {why}. "
        f"Supported: {_SUPPORTED_SPECS}; wrap the env with a transform that exposes one of them "
        "(e.g. flatten the action) or give the agent your own intra-option policy "
        "(optionrl.modules.protocols.IntraOptionPart)"
    )


def action_layout(action_spec: TensorSpec) -> ActionLayout:
    """The distribution and network width an (unbatched) action spec needs.

    ``Categorical`` (one index) -> ``"categorical"``; ``OneHot`` -> ``"one_hot"`` (the env
    receives the one-hot code it declares); ``MultiCategorical``, ``Binary`` and a
    ``Categorical`` of shape (d,) -> ``"multi_categorical"``; ``MultiOneHot`` ->
    ``"multi_one_hot"``; a float ``Bounded``/``Unbounded`` -> continuous (``distribution`` None).
    Anything else (an integer ``Bounded``, a nested or multi-dimensional discrete spec, a
    ``Composite``) raises ``ValueError`` naming the spec and what is supported.

    Examples:
        >>> from torchrl.data import Bounded, Categorical, MultiOneHot, OneHot
        >>> from optionrl.modules.intra_option import action_layout
        >>> action_layout(Categorical(4)).distribution, action_layout(OneHot(4)).width
        ('categorical', 4)
        >>> layout = action_layout(MultiOneHot(nvec=[3, 2]))
        >>> layout.distribution, layout.width, layout.nvec
        ('multi_one_hot', 5, (3, 2))
        >>> action_layout(Bounded(-2.0, 2.0, shape=(3,))).width
        6
    """
    if isinstance(action_spec, MultiOneHot):
        if action_spec.shape.numel() != sum(_nvec(action_spec)) or action_spec.ndim != 1:
            raise _refuse(action_spec, "only a flat (1-D) MultiOneHot is")
        nvec = _nvec(action_spec)
        return ActionLayout("multi_one_hot", sum(nvec), nvec=nvec, dtype=action_spec.dtype)
    if isinstance(action_spec, OneHot):
        if action_spec.ndim != 1:
            raise _refuse(action_spec, "only a 1-D OneHot (one choice per step) is")
        return ActionLayout("one_hot", int(action_spec.space.n), dtype=action_spec.dtype)
    if isinstance(action_spec, MultiCategoricalSpec | Binary):
        if action_spec.ndim != 1:
            raise _refuse(action_spec, "only a 1-D multi-discrete spec is")
        if isinstance(action_spec, Binary):
            nvec = (2,) * int(action_spec.shape[0])
        else:
            nvec = _nvec(action_spec)
        return ActionLayout("multi_categorical", sum(nvec), nvec=nvec, dtype=action_spec.dtype)
    if isinstance(action_spec, Categorical):
        n = int(action_spec.space.n)
        if action_spec.ndim == 0:
            return ActionLayout("categorical", n)
        if action_spec.ndim == 1:
            nvec = (n,) * int(action_spec.shape[0])
            return ActionLayout("multi_categorical", sum(nvec), nvec=nvec, dtype=action_spec.dtype)
        raise _refuse(action_spec, "a discrete action needs at most one dimension")
    if isinstance(action_spec, Bounded | Unbounded):
        if not action_spec.dtype.is_floating_point:
            raise _refuse(
                action_spec,
                f"an integer ({action_spec.dtype}) box has no Gaussian policy; describe the "
                "choices as a Categorical or MultiCategorical spec",
            )
        width = 2 * int(action_spec.shape[-1])
        low = getattr(action_spec.space, "low", -1.0)
        high = getattr(action_spec.space, "high", 1.0)
        return ActionLayout(None, width, low, high)
    raise _refuse(action_spec, "no intra-option policy here represents it")


def discrete_distribution(
    distribution: str, nvec: Sequence[int] | None = None, dtype: torch.dtype = torch.int64
) -> tuple[type[torch.distributions.Distribution], dict[str, Any]]:
    """``(distribution_class, distribution_kwargs)`` over logits for a discrete distribution."""
    if distribution == "categorical":
        return torch.distributions.Categorical, {}
    if distribution == "one_hot":
        return OneHotCategoricalAs, {"dtype": dtype}
    if distribution in ("multi_categorical", "multi_one_hot"):
        if not nvec:
            raise ValueError(f"distribution={distribution!r} needs action_nvec")
        one_hot = distribution == "multi_one_hot"
        return MultiCategorical, {"nvec": tuple(nvec), "one_hot": one_hot, "dtype": dtype}
    raise ValueError(f"{distribution!r} is not a discrete distribution {DISCRETE_DISTRIBUTIONS}")


class _GaussianParams(nn.Module):
    """(loc, scale) = split(f(s, w)), scale = softplus-mapped (TorchRL ``NormalParamExtractor``)."""

    def __init__(self, net: nn.Module, scale_mapping: str, scale_lb: float):
        super().__init__()
        self.net = net
        self.extractor = NormalParamExtractor(scale_mapping=scale_mapping, scale_lb=scale_lb)

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extractor(self.net(*inputs))


class IntraOptionPolicy(SampledActingStep, ProbabilisticTensorDictSequential):
    """pi(a | s, w) as a TorchRL probabilistic actor; a RANDOM acting step of ``"tanh_normal"``
    draws through :class:`~optionrl.modules.squashed_gaussian.SquashedGaussianSampler` (the
    same action and log-density for the same draw, without building the distribution).

    Args:
        net: an :class:`OptionConditionedMLP` with ``out_dim = 2 * action_dim`` (Gaussian),
            ``n_actions`` (``"categorical"``, ``"one_hot"``) or ``sum(action_nvec)`` (multi).
        distribution: one of ``DISTRIBUTIONS`` (module docstring); :func:`action_layout` gives
            the one an action spec needs.
        in_keys: observation keys, concatenated in this order.
        option_key: key of w_t (default ``"option"``).
        action_low, action_high: bounds for ``"tanh_normal"``.
        action_nvec, action_dtype: choices per dimension and action dtype of
            ``"multi_categorical"`` / ``"multi_one_hot"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from optionrl import IntraOptionPolicy
        >>> from optionrl.modules import OptionConditionedMLP
        >>> net = OptionConditionedMLP(3, 2, 4, hidden=(8,))  # obs_dim 3, K = 2, 2 x action_dim
        >>> policy = IntraOptionPolicy(net, action_low=-2.0, action_high=2.0)
        >>> td = TensorDict(observation=torch.zeros(5, 3), option=torch.tensor([0, 1, 1, 0, 1]),
        ...                 batch_size=[5])
        >>> td = policy(td)
        >>> td["action"].shape, td["action_log_prob"].shape, bool(td["action"].abs().max() <= 2)
        (torch.Size([5, 2]), torch.Size([5]), True)
    """

    def __init__(
        self,
        net: OptionConditionedMLP,
        *,
        distribution: Distribution = "tanh_normal",
        in_keys: Sequence[str] = (keys.OBSERVATION,),
        option_key: str = keys.OPTION,
        action_key: str = keys.ACTION,
        log_prob_key: str = keys.ACTION_LOG_PROB,
        action_low: float | torch.Tensor = -1.0,
        action_high: float | torch.Tensor = 1.0,
        scale_mapping: str = "biased_softplus_1.0",
        scale_lb: float = 1e-4,
        action_nvec: Sequence[int] | None = None,
        action_dtype: torch.dtype = torch.int64,
    ):
        if distribution not in DISTRIBUTIONS:
            raise ValueError(f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}")
        if distribution in DISCRETE_DISTRIBUTIONS:
            dist_class, dist_kwargs = discrete_distribution(distribution, action_nvec, action_dtype)
            if action_nvec and distribution.startswith("multi") and net.out_dim != sum(action_nvec):
                raise ValueError(
                    f"a {distribution} policy over nvec {tuple(action_nvec)} needs out_dim = "
                    f"{sum(action_nvec)}, got out_dim={net.out_dim}"
                )
            params_module = TensorDictModule(
                net, in_keys=[*in_keys, option_key], out_keys=[keys.LOGITS]
            )
            dist_module = ProbabilisticTensorDictModule(
                in_keys=[keys.LOGITS],
                out_keys=[action_key],
                distribution_class=dist_class,
                distribution_kwargs=dist_kwargs or None,
                return_log_prob=True,
                log_prob_key=log_prob_key,
            )
        else:
            if net.out_dim % 2:
                raise ValueError(
                    f"a Gaussian policy needs out_dim = 2 * action_dim, got out_dim={net.out_dim}"
                )
            params_module = TensorDictModule(
                _GaussianParams(net, scale_mapping, scale_lb),
                in_keys=[*in_keys, option_key],
                out_keys=[keys.LOC, keys.SCALE],
            )
            if distribution == "tanh_normal":
                dist_class, dist_kwargs = TanhNormal, {"low": action_low, "high": action_high}
            else:
                dist_class, dist_kwargs = IndependentNormal, {}
            dist_module = ProbabilisticTensorDictModule(
                in_keys=[keys.LOC, keys.SCALE],
                out_keys=[action_key],
                distribution_class=dist_class,
                distribution_kwargs=dist_kwargs,
                return_log_prob=True,
                log_prob_key=log_prob_key,
            )
        super().__init__(params_module, dist_module)
        #: the acting step's draw without a distribution object (``"tanh_normal"`` only)
        self.sampler = (
            SquashedGaussianSampler(action_low, action_high)
            if distribution == "tanh_normal"
            else None
        )
        self.distribution = distribution
        self.option_key = option_key
        self.action_key = action_key
        self.n_options = net.n_options
