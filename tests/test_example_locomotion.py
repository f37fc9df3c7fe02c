"""Tests of the locomotion figure scripts (examples/locomotion_map.py, examples/steering.py):
their measurement equations against hand-computed and independent references, and a --quick
smoke run of each script."""

from __future__ import annotations

import importlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from optionrl_envs.snake import SnakeConfig

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def scripts():
    """The example modules, imported the way the scripts import each other (examples/ on path)."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        yield (
            importlib.import_module("_common"),
            importlib.import_module("locomotion_map"),
            importlib.import_module("steering"),
        )
    finally:
        sys.path.remove(str(EXAMPLES))


# ------------------------------------------------------------------ ranks / Spearman
def test_average_ranks_by_hand(scripts):
    _, lm, _ = scripts
    np.testing.assert_array_equal(lm.average_ranks([10.0, 20.0, 20.0, 5.0]), [2.0, 3.5, 3.5, 1.0])
    np.testing.assert_array_equal(lm.average_ranks([1.0, 1.0, 1.0]), [2.0, 2.0, 2.0])


def test_spearman_matches_scipy_with_ties(scripts):
    _, lm, _ = scripts
    rng = np.random.default_rng(0)
    x = rng.integers(0, 8, size=200).astype(float)  # many ties
    y = x + rng.normal(0.0, 3.0, size=200)
    assert lm.spearman(x, y) == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)
    y_tied = np.round(y)
    assert lm.spearman(x, y_tied) == pytest.approx(stats.spearmanr(x, y_tied).statistic, abs=1e-12)


def test_spearman_is_rank_based(scripts):
    _, lm, _ = scripts
    x = np.array([0.1, 0.5, 0.2, 0.9])
    assert lm.spearman(x, np.exp(5 * x)) == pytest.approx(1.0)
    assert lm.spearman(x, -(x**3)) == pytest.approx(-1.0)
    # hand: ranks x = [1, 3, 2, 4], y = [1, 2, 3, 4]; sum d^2 = 2 -> 1 - 6*2/(4*15) = 0.8
    assert lm.spearman(x, np.array([1.0, 2.0, 3.0, 4.0])) == pytest.approx(0.8)


def test_spearman_rejects_bad_input(scripts):
    _, lm, _ = scripts
    with pytest.raises(ValueError, match="finite"):
        lm.spearman(np.array([1.0, np.nan, 2.0]), np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="equal length"):
        lm.spearman(np.array([1.0, 2.0]), np.array([1.0, 2.0, 3.0]))


# ------------------------------------------------------------------ sampling grid
def test_cell_centres_cover_the_paper_region(scripts):
    _, lm, _ = scripts
    np.testing.assert_allclose(lm.cell_centres(0.4, 0.8, 2), [0.5, 0.7])
    u = lm.cell_centres(*lm.AMPLITUDE_RANGE, 50)
    assert u[12] == pytest.approx(0.5)  # the reference curve is a grid row
    assert u[0] == pytest.approx(0.404) and u[-1] == pytest.approx(0.796)
    edges = lm.cell_edges(u, *lm.AMPLITUDE_RANGE)
    np.testing.assert_allclose(0.5 * (edges[1:] + edges[:-1]), u)
    with pytest.raises(ValueError, match=">= 1"):
        lm.cell_centres(0.0, 1.0, 0)


# ------------------------------------------------------------------ whole-period velocity
def test_whole_period_velocity_cancels_the_undulation(scripts):
    common, _, _ = scripts
    t = np.arange(0.0, 10.0 + 1e-9, 0.001)
    v = np.array([0.05, 0.12, -0.03])
    period = np.array([0.46, 1.07, 0.8])
    x = v * t[:, None] + 0.02 * np.sin(2 * np.pi * t[:, None] / period + 0.7) + 1.5
    got = common.whole_period_velocity(t, x, start=2.0, window=4.0, period=period)
    np.testing.assert_allclose(got, v, atol=1e-6)
    # A plain 4 s window (not whole periods) is biased by the undulation: the test can fail.
    plain = (np.interp(6.0, t, x[:, 1]) - np.interp(2.0, t, x[:, 1])) / 4.0
    assert abs(plain - v[1]) > 1e-4


def test_whole_period_velocity_rejects_bad_windows(scripts):
    common, _, _ = scripts
    t = np.linspace(0.0, 5.0, 101)
    x = np.zeros((101, 1))
    with pytest.raises(ValueError, match="longer --window"):
        common.whole_period_velocity(t, x, start=1.0, window=1.0, period=1.5)
    with pytest.raises(ValueError, match="outside the trajectory"):
        common.whole_period_velocity(t, x, start=3.0, window=3.0, period=1.0)


def test_map_grid_layout_and_batching(scripts):
    """velocity[i, j] is the snake with amplitude i and K_f j, whatever the batch size."""
    _, lm, _ = scripts
    config = SnakeConfig()
    run = lm.MapRun(transient=0.3, window=0.6, period_kf1=1.0)
    u, kf = np.array([0.45, 0.75]), np.array([0.5, 0.6])
    grid, diverged = lm.locomotion_map(config, run, u, kf, batch_size=3, workers=1)
    assert grid.shape == (2, 2) and not diverged.any()
    single, _ = lm.run_batch(config, run, np.array([u[1]]), np.array([kf[0]]))
    np.testing.assert_allclose(grid[1, 0], single[0], rtol=1e-9, atol=1e-12)
    assert len({round(v, 9) for v in grid.ravel()}) == 4  # four distinct samples


# ------------------------------------------------------------------ steering inputs / turn rate
def test_tonic_inputs_are_the_paper_vectors(scripts):
    _, _, st = scripts
    period = 1.0
    inside, outside = st.tonic_inputs(0.05, 4, period), st.tonic_inputs(0.5, 4, period)
    rows = {name: i for i, name in enumerate(st.RUNS)}
    paper_u = [0.4, 0.6, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    np.testing.assert_array_equal(inside[rows["biased_amplitude"]], paper_u)
    np.testing.assert_array_equal(inside[rows["biased_amplitude_mirrored"]][:2], [0.6, 0.4])
    np.testing.assert_array_equal(inside[rows["duty_cycle"]], [1, 0] * 4)  # u1 in the slot
    np.testing.assert_array_equal(outside[rows["duty_cycle"]], [0, 1] * 4)  # u2 otherwise
    np.testing.assert_array_equal(inside[rows["duty_cycle_mirrored"]], [0, 1] * 4)
    np.testing.assert_array_equal(outside[rows["reference"]], [0.5] * 8)


def test_duty_slot_is_one_twelfth_of_every_period(scripts):
    _, _, st = scripts
    period = 1.0222
    assert st.in_duty_slot(0.0, period, 1 / 12)
    assert st.in_duty_slot(period * (3 + 0.08), period, 1 / 12)
    assert not st.in_duty_slot(period * (3 + 0.09), period, 1 / 12)
    t = np.arange(0.0, 50 * period, 1e-4)
    assert st.in_duty_slot(t, period, 1 / 12).mean() == pytest.approx(1 / 12, abs=1e-3)


@pytest.mark.parametrize("omega", [0.3, -0.15, 0.0])
def test_turn_rate_of_a_wiggling_circle(scripts, omega):
    _, _, st = scripts
    period, speed = 0.9, 0.05
    t = np.arange(0.0, 30.0, 0.002)
    heading = omega * t + 0.4
    if omega == 0.0:
        path = speed * t[:, None] * np.array([np.cos(0.4), np.sin(0.4)])
    else:
        r = speed / omega
        path = r * np.stack([np.sin(heading), -np.cos(heading)], axis=1)
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    path = path + 0.01 * np.sin(2 * np.pi * t / period)[:, None] * normal  # lateral undulation
    assert st.turn_rate(t, path, start=3.0, period=period) == pytest.approx(omega, abs=2e-4)


def test_whole_period_mean_is_the_fourier_constant_term(scripts):
    _, _, st = scripts
    period, dt = 0.8, 0.001
    t = np.arange(0.0, 5.0, dt)
    x = np.stack([0.3 + np.sin(2 * np.pi * t / period) ** 3, -0.1 + np.cos(4 * np.pi * t / period)])
    got = st.whole_period_mean(t, x.T, start=0.55, period=period)
    np.testing.assert_allclose(got, [0.3, -0.1], atol=2 * dt / period)
    with pytest.raises(ValueError, match="run longer"):
        st.whole_period_mean(t, x.T, start=4.5, period=period)


def test_turn_rate_needs_two_periods(scripts):
    _, _, st = scripts
    t = np.linspace(0.0, 2.0, 201)
    with pytest.raises(ValueError, match="run longer"):
        st.turn_rate(t, np.zeros((201, 2)), start=0.5, period=1.0)


# ------------------------------------------------------------------ quick end-to-end runs
def _finite(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def test_locomotion_map_quick(scripts, tmp_path):
    _, lm, _ = scripts
    lm.main(["--quick", "--out", str(tmp_path)])
    for name in ("locomotion_map.png", "locomotion_velocity_vs_kf.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    m = json.loads((tmp_path / "locomotion_metrics.json").read_text())
    assert m["n_samples"] == 6 and m["diverged_samples"] == 0
    curve = m["velocity_vs_kf"]
    assert curve["amplitude"] == pytest.approx(0.5)
    assert len(curve["kf"]) == len(curve["velocity_m_s"]) == 3
    assert all(_finite(v) and abs(v) < 1.0 for v in curve["velocity_m_s"])
    assert _finite(m["spearman_velocity_kf"]) and abs(m["spearman_velocity_kf"]) <= 1.0
    assert len(m["source"]["commit"]) == 40
    assert m["simulated_seconds_total"] == pytest.approx(6 * 2.2)
    assert _finite(m["wall_time_s"]) and m["wall_time_s"] > 0


def test_steering_quick(scripts, tmp_path):
    _, _, st = scripts
    st.main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "steering_turn.png").stat().st_size > 10_000
    m = json.loads((tmp_path / "steering_metrics.json").read_text())
    for key in ("turn_rate_biased_amplitude", "turn_rate_duty_cycle"):
        assert _finite(m[key]) and abs(m[key]) < 10.0
    assert m["duty_cycle_turns_clockwise"] == (m["turn_rate_duty_cycle"] < 0)
    assert set(m["turn_rates"]) == set(st.RUNS)
    assert not any(m["diverged"].values())
    # The head oscillator's tonic bias shows in psi_1 (paper Fig. turn (c)): u_1^e < u_1^f.
    assert m["psi_whole_period_mean"]["biased_amplitude"][0] < 0
    assert m["psi_whole_period_mean"]["biased_amplitude_mirrored"][0] > 0


def test_source_revision_names_the_commit(scripts):
    common, _, _ = scripts
    rev = common.source_revision(("envs/snake",))
    assert rev["paths"] == ["envs/snake"]
    assert len(rev["commit"]) == 40 and int(rev["commit"], 16) >= 0
    assert isinstance(rev["uncommitted_changes"], bool)
    assert Path(rev["envs_imported_from"], "snake", "simulator.py").is_file()


def test_write_metrics_is_strict_json(scripts, tmp_path):
    common, _, _ = scripts
    path = tmp_path / "m.json"
    common.write_metrics(path, {"a": float("nan"), "b": np.float64(1.5), "c": [np.inf, 2]})
    assert json.loads(path.read_text()) == {"a": None, "b": 1.5, "c": [None, 2]}
    assert "NaN" not in path.read_text()
