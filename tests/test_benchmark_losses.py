"""Smoke test of the loss benchmark script (timings are printed by the script, not tested)."""

import json

import torch

from benchmarks import losses as benchmark


def test_benchmark_quick_json_reports_every_ratio(capsys):
    threads = torch.get_num_threads()
    try:
        result = benchmark.main(["--quick", "--json"])
    finally:
        torch.set_num_threads(threads)
    printed = json.loads(capsys.readouterr().out)  # exactly one JSON object
    assert printed == result
    names = set(benchmark.BENCHMARKS)
    for key in ("ratios", "ratios_cpu", "timings_us", "repeats"):
        assert set(printed[key]) == names, key
    for timings in printed["timings_us"].values():
        assert set(timings) == {"ours", "theirs", "ours_cpu", "theirs_cpu"}
    assert all(isinstance(v, float) for v in printed["ratios"].values())
    assert set(printed["repeats"].values()) == {1}
    assert {"threads", "options", "torch", "load_average_1min_at_start"} <= set(printed)
    assert printed["ppoc_loss_ratio"] == printed["ratios_cpu"]["ppoc_loss"]
    assert printed["executor_ratio_b64"] == printed["ratios_cpu"]["executor_b64"]
    assert printed["option_gae_ratio"] == printed["ratios_cpu"]["option_gae"]
