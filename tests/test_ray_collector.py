"""``collector.backend=ray``: TorchRL ``RayCollector`` workers (Ray actors) feed the trainer.

What "exact" means here: for a fixed ``collector.workers``, a ray run collects the very batches
of a ``multi`` run (same worker seeds, envs, weights before every batch), so its checkpoints
(weights, optimiser, every RNG state, every worker's task state) and metrics are bit-identical
to the multi run's, and a run split by a checkpoint and resumed ends bit-identical to the run
that was never interrupted. Neither reproduces ``single``: worker seeds derive from the run seed
(``worker_seeds``), the single-process env is seeded with the run seed itself.

The in-process runs share one local Ray instance of 2 CPUs (the ``local_ray`` fixture); the
runs in subprocesses start their own (``collector.ray_address=null``) or attach to a head node
the test starts (``ray start --head``). Every instance listens on the loopback interface only.
"""

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

import torch  # noqa: E402
from ray._private import ray_constants  # noqa: E402
from state_compare import WORKER_RUN_SECTIONS, assert_same, assert_same_runs  # noqa: E402

from optionrl.apps.experiment import build_experiment  # noqa: E402
from optionrl.apps.options import with_option_count  # noqa: E402
from optionrl.apps.schema import ConfigError, check_ranges  # noqa: E402
from optionrl.apps.train import compose_config, run  # noqa: E402
from optionrl.train.checkpoint import load_checkpoint  # noqa: E402
from optionrl.train.ray_collector import make_ray_collector  # noqa: E402
from optionrl.train.trainer import CLOCK_METRICS  # noqa: E402

RAY = ["collector.backend=ray", "collector.workers=2"]
#: Four Rooms PPOC, 2 envs, 64 frames per batch, reset_at_each_iter=true
TINY = ["experiment=tiny", "eval.every=2"]
#: Stage 1 fixes option 0 with beta = 0 for 192 frames: the workers must follow the switch.
STAGES = ["stage=fixed_then_free", "stage.stages.0.max_frames=192"]
#: Ray on the loopback interface only (no address of this machine's network), and a head node
#: that stops at once on SIGTERM (no 30 s drain).
LOOPBACK_ENV = {
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0",
}
#: Seconds any one test may take (its subprocesses are killed after that).
TIMEOUT_S = 600  # (a quiet machine needs about a fifth of it)


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray instance of 2 CPUs for this module's in-process runs (ray.init before the
    collector: the collector uses this connection)."""
    patch = pytest.MonkeyPatch()
    for name, value in LOOPBACK_ENV.items():
        patch.setenv(name, value)
    # read when Ray picks its node's address; the module was imported before the env was set
    patch.setattr(ray_constants, "ENABLE_RAY_CLUSTER", False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield
    finally:
        ray.shutdown()
        patch.undo()


@pytest.fixture(autouse=True)
def deadline():
    """Fail an in-process test that runs past :data:`TIMEOUT_S` (a Ray call that never returns)."""

    def expire(signum, frame):
        raise TimeoutError(f"test still running after {TIMEOUT_S} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(TIMEOUT_S)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def train(run_dir, *overrides):
    overrides = [*overrides, f"run_dir={run_dir}"]
    return run(compose_config(overrides), overrides=overrides)


def without_clock(metrics):
    return {k: v for k, v in metrics.items() if k not in CLOCK_METRICS}


@pytest.mark.parametrize(
    ("workers", "overlap"), [(1, False), (2, False), (2, True)], ids=["1", "2", "2_overlapped"]
)
def test_ray_workers_collect_the_multi_batches(tmp_path, local_ray, workers, overlap):
    # (overlapped: the next batch collected while learning, tests/test_overlap.py for multi)
    same = [f"collector.workers={workers}", f"collector.overlap={str(overlap).lower()}"]
    multi = train(tmp_path / "multi", *TINY, "collector.backend=multi", *same, "total_frames=192")
    on_ray = train(tmp_path / "ray", *TINY, "collector.backend=ray", *same, "total_frames=192")
    assert_same(without_clock(on_ray), without_clock(multi))
    sections = (*WORKER_RUN_SECTIONS, *(["collector_overlap"] if overlap else []))
    a, _ = assert_same_runs(tmp_path / "ray", tmp_path / "multi", sections)
    assert a["counters"]["frames"] == 192 and a["counters"]["iteration"] == 3
    assert len(a["collector_workers"]) == workers


def test_ray_logs_the_single_process_schema(tmp_path, local_ray):
    single = train(tmp_path / "single", *TINY, "total_frames=192")
    on_ray = train(tmp_path / "ray", *TINY, *RAY, "total_frames=192")
    assert on_ray.keys() == single.keys()
    logs = [
        sorted(p.name for p in (tmp_path / r / "logs").rglob("*.csv")) for r in ("single", "ray")
    ]
    assert logs[0] == logs[1]
    state = load_checkpoint(tmp_path / "ray" / "checkpoints" / "last.pt")
    workers = state["collector_workers"]
    assert workers[0]["task_state"] == state["env_task_state"]  # what eval and load_policy use
    assert not torch.equal(workers[0]["rng"]["torch"], workers[1]["rng"]["torch"])


def test_resume_with_two_ray_workers_is_bit_identical(tmp_path, local_ray):
    straight, split = tmp_path / "straight", tmp_path / "split"
    train(straight, *TINY, *RAY, *STAGES, "total_frames=256")
    train(split, *TINY, *RAY, *STAGES, "total_frames=256", "max_iterations=2")
    half = load_checkpoint(split / "checkpoints" / "last.pt")
    assert half["counters"]["frames"] == 128 and half["schedule"]["index"] == 0
    train(split, *TINY, *RAY, *STAGES, "total_frames=256", "resume=auto")
    a, _ = assert_same_runs(straight, split)
    assert a["schedule"]["index"] == 1  # the switch to free options happened in both
    assert a["counters"]["frames"] == 256


def test_ray_workers_follow_the_policy_stage_and_weights(tmp_path, local_ray):
    cfg = with_option_count(compose_config([*TINY, f"run_dir={tmp_path}"]))
    experiment = build_experiment(cfg, with_eval_env=False)
    policy, executor = experiment.algorithm.policy, experiment.algorithm.agent.executor
    collector = make_ray_collector(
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
        batches = iter(collector)
        executor.fixed_option = 1  # a plain attribute: no weight carries it
        assert (next(batches).get("option") == 1).all()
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
        ids = batch.get(("collector", "traj_ids"))
        assert not set(ids[0].tolist()) & set(ids[1].tolist())  # unique over the workers
    finally:
        collector.shutdown()
        experiment.close()
    assert collector.workers_closed and len(collector.worker_states()) == 2


def test_a_cluster_short_of_cpus_fails_in_time(tmp_path, local_ray):
    cfg = with_option_count(compose_config([*TINY, "env.num_envs=4", f"run_dir={tmp_path}"]))
    experiment = build_experiment(cfg, with_eval_env=False)
    try:
        with pytest.raises(RuntimeError, match=r"collector\.workers=4 Ray workers need 4 CPUs"):
            make_ray_collector(
                experiment.env,
                experiment.algorithm.policy,
                experiment.settings.worker_env,
                workers=4,
                seed=0,
                frames_per_batch=64,
                total_frames=128,
                reset_at_each_iter=True,
                start_timeout=3,
            )
    finally:
        experiment.close()
    deadline = time.monotonic() + 30
    while ray.available_resources().get("CPU") != 2:  # nothing is left reserved
        assert time.monotonic() < deadline, ray.available_resources()
        time.sleep(0.2)


@pytest.mark.parametrize("address", ["auto", "127.0.0.1:6379", "ray://head:10001", None])
def test_ray_address_accepts_the_cluster_forms(address):
    cfg = compose_config([*TINY, *RAY])
    cfg.collector.ray_address = address
    check_ranges(cfg)


def test_a_bad_ray_address_names_the_key():
    cfg = compose_config([*TINY, *RAY, "collector.ray_address=head"])
    with pytest.raises(ConfigError, match=r"collector\.ray_address must be .* got 'head'"):
        check_ranges(cfg)


# ---------------------------------------------------------------------------- in subprocesses
def subprocess_env(**extra: str) -> dict[str, str]:
    return {**os.environ, **LOOPBACK_ENV, **extra}


def train_command(run_dir, *overrides):
    return [
        sys.executable,
        "-m",
        "optionrl.apps.train",
        *TINY,
        *RAY,
        *overrides,
        f"run_dir={run_dir}",
    ]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def group_alive(pgid):
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def end_group(child, wait=30.0):
    """SIGTERM to ``child``'s process group, SIGKILL to what is left of it after ``wait`` s."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(child.pid, signal.SIGTERM)
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        child.poll()  # reaps the group's leader (a zombie stays in the group)
        if not group_alive(child.pid):
            return
        time.sleep(0.2)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(child.pid, signal.SIGKILL)
    child.wait(timeout=10)


@pytest.fixture
def head_node():
    """``ray start --head`` (2 CPUs) in a session of its own; yields its GCS address."""
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths
    port = free_port()
    head = subprocess.Popen(
        [
            str(Path(sys.executable).with_name("ray")),
            "start",
            "--head",
            "--block",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={temp_dir}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=subprocess_env(),
        start_new_session=True,
    )
    try:
        yield f"127.0.0.1:{port}"
    finally:
        end_group(head)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.parametrize("form", ["host:port", "auto"])
def test_the_run_attaches_to_a_cluster_by_address(tmp_path, head_node, form):
    # auto: the cluster that RAY_ADDRESS names (else the one `ray start` left on this machine)
    address, env = head_node, subprocess_env()
    if form == "auto":
        address, env = "auto", subprocess_env(RAY_ADDRESS=head_node)
    cmd = train_command(tmp_path, "eval.every=0", "total_frames=128")
    done = subprocess.run(
        [*cmd, f"collector.ray_address={address}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Connecting to existing Ray cluster" in done.stderr
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 128 and len(state["collector_workers"]) == 2


def test_stop_signal_to_the_process_group_ends_in_one_clean_checkpoint(tmp_path):
    # the run starts its own Ray instance (collector.ray_address=null), whose daemons are in the
    # run's process group: they must outlive the signal until the final checkpoint is written
    cmd = train_command(tmp_path, "eval.every=0", "total_frames=1_000_000", "checkpoint.every=1")
    child = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=subprocess_env(),
        start_new_session=True,
    )
    try:
        last = tmp_path / "checkpoints" / "last.pt"
        deadline = time.monotonic() + TIMEOUT_S / 2
        while not last.is_file():  # the workers are up and a batch went through
            assert child.poll() is None and time.monotonic() < deadline, "no checkpoint in time"
            time.sleep(0.05)
        os.killpg(child.pid, signal.SIGTERM)  # main process and the Ray instance's daemons
        out, err = child.communicate(timeout=TIMEOUT_S / 2)
        assert child.returncode == 128 + signal.SIGTERM, err[-3000:]
        assert "stopped by SIGTERM" in out + err
        state = load_checkpoint(last)
        assert state["metrics"]["stopped_by_signal"] == signal.SIGTERM
        assert len(state["collector_workers"]) == 2
        assert state["counters"]["frames"] == 64 * state["counters"]["iteration"]
        deadline = time.monotonic() + 30
        while group_alive(child.pid):  # the run leaves no process of its group behind
            assert time.monotonic() < deadline, "processes of the run's group are still alive"
            time.sleep(0.1)
    finally:
        end_group(child)
