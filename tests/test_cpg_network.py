"""MatsuokaNetwork: eq. (1) right-hand side, RK4 waveform vs an independent solve, API checks."""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from optionrl_envs.cpg import TABLE_I, MatsuokaNetwork, MatsuokaParams
from optionrl_envs.cpg.analysis import phase_lags_deg

# Small hand-checkable network: 1 + tau_r/tau_a = 1.5 < a = 2 < 1 + b = 4, (2-1)^2 < 24.
HAND = MatsuokaParams(
    n_oscillators=2,
    amplitude=1.0,
    self_inhibition=3.0,
    tau_r=1.0,
    tau_a=2.0,
    mutual_inhibition=2.0,
    w_tail_to_head=0.5,
    w_head_to_tail=0.25,
)
HAND_STATE = np.array([[[1.0, -1.0], [0.5, 2.0], [0.2, 0.4], [0.1, 0.3]]])  # x^e, x^f, y^e, y^f
HAND_TONIC = np.array([[1.0, 0.5, 0.8, 0.2]])  # u1e, u1f, u2e, u2f


def reference_rhs(p: MatsuokaParams, u: np.ndarray, kf: float):
    """Eq. (1) written per neuron type with explicit neighbour shifts, independently of the
    library's matrix form: oscillator i is inhibited by i+1 (w_tail_to_head) and i-1
    (w_head_to_tail) through same-side neurons."""
    n = p.n_oscillators
    ue, uf = u[0::2], u[1::2]
    a, b = p.mutual_inhibition, p.self_inhibition

    def neighbours(c: np.ndarray) -> np.ndarray:
        inh = np.zeros(n)
        inh[:-1] += p.w_tail_to_head * c[1:]  # from the tail-side neighbour i+1 into i
        inh[1:] += p.w_head_to_tail * c[:-1]  # from the head-side neighbour i-1 into i
        return inh

    def rhs(_t: float, v: np.ndarray) -> np.ndarray:
        xe, xf, ye, yf = v.reshape(4, n)
        ze, zf = np.maximum(xe, 0.0), np.maximum(xf, 0.0)
        ce, cf = (ye, yf) if p.coupling_signal == "y" else (ze, zf)
        dxe = (-xe - a * zf - b * ye - neighbours(ce) + ue) / (kf * p.tau_r)
        dxf = (-xf - a * ze - b * yf - neighbours(cf) + uf) / (kf * p.tau_r)
        dye = (ze - ye) / (kf * p.tau_a)
        dyf = (zf - yf) / (kf * p.tau_a)
        return np.concatenate((dxe, dxf, dye, dyf))

    return rhs


def test_derivative_hand_computed_y_coupling() -> None:
    net = MatsuokaNetwork(HAND, 1)
    d = net.derivative(HAND_STATE, HAND_TONIC, np.array([2.0]))
    # e.g. dx_1^e = (-1 - 2*0.5 - 3*0.2 - 0.5*0.4 + 1) / (2*1) = -0.9
    expected = [[-0.9, -1.725], [-1.225, -1.3625], [0.2, -0.1], [0.1, 0.425]]
    np.testing.assert_allclose(d[0], expected, rtol=0, atol=1e-14)


def test_derivative_hand_computed_z_coupling() -> None:
    net = MatsuokaNetwork(dataclasses.replace(HAND, coupling_signal="z"), 1)
    d = net.derivative(HAND_STATE, HAND_TONIC, 2.0)
    # e.g. dx_1^f = (-0.5 - 2*1 - 3*0.1 - 0.5*z_2^f(=2) + 0.5) / 2 = -1.65
    expected = [[-0.8, -1.825], [-1.65, -1.4125], [0.2, -0.1], [0.1, 0.425]]
    np.testing.assert_allclose(d[0], expected, rtol=0, atol=1e-14)


def test_derivative_is_pure_and_batched() -> None:
    rng = np.random.default_rng(1)
    p = TABLE_I
    net = MatsuokaNetwork(p, 3)
    state = rng.normal(size=(5, 4, 4))
    tonic = rng.uniform(0, 1, size=(5, 8))
    kf = rng.uniform(0.4, 1.1, size=5)
    before = net.state.copy()
    d = net.derivative(state, tonic, kf)
    np.testing.assert_array_equal(net.state, before)
    for b in range(5):
        ref = reference_rhs(p, tonic[b], kf[b])(0.0, state[b].ravel())
        np.testing.assert_allclose(d[b].ravel(), ref, rtol=1e-13, atol=1e-13)


def _reference_trace(p: MatsuokaParams, duration: float, dt: float) -> np.ndarray:
    v0 = MatsuokaNetwork(p, 1, dt).state[0].ravel()
    t = np.arange(round(duration / dt) + 1) * dt
    sol = solve_ivp(
        reference_rhs(p, np.ones(2 * p.n_oscillators), 1.0),
        (0.0, t[-1]),
        v0,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        t_eval=t,
    )
    v = sol.y.T.reshape(-1, 4, p.n_oscillators)
    return p.amplitude * (np.maximum(v[:, 0], 0.0) - np.maximum(v[:, 1], 0.0))


@pytest.mark.parametrize(("coupling", "bound"), [("y", 2e-4), ("z", 1e-3)])
def test_waveform_matches_independent_solve(coupling: str, bound: float) -> None:
    """RK4 at the default dt follows a DOP853 solve of eq. (1) over ~12 periods."""
    p = dataclasses.replace(TABLE_I, coupling_signal=coupling)
    dt, control, duration = 0.005, 0.05, 12.0
    ref = _reference_trace(p, duration, dt)[:: round(control / dt)]
    net = MatsuokaNetwork(p, 1, dt)
    got = [net.raw_output()[0]]
    for _ in range(round(duration / control)):
        net.advance(np.ones((1, 8)), np.ones(1), control)
        got.append(net.raw_output()[0])
    got = np.array(got)
    assert np.ptp(ref[100:], axis=0).min() > 1.0  # a real oscillation, not a fixed point
    assert np.abs(got - ref).max() < bound
    if coupling == "y":  # head leads: lags grow from head to tail
        t = np.arange(len(ref)) * control
        lags = phase_lags_deg(t[100:], ref[100:])
        assert 0.0 < lags[1] < lags[2] < lags[3] < 180.0


def test_rows_with_different_kf_match_separate_networks() -> None:
    kf = np.array([1.0, 0.5, 1.05, 1.0])
    rng = np.random.default_rng(2)
    tonic = rng.uniform(0.2, 1.0, size=(4, 8))
    batched = MatsuokaNetwork(TABLE_I, 4)
    batched.reset(rng=rng)
    start = batched.state.copy()
    for _ in range(20):
        batched.advance(tonic, kf, 0.05)
    for b in range(4):
        single = MatsuokaNetwork(TABLE_I, 1)
        single.state = start[b : b + 1].copy()
        for _ in range(20):
            single.advance(tonic[b : b + 1], kf[b], 0.05)
        np.testing.assert_allclose(batched.state[b], single.state[0], rtol=0, atol=1e-12)


def test_one_advance_equals_many_short_ones() -> None:
    a, b = MatsuokaNetwork(TABLE_I, 2), MatsuokaNetwork(TABLE_I, 2)
    tonic = np.ones((2, 8))
    a.advance(tonic, 1.0, 0.5)
    for _ in range(100):
        b.advance(tonic, 1.0, 0.005)
    np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-13)


def test_output_is_clipped_amplitude_times_difference() -> None:
    net = MatsuokaNetwork(TABLE_I, 1)
    net.state = np.zeros((1, 4, 4))
    net.state[0, 0] = [0.1, 0.5, -1.0, 0.0]  # x^e
    net.state[0, 1] = [0.0, 0.1, 0.05, -2.0]  # x^f
    raw = 4.6062 * np.array([0.1, 0.4, -0.05, 0.0])
    np.testing.assert_allclose(net.raw_output()[0], raw, atol=1e-15)
    np.testing.assert_allclose(net.output()[0], [0.46062, 1.0, -0.23031, 0.0], atol=1e-15)


def test_reset_default_state_and_row_subsets() -> None:
    net = MatsuokaNetwork(TABLE_I, 3)
    expected = np.zeros((4, 4))
    expected[0] = 0.1
    np.testing.assert_array_equal(net.state, np.broadcast_to(expected, (3, 4, 4)))
    net.advance(np.ones((3, 8)), 1.0, 0.25)
    moved = net.state.copy()
    net.reset(index=np.array([1]))
    np.testing.assert_array_equal(net.state[1], expected)
    np.testing.assert_array_equal(net.state[[0, 2]], moved[[0, 2]])
    net.reset(index=np.array([True, False, False]), rng=np.random.default_rng(0))
    assert not np.allclose(net.state[0], expected) and np.abs(net.state[0] - expected).max() < 0.5
    np.testing.assert_array_equal(net.state[2], moved[2])
    after = net.state.copy()
    net.reset(index=[])  # nothing to reset (e.g. no snake finished this step)
    np.testing.assert_array_equal(net.state, after)


@pytest.mark.parametrize(
    ("tonic", "kf", "duration", "match"),
    [
        (np.ones((2, 6)), 1.0, 0.05, r"tonic must have shape \(2, 8\)"),
        (np.ones(8), 1.0, 0.05, r"tonic must have shape \(2, 8\)"),
        (-np.ones((2, 8)), 1.0, 0.05, "tonic inputs must be finite and >= 0"),
        (np.full((2, 8), np.nan), 1.0, 0.05, "tonic inputs must be finite and >= 0"),
        (np.ones((2, 8)), 0.0, 0.05, "kf .* must be finite and > 0"),
        (np.ones((2, 8)), np.array([1.0, -1.0]), 0.05, "kf .* must be finite and > 0"),
        (np.ones((2, 8)), np.ones(3), 0.05, r"kf must be a scalar or have shape \(2,\)"),
        (np.ones((2, 8)), 1.0, 0.0123, "duration must be a positive integer multiple of dt"),
        (np.ones((2, 8)), 1.0, 0.0, "duration must be a positive integer multiple of dt"),
    ],
)
def test_advance_rejects_bad_input(tonic, kf, duration, match) -> None:
    net = MatsuokaNetwork(TABLE_I, 2)
    with pytest.raises(ValueError, match=match):
        net.advance(tonic, kf, duration)


def test_constructor_and_reset_reject_bad_input() -> None:
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        MatsuokaNetwork(TABLE_I, 0)
    with pytest.raises(ValueError, match="dt must be a positive"):
        MatsuokaNetwork(TABLE_I, 1, dt=-0.01)
    with pytest.raises(ValueError, match="params must be a MatsuokaParams"):
        MatsuokaNetwork({"tau_r": 1.0}, 1)
    net = MatsuokaNetwork(TABLE_I, 2)
    with pytest.raises(ValueError, match="out of range"):
        net.reset(index=np.array([2]))
    with pytest.raises(ValueError, match=r"mask must have shape \(2,\)"):
        net.reset(index=np.array([True]))
    with pytest.raises(ValueError, match=r"state must have shape \(B, 4, 4\)"):
        net.derivative(np.zeros((2, 4, 3)), np.ones((2, 8)), 1.0)


def test_longer_chains_work() -> None:
    p = dataclasses.replace(TABLE_I, n_oscillators=6)
    net = MatsuokaNetwork(p, 2)
    psi = np.array([net.advance(np.ones((2, 12)), 1.0, 0.05) for _ in range(200)])
    assert psi.shape == (200, 2, 6)
    assert np.ptp(psi[100:], axis=0).min() > 0.5
