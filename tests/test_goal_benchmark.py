"""Smoke test of the goal env benchmark's loop-vs-env timer (numbers are printed, not tested)."""

from benchmarks.goal_env import env_fps, loop_and_env, steering_controller


def test_loop_and_env_time_both_sides():
    # experiment=tiny: Four Rooms, 64 frames per iteration; any experiment can be timed.
    rates = loop_and_env("tiny", num_envs=2, iterations=1, steps=2, curriculum="quick")
    assert rates["loop"] > 0 and rates["env"] > 0


def test_env_alone_is_built_like_the_trainers_env():
    # the natively batched snake gets env.num_envs through env.batch_arg, as in build_env
    assert env_fps("snake_quick", num_envs=2, steps=2, processes=1, threads=1) > 0


def test_steering_toward_the_goal_beats_steering_away():
    # theta_g > 0: the goal is to the left; a positive tonic bias turns the snake left.
    kwargs = {"steps": 300, "num_envs": 4, "curriculum": "paper", "randomize": False}
    toward = steering_controller(2.0, [0], **kwargs)
    away = steering_controller(-2.0, [0], **kwargs)
    assert toward[0] > 0.8 and away[0] < 0.3
