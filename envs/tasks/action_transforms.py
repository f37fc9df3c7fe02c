"""TorchRL transform that shapes the snake's action for a learner.

:class:`ConstantAction` removes one action entry from the spec and always sends a constant, e.g.
the flat PPO baseline with ``K_f = 1.0`` (paper Sec. VI-A, stage 1 without options). The bound
of the CPG action a is declared (and enforced) by the env faces themselves
(:data:`~optionrl_envs.snake.actuation.ACTION_BOUND`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import Transform


class ConstantAction(Transform):
    """Send ``value`` as the action entry ``key`` on every step; the key leaves the action spec."""

    def __init__(self, key: str, value: float) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.key, self.value = key, float(value)
        self._spec = None

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._spec is None:  # specs are built lazily: the env may step before anyone asked
            self.container.full_action_spec  # noqa: B018 (runs transform_action_spec)
        spec = self._spec
        tensordict.set(
            self.key,
            torch.full(spec.shape, self.value, dtype=spec.dtype, device=tensordict.device),
        )
        return tensordict

    def transform_action_spec(self, action_spec: Composite) -> Composite:
        if self.key not in action_spec.keys():
            raise ValueError(
                f"ConstantAction: {self.key!r} is not an action of the env "
                f"(actions {list(action_spec.keys())})"
            )
        spec = action_spec[self.key]
        low, high = getattr(spec.space, "low", None), getattr(spec.space, "high", None)
        if low is not None and not bool((low <= self.value).all() & (self.value <= high).all()):
            raise ValueError(
                f"ConstantAction: {self.key}={self.value} is outside the env's range "
                f"[{low.min().item()}, {high.max().item()}]"
            )
        self._spec = spec.clone()
        del action_spec[self.key]
        return action_spec
