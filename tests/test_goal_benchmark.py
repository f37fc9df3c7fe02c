"""Smoke test of the goal env benchmark's loop-vs-env timer (numbers are printed, not tested)."""

from envs.tasks.benchmark import loop_and_env


def test_loop_and_env_time_both_sides():
    # experiment=tiny: Four Rooms, 64 frames per iteration; any experiment can be timed.
    rates = loop_and_env("tiny", num_envs=2, iterations=1, steps=2, curriculum="quick")
    assert rates["loop"] > 0 and rates["env"] > 0
