"""``collector.backend=multi``: TorchRL ``MultiSyncCollector`` workers feed the trainer.

What "exact" means with more than one collector process: for a fixed ``collector.workers``, a
run split by a checkpoint and resumed (``reset_at_each_iter=True``) ends bit-identical to the
run that was never interrupted (weights, optimiser, schedule, every RNG state of the main
process and of each worker, every worker's task state). Changing the worker count on resume is
refused: each worker owns its envs' task state and RNG streams.
"""

import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from state_compare import assert_same, assert_same_runs

from optionrl.apps.experiment import build_experiment
from optionrl.apps.options import with_option_count
from optionrl.apps.train import compose_config, run
from optionrl.modules.behaviour import FREE
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.collector_workers import stop_signals_blocked, worker_seeds
from optionrl.train.collectors import make_multi_collector

MULTI = ["collector.backend=multi", "collector.workers=2"]
#: Four Rooms PPOC, 2 envs, 64 frames per batch, reset_at_each_iter=true
TINY = ["experiment=tiny", "eval.every=2"]
#: Stage 1 fixes option 0 with beta = 0 for 192 frames: the workers must follow the switch.
STAGES = ["stage=fixed_then_free", "stage.stages.0.max_frames=192"]


def train(run_dir, *overrides):
    overrides = [*overrides, f"run_dir={run_dir}"]
    return run(compose_config(overrides), overrides=overrides)


def test_worker_seeds_derive_from_the_run_seed():
    assert worker_seeds(0, 2) == worker_seeds(0, 2)
    assert len(set(worker_seeds(0, 4) + worker_seeds(1, 4))) == 8
    assert worker_seeds(0, 3)[:2] == worker_seeds(0, 2)  # worker i's seed ignores the count


def test_two_workers_count_frames_exactly_and_log_the_single_process_schema(tmp_path):
    single = train(tmp_path / "single", *TINY, "total_frames=192")
    multi = train(tmp_path / "multi", *TINY, *MULTI, "total_frames=192")
    assert multi.keys() == single.keys()
    logs = [
        sorted(p.name for p in (tmp_path / r / "logs").rglob("*.csv")) for r in ("single", "multi")
    ]
    assert logs[0] == logs[1]
    state = load_checkpoint(tmp_path / "multi" / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 192 and state["counters"]["iteration"] == 3
    workers = state["collector_workers"]
    assert len(workers) == 2 and workers[0]["task_state"].keys() == state["env_task_state"].keys()
    assert workers[0]["task_state"] == state["env_task_state"]  # what eval and load_policy use
    assert not torch.equal(workers[0]["rng"]["torch"], workers[1]["rng"]["torch"])
    assert "collector_workers" not in load_checkpoint(tmp_path / "single/checkpoints/last.pt")


def test_resume_with_two_workers_is_bit_identical(tmp_path):
    straight, split = tmp_path / "straight", tmp_path / "split"
    train(straight, *TINY, *MULTI, *STAGES, "total_frames=256")
    train(split, *TINY, *MULTI, *STAGES, "total_frames=256", "max_iterations=2")
    half = load_checkpoint(split / "checkpoints" / "last.pt")
    assert half["counters"]["frames"] == 128 and half["schedule"]["index"] == 0
    train(split, *TINY, *MULTI, *STAGES, "total_frames=256", "resume=auto")
    a, _ = assert_same_runs(straight, split)
    assert a["schedule"]["index"] == 1  # the switch to free options happened in both
    assert a["counters"]["frames"] == 256


def test_resume_refuses_another_worker_count(tmp_path):
    train(tmp_path, *TINY, *MULTI, "total_frames=64")
    with pytest.raises(CheckpointError, match=r"collector\.workers: saved 2, requested 1"):
        train(tmp_path, *TINY, *MULTI, "total_frames=128", "resume=auto", "collector.workers=1")


def test_workers_follow_the_policy_stage_and_weights(tmp_path):
    cfg = with_option_count(compose_config([*TINY, f"run_dir={tmp_path}"]))
    experiment = build_experiment(cfg, with_eval_env=False)
    policy, executor = experiment.algorithm.policy, experiment.algorithm.agent.executor
    collector = make_multi_collector(
        experiment.env,
        policy,
        experiment.settings.worker_env,
        workers=2,
        seed=0,
        frames_per_batch=64,
        total_frames=192,
        reset_at_each_iter=True,
    )
    try:
        for proc in collector.procs:  # the workers ignore SIGINT and SIGTERM
            status = open(f"/proc/{proc.pid}/status").read()
            ignored = int(status.split("SigIgn:")[1].split()[0], 16)
            assert ignored >> (signal.SIGINT - 1) & 1 and ignored >> (signal.SIGTERM - 1) & 1
        batches = iter(collector)
        executor.fixed_option = 1  # the stage behaviour: no weight carries it, it is sent as data
        assert (next(batches).get("option") == 1).all()
        assert policy is executor  # (then the workers' executor is their policy)
        sent = {"fixed_option": 1, "termination_enabled": True}
        assert collector.map_fn("policy.stage_behaviour.to_dict") == [sent, sent]
        executor.fixed_option = None
        noise = torch.Generator().manual_seed(0)  # not the global RNG other tests leave behind
        with torch.no_grad():
            for p in policy.parameters():
                p.add_(0.5 * torch.randn(p.shape, generator=noise))
        batch = next(batches)
        assert batch.shape == (2, 32) and batch.names == [None, "time"]
        assert (batch.get("option") == 0).any() and (batch.get("option") == 1).any()
        for weights in collector.map_fn("policy.state_dict"):  # this batch's, in each worker
            assert_same(dict(weights), dict(policy.state_dict()))
        assert collector.map_fn("policy.stage_behaviour.to_dict") == [FREE.to_dict()] * 2
    finally:
        collector.shutdown()
        experiment.close()


def test_stop_signals_stay_blocked_while_workers_start():
    # multiprocessing starts its resource tracker with the collector's first queue and then
    # unblocks SIGINT/SIGTERM: a worker started after that could die of a Ctrl-C before it
    # ignores it
    import multiprocessing

    with stop_signals_blocked():
        multiprocessing.get_context("spawn").Queue()
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    assert {signal.SIGINT, signal.SIGTERM} <= blocked
    assert not {signal.SIGINT, signal.SIGTERM} & signal.pthread_sigmask(signal.SIG_BLOCK, [])


def test_bad_worker_count_names_the_key(tmp_path):
    with pytest.raises(ValueError, match=r"collector\.workers=3 must divide .* \(env\.num_envs\)"):
        train(tmp_path, *TINY, "collector.backend=multi", "collector.workers=3")


@pytest.mark.parametrize("overlap", [False, True], ids=["taking_turns", "overlapped"])
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_to_the_process_group_ends_in_one_clean_checkpoint(tmp_path, signum, overlap):
    cmd = [
        sys.executable,
        "-m",
        "optionrl.apps.train",
        *TINY,
        *MULTI,
        f"collector.overlap={str(overlap).lower()}",
        "eval.every=0",
        "total_frames=1_000_000",
        "checkpoint.every=1",
        f"run_dir={tmp_path}",
    ]
    # a session of its own, like a job under a scheduler or a shell's foreground job
    child = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    last = tmp_path / "checkpoints" / "last.pt"
    deadline = time.monotonic() + 120
    while not last.is_file():  # the workers are up and a batch went through
        assert child.poll() is None and time.monotonic() < deadline, "no checkpoint in time"
        time.sleep(0.05)
    os.killpg(child.pid, signum)  # main process, both workers, the resource tracker
    out, err = child.communicate(timeout=120)
    assert child.returncode == 128 + signum, err[-3000:]
    assert f"stopped by {signal.Signals(signum).name}" in out + err
    state = load_checkpoint(last)
    assert state["metrics"]["stopped_by_signal"] == signum
    assert len(state["collector_workers"]) == 2
    assert state["counters"]["frames"] == 64 * state["counters"]["iteration"]
    deadline = time.monotonic() + 10
    while group_alive(child.pid):  # no worker outlives the run
        assert time.monotonic() < deadline, "processes of the run's group are still alive"
        time.sleep(0.1)


def group_alive(pgid):
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_workers_exit_when_the_main_process_is_killed(tmp_path):
    # SIGKILL leaves no graceful stop: the workers, which ignore SIGTERM, must notice on their own
    cmd = [sys.executable, "-m", "optionrl.apps.train", *TINY, *MULTI, "total_frames=1_000_000"]
    child = subprocess.Popen(
        [*cmd, "eval.every=0", "checkpoint.every=1", f"run_dir={tmp_path}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not (tmp_path / "checkpoints" / "last.pt").is_file():
        assert child.poll() is None and time.monotonic() < deadline, "no checkpoint in time"
        time.sleep(0.05)
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=10)
    deadline = time.monotonic() + 30
    while group_alive(child.pid):
        assert time.monotonic() < deadline, "workers outlived their killed main process"
        time.sleep(0.1)
