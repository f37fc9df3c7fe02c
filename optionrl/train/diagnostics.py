"""Per-batch statistics logged by the trainer: episodes and option behaviour.

All functions take a collected batch of shape [*B, T] (time last), as a TorchRL ``Collector``
returns for a batched env.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from optionrl import keys


def episode_stats(batch: TensorDictBase) -> dict[str, float]:
    """Mean return and length of the episodes that ended in ``batch``.

    Reads ``("next", "episode_reward")`` (TorchRL ``RewardSum``) and ``("next", "step_count")``
    (``StepCounter``) at the steps where ``("next", "done")`` is set. Empty when none ended.
    """
    done = batch.get(("next", "done")).squeeze(-1)
    if not done.any():
        return {}
    stats = {"episodes": float(done.sum())}
    returns = batch.get(("next", "episode_reward"), None)
    if returns is not None:
        stats["episode_return"] = returns.squeeze(-1)[done].float().mean().item()
    lengths = batch.get(("next", "step_count"), None)
    if lengths is not None:
        stats["episode_length"] = lengths.squeeze(-1)[done].float().mean().item()
    return stats


def option_starts(batch: TensorDictBase) -> torch.Tensor:
    """Steps where a new option execution begins: episode start (``is_init``) or termination."""
    is_init = batch.get(keys.IS_INIT).reshape(batch.shape)
    return is_init | batch.get(keys.TERMINATION).reshape(batch.shape)


def option_stats(batch: TensorDictBase, n_options: int) -> dict[str, float]:
    """Option usage frequencies, mean option duration and termination rate of one batch.

    - ``option_usage/k`` = fraction of steps with w_t = k;
    - ``termination_rate`` = mean of b_t over steps that are not episode starts;
    - ``option_duration`` = steps / segments, where a segment is a maximal run of steps under one
      option execution *seen in this batch* (a segment cut by the batch boundary counts as one):
      segments = option starts + number of trajectories whose first step is not a start.
    """
    option = batch.get(keys.OPTION).reshape(batch.shape)
    is_init = batch.get(keys.IS_INIT).reshape(batch.shape)
    starts = option_starts(batch)
    usage = torch.bincount(option.flatten(), minlength=n_options).float() / option.numel()
    stats = {f"option_usage/{k}": usage[k].item() for k in range(n_options)}
    not_init = ~is_init
    terminations = batch.get(keys.TERMINATION).reshape(batch.shape)
    if not_init.any():
        stats["termination_rate"] = terminations[not_init].float().mean().item()
    segments = starts.sum() + (~starts[..., 0]).sum()
    stats["option_duration"] = option.numel() / max(int(segments), 1)
    return stats
