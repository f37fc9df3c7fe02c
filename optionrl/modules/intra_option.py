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
* ``"categorical"``: a ~ Categorical(softmax(logits)) over ``n_actions``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from tensordict.nn import (
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
)
from torch import nn
from torchrl.modules import IndependentNormal, NormalParamExtractor, TanhNormal

from optionrl import keys
from optionrl.modules.networks import OptionConditionedMLP

Distribution = Literal["tanh_normal", "normal", "categorical"]
DISTRIBUTIONS: tuple[str, ...] = ("tanh_normal", "normal", "categorical")


class _GaussianParams(nn.Module):
    """(loc, scale) = split(f(s, w)), scale = softplus-mapped (TorchRL ``NormalParamExtractor``)."""

    def __init__(self, net: nn.Module, scale_mapping: str, scale_lb: float):
        super().__init__()
        self.net = net
        self.extractor = NormalParamExtractor(scale_mapping=scale_mapping, scale_lb=scale_lb)

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extractor(self.net(*inputs))


class IntraOptionPolicy(ProbabilisticTensorDictSequential):
    """pi(a | s, w) as a TorchRL probabilistic actor.

    Args:
        net: an :class:`OptionConditionedMLP` with ``out_dim = 2 * action_dim`` (Gaussian) or
            ``n_actions`` (categorical).
        distribution: ``"tanh_normal"``, ``"normal"`` or ``"categorical"``.
        in_keys: observation keys, concatenated in this order.
        option_key: key of w_t (default ``"option"``).
        action_low, action_high: bounds for ``"tanh_normal"``.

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
    ):
        if distribution not in DISTRIBUTIONS:
            raise ValueError(f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}")
        if distribution == "categorical":
            params_module = TensorDictModule(
                net, in_keys=[*in_keys, option_key], out_keys=[keys.LOGITS]
            )
            dist_module = ProbabilisticTensorDictModule(
                in_keys=[keys.LOGITS],
                out_keys=[action_key],
                distribution_class=torch.distributions.Categorical,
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
        self.distribution = distribution
        self.option_key = option_key
        self.action_key = action_key
        self.n_options = net.n_options
