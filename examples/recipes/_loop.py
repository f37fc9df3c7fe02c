"""The pieces every recipe shares: a Gymnasium env made ready for an option agent, and the PPOC
training loop of the README's library snippet, returning what each batch measured.

Copy this file next to the recipe you copy. The loop is the plain TorchRL one (a ``Collector``,
the loss's value estimator on the whole batch, then epochs of shuffled minibatches); optionrl's
own loop with checkpoints and evaluation is ``optionrl.train.trainer.Trainer`` (what
``optionrl-train`` runs).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, GymWrapper, RewardSum, StepCounter

from optionrl import OptionAgent, make_option_transforms, option_stats, prepare_env
from optionrl.objectives.base import OptionLossBase

#: ``on_batch(index, batch)``: called after each batch is collected, before the update.
BatchHook = Callable[[int, TensorDictBase], None]


def option_env(env: gym.Env, n_options: int, max_steps: int, seed: int | None = None) -> EnvBase:
    """A Gymnasium env as TorchRL's ``GymWrapper`` sees it, cast for float32 networks
    (``prepare_env``), with episode statistics (``StepCounter``, ``RewardSum``) and the option
    state (``make_option_transforms``: ``is_init`` and ``prev_option``). With ``seed``, torch's
    generator and the env are seeded first (a reproducible recipe)."""
    if seed is not None:
        torch.manual_seed(seed)
        env.reset(seed=seed)
    torchrl_env = prepare_env(GymWrapper(env)).append_transform(StepCounter(max_steps))
    torchrl_env.append_transform(RewardSum())
    return torchrl_env.append_transform(make_option_transforms(n_options))


def train_ppoc(
    env: EnvBase,
    agent: OptionAgent,
    loss: OptionLossBase,
    *,
    batches: int,
    frames_per_batch: int = 256,
    epochs: int = 4,
    minibatch_size: int = 64,
    param_groups: Iterable[dict[str, Any]] | None = None,
    lr: float = 3e-3,
    on_batch: BatchHook | None = None,
) -> list[dict[str, float]]:
    """Train ``agent`` by ``loss`` (built on it) on ``env`` for ``batches`` batches; return one
    record per batch: ``reward`` (mean reward per step, collected before that batch's update)
    and the batch's option health (:func:`optionrl.option_stats`).

    ``param_groups`` are Adam's groups (default: every parameter of ``agent`` at ``lr``);
    ``on_batch`` runs after collection, before the update (e.g. to set a scheduled
    coefficient)."""
    optim = torch.optim.Adam(param_groups or agent.parameters(), lr=lr)
    collector = Collector(
        env,
        agent.executor,  # acts: draws options, terminates them, draws actions
        frames_per_batch=frames_per_batch,
        total_frames=frames_per_batch * batches,
    )
    records = []
    for index, batch in enumerate(collector):
        if on_batch is not None:
            on_batch(index, batch)
        records.append(
            {
                "reward": batch["next", "reward"].mean().item(),
                **option_stats(batch, agent.n_options),
            }
        )
        loss.value_estimator(batch)  # advantage, value_target, option_advantage
        flat = batch.reshape(-1)
        for _ in range(epochs):
            for minibatch in flat[torch.randperm(flat.numel())].split(minibatch_size):
                terms = loss(minibatch)
                optim.zero_grad()
                sum(v for k, v in terms.items() if k.startswith("loss_")).backward()
                optim.step()
    collector.shutdown()
    return records
