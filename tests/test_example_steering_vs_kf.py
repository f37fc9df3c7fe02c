"""examples/steering_vs_kf.py (issue 32 §4): its measurement helpers on hand-made paths, its grid
against the configs, and a --quick run with physical checks of the numbers."""

from __future__ import annotations

import importlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


@pytest.fixture(scope="module")
def svk():
    """The script module, imported the way the scripts import each other (examples/ on path)."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        yield importlib.import_module("steering_vs_kf")
    finally:
        sys.path.remove(str(EXAMPLES))


def circle_after_line(omega: float, speed: float, t_switch: float, period: float, wiggle: float):
    """COM path: straight along +x at ``speed`` until t_switch, then a circle turned at omega
    (+ = counter-clockwise) at the same speed, plus a P-periodic sideways wiggle along y."""
    t = np.arange(0.0, t_switch + 60.0, 0.01)
    s = np.clip(t - t_switch, 0.0, None)
    radius = speed / omega
    x = np.where(t < t_switch, speed * t, speed * t_switch + radius * np.sin(omega * s))
    y = np.where(t < t_switch, 0.0, radius * (1.0 - np.cos(omega * s)))
    y = y + wiggle * np.sin(2.0 * np.pi * t / period)
    return t, np.stack([x, y], axis=1)


def test_grid_is_the_union_of_the_snake_option_sets(svk):
    sets = [
        yaml.safe_load((REPO / "conf/env/snake_goal.yaml").read_text())["option_features"],
        *(
            yaml.safe_load((REPO / f"conf/experiment/{name}.yaml").read_text())["env"][
                "option_features"
            ]
            for name in ("snake_ppoc", "snake_dac")
        ),
    ]
    assert tuple(sorted({kf for s in sets for kf in s})) == svk.KF_GRID
    assert len(svk.row_layout(svk.KF_GRID, 4)) == 7 * (4 * 4 + 1)  # the protocol's 119 snakes


def test_heading_change_on_a_circle_by_hand(svk):
    omega, speed, t_s, period = -0.2, 0.05, 5.0, 0.8
    t, xy = circle_after_line(omega, speed, t_s, period, wiggle=0.01)
    turn = svk.heading_change(t, xy, t_s, period, (math.radians(45), math.radians(90)))
    # Once the centred chord lies on the circle, theta(t) = omega (t - t_s): the P-periodic
    # wiggle cancels over whole-period chords.
    for got, angle in zip(turn["times"], (45, 90), strict=True):
        assert got == pytest.approx(math.radians(angle) / abs(omega), abs=0.01)
    # Whole-period chords of the circle: 2 R sin(omega P / 2) per period.
    chord = 2 * speed / abs(omega) * math.sin(abs(omega) * period / 2)
    assert turn["distances"][0] == pytest.approx(chord / period * math.radians(45) / 0.2, rel=1e-3)
    assert np.all(turn["delta"][turn["centres"] > t_s + period] < 0)  # clockwise
    # Chord speed and turn rate of the same path: kappa = omega / v = 1 / R (up to the sinc).
    v = svk.chord_speed(t, xy, t_s + 1.0, period)
    assert v == pytest.approx(speed * math.sin(0.1 * period) / (0.1 * period), rel=1e-6)
    assert svk.turn_rate(t, xy, t_s + 1.0, period) == pytest.approx(omega, rel=1e-6)


def test_heading_change_is_censored_when_the_turn_is_too_slow(svk):
    t, xy = circle_after_line(0.01, 0.05, 5.0, 0.8, wiggle=0.0)  # 60 s x 0.01 rad/s = 34 deg
    turn = svk.heading_change(t, xy, 5.0, 0.8, (math.radians(45),))
    assert turn["times"] == [None] and turn["distances"] == [None]


def test_trend_ranks_censored_times_longest(svk):
    assert svk.trend((0.5, 0.75, 1.0), [1.0, 2.0, None]) == pytest.approx(1.0)
    assert svk.trend((0.5, 0.75, 1.0), [None, 2.0, 1.0]) == pytest.approx(-1.0)
    assert svk.trend((0.5, 1.0), [None, None]) is None
    assert svk.direction(-0.95, lower_is_better=False) == "smaller K_f better"
    assert svk.direction(0.95, lower_is_better=True) == "smaller K_f better"
    assert svk.direction(0.95, lower_is_better=False) == "smaller K_f worse"
    assert svk.direction(0.5, lower_is_better=False) == "no consistent dependence"
    assert svk.combined(["smaller K_f better", "smaller K_f worse"]) == "no consistent dependence"


def test_quick_run(svk, tmp_path):
    m = svk.main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "steering_vs_kf.png").stat().st_size > 50_000
    assert json.loads((tmp_path / "metrics.json").read_text())["kf_grid"] == list(m["kf_grid"])
    kfs = list(svk.QUICK_KF_GRID)
    assert m["kf_grid"] == kfs and m["snakes"] == len(kfs) * len(svk.RUNS)
    assert m["quick_note"] and set(m["verdict"].values()) == {"not judged (quick mode)"}
    assert not m["diverged"]
    for name in svk.RUNS:
        assert [r["kf"] for r in m["runs"][name]] == kfs
        for r in m["runs"][name]:
            assert set(r["time_to_turn_s"]) == {"45", "90"}
            assert math.isfinite(r["turn_rate_rad_s"]) and r["speed_m_s"] > 0
            assert r["curvature_rad_m"] == pytest.approx(r["turn_rate_rad_s"] / r["speed_m_s"])
    for kind in svk.INPUTS:
        assert len(m["summary"][kind]["abs_curvature_rad_m"]) == len(kfs)
    runs = m["runs"]
    for i in range(len(kfs)):
        paper = runs["biased_amplitude"][i]["turn_rate_rad_s"]
        mirror = runs["biased_amplitude_mirrored"][i]["turn_rate_rad_s"]
        reference = runs["reference"][i]["turn_rate_rad_s"]
        # Flexor-biased head turns clockwise (paper Fig. turn), its mirror counter-clockwise,
        # and the straight reference turns far less than either.
        assert paper < 0 < mirror
        assert abs(reference) < 0.3 * min(abs(paper), abs(mirror))
    # K_f is the speed lever of the paper_kf snake: the straight reference is faster at K_f = 1
    # than at 0.5 (a K_f mixed up between the batch's rows would break this).
    speeds = [r["speed_m_s"] for r in runs["reference"]]
    assert speeds[1] > 1.5 * speeds[0]
