"""Shared helpers of the multi-run studies in ``examples/`` (``benchmark_mujoco.py``,
``options_study.py``): a queue of resumable ``optionrl-train`` jobs run a few at a time, the
scalar logs those runs leave, and the bootstrap interval over seeds.

A :class:`TrainJob` is one run directory and the overrides of its ``optionrl-train`` command,
which always carry ``resume=auto`` so that re-issuing a study continues its unfinished runs.
:func:`run_queue` starts at most ``workers`` jobs at once, skips the runs whose logs already
reached the frame budget, bounds the whole invocation by ``max_minutes`` (a job starting later
gets what is left, and none starts with less than :data:`MIN_JOB_MINUTES`), and on SIGINT /
SIGTERM starts nothing more and waits for the running jobs, which stop after their current
iteration with a checkpoint.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from optionrl.train.loggers import read_csv_scalar

RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
MIN_JOB_MINUTES = 2.0  # a job is not started with less time left than this


def study_parser(prog: str, doc: str, frames: int, seeds: Sequence[int]) -> argparse.ArgumentParser:
    """The command line every study shares: ``run | report``, ``--root``, ``--out``,
    ``--frames``, ``--seeds``, ``--jobs`` and ``--max-minutes`` (the module docstring ``doc``
    is the help); parse with :func:`parse_study_args`."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description=doc.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(doc.splitlines()[1:]),
    )
    parser.add_argument("mode", choices=("run", "report"))
    parser.add_argument("--root", type=Path, help="runs directory (--quick: a new tmp dir)")
    parser.add_argument("--out", type=Path, help="report directory (default: --root)")
    parser.add_argument("--frames", type=int, default=frames, help="frame budget per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(seeds))
    parser.add_argument("--jobs", type=int, default=2, help="jobs at once (2 cores: 2)")
    parser.add_argument(
        "--max-minutes", type=float, help="wall-clock bound of this invocation (all its jobs)"
    )
    return parser


def parse_study_args(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """Parse ``argv`` with a :func:`study_parser`; ``--jobs`` must be >= 1."""
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    return args


def bootstrap_ci(
    values: np.ndarray | Sequence[float],
    confidence: float = 0.95,
    resamples: int = RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values``: the ``(1 - confidence) / 2``
    and ``(1 + confidence) / 2`` quantiles of the means of ``resamples`` resamples drawn with
    replacement (RNG seeded with ``seed``, so the interval is reproducible)."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"need a non-empty 1-d array of values, got shape {values.shape}")
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, size=(resamples, values.size))].mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(means, [tail, 100 - tail])
    return float(low), float(high)


def mean_interval(values: Sequence[float]) -> dict[str, float]:
    """``{"mean", "ci_low", "ci_high"}`` of the finite ``values`` (NaN for none)."""
    finite = [float(v) for v in values if np.isfinite(v)]
    if not finite:
        return {"mean": float("nan"), "ci_low": float("nan"), "ci_high": float("nan")}
    low, high = bootstrap_ci(finite)
    return {"mean": float(np.mean(finite)), "ci_low": low, "ci_high": high}


def scalar_rows(run_dir: Path, name: str) -> np.ndarray:
    """The ``(n, 2)`` rows ``[frames, value]`` of a csv scalar of ``run_dir`` (empty if it was
    never logged); refuses logs whose frame counts do not increase (rows of an earlier attempt
    appended to)."""
    try:
        data = read_csv_scalar(run_dir, name).reshape(-1, 2)
    except FileNotFoundError:
        return np.empty((0, 2))
    if np.any(np.diff(data[:, 0]) <= 0):
        raise SystemExit(
            f"{run_dir}: the {name} log's frame counts do not increase; it holds the rows of "
            "more than one attempt (a run started fresh over old logs). Move the run away and "
            "re-run it."
        )
    return data


def logged_progress(run_dir: Path) -> tuple[int, float]:
    """``(frames, training wall minutes)`` of the last logged batch of ``run_dir`` (0, 0.0
    before the first); the minutes sum over resumed invocations."""
    wall = scalar_rows(run_dir, "wall_time_min")
    return (int(wall[-1, 0]), float(wall[-1, 1])) if len(wall) else (0, 0.0)


def first_frame_at_least(rows: np.ndarray, value: float) -> int | None:
    """Frames of the first row whose value is >= ``value`` (None if none is)."""
    hit = np.flatnonzero(rows[:, 1] >= value) if len(rows) else np.empty(0, dtype=int)
    return int(rows[hit[0], 0]) if hit.size else None


@dataclass(frozen=True)
class TrainJob:
    """One resumable training run: its directory and its ``optionrl-train`` overrides (which
    name that directory and carry ``resume=auto``)."""

    run_dir: Path
    overrides: tuple[str, ...]

    def command(self, max_minutes: float | None) -> list[str]:
        """The overrides, bounded by ``max_minutes`` of wall clock if given."""
        budget = [] if max_minutes is None else [f"max_minutes={max_minutes:.1f}"]
        return [*self.overrides, *budget]


def run_dir_override(run_dir: Path) -> str:
    """``run_dir=`` quoted for Hydra, which would read the ``=`` of ``seed=<s>`` otherwise."""
    return f"run_dir='{run_dir}'"


def launch(job: TrainJob, overrides: list[str], log_name: str) -> int:
    """Run one job's ``optionrl-train`` to its end, its output appended to
    ``<run_dir>/<log_name>``; returns the exit code."""
    job.run_dir.mkdir(parents=True, exist_ok=True)
    with (job.run_dir / log_name).open("a") as log:
        log.write(f"$ optionrl-train {shlex.join(overrides)}\n")
        log.flush()
        command = [sys.executable, "-m", "optionrl.apps.train", *overrides]
        return subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, check=False).returncode


def run_queue(
    jobs: Sequence[TrainJob],
    frames: int,
    workers: int,
    max_minutes: float | None = None,
    log_name: str = "job.log",
) -> list[TrainJob]:
    """Launch, in order and ``workers`` at a time, the jobs whose logs have not reached
    ``frames``; return the failed ones (see the module docstring for the time bound and the
    stop signals). Raises SystemExit after a stop signal, saying how to continue."""
    todo = [j for j in jobs if logged_progress(j.run_dir)[0] < frames]
    for job in jobs:
        if job not in todo:
            print(f"skip {job.run_dir}: reached {frames} frames")
    stopping = threading.Event()
    deadline = None if max_minutes is None else time.monotonic() + 60 * max_minutes

    def stop(signum: int, frame: Any) -> None:
        stopping.set()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}

    def one(job: TrainJob) -> tuple[TrainJob, int | None]:
        left = None if deadline is None else (deadline - time.monotonic()) / 60
        if stopping.is_set() or (left is not None and left < MIN_JOB_MINUTES):
            return job, None  # not started
        return job, launch(job, job.command(left), log_name)

    failed, skipped = [], 0
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(one, job) for job in todo]
            for n, future in enumerate(as_completed(futures), start=1):
                job, code = future.result()
                if code is None:
                    skipped += 1
                    continue
                done, minutes = logged_progress(job.run_dir)
                speed = done / (60 * minutes) if minutes > 0 else float("nan")
                print(
                    f"[{n}/{len(todo)}] {job.run_dir}: exit {code}, {done} frames, "
                    f"{minutes:.1f} min, {speed:.0f} frames/s",
                    flush=True,
                )
                if code != 0:
                    failed.append(job)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if stopping.is_set():
        raise SystemExit(
            "interrupted: the running jobs stopped after their current iteration with a "
            "checkpoint; re-issue the same command to continue"
        )
    if skipped:
        print(f"{skipped} jobs not started: the time bound ran out; re-issue to continue")
    return failed
