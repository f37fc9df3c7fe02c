"""Resume means what it says: the saved config is restored, only documented settings may change
(and then take effect), ``resume=auto``, a new ``run_dir`` is honoured, and the logs hold each
iteration exactly once after a crash."""

import csv
import shutil
from pathlib import Path

import pytest
import yaml

from optionrl.apps.resume import (
    RESUME_MAY_CHANGE,
    check_resume_config,
    config_differences,
    merge_overrides,
)
from optionrl.apps.train import compose_config, run
from optionrl.train.checkpoint import CheckpointError, load_checkpoint

TINY = ["experiment=tiny", "eval.every=0"]


def start(run_dir, *overrides):
    """What ``optionrl-train`` does with this command line (composed config + its overrides)."""
    args = [*TINY, f"run_dir={run_dir}", *overrides]
    return run(compose_config(args), overrides=args)


def steps(run_dir, name="stage"):
    with (run_dir / "logs" / "optionrl" / "scalars" / f"{name}.csv").open() as f:
        return [int(row[0]) for row in csv.reader(f)]


def test_merge_overrides_replaces_keys_and_keeps_the_rest():
    saved = ["experiment=tiny", "algo.lr=1e-4", "+stage.stages.0.max_frames=64", "seed=0"]
    new = ["algo.lr=3e-4", "stage.stages.0.max_frames=128"]
    assert merge_overrides(saved, new) == ["experiment=tiny", "seed=0", *new]
    # budgets of one invocation are not inherited; run settings such as total_frames are
    saved = ["max_iterations=1", "max_minutes=5", "total_frames=256", "resume=auto"]
    assert merge_overrides(saved, ["resume=auto"]) == ["total_frames=256", "resume=auto"]


def test_config_differences_lists_changed_added_and_removed_leaves():
    diff = config_differences({"a": {"b": 1, "c": [1, 2]}, "d": 0}, {"a": {"b": 2, "c": [1]}})
    keys = [key for key, _, _ in diff]
    assert keys == ["a.b", "a.c.1", "d"]


def test_keys_added_since_the_run_was_saved_are_accepted_only_switched_off():
    saved = {"algo": {"lr": 0.1}, "env": {"factory": {"max_steps": 5}}}
    factory = {"max_steps": 5, "tonic_filter": None}
    newer = {"algo": {"lr": 0.1, "interest": False}, "env": {"factory": factory}}
    assert len(check_resume_config(saved, newer, "run.pt")) == 2  # accepted, and reported
    for value in ({"mode": "lowpass"}, True, 0):
        switched_on = {**newer, "env": {"factory": {**factory, "tonic_filter": value}}}
        with pytest.raises(CheckpointError, match=r"env\.factory\.tonic_filter"):
            check_resume_config(saved, switched_on, "run.pt")


def test_changed_learning_rate_is_refused_with_the_difference(tmp_path):
    start(tmp_path)
    with pytest.raises(CheckpointError, match=r"algo\.lr: saved 0\.0003, requested 0\.001"):
        start(tmp_path, "resume=auto", "algo.lr=1e-3", "total_frames=256")
    with pytest.raises(CheckpointError, match=r"algo\.gamma: saved 0\.99, requested 0\.9"):
        start(tmp_path, "resume=auto", "algo.gamma=0.9", "total_frames=256")
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["counters"]["frames"] == 128


def test_documented_changes_take_effect_and_are_recorded(tmp_path):
    start(tmp_path)
    metrics = start(tmp_path, "resume=auto", "total_frames=256", "checkpoint.every=2")
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 256 and metrics["stage"] == 0.0
    assert state["config"]["total_frames"] == 256
    assert state["config"]["checkpoint"]["every"] == 2
    assert set(RESUME_MAY_CHANGE) >= {"total_frames", "max_minutes", "stop_when", "logger"}


def test_resume_with_only_the_path_restores_the_saved_config(tmp_path):
    # the first run's command line chose Four Rooms (experiment=tiny); the resume names none of
    # it and still continues the same run, with the same env and network
    start(tmp_path / "a", "algo.hidden=[8,8]")
    resume = f"resume={tmp_path / 'a' / 'checkpoints' / 'last.pt'}"
    args = [resume, f"run_dir={tmp_path / 'b'}", "total_frames=192"]
    run(compose_config(args), overrides=args)
    state = load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")
    assert state["config"]["algo"]["hidden"] == [8, 8]
    assert state["config"]["env"]["factory"]["_target_"].endswith("FourRoomsEnv")
    assert state["counters"]["frames"] == 192


def test_stage_schedule_additions_are_accepted(tmp_path):
    start(tmp_path)
    start(tmp_path, "resume=auto", "total_frames=192", "+stage.stages.0.max_frames=1000")
    config = load_checkpoint(tmp_path / "checkpoints" / "last.pt")["config"]
    assert config["stage"]["stages"][0]["max_frames"] == 1000


def test_resume_auto_starts_fresh_then_continues(tmp_path):
    start(tmp_path, "resume=auto", "max_iterations=1")
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["counters"]["iteration"] == 1
    start(tmp_path, "resume=auto", "max_iterations=1")
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["counters"]["iteration"] == 2
    assert steps(tmp_path) == [64, 128]


def test_resume_into_a_new_run_dir_writes_there_with_the_history(tmp_path):
    old, new = tmp_path / "old", tmp_path / "new"
    start(old)
    before = (old / "logs" / "optionrl" / "scalars" / "stage.csv").read_text()
    start(new, f"resume={old / 'checkpoints' / 'last.pt'}", "total_frames=192")
    assert (new / "checkpoints" / "last.pt").is_file()
    assert steps(new) == [64, 128, 192]  # the history came along, the new rows follow
    assert (old / "logs" / "optionrl" / "scalars" / "stage.csv").read_text() == before
    assert load_checkpoint(new / "checkpoints" / "last.pt")["config"]["run_dir"] == str(new)


def test_rows_logged_after_the_last_checkpoint_are_not_duplicated(tmp_path):
    # iteration 3 was logged, then the run died before its checkpoint: resuming from the
    # iteration-2 checkpoint must log step 192 once, not twice
    start(tmp_path, "total_frames=192", "checkpoint.keep_every=1")
    assert steps(tmp_path) == [64, 128, 192]
    shutil.copy(tmp_path / "checkpoints" / "iter_000002.pt", tmp_path / "checkpoints" / "last.pt")
    start(tmp_path, "resume=auto", "total_frames=192", "checkpoint.keep_every=1")
    for name in ("stage", "option_duration", "train/loss_objective"):
        assert steps(tmp_path, name) == [64, 128, 192], name


def test_hydra_config_dir_records_the_resumed_overrides(tmp_path):
    # the checkpoint keeps the merged command line, so a second resume starts from it
    start(tmp_path, "algo.hidden=[8,8]")
    start(tmp_path, "resume=auto", "total_frames=192")
    overrides = load_checkpoint(tmp_path / "checkpoints" / "last.pt")["overrides"]
    assert "algo.hidden=[8,8]" in overrides and "total_frames=192" in overrides
    assert yaml.safe_load(yaml.safe_dump(overrides)) == overrides


def test_resuming_a_run_saved_before_the_paper_kf_default_says_how():
    """Runs saved with ``env.factory.snake: {}`` are on the lagged snake; today's default adds
    ``fill_rate``: the refusal names the override that continues them."""
    saved = {"env": {"factory": {"snake": {}}}}
    requested = {"env": {"factory": {"snake": {"fill_rate": 3.5}}}}
    with pytest.raises(
        CheckpointError,
        match=r"fill_rate: saved <absent>, requested 3.5 .*snake@env.factory.snake=lagged",
    ):
        check_resume_config(saved, requested, "old.pt")
    assert check_resume_config(saved, {"env": {"factory": {"snake": {}}}}, "old.pt") == []


def test_saved_value_appends_replay_as_add_or_override():
    """A run saved with ``+env.factory.snake.fill_rate=3.5`` (before paper_kf was the default)
    must still resume now that the default config holds the key; group appends stay as saved."""
    saved = [
        "experiment=snake_ppoc",
        "+env.factory.snake.fill_rate=3.5",
        "+stage.stages.0.until={task_passed_final:1}",
        "++a.b=1",
        "+logger=wandb",
        "+snake@env.factory.snake=lagged",
        "max_minutes=40",
    ]
    assert merge_overrides(saved, ["total_frames=10"]) == [
        "experiment=snake_ppoc",
        "++env.factory.snake.fill_rate=3.5",
        "++stage.stages.0.until={task_passed_final:1}",
        "++a.b=1",
        "+logger=wandb",
        "+snake@env.factory.snake=lagged",
        "total_frames=10",
    ]
    cfg = compose_config(merge_overrides(saved[:3], ["run_dir=/tmp/unused"]))
    assert (
        cfg.env.factory.snake.fill_rate == 3.5 and cfg.stage.stages[0].until.task_passed_final == 1
    )


def test_sweep_directory_names_leave_out_exactly_what_a_resume_may_change():
    from omegaconf import OmegaConf

    from optionrl.apps.resume import SWEEP_EXCLUSIONS_RESOLVER, sweep_dirname_excluded

    train_yaml = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "train.yaml")
    node = train_yaml.hydra.job.config.override_dirname
    # one list: the yaml names the resolver, not the keys
    assert OmegaConf.to_container(node)["exclude_keys"] == f"${{{SWEEP_EXCLUSIONS_RESOLVER}:}}"
    excluded = list(node.exclude_keys)
    assert excluded == sweep_dirname_excluded()
    for key in RESUME_MAY_CHANGE:  # each key, or every field of a section, is left out
        assert key in excluded or any(k.startswith(f"{key}.") for k in excluded), key
    assert {"checkpoint.every", "checkpoint.keep_every", "init.checkpoint"} <= set(excluded)
    assert "seed" not in excluded and "algo.lr" not in excluded
