"""SIGTERM (pre-emption) and SIGINT (Ctrl-C) end a run at the next safe point with a checkpoint
and a message saying how to resume; the resumed run continues from it."""

import os
import signal
import subprocess
import sys
import time

import pytest

from optionrl.train.checkpoint import load_checkpoint

LONG_TINY = ["experiment=tiny", "eval.every=0", "total_frames=1_000_000", "checkpoint.every=1000"]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_ends_with_a_checkpoint_and_a_resume_hint(tmp_path, signum):
    run_dir = tmp_path / "run"
    # checkpoint.every=1000: without the graceful stop no checkpoint would exist after the kill;
    # max_iterations=1 in a first invocation gives the file to wait for
    cmd = [sys.executable, "-m", "optionrl.apps.train", *LONG_TINY, f"run_dir={run_dir}"]
    subprocess.run([*cmd, "max_iterations=1"], check=True, capture_output=True, timeout=300)
    child = subprocess.Popen(
        [*cmd, "resume=auto"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    log = run_dir / "logs" / "optionrl" / "scalars" / "stage.csv"
    deadline = time.monotonic() + 240
    while len(log.read_text().splitlines()) < 3:  # training has resumed and gone on
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.kill(child.pid, signum)
    out, err = child.communicate(timeout=120)
    assert child.returncode == 128 + signum, err[-2000:]
    message = out + err  # Hydra's job logging writes to stdout
    assert f"stopped by {signal.Signals(signum).name}" in message and "resume=" in message
    state = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    logged = [int(row.split(",")[0]) for row in log.read_text().splitlines()]
    assert state["counters"]["frames"] == logged[-1] > 64  # nothing logged is lost
