"""``evaluate(episodes=N)`` and ``optionrl-eval episodes=N`` count exactly N episodes: the first
N to end, by step then by env, however many a batched env ends at once."""

import os
import subprocess
import sys

import torch
from torchrl.envs import GymEnv, RewardSum, SerialEnv, StepCounter, TransformedEnv

from optionrl.apps.eval import run_eval
from optionrl.apps.train import compose_config, run
from optionrl.train.evaluation import evaluate, first_finished


def _env():
    env = TransformedEnv(SerialEnv(4, lambda: GymEnv("Pendulum-v1")), StepCounter(5))
    env.append_transform(RewardSum())
    env.set_seed(0)
    return env


def test_the_first_n_episodes_to_end_are_the_ones_counted():
    env = _env()
    try:

        def policy(td):
            return td.set("action", torch.zeros(*td.shape, 1))

        for episodes in (1, 3, 5, 8):
            metrics = evaluate(env, policy, max_steps=12, episodes=episodes)
            assert metrics["eval/episodes"] == episodes
        env.set_seed(0)
        rollout = env.rollout(12, policy, break_when_any_done=False)
        returns, lengths = first_finished(rollout)
        # 4 envs end at step 4, then again at step 9: env 0, 1, 2, 3, then env 0, 1, 2, 3
        assert lengths.tolist() == [5.0] * 8
        ended = rollout["next", "episode_reward"].squeeze(-1)
        assert torch.equal(returns[:4], ended[:, 4]) and torch.equal(returns[4:], ended[:, 9])
        env.set_seed(0)
        three = evaluate(env, policy, max_steps=12, episodes=3)
        assert three["eval/episode_return"] == ended[:3, 4].mean().item()
    finally:
        env.close()


def test_optionrl_eval_runs_the_episodes_asked_for(tmp_path):
    overrides = ["experiment=tiny", "eval.every=0", f"run_dir={tmp_path / 'run'}"]
    run(compose_config(overrides), overrides=overrides)
    checkpoint = tmp_path / "run" / "checkpoints" / "last.pt"
    for episodes in (1, 3):
        cfg = compose_config(
            [
                f"checkpoint={checkpoint}",
                f"episodes={episodes}",
                "max_steps=60",
                f"output={tmp_path / f'eval{episodes}' / 'metrics.json'}",
            ],
            config_name="eval",
        )
        assert run_eval(cfg)["eval/episodes"] == episodes


def test_importing_the_snake_headless_prints_no_glfw_warning():
    environment = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
    result = subprocess.run(
        [sys.executable, "-c", "import optionrl_envs.tasks.snake_goal"],
        capture_output=True,
        text=True,
        timeout=120,
        env=environment,
    )
    assert result.returncode == 0, result.stderr
    assert "DISPLAY" not in result.stderr and "GLFW" not in result.stderr
