"""Env transforms: what any TorchRL env needs before optionrl's networks read it
(:func:`prepare_env`: float64 -> float32, a dict of observations -> one flat ``observation``)
and those that carry the option state (:func:`make_option_transforms`: ``is_init`` and the
``prev_option`` primer)."""

from __future__ import annotations

import torch
from torchrl.data import Categorical
from torchrl.envs import EnvBase
from torchrl.envs.transforms import (
    CatTensors,
    Compose,
    DoubleToFloat,
    InitTracker,
    TensorDictPrimer,
    Transform,
    TransformedEnv,
)

from optionrl import keys


def has_float64(env: EnvBase) -> bool:
    """Whether any leaf of ``env``'s specs (observations, reward, done, actions, state) is
    float64 (MuJoCo Gymnasium envs, dm_control suites)."""
    specs = (env.output_spec, env.input_spec)
    return any(leaf.dtype == torch.float64 for spec in specs for leaf in spec.values(True, True))


def float64_transforms(env: EnvBase) -> list[Transform]:
    """``[DoubleToFloat()]`` if ``env``'s specs hold float64 entries, else ``[]``.

    The networks are float32: ``DoubleToFloat`` casts every float64 observation, reward and
    state to float32 and each float32 action back to the float64 the env declares. The one
    place this is decided, for :func:`prepare_env` and the CLI's ``build_env``.
    """
    return [DoubleToFloat()] if has_float64(env) else []


def _flatten_observations(env: EnvBase, observation_key: str) -> list[Transform]:
    """``[CatTensors(<every observation entry>, out_key=observation_key)]`` when the env has no
    ``observation_key`` and its entries are flat float vectors (dm_control's dict), else ``[]``
    or a ValueError naming the entries."""
    spec = env.observation_spec
    if observation_key in spec.keys(True):
        return []
    nb = len(env.batch_size)
    entries = {k: spec[k] for k in spec.keys(True, True)}
    flat = {
        k: s for k, s in entries.items() if s.dtype.is_floating_point and len(s.shape) - nb <= 1
    }
    if not entries or len(flat) != len(entries):
        shapes = {
            str(k): (tuple(s.shape[nb:]), str(s.dtype).removeprefix("torch."))
            for k, s in entries.items()
        }
        raise ValueError(
            f"the env has no {observation_key!r} entry and its observations {shapes} are not "
            "all flat float vectors, so they cannot be concatenated into one; name the entries "
            "the networks read (build_option_agent(..., observation_keys=[...]), "
            "env.observation_keys on the CLI) or add a transform that makes them flat "
            "(e.g. a feature extractor for images)"
        )
    return [CatTensors(in_keys=sorted(flat, key=str), out_key=observation_key)]


def prepare_env(env: EnvBase, *, observation_key: str = keys.OBSERVATION) -> EnvBase:
    """``env`` made readable by optionrl's float32 MLPs, through TorchRL transforms.

    - float64 specs (MuJoCo, dm_control) are cast to float32 (``DoubleToFloat``, via
      :func:`float64_transforms`; the CLI's ``build_env`` adds the same transform);
    - if there is no ``observation_key`` entry and every observation entry is a flat float
      vector (or scalar), they are concatenated into one, sorted by key (``CatTensors``, as
      dm_control's ``{"position", "velocity", ...}`` dict; the CLI's ``env=dmc`` does this in
      its ``transforms``); otherwise a ``ValueError`` names the entries and what to do.

    Returns ``env`` itself when nothing is needed (e.g. ``GymEnv("CartPole-v1")``), else a
    ``TransformedEnv``; append :func:`make_option_transforms` after it with
    ``.append_transform`` (which works on both, and does not nest a ``TransformedEnv`` in
    another, which TorchRL warns about).

    Examples:
        >>> from torchrl.envs import DMControlEnv, GymEnv
        >>> from optionrl import make_option_transforms, prepare_env
        >>> cartpole = GymEnv("CartPole-v1")
        >>> prepare_env(cartpole) is cartpole
        True
        >>> env = prepare_env(DMControlEnv("cartpole", "swingup"))  # position (3), velocity (2)
        >>> env.observation_spec["observation"].shape, env.observation_spec["observation"].dtype
        (torch.Size([5]), torch.float32)
        >>> env = env.append_transform(make_option_transforms(3))
        >>> env.reset()["observation"].dtype, env.action_spec.dtype
        (torch.float32, torch.float32)
    """
    transforms = float64_transforms(env)
    transforms += _flatten_observations(env, observation_key)
    if not transforms:
        return env
    return TransformedEnv(env, Compose(*transforms))


def make_option_transforms(
    n_options: int,
    *,
    prev_option_key: str = keys.PREV_OPTION,
    is_init_key: str = keys.IS_INIT,
) -> Compose:
    """``Compose(InitTracker(), TensorDictPrimer(prev_option=...))`` to append to any env.

    At reset the primer writes ``prev_option = 0`` (int64, one per env); the executor ignores it
    because ``is_init`` is True there, then writes ``("next", prev_option) = w_t`` each step.
    Works for unbatched, batched (``batch_size=[N]``) and ``SerialEnv``/``ParallelEnv`` envs.
    Add it with ``TransformedEnv(env, make_option_transforms(K))`` or ``env.append_transform``;
    torchrl 0.15 fails to resolve specs when this Compose is nested inside another Compose given
    to ``TransformedEnv``.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from optionrl import make_option_transforms
        >>> transforms = make_option_transforms(3)
        >>> [type(t).__name__ for t in transforms]
        ['InitTracker', 'TensorDictPrimer']
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), transforms)
        >>> td = env.reset()
        >>> td["prev_option"], td["is_init"]
        (tensor(0), tensor([True]))
        >>> env.observation_spec["prev_option"].space.n
        3
    """
    if n_options < 1:
        raise ValueError(f"n_options must be >= 1, got {n_options}")
    spec = Categorical(n=n_options, shape=(), dtype=torch.int64)
    return Compose(
        InitTracker(init_key=is_init_key),
        TensorDictPrimer({prev_option_key: spec}, default_value=0, expand_specs=True),
    )
