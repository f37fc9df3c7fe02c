"""Fig. trajresult and Fig. simrealresult (paper Sec. VI): one snake tracking consecutive goals.

Loads a checkpoint, builds its env (one snake, domain randomisation off, no time limit within
the run) and policy the way ``optionrl-eval`` does, holds the checkpoint's curriculum level and
runs the policy deterministically. Writes

- ``trajresult.png``: the head path coloured by the step reward (red -> green), reached goals as
  green circles of the level's radius, failed ones dashed grey, the goal in force at the end
  red; below, the CPG output psi_1(t) with option switches (dashed) and K_f (right axis);
- ``simrealresult.png``: head x-y, x-t and y-t with the goal-reach times;
- with ``--video``: ``trajectory.mp4`` (a second rollout, one frame per step) and
  ``video_frames.png``, four evenly spaced frames of it;
- ``metrics.json``: goals reached, mean COM speed (paper: 0.083 m/s in simulation) and the
  two-phase check: mean K_f while far from the goal (rho_g above its median) vs near it; the paper
  reports a large K_f (low frequency) far away and a smaller K_f near the goal.

    python examples/trajectory.py --checkpoint outputs/.../checkpoints/last.pt [--quick]
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import imageio.v3 as iio
import matplotlib.pyplot as plt
import numpy as np
import torch
from _common import make_parser, save_figure, write_metrics
from matplotlib.collections import LineCollection
from omegaconf import DictConfig, OmegaConf

from optionrl.apps.experiment import load_policy
from optionrl.train.video import record_video
from optionrl_envs.tasks.evaluation import (
    Trace,
    goal_env,
    rollout_trace,
    tracking_metrics,
)
from optionrl_envs.tasks.goal_tracking import TASK_OUTCOMES


def load_run(
    checkpoint: Path, env_overrides: dict[str, Any], seed: int = 0
) -> tuple[Any, Any, DictConfig]:
    """``(env, policy, train_config)`` of a checkpoint, built as ``optionrl-eval`` builds them
    (:func:`optionrl.apps.experiment.load_policy`): the checkpoint's env config merged with
    ``env_overrides``, weights, stage and task state."""
    experiment, state = load_policy(checkpoint, env_overrides, seed=seed)
    return experiment.env, experiment.algorithm.policy, OmegaConf.create(state["config"])


def single_snake(steps: int) -> dict[str, Any]:
    """Env overrides: one snake, DR off, the run inside one physical episode."""
    return {
        "num_envs": 1,
        "factory": {
            "max_steps": steps + 1,
            "domain_randomization": {"enabled": False, "ranges": {}},
        },
    }


def two_phase(trace: Trace) -> dict[str, float | bool]:
    """Mean K_f far from the goal (rho_g above its median) and near it (at or below)."""
    rho, kf = trace.rho.ravel(), trace.kf.ravel()
    median = float(np.median(rho))
    far, near = float(kf[rho > median].mean()), float(kf[rho <= median].mean())
    return {
        "rho_median_m": median,
        "kf_far_mean": far,
        "kf_near_mean": near,
        "kf_near_below_far": near < far,
    }


def plot_trajresult(trace: Trace, radius: float, path: Path) -> None:
    head, goal, t = trace.head[:, 0], trace.goal[:, 0], trace.time
    reached = trace.events["reached"][:, 0]
    fig, (ax, ax_psi) = plt.subplots(2, 1, figsize=(6.5, 8), height_ratios=[2.2, 1])
    segments = np.stack([head[:-1], head[1:]], axis=1)
    lines = LineCollection(segments, cmap="RdYlGn", linewidths=2)
    lines.set_array(trace.reward[1:, 0])
    ax.add_collection(lines)
    fig.colorbar(lines, ax=ax, label="reward")
    failed = np.any([trace.events[n][:, 0] for n in TASK_OUTCOMES if n != "reached"], axis=0)
    for g in goal[failed]:
        ax.add_patch(plt.Circle(g, radius, color="grey", fill=False, ls="--", lw=0.8))
    for g in goal[reached]:
        ax.add_patch(plt.Circle(g, radius, color="tab:green", alpha=0.3))
    ax.add_patch(plt.Circle(goal[-1], radius, color="tab:red", alpha=0.3, label="next goal"))
    ax.plot(*head[0], "ko", ms=4, label="start")
    title = f"{int(reached.sum())} goals reached (green), {int(failed.sum())} failed (grey)"
    ax.set(xlabel="x (m)", ylabel="y (m)", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.legend(loc="best", fontsize=8)
    ax_psi.plot(t, trace.psi1[:, 0], lw=0.8, color="k", label=r"$\psi_1$")
    switches = np.flatnonzero(np.diff(trace.option[:, 0]) != 0) + 1
    for k in switches:
        ax_psi.axvline(t[k], color="tab:blue", ls="--", lw=0.4, alpha=0.5)
    ax_psi.set(xlabel="t (s)", ylabel=r"$\psi_1$", title="option switches dashed")
    ax_kf = ax_psi.twinx()
    ax_kf.step(t, trace.kf[:, 0], where="post", color="tab:orange", lw=1)
    ax_kf.set_ylabel(r"$K_f$", color="tab:orange")
    save_figure(fig, path)


def plot_simrealresult(trace: Trace, path: Path) -> None:
    head, goal, t = trace.head[:, 0], trace.goal[:, 0], trace.time
    reached = trace.events["reached"][:, 0]
    fig, (ax_xy, ax_x, ax_y) = plt.subplots(1, 3, figsize=(12, 3.6))
    ax_xy.plot(*head.T, lw=1, label="head")
    ax_xy.plot(*goal[reached].T, "g*", ms=9, label="reached goals")
    ax_xy.set(xlabel="x (m)", ylabel="y (m)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.legend(fontsize=8)
    for ax, i, name in ((ax_x, 0, "x"), (ax_y, 1, "y")):
        ax.plot(t, head[:, i], lw=1, label="head")
        ax.step(t, goal[:, i], where="post", color="tab:green", lw=0.8, label="goal")
        for k in np.flatnonzero(reached):
            ax.axvline(t[k], color="tab:green", ls=":", lw=0.6)
        ax.set(xlabel="t (s)", ylabel=f"{name} (m)")
    ax_x.legend(fontsize=8)
    save_figure(fig, path)


def plot_video_frames(video: Path, steps: int, dt: float, path: Path, count: int = 4) -> None:
    """``count`` evenly spaced frames of ``video`` (one per control step of ``dt`` s, the first
    and the last included) side by side, each titled with its step and time."""
    frames = iio.imread(video)
    picks = np.linspace(0, steps, count).round().astype(int)
    fig, axes = plt.subplots(1, count, figsize=(3.2 * count, 3.4))
    for ax, k in zip(axes, picks, strict=True):
        ax.imshow(frames[k])
        ax.set_title(f"step {k} ({k * dt:.0f} s)", fontsize=9)
        ax.axis("off")
    save_figure(fig, path)


def main() -> None:
    parser = make_parser("trajectory", __doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="a checkpoints/*.pt file")
    parser.add_argument("--steps", type=int, default=2400, help="control steps (20 per s)")
    parser.add_argument("--level", type=int, default=None, help="curriculum level (default: run's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--video", action="store_true", help="also write trajectory.mp4 (offscreen: MUJOCO_GL=egl)"
    )
    args = parser.parse_args()
    steps = 120 if args.quick else args.steps
    torch.set_num_threads(1)
    env, policy, _ = load_run(args.checkpoint, single_snake(steps), seed=args.seed)
    task = goal_env(env).task
    level = task.tracking.level if args.level is None else args.level
    with task.tracking.hold_level(level):
        trace = rollout_trace(env, policy, steps)
        if args.video:  # a second rollout of the same length, one frame per step
            video = record_video(env, policy, args.out / "trajectory.mp4", steps=steps)
            dt = task.tracking.control_dt
            plot_video_frames(video, steps, dt, args.out / "video_frames.png")
            print(video)
    env.close()
    radius = task.tracking.tracker.curriculum.levels[level].goal_radius
    plot_trajresult(trace, radius, args.out / "trajresult.png")
    plot_simrealresult(trace, args.out / "simrealresult.png")
    stats = tracking_metrics(trace)
    metrics = {
        "checkpoint": str(args.checkpoint),
        "level": level,
        "steps": steps,
        "snakes": int(trace.head.shape[1]),
        "goals_reached": int(stats["reached"]),
        "tasks_ended": int(stats["tasks"]),
        "success_rate": stats["success_rate"],
        "mean_time_to_goal_s": stats["mean_time_to_goal_s"],
        "mean_speed_mps": stats["speed_mps"],
        "option_switches": int((np.diff(trace.option[:, 0]) != 0).sum()),
    } | two_phase(trace)
    write_metrics(args.out / "metrics.json", metrics)
    for key in ("goals_reached", "mean_speed_mps", "kf_far_mean", "kf_near_mean"):
        print(f"{key}: {metrics[key]}")


if __name__ == "__main__":
    main()
