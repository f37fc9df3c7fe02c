"""examples/four_rooms_termination.py: the hallway region by hand, the maps of a known head, and
the quick run's figure and metrics."""

import json

import numpy as np
import pytest
from example_loader import load_example


@pytest.fixture(scope="module")
def example():
    return load_example("four_rooms_termination.py")


def test_the_four_doorways_of_the_layout(example):
    doorways, region = example.hallway_region()
    # read off LAYOUT: the gaps in the inner walls (row, col)
    assert sorted(zip(*np.nonzero(doorways), strict=True)) == [(3, 6), (6, 2), (7, 9), (10, 6)]
    # each doorway has exactly two open neighbours, one in each room it joins
    assert int(region.sum()) == 4 * 3


def test_hallway_means_by_hand(example):
    _, region = example.hallway_region()
    open_mask = example.parse_layout()[0].numpy()
    maps = np.where(open_mask, 0.1, np.nan)[None].repeat(2, 0)
    maps[1][region] = 0.9
    means = example.hallway_means(maps)
    assert means[0] == pytest.approx({"hallway_region": 0.1, "other_cells": 0.1})
    assert means[1] == pytest.approx({"hallway_region": 0.9, "other_cells": 0.1})


def test_quick_run_writes_maps_and_verdicts(example, tmp_path):
    metrics = example.main(
        ["--quick", "--root", str(tmp_path / "runs"), "--out", str(tmp_path), "--seeds", "0"]
    )
    out = tmp_path / "oc"
    assert (tmp_path / "runs" / "oc" / "seed=0" / "checkpoints" / "last.pt").is_file()
    assert (out / "termination_maps.png").stat().st_size > 10_000
    assert json.loads((out / "metrics.json").read_text()) == metrics
    assert "not a measurement" in metrics["quick_run"]  # (examples/_common.py)
    per_option = metrics["seeds"]["0"]["per_option"]
    assert len(per_option) == 4  # four_rooms_oc's options
    for means in per_option:
        assert 0.0 < means["hallway_region"] < 1.0 and 0.0 < means["other_cells"] < 1.0
    margin = max(m["hallway_region"] - m["other_cells"] for m in per_option)
    assert metrics["seeds"]["0"]["largest_margin"] == pytest.approx(margin)
    verdict = margin >= example.HALLWAY_MARGIN
    assert metrics["seeds"]["0"]["concentrates_near_hallways"] == verdict
    assert metrics["seeds_concentrating"] == f"{int(verdict)} of 1"
