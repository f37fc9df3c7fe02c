"""Env transforms that carry the option state: ``is_init`` and the ``prev_option`` primer."""

from __future__ import annotations

import torch
from torchrl.data import Categorical
from torchrl.envs.transforms import Compose, InitTracker, TensorDictPrimer

from optionrl import keys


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
