"""Trainer + apps in-process: a tiny run, bit-identical resume, clear errors at startup."""

import json

import pytest
import torch
from hydra import compose, initialize_config_module

from optionrl.apps.eval import run_eval
from optionrl.apps.train import run
from optionrl.train.checkpoint import CheckpointError, load_checkpoint

PENDULUM_PPO = [
    "algo=ppo",
    "algo.hidden=[16,16]",
    "algo.epochs=1",
    "env.num_envs=1",
    "total_frames=64",
    "collector.frames_per_batch=64",
    "eval.every=0",
    "progress_bar=false",
]
STAGES = ["stage=fixed_then_free", "stage.stages.0.max_frames=192"]


def tiny_cfg(run_dir, *overrides):
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        return compose("train", overrides=["experiment=tiny", f"run_dir={run_dir}", *overrides])


def test_tiny_run_writes_checkpoint_and_logs(tmp_path):
    metrics = run(tiny_cfg(tmp_path))
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert state["counters"] == {
        "frames": 128,
        "episodes": state["counters"]["episodes"],
        "iteration": 2,
        "wall_time": state["counters"]["wall_time"],
    }
    assert 0 < state["counters"]["wall_time"] == pytest.approx(60 * metrics["wall_time_min"])
    for key in ("option_usage/0", "option_duration", "termination_rate", "task_goal"):
        assert key in metrics
    assert (tmp_path / "logs" / "optionrl" / "scalars" / "option_duration.csv").is_file()
    assert json.loads((tmp_path / "last_metrics.json").read_text())["stage"] == 0.0
    # where the last batch's time went: waiting for the collector, then learning on it
    collect, learn = metrics["time/collect_s"], metrics["time/learn_s"]
    assert collect > 0 and learn > 0
    assert metrics["frames_per_s"] == pytest.approx(64 / (collect + learn))
    assert collect + learn < 60 * metrics["wall_time_min"]  # one of the two batches


def test_max_minutes_and_stop_when_end_the_run_early(tmp_path):
    # experiment=tiny runs 2 iterations; each limit below ends it after the first
    # (option_duration, in steps, is >= 1 from the first batch on).
    for name, override in {
        "minutes": "max_minutes=1e-6",
        "metric": "stop_when=option_duration",
    }.items():
        run(tiny_cfg(tmp_path / name, override))
        state = load_checkpoint(tmp_path / name / "checkpoints" / "last.pt")
        assert state["counters"]["iteration"] == 1, name


def test_stage_until_switches_on_a_logged_metric(tmp_path):
    # option_duration (steps) is >= 1 from the first batch: stage 2 starts after iteration 1.
    run(tiny_cfg(tmp_path, "stage=fixed_then_free", "+stage.stages.0.until={option_duration: 1}"))
    schedule = load_checkpoint(tmp_path / "checkpoints" / "last.pt")["schedule"]
    assert schedule["index"] == 1 and schedule["transitions"][0]["frames"] == 64


def test_stop_when_typo_is_reported(tmp_path, caplog):
    with caplog.at_level("WARNING", logger="optionrl.train.trainer"):
        run(tiny_cfg(tmp_path, "stop_when=option_durations"))
    assert "stop_when='option_durations' was not logged" in caplog.text
    assert "did you mean ['option_duration'" in caplog.text


def test_resume_is_bit_identical(tmp_path):
    straight, split = tmp_path / "straight", tmp_path / "split"
    run(tiny_cfg(straight, "total_frames=256", *STAGES))
    run(tiny_cfg(split, "total_frames=256", "max_iterations=2", *STAGES))
    half = load_checkpoint(split / "checkpoints" / "last.pt")
    assert half["counters"]["frames"] == 128 and half["schedule"]["index"] == 0
    resume = f"resume={split / 'checkpoints' / 'last.pt'}"
    run(tiny_cfg(split / "resumed", "total_frames=256", resume, *STAGES))

    a = load_checkpoint(straight / "checkpoints" / "last.pt")
    b = load_checkpoint(split / "resumed" / "checkpoints" / "last.pt")
    clock = ("wall_time",)  # the only counter that differs: it adds up both invocations
    counts_a, counts_b = (
        {k: v for k, v in x["counters"].items() if k not in clock} for x in (a, b)
    )
    assert counts_a == counts_b and a["counters"]["frames"] == 256
    assert b["counters"]["wall_time"] > half["counters"]["wall_time"] > 0
    assert a["schedule"] == b["schedule"] and a["schedule"]["index"] == 1  # switched at 192
    assert a["env_task_state"]["base.env"]["goal"] == b["env_task_state"]["base.env"]["goal"]
    assert a["model"].keys() == b["model"].keys()
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])


def test_resume_with_other_algorithm_is_a_clear_error(tmp_path):
    run(tiny_cfg(tmp_path / "a"))
    resume = f"resume={tmp_path / 'a' / 'checkpoints' / 'last.pt'}"
    with pytest.raises(CheckpointError, match=r"algo\.name: saved 'ppoc', requested 'oc'"):
        run(tiny_cfg(tmp_path / "b", "algo=oc", "algo.hidden=[16,16]", resume))


def test_resume_with_other_network_is_a_clear_error(tmp_path):
    run(tiny_cfg(tmp_path / "a"))
    resume = f"resume={tmp_path / 'a' / 'checkpoints' / 'last.pt'}"
    with pytest.raises(CheckpointError, match=r"algo\.hidden\.0: saved 16, requested 8"):
        run(tiny_cfg(tmp_path / "b", "algo.hidden=[8,8]", "total_frames=256", resume))


def test_unknown_fixed_option_is_a_clear_error(tmp_path):
    cfg = tiny_cfg(tmp_path, "stage=fixed_then_free", "stage.stages.0.fixed_option=5")
    with pytest.raises(ValueError, match="fixed_option 5 is not a valid option index"):
        run(cfg)


def eval_cfg(*overrides):
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        return compose("eval", overrides=list(overrides))


def test_eval_writes_metrics_json_under_outputs_not_next_to_the_checkpoint(tmp_path, monkeypatch):
    run(tiny_cfg(tmp_path / "run"))
    ckpt = tmp_path / "run" / "checkpoints" / "last.pt"
    monkeypatch.chdir(tmp_path)
    metrics = run_eval(eval_cfg(f"checkpoint={ckpt}", "episodes=1", "max_steps=30"))
    written = json.loads((tmp_path / "outputs/eval/run_last/rollout/metrics.json").read_text())
    assert written == metrics and metrics["frames"] == 128.0
    assert sorted(p.name for p in ckpt.parent.iterdir()) == ["last.pt"]
    assert "eval/episode_return" in metrics


def test_eval_on_env_with_other_observation_shape_names_both_shapes(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default output goes under ./outputs
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        train_cfg = compose("train", overrides=[f"run_dir={tmp_path}", *PENDULUM_PPO])
    run(train_cfg)
    ckpt = tmp_path / "checkpoints" / "last.pt"
    cfg = eval_cfg(f"checkpoint={ckpt}", "+env_overrides.factory.env_name=MountainCarContinuous-v0")
    with pytest.raises(ValueError, match=r"the env produces \(2,\) but the policy expects \(3,\)"):
        run_eval(cfg)


def test_eval_of_corrupt_checkpoint_says_which_file(tmp_path):
    bad = tmp_path / "last.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"last\.pt is corrupt"):
        run_eval(eval_cfg(f"checkpoint={bad}"))
