"""Shared helpers of the multi-run studies in ``examples/`` (``benchmark_mujoco.py``,
``options_study.py``): a queue of resumable ``optionrl-train`` jobs run a few at a time, the
scalar logs those runs leave, and the bootstrap interval over seeds.

A :class:`TrainJob` is one run directory and the overrides of its ``optionrl-train`` command,
which always carry ``resume=auto`` so that re-issuing a study continues its unfinished runs.
:func:`run_queue` starts at most ``workers`` jobs at once, skips the finished runs, starts a job
only once the runs it waits for are complete (a transfer run after its source), bounds the whole
invocation by ``max_minutes`` (a job starting later gets what is left, and none starts with
less than :data:`MIN_JOB_MINUTES`), and on SIGINT / SIGTERM starts nothing more and waits for
the running jobs, which stop after their current iteration with a checkpoint.

A run directory (checkpoints, logs) need not outlive the machine it ran on; a study's result
must, and so must a run cut short by the end of a session. Beside the report (``--out``,
committed with it): :class:`RunRecords` keeps one small JSON record per finished run
(``runs/<method>/seed=<s>.json``), so that a report on a fresh machine still counts the runs of
earlier sessions and ``run`` does not train them again (:func:`unrecorded`); and
:class:`ParkedRuns` keeps a copy of each run directory a later session still needs
(``unfinished/<method>/seed=<s>``: its checkpoint, logs and config, about 1 MB): an unfinished
run, which the next ``run`` puts back before it resumes, and a finished one not recorded yet.
A run counts as finished when its logs and its last checkpoint reached the frame budget
(:func:`run_finished`); every record and copy is written whole or not at all.
"""

from __future__ import annotations

import argparse
import functools
import json
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from _common import FigureScriptParser, write_json

from optionrl.train.checkpoint import load_checkpoint
from optionrl.train.loggers import read_csv_scalar

RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
MIN_JOB_MINUTES = 2.0  # a job is not started with less time left than this
RECORDS = "runs"  # <out>/runs/<method>/seed=<s>.json: the finished runs' records
PARKED = "unfinished"  # <out>/unfinished/<method>/seed=<s>/: the unfinished runs' copies


def study_parser(prog: str, doc: str, frames: int, seeds: Sequence[int]) -> argparse.ArgumentParser:
    """The command line every study shares: ``run | report``, ``--root``, ``--out``,
    ``--frames``, ``--seeds``, ``--jobs`` and ``--max-minutes`` (the module docstring ``doc``
    is the help); parse with :func:`parse_study_args`."""
    parser = FigureScriptParser(
        prog=prog,
        description=doc.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(doc.splitlines()[1:]),
    )
    parser.add_argument(
        "mode",
        choices=("run", "report", "park"),
        help="run: restore parked runs, train, report, park the unfinished ones; report: only "
        "the report; park: only park the unfinished runs of --root into --out",
    )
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


def option_usage_rows(run_dir: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """``(frames, shares)`` of the ``option_usage/<k>`` logs of ``run_dir`` (one row per batch,
    logged together): each batch's logged frame count and the ``(n_options, batches)`` share of
    its steps that each option ran; None for a flat run, which logs no option usage."""
    usage_dir = run_dir / "logs" / "optionrl" / "scalars" / "option_usage"
    options = sorted(int(path.stem) for path in usage_dir.glob("*.csv"))
    if not options:
        return None
    rows = np.array([scalar_rows(run_dir, f"option_usage/{k}") for k in options])
    return rows[0, :, 0], rows[:, :, 1]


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
class RunRecords:
    """The records of a study's finished runs, one JSON file per run:
    ``directory/<method>/seed=<s>.json`` (non-finite floats stored as null)."""

    directory: Path

    def path(self, method: str, seed: int) -> Path:
        return self.directory / method / f"seed={seed}.json"

    def save(self, method: str, seed: int, record: dict[str, Any]) -> dict[str, Any]:
        """Write ``record`` and return it as read back (what a later report will see)."""
        path = self.path(method, seed)
        write_json(path, record)
        return json.loads(path.read_text())

    def load(self) -> dict[str, dict[int, dict[str, Any]]]:
        """``{method: {seed: record}}`` of every record kept (``method`` the record's folder
        relative to :attr:`directory`, e.g. ``ppoc`` or ``Hopper-v5/ppo``)."""
        found: dict[str, dict[int, dict[str, Any]]] = {}
        for path in sorted(self.directory.glob("**/seed=*.json")):
            method = path.parent.relative_to(self.directory).as_posix()
            seed = int(path.stem.removeprefix("seed="))
            found.setdefault(method, {})[seed] = json.loads(path.read_text())
        return found


def run_key(run_dir: Path, root: Path) -> tuple[str, int]:
    """``(method, seed)`` of the run directory ``root/<method>/seed=<s>`` (``method`` may hold a
    slash: ``Hopper-v5/ppo``)."""
    method = run_dir.parent.relative_to(root).as_posix()
    return method, int(run_dir.name.removeprefix("seed="))


def unrecorded(jobs: Sequence[TrainJob], root: Path, records: RunRecords) -> list[TrainJob]:
    """``jobs`` without those whose run ``records`` keeps as finished (it reached the job's
    frames): a fresh machine does not train an earlier session's runs again."""
    kept = records.load()
    pending = []
    for job in jobs:
        method, seed = run_key(job.run_dir, root)
        record = kept.get(method, {}).get(seed)
        if record is not None and record["frames"] >= job.frames:
            print(f"skip {job.run_dir}: recorded finished in {records.path(method, seed)}")
        else:
            pending.append(job)
    return pending


def checkpoint_frames(run_dir: Path) -> int:
    """Frames of ``run_dir``'s last checkpoint (``checkpoints/last.pt``; 0 without one)."""
    path = run_dir / "checkpoints" / "last.pt"
    try:
        stat = path.stat()
    except FileNotFoundError:
        return 0
    return _checkpoint_frames(path, stat.st_ino, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=512)
def _checkpoint_frames(path: Path, inode: int, mtime_ns: int, size: int) -> int:
    """The checkpoint's frame counter; the file's identity is in the key, so a rewritten
    checkpoint is read again (the trainer replaces ``last.pt`` by renaming a new file)."""
    return int(load_checkpoint(path, ("counters",))["counters"]["frames"])


def run_finished(run_dir: Path, frames: int) -> bool:
    """Whether the run reached ``frames`` in its logs **and** in its last checkpoint. The
    trainer logs a batch before it checkpoints, so a run stopped between the two has logs
    ahead of its checkpoint: its resume redoes those batches, and an evaluation of its
    checkpoint would see an earlier policy."""
    return logged_progress(run_dir)[0] >= frames and checkpoint_frames(run_dir) >= frames


def _staged(target: Path, stage: str) -> Path:
    """``target``'s sibling ``.<stage>-<name>`` (hidden: no ``seed=*`` pattern matches it)."""
    return target.with_name(f".{stage}-{target.name}")


def replace_directory(source: Path, target: Path, ignore: Any = None) -> None:
    """Make ``target`` a copy of ``source`` (``shutil.copytree``'s ``ignore``) so that a kill at
    any instant loses neither: the copy is built beside ``target`` and renamed into place, and
    the old ``target`` is set aside (``.old-<name>``) only between two renames, where
    :func:`recover_directory` finds it."""
    partial, old = _staged(target, "partial"), _staged(target, "old")
    recover_directory(target)
    if partial.exists():
        shutil.rmtree(partial)  # an earlier copy cut short
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(source, partial, ignore=ignore)
    if target.exists():
        target.rename(old)
    partial.rename(target)
    shutil.rmtree(old, ignore_errors=True)


def recover_directory(target: Path) -> None:
    """Undo what a kill inside :func:`replace_directory` left: the set-aside old copy goes back
    to ``target`` if the new one never arrived, and is deleted if it did."""
    old = _staged(target, "old")
    if old.is_dir():
        if target.exists():
            shutil.rmtree(old)
        else:
            old.rename(target)


@dataclass(frozen=True)
class ParkedRuns:
    """Copies of run directories that must outlive the machine: ``directory`` mirrors
    ``root`` (``directory/<method>/seed=<s>``), without videos. The checkpoint is what a resume
    (or a report's evaluation) needs; it carries the logger's history too, and the logs let a
    report show the run's progress. Every copy and restore replaces its target whole
    (:func:`replace_directory`)."""

    directory: Path
    root: Path

    def copy_of(self, job: TrainJob) -> Path:
        return self.directory / job.run_dir.relative_to(self.root)

    def restore(self, jobs: Sequence[TrainJob]) -> list[Path]:
        """Put back the parked copy of each job whose run directory is missing; a run directory
        that exists is never replaced (a parked copy ahead of it is named, to be moved by hand).
        Returns the restored directories."""
        restored = []
        for job in jobs:
            copy = self.copy_of(job)
            recover_directory(copy)
            if not copy.is_dir():
                continue
            if not job.run_dir.exists():
                replace_directory(copy, job.run_dir)
                restored.append(job.run_dir)
                print(f"restored {job.run_dir} ({logged_progress(job.run_dir)[0]} frames)")
            elif _progress(copy) > _progress(job.run_dir):
                print(
                    f"{copy} is ahead of {job.run_dir} but was not restored over it: move "
                    f"{job.run_dir} away to continue from the parked copy"
                )
        return restored

    def park(self, jobs: Sequence[TrainJob], records: RunRecords) -> list[Path]:
        """Copy each run with a checkpoint that a later session still needs: an unfinished
        run, a finished run that ``records`` does not hold yet (the report that records it has
        not run: a stop signal, ``park``, a failed report) and a finished run an unfinished job
        waits for (a transfer's source: its checkpoint is that job's start). A copy further
        along than its run directory is kept, not replaced (named). The copies of the other
        finished runs (recorded, not waited for) are dropped. Returns the parked copies."""
        kept = records.load()
        waited_for = {src.run_dir for job in jobs if not job.complete() for src in job.after}
        parked = []
        for job in jobs:
            copy = self.copy_of(job)
            recover_directory(copy)
            if not (job.run_dir / "checkpoints" / "last.pt").is_file():
                continue  # nothing to resume or evaluate from: keep any older copy
            method, seed = run_key(job.run_dir, self.root)
            record = kept.get(method, {}).get(seed)
            recorded = record is not None and record["frames"] >= job.frames
            if job.complete() and recorded and job.run_dir not in waited_for:
                shutil.rmtree(copy, ignore_errors=True)
                continue
            if copy.is_dir() and _progress(copy) > _progress(job.run_dir):
                print(
                    f"kept {copy} ({_progress(copy)[0]} frames checkpointed): it is ahead of "
                    f"{job.run_dir} ({_progress(job.run_dir)[0]}), which was not parked over it"
                )
                continue
            replace_directory(job.run_dir, copy, ignore=shutil.ignore_patterns("videos"))
            parked.append(copy)
            print(f"parked {job.run_dir} ({logged_progress(copy)[0]} frames) in {copy}")
        return parked


def _progress(run_dir: Path) -> tuple[int, int]:
    """How far a run directory is: frames of its checkpoint, then of its logs."""
    return checkpoint_frames(run_dir), logged_progress(run_dir)[0]


def run_directories(root: Path, out: Path, pattern: str) -> list[Path]:
    """The run directories matching ``pattern`` under ``root``, and the parked copies under
    ``out``'s :data:`PARKED` of the runs ``root`` lacks (an unfinished run of an earlier
    session, reported from its copy), sorted. A copy a kill left set aside is recovered first
    (:func:`recover_directory`)."""
    found = {d.relative_to(root): d for d in root.glob(pattern) if d.is_dir()}
    parked = out / PARKED
    head, _, tail = pattern.rpartition("/")
    for old in parked.glob(f"{head}/.old-{tail}" if head else f".old-{tail}"):
        recover_directory(old.with_name(old.name.removeprefix(".old-")))
    for d in parked.glob(pattern):
        if d.is_dir():
            found.setdefault(d.relative_to(parked), d)
    return [found[k] for k in sorted(found)]


@dataclass(frozen=True)
class TrainJob:
    """One resumable training run: its directory, its ``optionrl-train`` overrides (which name
    that directory and carry ``resume=auto``), its frame budget, and the runs that must reach
    theirs before it may start (``after``: e.g. the source of a transfer run)."""

    run_dir: Path
    overrides: tuple[str, ...]
    frames: int
    after: tuple[TrainJob, ...] = ()

    def command(self, max_minutes: float | None) -> list[str]:
        """The overrides, bounded by ``max_minutes`` of wall clock if given."""
        budget = [] if max_minutes is None else [f"max_minutes={max_minutes:.1f}"]
        return [*self.overrides, *budget]

    def complete(self) -> bool:
        """Whether the run reached its frame budget (:func:`run_finished`)."""
        return run_finished(self.run_dir, self.frames)

    def ready(self) -> bool:
        """Whether every run it waits for is complete."""
        return all(job.complete() for job in self.after)


def run_study(
    mode: str,
    queue: Sequence[TrainJob],
    root: Path,
    out: Path,
    workers: int,
    max_minutes: float | None,
    log_name: str,
) -> list[TrainJob]:
    """The ``run`` and ``park`` modes of a study (``report`` does nothing here); returns the
    failed jobs. ``run``: the parked copies restored, :func:`run_queue` of the queue without the
    runs recorded finished in ``out``, then (also after a stop signal) the unfinished runs
    parked in ``out``. ``park``: only the parking."""
    parked, records = ParkedRuns(out / PARKED, root), RunRecords(out / RECORDS)
    if mode == "park":
        parked.park(queue, records)
        return []
    if mode != "run":
        return []
    parked.restore(queue)
    pending = unrecorded(queue, root, records)
    print(f"{len(pending)} jobs under {root}, {workers} at a time")
    try:
        return run_queue(pending, workers, max_minutes, log_name)
    finally:
        parked.park(queue, records)


def settle_parked(queue: Sequence[TrainJob], root: Path, out: Path) -> list[Path]:
    """After a report has recorded the finished runs: park once more, which drops the copies
    :func:`run_study` kept of runs finished but not yet recorded then (:meth:`ParkedRuns.park`).
    Returns the copies still parked."""
    return ParkedRuns(out / PARKED, root).park(queue, RunRecords(out / RECORDS))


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
    workers: int,
    max_minutes: float | None = None,
    log_name: str = "job.log",
) -> list[TrainJob]:
    """Launch, ``workers`` at a time, the jobs not finished (:meth:`TrainJob.complete`),
    each as soon as a slot is free and the runs it waits for are complete (the first such job in
    ``jobs`` order); return the failed ones. A job left waiting on a run that did not complete
    (failed, or cut short by the time bound) is not started and is named. See the module
    docstring for the time bound and the stop signals; raises SystemExit after a stop signal,
    saying how to continue."""
    pending = [j for j in jobs if not j.complete()]
    for job in jobs:
        if job not in pending:
            print(f"skip {job.run_dir}: reached {job.frames} frames")
    total = len(pending)
    stopping = threading.Event()
    deadline = None if max_minutes is None else time.monotonic() + 60 * max_minutes

    def stop(signum: int, frame: Any) -> None:
        stopping.set()

    def minutes_left() -> float | None:
        return None if deadline is None else (deadline - time.monotonic()) / 60

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    failed: list[TrainJob] = []
    running: dict[Future[int], TrainJob] = {}
    finished = 0
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            while pending or running:
                left = minutes_left()
                while len(running) < workers and not stopping.is_set():
                    if left is not None and left < MIN_JOB_MINUTES:
                        break
                    job = next((j for j in pending if j.ready()), None)
                    if job is None:
                        break
                    pending.remove(job)
                    running[pool.submit(launch, job, job.command(left), log_name)] = job
                if not running:
                    break
                done, _ = wait(running, timeout=1.0, return_when=FIRST_COMPLETED)
                for future in done:
                    job, code = running.pop(future), future.result()
                    finished += 1
                    frames, minutes = logged_progress(job.run_dir)
                    speed = frames / (60 * minutes) if minutes > 0 else float("nan")
                    print(
                        f"[{finished}/{total}] {job.run_dir}: exit {code}, {frames} frames, "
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
    waiting = [j for j in pending if not j.ready()]
    if len(pending) > len(waiting):
        print(f"{len(pending) - len(waiting)} jobs not started: the time bound ran out; re-issue")
    for job in waiting:
        needs = ", ".join(str(j.run_dir) for j in job.after if not j.complete())
        print(f"not started {job.run_dir}: it waits for {needs} to reach its frame budget")
    return failed
