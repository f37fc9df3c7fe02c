"""An env that returns NaN observations ends the run with a message naming the env, the key and
the step (``optionrl.train.env_checks``), before the policy sees the NaN; the last checkpoint
stays loadable."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from torchrl.envs import TransformedEnv

from benchmarks.faults import make_nan_four_rooms
from optionrl.apps.train import compose_config, run
from optionrl.train.checkpoint import load_checkpoint
from optionrl.train.checkpointing import RunAborted
from optionrl.train.env_checks import FiniteObservations, NonFiniteObservation
from optionrl_envs.four_rooms import FourRoomsEnv

REPO = Path(__file__).resolve().parents[1]
#: Four Rooms whose last env of the batch returns a NaN observation at its 40th batched step
#: (the 8th step of the second 64-frame batch of 2 envs; the first batch is checkpointed).
NAN_ENV = [
    "experiment=tiny",
    "eval.every=0",
    "total_frames=1024",
    "env.factory._target_=benchmarks.faults.make_nan_four_rooms",
    "+env.factory.nan_at_step=40",
    "env.factory.max_steps=1000",  # (no truncation before the NaN: its episode step is known)
]
ENV_NAME = "benchmarks.faults.make_nan_four_rooms (NaNFromStep)"


def test_the_check_names_key_step_and_env_on_step_and_reset():
    env = TransformedEnv(
        make_nan_four_rooms(5, batch_size=3), FiniteObservations(["observation"], "my env")
    )
    with pytest.raises(NonFiniteObservation) as raised:
        env.rollout(10, break_when_any_done=False)
    err = raised.value
    assert (err.key, err.step, err.row) == ("observation", 5, 2)
    assert str(err).startswith(
        "The env my env returned a non-finite observation: 'observation' holds NaN or inf at "
        "step 5 of an episode (env 2 of the batch; 5 batched steps since the env was built)."
    )
    base = FourRoomsEnv(batch_size=2)
    check = FiniteObservations.after(base, "some.factory")
    assert check.in_keys == ["observation"]  # the float observations only (not "cell")
    td = base.reset()
    td["observation"][0, 0] = float("inf")
    with pytest.raises(NonFiniteObservation, match=r"on reset \(env 0 of the batch"):
        check._reset(td.empty(), td)


def test_a_nan_observation_ends_the_run_naming_it_and_keeps_last_pt(tmp_path):
    overrides = [*NAN_ENV, f"run_dir={tmp_path}"]
    with pytest.raises(RunAborted) as raised:
        run(compose_config(overrides), overrides=overrides)
    last = tmp_path / "checkpoints" / "last.pt"
    assert raised.value.exit_code == 1
    assert str(raised.value) == (
        f"The env {ENV_NAME} returned a non-finite observation: 'observation' holds NaN or inf "
        "at step 8 of an episode (env 1 of the batch; 40 batched steps since the env was "
        "built). optionrl stopped before the policy saw it; fix the env or the factory "
        "arguments that make it diverge. Nothing trained is lost: the last good checkpoint "
        f"{last} holds all 64 frames; continue with `optionrl-train resume={last}` (or "
        "resume=auto with the same run_dir)."
    )
    assert isinstance(raised.value.__cause__, NonFiniteObservation)
    assert load_checkpoint(last)["counters"]["frames"] == 64


def app(*overrides: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), *sys.path])}
    cmd = [sys.executable, "-m", "optionrl.apps.train", *overrides]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)


def test_app_a_nan_observation_exits_1_with_the_message_and_no_traceback(tmp_path):
    done = app(*NAN_ENV, f"run_dir={tmp_path}")
    assert done.returncode == 1, done.stderr[-3000:]
    output = done.stdout + done.stderr
    assert "Traceback" not in output and "probability" not in output
    (line,) = [x for x in output.splitlines() if "non-finite observation" in x]
    assert f"The env {ENV_NAME} returned a non-finite observation: 'observation'" in line
    assert "at step 8 of an episode" in line and "resume=" in line
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["counters"]["frames"] == 64


def test_app_a_nan_observation_in_a_collector_worker_is_reported_by_it(tmp_path):
    done = app(*NAN_ENV, "collector.backend=multi", "collector.workers=2", f"run_dir={tmp_path}")
    assert done.returncode == 1, done.stderr[-3000:]
    output = done.stdout + done.stderr
    assert "Traceback" not in output
    (line,) = [x for x in output.splitlines() if "non-finite observation" in x]
    assert "Collector worker " in line and "exited with code 1" in line
    # each worker steps one env: the NaN is in env 0 of its batch, at its 40th step
    assert "'observation' holds NaN or inf at step 8 of an episode (env 0 of the batch; 40" in line
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["counters"]["frames"] == 64


def test_the_check_costs_little_per_step():
    """The check's own time per batched step of 8 Four Rooms envs (about 10 us on a 2-core
    machine, against about 500 us for the env's step)."""
    import time

    env = FourRoomsEnv(batch_size=8)
    check = FiniteObservations.after(env, "x")
    td = env.rand_step(env.reset())
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(1000):
            check._step(td, td["next"])
        best = min(best, (time.perf_counter() - start) / 1000)
    print(f"the check: {1e6 * best:.1f} us per batched step of 8 envs")
    assert best < 100e-6
