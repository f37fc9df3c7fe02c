"""Kill-at-a-random-point soak: a tiny run is SIGKILLed at random moments, each time resumed
with ``resume=auto``; the end state (parameters, optimiser, counters, schedule, RNG) and the
logs equal those of a run that was never interrupted (``reset_at_each_iter=True``, the mode in
which resume is bit-identical)."""

import csv
import os
import random
import signal
import subprocess
import sys
import time

import pytest
import torch
from state_compare import assert_same

from optionrl.apps.train import compose_config, run
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.trainer import CLOCK_METRICS

RUN = [
    "experiment=tiny",  # Four Rooms PPOC, reset_at_each_iter=true, checkpoint every iteration
    "eval.every=0",
    "total_frames=3840",  # 60 iterations of 64 frames
    "algo.hidden=[32,32]",
]
KILLS = 4
#: Logged values that measure the wall clock, not the run.


def iteration(path) -> int:
    try:
        return load_checkpoint(path)["counters"]["iteration"]
    except CheckpointError:  # not written yet
        return 0


def csv_logs(run_dir):
    root = run_dir / "logs" / "optionrl" / "scalars"
    logs = {}
    for path in sorted(root.rglob("*.csv")):
        with path.open() as f:
            logs[path.relative_to(root).as_posix()] = [tuple(row) for row in csv.reader(f)]
    return logs


@pytest.mark.slow
def test_random_kills_then_resume_equal_an_uninterrupted_run(tmp_path):
    run(compose_config([*RUN, f"run_dir={tmp_path / 'straight'}"]))
    rng = random.Random(0)
    killed = tmp_path / "killed"
    last = killed / "checkpoints" / "last.pt"
    cmd = [sys.executable, "-m", "optionrl.apps.train", *RUN, f"run_dir={killed}", "resume=auto"]
    # each kill lands at a random moment after a random iteration: mid-iteration, mid-log or
    # mid-checkpoint-write
    for target in sorted(rng.sample(range(3, 57), KILLS)):
        child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 240
        while iteration(last) < target:
            assert child.poll() is None, f"the run ended (rc {child.returncode}) before the kill"
            assert time.monotonic() < deadline, "no progress before the timeout"
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.1))  # an iteration takes ~0.08 s
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=60)
        assert child.returncode == -signal.SIGKILL
    finish = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert finish.returncode == 0, finish.stderr[-2000:]

    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")
    b = load_checkpoint(killed / "checkpoints" / "last.pt")
    for key in ("frames", "episodes", "iteration"):
        assert a["counters"][key] == b["counters"][key], key
    assert a["schedule"] == b["schedule"]
    assert_same(a["env_task_state"], b["env_task_state"])
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for sa, sb in zip(
        a["optimizer"]["state"].values(), b["optimizer"]["state"].values(), strict=True
    ):
        assert torch.equal(sa["exp_avg_sq"], sb["exp_avg_sq"])
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])

    logs_a, logs_b = csv_logs(tmp_path / "straight"), csv_logs(killed)
    assert logs_a.keys() == logs_b.keys()
    for name, rows in logs_a.items():
        steps = [step for step, _ in logs_b[name]]
        assert steps == [step for step, _ in rows], name  # each iteration exactly once
        if name.removesuffix(".csv") not in CLOCK_METRICS:
            assert logs_b[name] == rows, name
