"""Fault injection: each fault a user or a machine can cause, against the real ``optionrl-train``
and ``optionrl-eval`` processes, with what the user sees and what survives.

Run: ``python -m benchmarks.faults [--json] [--only NAME ...] [--backend single|multi]``.

Each fault runs the tiny experiment (``conf/experiment/tiny.yaml``, Four Rooms, 64-frame
batches, a checkpoint every iteration) in a fresh directory, as separate processes, and reports
one row:

- ``fault``, ``exit_code`` (and ``expected_exit``), ``message``: the lines the process printed
  that name the problem (the first of them that holds the fault's expected words);
- ``traceback``: whether a Python traceback reached the user;
- ``checkpoint_loadable``: ``last.pt`` of the run loads with the safe loader (None where the
  fault happens before any run: nothing to keep);
- ``rows_duplicated`` / ``rows_lost``: over the csv log's ``frames_per_s`` series, steps that
  appear twice, and multiples of the batch size missing below the last logged step;
- ``clear``: all of: the expected exit code, the expected words in the message, no traceback,
  a loadable checkpoint where one is due, no csv row duplicated or lost.

Injected faults that need a hook inside the process (a full disk, a SIGKILL in the middle of a
checkpoint write) run the app through :func:`main_with_fault`, which wraps ``torch.save`` before
it starts the real entry point; nothing in optionrl knows about it.
``--json`` prints the table as one JSON object last: ``rows`` and ``all_clear``.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from tensordict import TensorDictBase
from torchrl.envs import EnvBase, Transform, TransformedEnv

REPO = Path(__file__).resolve().parents[1]
TINY = ["experiment=tiny", "eval.every=0"]
#: a long tiny run, for faults that strike a run in progress
LONG = [*TINY, "total_frames=64000"]
BATCH = 64  # the tiny experiment's collector.frames_per_batch
TIMEOUT_S = 180
SIGINT_EXIT = 128 + signal.SIGINT  # the documented exit code of a run stopped by SIGINT


@dataclass
class Row:
    fault: str
    exit_code: int | None
    expected_exit: int
    message: str
    traceback: bool
    checkpoint_loadable: bool | None
    rows_duplicated: int
    rows_lost: int
    clear: bool


def _env() -> dict[str, str]:
    path = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return {**os.environ, "PYTHONPATH": path, "HYDRA_FULL_ERROR": "0"}


def _app(name: str) -> list[str]:
    return [sys.executable, "-m", f"optionrl.apps.{name}"]


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        cmd, cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT_S, env=_env()
    )


def _start(cmd: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        cmd,
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
        start_new_session=True,  # its own process group: a stray signal never hits us
    )


def _wait_for(predicate: Callable[[], bool], timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError("the run made no progress in time")
        time.sleep(0.05)


def _iterations_logged(run_dir: Path) -> int:
    path = run_dir / "logs" / "optionrl" / "scalars" / "frames_per_s.csv"
    return len(path.read_text().splitlines()) if path.is_file() else 0


def _csv_health(run_dir: Path) -> tuple[int, int]:
    """(duplicated, lost) steps of the ``frames_per_s`` series."""
    path = run_dir / "logs" / "optionrl" / "scalars" / "frames_per_s.csv"
    if not path.is_file():
        return 0, 0
    steps = [int(float(line.split(",")[0])) for line in path.read_text().splitlines() if line]
    duplicated = len(steps) - len(set(steps))
    batch = min(steps, default=BATCH)  # the first batch's frames: one batch
    expected = set(range(batch, max(steps, default=0) + 1, batch))
    return duplicated, len(expected - set(steps))


def _loadable(run_dir: Path) -> bool:
    from optionrl.train.checkpoint import CheckpointError, load_checkpoint

    try:
        load_checkpoint(run_dir / "checkpoints" / "last.pt", ("model", "counters"))
    except CheckpointError:
        return False
    return True


def _message(output: str, expected: str) -> str:
    lines = [line.strip() for line in output.splitlines() if expected in line]
    return lines[0] if lines else output.strip().splitlines()[-1] if output.strip() else ""


def _row(
    fault: str,
    output: str,
    exit_code: int | None,
    expected_exit: int,
    expected: str,
    run_dir: Path | None,
) -> Row:
    traceback = "Traceback (most recent call last)" in output
    loadable = None if run_dir is None else _loadable(run_dir)
    duplicated, lost = (0, 0) if run_dir is None else _csv_health(run_dir)
    clear = (
        exit_code == expected_exit
        and expected in output
        and not traceback
        and loadable is not False
        and duplicated == lost == 0
    )
    return Row(
        fault,
        exit_code,
        expected_exit,
        _message(output, expected),
        traceback,
        loadable,
        duplicated,
        lost,
        clear,
    )


# ---------------------------------------------------------------------------- fixtures
class NaNAt(Transform):
    """Sets the last env's ``observation`` to NaN from batched step ``at`` (counting from 1)."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.steps = at, 0

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        self.steps += 1
        if self.steps >= self.at:
            next_tensordict.get("observation")[-1, 3] = float("nan")
        return next_tensordict


class NaNFromStep(TransformedEnv):
    """Four Rooms with :class:`NaNAt` (its class names the env in the message)."""


def make_nan_four_rooms(nan_at_step: int, batch_size: int, **kwargs) -> EnvBase:
    """Four Rooms (``env.factory``) whose last env returns a NaN observation from batched step
    ``nan_at_step`` on: ``env.factory._target_=benchmarks.faults.make_nan_four_rooms``."""
    from optionrl_envs.four_rooms import FourRoomsEnv

    return NaNFromStep(FourRoomsEnv(batch_size=batch_size, **kwargs), NaNAt(nan_at_step))


def worker_pids(pid: int) -> list[int]:
    """The collector workers among ``pid``'s children (multiprocessing's spawned processes, not
    its resource tracker), oldest first."""
    workers = []
    for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
        cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        if b"spawn_main" in cmdline:
            workers.append(int(child))
    return sorted(workers)


# ---------------------------------------------------------------------------- the faults
def _two_sigints(
    work: Path, extra: list[str], iterations: int, gap_s: float
) -> tuple[str, int | None, Path]:
    """Start a long run, wait for ``iterations`` logged iterations, send SIGINT twice
    ``gap_s`` apart; ``(output, exit code, run_dir)``."""
    run_dir = work / "run"
    child = _start([*_app("train"), *LONG, *extra, f"run_dir={run_dir}"], work)
    try:
        _wait_for(lambda: _iterations_logged(run_dir) >= iterations, timeout=TIMEOUT_S)
        os.killpg(child.pid, signal.SIGINT)
        time.sleep(gap_s)
        os.killpg(child.pid, signal.SIGINT)
        output = child.communicate(timeout=TIMEOUT_S)[0]
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    return output, child.returncode, run_dir


def second_signal(work: Path, extra: list[str]) -> Row:
    """SIGINT, then a second SIGINT 1 s later (past the repeat grace), in the middle of an
    iteration of several seconds (4096-frame batches), with checkpoints every 3 iterations."""
    slow = ["collector.frames_per_batch=4096", "checkpoint.every=3", "total_frames=4096000"]
    output, code, run_dir = _two_sigints(work, [*extra, *slow], iterations=4, gap_s=1.0)
    expected = "the run stopped at once"
    return _row("a second SIGINT 1 s after the first", output, code, SIGINT_EXIT, expected, run_dir)


def double_sigint(work: Path, extra: list[str]) -> Row:
    """Two SIGINTs 50 ms apart (a key bounce, a signal delivered twice): one graceful stop."""
    output, code, run_dir = _two_sigints(work, extra, iterations=2, gap_s=0.05)
    expected = "taken as the same stop"
    return _row("two SIGINTs 50 ms apart", output, code, SIGINT_EXIT, expected, run_dir)


def nan_observation(work: Path, extra: list[str]) -> Row:
    run_dir = work / "run"
    nan_env = [
        "env.factory._target_=benchmarks.faults.make_nan_four_rooms",
        "+env.factory.nan_at_step=40",
        "env.factory.max_steps=1000",
    ]
    result = _run([*_app("train"), *LONG, *extra, *nan_env, f"run_dir={run_dir}"], work)
    return _row(
        "an env returns a NaN observation",
        result.stdout + result.stderr,
        result.returncode,
        1,
        "returned a non-finite observation",
        run_dir,
    )


def worker_killed(work: Path, extra: list[str]) -> Row:
    """SIGKILL of one collector worker of ``collector.backend=multi`` (whatever ``extra``)."""
    run_dir = work / "run"
    multi = ["collector.backend=multi", "collector.workers=2"]
    child = _start([*_app("train"), *LONG, *multi, f"run_dir={run_dir}"], work)
    try:
        _wait_for(lambda: (run_dir / "checkpoints" / "last.pt").is_file())
        workers = worker_pids(child.pid)
        os.kill(workers[-1], signal.SIGKILL)
        killed = time.monotonic()
        output = child.communicate(timeout=TIMEOUT_S)[0]
        took = time.monotonic() - killed
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    row = _row(
        "a collector worker killed (SIGKILL)",
        output,
        child.returncode,
        1,
        "was killed by SIGKILL",
        run_dir,
    )
    row.message += f" (ended {took:.1f} s after the kill)"
    return row


def second_run_on_a_live_run_dir(work: Path, extra: list[str]) -> Row:
    """A second ``optionrl-train`` on the run_dir of a live one; then the live one is stopped
    (SIGTERM) and its checkpoint and log are checked."""
    run_dir = work / "run"
    first = _start([*_app("train"), *LONG, *extra, f"run_dir={run_dir}"], work)
    try:
        _wait_for(lambda: _iterations_logged(run_dir) >= 2)
        second = _run([*_app("train"), *LONG, *extra, f"run_dir={run_dir}"], work)
    finally:
        os.killpg(first.pid, signal.SIGTERM)
        first_output = first.communicate(timeout=TIMEOUT_S)[0]
    row = _row(
        "second run on a live run_dir",
        second.stdout + second.stderr,
        second.returncode,
        1,
        "is in use by another optionrl run",
        run_dir,
    )
    if first.returncode != 128 + signal.SIGTERM or "Traceback" in first_output:
        row.clear = False  # the live run must still stop cleanly
    return row


def sweep_jobs_that_collide(work: Path, extra: list[str]) -> Row:
    """A sweep over a key left out of the job folders' names (both jobs would map to one
    folder): refused at the sweep's start, naming the key, before any job trains."""
    result = _run(
        [*_app("train"), "-m", *TINY, *extra, "total_frames=128,192", "run_dir=study"], work
    )
    study = work / "study"
    row = _row(
        "sweep jobs that would share a folder",
        result.stdout + result.stderr,
        result.returncode,
        1,
        "total_frames varies across this sweep",
        None,
    )
    if study.exists() and any(p.is_dir() for p in study.iterdir()):
        row.clear = False  # no job may have started
    return row


def run_dir_disagrees_with_hydra(work: Path, extra: list[str]) -> Row:
    result = _run([*_app("train"), *TINY, *extra, "run_dir=A", "hydra.run.dir=B"], work)
    row = _row(
        "run_dir=A hydra.run.dir=B",
        result.stdout + result.stderr,
        result.returncode,
        1,
        "disagrees with run_dir=A",
        None,
    )
    row.clear &= not (work / "A").exists() and not (work / "B").exists()
    return row


def _refused(work: Path, command: list[str], fault: str, expected: str) -> Row:
    """A fault the app must refuse before any run exists: exit 1, ``expected`` in its output."""
    result = _run(command, work)
    return _row(fault, result.stdout + result.stderr, result.returncode, 1, expected, None)


def run_dir_is_a_file(work: Path, extra: list[str]) -> Row:
    (work / "taken").write_text("a file")
    command = [*_app("train"), *TINY, *extra, "run_dir=taken"]
    return _refused(work, command, "run_dir is an existing file", "is a file, not a directory")


def run_dir_read_only(work: Path, extra: list[str]) -> Row:
    command = [*_app("train"), *TINY, *extra, "run_dir=/sys/optionrl_faults"]
    return _refused(work, command, "run_dir on a read-only file system", "is not writable")


def total_frames_below_one_batch(work: Path, extra: list[str]) -> Row:
    started = time.monotonic()
    result = _run([*_app("train"), *TINY, *extra, "total_frames=10", "run_dir=r"], work)
    row = _row(
        "total_frames < collector.frames_per_batch",
        result.stdout + result.stderr,
        result.returncode,
        1,
        "is smaller than collector.frames_per_batch",
        None,
    )
    row.message += f" ({time.monotonic() - started:.1f} s)"
    row.clear &= not (work / "r" / "checkpoints").exists()
    return row


def _trained(work: Path, extra: list[str]) -> Path:
    run_dir = work / "trained"
    result = _run([*_app("train"), *TINY, *extra, f"run_dir={run_dir}"], work)
    if result.returncode != 0:
        raise RuntimeError(f"the tiny run failed:\n{result.stdout}{result.stderr}")
    return run_dir


def eval_output_read_only(work: Path, extra: list[str]) -> Row:
    run_dir = _trained(work, extra)
    result = _run(
        [
            *_app("eval"),
            f"checkpoint={run_dir / 'checkpoints' / 'last.pt'}",
            "output=/sys/optionrl_faults/metrics.json",
        ],
        work,
    )
    return _row(
        "optionrl-eval output= in a read-only directory",
        result.stdout + result.stderr,
        result.returncode,
        1,
        "cannot be written: its directory /sys/optionrl_faults is not writable",
        run_dir,
    )


def main_with_fault(fault: str, after_saves: int, argv: list[str]) -> None:
    """Run ``optionrl.apps.<argv[0]>`` with ``torch.save`` failing on call ``after_saves + 1``:
    ``disk_full`` raises ENOSPC after writing part of the file; ``sigkill`` writes part of the
    file and SIGKILLs the process."""
    import torch

    save, calls = torch.save, [0]

    def faulty_save(obj, f, *args, **kwargs):
        calls[0] += 1
        if calls[0] <= after_saves:
            return save(obj, f, *args, **kwargs)
        Path(f).write_bytes(b"PK\x03\x04 half a checkpoint")
        if fault == "sigkill":
            os.kill(os.getpid(), signal.SIGKILL)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(f))

    torch.save = faulty_save
    app, sys.argv = argv[0], [f"optionrl-{argv[0]}", *argv[1:]]
    if app == "train":
        from optionrl.apps.train import main
    else:
        from optionrl.apps.eval import main
    main()


def _with_fault(fault: str, after_saves: int) -> list[str]:
    code = (
        "import sys; from benchmarks.faults import main_with_fault; "
        f"main_with_fault({fault!r}, {after_saves}, sys.argv[1:])"
    )
    return [sys.executable, "-c", code, "train"]


def disk_full_at_a_checkpoint(work: Path, extra: list[str]) -> Row:
    run_dir = work / "run"
    result = _run([*_with_fault("disk_full", 2), *LONG, *extra, f"run_dir={run_dir}"], work)
    row = _row(
        "disk full while writing a checkpoint",
        result.stdout + result.stderr,
        result.returncode,
        1,
        "could not write checkpoint",
        run_dir,
    )
    row.clear &= not (run_dir / "checkpoints" / "last.pt.tmp").exists()
    return row


def sigkill_during_a_checkpoint_write(work: Path, extra: list[str]) -> Row:
    """SIGKILL in the middle of the third checkpoint write; then ``resume=auto`` finishes."""
    run_dir = work / "run"
    killed = _run([*_with_fault("sigkill", 2), *LONG, *extra, f"run_dir={run_dir}"], work)
    loadable_after_kill = _loadable(run_dir)
    resumed = _run(
        [*_app("train"), *TINY, *extra, "total_frames=384", f"run_dir={run_dir}", "resume=auto"],
        work,
    )
    row = _row(
        "SIGKILL during a checkpoint write, then resume=auto",
        resumed.stdout + resumed.stderr,
        resumed.returncode,
        0,
        "",
        run_dir,
    )
    row.message = (
        f"killed: exit {killed.returncode}, last.pt loadable {loadable_after_kill}; resumed: "
        f"exit {resumed.returncode}"
    )
    row.clear &= killed.returncode == -signal.SIGKILL and loadable_after_kill
    return row


FAULTS: dict[str, Callable[[Path, list[str]], Row]] = {
    "second_run": second_run_on_a_live_run_dir,
    "sweep_collision": sweep_jobs_that_collide,
    "hydra_dir_conflict": run_dir_disagrees_with_hydra,
    "run_dir_file": run_dir_is_a_file,
    "run_dir_read_only": run_dir_read_only,
    "total_frames": total_frames_below_one_batch,
    "eval_output_read_only": eval_output_read_only,
    "disk_full": disk_full_at_a_checkpoint,
    "sigkill_in_checkpoint": sigkill_during_a_checkpoint_write,
    "second_signal": second_signal,
    "double_sigint": double_sigint,
    "nan_observation": nan_observation,
    "worker_killed": worker_killed,
}
#: the faults that strike a run in progress (those worth repeating under another backend)
RUN_FAULTS = [
    "second_run",
    "disk_full",
    "sigkill_in_checkpoint",
    "second_signal",
    "nan_observation",
]
BACKEND_ARGS = {
    "single": [],
    "multi": ["collector.backend=multi", "collector.workers=2"],
}


def run_faults(names: list[str], backend: str = "single") -> list[Row]:
    rows = []
    for name in names:
        with tempfile.TemporaryDirectory(prefix=f"optionrl_fault_{name}_") as work:
            rows.append(FAULTS[name](Path(work), BACKEND_ARGS[backend]))
    return rows


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--only", nargs="+", choices=sorted(FAULTS), default=list(FAULTS))
    parser.add_argument("--backend", choices=sorted(BACKEND_ARGS), default="single")
    args = parser.parse_args(argv)
    rows = run_faults(args.only, args.backend)
    for row in rows:
        mark = "clear" if row.clear else "NOT CLEAR"
        print(
            f"{mark:9} exit {row.exit_code} (want {row.expected_exit})  ckpt "
            f"{row.checkpoint_loadable}  dup {row.rows_duplicated} lost {row.rows_lost}  "
            f"{row.fault}: {row.message}"
        )
    summary = {
        "backend": args.backend,
        "rows": [asdict(r) for r in rows],
        "all_clear": all(r.clear for r in rows),
    }
    if args.json:
        print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
