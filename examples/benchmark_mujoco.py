"""MuJoCo benchmark: flat PPO against the option algorithms on Gymnasium locomotion tasks.

``run`` trains ``experiment=mujoco_<algo>`` (PPO, PPOC, DAC, MOC; IOC with ``--with-ioc``; every
option algorithm with 2 options, otherwise PPO's settings) on HalfCheetah-v5, Hopper-v5 and
Walker2d-v5 for ``--seeds`` (default 0 1 2) and ``--frames`` (default 1M) frames. Each job is one
``optionrl-train`` process (at most ``--jobs`` at once) with ``resume=auto`` in the fixed run
directory ``--root/<task>/<algo>/seed=<s>``, so re-issuing the same command continues the
unfinished runs (a run whose logs reached ``--frames`` is skipped) and ``--max-minutes`` bounds
the whole invocation (``examples/_runs.py``). It ends with ``report``.

Then the transfer experiment (:data:`TRANSFERS`; ``--no-transfer`` skips it): once a seed's
HalfCheetah-v5 run of PPO, PPOC or DAC has its ``--frames``, the task changes to running
backward (the reward's forward weight becomes -1, ``+env.factory.forward_reward_weight=-1.0``)
and the run goes on for ``--transfer-frames`` (default 500k) as a new run started from its last
checkpoint (``init.checkpoint``: the learned weights, options included, and the observation and
reward statistics; a fresh optimiser), in ``--root/HalfCheetahBackward-v5/<algo>/seed=<s>``,
reported as a task of its own over its frames after the change.

``report`` reads every ``--root/<task>/<algo>/seed=<s>`` run and every run kept in
``--out/runs/<task>/<algo>/seed=<s>.json`` (each finished run's frames, wall minutes, logged
returns and option health, written by the report and committed with it: run directories need
not outlive their machine; a transfer run still needs its source's checkpoint) and writes into
``--out`` (default ``--root``):

- ``learning_curves.png``: one panel per task, one line per algorithm: the training episode
  return (``episode_return``, logged per batch in which episodes ended) averaged per seed in
  50 equal frame windows up to ``--frames``, then over the seeds, with the 95% bootstrap
  interval of that mean as a band; runs short of ``--frames`` are drawn one by one, dotted;
  below, the same for the most used option's share of the steps of the option algorithms;
- ``metrics.json``: ``{task: {algo: {...}}}`` over the runs that reached ``--frames``:
  ``seeds``, ``frames`` (the budget), ``final_return_mean`` with its 95% percentile bootstrap
  interval ``ci_low``/``ci_high`` (10,000 resamples of the seeds, fixed RNG seed),
  ``per_seed``, ``seed_ids``, ``wall_minutes`` and ``frames_per_s`` per seed, and for an option
  algorithm ``options``: per seed, each :data:`OPTION_HEALTH` statistic over the last 10% of
  the frames (the mean of the batches' values; pooled for the :data:`PER_EVENT` ones; null for
  a flat algorithm); ``complete`` is false if any run is short of ``--frames``,
  and those runs are listed apart under ``incomplete`` (each with its own frames,
  ``"complete": false``), never averaged in;
- ``table.md``: the same as a markdown table (also printed).

The final return of a seed is the mean of its logged ``episode_return`` values (each the mean
return of the training episodes that ended in one batch) over the last 10% of the seed's frames.
Wall minutes are the training wall clock summed over resumed invocations (``wall_time_min``,
without process start-up and env construction); frames/s is frames over that time.

    python examples/benchmark_mujoco.py run --root outputs/benchmarks/mujoco \
        --out docs/figures/benchmarks --max-minutes 170
    python examples/benchmark_mujoco.py report --root outputs/benchmarks/mujoco \
        --out docs/figures/benchmarks
    python examples/benchmark_mujoco.py run --quick   # Hopper-v5, PPO and PPOC, 4096 frames,
                                                      # then 2048 frames backward
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from _common import save_figure, write_metrics
from _runs import (
    RECORDS,
    RunRecords,
    TrainJob,
    bootstrap_ci,
    logged_progress,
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

from optionrl.train.diagnostics import COLLAPSED_SHARE, DITHERING_DURATION

TASKS = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5")
ALGOS = ("ppo", "ppoc", "dac", "moc")
WITH_IOC = (*ALGOS, "ioc")
LABELS = {"ppo": "PPO", "ppoc": "PPOC", "dac": "DAC", "moc": "MOC", "ioc": "IOC"}
COLORS = {algo: f"C{i}" for i, algo in enumerate(WITH_IOC)}  # one colour per algo in all panels
FRAMES = 1_000_000
FINAL_FRACTION = 0.1  # the final return averages the last 10% of a seed's frames
WINDOWS = 50  # frame windows of the learning curves
BACKWARD = ("+env.factory.forward_reward_weight=-1.0",)  # v5 locomotion: reward -x velocity
#: Per-batch health read off the logged rows with the library's thresholds (the same for runs
#: recorded before optionrl logged them): exp of the usage entropy; 1 where one option took over
#: COLLAPSED_SHARE of the steps; 1 where executions lasted under DITHERING_DURATION steps.
DERIVED_HEALTH = ("effective_options", "collapsed", "dithering")


def derived_health(options: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The :data:`DERIVED_HEALTH` rows ``[[frames, value], ...]`` of a run's option rows."""
    out = {}
    for name, source, value in (
        ("effective_options", "usage_entropy", np.exp),
        ("collapsed", "top_share", lambda v: (v > COLLAPSED_SHARE).astype(np.float64)),
        ("dithering", "duration", lambda v: (v < DITHERING_DURATION).astype(np.float64)),
    ):
        if source in options and len(options[source]):
            rows = options[source]
            out[name] = np.column_stack([rows[:, 0], value(rows[:, 1])])
    return out


#: The option health of an option run, per batch (optionrl.train.diagnostics): the largest
#: option's share of the steps, the mean option duration (steps per option execution) and run
#: length (steps per stretch of one option, terminations that re-pick it included), the usage
#: entropy in nats (ln 2 for two evenly used options), and the :data:`DERIVED_HEALTH` read off
#: them.
OPTION_HEALTH = ("top_share", "duration", "run_length", "usage_entropy", *DERIVED_HEALTH)
#: Statistics that are steps per event: over several batches they are pooled (all steps / all
#: events), not averaged, since a batch with one long option would outweigh the rest.
PER_EVENT = ("duration", "run_length")


@dataclass(frozen=True)
class Transfer:
    """A change of task: the runs of ``source`` go on from their last checkpoint
    (``init.checkpoint``: weights and normalisation statistics, a fresh optimiser) on the
    source env with ``overrides``, reported as the task ``name``."""

    name: str
    source: str
    overrides: tuple[str, ...]
    algos: tuple[str, ...]


#: The DAC paper's Cheetah (Run -> Backward) pair (Zhang & Whiteson 2019, Sec. 4.2; there on the
#: DeepMind Control Suite cheetah), here on Gymnasium's HalfCheetah-v5: rewarded for running
#: backward after FRAMES of running forward.
TRANSFERS = (
    Transfer("HalfCheetahBackward-v5", "HalfCheetah-v5", BACKWARD, ("ppo", "ppoc", "dac")),
)
TRANSFER_FRAMES = 500_000
# --quick: a smoke test of the whole path (a few minutes of CPU in total)
QUICK_TASKS = ("Hopper-v5",)
QUICK_ALGOS = ("ppo", "ppoc")
QUICK_SEEDS = (0,)
QUICK_FRAMES = 4096
QUICK_TRANSFERS = (Transfer("HopperBackward-v5", "Hopper-v5", BACKWARD, QUICK_ALGOS),)
QUICK_TRANSFER_FRAMES = 2048
TRANSFER_NAMES = {t.name for t in (*TRANSFERS, *QUICK_TRANSFERS)}
QUICK_OVERRIDES = ("collector.frames_per_batch=2048", "eval.episodes=1", "eval.max_steps=100")
# the full runs, compiled: 1.6x the eager loop's frames/s for PPO and PPOC alike (python -m
# benchmarks.gym_step --compile), the same runs up to rounding (docs/training.md, "Compiling")
FULL_OVERRIDES = ("compile=true",)


@dataclass(frozen=True)
class Run:
    """What the report needs of one seed's run: its logged frames, training wall minutes,
    ``episode_return`` rows ``[[frames, return], ...]`` and, for an option algorithm, the rows
    of each :data:`OPTION_HEALTH` statistic (empty for a flat run)."""

    seed: int
    frames: int
    wall_minutes: float
    returns: np.ndarray
    options: dict[str, np.ndarray] = field(default_factory=dict)

    def complete(self, budget: int) -> bool:
        """Whether the run reached the frame budget."""
        return self.frames >= budget

    def final(self, rows: np.ndarray) -> float:
        """Mean of the values of ``rows`` (``[[frames, value], ...]``) logged over the last
        :data:`FINAL_FRACTION` of the run's frames (NaN if none was)."""
        late = rows[rows[:, 0] > (1 - FINAL_FRACTION) * self.frames, 1]
        return float(late.mean()) if late.size else float("nan")

    def final_per_event(self, rows: np.ndarray) -> float:
        """Steps per event over the last :data:`FINAL_FRACTION` of the frames, from per-batch
        rows ``[[frames, steps per event], ...]``: all the steps over all the events, i.e. the
        harmonic mean of the rows' values, every batch of a run having the same number of steps
        (``collector.frames_per_batch``). NaN if none was logged."""
        late = rows[rows[:, 0] > (1 - FINAL_FRACTION) * self.frames, 1]
        return float(late.size / (1.0 / late).sum()) if late.size else float("nan")

    def final_return(self) -> float:
        """Mean logged episode return over the last :data:`FINAL_FRACTION` of the frames."""
        return self.final(self.returns)

    def final_options(self) -> dict[str, float]:
        """Each :data:`OPTION_HEALTH` statistic over the last :data:`FINAL_FRACTION` of the
        frames (empty for a flat run; NaN for one the run did not log)."""
        if not self.options:
            return {}
        rows = self.options | derived_health(self.options)
        empty = np.empty((0, 2))
        return {
            name: (self.final_per_event if name in PER_EVENT else self.final)(rows.get(name, empty))
            for name in OPTION_HEALTH
        }

    def frames_per_s(self) -> float:
        """Frames per second of training wall clock (NaN before the first batch)."""
        return self.frames / (60 * self.wall_minutes) if self.wall_minutes > 0 else float("nan")

    def record(self) -> dict[str, Any]:
        """What :class:`RunRecords` keeps of the run (:meth:`from_record` reads it back)."""
        return {
            "frames": self.frames,
            "wall_minutes": self.wall_minutes,
            "episode_return": self.returns.tolist(),
            "options": {name: rows.tolist() for name, rows in self.options.items()},
        }

    @classmethod
    def from_record(cls, seed: int, record: dict[str, Any]) -> Run:
        """The run kept as ``record`` (its directory gone; a record written before the option
        health was kept has none)."""

        def rows(values: list[list[float]]) -> np.ndarray:
            return np.asarray(values, dtype=np.float64).reshape(-1, 2)

        options = {name: rows(v) for name, v in record.get("options", {}).items()}
        frames, minutes = int(record["frames"]), float(record["wall_minutes"])
        return cls(seed, frames, minutes, rows(record["episode_return"]), options)

    def summary(self) -> dict[str, Any]:
        """The per-seed numbers of an incomplete run."""
        return {
            "seed": self.seed,
            "frames": self.frames,
            "complete": False,
            "final_return": self.final_return(),
            "wall_minutes": self.wall_minutes,
            "frames_per_s": self.frames_per_s(),
            "options": self.final_options() or None,
        }


def option_health_rows(run_dir: Path) -> dict[str, np.ndarray]:
    """The per-batch :data:`OPTION_HEALTH` rows of ``run_dir`` (empty for a flat run)."""
    usage = option_usage_rows(run_dir)
    if usage is None:
        return {}
    frames, shares = usage
    ranked = np.sort(shares, axis=0)
    return {
        "top_share": np.column_stack([frames, ranked[-1]]),
        # the second most used option's share (examples/option_health.py: "alive")
        "second_share": np.column_stack([frames, ranked[-2] if len(ranked) > 1 else 0 * frames]),
        "duration": scalar_rows(run_dir, "option_duration"),
        "run_length": scalar_rows(run_dir, "option_run_length"),
        "usage_entropy": scalar_rows(run_dir, "option_usage_entropy"),
    }


def load_run(run_dir: Path) -> Run:
    """The run in ``run_dir`` (``.../seed=<s>``); a run with no logs yet has 0 frames."""
    frames, minutes = logged_progress(run_dir)
    returns = scalar_rows(run_dir, "episode_return")
    return Run(seed_of(run_dir), frames, minutes, returns, option_health_rows(run_dir))


def seed_of(run_dir: Path) -> int:
    """The seed of a ``.../seed=<s>`` run directory."""
    return int(run_dir.name.removeprefix("seed="))


def ordered(names: set[str], known: tuple[str, ...]) -> list[str]:
    """``names`` in the order of ``known``, unknown names after them, sorted."""
    return sorted(names, key=lambda n: (known.index(n) if n in known else len(known), n))


def collect(
    root: Path, out: Path, budget_of: Callable[[str], int]
) -> dict[str, dict[str, list[Run]]]:
    """Every ``root/<task>/<algo>/seed=<s>`` run (or its copy parked in ``out``) and every run
    kept in ``out``'s records, as ``{task: {algo: [runs by seed]}}``; ``budget_of(task)`` is a
    task's frame budget.

    A run finished in its directory (:func:`run_finished`: logs and checkpoint at its budget; a
    transfer starts from that checkpoint) is (re)recorded; a kept record stands for a run whose
    directory is gone or has not caught up with it (an earlier session's result on a fresh
    machine). The numbers come from the logs."""
    records = RunRecords(out / RECORDS)
    kept = records.load()
    dirs = {
        (d.parent.parent.name, d.parent.name, seed_of(d)): d
        for d in run_directories(root, out, "*/*/seed=*")
    }
    keys = set(dirs) | {(*m.split("/"), seed) for m, seeds in kept.items() for seed in seeds}
    found: dict[str, dict[str, dict[int, Run]]] = {}
    for task, algo, seed in keys:
        record = kept.get(f"{task}/{algo}", {}).get(seed)
        run = Run.from_record(seed, record) if record is not None else None
        if (task, algo, seed) in dirs:
            local = load_run(dirs[task, algo, seed])
            if run_finished(dirs[task, algo, seed], budget_of(task)):
                records.save(f"{task}/{algo}", seed, local.record())
                run = local
            elif run is None or run.frames < local.frames:
                run = local
        found.setdefault(task, {}).setdefault(algo, {})[seed] = run
    return {
        task: {
            algo: [found[task][algo][s] for s in sorted(found[task][algo])]
            for algo in ordered(set(found[task]), WITH_IOC)
        }
        for task in ordered(set(found), TASKS)
    }


def summarize(runs: list[Run], budget: int) -> dict[str, Any]:
    """The ``metrics.json`` entry of one (task, algo): complete seeds aggregated, incomplete
    ones listed apart."""
    done = [r for r in runs if r.complete(budget)]
    finals = [r.final_return() for r in done]
    health = [r.final_options() for r in done]
    names = OPTION_HEALTH if any(health) else ()
    low, high = bootstrap_ci(finals) if finals else (float("nan"), float("nan"))
    return {
        "seeds": len(done),
        "frames": budget,
        "complete": len(done) == len(runs),
        "final_return_mean": float(np.mean(finals)) if finals else float("nan"),
        "ci_low": low,
        "ci_high": high,
        "per_seed": finals,
        "seed_ids": [r.seed for r in done],
        "wall_minutes": [r.wall_minutes for r in done],
        "frames_per_s": [r.frames_per_s() for r in done],
        "options": {n: [h.get(n, float("nan")) for h in health] for n in names} or None,
        "incomplete": [r.summary() for r in runs if not r.complete(budget)],
    }


def windowed(returns: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of the returns logged in each frame window ``(edges[i], edges[i + 1]]`` (NaN where
    none)."""
    inside = returns[returns[:, 0] <= edges[-1]]
    index = np.searchsorted(edges, inside[:, 0], side="left") - 1
    sums = np.bincount(index, weights=inside[:, 1], minlength=len(edges) - 1)
    counts = np.bincount(index, minlength=len(edges) - 1)
    with np.errstate(invalid="ignore"):
        return sums / counts


def mean_band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per window (column) of ``curves`` (seeds x windows): the mean over the seeds with a
    value and its bootstrap interval (NaN where no seed has one)."""
    mean, low, high = (np.full(curves.shape[1], np.nan) for _ in range(3))
    for i, column in enumerate(curves.T):
        values = column[np.isfinite(column)]
        if values.size:
            mean[i] = values.mean()
            low[i], high[i] = bootstrap_ci(values)
    return mean, low, high


def draw_runs(
    ax: plt.Axes,
    algos: dict[str, list[Run]],
    budget: int,
    rows_of: Callable[[Run], np.ndarray],
    colors: dict[str, str] = COLORS,
) -> None:
    """On ``ax``, per algorithm, the mean over the complete seeds of ``rows_of(run)`` (rows
    ``[frames, value]``) averaged in :data:`WINDOWS` frame windows, with its 95% band;
    incomplete runs dotted, one by one. Runs whose rows are empty are left out; ``colors``
    maps each algorithm (or arm) to its colour."""
    edges = np.linspace(0, budget, WINDOWS + 1)
    centres = (edges[:-1] + edges[1:]) / 2
    for algo, runs in algos.items():
        color, label = colors.get(algo, "k"), LABELS.get(algo, algo)
        drawn = [r for r in runs if len(rows_of(r))]
        done = [r for r in drawn if r.complete(budget)]
        if done:
            mean, low, high = mean_band(np.stack([windowed(rows_of(r), edges) for r in done]))
            ok = np.isfinite(mean)
            ax.plot(centres[ok], mean[ok], ".-", color=color, label=f"{label} ({len(done)})")
            ax.fill_between(centres[ok], low[ok], high[ok], color=color, alpha=0.25)
        short = [r for r in drawn if not r.complete(budget)]
        for j, run in enumerate(short):
            curve = windowed(rows_of(run), edges)
            ok = np.isfinite(curve)
            name = f"{label}: {len(short)} incomplete" if j == 0 else None
            ax.plot(centres[ok], curve[ok], ".:", color=color, label=name)
    ax.set_xlim(0, budget)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # (a task with no option run yet has none below)
        ax.legend(fontsize=8)


def top_share_rows(run: Run) -> np.ndarray:
    """The most used option's share of each batch's steps (empty for a flat run)."""
    return run.options.get("top_share", np.empty((0, 2)))


def plot_curves(
    found: dict[str, dict[str, list[Run]]], budgets: dict[str, int], path: Path
) -> None:
    """One column per task: the mean training return over complete seeds with its 95% band
    per algorithm (incomplete runs dotted) and, below it when option runs are in, the most
    used option's share of the steps (1 = one option only, 0.5 = two used evenly).
    ``budgets``: each task's frame budget."""
    with_options = any(
        r.options for algos in found.values() for runs in algos.values() for r in runs
    )
    rows = 2 if with_options else 1
    fig, axes = plt.subplots(
        rows, len(found), figsize=(5 * len(found), 4 * rows), squeeze=False, sharex="col"
    )
    for column, (task, algos) in enumerate(found.items()):
        budget = budgets[task]
        draw_runs(axes[0, column], algos, budget, lambda run: run.returns)
        axes[0, column].set_title(task)
        if with_options:
            draw_runs(axes[1, column], algos, budget, top_share_rows)
            axes[1, column].set_ylim(0.45, 1.02)
        xlabel = "frames after the task change" if task in TRANSFER_NAMES else "frames"
        axes[-1, column].set_xlabel(xlabel)
    axes[0, 0].set_ylabel("training episode return (mean over seeds, 95% CI)")
    if with_options:
        axes[1, 0].set_ylabel("most used option's share of the steps")
    save_figure(fig, path)


def options_cell(options: dict[str, list[float]] | None) -> str:
    """The table's option health: the means over the seeds of the largest option's share of
    the steps, the effective number of options, the mean option duration and run length
    (steps) and the shares of collapsed and dithering batches, over the last
    :data:`FINAL_FRACTION` of the frames ("-" for a flat algorithm or no complete seed, and for
    a statistic no seed logged)."""
    if not options:
        return "-"

    def mean(name: str) -> float:
        values = np.asarray(options.get(name, []), dtype=np.float64)
        values = values[~np.isnan(values)]
        return float(values.mean()) if values.size else float("nan")

    top, effective, duration, run_length, collapsed, dithering = (
        mean(n)
        for n in (
            "top_share",
            "effective_options",
            "duration",
            "run_length",
            "collapsed",
            "dithering",
        )
    )
    runs = "-" if math.isnan(run_length) else f"{run_length:.1f}"
    return (
        f"{top:.2f} / {effective:.2f} / {duration:.1f} / {runs} / {collapsed:.0%} / {dithering:.0%}"
    )


def table(metrics: dict[str, dict[str, dict[str, Any]]]) -> str:
    """``metrics`` as a markdown table, one row per (task, algo)."""
    lines = [
        "| task | algo | complete seeds | final return (95% CI) | wall min / seed | frames/s "
        "| options: top share / effective / duration / run length / collapsed / dithering "
        "| incomplete runs (seed: frames) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task, algos in metrics.items():
        for algo, m in algos.items():
            short = ", ".join(f"{r['seed']}: {r['frames']}" for r in m["incomplete"]) or "-"
            if m["seeds"]:
                final = f"{m['final_return_mean']:.1f} [{m['ci_low']:.1f}, {m['ci_high']:.1f}]"
                wall = f"{np.mean(m['wall_minutes']):.1f}"
                speed = f"{np.mean(m['frames_per_s']):.0f}"
            else:
                final = wall = speed = "-"
            lines.append(
                f"| {task} | {LABELS.get(algo, algo)} | {m['seeds']} | {final} | {wall} | {speed} "
                f"| {options_cell(m['options'])} | {short} |"
            )
    return "\n".join(lines) + "\n"


def report(
    root: Path, out: Path, budget: int, budgets: dict[str, int] | None = None
) -> dict[str, dict[str, dict[str, Any]]]:
    """Read the runs under ``root`` (with the records kept in ``out/runs``); write
    ``learning_curves.png``, ``metrics.json``, ``table.md`` and the finished runs' records into
    ``out`` (the module docstring says what they hold). Runs are judged by
    ``budget`` frames, those of a task in ``budgets`` (a transfer) by its own."""
    found = collect(root, out, lambda task: (budgets or {}).get(task, budget))
    if not found:
        raise SystemExit(
            f"no runs under {root} (expected {root}/<task>/<algo>/seed=<s>) nor records under "
            f"{out / RECORDS}"
        )
    budgets = {task: (budgets or {}).get(task, budget) for task in found}
    metrics = {
        task: {algo: summarize(runs, budgets[task]) for algo, runs in algos.items()}
        for task, algos in found.items()
    }
    plot_curves(found, budgets, out / "learning_curves.png")
    write_metrics(out / "metrics.json", metrics)
    text = table(metrics)
    (out / "table.md").write_text(text)
    print(text, end="")
    return metrics


@dataclass(frozen=True)
class Job:
    """One training run of the benchmark: ``task`` for ``frames`` from scratch, or, with
    ``transfer``, the continuation of its source run (``transfer.source``, same algo and seed)
    on the changed task."""

    task: str
    algo: str
    seed: int
    frames: int
    transfer: Transfer | None = None

    def run_dir(self, root: Path) -> Path:
        """``root/<task>/<algo>/seed=<s>``: fixed, so a re-issued command finds the run."""
        return root / self.task / self.algo / f"seed={self.seed}"

    def train_job(
        self, root: Path, extra: tuple[str, ...], source: TrainJob | None = None
    ) -> TrainJob:
        """The resumable ``optionrl-train`` run of this job (a transfer: started from
        ``source``'s last checkpoint once ``source`` is complete)."""
        run_dir = self.run_dir(root)
        env_name, changed = self.task, ()
        if self.transfer is not None:
            if source is None:
                raise ValueError(f"the transfer job {run_dir} needs its source run")
            env_name = self.transfer.source
            checkpoint = source.run_dir / "checkpoints" / "last.pt"
            changed = (*self.transfer.overrides, f"init.checkpoint='{checkpoint}'")
        overrides = (
            f"experiment=mujoco_{self.algo}",
            f"env.factory.env_name={env_name}",
            *changed,
            f"seed={self.seed}",
            f"total_frames={self.frames}",
            run_dir_override(run_dir),
            "resume=auto",
            "progress_bar=false",
            *extra,
        )
        return TrainJob(run_dir, overrides, self.frames, () if source is None else (source,))


def benchmark_jobs(
    root: Path,
    tasks: tuple[str, ...],
    algos: tuple[str, ...],
    seeds: tuple[int, ...],
    frames: int,
    transfers: tuple[Transfer, ...],
    transfer_frames: int,
    extra: tuple[str, ...] = (),
) -> list[TrainJob]:
    """Every run, seed-major (each (task, algo) gets its first seed before any gets a second),
    each seed's transfer runs right after the runs they continue."""
    queue: list[TrainJob] = []
    for seed in seeds:
        sources = {}
        for task in tasks:
            for algo in algos:
                sources[task, algo] = Job(task, algo, seed, frames).train_job(root, extra)
                queue.append(sources[task, algo])
        for transfer in transfers:
            for algo in transfer.algos:
                if (transfer.source, algo) in sources:
                    job = Job(transfer.name, algo, seed, transfer_frames, transfer)
                    queue.append(job.train_job(root, extra, sources[transfer.source, algo]))
    return queue


def main(argv: list[str] | None = None) -> dict[str, dict[str, dict[str, Any]]]:
    parser = study_parser("benchmark_mujoco.py", __doc__, FRAMES, (0, 1, 2))
    parser.add_argument("--with-ioc", action="store_true", help="also run IOC")
    parser.add_argument(
        "--transfer-frames",
        type=int,
        default=TRANSFER_FRAMES,
        help="frame budget of each transfer run after the task change",
    )
    parser.add_argument("--no-transfer", action="store_true", help="skip the transfer runs")
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke test: {QUICK_TASKS[0]}, PPO and PPOC, 1 seed, {QUICK_FRAMES} frames, then "
        f"{QUICK_TRANSFER_FRAMES} backward (ignores --frames, --seeds, --with-ioc, "
        "--transfer-frames)",
    )
    args = parse_study_args(parser, argv)
    if args.quick:
        tasks, algos, seeds, frames = QUICK_TASKS, QUICK_ALGOS, QUICK_SEEDS, QUICK_FRAMES
        transfers, transfer_frames, extra = QUICK_TRANSFERS, QUICK_TRANSFER_FRAMES, QUICK_OVERRIDES
        root = args.root or Path(tempfile.mkdtemp(prefix="benchmark_mujoco_"))
    else:
        tasks, algos, seeds, frames = (
            TASKS,
            WITH_IOC if args.with_ioc else ALGOS,
            args.seeds,
            args.frames,
        )
        transfers, transfer_frames, extra = TRANSFERS, args.transfer_frames, FULL_OVERRIDES
        root = args.root or Path("outputs") / "benchmark_mujoco"
    out = args.out or root
    changes = () if args.no_transfer else transfers
    queue = benchmark_jobs(
        root, tasks, algos, tuple(seeds), frames, changes, transfer_frames, extra
    )
    failed = run_study(
        args.mode, queue, root, out, args.jobs, args.max_minutes, "benchmark_job.log"
    )
    if args.mode == "park":
        return {}
    budgets = {t.name: transfer_frames for t in transfers}
    metrics = report(root, out, frames, budgets)
    if args.mode == "run":
        settle_parked(queue, root, out)
    print(f"wrote {out / 'learning_curves.png'}, {out / 'metrics.json'}, {out / 'table.md'}")
    if failed:
        names = ", ".join(str(j.run_dir) for j in failed)
        raise SystemExit(f"{len(failed)} jobs failed (see benchmark_job.log in each): {names}")
    return metrics


if __name__ == "__main__":
    main()
