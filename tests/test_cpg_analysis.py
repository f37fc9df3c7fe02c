"""Trace measurements (optionrl_envs.cpg.analysis) on signals with known answers."""

import numpy as np
import pytest

from optionrl_envs.cpg.analysis import (
    cycle_average,
    oscillation_period,
    phase_lags_deg,
    upward_crossings,
)

T = np.arange(0.0, 20.0, 0.001)


def test_upward_crossings_of_a_ramp_are_interpolated() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    x = np.array([0.0, 1.0, 0.0, 3.0])
    np.testing.assert_allclose(upward_crossings(t, x, 0.5), [0.5, 2.0 + 0.5 / 3.0])


def test_period_of_a_sine_and_nan_for_constant() -> None:
    assert oscillation_period(T, np.sin(2 * np.pi * 1.3 * T)) == pytest.approx(1 / 1.3, rel=1e-6)
    assert np.isnan(oscillation_period(T, np.full_like(T, 0.2)))


def test_phase_lags_of_shifted_non_sinusoidal_waves() -> None:
    lags = np.array([0.0, 40.0, 120.0, 300.0])
    phase = 2 * np.pi * 0.9 * T[:, None] - np.radians(lags)
    wave = np.maximum(np.sin(phase), 0.0) ** 3 - 0.2 * np.cos(phase)  # half-wave, skewed
    np.testing.assert_allclose(phase_lags_deg(T, wave), lags, atol=0.05)


def test_cycle_average_is_the_fourier_constant_term() -> None:
    x = 0.3 + np.sin(2 * np.pi * 0.7 * T) + 0.5 * np.sin(2 * np.pi * 1.4 * T + 1.0)
    assert cycle_average(T, x) == pytest.approx(0.3, abs=1e-5)
    assert cycle_average(T, np.full_like(T, -0.4)) == pytest.approx(-0.4)
