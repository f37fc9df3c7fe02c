"""examples/trajectory.py: the two-phase K_f split by hand and the script on a tiny checkpoint."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_evaluation import make_tiny_checkpoint

from optionrl_envs.tasks.evaluation import Trace
from optionrl_envs.tasks.goal_tracking import TASK_OUTCOMES

REPO = Path(__file__).resolve().parents[1]


def test_two_phase_splits_kf_at_the_median_distance(trajectory_script):
    trajectory = trajectory_script
    rho = np.array([[0.9], [0.7], [0.5], [0.3], [0.1]])  # median 0.5 counts as near
    kf = np.array([[1.0], [1.0], [0.75], [0.5], [0.5]])
    zeros = np.zeros((5, 1))
    trace = Trace(
        dt=0.05,
        head=np.zeros((5, 1, 2)),
        goal=np.zeros((5, 1, 2)),
        rho=rho,
        speed=zeros,
        reward=zeros,
        kf=kf,
        option=zeros,
        kf_applied=kf,
        psi1=zeros,
        events={name: zeros > 0 for name in TASK_OUTCOMES},
        done=zeros > 0,
    )
    out = trajectory.two_phase(trace)
    assert out["rho_median_m"] == pytest.approx(0.5)
    assert out["kf_far_mean"] == pytest.approx(1.0)
    assert out["kf_near_mean"] == pytest.approx(1.75 / 3)
    assert out["kf_near_below_far"] is True
    trace.kf = kf[::-1].copy()
    assert trajectory.two_phase(trace)["kf_near_below_far"] is False


def test_trajectory_script_on_a_tiny_checkpoint(tmp_path):
    checkpoint = make_tiny_checkpoint(tmp_path / "run")
    out = tmp_path / "fig"
    cmd = [sys.executable, "examples/trajectory.py", "--checkpoint", str(checkpoint)]
    subprocess.run([*cmd, "--out", str(out), "--quick", "--video"], cwd=REPO, check=True)
    for name in ("trajresult.png", "simrealresult.png", "video_frames.png"):
        assert (out / name).stat().st_size > 10_000
    assert (out / "trajectory.mp4").stat().st_size > 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["steps"] == 120 and m["level"] == 0 and m["snakes"] == 1
    assert 0 <= m["goals_reached"] <= m["tasks_ended"]
    assert 0 <= m["mean_speed_mps"] < 0.5
    features = (0.5, 0.75, 1.0)  # snake_goal's option K_f table
    assert min(features) <= m["kf_near_mean"] <= max(features)
    assert min(features) <= m["kf_far_mean"] <= max(features)
    assert m["kf_near_below_far"] == (m["kf_near_mean"] < m["kf_far_mean"])
