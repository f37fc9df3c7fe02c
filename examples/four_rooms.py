"""Four Rooms: option-critic and interest option-critic vs a flat PPO baseline, steps-to-goal
vs episodes (Bacon et al. 2017; Khetarpal et al. 2020), over several seeds.

Trains ``experiment=four_rooms_oc`` (OptionCriticLoss, 4 options), ``experiment=four_rooms_ioc``
(the same with learned interest functions, InterestOptionCriticLoss; every other setting shared)
and ``experiment=four_rooms_ppo`` (same MLP, batch and frame budget) through the optionrl trainer
for each of ``--seeds``, in ``--out/<experiment>/seed=<s>``; the goal moves into the lower-right
room after ``--goal-change-every`` episodes and every agent must re-learn. Writes into ``--out``:

- ``four_rooms.png``: steps to the goal against episodes, per agent the mean over the seeds of
  each seed's mean in windows of :data:`WINDOW_EPISODES` episodes, with the 95% bootstrap
  interval of that mean as a band;
- ``metrics.json``: per agent, the seeds, wall seconds and episodes per seed, and for each
  window metric (steps to the goal over the first 10% of the first goal's episodes, its last
  20%, and the first 10% after the first move) the per-seed values with their mean and 95%
  percentile bootstrap interval over the seeds (``examples/_runs.py``).

    python examples/four_rooms.py            # ~150k frames per agent and seed (minutes each)
    python examples/four_rooms.py --quick    # seconds, for tests
"""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import FigureScriptParser, save_figure, write_metrics
from _runs import bootstrap_ci, mean_interval, run_dir_override

from optionrl.apps.train import compose_config, run
from optionrl.train.loggers import read_csv_scalar

AGENTS = {
    "option-critic": "four_rooms_oc",
    "interest option-critic": "four_rooms_ioc",
    "flat PPO": "four_rooms_ppo",
}
COLORS = {"option-critic": "C0", "interest option-critic": "C1", "flat PPO": "C2"}
WINDOW_EPISODES = 50  # the figure's episode windows
#: (name, first, last) of each window metric, as fractions of the goal period
#: (steps to the goal over goal_change_every x first < episode <= goal_change_every x last)
WINDOWS = (
    ("steps_to_goal_first_goal_start", 0.0, 0.1),
    ("steps_to_goal_first_goal_end", 0.8, 1.0),
    ("steps_to_goal_after_move_start", 1.0, 1.1),
)


def learning_curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative episodes, mean steps-to-goal of the episodes finished in each batch)."""
    lengths = read_csv_scalar(run_dir, "episode_length")
    episodes = dict(read_csv_scalar(run_dir, "episodes_total"))
    return np.array([episodes[f] for f in lengths[:, 0]]), lengths[:, 1]


def train_agent(experiment: str, run_dir: Path, overrides: list[str], seed: int) -> float:
    """Train one preset; return the wall time in seconds."""
    cfg = compose_config(
        [
            f"experiment={experiment}",
            run_dir_override(run_dir),
            f"seed={seed}",
            "progress_bar=false",
            *overrides,
        ]
    )
    start = time.perf_counter()
    run(cfg)
    return time.perf_counter() - start


def window_mean(x: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """Mean of ``y`` over ``lo < x <= hi`` (NaN, null in JSON, when the window is empty)."""
    sel = (x > lo) & (x <= hi)
    return float(y[sel].mean()) if sel.any() else float("nan")


def plot_agent(
    ax: plt.Axes, label: str, curves: list[tuple[np.ndarray, np.ndarray]], edges: np.ndarray
) -> None:
    """The mean over seeds of the windowed steps to the goal, with its bootstrap band."""
    per_seed = np.array(
        [[window_mean(x, y, lo, hi) for lo, hi in itertools.pairwise(edges)] for x, y in curves]
    )
    centres = (edges[:-1] + edges[1:]) / 2
    ok = np.isfinite(per_seed).all(axis=0)  # windows every seed reached
    mean = per_seed[:, ok].mean(axis=0)
    band = np.array([bootstrap_ci(column) for column in per_seed[:, ok].T]).reshape(-1, 2)
    color = COLORS[label]
    ax.plot(centres[ok], mean, color=color, label=f"{label} ({len(curves)} seeds)")
    ax.fill_between(centres[ok], band[:, 0], band[:, 1], color=color, alpha=0.25)


def main(argv: list[str] | None = None) -> dict:
    parser = FigureScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny budget (for tests)")
    parser.add_argument("--out", type=Path, default=Path("outputs/four_rooms"))
    parser.add_argument("--frames", type=int, default=150_000)
    parser.add_argument("--goal-change-every", type=int, default=1000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args(argv)
    frames, change, max_steps = args.frames, args.goal_change_every, 500
    if args.quick:
        frames, change, max_steps = 1024, 10, 100
    overrides = [
        f"total_frames={frames}",
        f"env.factory.goal_change_every={change}",
        f"env.factory.max_steps={max_steps}",
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    metrics: dict = {"frames": frames, "goal_change_every": change, "seeds": args.seeds}
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for label, experiment in AGENTS.items():
        walls = []
        for seed in args.seeds:
            run_dir = args.out / experiment / f"seed={seed}"
            walls.append(train_agent(experiment, run_dir, overrides, seed))
            curves.setdefault(label, []).append(learning_curve(run_dir))
        metrics[label] = {
            "wall_seconds": walls,
            "episodes": [float(x[-1]) for x, _ in curves[label]],
        }
        for name, lo, hi in WINDOWS:
            values = [window_mean(x, y, change * lo, change * hi) for x, y in curves[label]]
            metrics[label][name] = {"per_seed": values, **mean_interval(values)}
    last = min(x[-1] for runs in curves.values() for x, _ in runs)
    edges = np.arange(0, last + WINDOW_EPISODES, WINDOW_EPISODES, dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for label, runs in curves.items():
        plot_agent(ax, label, runs, edges)
    for i, moved in enumerate(np.arange(change, last, change)):
        ax.axvline(moved, color="k", ls="--", lw=1, label="goal moves" if i == 0 else None)
    ax.set_xlabel("episodes")
    ax.set_ylabel(f"steps to goal (mean per {WINDOW_EPISODES} episodes)")
    ax.set_yscale("log")
    ax.set_title("Four Rooms: option-critic and interest option-critic vs flat PPO")
    ax.legend(fontsize=8)
    save_figure(fig, args.out / "four_rooms.png")
    write_metrics(args.out / "metrics.json", metrics)
    written = json.loads((args.out / "metrics.json").read_text())  # (NaN written as null)
    print(json.dumps(written, indent=2))
    return written


if __name__ == "__main__":
    main()
