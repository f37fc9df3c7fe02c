"""The snake goal env faces: TorchRL factory specs and transforms, trainer task hooks and a tiny
training run with resume, Hydra experiment configs, and the Gymnasium face."""

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from hydra import compose, initialize_config_module
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

import optionrl_envs.tasks
from optionrl.apps.experiment import build_experiment
from optionrl.apps.train import run
from optionrl.train.checkpoint import load_checkpoint, save_checkpoint
from optionrl.train.task_hooks import collect_task_state, restore_task_state, task_metrics
from optionrl_envs.tasks.snake_goal import load_curriculum, make_snake_goal_env

QUICK = load_curriculum("quick")


def _env(**kwargs):
    kwargs = {"num_envs": 2, "curriculum": QUICK, "max_steps": 20, "seed": 0} | kwargs
    return make_snake_goal_env(**kwargs)


def test_factory_specs_and_observation_layout():
    env = _env(domain_randomization={"enabled": True})
    check_env_specs(env)
    spec = env.full_action_spec
    assert spec["action"].space.low.min().item() == -3.0 and "kf" in spec.keys()
    td = env.rollout(3)
    obs = td["next", "observation"]
    assert obs.shape == (2, 3, 12)
    parts = [td["next", key] for key in ("goal_state", "curvature", "prev_action")]
    torch.testing.assert_close(obs, torch.cat(parts, dim=-1))


def test_longer_snake_has_longer_observation():
    env = _env(num_envs=1, snake={"n_links": 6}, domain_randomization={"enabled": True})
    td = env.rollout(2)
    assert td["next", "observation"].shape == (1, 2, 4 + 2 * 6)
    assert env.full_action_spec["action"].shape == (1, 6)


def test_actions_are_clamped_and_fixed_kf_removes_the_kf_action():
    env = _env(fixed_kf=1.0)
    check_env_specs(env)
    assert "kf" not in env.full_action_spec.keys()
    td = env.reset()
    td["action"] = torch.full((2, 4), 10.0)
    out = env.step(td)
    expected = torch.full((2, 4), 1 / (1 + np.exp(-3.0)), dtype=torch.float32)
    torch.testing.assert_close(out["next", "prev_action"], expected)
    with pytest.raises(ValueError, match="outside the env's range"):
        _env(fixed_kf=2.0)


def test_fixed_kf_env_steps_before_its_specs_were_ever_read():
    # An eval env (nobody reads its specs before env.rollout) crashed the snake_ppo run here.
    env = _env(fixed_kf=0.75)
    drive, seen = env.base_env.sim.drive, []
    advance = drive.advance
    drive.advance = lambda action, kf: seen.append(np.asarray(kf)) or advance(action, kf)
    td = env.reset()
    td["action"] = torch.zeros(2, 4)
    env.step(td)
    np.testing.assert_allclose(seen[0], 0.75)


def test_episode_is_the_time_limit_not_the_goal_task():
    env = _env(max_steps=5)
    td = env.rollout(12, break_when_any_done=False)
    done = td["next", "done"][0, :, 0]
    assert done.nonzero().flatten().tolist() == [4, 9]
    assert not td["next", "terminated"].any()


def test_task_state_and_metrics_through_trainer_hooks():
    env = TransformedEnv(_env(), Compose(StepCounter(), RewardSum()))
    env.rollout(3)
    task = env.base_env.task
    task.tracking.tracker.level = 2
    state = collect_task_state(env)
    assert list(state) == ["base.env"]
    other = TransformedEnv(_env(seed=5), Compose(StepCounter(), RewardSum()))
    restore_task_state(other, state)
    assert other.base_env.task.tracking.level == 2
    metrics = task_metrics(other)
    assert metrics["task_level"] == 2.0 and "task_count" in metrics


def test_a_warm_start_takes_the_curriculum_level_only():
    """restore_task_state(..., warm_start=True): another run's level, not its task counts, its
    passed flag, its success window or its goal RNG."""
    source = TransformedEnv(_env(seed=3), Compose(StepCounter(), RewardSum()))
    tracking = source.base_env.task.tracking
    tracking.tracker.record([True] * 3)
    tracking.tracker.level, tracking.tracker.passed_final = 2, True
    tracking.counts["reached"] = 40
    state = collect_task_state(source)
    env = TransformedEnv(_env(seed=5), Compose(StepCounter(), RewardSum()))
    own = collect_task_state(env)["base.env"]["tracking"]
    restore_task_state(env, state, warm_start=True)
    after = collect_task_state(env)["base.env"]["tracking"]
    assert after["tracker"] == {"level": 2, "passed_final": False, "outcomes": []}
    assert after["counts"] == own["counts"] and after["rng"] == own["rng"]
    assert env.base_env.task.metrics()["task_level"] == 2.0


def _compose(*overrides):
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        return compose("train", overrides=list(overrides))


@pytest.mark.parametrize("experiment", ["snake_quick", "snake_ppoc", "snake_ppo"])
def test_experiment_configs_build_env_and_policy(experiment):
    cfg = _compose(f"experiment={experiment}", "env.num_envs=2")
    # builds env, policy (checked on the env) and schedule: stage/paper needs K_f = 1.0 among
    # the option features
    built = build_experiment(cfg, with_eval_env=False)
    if experiment == "snake_ppoc":
        assert 1.0 in cfg.env.option_features and list(cfg.algo.hidden) == [128, 128]
        assert cfg.env.factory.curriculum.levels[-1].goal_radius == 0.175
        assert cfg.env.factory.domain_randomization.enabled
        assert built.options.n_options == 6  # one option per K_f value
    built.close()


def test_tiny_snake_run_checkpoints_and_resumes_task_state(tmp_path):
    tiny = [
        "experiment=snake_quick",
        "env.num_envs=2",
        "env.factory.max_steps=16",
        "algo.hidden=[16,16]",
        "algo.epochs=1",
        "algo.minibatch_size=32",
        "collector.frames_per_batch=32",
        "checkpoint.every=1",
    ]
    run(_compose(*tiny, "total_frames=64", f"run_dir={tmp_path / 'a'}"))
    path = tmp_path / "a" / "checkpoints" / "last.pt"
    state = load_checkpoint(path)
    tracking = state["env_task_state"]["base.env"]["tracking"]
    tracking["tracker"]["level"] = 2  # as if the run had climbed two levels
    tracking["counts"]["reached"] = 77
    save_checkpoint(path, {k: v for k, v in state.items() if k != "format_version"})
    metrics = run(_compose(*tiny, "total_frames=96", f"resume={path}", f"run_dir={tmp_path}/b"))
    assert metrics["task_level"] >= 2.0 and metrics["task_reached"] >= 77.0


def test_gymnasium_face_registers_and_passes_check_env():
    assert optionrl_envs.tasks.GYM_ID in gymnasium.registry
    env = gymnasium.make(optionrl_envs.tasks.GYM_ID, curriculum="quick")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs, again)
    assert obs.shape == (12,) and info["curriculum_level"] == 0
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and not terminated and not truncated
    with pytest.raises(ValueError, match="action must have shape"):
        env.unwrapped.step(np.zeros(3))
