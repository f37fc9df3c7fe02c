"""Reliability of snake training runs (issue 4):

- kill a run mid-way (SIGKILL, as a crash or a pre-empted job would) and resume it: curriculum
  level, stage, optimiser, counters and RNG continue, so the resumed run ends bit-identical to one
  that never stopped;
- a snake whose simulation explodes mid-batch is reset and counted while training goes on, and no
  NaN reaches the networks.
"""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import torch

from optionrl.apps.train import compose_config, run
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl_envs.snake.simulator import SnakeSim

# 8 iterations of 64 frames on 2 snakes; stage 1 (K_f fixed at 1.0, beta = 0) hands over to
# stage 2 at 256 frames; a 2-task success window with near goals moves the curriculum level (on
# the lagged snake, whose chambers answer at once: the untrained flow-limited one is too slow to
# reach them in 512 frames, and this test is about resuming across both changes, not physics).
SHORT_SNAKE_RUN = [
    "experiment=snake_quick",
    "snake@env.factory.snake=lagged",
    "stage=paper",
    "+stage.stages.0.max_frames=256",
    "env.num_envs=2",
    "env.factory.max_steps=64",
    "env.factory.curriculum.window=2",
    "env.factory.curriculum.levels.0.distance_low=0.405",
    "algo.hidden=[16,16]",
    "algo.epochs=1",
    "algo.minibatch_size=32",
    "collector.frames_per_batch=64",
    "collector.reset_at_each_iter=true",
    "checkpoint.every=1",
    "eval.every=0",
    "total_frames=512",
    "progress_bar=false",
]


def _iteration(path) -> int:
    try:
        return load_checkpoint(path)["counters"]["iteration"]
    except (FileNotFoundError, CheckpointError):
        return 0


def _kill_after_checkpoint(run_dir, iteration: int, timeout: float = 240.0) -> None:
    """Start the run in a child process and SIGKILL it once ``iteration`` is checkpointed."""
    path = run_dir / "checkpoints" / "last.pt"
    cmd = [sys.executable, "-m", "optionrl.apps.train", *SHORT_SNAKE_RUN, f"run_dir={run_dir}"]
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout
    try:
        while _iteration(path) < iteration:
            assert child.poll() is None, f"the run ended (rc {child.returncode}) before the kill"
            assert time.monotonic() < deadline, "no checkpoint before the timeout"
            time.sleep(0.02)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    assert child.returncode == -signal.SIGKILL


def test_killed_snake_run_resumes_bit_identical(tmp_path):
    straight = run(compose_config([*SHORT_SNAKE_RUN, f"run_dir={tmp_path / 'straight'}"]))
    assert straight["stage"] == 1.0 and straight["task_level"] >= 1.0  # both moved in the run

    killed = tmp_path / "killed"
    _kill_after_checkpoint(killed, iteration=2)
    half = load_checkpoint(killed / "checkpoints" / "last.pt")
    assert 2 <= half["counters"]["iteration"] < 8
    resumed = run(
        compose_config(
            [*SHORT_SNAKE_RUN, f"resume={killed / 'checkpoints' / 'last.pt'}", f"run_dir={killed}"]
        )
    )

    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")
    b = load_checkpoint(killed / "checkpoints" / "last.pt")
    for key in ("frames", "episodes", "iteration"):
        assert a["counters"][key] == b["counters"][key], key
    assert a["schedule"] == b["schedule"]
    assert a["env_task_state"] == b["env_task_state"]  # curriculum level, window, goal RNG
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for group_a, group_b in zip(
        a["optimizer"]["state"].values(), b["optimizer"]["state"].values(), strict=True
    ):
        assert torch.equal(group_a["exp_avg"], group_b["exp_avg"])
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    for key in ("task_level", "task_count", "task_reached", "train/loss_objective", "stage"):
        assert resumed[key] == straight[key], key


def test_training_goes_on_through_a_diverging_snake(tmp_path, monkeypatch):
    step_physics = SnakeSim.step_physics
    calls = {"n": 0}

    def explode_snake_1_every_50th_step(sim: SnakeSim) -> None:
        calls["n"] += 1
        if calls["n"] % 50 == 0:
            sim.datas[1].qvel[:] = 1e12
        step_physics(sim)

    monkeypatch.setattr(SnakeSim, "step_physics", explode_snake_1_every_50th_step)
    overrides = [o for o in SHORT_SNAKE_RUN if not o.startswith("total_frames")]
    metrics = run(compose_config([*overrides, "total_frames=256", f"run_dir={tmp_path}"]))

    n_explosions = 256 // 2 // 50
    assert metrics["task_diverged"] == n_explosions
    assert metrics["train/skipped_updates"] == 0  # the reset snake gave finite data
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 256
    for name, value in state["model"].items():
        assert torch.isfinite(value).all(), name
    for value in metrics.values():
        assert np.isfinite(value)
