"""A collector worker killed under ``collector.backend=multi`` ends the run within seconds with a
message naming the worker (index and PID) and its signal, the last checkpoint and the resume
command; the checkpoint stays loadable and no process of the run outlives it."""

import os
import re
import signal
import subprocess
import sys
import time

from benchmarks.faults import worker_pids
from optionrl.train.checkpoint import load_checkpoint

RUN = [
    "experiment=tiny",
    "collector.backend=multi",
    "collector.workers=2",
    "eval.every=0",
    "total_frames=1_000_000",
    "checkpoint.every=1",
]


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_a_killed_worker_ends_the_run_at_once_naming_it(tmp_path):
    child = subprocess.Popen(
        [sys.executable, "-m", "optionrl.apps.train", *RUN, f"run_dir={tmp_path}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        last = tmp_path / "checkpoints" / "last.pt"
        deadline = time.monotonic() + 40
        while not last.is_file():  # the workers are up and a batch went through
            assert child.poll() is None and time.monotonic() < deadline, "no checkpoint in time"
            time.sleep(0.05)
        workers = worker_pids(child.pid)
        assert len(workers) == 2
        killed = time.monotonic()
        os.kill(workers[1], signal.SIGKILL)
        out, err = child.communicate(timeout=20)
        took = time.monotonic() - killed
        assert child.returncode == 1, err[-3000:]
        assert took < 10, f"the run took {took:.1f} s to end"
        output = out + err
        assert "Traceback" not in output
        (line,) = [x for x in output.splitlines() if "Collector worker" in x]
        assert re.search(rf"Collector worker [01] \(PID {workers[1]}\) was killed by SIGKILL", line)
        frames = load_checkpoint(last)["counters"]["frames"]  # intact and loadable
        assert frames >= 64 and f"{last}" in line
        assert f"`optionrl-train resume={last}`" in line
        deadline = time.monotonic() + 10
        while group_alive(child.pid):  # the other worker was stopped too
            assert time.monotonic() < deadline, "processes of the run's group are still alive"
            time.sleep(0.1)
    finally:
        if group_alive(child.pid):
            os.killpg(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
