"""benchmarks/time_to_top.py: the bookkeeping with a stand-in trainer, and one real tiny run."""

import json

import pytest

from benchmarks import time_to_top as benchmark


def test_setups_alternate_per_seed_and_the_ratio_is_both_over_one(monkeypatch):
    calls = []

    def fake_run(experiment, seed, overrides, stop_when, total_frames, max_minutes):
        calls.append((seed, tuple(overrides)))
        minutes = 6.0 if overrides else 10.0  # both cores: 6 min, one core: 10 min
        return {"trainer_minutes": minutes, "frames": 1200, "reached": True, "process_minutes": 1}

    monkeypatch.setattr(benchmark, "time_run", fake_run)
    result = benchmark.measure(
        "snake_ppoc", [0, 1], "task_passed_final", 614_400, 60.0, ["both_cores"]
    )
    both = tuple(benchmark.SETUPS["both_cores"])
    assert calls == [(0, ()), (0, both), (1, both), (1, ())]
    assert result["both_cores_over_one_core"] == {"0": 0.6, "1": 0.6}
    assert result["both_cores_over_one_core_median"] == 0.6
    assert "both_cores_overlap_over_one_core" not in result
    assert result["runs"]["0"]["one_core"]["frames_per_s"] == 1200 / 600


def test_every_setup_is_timed_against_one_core_by_default(monkeypatch):
    def fake_run(experiment, seed, overrides, stop_when, total_frames, max_minutes):
        minutes = 10.0 - 2.0 * len(overrides)  # one core 10, multi 6, overlapped 4 min
        return {"trainer_minutes": minutes, "frames": 1, "reached": True, "process_minutes": 1}

    monkeypatch.setattr(benchmark, "time_run", fake_run)
    result = benchmark.measure("snake_ppoc", [0], "task_passed_final", 614_400, 60.0)
    assert set(result["runs"]["0"]) == set(benchmark.SETUPS)
    assert result["both_cores_over_one_core"] == {"0": 0.6}
    assert result["both_cores_overlap_over_one_core"] == {"0": 0.4}


def test_a_run_out_of_budget_has_no_ratio(monkeypatch):
    def fake_run(experiment, seed, overrides, stop_when, total_frames, max_minutes):
        reached = seed == 0 or not overrides  # seed 1 on both cores runs out of budget
        return {"trainer_minutes": 5.0, "frames": 100, "reached": reached, "process_minutes": 6}

    monkeypatch.setattr(benchmark, "time_run", fake_run)
    result = benchmark.measure(
        "snake_ppoc", [0, 1], "task_passed_final", 614_400, 60.0, ["both_cores"]
    )
    assert result["both_cores_over_one_core"] == {"0": 1.0, "1": None}
    assert result["both_cores_over_one_core_median"] == 1.0


@pytest.mark.slow
def test_one_real_run_per_setup_reads_the_trainers_records(capsys):
    # snake_quick for one 4096-frame batch: far from the top level, so the budget ends it
    result = benchmark.main(
        ["--experiment", "snake_quick", "--seeds", "0", "--total-frames", "4096", "--json"]
    )
    for run in result["runs"]["0"].values():
        assert run["frames"] == 4096 and not run["reached"]
        assert 0 < run["trainer_minutes"] < run["process_minutes"]
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == result
