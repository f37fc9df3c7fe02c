"""The options study (paper Sec. VI): do the K_f options help, and is the policy two-phase?

The protocol is ``docs/options_study.md``, fixed before the runs. ``run`` trains every method
for every seed on the recalibrated snake (``env.factory.snake.fill_rate=3.5``, the ``paper_kf``
calibration) to one frame budget, each run one resumable ``optionrl-train`` job in
``--root/<method>/seed=<s>`` (at most ``--jobs`` at once, ``--max-minutes`` bounding the whole
invocation; re-issuing the command continues the unfinished runs, ``examples/_runs.py``). Jobs go
seed-major, so every method has its first seeds before any has its last. ``--xi-sweep`` adds
PPOC with the deliberation margins of :data:`XI_SWEEP` (3 seeds).

``report`` reads the runs and writes ``metrics.json`` and ``options_study.png`` into ``--out``.
Per run, from its logs: the frames and goal tasks to the top level (the first batch whose
``task_passed_final`` is 1; a run that never passes counts as the budget and is *censored*),
the frame of its stage switch (the first batch in stage 1; null if it never switched). Per run
that reached the budget, from ``checkpoints/last.pt``, deterministic, domain randomisation off,
4 snakes, :data:`EVAL_STEPS` control steps per level as ``optionrl-eval scenario=fixed_goals``:

- ``success_top`` / ``time_to_goal_top_s`` / ``speed_mps``: the top curriculum level;
- ``success_tight``: goals drawn as the top level's (with their own evaluation seed) and the
  reach radius :data:`TIGHT_RADIUS` m, beyond the curriculum, where precision near the goal
  matters;
- ``two_phase_spearman``: Spearman's rank correlation between the distance to the goal rho_g and
  the K_f the CPG ran at, over every step of every snake of the top-level evaluation (the paper
  predicts > 0: large K_f far away); undefined (null) when K_f never varies;
- ``kf_usage``: the share of those steps at each K_f (options, fixed K_f), or for a K_f set
  continuously (``ppo_kf``) the share in each of :data:`KF_BINS`;
- for the option methods, from the training logs: how many frames after the stage switch the
  options collapsed to one for good (one option above 95% of every later batch's steps), and the
  largest option's share and the mean option duration over the last 10% of the frames;
- ``body_wave_hz`` against ``cpg_hz``: the body wave's frequency (peak of the summed curvature
  spectra) and the CPG's own frequency at the mean K_f, one snake, :data:`RHYTHM_STEPS` steps at
  the top level (``examples/rhythm_analysis.py``).

Per method: the mean over seeds with a 95% percentile bootstrap interval (``examples/_runs.py``)
and every seed's value; censored seeds are listed. Then the protocol's decision rules, applied
mechanically (:func:`verdicts`, ``metrics.json["verdicts"]`` and the end of ``table.md``):
"options help" and "two-phase" per option arm, ``pending`` until every arm compared has its 5
seeds. The evaluation of each run is cached in
``<run>/study_eval.json`` (redone when the checkpoint's frame count changes), and every
finished run's record (training record and evaluation) is kept in ``--out``'s
``runs/<method>/seed=<s>.json``, committed with the report: a later report, on a machine where
that run directory is gone, counts it from its record (:func:`collect`), and ``run`` does not
train it again. ``run`` parks a copy of each unfinished run in ``--out``'s ``unfinished/`` when
it ends and puts it back on a fresh machine (``park`` only parks; ``examples/_runs.py``).

    python examples/options_study.py run --root outputs/options_study --out docs/figures/options \
        --max-minutes 170
    python examples/options_study.py report --root outputs/options_study --out docs/figures/options
    python examples/options_study.py run --quick   # one method, 1 seed, 4096 frames, then report
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from _common import save_figure, source_revision, write_json, write_metrics
from _runs import (
    RECORDS,
    RunRecords,
    TrainJob,
    first_frame_at_least,
    logged_progress,
    mean_interval,
    option_usage_rows,
    parse_study_args,
    run_dir_override,
    run_directories,
    run_finished,
    run_study,
    scalar_rows,
    settle_parked,
    study_parser,
)
from matplotlib.ticker import FuncFormatter
from omegaconf import OmegaConf
from rhythm_analysis import record, run_metrics
from scipy.stats import spearmanr
from trajectory import load_run, single_snake

from optionrl.apps.experiment import CHECKPOINT_POLICY_SECTIONS
from optionrl.train.checkpoint import load_checkpoint
from optionrl_envs.snake.action_filter import cpg_period
from optionrl_envs.tasks.evaluation import FixedGoals, Trace, goal_env, tracking_metrics

FRAMES = 614_400  # 150 iterations of 4,096 frames (the protocol's budget)
SEEDS = (0, 1, 2, 3, 4)
XI_SEEDS = (0, 1, 2)
CALIBRATION = ("++env.factory.snake.fill_rate=3.5",)  # every method runs on paper_kf
UNFREEZE_ON_PASSING = "+stage.stages.0.until={task_passed_final:1}"
RHYTHM_TO_CPG = "env.factory.tonic_filter={mode:lowpass,cutoff_hz:0.1}"


@dataclass(frozen=True)
class Method:
    """One arm of the study: its label and the overrides that make it."""

    label: str
    overrides: tuple[str, ...]
    options: bool  # whether it has a stage switch and a policy over options


METHODS: dict[str, Method] = {
    "ppoc": Method("PPOC-CPG", ("experiment=snake_ppoc",), True),
    "ppoc_until": Method(
        "PPOC-CPG, options on passing", ("experiment=snake_ppoc", UNFREEZE_ON_PASSING), True
    ),
    "ppo": Method("PPO, K_f = 1", ("experiment=snake_ppo",), False),
    "ppo_kf": Method("PPO, K_f as action", ("experiment=snake_ppo_kf",), False),
    "ppoc_rhythm": Method(
        "PPOC-CPG, rhythm to the CPG",
        ("experiment=snake_ppoc", UNFREEZE_ON_PASSING, RHYTHM_TO_CPG),
        True,
    ),
    "ppo_rhythm": Method("PPO, rhythm to the CPG", ("experiment=snake_ppo", RHYTHM_TO_CPG), False),
}
#: The deliberation margins xi of the sweep. 0.5 is the preset's (``ppoc_until`` itself), run
#: again beside the others so that the sweep's runs share one machine (docs/options_study.md,
#: amendment of 2026-12-20: the same seed takes another trajectory on another CPU).
XI_SWEEP = (0.01, 0.1, 0.5)
for _xi in XI_SWEEP:
    METHODS[f"ppoc_until_xi{_xi}"] = Method(
        f"PPOC-CPG, options on passing, xi = {_xi}",
        (*METHODS["ppoc_until"].overrides, f"algo.loss.termination_margin={_xi}"),
        True,
    )
#: Each option arm and the flat arms it is judged against (the protocol's decision rules; the
#: rhythm arm against the flat policy under the same rhythm restriction).
VERDICT_ARMS = {
    "ppoc": ("ppo", "ppo_kf"),
    "ppoc_until": ("ppo", "ppo_kf"),
    "ppoc_rhythm": ("ppo_rhythm",),
}
MAIN = ("ppoc", "ppoc_until", "ppo", "ppo_kf", "ppoc_rhythm", "ppo_rhythm")

TIGHT_RADIUS = 0.10  # m, beyond the curriculum's last 0.175 m
COLLAPSED_SHARE = 0.95  # one option above this share of a batch's steps: collapsed (OptionHealth)
FINAL_FRACTION = 0.1  # the "final" option statistics average the last 10% of a run's frames
EVAL_STEPS = 1200  # control steps per level (60 s at 20 Hz), as scenario=fixed_goals
EVAL_SNAKES = 4
EVAL_SEED = 0  # level i's goals are drawn with seed EVAL_SEED + i, as scenario=fixed_goals
RHYTHM_STEPS = 1000
NPERSEG = 400  # Welch segment of the rhythm analysis (20 s)
DISTANCE_BINS = np.linspace(0.0, 1.4, 15)  # m, of the K_f-against-distance panel
MAX_DISCRETE_KF = 12  # more distinct K_f values than this: a continuous K_f, binned
KF_BINS = np.linspace(0.45, 1.05, 7)  # the snake's K_f range in 0.1 bins
# --quick: the whole path in a few minutes of CPU
QUICK_FRAMES = 4096
QUICK_OVERRIDES = ("collector.frames_per_batch=2048", "eval.every=0")
QUICK_EVAL_STEPS = 60


def train_job(root: Path, name: str, seed: int, frames: int, extra: Sequence[str]) -> TrainJob:
    """The resumable run of ``name`` for ``seed`` in ``root/<name>/seed=<s>``."""
    run_dir = root / name / f"seed={seed}"
    overrides = (
        *METHODS[name].overrides,
        *CALIBRATION,
        f"seed={seed}",
        f"total_frames={frames}",
        run_dir_override(run_dir),
        "resume=auto",
        "progress_bar=false",
        *extra,
    )
    return TrainJob(run_dir, overrides, frames)


# ----------------------------------------------------------------------------- per run, from logs
def training_record(run_dir: Path, budget: int) -> dict[str, Any]:
    """Frames, minutes, frames and tasks to the top level (censored at the budget), the stage
    switch frame and the task level per batch of one run."""
    frames, minutes = logged_progress(run_dir)
    passed = first_frame_at_least(scalar_rows(run_dir, "task_passed_final"), 1.0)
    tasks = scalar_rows(run_dir, "task_count")
    level = scalar_rows(run_dir, "task_level")
    if passed is None:
        tasks_to_top = float(tasks[-1, 1]) if len(tasks) else float("nan")
    else:
        tasks_to_top = float(tasks[tasks[:, 0] == passed, 1][0])
    switch = first_frame_at_least(scalar_rows(run_dir, "stage"), 1.0)
    return {
        "frames": frames,
        "wall_minutes": minutes,
        "complete": run_finished(run_dir, budget),
        "censored": passed is None,
        "frames_to_top": float(budget if passed is None else passed),
        "tasks_to_top": tasks_to_top,
        "stage_switch_frame": switch,
        "task_level": level.tolist(),
        **option_record(run_dir, switch, frames),
    }


def option_record(run_dir: Path, switch: int | None, frames: int) -> dict[str, Any]:
    """How the options behaved once free, from the training logs (empty for a flat method):

    - ``collapse_after_switch``: frames from the stage switch to the first batch from which on
      one and the same option runs more than :data:`COLLAPSED_SHARE` of the steps in every batch
      (the diagnostics' degenerate-usage threshold), counted to that batch's logged frame (the
      frame count after it); None if the options never switched or never stayed collapsed;
    - ``top_option_share_final`` / ``option_duration_final``: the largest option's share of the
      steps and the mean option duration (steps), averaged over the batches collected with the
      options free (after the switch) within the last :data:`FINAL_FRACTION` of the frames;
      None if there are none (the options never switched, or too late)."""
    usage = option_usage_rows(run_dir)
    if usage is None:
        return {}
    if switch is None:
        return dict.fromkeys(
            ("collapse_after_switch", "top_option_share_final", "option_duration_final")
        )
    steps, shares = usage
    top, dominant = shares.max(axis=0), shares.argmax(axis=0)
    free = steps > switch  # (the batch that switched was collected before it)
    collapsed = (top > COLLAPSED_SHARE) & (dominant == dominant[-1])
    spread = np.flatnonzero(free & ~collapsed)
    after = steps[free] if not spread.size else steps[spread[-1] + 1 :]
    final = free & (steps > (1 - FINAL_FRACTION) * frames)
    duration = scalar_rows(run_dir, "option_duration")
    final_duration = duration[np.isin(duration[:, 0], steps[final]), 1]
    return {
        "collapse_after_switch": int(after[0] - switch) if after.size else None,
        "top_option_share_final": float(top[final].mean()) if final.any() else None,
        "option_duration_final": float(final_duration.mean()) if final_duration.size else None,
    }


# ------------------------------------------------------------------------ per run, evaluated
def with_tight_level(levels: list[dict[str, Any]], radius: float) -> list[dict[str, Any]]:
    """The curriculum table with one more level: the last level's goals, reach radius
    ``radius``."""
    return [*levels, {**levels[-1], "goal_radius": radius}]


def two_phase_spearman(trace: Trace) -> float:
    """Spearman's rho between the distance to the goal and the applied K_f over every step and
    snake of ``trace``; NaN when either never varies."""
    rho, kf = trace.rho.ravel(), trace.kf_applied.ravel()
    if np.ptp(kf) == 0 or np.ptp(rho) == 0:
        return float("nan")
    return float(spearmanr(rho, kf).statistic)


def kf_usage(kf: np.ndarray) -> dict[str, float]:
    """Share of the steps at each K_f value (at most :data:`MAX_DISCRETE_KF` distinct values),
    else in each :data:`KF_BINS` bin, keyed ``"lo-hi"``."""
    values, counts = np.unique(np.round(kf, 4), return_counts=True)
    if len(values) <= MAX_DISCRETE_KF:
        return {f"{v:g}": float(c / kf.size) for v, c in zip(values, counts, strict=True)}
    counts, edges = np.histogram(kf, bins=KF_BINS)
    return {
        f"{lo:g}-{hi:g}": float(c / kf.size)
        for lo, hi, c in zip(edges[:-1], edges[1:], counts, strict=True)
    }


def kf_profile(trace: Trace) -> list[float]:
    """Mean applied K_f per :data:`DISTANCE_BINS` bin of the distance to the goal (NaN where
    empty)."""
    rho, kf = trace.rho.ravel(), trace.kf_applied.ravel()
    index = np.digitize(rho, DISTANCE_BINS) - 1
    out = []
    for i in range(len(DISTANCE_BINS) - 1):
        inside = kf[index == i]
        out.append(float(inside.mean()) if inside.size else float("nan"))
    return out


def evaluate_run(checkpoint: Path, steps: int, rhythm_steps: int) -> dict[str, Any]:
    """The evaluated numbers of one run's checkpoint (module docstring)."""
    torch.set_num_threads(1)
    state = load_checkpoint(checkpoint, CHECKPOINT_POLICY_SECTIONS)
    levels = OmegaConf.to_container(OmegaConf.create(state["config"]).env.factory.curriculum)[
        "levels"
    ]
    top = len(levels) - 1
    overrides = {
        "num_envs": EVAL_SNAKES,
        "factory": {
            "max_steps": 100_000,
            "domain_randomization": {"enabled": False, "ranges": {}},
            "curriculum": {
                "levels": with_tight_level(levels, TIGHT_RADIUS),
                "check_ordering": False,
            },
        },
    }
    env, policy, _ = load_run(checkpoint, overrides, seed=EVAL_SEED)
    try:
        fixed_goals = FixedGoals(steps=steps, seed=EVAL_SEED)
        at_top = fixed_goals.level_trace(env, policy, top)
        tight = tracking_metrics(fixed_goals.level_trace(env, policy, top + 1))
    finally:
        env.close()
    top_metrics = tracking_metrics(at_top)
    env, policy, _ = load_run(checkpoint, single_snake(rhythm_steps), seed=EVAL_SEED)
    try:
        base = goal_env(env)
        period = cpg_period(base.sim.drive.params, base.sim.config.cpg_dt)
        env.set_seed(EVAL_SEED)
        with base.task.tracking.hold_level(top):
            trace, signals = record(env, policy, rhythm_steps)
        rhythm = run_metrics(
            trace, signals, period, base.sim.config.link_length, min(NPERSEG, rhythm_steps)
        )
    finally:
        env.close()
    return {
        "checkpoint_frames": int(state["counters"]["frames"]),
        "success_top": top_metrics["success_rate"],
        "time_to_goal_top_s": top_metrics["mean_time_to_goal_s"],
        "speed_mps": top_metrics["speed_mps"],
        "tasks_top": top_metrics["tasks"],
        "success_tight": tight["success_rate"],
        "tasks_tight": tight["tasks"],
        "two_phase_spearman": two_phase_spearman(at_top),
        "kf_usage": kf_usage(at_top.kf_applied.ravel()),
        "kf_by_distance": kf_profile(at_top),
        "body_wave_hz": rhythm["body_wave_hz"],
        "cpg_hz": rhythm["cpg_frequency_at_kf_hz"],
        "rhythm_kf_mean": rhythm["kf_mean"],
    }


def cached_evaluation(run_dir: Path, steps: int, rhythm_steps: int) -> dict[str, Any]:
    """:func:`evaluate_run` of ``run_dir``'s last checkpoint, cached in ``study_eval.json``."""
    checkpoint = run_dir / "checkpoints" / "last.pt"
    frames = int(load_checkpoint(checkpoint, ())["counters"]["frames"])
    cache = run_dir / "study_eval.json"
    if cache.exists():
        cached = json.loads(cache.read_text())
        if cached.get("checkpoint_frames") == frames and cached.get("eval_steps") == steps:
            return cached
    result = evaluate_run(checkpoint, steps, rhythm_steps) | {"eval_steps": steps}
    write_json(cache, result)
    return json.loads(cache.read_text())


# ------------------------------------------------------------------------------------- report
def seed_of(run_dir: Path) -> int:
    """The seed of a ``.../seed=<s>`` run directory."""
    return int(run_dir.name.removeprefix("seed="))


def summarize_method(
    runs: dict[int, dict[str, Any]], method: Method, budget: int
) -> dict[str, Any]:
    """The ``metrics.json`` entry of one method over its runs that reached the budget."""
    done = {s: r for s, r in runs.items() if r["complete"]}
    seeds = sorted(done)

    def stat(key: str) -> dict[str, Any]:
        per_seed = [done[s][key] for s in seeds]
        finite = [v for v in per_seed if v is not None and np.isfinite(v)]
        return mean_interval(finite) | {"per_seed": per_seed, "defined_seeds": len(finite)}

    out: dict[str, Any] = {
        "label": method.label,
        "overrides": [*method.overrides, *CALIBRATION],
        "seeds": len(seeds),
        "seed_ids": seeds,
        "frames": budget,
        "frames_to_top": stat("frames_to_top"),
        "tasks_to_top": stat("tasks_to_top"),
        "censored_seeds": [s for s in seeds if done[s]["censored"]],
        "success_top": stat("success_top"),
        "success_tight": stat("success_tight"),
        "time_to_goal_top_s": stat("time_to_goal_top_s"),
        "speed_mps": stat("speed_mps"),
        "two_phase_spearman": stat("two_phase_spearman"),
        "kf_usage": [done[s]["kf_usage"] for s in seeds],
        "body_wave_hz": stat("body_wave_hz"),
        "cpg_hz": stat("cpg_hz"),
        "wall_minutes": [done[s]["wall_minutes"] for s in seeds],
        "incomplete": [
            {"seed": s, "frames": r["frames"], "frames_to_top": r["frames_to_top"]}
            for s, r in sorted(runs.items())
            if not r["complete"]
        ],
    }
    if method.options:
        out["stage_switch_frames"] = [done[s]["stage_switch_frame"] for s in seeds]
        out["collapse_after_switch"] = [done[s].get("collapse_after_switch") for s in seeds]
        out["top_option_share_final"] = stat("top_option_share_final")
        out["option_duration_final"] = stat("option_duration_final")
    return out


def collect(
    root: Path, out: Path, budget: int, steps: int, rhythm_steps: int
) -> dict[str, dict[int, Any]]:
    """Every run of the protocol's seeds, from ``root/<method>/seed=<s>`` (or its copy parked
    in ``out``) or the records kept in ``out``.

    A run directory gives its training record, and once it reached the budget its evaluation;
    that finished run's record is then (re)written into the records. A kept record stands for
    a run whose directory is gone or has not caught up with it (an earlier session's result on
    a fresh machine), so a report counts every finished run it ever saw, and one written after
    ``run`` parked its unfinished runs is reproduced by a report of ``out`` alone."""
    records = RunRecords(out / RECORDS)
    kept = records.load()
    for name in sorted(set(kept) - set(METHODS)):
        print(f"skipping the records of {name}: not a method of the study ({list(METHODS)})")
    found: dict[str, dict[int, Any]] = {}
    for name in METHODS:
        dirs = {seed_of(d): d for d in run_directories(root, out, f"{name}/seed=*")}
        for seed in sorted(set(dirs) | set(kept.get(name, {}))):
            if seed not in SEEDS:
                print(f"skipping {name} seed {seed}: the protocol's seeds are {list(SEEDS)}")
                continue
            record = kept.get(name, {}).get(seed)
            if record is not None:
                record["complete"] = record["frames"] >= budget
            if seed in dirs:
                run = training_record(dirs[seed], budget)
                if run["complete"]:
                    print(f"evaluating {dirs[seed]}", flush=True)
                    run |= cached_evaluation(dirs[seed], steps, rhythm_steps)
                    record = records.save(name, seed, run)
                elif record is None or not record["complete"]:
                    record = run
                else:
                    print(f"{dirs[seed]} is behind its record; reporting the record", flush=True)
            found.setdefault(name, {})[seed] = record
    return found


def plot(found: dict[str, dict[int, Any]], metrics: dict[str, Any], budget: int, path: Path):
    """(a) frames to the top level per seed, (b) success at the top level and the tight radius,
    (c) K_f against the distance to the goal, (d) the curriculum level during training."""
    names = list(metrics)
    colors = {name: f"C{i}" for i, name in enumerate(METHODS)}
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    ax = axes[0, 0]
    for i, name in enumerate(names):
        for run in found[name].values():
            if run["complete"]:
                face = "none" if run["censored"] else colors[name]
                ax.plot(run["frames_to_top"], i, "o", mfc=face, mec=colors[name], ms=7)
        m = metrics[name]["frames_to_top"]
        if m["mean"] is not None and np.isfinite(m["mean"]):
            ax.errorbar(
                m["mean"],
                i - 0.25,
                xerr=[[m["mean"] - m["ci_low"]], [m["ci_high"] - m["mean"]]],
                fmt="s",
                color="k",
                capsize=3,
                ms=4,
            )
    ax.axvline(budget, color="grey", ls=":", lw=1)
    ax.set_xlim(0, 1.05 * budget)
    ax.set_ylim(-0.6, len(names) - 0.4)
    ax.set_yticks(range(len(names)), [metrics[n]["label"] for n in names], fontsize=8)
    ax.set(
        xlabel="frames to the top level (hollow: never passed, at the budget)",
        title="(a) data efficiency: seeds, mean and 95% CI",
    )
    ax = axes[0, 1]
    shown: list[float] = []  # every seed's value: the axis starts a little below the lowest
    for j, (key, label) in enumerate(
        (("success_top", "top level (0.175 m)"), ("success_tight", f"tight ({TIGHT_RADIUS} m)"))
    ):
        for i, name in enumerate(names):
            m = metrics[name][key]
            x = i + (j - 0.5) * 0.4  # the seeds at x, their mean and interval just right of it
            ys = [v for v in m["per_seed"] if v is not None]
            shown += ys
            ax.plot(
                [x] * len(ys),
                ys,
                "o",
                color=f"C{j}",
                alpha=0.7,
                ms=6,
                zorder=3,
                label=label if i == 0 else None,
            )
            if m["mean"] is not None and np.isfinite(m["mean"]):
                ax.errorbar(
                    x + 0.1,
                    m["mean"],
                    yerr=[[m["mean"] - m["ci_low"]], [m["ci_high"] - m["mean"]]],
                    fmt="s",
                    color="k",
                    capsize=3,
                    ms=4,
                )
    ax.set_xticks(range(len(names)), [metrics[n]["label"] for n in names], fontsize=8)
    plt.setp(ax.get_xticklabels(), rotation=20, ha="right", rotation_mode="anchor")
    ax.set_xlim(-0.5, len(names) - 0.5)
    floor = max(0.0, np.floor(20 * min(shown)) / 20 - 0.05) if shown else 0.0
    ax.set(
        ylabel=f"fixed-goal success rate (axis from {floor:.2f})",
        ylim=(floor, 1.01),
        title="(b) precision: success per seed, mean and 95% CI",
    )
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    centres = (DISTANCE_BINS[:-1] + DISTANCE_BINS[1:]) / 2
    for name in names:
        runs = [r for r in found[name].values() if r["complete"] and "kf_by_distance" in r]
        for k, run in enumerate(runs):
            constant = len(run["kf_usage"]) == 1  # (dashed: K_f never varied in this run)
            ax.plot(
                centres,
                np.asarray(run["kf_by_distance"], dtype=float),
                "--" if constant else ".-",
                color=colors[name],
                alpha=0.6,
                label=metrics[name]["label"] if k == 0 else None,
            )
    _note_records_only(ax, found, "kf_by_distance")
    if ax.lines:
        ax.legend(fontsize=8)
    ax.set(
        xlabel="distance to the goal rho_g (m)",
        ylabel="mean K_f applied (dashed: constant)",
        ylim=(KF_BINS[0], KF_BINS[-1] + 0.01),
        title="(c) two-phase? K_f against distance (top level, one line per seed)",
    )
    ax = axes[1, 1]
    for name in names:
        for k, run in enumerate(found[name].values()):
            level = np.asarray(run.get("task_level", []))
            if len(level):
                ax.plot(
                    level[:, 0],
                    level[:, 1],
                    color=colors[name],
                    alpha=0.5,
                    lw=1,
                    label=metrics[name]["label"] if k == 0 else None,
                )
    _note_records_only(ax, found, "task_level")
    ax.set(
        xlabel="frames",
        ylabel="curriculum level",
        xlim=(0, budget),
        title="(d) curriculum level during training (one line per seed)",
    )
    ax.legend(fontsize=8)
    thousands = FuncFormatter(lambda x, _: f"{x / 1000:.0f}k")
    for ax in (axes[0, 0], axes[1, 1]):
        ax.xaxis.set_major_formatter(thousands)
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    save_figure(fig, path)


def _note_records_only(ax: plt.Axes, found: dict[str, dict[int, Any]], key: str) -> None:
    """One legend entry naming the finished seeds ``ax`` cannot draw: runs known only by a
    summary record without ``key`` (their directories did not outlive their session)."""
    missing = {
        name: [s for s, r in runs.items() if r["complete"] and key not in r]
        for name, runs in found.items()
    }
    listed = [f"{name} {_seed_list(seeds)}" for name, seeds in missing.items() if seeds]
    if listed:
        lines = [", ".join(listed[i : i + 2]) for i in range(0, len(listed), 2)]
        label = "not drawn (summary records only):\n" + "\n".join(lines)
        ax.plot([], [], ls=":", color="0.5", label=label)


def _seed_list(seeds: list[int]) -> str:
    """``0-4`` for a run of consecutive seeds, else ``0, 2, 3``."""
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def table(metrics: dict[str, Any]) -> str:
    """The headline numbers as a markdown table, one row per method."""

    def cell(m: dict[str, Any], fmt: str) -> str:
        """Mean [interval], and how many seeds it rests on when some are undefined."""
        if m["mean"] is None or not np.isfinite(m["mean"]):
            return "-"
        text = f"{m['mean']:{fmt}} [{m['ci_low']:{fmt}}, {m['ci_high']:{fmt}}]"
        if len(m["per_seed"]) > m["defined_seeds"]:
            text += f" ({m['defined_seeds']} of {len(m['per_seed'])} seeds)"
        return text

    lines = [
        "| method | seeds | frames to top | censored | success top | success tight "
        "| speed m/s | Spearman(rho, K_f) | body wave / CPG Hz | incomplete (seed: frames) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in metrics.values():
        short = ", ".join(f"{r['seed']}: {r['frames']}" for r in m["incomplete"]) or "-"
        wave = cell(m["body_wave_hz"], ".2f")
        cpg = cell(m["cpg_hz"], ".2f")
        lines.append(
            f"| {m['label']} | {m['seeds']} | {cell(m['frames_to_top'], '.0f')} "
            f"| {len(m['censored_seeds'])} | {cell(m['success_top'], '.2f')} "
            f"| {cell(m['success_tight'], '.2f')} | {cell(m['speed_mps'], '.3f')} "
            f"| {cell(m['two_phase_spearman'], '.2f')} | {wave} / {cpg} | {short} |"
        )
    options = {name: m for name, m in metrics.items() if "stage_switch_frames" in m}
    if options:
        lines += [
            "",
            "| method | stage switch (frames) | collapsed to one option after (frames) "
            "| largest option's share, final | option duration, final (steps) |",
            "|---|---|---|---|---|",
        ]
        for m in options.values():
            switch = ", ".join("-" if f is None else str(f) for f in m["stage_switch_frames"])
            collapse = ", ".join("-" if f is None else str(f) for f in m["collapse_after_switch"])
            lines.append(
                f"| {m['label']} | {switch or '-'} | {collapse or '-'} "
                f"| {cell(m['top_option_share_final'], '.2f')} "
                f"| {cell(m['option_duration_final'], '.0f')} |"
            )
    return "\n".join(lines) + "\n"


def _interval(m: dict[str, Any], key: str) -> tuple[float, float] | None:
    """``(ci_low, ci_high)`` of ``m[key]``, None where undefined."""
    low, high = m[key]["ci_low"], m[key]["ci_high"]
    if low is None or high is None or not (np.isfinite(low) and np.isfinite(high)):
        return None
    return float(low), float(high)


def verdicts(metrics: dict[str, Any], seeds_needed: int = len(SEEDS)) -> dict[str, Any]:
    """The protocol's decision rules (``docs/options_study.md``, fixed before the runs), applied
    to each option arm of :data:`VERDICT_ARMS` against its flat baselines:

    - ``options_help``: the arm's frames-to-top interval lies below every baseline's (its high
      end under their low ends) **or** its tight-radius success interval lies above every
      baseline's;
    - ``two_phase``: the arm's Spearman(rho_g, K_f) interval lies above 0; a seed whose K_f
      never varied (the Spearman is then undefined) is not two-phase, so the verdict is then
      ``"not reproduced"`` whatever the other seeds show.

    ``options_help`` is ``"pending"`` until the arm and each baseline have ``seeds_needed``
    complete seeds, each with a value of both metrics; ``two_phase`` until the arm alone has
    them. Otherwise ``"yes"`` or ``"not reproduced"``, with the intervals it was decided on."""
    out: dict[str, Any] = {}
    for arm, baselines in VERDICT_ARMS.items():
        names = (arm, *baselines)
        seeds = {n: metrics[n]["seeds"] if n in metrics else 0 for n in names}
        entry: dict[str, Any] = {"baselines": list(baselines), "seeds": seeds}
        if seeds[arm] < seeds_needed:
            out[arm] = entry | {"options_help": "pending", "two_phase": "pending"}
            continue
        m = metrics[arm]
        spearman = _interval(m, "two_phase_spearman")
        two_phase = _every_seed_defined(m, "two_phase_spearman") and spearman is not None
        entry |= {
            "two_phase": "yes" if two_phase and spearman[0] > 0 else "not reproduced",
            "intervals": {"two_phase_spearman": spearman},
        }
        ready = all(
            seeds[n] >= seeds_needed
            and _every_seed_defined(metrics[n], "frames_to_top")
            and _every_seed_defined(metrics[n], "success_tight")
            for n in names
        )
        if not ready:
            out[arm] = entry | {"options_help": "pending"}
            continue
        base = [metrics[b] for b in baselines]
        own_frames, own_tight = _interval(m, "frames_to_top"), _interval(m, "success_tight")
        faster = all(own_frames[1] < _interval(b, "frames_to_top")[0] for b in base)
        precise = all(own_tight[0] > _interval(b, "success_tight")[1] for b in base)
        entry["intervals"] |= {
            n: {
                "frames_to_top": _interval(metrics[n], "frames_to_top"),
                "success_tight": _interval(metrics[n], "success_tight"),
            }
            for n in names
        }
        out[arm] = entry | {
            "faster": faster,
            "more_precise": precise,
            "options_help": "yes" if faster or precise else "not reproduced",
        }
    return out


def _every_seed_defined(m: dict[str, Any], key: str) -> bool:
    """Whether every seed of ``m`` has a finite ``key`` (and so its interval is defined)."""
    per_seed = m[key]["per_seed"]
    return bool(per_seed) and all(v is not None and np.isfinite(v) for v in per_seed)


def verdict_lines(found: dict[str, Any]) -> str:
    """The verdicts as markdown lines under the table."""
    lines = ["", "Decision rules (docs/options_study.md):", ""]
    for arm, v in found.items():
        seeds = ", ".join(f"{n} {k}" for n, k in v["seeds"].items())
        lines.append(
            f"- `{arm}` vs {', '.join(f'`{b}`' for b in v['baselines'])}: options help: "
            f"**{v['options_help']}**; two-phase: **{v['two_phase']}** (complete seeds: {seeds})"
        )
    return "\n".join(lines) + "\n"


def report(root: Path, out: Path, budget: int, steps: int, rhythm_steps: int) -> dict[str, Any]:
    """Read and evaluate the runs under ``root`` (with the records kept in ``out/runs``); write
    ``metrics.json``, ``table.md``, ``options_study.png`` and the finished runs' records into
    ``out``."""
    found = collect(root, out, budget, steps, rhythm_steps)
    if not found:
        raise SystemExit(
            f"no runs under {root} (expected {root}/<method>/seed=<s>) nor records under "
            f"{out / RECORDS}"
        )
    metrics = {name: summarize_method(runs, METHODS[name], budget) for name, runs in found.items()}
    decided = verdicts(metrics)
    plot(found, metrics, budget, out / "options_study.png")
    write_metrics(
        out / "metrics.json",
        {
            "protocol": "docs/options_study.md",
            "frames": budget,
            "tight_radius_m": TIGHT_RADIUS,
            "eval_steps_per_level": steps,
            "methods": metrics,
            "verdicts": decided,
            "source": source_revision(),
        },
    )
    text = table(metrics) + verdict_lines(decided)
    (out / "table.md").write_text(text)
    print(text, end="")
    return metrics


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = study_parser("options_study.py", __doc__, FRAMES, SEEDS)
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(MAIN))
    parser.add_argument("--xi-sweep", action="store_true", help=f"also PPOC with xi in {XI_SWEEP}")
    parser.add_argument(
        "--quick", action="store_true", help="smoke test: PPOC, seed 0, 4096 frames, short eval"
    )
    args = parse_study_args(parser, argv)
    steps, rhythm_steps, extra = EVAL_STEPS, RHYTHM_STEPS, ()
    jobs = [(name, s) for s in args.seeds for name in args.methods]
    if args.xi_sweep:
        jobs += [(f"ppoc_until_xi{xi}", s) for s in XI_SEEDS for xi in XI_SWEEP]
    frames, root = args.frames, args.root or Path("outputs") / "options_study"
    if args.quick:
        jobs, frames, extra = [("ppoc_until", 0)], QUICK_FRAMES, QUICK_OVERRIDES
        steps = rhythm_steps = QUICK_EVAL_STEPS
        root = args.root or Path(tempfile.mkdtemp(prefix="options_study_"))
    out = args.out or root
    queue = [train_job(root, name, s, frames, extra) for name, s in jobs]
    failed = run_study(args.mode, queue, root, out, args.jobs, args.max_minutes, "study_job.log")
    if args.mode == "park":
        return {}
    metrics = report(root, out, frames, steps, rhythm_steps)
    if args.mode == "run":
        settle_parked(queue, root, out)
    print(f"wrote {out / 'options_study.png'}, {out / 'metrics.json'}, {out / 'table.md'}")
    if failed:
        names = ", ".join(str(j.run_dir) for j in failed)
        raise SystemExit(f"{len(failed)} jobs failed (see study_job.log in each): {names}")
    return metrics


if __name__ == "__main__":
    main()
