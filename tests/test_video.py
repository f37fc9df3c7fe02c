"""Videos: ``record_video`` writes one frame per step from the env's ``render_frame`` hook, and
``optionrl-eval video=true`` puts an MP4 next to the metrics."""

import imageio.v3 as iio
import numpy as np
import pytest
from hydra import compose, initialize_config_module
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.transforms import StepCounter

from optionrl.apps.eval import run_eval
from optionrl.apps.train import compose_config, run
from optionrl.train.video import record_video
from optionrl_envs.four_rooms import GOAL_RGB, WALKER_RGB, FourRoomsEnv


def random_policy(env):
    def act(td):
        return td.set("action", env.action_spec.rand())

    return act


def test_four_rooms_frame_shows_goal_and_walkers():
    env = FourRoomsEnv(2, seed=0)
    env.reset()
    frame = env.render_frame(pixels_per_cell=4)
    assert frame.dtype == np.uint8 and frame.shape == (13 * 4, 13 * 4, 3)
    colours = {tuple(c) for c in frame.reshape(-1, 3)}
    assert GOAL_RGB in colours and WALKER_RGB in colours


def test_record_video_writes_one_frame_per_step(tmp_path):
    env = TransformedEnv(FourRoomsEnv(1, seed=0, max_steps=5), StepCounter())
    path = record_video(env, random_policy(env), tmp_path / "v.mp4", steps=12, fps=10)
    frames = iio.imread(path)
    assert frames.shape == (13, 13 * 16, 13 * 16, 3)  # the first frame + one per step
    assert frames.std() > 0


def test_an_env_that_cannot_render_is_a_clear_error(tmp_path):
    env = GymEnv("Pendulum-v1")
    with pytest.raises(ValueError, match="has no render_frame"):
        record_video(env, random_policy(env), tmp_path / "v.mp4", steps=2)
    assert not (tmp_path / "v.mp4").exists()


def test_eval_writes_the_video_next_to_the_metrics(tmp_path):
    run(compose_config(["experiment=tiny", "eval.every=0", f"run_dir={tmp_path / 'run'}"]))
    ckpt = tmp_path / "run" / "checkpoints" / "last.pt"
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        cfg = compose(
            "eval",
            overrides=[
                f"checkpoint={ckpt}",
                f"output={tmp_path / 'eval' / 'metrics.json'}",
                "episodes=1",
                "max_steps=20",
                "video=true",
                "video_steps=8",
            ],
        )
    metrics = run_eval(cfg)
    frames = iio.imread(tmp_path / "eval" / "video.mp4")
    assert metrics["video"].endswith("video.mp4") and frames.shape[0] == 9  # 1 + 8 steps
