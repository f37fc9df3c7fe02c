"""Smoke test of the goal env benchmark's training-loop timer (numbers are printed, not tested)."""

from envs.tasks.benchmark import loop_throughput


def test_loop_throughput_times_the_requested_iterations():
    # experiment=tiny: Four Rooms, 64 frames per iteration; any experiment can be timed.
    assert loop_throughput("tiny", num_envs=2, iterations=1) > 0
