"""Evaluation rollouts: exactly the episodes asked for, with their option health."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from optionrl.normalization import frozen_normalization
from optionrl.train.diagnostics import option_stats


def first_finished(rollout: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """``(returns, lengths)`` of the episodes that ended in ``rollout`` ([*B, T], time last),
    in the order they ended: by step, then by env (the order of the batch's envs).

    Examples:
        >>> from tensordict import TensorDict
        >>> done = torch.tensor([[False, True, False], [True, False, True]])
        >>> reward = torch.tensor([[0.0, 1.0, 0.0], [2.0, 0.0, 3.0]])
        >>> steps = torch.tensor([[1, 2, 1], [1, 1, 2]])
        >>> td = TensorDict(
        ...     {"next": {"done": done[..., None], "episode_reward": reward[..., None],
        ...               "step_count": steps[..., None]}},
        ...     batch_size=[2, 3],
        ... )
        >>> first_finished(td)[0].tolist()  # env 1 at step 0, env 0 at step 1, env 1 at step 2
        [2.0, 1.0, 3.0]
    """
    time = rollout.shape[-1]
    done = rollout.get(("next", "done")).reshape(-1, time)
    rows, steps = done.nonzero(as_tuple=True)
    order = torch.argsort(steps * done.shape[0] + rows)
    rows, steps = rows[order], steps[order]
    returns = rollout.get(("next", "episode_reward")).reshape(-1, time)[rows, steps]
    lengths = rollout.get(("next", "step_count")).reshape(-1, time)[rows, steps].float()
    return returns, lengths


def evaluate(
    env: EnvBase,
    policy: Callable,
    *,
    max_steps: int,
    episodes: int = 1,
    n_options: int | None = None,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
) -> dict[str, float]:
    """Rollouts of ``policy`` under ``exploration`` (default: the mode of every distribution):
    the mean return and length of the first ``episodes`` episodes to end (a batched env ends
    several at once; the later ones are not counted). Rolls ``max_steps`` steps at a time,
    each round from a reset, until ``episodes`` have ended or after ``episodes`` rounds
    (``eval/episodes`` then says how many did); if none ended, reports the partial return of
    the rollout. With ``n_options``, also the option health over every step rolled
    (:func:`~optionrl.train.diagnostics.option_stats`, as ``eval/option_...``). The env's
    normalisation statistics are frozen for the rollouts, under any ``exploration``
    (:func:`~optionrl.normalization.frozen_normalization`)."""
    returns, lengths, rollouts = [], [], []
    with torch.no_grad(), set_exploration_type(exploration), frozen_normalization(env):
        for _ in range(max(episodes, 1)):
            td = env.rollout(max_steps, policy, break_when_any_done=False)
            rollouts.append(td)
            ended, length = first_finished(td)
            returns.append(ended)
            lengths.append(length)
            if sum(len(r) for r in returns) >= episodes:
                break
    options = {}
    if n_options is not None:  # (each round starts with a reset, so is_init marks the seams)
        steps = torch.cat(rollouts, dim=-1)
        options = {f"eval/{k}": v for k, v in option_stats(steps, n_options).items()}
    finished = torch.cat(returns)[:episodes]
    if len(finished) == 0:
        partial = td.get(("next", "episode_reward"))[..., -1, :].mean().item()
        return {"eval/episode_return": partial, "eval/episodes": 0.0} | options
    return {
        "eval/episode_return": finished.mean().item(),
        "eval/episode_length": torch.cat(lengths)[:episodes].mean().item(),
        "eval/episodes": float(len(finished)),
    } | options
