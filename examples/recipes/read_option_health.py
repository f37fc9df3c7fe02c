"""Recipe: reading option health from Python.

Option health says whether the options are used as options (docs/training.md, "Option
health"). ``optionrl.option_stats(batch, n_options)`` measures it on any collected batch or
rollout of shape [*B, T]:

- ``option_usage/k``: the share of steps under option k (they sum to 1);
- ``effective_options`` = exp(entropy of the usage), in [1, K]: K when the options share the
  steps evenly, 1 when one takes them all; ``option_top_share`` = the largest share, in [1/K, 1];
- ``option_duration``: steps per option execution, >= 1; ``option_run_length``: steps per run
  of the same option, >= ``option_duration``; ``termination_rate``: the mean of b_t;
- ``option_collapsed`` (one option on more than 95% of the steps) and ``option_dithering``
  (executions shorter than 3 steps on average): 0 or 1 each.

``optionrl.OptionHealth`` watches successive batches and warns once after ``patience`` unhealthy
batches in a row, naming the state (``OptionHealth.causes``); ``optionrl.train.evaluation.evaluate``
reports the same numbers for deterministic rollouts as ``eval/option_...``. The trainer behind
``optionrl-train`` logs all of them (``last_metrics.json``, the csv logs).

    python examples/recipes/read_option_health.py [--quick]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from _loop import option_env, train_ppoc
from own_env import EPISODE_STEPS, MatchSign

from optionrl import OptionHealth, PPOCLoss, build_option_agent
from optionrl.train.evaluation import evaluate

N_OPTIONS = 3


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Train PPOC briefly on ``MatchSign``; print each batch's health, the watcher's verdict and
    the health of deterministic evaluation episodes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 batches instead of 8")
    args = parser.parse_args(argv)
    env = option_env(MatchSign(), N_OPTIONS, EPISODE_STEPS, seed=0)
    agent = build_option_agent(
        env.observation_spec, env.action_spec_unbatched, N_OPTIONS, hidden=(32,)
    )
    loss = PPOCLoss(agent)
    loss.make_value_estimator(gamma=0.9, lmbda=0.95)
    records = train_ppoc(env, agent, loss, batches=3 if args.quick else 8)

    watcher = OptionHealth(patience=2)
    print("batch  effective  top share  duration  collapsed  dithering")
    for index, stats in enumerate(records):
        watcher.update(stats)
        print(
            f"{index:5d}  {stats['effective_options']:9.2f}  {stats['option_top_share']:9.2f}  "
            f"{stats['option_duration']:8.1f}  {stats['option_collapsed']:9.0f}  "
            f"{stats['option_dithering']:9.0f}"
        )
    causes = OptionHealth.causes(records[-1])
    print(f"last batch: {'; '.join(causes) or 'healthy'}; warned: {watcher.warned}")

    evaluation = evaluate(
        env, agent.executor, max_steps=EPISODE_STEPS, episodes=2, n_options=N_OPTIONS
    )
    print(
        f"evaluation: return {evaluation['eval/episode_return']:.1f}, effective options "
        f"{evaluation['eval/effective_options']:.2f}, duration "
        f"{evaluation['eval/option_duration']:.1f}"
    )
    return {"records": records, "evaluation": evaluation, "causes": causes, "watcher": watcher}


if __name__ == "__main__":
    main()
