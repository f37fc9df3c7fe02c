"""One run per run_dir, the run goes where run_dir says, and a bad run_dir is refused before
Hydra writes anything (optionrl/apps/run_dir.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from optionrl.apps.run_dir import LOCK_NAME, RunDirInUseError, RunDirLock
from optionrl.apps.schema import ConfigError
from optionrl.apps.train import compose_config, run

TINY = ["experiment=tiny"]


def train_cli(*args: str, cwd: Path, multirun: bool = False) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "optionrl.apps.train", *(["-m"] if multirun else []), *TINY, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _tree(path: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }


def test_a_second_run_on_a_live_run_dir_is_refused_and_writes_nothing(tmp_path):
    run_dir = tmp_path / "live"
    run_dir.mkdir()
    (run_dir / "train.log").write_text("the live run's log\n")
    with RunDirLock.acquire(run_dir):  # this test process is the live run
        before = _tree(run_dir)
        result = train_cli(f"run_dir={run_dir}", cwd=tmp_path)
        assert _tree(run_dir) == before  # not even Hydra's .hydra/ or a train.log line
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    assert f"run_dir={run_dir} is in use by another optionrl run: PID {os.getpid()}" in (
        result.stderr
    )
    assert "choose another run_dir" in result.stderr


def test_the_lock_names_its_owner_and_is_emptied_on_release(tmp_path):
    lock = RunDirLock.acquire(tmp_path)
    again = RunDirLock.acquire(tmp_path)  # re-entrant within the process
    owner = json.loads((tmp_path / LOCK_NAME).read_text())
    assert owner["pid"] == os.getpid() and owner["host"] and owner["started"]
    again.release()
    assert (tmp_path / LOCK_NAME).read_text()  # still held once
    lock.release()
    assert (tmp_path / LOCK_NAME).read_text() == ""


def test_a_lock_left_by_a_killed_run_is_taken_over_with_a_note(tmp_path, caplog):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    record = {"pid": dead.pid, "host": "h", "started": "t", "command": "optionrl-train"}
    (tmp_path / LOCK_NAME).write_text(json.dumps(record))
    overrides = [*TINY, f"run_dir={tmp_path}"]
    run(compose_config(overrides), overrides=overrides)
    assert f"took over the lock of PID {dead.pid} on host h" in caplog.text
    assert (tmp_path / "checkpoints" / "last.pt").is_file()


def test_python_callers_are_refused_too(tmp_path):
    holder = subprocess.Popen(  # another process holds the run_dir
        [
            sys.executable,
            "-c",
            "import sys, time; from optionrl.apps.run_dir import RunDirLock; "
            "RunDirLock.acquire(sys.argv[1]); print('held', flush=True); time.sleep(60)",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        overrides = [*TINY, f"run_dir={tmp_path}"]
        with pytest.raises(RunDirInUseError, match=f"PID {holder.pid} on host"):
            run(compose_config(overrides), overrides=overrides)
    finally:
        holder.kill()
        holder.wait()
    assert not (tmp_path / "checkpoints").exists()


def test_a_fresh_run_never_overwrites_a_run_dirs_checkpoint(tmp_path):
    overrides = [*TINY, f"run_dir={tmp_path}"]
    run(compose_config(overrides), overrides=overrides)
    saved = (tmp_path / "checkpoints" / "last.pt").read_bytes()
    with pytest.raises(ConfigError, match=r"already holds a run .*resume=auto"):
        run(compose_config(overrides), overrides=overrides)
    assert (tmp_path / "checkpoints" / "last.pt").read_bytes() == saved


def test_a_sweep_whose_jobs_would_share_a_folder_is_refused_before_any_job_runs(tmp_path):
    # total_frames is left out of a job's folder name (a resume may change it), so the two jobs
    # would map to one folder: refused at the sweep's start, naming the key, nothing trained
    result = train_cli("total_frames=128,192", "run_dir=study", cwd=tmp_path, multirun=True)
    output = result.stdout + result.stderr
    assert result.returncode == 1
    assert "total_frames varies across this sweep" in output
    assert "Traceback" not in output
    study = tmp_path / "study"
    assert not study.exists() or not [p for p in study.iterdir() if p.is_dir()]


def test_hydra_run_dir_that_disagrees_with_run_dir_is_refused(tmp_path):
    result = train_cli("run_dir=A", "hydra.run.dir=B", cwd=tmp_path)
    assert result.returncode == 1
    assert "hydra.run.dir=B disagrees with run_dir=A" in result.stderr
    assert "Set run_dir=B instead of hydra.run.dir" in result.stderr
    assert not (tmp_path / "A").exists() and not (tmp_path / "B").exists()


def test_a_sweep_dir_that_disagrees_with_run_dir_is_refused(tmp_path):
    result = train_cli("seed=0,1", "run_dir=A", "hydra.sweep.dir=B", cwd=tmp_path, multirun=True)
    assert result.returncode == 1
    assert "hydra.sweep.dir=B disagrees with run_dir=A" in result.stderr
    assert not (tmp_path / "B").exists()


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: (d / "a_file").write_text("x") and d / "a_file", "is a file, not a directory"),
        (lambda d: Path("/sys/optionrl_run"), "is not writable (Operation not permitted)"),
    ],
    ids=["file", "read_only_fs"],
)
def test_a_run_dir_that_cannot_be_a_directory_is_one_message(tmp_path, make, message):
    run_dir = make(tmp_path)
    if not os.path.isdir("/sys") and "read_only" in message:
        pytest.skip("no /sys here")
    result = train_cli(f"run_dir={run_dir}", cwd=tmp_path)
    assert result.returncode == 1
    assert f"run_dir={run_dir} {message}" in result.stderr
    assert "Traceback" not in result.stderr + result.stdout


def test_total_frames_below_one_batch_is_refused_before_any_work(tmp_path):
    result = train_cli("total_frames=10", f"run_dir={tmp_path / 'r'}", cwd=tmp_path)
    output = result.stdout + result.stderr
    assert result.returncode == 1 and "Traceback" not in output
    assert "total_frames=10 is smaller than collector.frames_per_batch=64" in output
    assert not (tmp_path / "r" / "checkpoints").exists()


def test_eval_output_in_a_read_only_directory_reads_plainly(tmp_path):
    from optionrl.apps.checks import ensure_writable_file

    with pytest.raises(ConfigError) as err:
        ensure_writable_file("/sys/optionrl_eval/metrics.json", "output")
    assert str(err.value) == (
        "output=/sys/optionrl_eval/metrics.json cannot be written: its directory "
        "/sys/optionrl_eval is not writable (Operation not permitted); choose another output"
    )
