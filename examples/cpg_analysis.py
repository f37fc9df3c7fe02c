"""Analyse the Table I Matsuoka CPG (paper Sec. IV-A/B): Fig. bias, frequency vs K_f, waveforms.

Writes ``fig_bias.png``, ``fig_frequency_kf.png``, ``fig_waveforms.png`` and ``metrics.json``:

- ``frequency_hz``: K_f -> oscillation frequency (Hz) with all tonic inputs 1;
- ``period_kf_exponent``: fitted p in T ~ K_f^p (eq. (1) gives 1; paper eq. (kf_property) says 0.5);
- ``bias_slope``, ``bias_intercept``, ``bias_r2``: linear fit of the time-averaged psi of a
  primitive oscillator vs u^e (u^f = 1 - u^e) over the u^e values where it oscillates (Fig. bias);
- ``bias_oscillation_onset``: smallest u^e in the sweep that oscillates (below it: equilibrium);
- ``phase_lag_deg``: Fourier-phase lag of each oscillator behind the head (K_f = 1).

Usage: ``python examples/cpg_analysis.py [--out outputs/cpg_analysis] [--quick]``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import FigureScriptParser, save_figure, write_metrics

from optionrl_envs.cpg import TABLE_I, MatsuokaParams
from optionrl_envs.cpg.analysis import (
    cycle_average,
    is_oscillating,
    oscillation_period,
    phase_lags_deg,
    simulate,
)

KF_VALUES = (0.45, 0.6, 0.75, 0.9, 1.0, 1.05)
SAMPLE_DT = 0.01


def measure_frequencies(params: MatsuokaParams, duration: float, settle: float) -> dict:
    """Frequency (Hz) per K_f with all tonic inputs 1, plus the steady K_f = 1 trace."""
    kf = np.array(KF_VALUES)
    tonic = np.ones((kf.size, 2 * params.n_oscillators))
    t, psi = simulate(params, tonic, kf, duration, sample_dt=SAMPLE_DT)
    keep = t >= settle
    freq = [1.0 / oscillation_period(t[keep], psi[keep, b, 0]) for b in range(kf.size)]
    exponent = float(np.polyfit(np.log(kf), np.log(1.0 / np.array(freq)), 1)[0])
    return {"kf": kf, "hz": np.array(freq), "exponent": exponent, "t": t[keep], "psi": psi[keep]}


def measure_bias(params: MatsuokaParams, n_points: int, duration: float, settle: float) -> dict:
    """Fig. bias: time-averaged psi of a primitive oscillator vs u^e in [0, 0.5], u^f = 1 - u^e."""
    primitive = dataclasses.replace(params, n_oscillators=1)
    ue = np.linspace(0.0, 0.5, n_points)
    t, psi = simulate(primitive, np.stack([ue, 1.0 - ue], axis=1), 1.0, duration, sample_dt=0.01)
    keep = t >= settle
    trace = psi[keep, :, 0]
    bias = np.array([cycle_average(t[keep], trace[:, k]) for k in range(ue.size)])
    osc = np.array([is_oscillating(trace[:, k]) for k in range(ue.size)])
    if osc.sum() < 3:
        raise RuntimeError(f"only {osc.sum()} oscillating u^e values; increase --bias-points.")
    slope, intercept = np.polyfit(ue[osc], bias[osc], 1)
    resid = bias[osc] - (slope * ue[osc] + intercept)
    r2 = 1.0 - np.sum(resid**2) / np.sum((bias[osc] - bias[osc].mean()) ** 2)
    return {
        "ue": ue,
        "bias": bias,
        "oscillating": osc,
        "slope": float(slope),
        "intercept": float(intercept),
        "r2": float(r2),
        "onset": float(ue[osc].min()),
    }


def plot_bias(res: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    osc = res["oscillating"]
    ax.plot(res["ue"][osc], res["bias"][osc], "o", color="C0", label="oscillating (limit cycle)")
    ax.plot(res["ue"][~osc], res["bias"][~osc], "s", mfc="none", color="C3", label="equilibrium")
    x = np.array([res["ue"][osc].min(), res["ue"].max()])
    ax.plot(
        x,
        res["slope"] * x + res["intercept"],
        "-",
        color="C0",
        alpha=0.7,
        label=f"fit (oscillating range): slope {res['slope']:.3f}, $R^2$ = {res['r2']:.4f}",
    )
    ax.axhline(0.0, color="0.7", lw=0.8)
    ax.set_xlabel("extensor tonic input $u^e$ ($u^f = 1 - u^e$)")
    ax.set_ylabel(r"bias of $\psi$ (time average over whole periods)")
    ax.set_title("Fig. bias: primitive Matsuoka oscillator (Table I)")
    ax.legend(loc="lower right", fontsize=8)
    save_figure(fig, path)


def plot_frequency(res: dict, path: Path) -> None:
    kf, hz = res["kf"], res["hz"]
    f1 = hz[list(kf).index(1.0)]
    grid = np.linspace(kf.min() * 0.95, kf.max() * 1.02, 200)
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    ax.plot(kf, hz, "o", color="C0", ms=7, label="measured (eq. (1), RK4)")
    ax.plot(grid, f1 / grid, "-", color="C0", alpha=0.7, label=r"$f(1)/K_f$ (exact time rescaling)")
    ax.plot(grid, f1 / np.sqrt(grid), "--", color="C1", label=r"paper claim $f(1)/\sqrt{K_f}$")
    ax.set_xlabel("frequency ratio $K_f$")
    ax.set_ylabel("oscillation frequency (Hz)")
    ax.set_title(f"Frequency vs $K_f$ (fitted $T \\propto K_f^{{{res['exponent']:.3f}}}$)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, path)


def plot_waveforms(t: np.ndarray, psi: np.ndarray, lags: np.ndarray, hz: float, path: Path) -> None:
    span = (t >= t[-1] - 3.0 / hz) & (t <= t[-1])
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for i in range(psi.shape[1]):
        label = rf"$\psi_{{{i + 1}}}$"
        label += " (head)" if i == 0 else f", lag {lags[i]:.1f}°"
        ax.plot(t[span] - t[span][0], psi[span, i], lw=1.6, label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(r"CPG output $\psi_i$")
    ax.set_ylim(-1.05, 1.4)
    ax.set_title(
        f"Table I network, tonic inputs 1, $K_f$ = 1 ({hz:.3f} Hz)\n"
        "lag behind the head = phase of the fundamental Fourier component"
    )
    ax.legend(ncol=psi.shape[1], fontsize=8, loc="upper center")
    ax.grid(alpha=0.3)
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = FigureScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/cpg_analysis"))
    parser.add_argument("--quick", action="store_true", help="shorter runs, fewer bias points")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    duration, settle, n_bias = (30.0, 15.0, 11) if args.quick else (80.0, 30.0, 51)

    freq = measure_frequencies(TABLE_I, duration, settle)
    head = list(KF_VALUES).index(1.0)
    t, psi = freq["t"], freq["psi"][:, head]
    lags = phase_lags_deg(t, psi)
    bias = measure_bias(TABLE_I, n_bias, duration, settle)

    plot_bias(bias, args.out / "fig_bias.png")
    plot_frequency(freq, args.out / "fig_frequency_kf.png")
    plot_waveforms(t, psi, lags, freq["hz"][head], args.out / "fig_waveforms.png")
    metrics = {
        "frequency_hz": {f"{k:g}": float(f) for k, f in zip(freq["kf"], freq["hz"], strict=True)},
        "period_kf_exponent": freq["exponent"],
        "paper_claimed_period_kf_exponent": 0.5,
        "bias_slope": bias["slope"],
        "bias_intercept": bias["intercept"],
        "bias_r2": bias["r2"],
        "bias_oscillation_onset": bias["onset"],
        "phase_lag_deg": [float(x) for x in lags],
        "quick": args.quick,
    }
    write_metrics(args.out / "metrics.json", metrics)
    print(json.dumps(metrics, indent=2))
    return metrics


if __name__ == "__main__":
    main()
