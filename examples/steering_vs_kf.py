"""Steering against the CPG frequency ratio K_f (issue 32 §4): does a smaller K_f steer better?

The paper's two-phase claim (Liu et al., Sec. VI): near the goal the policy "switches to higher
oscillation frequency" (smaller K_f; the CPG period is K_f P_1) because that lets it keep its
heading on the goal. This script measures, on one batched :class:`optionrl_envs.snake.SnakeSim`,
how the two steering inputs of paper Fig. turn (:mod:`steering`: biased amplitude, 1/12 duty
cycle, each with its mirror, and the straight reference u = 0.5) turn the snake at every K_f of
the snake experiments' option sets (:data:`KF_GRID`).

Every snake starts straight at the origin heading +x and runs the reference input for
``--warmup`` s (the gait settles), then its steering input (held to the end) from t_s = warmup.
The duty-cycle slot is the first 1/12 of every CPG period K_f P_1 (phase counted from t = 0).

Per snake, with P = K_f P_1 and centre-of-mass (COM) positions c(t):

- turn rate omega (rad/s, + = counter-clockwise): :func:`steering.turn_rate` on whole-period
  COM chords after t_s + ``--settle``;
- speed v (m/s): the mean length of those chords over P (:func:`chord_speed`);
- curvature kappa = omega / v (rad/m; path radius 1 / |kappa|);
- heading theta(t): the direction of c(t + P/2) - c(t - P/2) (a whole-period chord centred on t:
  on a circle it is the tangent at t, without the undulation), unwrapped;
  theta_0 = the direction of c(t_s) - c(t_s - P), the last whole period before the switch;
- time to turn by alpha (s): the first t >= t_s with |theta(t) - theta_0| >= alpha, minus t_s
  (linearly interpolated between control steps); None (censored) if it is not reached before the
  run ends; distance to turn (m): the whole-period chord length walked from t_s until then
  (:func:`heading_change`).

Run: ``python examples/steering_vs_kf.py --out docs/figures/steering_vs_kf`` (``--quick`` for a
smoke test: two K_f, short runs, turn times not meaningful; ``--snake lagged`` for the first
calibration, default ``paper_kf``).
"""

from __future__ import annotations

import dataclasses
import math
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
from locomotion_map import spearman
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D
from steering import DUTY_FRACTION, LABELS, RUNS, in_duty_slot, tonic_inputs, turn_rate
from tqdm import tqdm

from optionrl_envs.snake import SnakeConfig, SnakeSim
from optionrl_envs.snake.action_filter import cpg_period
from optionrl_envs.snake.sensors import com_position

PREFIX = "steering_vs_kf"
#: The union of the snake experiments' option sets: conf/env/snake_goal.yaml's option_features
#: (0.5, 0.75, 1.0) and conf/experiment/snake_ppoc.yaml / snake_dac.yaml's
#: (0.45, 0.6, 0.75, 0.9, 1.0, 1.05).
KF_GRID = (0.45, 0.5, 0.6, 0.75, 0.9, 1.0, 1.05)
QUICK_KF_GRID = (0.5, 1.0)
ANGLES_DEG = (45, 90)
#: Steering inputs (paper input, mirror) of the two kinds; the reference is RUNS[-1].
INPUTS = {
    "biased_amplitude": ("biased_amplitude", "biased_amplitude_mirrored"),
    "duty_cycle": ("duty_cycle", "duty_cycle_mirrored"),
}
INPUT_TITLES = {"biased_amplitude": "biased amplitude", "duty_cycle": "1/12 duty cycle"}
#: The pre-registered decision threshold on Spearman(|kappa|, K_f) (envs/snake/README.md).
SPEARMAN_THRESHOLD = 0.9


def chord_speed(t: np.ndarray, xy: np.ndarray, start: float, period: float) -> float:
    """Mean speed (m/s) of the planar path ``xy`` (T, 2) along its whole-period chords: the
    chords between t_k = start + k P, k = 0..K (the samples :func:`steering.turn_rate` uses),
    summed and divided by K P. On a circle of radius R turned at omega it is the arc speed times
    sin(omega P / 2) / (omega P / 2)."""
    n_chords = int(np.floor((t[-1] - start) / period + 1e-9))
    if n_chords < 1:
        raise ValueError(f"no whole period of {period:.3f} s after start={start} s; run longer.")
    tk = start + period * np.arange(n_chords + 1)
    px, py = np.interp(tk, t, xy[:, 0]), np.interp(tk, t, xy[:, 1])
    return float(np.hypot(np.diff(px), np.diff(py)).sum() / (n_chords * period))


def centred_heading(t: np.ndarray, xy: np.ndarray, centres: np.ndarray, period: float):
    """Direction (rad, unwrapped along ``centres``) of the chord c(t + P/2) - c(t - P/2) of the
    planar path ``xy`` (T, 2) sampled at ``t``, for every centre time t in ``centres``."""
    lo, hi = centres - 0.5 * period, centres + 0.5 * period
    dx = np.interp(hi, t, xy[:, 0]) - np.interp(lo, t, xy[:, 0])
    dy = np.interp(hi, t, xy[:, 1]) - np.interp(lo, t, xy[:, 1])
    return np.unwrap(np.arctan2(dy, dx))


def heading_change(
    t: np.ndarray, xy: np.ndarray, t_switch: float, period: float, angles: tuple[float, ...]
) -> dict:
    """Heading change of the path ``xy`` (T, 2) after ``t_switch`` (module docstring).

    Returns ``times`` (s after t_switch) and ``distances`` (m of whole-period chords walked since
    t_switch) at which |theta(t) - theta_0| first reaches each angle in ``angles`` (rad; None if
    never, i.e. censored at ``t_end``), the centre times ``centres`` and the change
    ``delta`` = theta(t) - theta_0 (rad) at them, and ``t_end`` (s after t_switch: the last
    centre, ``t[-1] - P/2``)."""
    if t_switch - period < t[0] - 1e-9:
        raise ValueError(f"need a whole period of {period:.3f} s before t_switch={t_switch} s.")
    centres = t[(t >= t_switch - 1e-9) & (t <= t[-1] - 0.5 * period + 1e-9)]
    if centres.size < 2:
        raise ValueError(f"the path ends too soon after t_switch={t_switch} s; run longer.")
    theta = centred_heading(t, xy, centres, period)
    x0 = np.interp([t_switch - period, t_switch], t, xy[:, 0])
    y0 = np.interp([t_switch - period, t_switch], t, xy[:, 1])
    theta_0 = math.atan2(y0[1] - y0[0], x0[1] - x0[0])
    first = math.remainder(theta[0] - theta_0, 2.0 * math.pi)  # in (-pi, pi]
    delta = first + (theta - theta[0])
    # Whole-period chord length walked since t_switch, interpolated between period samples.
    n_chords = int(np.floor((t[-1] - t_switch) / period + 1e-9))
    tk = t_switch + period * np.arange(n_chords + 1)
    px, py = np.interp(tk, t, xy[:, 0]), np.interp(tk, t, xy[:, 1])
    walked = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    times, distances = [], []
    for angle in angles:
        hit = np.flatnonzero(np.abs(delta) >= angle)
        if hit.size == 0:
            times.append(None)
            distances.append(None)
            continue
        i = int(hit[0])
        if i == 0:
            t_cross = float(centres[0])
        else:  # linear interpolation of |delta| between the two samples around the crossing
            a0, a1 = abs(delta[i - 1]), abs(delta[i])
            w = (angle - a0) / (a1 - a0)
            t_cross = float(centres[i - 1] + w * (centres[i] - centres[i - 1]))
        times.append(t_cross - t_switch)
        distances.append(float(np.interp(t_cross, tk, walked)) if n_chords else None)
    return {
        "times": times,
        "distances": distances,
        "centres": centres,
        "delta": delta,
        "t_end": float(centres[-1] - t_switch),
    }


def row_layout(kfs: tuple[float, ...], n_phases: int) -> list[tuple[int, str, int]]:
    """Snakes of the batch as (K_f index, run name, switch phase q): every steering run of
    :data:`RUNS` at ``n_phases`` switch phases, the reference once, for every K_f."""
    return [
        (i, name, q)
        for i in range(len(kfs))
        for name in RUNS
        for q in (range(n_phases) if name != "reference" else range(1))
    ]


def switch_time(warmup: float, period: float, q: int, n_phases: int, dt: float) -> float:
    """Switch time of phase q: warmup + q P / n_phases, rounded up to the control grid."""
    return math.ceil((warmup + q * period / n_phases) / dt - 1e-9) * dt


def simulate(
    config: SnakeConfig,
    kfs: tuple[float, ...],
    period_1: float,
    switches: np.ndarray,
    rows: list[tuple[int, str, int]],
    duration: float,
) -> dict[str, np.ndarray]:
    """One snake per entry of ``rows`` (:func:`row_layout`) at K_f = kfs[i]: reference input
    before its switch time ``switches[b]`` and its run's input (:func:`steering.tonic_inputs` at
    the period K_f P_1, duty slot phase counted from t = 0) from then on, for ``duration`` s;
    returns time (T+1,), COM (T+1, B, 2) and diverged flags (B,)."""
    batch = len(rows)
    sim = SnakeSim(config, batch)
    kf = np.array([kfs[i] for i, _, _ in rows], dtype=np.float64)
    kf_index = np.array([i for i, _, _ in rows])
    run_index = np.array([RUNS.index(name) for _, name, _ in rows])
    n_steps = int(np.ceil(duration / config.control_timestep - 1e-9))
    reference = np.full(2 * config.n_links, 0.5)
    com = [com_position(sim.datas)]
    diverged = np.zeros(batch, dtype=bool)
    for k in tqdm(range(n_steps), desc="steering vs K_f", unit="step"):
        t_k = k * config.control_timestep
        per_kf = np.stack([tonic_inputs(t_k, config.n_links, value * period_1) for value in kfs])
        tonic = per_kf[kf_index, run_index]
        tonic[t_k < switches - 1e-9] = reference
        sim.begin_step(None, kf, tonic=tonic)
        sim.step_physics()
        diverged |= sim.end_step()
        com.append(com_position(sim.datas))
    return {
        "t": np.arange(n_steps + 1) * config.control_timestep,
        "com": np.stack(com),
        "diverged": diverged,
    }


def duty_share(t: np.ndarray, start: float, period: float) -> float:
    """Share of the control steps starting in [start, t[-1]) that are in the u1 slot."""
    steps = t[(t >= start - 1e-9) & (t < t[-1] - 1e-9)]
    return float(in_duty_slot(steps, period, DUTY_FRACTION).mean())


def trend(kfs: tuple[float, ...], values: list) -> float | None:
    """Spearman(values, K_f); censored values (None) rank as tied largest; None if undefined."""
    if len(kfs) < 2:
        return None
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return None
    top = max(finite) + 1.0
    ranked = np.array([top if v is None or not math.isfinite(v) else v for v in values])
    if np.all(ranked == ranked[0]):
        return None
    return spearman(np.asarray(kfs, dtype=np.float64), ranked)


def direction(rho: float | None, lower_is_better: bool) -> str:
    """'smaller K_f better' / 'smaller K_f worse' / 'no consistent dependence' for a Spearman
    rho of a quantity against K_f, by :data:`SPEARMAN_THRESHOLD`."""
    if rho is None:
        return "undefined"
    better = rho if lower_is_better else -rho
    # A time (lower_is_better) must rise with K_f, a turn rate fall, for smaller K_f to be better.
    if better >= SPEARMAN_THRESHOLD:
        return "smaller K_f better"
    if better <= -SPEARMAN_THRESHOLD:
        return "smaller K_f worse"
    return "no consistent dependence"


def combined(verdicts: list[str]) -> str:
    """One verdict for both inputs: theirs if they agree, else 'no consistent dependence'."""
    return verdicts[0] if len(set(verdicts)) == 1 else "no consistent dependence"


def measure(
    t: np.ndarray, xy: np.ndarray, t_switch: float, period: float, settle: float
) -> tuple[dict, dict]:
    """The quantities of one snake (module docstring) and its heading trace (time after the
    switch, delta in rad)."""
    omega = turn_rate(t, xy, t_switch + settle, period)
    speed = chord_speed(t, xy, t_switch + settle, period)
    turn = heading_change(t, xy, t_switch, period, tuple(math.radians(a) for a in ANGLES_DEG))
    angles = [str(a) for a in ANGLES_DEG]
    out = {
        "switch_time_s": t_switch,
        "turn_rate_rad_s": omega,
        "speed_m_s": speed,
        "curvature_rad_m": omega / speed,
        "time_to_turn_s": dict(zip(angles, turn["times"], strict=True)),
        "distance_to_turn_m": dict(zip(angles, turn["distances"], strict=True)),
        "max_heading_change_deg": math.degrees(float(np.abs(turn["delta"]).max())),
        "heading_window_s": turn["t_end"],
    }
    return out, {"time": turn["centres"] - t_switch, "delta": turn["delta"]}


def pool(phases: list[dict], period: float) -> dict:
    """Mean and [min, max] over the switch phases of one (K_f, run); a turn time's mean is None
    (censored) unless every phase reached the angle (``reached`` counts them)."""
    out: dict = {"switch_times_s": [p["switch_time_s"] for p in phases]}
    for key in ("turn_rate_rad_s", "speed_m_s", "curvature_rad_m", "max_heading_change_deg"):
        values = [p[key] for p in phases]
        out[key] = float(np.mean(values))
        out[f"{key}_range"] = [float(np.min(values)), float(np.max(values))]
    out["radius_m"] = out["speed_m_s"] / abs(out["turn_rate_rad_s"])
    out["turn_per_chord_rad"] = out["turn_rate_rad_s"] * period
    for key in ("time_to_turn_s", "distance_to_turn_m"):
        out[key], out[f"{key}_range"] = {}, {}
        for angle in map(str, ANGLES_DEG):
            values = [p[key][angle] for p in phases]
            reached = [v for v in values if v is not None]
            out[key][angle] = float(np.mean(values)) if len(reached) == len(values) else None
            out[f"{key}_range"][angle] = [min(reached), max(reached)] if reached else None
            if key == "time_to_turn_s":
                out.setdefault("reached", {})[angle] = len(reached)
    out["heading_window_s"] = min(p["heading_window_s"] for p in phases)
    out["phases"] = phases
    return out


STYLES = {
    "biased_amplitude": ("tab:red", "-", "o"),
    "biased_amplitude_mirrored": ("tab:blue", "-", "o"),
    "duty_cycle": ("tab:red", "--", "s"),
    "duty_cycle_mirrored": ("tab:blue", "--", "s"),
    "reference": ("0.4", ":", "^"),
}


def plot(path: Path, kfs, per_run, traces, period_1: float, caption: str) -> None:
    """(a) omega, (b) kappa, (c) speed, (d) turn times against K_f (markers: mean over the switch
    phases, bars: their range); (e, f) heading change after the switch, phase 0, every K_f."""
    fig, axes = plt.subplots(2, 3, figsize=(17.0, 10.5))
    x = np.asarray(kfs)

    def plot_key(ax, name: str, key: str, **kw) -> None:
        y = np.array([r[key] for r in per_run[name]])
        lo, hi = np.array([r[f"{key}_range"] for r in per_run[name]]).T
        color, ls, marker = STYLES[name]
        ax.errorbar(
            x, y, yerr=[y - lo, hi - y], color=color, ls=ls, marker=marker, ms=5, capsize=2, **kw
        )

    panels = (
        (axes[0, 0], "turn_rate_rad_s", r"turn rate $\omega$ (rad/s, + = counter-clockwise)"),
        (axes[0, 1], "curvature_rad_m", r"curvature $\kappa = \omega / v$ (rad/m)"),
        (axes[0, 2], "speed_m_s", r"COM speed $v$ along whole-period chords (m/s)"),
    )
    for ax, key, ylabel in panels:
        for name in RUNS:
            plot_key(ax, name, key, label=LABELS[name])
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel(r"frequency ratio $K_f$ (CPG period $K_f P_1$)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title("(a) turn rate per second")
    axes[0, 1].set_title("(b) turn per metre travelled")
    axes[0, 2].set_title("(c) speed (steering and straight)")
    axes[0, 0].legend(fontsize=7.5, loc="best")
    axes[0, 2].set_ylim(bottom=0.0)

    axes[0, 2].annotate(
        "biased amplitude (paper, mirror)\nand reference",
        (0.8, 0.058),
        fontsize=8,
        ha="right",
    )
    axes[0, 2].annotate("duty cycle (paper, mirror)", (0.6, 0.006), fontsize=8)

    ax = axes[1, 0]
    offsets = {pair[0]: -0.006 for pair in INPUTS.values()} | {
        pair[1]: 0.006 for pair in INPUTS.values()
    }
    for pair in INPUTS.values():
        for angle in ANGLES_DEG:
            for run in pair:
                color, ls, _ = STYLES[run]
                mean = [r["time_to_turn_s"][str(angle)] for r in per_run[run]]
                ranges = [r["time_to_turn_s_range"][str(angle)] for r in per_run[run]]
                y = np.array([np.nan if v is None else v for v in mean])
                lo = np.array([np.nan if v is None else v[0] for v in ranges])
                hi = np.array([np.nan if v is None else v[1] for v in ranges])
                ax.errorbar(
                    x + offsets[run],
                    y,
                    yerr=[y - lo, hi - y],
                    color=color,
                    ls=ls,
                    marker="o",
                    ms=5,
                    mfc="white" if angle == 45 else color,
                    capsize=2,
                    lw=1.0 if angle == 45 else 1.6,
                )
                censored = np.isnan(y)
                if censored.any():
                    ends = np.array([r["heading_window_s"] for r in per_run[run]])
                    ax.plot(x[censored], ends[censored], color=color, ls="none", marker="^", ms=9)
    handles = [
        Line2D([], [], color="k", ls="-", label="biased amplitude"),
        Line2D([], [], color="k", ls="--", label="1/12 duty cycle"),
        Line2D([], [], color="tab:red", marker="o", ls="none", label="paper input (clockwise)"),
        Line2D([], [], color="tab:blue", marker="o", ls="none", label="mirror (counter-clockwise)"),
        Line2D([], [], color="0.3", marker="o", ls="none", label="90 deg"),
        Line2D([], [], color="0.3", marker="o", mfc="white", ls="none", label="45 deg"),
    ]
    ax.legend(handles=handles, fontsize=7.5, loc="upper right", ncol=2)
    ax.set_xlabel(r"frequency ratio $K_f$")
    ax.set_ylabel("time to turn the heading by 45 / 90 deg (s after the switch)")
    n_phases = len(per_run[RUNS[0]][0]["switch_times_s"])
    ax.set_title(f"(d) time to turn (mean, range over {n_phases} switch phases)")
    ax.set_ylim(0.0, 1.25 * max(ax.get_ylim()[1], 1.0))
    ax.grid(alpha=0.3)

    cmap = plt.get_cmap("viridis")
    norm = Normalize(min(kfs), max(kfs))
    for ax, (letter, kind) in zip(axes[1, 1:], zip("ef", INPUTS, strict=True), strict=True):
        name, mirror = INPUTS[kind]
        for i, kf in enumerate(kfs):
            for run, ls in ((name, "-"), (mirror, "--")):
                tr = traces[run][i]
                ax.plot(tr["time"], np.degrees(tr["delta"]), color=cmap(norm(kf)), ls=ls, lw=1.1)
        for angle in ANGLES_DEG:
            for sign in (1, -1):
                ax.axhline(sign * angle, color="0.5", lw=0.7, ls=":")
        ax.text(
            0.98,
            0.5,
            "solid: paper input\ndashed: mirror\ndotted: 45 / 90 deg",
            transform=ax.transAxes,
            fontsize=8,
            ha="right",
            va="center",
            bbox={"fc": "white", "ec": "0.7", "alpha": 0.9},
        )
        ax.set_xlabel("time after the switch to the steering input (s)")
        ax.set_ylabel(r"heading change $\theta(t) - \theta_0$ (deg, + = counter-clockwise)")
        ax.set_title(f"({letter}) {INPUT_TITLES[kind]}: heading change, switch phase 0")
        ax.set_ylim(-200.0, 200.0)
        ax.set_yticks(np.arange(-180, 181, 45))
        ax.grid(alpha=0.3)
        bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, pad=0.02)
        bar.set_ticks(list(kfs))
        bar.set_label(r"$K_f$")

    def to_hz(k):
        return 1.0 / (np.maximum(k, 1e-3) * period_1)

    for ax in (*axes[0], axes[1, 0]):
        ax.secondary_xaxis("top", functions=(to_hz, to_hz)).set_xlabel(
            "CPG frequency (Hz)", fontsize=8
        )
    fig.suptitle(caption, fontsize=10.5)
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = make_parser(PREFIX, __doc__.splitlines()[0])
    parser.add_argument("--warmup", type=float, default=10.0, help="straight run before (s)")
    parser.add_argument("--turn", type=float, default=100.0, help="steering time after it (s)")
    parser.add_argument("--settle", type=float, default=10.0, help="ignored start of steering (s)")
    parser.add_argument("--phases", type=int, default=4, help="switch phases per K_f")
    parser.add_argument("--control-dt", type=float, default=0.01, help="control interval (s)")
    add_snake_argument(parser)
    args = parser.parse_args(argv)
    source = source_revision()  # before the simulation imports/uses the working tree
    kfs = KF_GRID
    if args.quick:
        kfs, args.warmup, args.turn, args.settle, args.phases = QUICK_KF_GRID, 1.5, 5.0, 1.0, 1

    config = dataclasses.replace(SnakeConfig.preset(args.snake), control_timestep=args.control_dt)
    period_1 = cpg_period(SnakeSim(config).drive.params, config.cpg_dt)
    if args.warmup < max(kfs) * period_1:
        raise ValueError(f"--warmup must cover one CPG period ({max(kfs) * period_1:.3f} s).")
    dt = config.control_timestep
    rows = row_layout(kfs, args.phases)
    switches = np.array(
        [switch_time(args.warmup, kfs[i] * period_1, q, args.phases, dt) for i, _, q in rows]
    )
    duration = float(switches.max()) + args.turn
    start = time.perf_counter()
    res = simulate(config, kfs, period_1, switches, rows, duration)
    wall = time.perf_counter() - start

    t, com = res["t"], res["com"]
    phases: dict[str, list[list[dict]]] = {name: [[] for _ in kfs] for name in RUNS}
    traces: dict[str, list[dict]] = {name: [None] * len(kfs) for name in RUNS}
    for b, (i, name, q) in enumerate(rows):
        m, trace = measure(t, com[:, b], float(switches[b]), kfs[i] * period_1, args.settle)
        m["diverged"] = bool(res["diverged"][b])
        phases[name][i].append(m)
        if q == 0:
            traces[name][i] = trace
    per_run = {
        name: [{"kf": kf, **pool(phases[name][i], kf * period_1)} for i, kf in enumerate(kfs)]
        for name in RUNS
    }

    # Per steering input: mean over the paper input and its mirror of |omega|, |kappa| and the
    # turn times (None if either is censored), and their Spearman against K_f.
    summary, verdicts = {}, {}
    for kind, pair in INPUTS.items():
        rows_out: dict = {}
        for key in ("turn_rate_rad_s", "curvature_rad_m"):
            rows_out[f"abs_{key}"] = [
                float(np.mean([abs(per_run[r][i][key]) for r in pair])) for i in range(len(kfs))
            ]
        for angle in map(str, ANGLES_DEG):
            for key in ("time_to_turn_s", "distance_to_turn_m"):
                values = []
                for i in range(len(kfs)):
                    both = [per_run[r][i][key][angle] for r in pair]
                    values.append(None if None in both else float(np.mean(both)))
                rows_out[f"{key}_{angle}"] = values
        rows_out["mirror_asymmetry"] = [
            float(sum(w) / sum(abs(v) for v in w))
            for w in zip(
                *([r["turn_rate_rad_s"] for r in per_run[run]] for run in pair), strict=True
            )
        ]
        rho = {
            "abs_curvature_rad_m": trend(kfs, rows_out["abs_curvature_rad_m"]),
            "abs_turn_rate_rad_s": trend(kfs, rows_out["abs_turn_rate_rad_s"]),
            **{
                f"time_to_turn_s_{a}": trend(kfs, rows_out[f"time_to_turn_s_{a}"])
                for a in map(str, ANGLES_DEG)
            },
        }
        rows_out["spearman_vs_kf"] = rho
        verdicts[kind] = {
            "per_metre": direction(rho["abs_curvature_rad_m"], lower_is_better=False),
            "per_second": direction(rho["abs_turn_rate_rad_s"], lower_is_better=False),
            **{
                f"time_to_turn_{a}": direction(rho[f"time_to_turn_s_{a}"], lower_is_better=True)
                for a in map(str, ANGLES_DEG)
            },
        }
        summary[kind] = rows_out
    verdict = {key: combined([verdicts[k][key] for k in INPUTS]) for key in verdicts["duty_cycle"]}
    if args.quick:  # two K_f and 5 s: a Spearman of two points says nothing
        verdicts = {
            kind: dict.fromkeys(v, "not judged (quick mode)") for kind, v in verdicts.items()
        }
        verdict = dict.fromkeys(verdict, "not judged (quick mode)")
    duty = [duty_share(t, args.warmup, kf * period_1) for kf in kfs]
    max_chord_turn = max(abs(r["turn_per_chord_rad"]) for name in RUNS for r in per_run[name])
    quick_note = (
        "quick mode: two K_f, one switch phase, 5 s of steering (turn rates from a few chords, "
        "45/90 deg turns mostly not reached); not a measurement, do not read the verdict"
        if args.quick
        else None
    )
    metrics = {
        "snake": args.snake,
        "question": "issue 32 §4: does a smaller K_f (higher CPG frequency) steer better?",
        "definitions": {
            "turn_rate": "steering.turn_rate: least-squares slope of the unwrapped direction of "
            f"COM chords between whole CPG periods K_f P_1 after t_s + {args.settle} s (rad/s)",
            "speed": "sum of the lengths of the same chords / their total time (m/s)",
            "curvature": "turn_rate / speed (rad/m)",
            "heading": "direction of COM(t + P/2) - COM(t - P/2); theta_0 = direction of "
            "COM(t_s) - COM(t_s - P)",
            "time_to_turn": "first t >= t_s with |theta(t) - theta_0| >= angle, minus t_s (s); "
            "per (K_f, run) the mean over the switch phases, null unless every phase reached it",
            "distance_to_turn": "whole-period chord length walked from t_s to that time (m)",
            "switch_phases": f"t_s = warmup + q K_f P_1 / {args.phases}, q = 0..{args.phases - 1}, "
            "rounded up to the control grid",
            "summary": "mean over the paper input and its mirror of |turn_rate|, |curvature| and "
            "the turn times (null if either is censored); Spearman against K_f, censored times "
            "ranked tied largest",
            "decision": f"|Spearman| >= {SPEARMAN_THRESHOLD} in the same direction for both "
            "inputs, else 'no consistent dependence'",
        },
        "kf_grid": list(kfs),
        "cpg_period_kf1_s": period_1,
        "cpg_period_s": [kf * period_1 for kf in kfs],
        "cpg_frequency_hz": [1.0 / (kf * period_1) for kf in kfs],
        "warmup_s": args.warmup,
        "steering_s": args.turn,
        "settle_s": args.settle,
        "switch_phases": args.phases,
        "control_timestep_s": dt,
        "duty_fraction": DUTY_FRACTION,
        "duty_share_realised": duty,
        "max_turn_per_chord_rad": max_chord_turn,
        "runs": per_run,
        "summary": summary,
        "verdicts_per_input": verdicts,
        "verdict": verdict,
        "quick_note": quick_note,
        "simulated_seconds": float(t[-1]),
        "snakes": len(rows),
        "wall_time_s": wall,
        "diverged": bool(res["diverged"].any()),
        "source": source,
    }
    out: Path = args.out
    ba, dc = summary["biased_amplitude"]["spearman_vs_kf"], summary["duty_cycle"]["spearman_vs_kf"]
    caption = (
        f"{args.snake} snake: straight (u = 0.5) for {args.warmup:g} s, then the steering input "
        f"for {args.turn:g} s ({args.phases} switch phases; rates after {args.settle:g} s more); "
        rf"$P_1$ = {period_1:.4f} s"
        "\nSpearman vs $K_f$ of |$\\kappa$| (rad/m): biased amplitude "
        f"{_fmt(ba['abs_curvature_rad_m'])}, duty cycle {_fmt(dc['abs_curvature_rad_m'])}; "
        f"of |$\\omega$| (rad/s): {_fmt(ba['abs_turn_rate_rad_s'])}, "
        f"{_fmt(dc['abs_turn_rate_rad_s'])}  (smaller $K_f$ steers better if <= "
        f"-{SPEARMAN_THRESHOLD} for both)"
        + ("\nQUICK MODE: not a measurement" if args.quick else "")
    )
    plot(out / f"{PREFIX}.png", kfs, per_run, traces, period_1, caption)
    write_metrics(out / "metrics.json", metrics)
    if quick_note:
        print(quick_note)
    print_summary(metrics, ("kf_grid", "verdict", "wall_time_s"))
    for kind in INPUTS:
        print(kind, summary[kind])
    return metrics


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:+.2f}"


if __name__ == "__main__":
    main()
