"""Checks on what an env returns, before the policy sees it.

:class:`FiniteObservations` is the first transform after the base env (``build_env``): every
floating-point observation it returns on reset and step must be finite. A NaN or infinite value
raises :class:`NonFiniteObservation`, naming the env, the observation key, the env of the batch
and the step, instead of the error a distribution raises several modules later (an option
executor's "probability out of [0, 1]", a Gaussian's invalid ``loc``). The trainer ends the run
with that message and leaves the last checkpoint as it was
(:class:`~optionrl.train.checkpointing.RunAborted`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs import EnvBase, Transform
from torchrl.envs.transforms.utils import _get_reset


class NonFiniteObservation(RuntimeError):
    """An env returned a NaN or infinite observation (the message names env, key and step)."""

    def __init__(self, env: str, key: NestedKey, step: int | None, row: int, total: int) -> None:
        self.env, self.key, self.step, self.row = env, key, step, row
        when = "on reset" if step is None else f"at step {step} of an episode"
        super().__init__(
            f"The env {env} returned a non-finite observation: {key!r} holds NaN or inf {when} "
            f"(env {row} of the batch; {total} batched steps since the env was built). "
            "optionrl stopped before the policy saw it; fix the env or the factory arguments "
            "that make it diverge."
        )


def float_observation_keys(env: EnvBase) -> list[NestedKey]:
    """The keys of ``env``'s floating-point observations (the ones that can be NaN)."""
    spec = env.full_observation_spec
    return [key for key, leaf in spec.items(True, True) if leaf.dtype.is_floating_point]


class FiniteObservations(Transform):
    """Raise :class:`NonFiniteObservation` when an observation of ``in_keys`` is not finite
    on reset or step. ``env_name`` names the env in the message (its factory's ``_target_``).

    One reduction per key and step: a finite sum means every value is finite (a NaN or an inf
    makes the sum NaN or inf); only a non-finite sum (or an overflowing one) is looked at value
    by value. Keeps each batched env's last reset, for the episode step in the message.
    """

    def __init__(self, in_keys: Sequence[NestedKey], env_name: str) -> None:
        super().__init__(in_keys=list(in_keys), out_keys=list(in_keys))
        self.env_name = env_name
        #: Batched steps since the env was built.
        self.total_steps = 0
        self._reset_at: torch.Tensor | None = None  # total_steps at each env's last reset

    @classmethod
    def after(cls, base: EnvBase, factory: str | None) -> FiniteObservations:
        """The check of ``base``'s floating-point observations, naming the env by its factory
        (``env.factory._target_``) and ``base``'s class."""
        name = type(base).__name__ if factory is None else f"{factory} ({type(base).__name__})"
        return cls(float_observation_keys(base), name)

    def _check(self, data: TensorDictBase, step: bool) -> None:
        for key in self.in_keys:
            value = data.get(key, None)
            if value is None or math.isfinite(value.sum().item()):
                continue
            batch = data.batch_dims
            rows = (~torch.isfinite(value)).reshape(*value.shape[:batch], -1).any(-1)
            if not rows.any():
                continue  # (finite values whose sum overflowed)
            row = int(rows.reshape(-1).nonzero()[0, 0]) if batch else 0
            episode = None
            if step and self._reset_at is not None:
                episode = self.total_steps - int(self._reset_at.reshape(-1)[row])
            raise NonFiniteObservation(self.env_name, key, episode, row, self.total_steps)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        self.total_steps += 1
        self._check(next_tensordict, step=True)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        reset_key = self.parent.reset_keys[0] if self.parent is not None else "_reset"
        rows = _get_reset(reset_key, tensordict)
        if self._reset_at is None or self._reset_at.shape != rows.shape:
            self._reset_at = torch.zeros(rows.shape, dtype=torch.int64)
        self._reset_at[rows] = self.total_steps
        self._check(tensordict_reset, step=False)
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict  # (outside env rollouts, e.g. on stored data: nothing to check)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(keys={self.in_keys}, env={self.env_name})"
