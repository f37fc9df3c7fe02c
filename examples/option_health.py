"""The option-health study (docs/option_health.md): which remedy keeps PPOC's options alive and
extended, judged by rules fixed before the runs.

Each arm is ``experiment=mujoco_ppoc`` (the MuJoCo benchmark's base config, compiled) with a few
overrides (:data:`ARMS`); each run lives in ``<root>/<task>/<arm>/seed=<s>`` and is resumable,
so re-issuing the command continues the unfinished runs (``examples/_runs.py``: two at a time,
``--max-minutes``, records and parked copies kept in ``--out``). Stages:

- ``screen``: every arm on HalfCheetah-v5 and Walker2d-v5, seeds 0 and 1, 300k frames;
- ``confirm``: ``--arms`` on the same tasks, seeds 0-2, 1M frames;
- ``ablation``: the PPOC-on-HalfCheetah ablations (:data:`ABLATIONS`), seeds 0-2, 1M frames.

The report (``report``, and after ``run``) writes into ``--out/<stage>/``:

- ``metrics.json``: per task and arm ``seeds``, ``final_return``, ``effective_options`` and
  ``mean_duration`` (each ``mean``, ``ci_low``, ``ci_high`` over the seeds: 95% bootstrap),
  ``second_share`` per seed, ``healthy_seeds``, ``collapsed_share`` and ``dithering_share``
  (fractions of the seeds), the PPO reference at the same budget and the ``verdict`` of the
  stage's rule, and per stage the arms the rule selects;
- ``table.md`` (also printed) and ``health_curves.png``: per task, the training return, the
  effective number of options and the mean option duration over the frames, per arm.

A seed's numbers are those of the batches logged in its last 10% of frames (shares: the mean of
the batches'; duration: pooled, all steps over all executions). The PPO reference is PPO's
three recorded seeds of docs/benchmarks.md (``docs/figures/benchmarks/runs``), their final
return over the last 10% of the same budget.

    python examples/option_health.py run --stage screen --jobs 2 --max-minutes 120 \\
        --root outputs/option_health --out docs/figures/option_health
    python examples/option_health.py report --stage screen --root outputs/option_health \\
        --out docs/figures/option_health
    python examples/option_health.py run --quick   # one seed, 4096 frames, two arms, no compile
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from _common import save_figure, write_metrics
from _runs import (
    RECORDS,
    RunRecords,
    TrainJob,
    mean_interval,
    parse_study_args,
    run_dir_override,
    run_study,
    settle_parked,
    study_parser,
)
from benchmark_mujoco import (
    FULL_OVERRIDES,
    QUICK_OVERRIDES,
    Run,
    collect,
    draw_runs,
)

from optionrl.train.diagnostics import COLLAPSED_SHARE, DITHERING_DURATION

#: docs/option_health.md: a seed is alive with two options each above this share of the steps
ALIVE_SHARE = 0.10
#: ... and extended when its executions last at least this many steps (pooled)
EXTENDED_DURATION = 5.0
BENCHMARK_RECORDS = Path(__file__).resolve().parents[1] / "docs" / "figures" / "benchmarks"


def _entropy_schedule(budget: int) -> tuple[str, ...]:
    half = budget // 2
    return (
        "algo.coefficient_schedule={option_entropy_coeff: "
        f"{{start: 0.1, end: 0.01, frames: {half}}}}}",
    )


#: arm -> its overrides for a budget (docs/option_health.md, "Arms")
ARMS: dict[str, Callable[[int], tuple[str, ...]]] = {
    "ppoc": lambda budget: (),
    "delib_0.1": lambda budget: ("algo.deliberation_cost=0.1",),
    "delib_1": lambda budget: ("algo.deliberation_cost=1.0",),
    "entropy": _entropy_schedule,
    "balance": lambda budget: ("+algo.loss.option_balance_coeff=0.1",),
    "term_lr": lambda budget: ("algo.termination_lr=5e-7",),
    "combo": lambda budget: (
        "algo.deliberation_cost=0.1",
        *_entropy_schedule(budget),
        "+algo.loss.option_balance_coeff=0.1",
    ),
    # added 2026-12-22 (docs/option_health.md, "Changes to the protocol")
    "deoc": lambda budget: ("algo.diversity_bonus=0.1",),
    "tdeoc": lambda budget: ("+algo.loss.termination_objective=diversity",),
    # added 2026-12-25 (docs/option_health.md, "Changes to the protocol"): optionrl's own
    # termination-rate penalty, alone and with the usage balance
    "rate": lambda budget: ("+algo.loss.termination_rate_coeff=1.0",),
    "rate_balance": lambda budget: (
        "+algo.loss.termination_rate_coeff=1.0",
        "+algo.loss.option_balance_coeff=0.1",
    ),
}
#: the PPOC-on-HalfCheetah ablations (docs/option_health.md)
ABLATIONS: dict[str, Callable[[int], tuple[str, ...]]] = {
    "ppoc": ARMS["ppoc"],
    "ppoc_k1": lambda budget: ("algo.n_options=1",),
    "ppoc_no_term": lambda budget: (
        "stage.stages=[{name: no_termination, termination_enabled: false, "
        "train: [intra_option_policy, option_policy, critic]}]",
    ),
    "ppoc_no_option_entropy": lambda budget: ("algo.loss.option_entropy_coeff=0",),
}


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage of the study: its tasks, arms, seeds and frame budget."""

    tasks: tuple[str, ...]
    arms: dict[str, Callable[[int], tuple[str, ...]]]
    seeds: tuple[int, ...]
    frames: int


STAGES = {
    "screen": Stage(("HalfCheetah-v5", "Walker2d-v5"), ARMS, (0, 1), 300_000),
    "confirm": Stage(("HalfCheetah-v5", "Walker2d-v5"), ARMS, (0, 1, 2), 1_000_000),
    "ablation": Stage(("HalfCheetah-v5",), ABLATIONS, (0, 1, 2), 1_000_000),
}
QUICK = Stage(("HalfCheetah-v5",), {k: ARMS[k] for k in ("ppoc", "combo")}, (0,), 4096)


def study_jobs(root: Path, stage: Stage, extra: tuple[str, ...]) -> list[TrainJob]:
    """Every run of ``stage``, seed-major, each ``root/<task>/<arm>/seed=<s>``."""
    jobs = []
    for seed in stage.seeds:
        for task in stage.tasks:
            for arm, overrides in stage.arms.items():
                run_dir = root / task / arm / f"seed={seed}"
                command = (
                    "experiment=mujoco_ppoc",
                    f"env.factory.env_name={task}",
                    *overrides(stage.frames),
                    f"seed={seed}",
                    f"total_frames={stage.frames}",
                    run_dir_override(run_dir),
                    "resume=auto",
                    "progress_bar=false",
                    *extra,
                )
                jobs.append(TrainJob(run_dir, command, stage.frames))
    return jobs


# ---------------------------------------------------------------------------- the rules
def at_budget(run: Run, budget: int) -> Run:
    """``run`` as a run of ``budget`` frames would have ended: at its first logged batch at or
    past ``budget`` (a run stops after the batch that reaches its budget)."""
    logged = run.returns[:, 0]
    stop = logged[logged >= budget].min() if (logged >= budget).any() else run.frames
    returns = run.returns[logged <= stop]
    options = {name: rows[rows[:, 0] <= stop] for name, rows in run.options.items()}
    frames = int(min(run.frames, stop))
    return dataclasses.replace(run, frames=frames, returns=returns, options=options)


def seed_health(run: Run) -> dict[str, float | bool]:
    """One seed's health over its last :data:`FINAL_FRACTION` of frames and its verdicts."""
    rows = run.options
    empty = np.empty((0, 2))
    second = run.final(rows.get("second_share", empty))
    top = run.final(rows.get("top_share", empty))
    duration = run.final_per_event(rows.get("duration", empty))
    entropy = rows.get("usage_entropy", empty)
    effective = run.final(np.column_stack([entropy[:, 0], np.exp(entropy[:, 1])]))
    alive, extended = bool(second >= ALIVE_SHARE), bool(duration >= EXTENDED_DURATION)
    return {
        "final_return": run.final_return(),
        "second_share": second,
        "top_share": top,
        "effective_options": effective,
        "mean_duration": duration,
        "alive": alive,
        "extended": extended,
        "healthy": alive and extended,
        "collapsed": bool(top > COLLAPSED_SHARE),
        "dithering": bool(duration < DITHERING_DURATION),
    }


def ppo_reference(task: str, budget: int, records: Path = BENCHMARK_RECORDS) -> dict[str, float]:
    """PPO's final return at ``budget`` frames over its recorded seeds (mean, 95% interval)."""
    kept = RunRecords(records / RECORDS).load().get(f"{task}/ppo", {})
    finals = [at_budget(Run.from_record(s, r), budget).final_return() for s, r in kept.items()]
    return mean_interval(finals) | {"seeds": len(finals)}


def judge(arm: dict[str, Any], reference: dict[str, float]) -> str:
    """The verdict of docs/option_health.md's rules S / T on one task: every seed healthy and
    the mean final return not below the lower end of PPO's interval."""
    if not arm["seeds"]:
        return "no complete seed"
    healthy = arm["healthy_seeds"] == arm["seeds"]
    returns = arm["final_return"]["mean"] >= reference["ci_low"]
    if healthy and returns:
        return "passes"
    reasons = [f"{arm['healthy_seeds']} of {arm['seeds']} seeds healthy"] if not healthy else []
    if not returns:
        reasons.append(
            f"return {arm['final_return']['mean']:.0f} below PPO's {reference['ci_low']:.0f}"
        )
    return "fails: " + "; ".join(reasons)


def summarize_arm(runs: list[Run], budget: int, reference: dict[str, float]) -> dict[str, Any]:
    done = [r for r in runs if r.complete(budget)]
    health = [seed_health(r) for r in done]

    def column(name: str) -> list[Any]:
        return [h[name] for h in health]

    count = len(done)
    summary = {
        "seeds": count,
        "seed_ids": [r.seed for r in done],
        "final_return": mean_interval(column("final_return")),
        "effective_options": mean_interval(column("effective_options")),
        "mean_duration": mean_interval(column("mean_duration")),
        "per_seed": health,
        "healthy_seeds": sum(column("healthy")),
        "collapsed_share": sum(column("collapsed")) / count if count else float("nan"),
        "dithering_share": sum(column("dithering")) / count if count else float("nan"),
        "incomplete": [{"seed": r.seed, "frames": r.frames} for r in runs if r not in done],
    }
    return summary | {"verdict": judge(summary, reference)}


def select(metrics: dict[str, dict[str, Any]], tasks: tuple[str, ...]) -> dict[str, Any]:
    """Rule S: the arms that pass on every task, ranked by their mean return relative to PPO's
    (top two); if none passes, the arm with the most healthy seeds, "best available"."""
    arms = set.intersection(*(set(metrics[t]["arms"]) for t in tasks)) if tasks else set()
    arms = {a for a in arms if all(metrics[t]["arms"][a]["seeds"] for t in tasks)}

    def relative(arm: str) -> float:
        return float(
            np.mean(
                [
                    metrics[t]["arms"][arm]["final_return"]["mean"]
                    / metrics[t]["ppo_reference"]["mean"]
                    for t in tasks
                ]
            )
        )

    passing = [a for a in arms if all(metrics[t]["arms"][a]["verdict"] == "passes" for t in tasks)]
    if passing:
        return {"selected": sorted(passing, key=relative, reverse=True)[:2], "label": "passes"}
    if not arms:
        return {"selected": [], "label": "no arm has a complete seed on every task"}
    best = max(
        sorted(arms),
        key=lambda a: (sum(metrics[t]["arms"][a]["healthy_seeds"] for t in tasks), relative(a)),
    )
    return {"selected": [best], "label": "no remedy keeps the options alive: best available"}


def table(metrics: dict[str, Any]) -> str:
    lines = [
        "| task | arm | seeds | final return (95% CI) | effective options | duration | healthy "
        "| collapsed | dithering | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task, entry in metrics["tasks"].items():
        ref = entry["ppo_reference"]
        lines.append(
            f"| {task} | PPO (recorded) | {ref['seeds']} | {ref['mean']:.0f} "
            f"[{ref['ci_low']:.0f}, {ref['ci_high']:.0f}] | - | - | - | - | - | - |"
        )
        for arm, m in entry["arms"].items():
            if not m["seeds"]:
                lines.append(f"| {task} | {arm} | 0 | - | - | - | - | - | - | {m['verdict']} |")
                continue
            r, e, d = m["final_return"], m["effective_options"], m["mean_duration"]
            lines.append(
                f"| {task} | {arm} | {m['seeds']} | {r['mean']:.0f} [{r['ci_low']:.0f}, "
                f"{r['ci_high']:.0f}] | {e['mean']:.2f} | {d['mean']:.1f} | "
                f"{m['healthy_seeds']}/{m['seeds']} | {m['collapsed_share']:.0%} | "
                f"{m['dithering_share']:.0%} | {m['verdict']} |"
            )
    return "\n".join(lines) + "\n"


def plot(found: dict[str, dict[str, list[Run]]], budget: int, path: Path) -> None:
    """Per task (column): the training return, the effective number of options and the mean
    option duration (log scale) over the frames, per arm (mean over complete seeds, 95% band)."""
    fig, axes = plt.subplots(3, len(found), figsize=(6 * len(found), 11), squeeze=False)

    def effective(run: Run) -> np.ndarray:
        rows = run.options.get("usage_entropy", np.empty((0, 2)))
        return np.column_stack([rows[:, 0], np.exp(rows[:, 1])])

    names = sorted({arm for arms in found.values() for arm in arms})
    colors = {arm: f"C{i}" for i, arm in enumerate(names)}
    for column, (task, arms) in enumerate(found.items()):
        draw_runs(axes[0, column], arms, budget, lambda run: run.returns, colors)
        draw_runs(axes[1, column], arms, budget, effective, colors)
        draw_runs(
            axes[2, column],
            arms,
            budget,
            lambda r: r.options.get("duration", np.empty((0, 2))),
            colors,
        )
        axes[0, column].set_title(task)
        axes[2, column].set_yscale("log")
        axes[2, column].axhline(EXTENDED_DURATION, color="grey", ls="--", lw=1)
        axes[2, column].set_xlabel("frames")
    axes[0, 0].set_ylabel("training episode return")
    axes[1, 0].set_ylabel("effective number of options, exp(H(usage))")
    axes[2, 0].set_ylabel("mean option duration (steps; dashed: 5)")
    save_figure(fig, path)


def report(root: Path, out: Path, name: str, stage: Stage) -> dict[str, Any]:
    """Read the stage's runs under ``root`` and its records in ``out``; write the report there
    (the module docstring says what it holds)."""
    found = collect(root, out, lambda task: stage.frames)
    found = {
        t: {a: runs for a, runs in arms.items() if a in stage.arms} for t, arms in found.items()
    }
    if not any(found.values()):
        raise SystemExit(f"no runs of stage {name} under {root} nor records under {out / RECORDS}")
    metrics: dict[str, Any] = {"stage": name, "frames": stage.frames, "tasks": {}}
    for task, arms in found.items():
        reference = ppo_reference(task, stage.frames)
        metrics["tasks"][task] = {
            "ppo_reference": reference,
            "arms": {
                arm: summarize_arm(runs, stage.frames, reference) for arm, runs in arms.items()
            },
        }
    metrics["selection"] = select(metrics["tasks"], tuple(t for t in stage.tasks if t in found))
    out.mkdir(parents=True, exist_ok=True)
    plot(found, stage.frames, out / "health_curves.png")
    write_metrics(out / "metrics.json", metrics)
    text = table(metrics)
    (out / "table.md").write_text(text)
    print(text, end="")
    print(f"selection: {metrics['selection']}")
    return metrics


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = study_parser("option_health.py", __doc__, 0, ())
    parser.add_argument("--stage", choices=sorted(STAGES), default="screen")
    parser.add_argument("--arms", nargs="+", help="confirm: the arms the screen selected")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="smoke test: HalfCheetah-v5, ppoc and combo, 4096 frames",
    )
    args = parse_study_args(parser, argv)
    name, stage = args.stage, STAGES[args.stage]
    if args.frames:
        stage = dataclasses.replace(stage, frames=args.frames)
    if args.seeds:
        stage = dataclasses.replace(stage, seeds=tuple(args.seeds))
    if args.arms:
        unknown = sorted(set(args.arms) - set(stage.arms))
        if unknown:
            raise SystemExit(f"--arms {unknown}: not arms of stage {name} ({sorted(stage.arms)})")
        stage = dataclasses.replace(stage, arms={a: stage.arms[a] for a in args.arms})
    extra = FULL_OVERRIDES
    if args.quick:
        name, stage, extra = "quick", QUICK, QUICK_OVERRIDES
    root = args.root or (
        Path(tempfile.mkdtemp(prefix="option_health_"))
        if args.quick
        else Path("outputs/option_health")
    )
    out = args.out or root
    queue = study_jobs(root / name, stage, extra)
    failed = run_study(
        args.mode,
        queue,
        root / name,
        out / name,
        args.jobs,
        args.max_minutes,
        "option_health_job.log",
    )
    if args.mode == "park":
        return {}
    metrics = report(root / name, out / name, name, stage)
    if args.mode == "run":
        settle_parked(queue, root / name, out / name)
    if failed:
        raise SystemExit(f"{len(failed)} jobs failed: {', '.join(str(j.run_dir) for j in failed)}")
    return metrics


if __name__ == "__main__":
    main()
