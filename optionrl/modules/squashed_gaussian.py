"""One acting step of a tanh-squashed Gaussian policy, without building a distribution object.

TorchRL's ``TanhNormal`` (the law of :class:`~optionrl.modules.intra_option.IntraOptionPolicy`
with ``distribution="tanh_normal"`` and of flat PPO's Gaussian actor) costs more to construct
than the policy's MLP costs to evaluate: at one env per step, building it and its transforms
took ~40% of an acting step (``python -m benchmarks.losses``). :func:`squashed_gaussian_sample`
computes what ``TanhNormal(loc, scale, low, high).rsample_and_log_prob()`` computes, with the
same operations in the same order, so the action and its log-density are bit for bit the same
for the same random draw (``tests/test_squashed_gaussian.py`` checks ``torch.equal``):

    u = loc + eps * scale,  eps ~ N(0, I)                       (the pre-image)
    t = clamp(tanh(u), -(1 - r), 1 - r),  r = finfo.resolution  (TorchRL's safe tanh)
    a = m + h * t,  m = (high + low) / 2,  h = (high - low) / 2 (only if the bounds are not
                                                                  [-1, 1], as TorchRL)
    log p(a) = sum_i log N(u_i; loc_i, scale_i)
               - sum_i [2 (log 2 - u_i - softplus(-2 u_i)) + log |h_i|]

The distribution objects stay where a loss needs them (``get_dist``: log-densities of stored
actions, gradients); only the acting step, which stores the action and its log-density, uses
this path.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModule, interaction_type
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import ProbabilisticActor, TanhNormal

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
_LOG_2 = math.log(2.0)


class SquashedGaussianSampler(nn.Module):
    """Samples a = m + h * safe_tanh(u), u ~ N(loc, scale), and log p(a) (module docstring).

    ``low``/``high`` are the action bounds (tensors or floats, broadcast to the action's last
    dim); as in TorchRL, the affine map is applied only when they are not -1 and 1.
    """

    def __init__(self, low: float | torch.Tensor = -1.0, high: float | torch.Tensor = 1.0):
        super().__init__()
        low_t, high_t = torch.as_tensor(low), torch.as_tensor(high)
        if not bool((high_t > low_t).all()):
            raise ValueError(f"the action bounds need high > low, got low={low}, high={high}")
        self.affine = bool((high_t != 1.0).any() or (low_t != -1.0).any())
        self.register_buffer("mid", (high_t + low_t) / 2, persistent=False)
        self.register_buffer("half_range", (high_t - low_t) / 2, persistent=False)

    def forward(self, loc: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, log-density) of one draw; event = the last dim."""
        eps = torch.empty(loc.shape, dtype=loc.dtype, device=loc.device).normal_()
        preimage = loc + eps * scale
        lim = 1.0 - torch.finfo(loc.dtype).resolution
        squashed = preimage.tanh().clamp(-lim, lim)
        log_det = 2.0 * (_LOG_2 - preimage - nn.functional.softplus(-2.0 * preimage))
        if self.affine:
            action = self.mid + self.half_range * squashed
            log_det = log_det + self.half_range.abs().log().expand(preimage.shape)
        else:
            action = squashed
        gaussian = -((preimage - loc) ** 2) / (2 * scale**2) - scale.log() - _LOG_SQRT_2PI
        return action, gaussian.sum(-1) - log_det.sum(-1)


def acting_step_applies(
    tensordict: object, tensordict_out: object, kwargs: dict[str, object]
) -> bool:
    """True for a plain ``policy(tensordict)`` call under RANDOM exploration (a collector's
    acting step): the only call the sampler path replaces. Every other call (deterministic or
    mean exploration, ``tensordict_out``, keyword inputs, no exploration type set) goes through
    the TorchRL distribution as before."""
    return (
        isinstance(tensordict, TensorDictBase)
        and tensordict_out is None
        and not kwargs
        and interaction_type() is InteractionType.RANDOM
    )


def sample_into(
    tensordict: TensorDictBase,
    params: TensorDictModule,
    sampler: SquashedGaussianSampler,
    action_key: NestedKey,
    log_prob_key: NestedKey,
) -> TensorDictBase:
    """Write ``params``' (loc, scale), the sampled action and its log-density into
    ``tensordict``: the entries TorchRL's probabilistic module writes in a RANDOM step."""
    loc, scale = params.module(*(tensordict.get(key) for key in params.in_keys))
    action, log_prob = sampler(loc, scale)
    loc_key, scale_key = params.out_keys
    tensordict.set(loc_key, loc)
    tensordict.set(scale_key, scale)
    tensordict.set(action_key, action)
    tensordict.set(log_prob_key, log_prob)
    return tensordict


class SampledActingStep:
    """Mixin, before a TorchRL probabilistic sequence whose first module writes (loc, scale): a
    RANDOM acting step (:func:`acting_step_applies`) draws through ``self.sampler`` (a
    :class:`SquashedGaussianSampler`, or None for the distribution's own path) into
    ``self.action_key`` and the sequence's ``log_prob_key``, without building the distribution;
    every other call is the sequence's own ``forward``."""

    sampler: SquashedGaussianSampler | None
    action_key: NestedKey

    def forward(
        self,
        tensordict: TensorDictBase | None = None,
        tensordict_out: TensorDictBase | None = None,
        **kwargs: object,
    ) -> TensorDictBase:
        if self.sampler is not None and acting_step_applies(tensordict, tensordict_out, kwargs):
            return sample_into(
                tensordict, self.module[0], self.sampler, self.action_key, self.log_prob_key
            )
        return super().forward(tensordict, tensordict_out, **kwargs)


class TanhNormalActor(SampledActingStep, ProbabilisticActor):
    """TorchRL's ``ProbabilisticActor`` over a ``TanhNormal`` (flat PPO's Gaussian actor) whose
    acting step draws through :class:`SquashedGaussianSampler`: the same parameters, state
    dict, distribution (``get_dist``) and, for the same random draw, the same action and
    log-density bit for bit.

    Args:
        params: a ``TensorDictModule`` writing (loc, scale) (two out keys, in that order).
        action_spec: the action spec, whose bounds are the ``TanhNormal``'s.
        action_key: where the action is written (its log-density under ``log_prob_key``).
    """

    def __init__(
        self, params: TensorDictModule, action_spec: TensorSpec, action_key: NestedKey = "action"
    ):
        space = action_spec.space
        super().__init__(
            params,
            in_keys=list(params.out_keys),
            out_keys=[action_key],
            spec=action_spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": space.low, "high": space.high},
            return_log_prob=True,
        )
        self.sampler = SquashedGaussianSampler(space.low, space.high)
        self.action_key = action_key
