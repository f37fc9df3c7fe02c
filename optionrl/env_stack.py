"""Walking a TorchRL env stack: the env, its base envs, its transforms and serial sub-envs.

Used by the task hooks (:mod:`optionrl.train.task_hooks`), the normalisation transforms
(:mod:`optionrl.normalization`) and the video hook; it imports nothing of optionrl, so either
side may use it without an import loop.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from torchrl.envs import Compose, ParallelEnv, SerialEnv, Transform, TransformedEnv


def flat_transforms(transform: Transform) -> Iterator[Transform]:
    """The leaf transforms of a (possibly nested) ``Compose``, in order."""
    if isinstance(transform, Compose):
        for t in transform.transforms:
            yield from flat_transforms(t)
    else:
        yield transform


def env_stack(env: Any) -> Iterator[tuple[str, Any]]:
    """Yield ``(path, object)`` for the env, its base envs, transforms and serial sub-envs."""
    yield "env", env
    if isinstance(env, TransformedEnv):
        for i, transform in enumerate(flat_transforms(env.transform)):
            yield f"transform{i}", transform
        for path, obj in env_stack(env.base_env):
            yield f"base.{path}", obj
    elif isinstance(env, SerialEnv) and not isinstance(env, ParallelEnv):
        for i, sub in enumerate(env.__dict__.get("_envs") or []):
            for path, obj in env_stack(sub):
                yield f"sub{i}.{path}", obj


def hook(obj: Any, name: str) -> Any | None:
    """The bound method ``name`` if ``obj``'s class defines it, else None.

    Looked up on the class: ``TransformedEnv`` and batched envs forward unknown attributes to
    their base envs, so ``hasattr`` would find each hook several times.
    """
    return getattr(obj, name) if callable(getattr(type(obj), name, None)) else None
