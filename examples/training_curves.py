"""Fig. trainresult: task level and average reward versus learning episodes (paper Sec. VI-A).

Reads the csv logs that ``optionrl-train`` writes under each run directory and draws, for every
run side by side (e.g. PPOC next to the PPO ablation):

(a) the curriculum level versus the number of goal-reaching tasks ("episodes" in the paper's
    sense: one goal each, see ``envs/tasks/snake_goal.py``), and
(b) the average reward per control step of the episodes finished in each training batch,
(c) for option runs, the health of the options (``optionrl.train.diagnostics``): the effective
    number of options per batch (exp of the usage entropy: K when K options share the steps
    evenly, 1 when one takes them all) and the mean option duration, with the batches flagged
    ``option_collapsed`` (one option above 95% of the steps, crosses) and ``option_dithering``
    (executions shorter than 3 steps, circles) marked; batches of a fixed-option stage are left
    out,

with the stage switch of a staged run (paper: K_f freed at ~3857 episodes) marked by a dashed
line. ``metrics.json`` holds, per run, the final level, tasks and frames, the episode at which
each level was first reached, the stage switches and the option-health summary.

    python examples/training_curves.py --runs outputs/snake_quick --out outputs/snake_quick/figures
    python examples/training_curves.py --runs RUN_PPOC RUN_PPO --labels PPOC PPO
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from _common import FigureScriptParser, save_figure, write_metrics

from optionrl.train.loggers import read_csv_scalar


def aligned(run_dir: Path, name: str, steps: np.ndarray) -> np.ndarray:
    """Values of scalar ``name`` at the logged frame counts ``steps`` (NaN where not logged)."""
    try:
        series = read_csv_scalar(run_dir, name)
    except FileNotFoundError:
        return np.full(len(steps), np.nan)
    lookup = dict(zip(series[:, 0], series[:, 1], strict=True))
    return np.array([lookup.get(step, np.nan) for step in steps])


def load_run(run_dir: Path) -> dict[str, np.ndarray]:
    """The per-iteration series of one run, aligned on its frame counter."""
    try:
        frames = read_csv_scalar(run_dir, "task_count")[:, 0]
    except FileNotFoundError as err:
        raise SystemExit(
            f"{run_dir} has no task_count log: is it an optionrl-train run on the snake goal "
            f"task with the csv logger? ({err})"
        ) from err
    series = {
        name: aligned(run_dir, name, frames)
        for name in (
            "task_count",
            "task_level",
            "episode_return",
            "episode_length",
            "stage",
            "effective_options",
            "option_duration",
            "option_collapsed",
            "option_dithering",
            "option_forced",
        )
    }
    # a batch collected with the option fixed by the stage says nothing about the options'
    # health: left out of panel (c) and the summary (logs from before the flag: none forced)
    forced = series.pop("option_forced") == 1.0
    for name in ("effective_options", "option_duration", "option_collapsed", "option_dithering"):
        series[name] = np.where(forced, np.nan, series[name])
    series["options_forced_throughout"] = np.array(forced.all() and forced.size > 0)
    series["frames"] = frames
    series["reward_per_step"] = series["episode_return"] / series["episode_length"]
    return series


def level_firsts(tasks: np.ndarray, level: np.ndarray) -> dict[int, float]:
    """Episode (task count) at which each curriculum level was first logged."""
    firsts: dict[int, float] = {}
    for t, lv in zip(tasks, level, strict=True):
        if np.isfinite(lv):
            firsts.setdefault(int(lv), float(t))
    return firsts


def stage_switches(tasks: np.ndarray, stage: np.ndarray) -> list[dict[str, float]]:
    """Where the stage index changes: ``[{stage, episode}, ...]``."""
    changes = np.flatnonzero(np.diff(np.nan_to_num(stage, nan=0.0)) != 0) + 1
    return [{"stage": float(stage[i]), "episode": float(tasks[i])} for i in changes]


def has_options(s: dict[str, np.ndarray]) -> bool:
    """Whether the run has option health to show (batches whose option was not fixed)."""
    return bool(np.isfinite(s["effective_options"]).any())


def plot_option_health(ax: plt.Axes, runs: dict[str, dict[str, np.ndarray]]) -> None:
    """(c): effective number of options (solid) and mean option duration (dotted, right axis)
    per batch; collapsed batches crossed and dithering batches circled on the first curve."""
    ax_duration = ax.twinx()
    fixed = [label for label, s in runs.items() if bool(s["options_forced_throughout"])]
    if fixed:
        ax.text(
            0.5,
            0.5,
            f"{', '.join(fixed)}: the option was fixed by the stage in every batch",
            ha="center",
            color="grey",
            transform=ax.transAxes,
        )
    for i, (label, s) in enumerate(runs.items()):
        if not has_options(s):
            continue
        color, tasks = f"C{i}", s["task_count"]
        effective = s["effective_options"]
        ax.plot(tasks, effective, color=color, label=f"{label} effective options")
        ax_duration.plot(tasks, s["option_duration"], ":", color=color, label=f"{label} duration")
        for flag, marker in (("option_collapsed", "x"), ("option_dithering", "o")):
            flagged = s[flag] == 1.0
            ax.plot(tasks[flagged], effective[flagged], marker, color=color, ms=4, mfc="none")
    ax.set_ylabel("effective number of options")
    ax_duration.set_ylabel("mean option duration (steps)")
    ax_duration.set_yscale("log")
    ax.set_title("(c) option health (x: collapsed, o: dithering batch)")
    lines = ax.get_legend_handles_labels()
    more = ax_duration.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="best", fontsize=8)


def plot(runs: dict[str, dict[str, np.ndarray]], out: Path) -> None:
    with_options = any(has_options(s) for s in runs.values())
    rows = 3 if with_options else 2
    fig, axes = plt.subplots(rows, 1, figsize=(7, 3 * rows), sharex=True)
    ax_level, ax_reward = axes[0], axes[1]
    for i, (label, s) in enumerate(runs.items()):
        color = f"C{i}"
        ax_level.step(s["task_count"], s["task_level"], where="post", color=color, label=label)
        ok = np.isfinite(s["reward_per_step"])
        ax_reward.plot(
            s["task_count"][ok], s["reward_per_step"][ok], "o-", ms=3, color=color, label=label
        )
        for switch in stage_switches(s["task_count"], s["stage"]):
            for ax in (ax_level, ax_reward):
                ax.axvline(switch["episode"], color=color, ls="--", lw=1)
            ax_level.annotate(
                f"stage {int(switch['stage']) + 1}: options free",
                (switch["episode"], ax_level.get_ylim()[1]),
                xytext=(4, -12),
                textcoords="offset points",
                color=color,
                fontsize=8,
            )
    ax_level.set_ylabel("curriculum level")
    ax_level.set_title("(a) task level")
    ax_level.yaxis.get_major_locator().set_params(integer=True)
    ax_reward.set_ylabel("average reward per step")
    ax_reward.set_title("(b) average learning score")
    for ax in (ax_level, ax_reward):
        ax.legend(loc="best", fontsize=8)
    if with_options:
        plot_option_health(axes[2], runs)
    axes[-1].set_xlabel("learning episodes (goal-reaching tasks)")
    for ax in axes:
        ax.grid(alpha=0.3)
    save_figure(fig, out / "training_curves.png")


def summary(s: dict[str, np.ndarray]) -> dict[str, Any]:
    finite_level = s["task_level"][np.isfinite(s["task_level"])]
    return {
        "frames": float(s["frames"][-1]),
        "tasks": float(np.nanmax(s["task_count"])),
        "final_level": float(finite_level[-1]) if finite_level.size else None,
        "max_level": float(finite_level.max()) if finite_level.size else None,
        "first_episode_at_level": level_firsts(s["task_count"], s["task_level"]),
        "stage_switches": stage_switches(s["task_count"], s["stage"]),
        "final_reward_per_step": float(s["reward_per_step"][np.isfinite(s["reward_per_step"])][-1])
        if np.isfinite(s["reward_per_step"]).any()
        else None,
        **(option_health_summary(s) if has_options(s) else {}),
    }


def option_health_summary(s: dict[str, np.ndarray]) -> dict[str, Any]:
    """Final effective number of options and duration, and the fractions of batches flagged
    collapsed and dithering."""
    effective, duration = s["effective_options"], s["option_duration"]

    def fraction(name: str) -> float | None:
        flags = s[name][np.isfinite(s[name])]
        return float(flags.mean()) if flags.size else None

    return {
        "final_effective_options": float(effective[np.isfinite(effective)][-1]),
        "final_option_duration": float(duration[np.isfinite(duration)][-1]),
        "collapsed_batch_fraction": fraction("option_collapsed"),
        "dithering_batch_fraction": fraction("option_dithering"),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:

    parser = FigureScriptParser(prog="training_curves.py", description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=Path, nargs="+", required=True, help="run directories")
    parser.add_argument("--labels", nargs="+", help="legend labels (default: directory names)")
    parser.add_argument("--out", type=Path, default=Path("outputs") / "training_curves")
    args = parser.parse_args(argv)
    labels = args.labels or [run.name for run in args.runs]
    if len(labels) != len(args.runs):
        parser.error(f"got {len(args.runs)} runs but {len(labels)} labels")
    runs = {label: load_run(run) for label, run in zip(labels, args.runs, strict=True)}
    plot(runs, args.out)
    metrics = {label: summary(s) for label, s in runs.items()}
    write_metrics(args.out / "metrics.json", metrics)
    for label, m in metrics.items():
        print(
            f"{label}: level {m['final_level']} after {m['tasks']:.0f} tasks, "
            f"{m['frames']:.0f} frames"
        )
    return metrics


if __name__ == "__main__":
    main()
