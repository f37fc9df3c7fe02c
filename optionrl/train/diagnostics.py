"""Per-batch statistics logged by the trainer: episodes, and option health.

All functions take a collected batch of shape [*B, T] (time last), as a TorchRL ``Collector``
returns for a batched env.

**Option health** is defined here once, for training batches and evaluation rollouts alike
(:func:`option_stats`; docs/training.md, "Option health"): the usage u_k of each option, the
effective number of options exp(H(u)), the mean duration of an option execution, the switch
rate, and two named failure states: **collapsed**, one option on more than
:data:`COLLAPSED_SHARE` of the steps (a flat policy with an option input), and **dithering**,
option executions shorter than :data:`DITHERING_DURATION` steps on average (a new decision
almost every step). Both can hold at once.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDictBase

from optionrl import keys

log = logging.getLogger(__name__)

#: Collapsed: one option takes more than this share of the steps.
COLLAPSED_SHARE = 0.95
#: Dithering: option executions last fewer than this many steps on average.
DITHERING_DURATION = 3.0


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

    - ``option_usage/k`` = fraction of steps with w_t = k, and ``option_usage_entropy`` =
      -sum_k u_k log u_k in nats (log K when the options share the steps evenly, 0 when one
      option takes them all);
    - ``termination_rate`` = mean of b_t over steps that are not episode starts;
    - ``option_duration`` = steps / segments, where a segment is a maximal run of steps under one
      option execution *seen in this batch* (a segment cut by the batch boundary counts as one):
      segments = option starts + number of trajectories whose first step is not a start;
    - ``option_switch_rate`` = mean of 1[w_t != w_{t-1}] over the steps that are not episode
      starts and follow a step of the same trajectory in the batch;
    - ``option_run_length`` = steps / runs, where a run is a maximal stretch of steps of one
      episode under the same option (cut by the batch boundary like a segment): runs = episode
      starts + switches + trajectories whose first step is not an episode start.

    A termination that picks the same option again (b_t = 1, w_t = w_{t-1}) starts a new segment
    but not a new run, so ``option_duration`` measures how long an option *execution* lasts (the
    termination function) and ``option_run_length`` how long the *same option* stays in force,
    whatever terminated meanwhile: an agent whose beta is near 1 but whose policy over options
    keeps choosing one option has a duration near 1 and a long run length.

    The health summary of those numbers:

    - ``effective_options`` = exp(option_usage_entropy), in [1, K]: K when the options share
      the steps evenly, 1 when one option takes them all;
    - ``option_top_share`` = max_k u_k;
    - ``option_collapsed`` = 1 if max_k u_k > :data:`COLLAPSED_SHARE`, else 0;
    - ``option_dithering`` = 1 if ``option_duration`` < :data:`DITHERING_DURATION`, else 0.

    Examples:
        >>> from tensordict import TensorDict
        >>> batch = TensorDict(
        ...     {
        ...         "option": torch.tensor([[0, 0, 0, 1, 1, 1]]),
        ...         "is_init": torch.tensor([[True, False, False, False, False, False]]),
        ...         "termination": torch.tensor([[False, False, False, True, False, False]]),
        ...     },
        ...     batch_size=[1, 6],
        ... )
        >>> stats = option_stats(batch, n_options=2)
        >>> round(stats["effective_options"], 6), stats["option_duration"]
        (2.0, 3.0)
        >>> stats["option_collapsed"], stats["option_dithering"]
        (0.0, 0.0)
    """
    option = batch.get(keys.OPTION).reshape(batch.shape)
    is_init = batch.get(keys.IS_INIT).reshape(batch.shape)
    starts = option_starts(batch)
    usage = torch.bincount(option.flatten(), minlength=n_options).float() / option.numel()
    stats = {f"option_usage/{k}": usage[k].item() for k in range(n_options)}
    used = usage[usage > 0]
    stats["option_usage_entropy"] = float(-(used * used.log()).sum()) + 0.0  # (no -0.0)
    not_init = ~is_init
    terminations = batch.get(keys.TERMINATION).reshape(batch.shape)
    if not_init.any():
        stats["termination_rate"] = terminations[not_init].float().mean().item()
    segments = starts.sum() + (~starts[..., 0]).sum()
    stats["option_duration"] = option.numel() / max(int(segments), 1)
    follows = not_init[..., 1:]  # steps with a previous step of the same episode in the batch
    switches = (option[..., 1:] != option[..., :-1]) & follows
    if follows.any():
        stats["option_switch_rate"] = switches[follows].float().mean().item()
    runs = is_init.sum() + switches.sum() + (~is_init[..., 0]).sum()
    stats["option_run_length"] = option.numel() / max(int(runs), 1)
    stats["effective_options"] = math.exp(stats["option_usage_entropy"])
    stats["option_top_share"] = usage.max().item()
    stats["option_collapsed"] = float(stats["option_top_share"] > COLLAPSED_SHARE)
    stats["option_dithering"] = float(stats["option_duration"] < DITHERING_DURATION)
    return stats


class OptionHealth:
    """Watches the health of successive training batches (:func:`option_stats`) and warns once
    after ``patience`` batches in a row that are collapsed or dithering, naming the state.

    :meth:`update` returns ``option_forced`` (1.0 when the stage fixed the option: the batch
    says nothing about the options' health, and it is not judged). The streak is part of the
    run's state (:meth:`state_dict`), so a resumed run carries it on: six unhealthy batches
    across two resumes warn like six in one invocation. After a healthy batch the next streak
    warns again.

    Examples:
        >>> health = OptionHealth(patience=2)
        >>> collapsed = {"option_collapsed": 1.0, "option_dithering": 0.0, "option_top_share": 0.99}
        >>> [health.update(collapsed)["option_forced"] for _ in range(3)]
        [0.0, 0.0, 0.0]
        >>> health.warned
        True
    """

    def __init__(self, patience: int = 5) -> None:
        self.patience = patience
        self.streak = 0
        self.warned = False

    @staticmethod
    def causes(stats: Mapping[str, float]) -> list[str]:
        """The named states the batch of ``stats`` is in (empty if healthy)."""
        found = []
        if stats.get("option_collapsed"):
            found.append(
                f"collapsed: one option runs {stats['option_top_share']:.0%} of the steps (a "
                "flat policy with an option input; see effective_options)"
            )
        if stats.get("option_dithering"):
            found.append(
                f"dithering: option executions last {stats['option_duration']:.2f} steps on "
                f"average, under {DITHERING_DURATION:g} (option_run_length says how long the "
                "same option stays in force)"
            )
        return found

    def update(self, stats: Mapping[str, float], forced: bool = False) -> dict[str, float]:
        causes = [] if forced else self.causes(stats)
        self.streak = self.streak + 1 if causes else 0
        if not causes:
            self.warned = False
        elif self.streak >= self.patience and not self.warned:
            self.warned = True
            log.warning(
                "the options have been unhealthy for %d batches in a row: %s",
                self.streak,
                "; ".join(causes),
            )
        return {"option_forced": float(forced)}

    def state_dict(self) -> dict[str, Any]:
        return {"streak": self.streak, "warned": self.warned}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.streak, self.warned = int(state["streak"]), bool(state["warned"])
