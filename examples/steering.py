"""Paper Fig. turn (a)-(d): steering by biased tonic amplitudes and by biased duty cycles.

Paper Sec. IV-A. Five snakes of one batched :class:`optionrl_envs.snake.SnakeSim` at K_f = 1, driven
through the raw tonic-input path (``begin_step(..., tonic=...)``), eq. (bvec) order
[u_1^e, u_1^f, u_2^e, ...]:

- biased amplitude: u = [0.4, 0.6, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5] (paper) and its mirror
  [0.6, 0.4, 0.5, ...];
- biased duty cycle: u1 = [1, 0, 1, 0, ...] during the first 1/12 of every CPG period and
  u2 = [0, 1, 0, 1, ...] the rest (paper), and its mirror (u2 for 1/12, u1 the rest);
- reference: all tonic inputs 0.5 (should go straight).

The CPG period P is measured from eq. (1) at K_f = 1 with tonic inputs 1. The control interval
is shortened to ``--control-dt`` (default 0.01 s) so the 1/12-period slot (~0.085 s) is
resolved; a step is in the u1 slot when frac(t_k / P) < 1/12 at its start t_k.

Turn rate (rad/s, + = counter-clockwise): the least-squares slope over time of the unwrapped
direction of the centre-of-mass chords between whole-period samples after the transient
(:func:`turn_rate`); on a circle of angular velocity omega every chord turns by omega P.

Run: ``python examples/steering.py --out docs/figures`` (``--quick`` for a smoke test; ``--snake
lagged`` for the first calibration, default ``paper_kf``).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from _common import (
    add_snake_argument,
    make_parser,
    print_summary,
    save_figure,
    source_revision,
    write_metrics,
)
from tqdm import tqdm

from optionrl_envs.snake import SnakeConfig, SnakeSim
from optionrl_envs.snake.action_filter import cpg_period
from optionrl_envs.snake.sensors import com_position

PREFIX = "steering"
DUTY_FRACTION = 1.0 / 12.0
RUNS = (
    "biased_amplitude",
    "biased_amplitude_mirrored",
    "duty_cycle",
    "duty_cycle_mirrored",
    "reference",
)
LABELS = {
    "biased_amplitude": "u = [0.4, 0.6, 0.5, ...] (paper)",
    "biased_amplitude_mirrored": "u = [0.6, 0.4, 0.5, ...] (mirror)",
    "duty_cycle": "u1 1/12, u2 11/12 of a period (paper)",
    "duty_cycle_mirrored": "u2 1/12, u1 11/12 (mirror)",
    "reference": "u = 0.5 everywhere (reference)",
}
COLORS = {
    "biased_amplitude": "tab:red",
    "biased_amplitude_mirrored": "tab:blue",
    "duty_cycle": "tab:red",
    "duty_cycle_mirrored": "tab:blue",
    "reference": "0.4",
}


def alternating(n_links: int, first: float) -> np.ndarray:
    """[first, 1 - first] repeated for every link, eq. (bvec) order (u1 = alternating(n, 1))."""
    return np.tile([first, 1.0 - first], n_links)


def biased_amplitude(n_links: int, head_extensor: float) -> np.ndarray:
    """u = 0.5 everywhere except the head oscillator: u_1^e = head_extensor, u_1^f = 1 - that."""
    u = np.full(2 * n_links, 0.5)
    u[:2] = [head_extensor, 1.0 - head_extensor]
    return u


def in_duty_slot(t: np.ndarray | float, period: float, fraction: float) -> np.ndarray:
    """True where frac(t / period) < fraction: the first ``fraction`` of every period."""
    phase = np.mod(np.asarray(t, dtype=np.float64) / period, 1.0)
    return phase < fraction - 1e-12


def tonic_inputs(t: float, n_links: int, period: float) -> np.ndarray:
    """Tonic inputs (5, 2n) of the runs in :data:`RUNS` for the control step starting at t."""
    u1, u2 = alternating(n_links, 1.0), alternating(n_links, 0.0)
    slot = bool(in_duty_slot(t, period, DUTY_FRACTION))
    return np.stack(
        [
            biased_amplitude(n_links, 0.4),
            biased_amplitude(n_links, 0.6),
            u1 if slot else u2,
            u2 if slot else u1,
            np.full(2 * n_links, 0.5),
        ]
    )


def turn_rate(t: np.ndarray, xy: np.ndarray, start: float, period: float) -> float:
    """Turn rate (rad/s, + = counter-clockwise) of the planar path ``xy`` (T, 2) sampled at t.

    Positions are interpolated at t_k = start + k P (k = 0..K, all inside the path); the chord
    directions theta_k = atan2(dy_k, dx_k) are unwrapped and the turn rate is the least-squares
    slope of theta_k against the chord mid-times. On a circle traversed at angular velocity
    omega with any P-periodic wiggle, theta_k = theta_0 + omega P k exactly.
    """
    n_chords = int(np.floor((t[-1] - start) / period + 1e-9))
    if n_chords < 2:
        raise ValueError(
            f"need >= 2 whole periods of {period:.3f} s after start={start} s, path ends at "
            f"{t[-1]} s; run longer."
        )
    tk = start + period * np.arange(n_chords + 1)
    px, py = np.interp(tk, t, xy[:, 0]), np.interp(tk, t, xy[:, 1])
    theta = np.unwrap(np.arctan2(np.diff(py), np.diff(px)))
    mid = 0.5 * (tk[1:] + tk[:-1])
    return float(np.polyfit(mid, theta, 1)[0])


def whole_period_mean(t: np.ndarray, x: np.ndarray, start: float, period: float) -> np.ndarray:
    """Mean of the uniformly sampled ``x`` (T, ...) over the samples in [start, start + N P),
    N = the number of whole periods P that fit after ``start`` (the Fourier constant term of
    a P-periodic signal, paper Sec. IV-A footnote, up to one sample of rounding)."""
    n_periods = np.floor((t[-1] - start) / period + 1e-9)
    if n_periods < 1:
        raise ValueError(f"no whole period of {period:.3f} s after start={start} s; run longer.")
    window = (t >= start) & (t < start + n_periods * period)
    return x[window].mean(axis=0)


def simulate_runs(config: SnakeConfig, period: float, duration: float) -> dict[str, np.ndarray]:
    """Run the five snakes for ``duration`` s at K_f = 1; return time (T+1,), head and COM
    positions (T+1, 5, 2), psi (T+1, 5, n) and diverged flags (5,)."""
    sim = SnakeSim(config, len(RUNS))
    n_steps = int(np.ceil(duration / config.control_timestep - 1e-9))
    kf = np.ones(len(RUNS))
    sens = sim.sensors()
    head, com, psi = [sens["head_position"]], [com_position(sim.datas)], [sens["psi"]]
    diverged = np.zeros(len(RUNS), dtype=bool)
    for k in tqdm(range(n_steps), desc="steering", unit="step"):
        t_k = k * config.control_timestep
        sim.begin_step(None, kf, tonic=tonic_inputs(t_k, config.n_links, period))
        sim.step_physics()
        diverged |= sim.end_step()
        sens = sim.sensors()
        head.append(sens["head_position"])
        com.append(com_position(sim.datas))
        psi.append(sens["psi"])
    return {
        "t": np.arange(n_steps + 1) * config.control_timestep,
        "head": np.stack(head),
        "com": np.stack(com),
        "psi": np.stack(psi),
        "diverged": diverged,
    }


def plot_turn(
    path: Path, res: dict[str, np.ndarray], period: float, psi_periods: int, caption: str
) -> None:
    """Fig. turn: (a, b) head trajectories, (c, d) psi_1..psi_n over the last periods;
    ``caption`` as the figure title."""
    fig, axes = plt.subplots(2, 2, figsize=(12.0, 8.0), gridspec_kw={"height_ratios": [1.3, 1]})
    groups = (
        ("biased_amplitude", "biased_amplitude_mirrored", "reference"),
        ("duty_cycle", "duty_cycle_mirrored", "reference"),
    )
    titles = ("(a) biased amplitudes", "(b) biased duty cycles")
    for ax, group, title in zip(axes[0], groups, titles, strict=True):
        for name in group:
            xy = res["head"][:, RUNS.index(name)]
            ax.plot(xy[:, 0], xy[:, 1], color=COLORS[name], lw=1.0, label=LABELS[name])
        ax.plot(0.0, 0.0, "k*", ms=9, label="start (heading +x)")
        # Frame the turning runs; the straight reference leaves the frame.
        turning = res["head"][:, [RUNS.index(name) for name in group[:2]]].reshape(-1, 2)
        lo, hi = turning.min(axis=0), turning.max(axis=0)
        centre, half = 0.5 * (lo + hi), 0.6 * (hi - lo).max() + 0.05
        ax.set_xlim(centre[0] - 1.6 * half, centre[0] + 1.6 * half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("head x (m)")
        ax.set_ylabel("head y (m)")
        ax.set_title(f"{title}: head trajectory")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")

    t = res["t"]
    shown = t >= t[-1] - psi_periods * period
    titles = ("(c) CPG outputs, biased amplitudes", "(d) CPG outputs, biased duty cycles")
    for ax, name, title in zip(axes[1], ("biased_amplitude", "duty_cycle"), titles, strict=True):
        psi = res["psi"][shown, RUNS.index(name)]
        for i in range(psi.shape[1]):
            ax.plot(t[shown], psi[:, i], lw=1.1, label=rf"$\psi_{i + 1}$")
        if name == "duty_cycle":
            ax.fill_between(
                t[shown],
                -1.05,
                1.4,
                where=in_duty_slot(t[shown], period, DUTY_FRACTION),
                color="0.85",
                step="post",
                label="u1 slot (1/12 period)",
            )
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylim(-1.05, 1.4)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(r"CPG output $\psi_i$ (normalised pressure)")
        ax.set_title(title)
        ax.legend(fontsize=8, ncol=5, loc="upper center")
    fig.suptitle(caption, fontsize=11)
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = make_parser("steering", __doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=160.0, help="simulated time (s)")
    parser.add_argument("--transient", type=float, default=5.0, help="ignored start (s)")
    parser.add_argument("--control-dt", type=float, default=0.01, help="control interval (s)")
    add_snake_argument(parser)
    args = parser.parse_args(argv)
    source = source_revision()  # before the simulation imports/uses the working tree
    if args.quick:
        args.duration, args.transient, args.control_dt = 3.0, 0.5, 0.02

    config = dataclasses.replace(SnakeConfig.preset(args.snake), control_timestep=args.control_dt)
    period = cpg_period(SnakeSim(config).drive.params, config.cpg_dt)
    start = time.perf_counter()
    res = simulate_runs(config, period, args.duration)
    wall = time.perf_counter() - start

    t = res["t"]
    psi_mean = whole_period_mean(t, res["psi"], args.transient, period)
    rates, bias = {}, {}
    for b, name in enumerate(RUNS):
        ok = not res["diverged"][b]
        rates[name] = turn_rate(t, res["com"][:, b], args.transient, period) if ok else np.nan
        bias[name] = psi_mean[b].tolist()
    out: Path = args.out
    caption = (
        f"$K_f$ = 1, CPG period P = {period:.3f} s\nturn rate (COM chords over whole periods, "
        f"+ = counter-clockwise): biased amplitude {rates['biased_amplitude']:+.3f} rad/s, "
        f"biased duty cycle {rates['duty_cycle']:+.3f} rad/s"
    )
    plot_turn(out / f"{PREFIX}_turn.png", res, period, 3, caption)
    metrics = {
        "snake": args.snake,
        "figure": "paper Fig. turn (a)-(d)",
        "turn_rate_definition": (
            "least-squares slope of the unwrapped direction of centre-of-mass chords between "
            f"whole CPG periods after {args.transient} s (rad/s, + = counter-clockwise)"
        ),
        "turn_rate_biased_amplitude": rates["biased_amplitude"],
        "turn_rate_duty_cycle": rates["duty_cycle"],
        "turn_rates": rates,
        "duty_cycle_turns_clockwise": bool(rates["duty_cycle"] < 0),
        "biased_amplitude_turns_clockwise": bool(rates["biased_amplitude"] < 0),
        "psi_whole_period_mean": bias,
        "cpg_period_kf1_s": period,
        "duty_fraction": DUTY_FRACTION,
        "control_timestep_s": config.control_timestep,
        "kf": 1.0,
        "simulated_seconds": float(t[-1]),
        "snakes": len(RUNS),
        "wall_time_s": wall,
        "diverged": {name: bool(res["diverged"][b]) for b, name in enumerate(RUNS)},
        "source": source,
    }
    write_metrics(out / f"{PREFIX}_metrics.json", metrics)
    print_summary(metrics, ("turn_rates", "duty_cycle_turns_clockwise", "wall_time_s"))
    return metrics


if __name__ == "__main__":
    main()
