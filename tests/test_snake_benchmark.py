"""Smoke test of the env benchmark script (numbers are printed by the script, not tested)."""

import json

import pytest

from benchmarks import snake_env as benchmark


@pytest.mark.slow
def test_benchmark_quick_prints_all_keys(capsys):
    result = benchmark.main(["--quick", "--json", "--threads", "2"])
    keys = {
        "raw_bound",
        "raw_bound_all_cores",
        "batched",
        "batched_all_cores",
        "dm_control_wrapper",
        "physics_bound",
        "physics_bound_all_cores",
    }
    assert set(result) >= keys
    assert set(result["batched"]) == set(result["batched_all_cores"]) == {1, 4, 16, 64}
    assert all(v > 0 for v in result["batched"].values())
    # the physics call is part of every step: its bound is above the env's rate, never below
    for b, rate in result["batched"].items():
        assert result["physics_bound"][b] >= rate
        assert result["physics_bound_all_cores"][b] >= result["batched_all_cores"][b]
    assert result["snake"] == "paper_kf"
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert json.loads(last)["ratios"].keys() >= {
        "batched_all_cores_vs_raw_bound_all_cores",
        "batched_vs_physics_bound",
        "batched_all_cores_vs_physics_bound_all_cores",
    }
