"""Smoke test of the single-env MuJoCo step benchmark (timings are printed, not tested)."""

import json

import pytest
import torch

from benchmarks import gym_step as benchmark


def test_one_round_reports_every_part_and_the_derived_rates(capsys):
    threads = torch.get_num_threads()
    try:
        result = benchmark.main(["--algos", "ppoc", "--steps", "2", "--rounds", "1", "--json"])
    finally:
        torch.set_num_threads(threads)
    printed = json.loads(capsys.readouterr().out)  # exactly one JSON object
    assert printed == result and printed["env"] == "HalfCheetah-v5"
    part = printed["ppoc"]
    for key in ("raw_step_us", "torchrl_step_us", "env_step_us", "policy_us", "update_us"):
        assert part[key] > 0, key
    frames = 1e6 / (part["env_step_us"] + part["policy_us"])
    assert part["collect_frames_per_s"] == pytest.approx(frames)
    # mujoco_ppo's batch: 2048 frames, 10 epochs of minibatches of 64 = 320 updates
    assert part["learn_s_per_batch"] == pytest.approx(320 * part["update_us"] / 1e6)
    bound = 2048 / (2048 / frames + part["learn_s_per_batch"])
    assert part["frames_per_s_bound"] == pytest.approx(bound)


@pytest.mark.slow
def test_the_compiled_parts_are_timed_beside_the_eager_ones(capsys):
    threads = torch.get_num_threads()
    try:
        args = ["--algos", "ppo", "--steps", "2", "--rounds", "1", "--compile", "--json"]
        part = benchmark.main(args)["ppo"]
    finally:
        torch.set_num_threads(threads)
        torch._dynamo.reset()
    assert part["policy_compiled_us"] > 0 and part["update_compiled_us"] > 0
    collect_s = 2048 * (part["env_step_us"] + part["policy_compiled_us"]) / 1e6
    bound = 2048 / (collect_s + 320 * part["update_compiled_us"] / 1e6)
    assert part["frames_per_s_bound_compiled"] == pytest.approx(bound)
