"""``init.checkpoint``: a fresh run starts from another run's weights (and, unless
``init.fresh_task_state``, its normalisation statistics), with its own optimiser, counters, RNG and
first stage; a checkpoint that does not fit is refused before any training, naming the key."""

import re

import pytest
import torch
from state_compare import assert_same

from optionrl.apps.experiment import build_experiment
from optionrl.apps.train import compose_config, run
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.checkpointing import WARM_START_SECTIONS
from optionrl.train.task_hooks import collect_task_state

PENDULUM = [
    "env=gym",
    "env.factory.env_name=Pendulum-v1",
    "env.num_envs=2",
    "env.normalize_observations=true",
    "algo.hidden=[16,16]",
    "algo.epochs=1",
    "algo.minibatch_size=64",
    "collector.frames_per_batch=128",
    "total_frames=256",
    "eval.every=0",
    "checkpoint.every=1",
    "progress_bar=false",
]
OPTIONS = ["algo=ppoc", "algo.n_options=2"]


def start(run_dir, *overrides):
    """What ``optionrl-train`` does with this command line."""
    args = [*PENDULUM, *OPTIONS, f"run_dir={run_dir}", *overrides]
    return run(compose_config(args), overrides=args)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A trained PPOC run (2 batches) whose checkpoint the tests start from."""
    run_dir = tmp_path_factory.mktemp("source")
    start(run_dir)
    return run_dir / "checkpoints" / "last.pt"


def fresh_trainer(run_dir, *overrides):
    cfg = compose_config([*PENDULUM, *OPTIONS, f"run_dir={run_dir}", *overrides])
    experiment = build_experiment(cfg)
    return experiment, experiment.trainer(run_dir)


def test_a_warm_start_takes_the_weights_and_statistics_and_nothing_else(source, tmp_path):
    state = load_checkpoint(source, WARM_START_SECTIONS)
    experiment, trainer = fresh_trainer(tmp_path)
    before = {k: v.clone() for k, v in experiment.algorithm.model.state_dict().items()}
    trainer.warm_start(state, source)
    after = experiment.algorithm.model.state_dict()
    assert_same(dict(after), dict(state["model"]))
    assert any(not torch.equal(before[k], after[k]) for k in before)  # (they were not equal)
    assert trainer.optimizer.state_dict()["state"] == {}  # a fresh Adam
    assert (trainer.frames, trainer.iteration, trainer.episodes) == (0, 0, 0)
    assert (
        trainer.collection.pending["warm_start"] and "rng" not in trainer.collection.pending
    )  # its own RNG
    collector = trainer.collection.open(trainer.frames)  # the statistics arrive with the collector
    try:
        assert_same(collect_task_state(experiment.env), state["env_task_state"])
    finally:
        collector.shutdown()
        experiment.close()


def test_fresh_task_state_keeps_the_new_runs_own_statistics(source, tmp_path):
    experiment, trainer = fresh_trainer(tmp_path)
    own = collect_task_state(experiment.env)
    trainer.warm_start(load_checkpoint(source, WARM_START_SECTIONS), source, task_state=False)
    assert trainer.collection.pending is None
    assert_same(collect_task_state(experiment.env), own)
    experiment.close()


def test_a_warm_started_run_counts_from_zero_and_resumes_from_its_own_checkpoint(source, tmp_path):
    start(tmp_path, f"init.checkpoint={source}", "total_frames=128")
    own = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert own["counters"]["frames"] == 128 and own["counters"]["iteration"] == 1
    assert own["config"]["init"] == {"checkpoint": str(source), "fresh_task_state": False}
    # the statistics went on from the source's: its count plus this run's 128 steps
    obs = own["env_task_state"]["transform0"]["observation"]
    saved = load_checkpoint(source)["env_task_state"]["transform0"]["observation"]
    assert obs["count"].item() > saved["count"].item()
    # resume=auto continues this run (not the source again): frames 128 -> 256
    start(tmp_path, f"init.checkpoint={source}", "total_frames=256", "resume=auto")
    again = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert again["counters"]["frames"] == 256 and again["counters"]["iteration"] == 2


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo=ppo"], "algorithm 'ppoc'"),
        (["algo=ppoc", "algo.n_options=3"], "'n_options': 2"),
        ([*OPTIONS, "algo.hidden=[8,8]"], "weights do not fit"),
        ([*OPTIONS, "env.normalize_observations=false"], "init.fresh_task_state=true"),
    ],
)
def test_a_checkpoint_that_does_not_fit_is_refused_before_training(
    source, tmp_path, overrides, message
):
    args = [*PENDULUM, *overrides, f"run_dir={tmp_path}", f"init.checkpoint={source}"]
    with pytest.raises(CheckpointError, match=re.escape(message)):
        run(compose_config(args), overrides=args)
    assert not (tmp_path / "checkpoints").exists()  # nothing trained, nothing written


def test_fresh_task_state_accepts_another_env_stack(source, tmp_path):
    start(
        tmp_path,
        f"init.checkpoint={source}",
        "env.normalize_observations=false",
        "init.fresh_task_state=true",
        "total_frames=128",
    )
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["counters"]["frames"] == 128


def test_a_missing_source_is_named(tmp_path):
    with pytest.raises(CheckpointError, match=r"nowhere\.pt does not exist"):
        start(tmp_path, f"init.checkpoint={tmp_path / 'nowhere.pt'}")


@pytest.mark.slow
def test_every_collector_worker_starts_from_the_source_statistics(source, tmp_path):
    """collector.backend=multi: each worker's env gets the source's statistics."""
    start(
        tmp_path,
        f"init.checkpoint={source}",
        "collector.backend=multi",
        "collector.workers=2",
        "total_frames=128",
    )
    saved = load_checkpoint(source)["env_task_state"]["transform0"]["observation"]["count"]
    workers = load_checkpoint(tmp_path / "checkpoints" / "last.pt")["collector_workers"]
    assert len(workers) == 2
    for worker in workers:  # the source's count plus this worker's 64 steps (and its resets)
        count = worker["task_state"]["transform0"]["observation"]["count"]
        assert saved.item() + 64 <= count.item() < saved.item() + 64 + 64
