"""Dynamical properties of the Table I network: K_f time scaling, amplitude law, phase order,
limit cycle, bias (paper Sec. IV-A/B, Fig. bias) and the equilibrium for biased inputs."""

import dataclasses

import numpy as np
import pytest

from optionrl_envs.cpg import TABLE_I, MatsuokaNetwork
from optionrl_envs.cpg.analysis import (
    cycle_average,
    oscillation_period,
    phase_lags_deg,
    simulate,
)

ONES = np.ones((1, 8))
SETTLE = 20.0  # seconds of transient discarded


def _steady(t: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keep = t >= SETTLE
    return t[keep], psi[keep]


def test_kf_is_an_exact_time_rescaling() -> None:
    """K_f multiplies both time constants: with dt scaled by K_f the RK4 iterates coincide."""
    base = MatsuokaNetwork(TABLE_I, 1, dt=0.005)
    slow = MatsuokaNetwork(TABLE_I, 1, dt=0.005 * 0.6)
    for _ in range(300):
        base.advance(ONES, 1.0, 0.005)
        slow.advance(ONES, 0.6, 0.003)
    np.testing.assert_allclose(slow.state, base.state, rtol=0, atol=1e-12)


def test_period_is_proportional_to_kf_not_its_square_root() -> None:
    """Measured at the default dt: T(K_f) / T(1) = K_f. Paper eq. (kf_property) claims
    omega ~ 1/sqrt(K_f), i.e. T(K_f)/T(1) = sqrt(K_f); eq. (1) does not give that."""
    kf = np.array([1.0, 0.45, 1.05])
    t, psi = _steady(*simulate(TABLE_I, np.ones((3, 8)), kf, 50.0, sample_dt=0.01))
    periods = np.array([oscillation_period(t, psi[:, b, 0]) for b in range(3)])
    ratio = periods / periods[0]
    np.testing.assert_allclose(ratio, kf, rtol=2e-3)
    assert abs(ratio[1] - np.sqrt(0.45)) > 0.2


def test_reference_frequencies() -> None:
    """0.978 Hz at K_f = 1 with coupling via y, 0.822 Hz via z (docs/design.md §4, an independent
    solve)."""
    z_params = dataclasses.replace(TABLE_I, coupling_signal="z")
    for params, hz in ((TABLE_I, 0.978), (z_params, 0.822)):
        t, psi = _steady(*simulate(params, ONES, 1.0, 40.0, sample_dt=0.01))
        assert 1.0 / oscillation_period(t, psi[:, 0, 0]) == pytest.approx(hz, abs=1.5e-3)


@pytest.mark.parametrize("scale", [0.4, 2.5])
def test_tonic_amplitude_scales_the_orbit_and_keeps_frequency(scale: float) -> None:
    """Eq. (1) is positively homogeneous (max(0, c x) = c max(0, x)): u -> c u maps the
    trajectory x, y -> c x, c y. So the oscillation amplitude is proportional to the tonic
    amplitude (paper eq. (amplitude)) and the frequency does not depend on it."""
    a, b = MatsuokaNetwork(TABLE_I, 1), MatsuokaNetwork(TABLE_I, 1)
    b.state = scale * a.state
    raw_a, raw_b = [], []
    for _ in range(600):
        a.advance(ONES, 1.0, 0.05)
        b.advance(scale * ONES, 1.0, 0.05)
        raw_a.append(a.raw_output()[0])
        raw_b.append(b.raw_output()[0])
    raw_a, raw_b = np.array(raw_a), np.array(raw_b)
    np.testing.assert_allclose(raw_b, scale * raw_a, rtol=0, atol=1e-11 * scale)
    # From the default (unscaled) initial state the frequency is still the same.
    tonic = np.array([[1.0] * 8, [scale] * 8])
    t, psi = _steady(*simulate(TABLE_I, tonic, 1.0, 40.0, sample_dt=0.01, raw=True))
    p1, p2 = (oscillation_period(t, psi[:, k, 0]) for k in range(2))
    assert p2 == pytest.approx(p1, rel=1e-3)
    ptp = np.ptp(psi, axis=0)
    np.testing.assert_allclose(ptp[1], scale * ptp[0], rtol=1e-3)


def test_head_leads_and_tail_follows_in_sequence() -> None:
    """Fourier-phase lags behind the head: about 50, 108 and 163 degrees (independent DOP853
    solve in the test of this measure). Reversing the two weights makes the tail lead."""
    t, psi = _steady(*simulate(TABLE_I, ONES, 1.0, 40.0, sample_dt=0.01))
    lags = phase_lags_deg(t, psi[:, 0])
    assert 0.0 < lags[1] < lags[2] < lags[3] < 180.0
    np.testing.assert_allclose(lags, [0.0, 50.4, 108.3, 163.1], atol=1.0)
    reversed_w = dataclasses.replace(TABLE_I, w_tail_to_head=0.7844, w_head_to_tail=8.8669)
    t, psi = _steady(*simulate(reversed_w, ONES, 1.0, 40.0, sample_dt=0.01))
    tail_lags = phase_lags_deg(t, psi[:, 0, ::-1])  # measured behind oscillator 4
    assert 0.0 < tail_lags[1] < tail_lags[2] < tail_lags[3] < 180.0


def _poincare_points(states: np.ndarray, level: float = 0.05) -> np.ndarray:
    """Full states (interpolated) where x_1^e crosses ``level`` upwards; states is (T, 4n)."""
    x = states[:, 0]
    k = np.nonzero((x[:-1] < level) & (x[1:] >= level))[0]
    frac = ((level - x[k]) / (x[k + 1] - x[k]))[:, None]
    return states[k] + frac * (states[k + 1] - states[k])


def test_same_limit_cycle_from_different_initial_states() -> None:
    """All rows reach the same periodic orbit: same point on the Poincare section x_1^e = 0.05."""
    net = MatsuokaNetwork(TABLE_I, 6)
    net.reset(rng=np.random.default_rng(3), noise_scale=0.5)
    start = net.state.reshape(6, 16).copy()
    assert np.abs(start - start[0]).max() > 0.5  # initial states really differ
    states = []
    for _ in range(8000):  # 40 s
        net.advance(np.ones((6, 8)), 1.0, 0.005)
        states.append(net.state.reshape(6, 16).copy())
    states = np.array(states)
    ref = _poincare_points(states[:, 0])
    assert np.abs(ref[-1] - ref[-2]).max() < 1e-4  # periodic
    for b in range(1, 6):
        np.testing.assert_allclose(_poincare_points(states[:, b])[-1], ref[-1], rtol=0, atol=2e-4)


def test_bias_is_linear_in_extensor_input_over_the_oscillating_range() -> None:
    """Fig. bias: primitive oscillator, u^f = 1 - u^e, time-averaged psi vs u^e."""
    primitive = dataclasses.replace(TABLE_I, n_oscillators=1)
    ue = np.linspace(0.2, 0.5, 7)
    tonic = np.stack([ue, 1.0 - ue], axis=1)
    t, psi = _steady(*simulate(primitive, tonic, 1.0, 40.0, sample_dt=0.01))
    assert np.ptp(psi, axis=0).min() > 0.1  # all oscillating
    bias = np.array([cycle_average(t, psi[:, k, 0]) for k in range(len(ue))])
    slope, intercept = np.polyfit(ue, bias, 1)
    r2 = 1.0 - np.sum((bias - (slope * ue + intercept)) ** 2) / np.sum((bias - bias.mean()) ** 2)
    assert slope > 0.9 and r2 > 0.99
    assert bias[-1] == pytest.approx(0.0, abs=1e-6)  # u^e = u^f: symmetric oscillation


def test_strongly_biased_inputs_settle_to_the_exact_equilibrium() -> None:
    """u^e = 0, u^f = 1: x^f = y^f = u^f / (1 + b), x^e = -a u^f / (1 + b) < 0, y^e = 0,
    so psi = -A / (1 + b) (no oscillation)."""
    primitive = dataclasses.replace(TABLE_I, n_oscillators=1)
    ue = np.array([0.0, 0.1])
    net = MatsuokaNetwork(primitive, 2)
    for _ in range(400):
        net.advance(np.stack([ue, 1.0 - ue], axis=1), 1.0, 0.05)
    uf = 1.0 - ue
    a, b, amp = TABLE_I.mutual_inhibition, TABLE_I.self_inhibition, TABLE_I.amplitude
    expected = np.stack([ue - a * uf / (1 + b), uf / (1 + b), 0.0 * ue, uf / (1 + b)], axis=1)
    np.testing.assert_allclose(net.state[:, :, 0], expected, atol=1e-9)
    np.testing.assert_allclose(net.output()[:, 0], -amp * uf / (1 + b), atol=1e-9)
    # The whole four-oscillator chain also stops oscillating.
    _, psi = _steady(*simulate(TABLE_I, np.tile([0.0, 1.0], (1, 4)), 1.0, 30.0, sample_dt=0.05))
    assert np.ptp(psi, axis=0).max() < 1e-6
