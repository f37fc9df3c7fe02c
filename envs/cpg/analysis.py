"""Measurements on CPG traces: simulation, period, phase lags and bias (paper Sec. IV-A/B)."""

from __future__ import annotations

import numpy as np

from optionrl_envs.cpg.network import MatsuokaNetwork, whole_steps
from optionrl_envs.cpg.params import MatsuokaParams


def simulate(
    params: MatsuokaParams,
    tonic: np.ndarray,
    kf: np.ndarray | float,
    duration: float,
    dt: float = 0.005,
    sample_dt: float | None = None,
    raw: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Run a fresh :class:`MatsuokaNetwork` (step ``dt``) from its default state, constant inputs.

    ``tonic`` is (B, 2n) in eq. (bvec) order. Returns sample times (T+1,) starting at 0 and
    psi of shape (T+1, B, n), sampled every ``sample_dt`` (default ``dt``; a multiple of ``dt``
    that divides ``duration``), unclipped ``A (z^e - z^f)`` if ``raw``.
    """
    tonic = np.asarray(tonic, dtype=np.float64)
    if tonic.ndim != 2:
        raise ValueError(f"tonic must have shape (B, 2n), got {tonic.shape}.")
    net = MatsuokaNetwork(params, tonic.shape[0], dt)
    sample_dt = dt if sample_dt is None else sample_dt
    net.steps_for(sample_dt)
    n_samples = whole_steps(duration, sample_dt)
    read = net.raw_output if raw else net.output
    trace = [read()]
    for _ in range(n_samples):
        net.advance(tonic, kf, sample_dt)
        trace.append(read())
    return np.arange(n_samples + 1) * sample_dt, np.stack(trace)


def upward_crossings(t: np.ndarray, x: np.ndarray, level: float) -> np.ndarray:
    """Times where ``x`` crosses ``level`` from below, linearly interpolated between samples."""
    below = x[:-1] < level
    above = x[1:] >= level
    k = np.nonzero(below & above)[0]
    frac = (level - x[k]) / (x[k + 1] - x[k])
    return t[k] + frac * (t[k + 1] - t[k])


def is_oscillating(x: np.ndarray, min_peak_to_peak: float = 1e-3) -> bool:
    """True if the trace ``x`` has a peak-to-peak range above ``min_peak_to_peak``."""
    return bool(np.ptp(x) > min_peak_to_peak)


def oscillation_period(t: np.ndarray, x: np.ndarray) -> float:
    """Mean period of ``x`` from upward crossings of its mid-range level; NaN if not oscillating.

    Pass a window that starts after the transient. Needs at least three crossings.
    """
    if not is_oscillating(x):
        return float("nan")
    crossings = upward_crossings(t, x, 0.5 * (x.max() + x.min()))
    if crossings.size < 3:
        return float("nan")
    return float(np.mean(np.diff(crossings)))


def _whole_cycle_window(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Boolean mask of the samples between the first and last upward mid-range crossing of x."""
    c = upward_crossings(t, x, 0.5 * (x.max() + x.min()))
    if c.size < 2:
        raise ValueError("need at least two periods of oscillation; use a longer trace.")
    return (t >= c[0]) & (t < c[-1])


def phase_lags_deg(t: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Phase lag of each oscillator behind oscillator 1, in degrees in [0, 360), shape (n,).

    ``psi`` is (T, n), uniformly sampled after the transient. The waveforms are not sinusoidal,
    so the lag is defined by the fundamental Fourier component at the measured frequency omega:
    ``lag_i = arg(X_1) - arg(X_i)`` with ``X_i = sum_t psi_i(t) exp(-j omega t)`` over a whole
    number of periods of oscillator 1.
    """
    omega = 2.0 * np.pi / oscillation_period(t, psi[:, 0])
    m = _whole_cycle_window(t, psi[:, 0])
    fundamental = (psi[m] * np.exp(-1j * omega * t[m])[:, None]).sum(axis=0)
    phase = np.angle(fundamental)
    return np.degrees(phase[0] - phase) % 360.0


def cycle_average(t: np.ndarray, x: np.ndarray) -> float:
    """Time average of ``x`` over a whole number of periods (the Fourier constant term, Fig. bias).

    Averages between the first and the last upward mid-range crossing (trapezoidal rule);
    if ``x`` does not oscillate, returns its mean value.
    """
    if not is_oscillating(x):
        return float(np.mean(x))
    c = upward_crossings(t, x, 0.5 * (x.max() + x.min()))
    if c.size < 2:
        raise ValueError("need at least two periods of oscillation to average; use a longer trace.")
    fine_t = np.concatenate(([c[0]], t[(t > c[0]) & (t < c[-1])], [c[-1]]))
    fine_x = np.interp(fine_t, t, x)
    return float(np.trapezoid(fine_x, fine_t) / (c[-1] - c[0]))
