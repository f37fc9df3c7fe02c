"""Running observation normalisation and reward scaling, as TorchRL transforms with task hooks.

The two transforms are what PPO-on-MuJoCo code (openai/baselines ``VecNormalize``, cleanrl's
``ppo_continuous_action.py`` with Gym's ``NormalizeObservation`` / ``NormalizeReward``; Engstrom et
al. 2020, "Implementation Matters in Deep Policy Gradients", Sec. 3 "reward scaling") puts
around the env:

- :class:`ObservationNormalization`: ``obs <- clip((obs - mean) / sqrt(var + eps), +-clip)``
  with the running mean and variance of every observation seen so far (per feature);
- :class:`RewardScaling`: ``r_t <- clip(r_t / sqrt(var(R) + eps), +-clip)``, ``var(R)`` the
  running variance of the discounted return ``R_t = r_t + gamma R_{t-1}`` (``R`` restarts at 0
  at every episode start). The reward is divided, never shifted.

Their statistics (:class:`RunningMeanStd`: count, mean, var as float64 tensors) are the env's
*task state* (``task_state()`` / ``load_task_state()``, :mod:`optionrl.train.task_hooks`): stored
in every checkpoint as plain tensors, restored on resume, copied into the trainer's eval env
before each evaluation and restored by :func:`optionrl.apps.experiment.load_policy`.

**When statistics update.** Only in rollouts that explore: under TorchRL's
``ExplorationType.RANDOM`` (what collectors set) or outside any ``set_exploration_type`` block.
Deterministic rollouts (``DETERMINISTIC``/``MODE``/``MEAN``: the trainer's evaluation,
``optionrl-eval``, the snake's scenarios) normalise with frozen statistics, and :meth:`freeze`
(or :func:`freeze_normalization` on a whole env) freezes them for any rollout.
:func:`optionrl.train.trainer.evaluate` freezes them (:func:`frozen_normalization`) whatever its
``exploration``: an evaluation never moves the statistics it is judged with.

Compared with Gymnasium >= 0.26's ``NormalizeReward``, which multiplies the running return by
``1 - terminated`` of the *current* step (the terminal step's return is its reward alone) and
never restarts it on truncation, :class:`RewardScaling` follows Engstrom et al. and the Gym
0.2x wrapper cleanrl was written for: the return includes the terminal reward and restarts after
every ``done`` (terminated or truncated) and at every reset.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase, unravel_key
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, Transform
from torchrl.envs.transforms.utils import _get_reset
from torchrl.envs.utils import ExplorationType, exploration_type

from optionrl.env_stack import env_stack

#: Exploration types under which statistics update (None: outside any set_exploration_type).
UPDATING_EXPLORATION = (None, ExplorationType.RANDOM)
#: Initial pseudo-count of a fresh :class:`RunningMeanStd` (mean 0, var 1), as Gym's.
PRIOR_COUNT = 1e-4


class RunningMeanStd:
    """Count, mean and (population) variance of a stream of ``shape``-shaped samples.

    Batches are merged exactly (Chan et al.'s parallel update); the statistics start from a
    pseudo-count ``PRIOR_COUNT`` at mean 0, variance 1, as Gym's ``RunningMeanStd``. Kept in
    float64 so that a million-sample mean loses no precision.
    """

    def __init__(self, shape: Sequence[int] = ()) -> None:
        self.mean = torch.zeros(tuple(shape), dtype=torch.float64)
        self.var = torch.ones(tuple(shape), dtype=torch.float64)
        self.count = torch.tensor(PRIOR_COUNT, dtype=torch.float64)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.mean.shape)

    def update(self, samples: torch.Tensor) -> None:
        """Merge ``samples`` (shape ``(n, *shape)``, n >= 1) into the statistics."""
        n = samples.shape[0]
        if n == 0:
            return
        x = samples.detach().to("cpu", torch.float64)
        total = self.count + n
        if n == 1:  # one env's step: batch mean x, batch variance 0 (the same sums, fewer ops)
            delta = x[0] - self.mean
            m2 = self.var * self.count + delta.square() * self.count / total
            self.mean = self.mean + delta / total
        else:
            batch_mean = x.mean(0)
            delta = batch_mean - self.mean
            m2 = (
                self.var * self.count
                + x.var(0, unbiased=False) * n
                + delta.square() * self.count * n / total
            )
            self.mean = self.mean + delta * n / total
        self.var = m2 / total
        self.count = total

    def state(self) -> dict[str, torch.Tensor]:
        """Plain tensors (copies): ``{"count", "mean", "var"}``."""
        return {"count": self.count.clone(), "mean": self.mean.clone(), "var": self.var.clone()}

    def load(self, state: Mapping[str, Any], what: str) -> None:
        """Inverse of :meth:`state`; a shape that does not fit is a clear error naming ``what``."""
        missing = {"count", "mean", "var"} - set(state)
        if missing:
            raise ValueError(f"{what}: the saved statistics lack {sorted(missing)}")
        mean = torch.as_tensor(state["mean"], dtype=torch.float64).clone()
        var = torch.as_tensor(state["var"], dtype=torch.float64).clone()
        if tuple(mean.shape) != self.shape or tuple(var.shape) != self.shape:
            raise ValueError(
                f"{what}: the saved statistics have shape {tuple(mean.shape)} but this env's "
                f"entry has shape {self.shape}; restore them into the env they were collected on"
            )
        self.mean, self.var = mean, var
        self.count = torch.as_tensor(state["count"], dtype=torch.float64).clone().reshape(())


def _key_name(key: NestedKey) -> str:
    return ".".join(key) if isinstance(key, tuple) else str(key)


def _check_positive(name: str, value: float | None, *, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if value is None or not value > 0 or value != value or value == float("inf"):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


class _RunningStatsTransform(Transform):
    """Shared machinery: freezing, the exploration rule and the one-time unrestored warning."""

    def __init__(self, in_keys: Sequence[NestedKey]) -> None:
        super().__init__(in_keys=list(in_keys), out_keys=list(in_keys))
        self.frozen = False
        self._restored = False  # statistics loaded with load_task_state
        self._step_updates = 0  # rollout steps that updated the statistics
        self._warned = False

    def freeze(self) -> _RunningStatsTransform:
        """Stop updating the statistics (they are still used)."""
        self.frozen = True
        return self

    def unfreeze(self) -> _RunningStatsTransform:
        self.frozen = False
        return self

    @property
    def updating(self) -> bool:
        """Whether a rollout step now updates the statistics (module docstring)."""
        return not self.frozen and exploration_type() in UPDATING_EXPLORATION

    def _note_frozen_use(self) -> None:
        if self._restored or self._step_updates or self._warned:
            return
        if not self.updating:
            self._warned = True
            warnings.warn(
                f"{type(self).__name__}: evaluating with statistics that were never restored "
                "from a checkpoint (nor updated in training); the policy sees inputs scaled "
                "differently from training. Restore the env's task state (load_policy does).",
                stacklevel=3,
            )


class ObservationNormalization(_RunningStatsTransform):
    """``obs <- clip((obs - mean) / sqrt(var + epsilon), -clip, clip)`` per feature, with running
    statistics of every observation seen (reset observations of the envs that reset included).

    Args:
        in_keys: the observation entries to normalise in place (e.g. ``["observation"]``).
        clip: bound of the normalised value (None: no clipping). cleanrl: 10.
        epsilon: added to the variance. Gym's ``NormalizeObservation``: 1e-8.

    Task state: ``{key: {"count", "mean", "var"}}`` (float64 tensors).
    """

    def __init__(
        self, in_keys: Sequence[NestedKey], *, clip: float | None = 10.0, epsilon: float = 1e-8
    ) -> None:
        if not in_keys:
            raise ValueError("ObservationNormalization needs at least one observation key")
        _check_positive("observation clip", clip, allow_none=True)
        _check_positive("observation epsilon", epsilon)
        super().__init__([unravel_key(k) for k in in_keys])
        self.clip, self.epsilon = clip, epsilon
        self._stats: dict[str, RunningMeanStd] = {}

    # -- statistics -------------------------------------------------------------------------
    def _feature_shape(self, key: NestedKey) -> tuple[int, ...]:
        parent = self.parent
        if parent is None:
            raise RuntimeError("ObservationNormalization is not attached to an env")
        spec = parent.full_observation_spec[key]
        return tuple(spec.shape[len(parent.batch_size) :])

    def stats(self, key: NestedKey) -> RunningMeanStd:
        """The running statistics of ``key`` (created from the env's spec on first use)."""
        name = _key_name(unravel_key(key))
        if name not in self._stats:
            self._stats[name] = RunningMeanStd(self._feature_shape(unravel_key(key)))
        return self._stats[name]

    def task_state(self) -> dict[str, Any]:
        return {_key_name(k): self.stats(k).state() for k in self.in_keys}

    def load_task_state(self, state: Mapping[str, Any]) -> None:
        names = {_key_name(k) for k in self.in_keys}
        if set(state) != names:
            raise ValueError(
                f"ObservationNormalization: saved statistics are for {sorted(state)}, this env "
                f"normalises {sorted(names)}; restore them with the same env.observation_keys"
            )
        for key in self.in_keys:
            self.stats(key).load(state[_key_name(key)], f"observation statistics of {key!r}")
        self._restored = True

    # -- data -------------------------------------------------------------------------------
    def _normalize(self, key: NestedKey, value: torch.Tensor) -> torch.Tensor:
        stats = self.stats(key)
        mean = stats.mean.to(value.device)
        std = (stats.var + self.epsilon).sqrt().to(value.device)
        out = (value.to(torch.float64) - mean) / std
        if self.clip is not None:
            out = out.clamp(-self.clip, self.clip)
        return out.to(value.dtype if value.is_floating_point() else torch.float32)

    def _process(self, data: TensorDictBase, rows: torch.Tensor | None) -> TensorDictBase:
        """Update with ``data``'s observations (those of ``rows`` only, if given) and normalise."""
        updating = self.updating
        if not updating:
            self._note_frozen_use()
        for key in self.in_keys:
            value = data.get(key, None)
            if value is None:
                continue
            if updating:
                feature = self.stats(key).shape
                flat = value.reshape(-1, *feature)
                if rows is not None:
                    flat = flat[rows.expand(value.shape[: value.ndim - len(feature)]).reshape(-1)]
                self.stats(key).update(flat)
            data.set(key, self._normalize(key, value))
        return data

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        self._step_updates += self.updating
        return self._process(next_tensordict, None)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        reset_key = self.parent.reset_keys[0] if self.parent is not None else "_reset"
        return self._process(tensordict_reset, _get_reset(reset_key, tensordict))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Outside an env rollout (e.g. on stored data): normalise with the current statistics.
        for key in self.in_keys:
            value = next_tensordict.get(key, None)
            if value is not None:
                next_tensordict.set(key, self._normalize(key, value))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in self.in_keys:
            if key in observation_spec.keys(True, True):
                spec = observation_spec[key]
                dtype = spec.dtype if spec.dtype.is_floating_point else torch.float32
                observation_spec[key] = Unbounded(shape=spec.shape, dtype=dtype, device=spec.device)
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(keys={self.in_keys}, clip={self.clip}, eps={self.epsilon})"


class RewardScaling(_RunningStatsTransform):
    """``r_t <- clip(r_t / sqrt(var(R) + epsilon), -clip, clip)``, ``R_t = r_t + gamma R_{t-1}``.

    ``R`` (one per env) restarts at 0 after every ``done`` and on every reset; the variance is
    that of every ``R_t`` seen (updated before it scales ``r_t``, as Gym's wrapper). Place it
    after ``RewardSum`` so that logged episode returns stay in the env's units.

    Args:
        gamma: the discount of ``R`` (the algorithm's gamma).
        clip: bound of the scaled reward (None: no clipping). cleanrl: 10.
        epsilon: added to the variance. Gym's ``NormalizeReward``: 1e-8.
        in_key: the reward entry (default: the env's reward key).

    Task state: ``{"count", "mean", "var"}`` of ``R`` (float64 tensors); the per-env ``R`` is
    not saved (a resumed collector starts from a reset).
    """

    def __init__(
        self,
        gamma: float,
        *,
        clip: float | None = 10.0,
        epsilon: float = 1e-8,
        in_key: NestedKey | None = None,
    ) -> None:
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"reward scaling gamma must be in [0, 1], got {gamma!r}")
        _check_positive("reward clip", clip, allow_none=True)
        _check_positive("reward epsilon", epsilon)
        super().__init__([] if in_key is None else [unravel_key(in_key)])
        self.gamma, self.clip, self.epsilon = float(gamma), clip, epsilon
        self.returns: torch.Tensor | None = None  # running discounted return, per env
        self._stats: RunningMeanStd | None = None

    @property
    def reward_key(self) -> NestedKey:
        if self.in_keys:
            return self.in_keys[0]
        if self.parent is None:
            return "reward"
        return self.parent.reward_key

    @property
    def stats(self) -> RunningMeanStd:
        if self._stats is None:
            shape: tuple[int, ...] = ()
            if self.parent is not None:
                spec = self.parent.full_reward_spec[self.reward_key]
                shape = tuple(spec.shape[len(self.parent.batch_size) :])
            self._stats = RunningMeanStd(shape)
        return self._stats

    @property
    def scale(self) -> torch.Tensor:
        """The current divisor ``sqrt(var(R) + epsilon)``."""
        return (self.stats.var + self.epsilon).sqrt()

    def task_state(self) -> dict[str, Any]:
        return self.stats.state()

    def load_task_state(self, state: Mapping[str, Any]) -> None:
        self.stats.load(state, "reward scaling statistics")
        self._restored = True

    def _done(self, next_tensordict: TensorDictBase) -> torch.Tensor | None:
        done_key = self.parent.done_keys[0] if self.parent is not None else "done"
        return next_tensordict.get(done_key, None)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get(self.reward_key, None)
        if reward is None:
            return next_tensordict
        r = reward.detach().to(torch.float64)
        if self.returns is None or self.returns.shape != r.shape:
            self.returns = torch.zeros_like(r)
        self.returns = self.gamma * self.returns + r
        if self.updating:
            self.stats.update(self.returns.reshape(-1, *self.stats.shape))
        scaled = r / self.scale.to(r.device)
        if self.clip is not None:
            scaled = scaled.clamp(-self.clip, self.clip)
        next_tensordict.set(self.reward_key, scaled.to(reward.dtype))
        done = self._done(next_tensordict)
        if done is not None:  # R restarts after the end of an episode
            self.returns = torch.where(done.reshape(r.shape), 0.0, self.returns)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        if self.returns is not None:
            reset_key = self.parent.reset_keys[0] if self.parent is not None else "_reset"
            rows = _get_reset(reset_key, tensordict)
            mask = rows.reshape(*rows.shape, *([1] * (self.returns.ndim - rows.ndim)))
            self.returns = torch.where(mask.expand_as(self.returns), 0.0, self.returns)
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict  # scaling needs the running return: only inside env rollouts

    def __repr__(self) -> str:
        return f"{type(self).__name__}(gamma={self.gamma}, clip={self.clip}, eps={self.epsilon})"


def normalization_transforms(env: EnvBase) -> Iterator[_RunningStatsTransform]:
    """Every :class:`ObservationNormalization` / :class:`RewardScaling` in ``env``'s stack."""
    for _, obj in env_stack(env):
        if isinstance(obj, _RunningStatsTransform):
            yield obj


def freeze_normalization(env: EnvBase, frozen: bool = True) -> int:
    """Freeze (or unfreeze) the statistics of every normaliser in ``env``; return how many."""
    found = list(normalization_transforms(env))
    for transform in found:
        transform.frozen = frozen
    return len(found)


@contextmanager
def frozen_normalization(env: EnvBase) -> Iterator[None]:
    """Freeze every normaliser in ``env`` for the block, then put back each one's own flag (a
    normaliser frozen before the block stays frozen after it)."""
    found = list(normalization_transforms(env))
    before = [transform.frozen for transform in found]
    for transform in found:
        transform.frozen = True
    try:
        yield
    finally:
        for transform, frozen in zip(found, before, strict=True):
            transform.frozen = frozen
