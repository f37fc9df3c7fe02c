"""Pendulum-v1: PPOC vs flat PPO with the same network, batch and frame budget.

Trains ``experiment=pendulum_ppoc`` and ``experiment=pendulum_ppo`` through the optionrl trainer
(Gymnasium Pendulum-v1 via TorchRL's ``GymEnv``, 8 envs in a ``SerialEnv``) and reports the
deterministic evaluation return (mean over 8 episodes of 200 steps) along training, the best
and final values, and the first frame count at which each agent reached ``--target``.
Writes ``pendulum.png`` and ``metrics.json`` into ``--out``.

    python examples/pendulum.py             # 200k frames per agent (minutes on 2 cores)
    python examples/pendulum.py --quick     # seconds, for tests
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import FigureScriptParser, save_figure, write_metrics

from optionrl.apps.train import compose_config, run
from optionrl.train.loggers import read_csv_scalar

AGENTS = {"PPOC": "pendulum_ppoc", "flat PPO": "pendulum_ppo"}


def frames_to_reach(curve: np.ndarray, target: float) -> float | None:
    """First logged frame count whose evaluation return is >= ``target`` (None if never)."""
    hit = np.nonzero(curve[:, 1] >= target)[0]
    return float(curve[hit[0], 0]) if len(hit) else None


def main(argv: list[str] | None = None) -> dict:
    parser = FigureScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny budget (for tests)")
    parser.add_argument("--out", type=Path, default=Path("outputs/pendulum"))
    parser.add_argument("--frames", type=int, default=200_000)
    parser.add_argument("--target", type=float, default=-400.0, help="return to reach")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    overrides = [f"total_frames={args.frames}", f"seed={args.seed}", "progress_bar=false"]
    if args.quick:
        overrides = [
            "total_frames=256",
            "collector.frames_per_batch=128",
            "env.num_envs=2",
            "algo.epochs=1",
            "eval.every=2",
            "eval.episodes=1",
            "eval.max_steps=50",  # a partial episode: the quick run checks plumbing only
            f"seed={args.seed}",
            "progress_bar=false",
        ]
    args.out.mkdir(parents=True, exist_ok=True)
    metrics: dict = {"target_return": args.target, "seed": args.seed}
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, experiment in AGENTS.items():
        run_dir = args.out / experiment
        cfg = compose_config([f"experiment={experiment}", f"run_dir={run_dir}", *overrides])
        start = time.perf_counter()
        run(cfg)
        wall = time.perf_counter() - start
        curve = read_csv_scalar(run_dir, "eval/episode_return")
        ax.plot(curve[:, 0], curve[:, 1], marker="o", ms=3, label=label)
        metrics[label] = {
            "frames": int(cfg.total_frames),
            "wall_seconds": wall,
            "eval_return_final": float(curve[-1, 1]),
            "eval_return_best": float(curve[:, 1].max()),
            "frames_to_target": frames_to_reach(curve, args.target),
        }
    ax.axhline(args.target, color="k", ls="--", lw=1, label=f"target {args.target:g}")
    ax.set_xlabel("frames")
    ax.set_ylabel("deterministic eval return")
    ax.set_title("Pendulum-v1: PPOC vs flat PPO (same network and budget)")
    ax.legend()
    save_figure(fig, args.out / "pendulum.png")
    write_metrics(args.out / "metrics.json", metrics)
    print(json.dumps(metrics, indent=2))
    return metrics


if __name__ == "__main__":
    main()
