"""Generic env-side task hooks: task state for checkpoints and task metrics for the logger.

Any object in the env stack — the env itself, a ``TransformedEnv``'s base env, each of its
transforms, or each sub-env of a ``SerialEnv`` — may implement

- ``task_state() -> dict`` and ``load_task_state(dict)``: task state such as a curriculum level
  or the Four Rooms goal cell; the trainer stores it in checkpoints and restores it on resume;
- ``load_warm_start_state(dict)`` (optional): what a new run started from another run's
  checkpoint (``init.checkpoint``) takes of that run's ``task_state()``, e.g. the curriculum
  level but not the task counts or the task's RNG; without it the whole state is loaded (right
  for running statistics such as the observation normalisation);
- ``metrics() -> dict[str, float]``: scalars the trainer logs every iteration.

(The hook names differ from ``state_dict`` on purpose: TorchRL envs and transforms are
``nn.Module`` s whose ``state_dict`` means module buffers.) In addition, every batch entry whose
key starts with ``task_`` (e.g. ``("next", "task_level")``) is logged as its batch mean.
``ParallelEnv`` workers live in other processes and are not reached; use a natively batched env or
``SerialEnv`` for task state that must survive a resume.
"""

from __future__ import annotations

from typing import Any

from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from optionrl.env_stack import env_stack, hook


def collect_task_state(env: EnvBase) -> dict[str, Any]:
    """``{path: obj.task_state()}`` for every object in the stack that has the hook."""
    return {path: h() for path, obj in env_stack(env) if (h := hook(obj, "task_state"))}


def task_state_owners(env: EnvBase) -> set[str]:
    """The paths of the objects in the stack whose task state :func:`restore_task_state` loads."""
    return {path for path, obj in env_stack(env) if hook(obj, "load_task_state")}


def restore_task_state(env: EnvBase, state: dict[str, Any], warm_start: bool = False) -> None:
    """Inverse of :func:`collect_task_state`; a mismatch of hook owners is a clear error. With
    ``warm_start`` (``state`` is another run's), each owner's ``load_warm_start_state`` takes
    what it wants of it where the owner has that hook."""
    owners = {
        path: (warm_start and hook(obj, "load_warm_start_state")) or h
        for path, obj in env_stack(env)
        if (h := hook(obj, "load_task_state"))
    }
    if set(owners) != set(state):
        raise ValueError(
            f"env task state in the checkpoint belongs to {sorted(state)} but the configured env "
            f"has task hooks at {sorted(owners)}; resume with the same env config"
        )
    for path, sub_state in state.items():
        owners[path](sub_state)


def hook_metrics(env: EnvBase) -> dict[str, list[float]]:
    """Each ``metrics()`` hook's values in the env stack, as lists (one entry per hook owner)."""
    values: dict[str, list[float]] = {}
    for _, obj in env_stack(env):
        metrics = hook(obj, "metrics")
        if metrics is not None:
            for name, value in metrics().items():
                values.setdefault(name, []).append(float(value))
    return values


def task_metrics(env: EnvBase, batch: TensorDictBase | None = None) -> dict[str, float]:
    """Scalars from ``metrics()`` hooks (mean over sub-envs) and ``task_*`` batch entries."""
    return merge_task_metrics(hook_metrics(env), batch)


def merge_task_metrics(
    hook_values: dict[str, list[float]], batch: TensorDictBase | None = None
) -> dict[str, float]:
    """The logged task metrics: each hook metric's mean over its owners (``hook_values``, from
    one env's :func:`hook_metrics` or several workers' pooled), and the batch mean of each
    ``("next", ..., "task_*")`` entry of ``batch``; a name in both is averaged over both."""
    values = {name: list(v) for name, v in hook_values.items()}
    if batch is not None:
        for key in batch.keys(include_nested=True, leaves_only=True):
            if isinstance(key, tuple) and key[0] == "next" and key[-1].startswith("task_"):
                values.setdefault(key[-1], []).append(batch.get(key).float().mean().item())
    return {name: sum(v) / len(v) for name, v in values.items()}
