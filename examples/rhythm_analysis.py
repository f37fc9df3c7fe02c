"""Where a trained snake's speed comes from: the rhythm of its tonic actions against the CPG's.

Loads a checkpoint as ``optionrl-eval`` does (one snake, domain randomisation off, the run inside
one physical episode, the checkpoint's curriculum level held), runs the policy deterministically
and, the same way through the same env, the open-loop symmetric gait (a = 0, i.e. tonic inputs
u^e = u^f = 0.5, at K_f = 1), then the policy again with each rhythm filter of the env
(``env.factory.tonic_filter``, envs/snake/action_filter.py). Per run, sampled at the 20 Hz control
rate (sample k: the end of control step k):

- spectra (Welch: Hann segments of ``nperseg`` samples, 50 % overlap, mean removed) of every
  action dimension as the CPG receives it (after the filter; ``policy_action`` is the learner's
  output), of the link curvatures kappa_i and of the CPG outputs psi_i: the share of the power
  (DC excluded) in 0.5-1.5 Hz and the peak frequency; the body wave's frequency is the peak of
  the summed curvature spectra, against the chosen K_f and the CPG's own frequency
  ``1 / (K_f P_1)`` there (P_1: ``cpg_period``, the period at K_f = 1);
- amplitudes: link bend ``delta_i = kappa_i l`` and psi_i as half their 5-95 % range, chamber
  pressures as their 95th percentile;
- wheel slip: each rigid module's (head, modules, tail) velocity in its own frame, forward along
  the body axis and lateral along the wheel axles (wheels roll forward only, so lateral motion is
  sliding): mean |v_lat|, mean v_fwd and ``slip = mean |v_lat| / mean |v|``;
- COM speed: mean of the per-step COM speed (as ``optionrl-eval``), of the 1 s COM displacements
  (the undulation averaged out, turns kept) and the net displacement over the run.

``closest_to_cpg_rhythm`` names the filter run whose body wave is closest to the CPG's own
frequency. Writes ``rhythm.png`` and ``metrics.json`` into ``--out``.

    python examples/rhythm_analysis.py --checkpoint docs/checkpoints/snake_ppoc.pt [--quick]
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import mujoco
import numpy as np
import torch
from _common import make_parser, print_summary, save_figure, source_revision, write_metrics
from scipy.signal import welch  # scipy comes with dm-control
from trajectory import load_run, single_snake

from optionrl_envs.snake import sensors
from optionrl_envs.snake.action_filter import cpg_period
from optionrl_envs.snake.simulator import SnakeSim
from optionrl_envs.tasks.evaluation import Trace, goal_env, rollout_trace, tracking_metrics

BAND_HZ = (0.5, 1.5)
SHOW_HZ = 3.0  # spectra are drawn up to here
WINDOW_S = 1.0  # COM displacement window of com_speed_1s_mps
OPEN_LOOP = "open_loop"
POLICY = "policy"


def filter_variants(holds: list[float], cutoffs: list[float]) -> dict[str, dict[str, Any]]:
    """Run name -> ``tonic_filter`` config of the filtered policy runs."""
    out = {f"hold_{h:g}": {"mode": "hold", "hold_fraction": h} for h in holds}
    return out | {f"lowpass_{f:g}hz": {"mode": "lowpass", "cutoff_hz": f} for f in cutoffs}


def open_loop_policy(n_links: int) -> Callable[[Any], Any]:
    """A policy writing a = 0 (u^e = u^f = 0.5, eq. (decoder)) and K_f = 1 to every snake."""

    def act(td: Any) -> Any:
        td.set("action", torch.zeros(*td.batch_size, n_links))
        td.set("kf", torch.ones(*td.batch_size))
        return td

    return act


def rigid_bodies(sim: SnakeSim) -> list[str]:
    """Names of the wheeled rigid bodies, head to tail."""
    n = sim.config.n_links
    return ["head", *(f"module{i}" for i in range(1, n)), "tail"]


def body_velocities(sim: SnakeSim, names: list[str]) -> np.ndarray:
    """Linear velocity of each named body of snake 0 in its own frame, (len(names), 2):
    ``[forward (+x, towards the head), lateral (+y, along the wheel axles)]``
    (``mj_objectVelocity`` from MuJoCo's ``cvel``, computed at the start of the last substep)."""
    m, d, out = sim.models[0], sim.datas[0], np.zeros(6)
    rows = []
    for name in names:
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, m.body(name).id, out, 1)
        rows.append(out[3:5].copy())
    return np.array(rows)


def record(env: Any, policy: Callable[[Any], Any], steps: int) -> tuple[Trace, dict[str, Any]]:
    """:func:`rollout_trace` of snake 0 plus its signals, sample k at the end of step k as in
    the trace: the learner's action a_k, the action the CPG received ``logit(u^e)`` (after the
    filter), kappa, psi, chamber pressures and the rigid bodies' velocities, all read from the
    simulator; ``com`` (T + 1, 2) also holds the position at the reset. The run must stay inside
    one physical episode (:func:`single_snake`)."""
    sim = goal_env(env).sim
    names = rigid_bodies(sim)
    rows: dict[str, list[np.ndarray]] = {}

    def log(name: str, value: np.ndarray) -> None:
        rows.setdefault(name, []).append(np.array(value, dtype=np.float64))

    def observe(_: int) -> None:  # the state at t = k dt, before the policy acts at step k
        ue = sim.drive.tonic[0, 0::2]
        log("applied_action", np.log(ue) - np.log1p(-ue))
        log("curvature", sensors.curvatures(sim.qpos, sim.layout)[0])
        log("psi", sim.drive.psi[0])
        log("pressure", sensors.chamber_pressures(sim.act, sim.layout)[0])
        log("com", sensors.com_position(sim.datas)[0])
        log("body_velocity", body_velocities(sim, names))

    def act(td: Any) -> Any:
        td = policy(td)
        log("policy_action", td["action"][0].detach().cpu().numpy())
        return td

    trace = rollout_trace(env, act, steps, before_step=observe)
    observe(steps)
    signals: dict[str, Any] = {k: np.stack(v)[1:] for k, v in rows.items() if k != "policy_action"}
    signals |= {"policy_action": np.stack(rows["policy_action"]), "com": np.stack(rows["com"])}
    return trace, signals | {"bodies": names}


def spectrum(x: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """Welch power spectral density of the columns of ``x`` (T, m): frequencies (F,), PSD (F, m)."""
    return welch(x, fs=fs, nperseg=min(nperseg, len(x)), detrend="constant", axis=0)


def band_share(f: np.ndarray, psd: np.ndarray, band: tuple[float, float] = BAND_HZ) -> np.ndarray:
    """Share of the power above DC in ``band``: ``sum_{f in band} S / sum_{f > 0} S``, (m,);
    NaN for a constant signal."""
    inside = (f >= band[0]) & (f <= band[1])
    total = psd[f > 0].sum(axis=0)
    share = np.full(total.shape, np.nan)
    np.divide(psd[inside].sum(axis=0), total, out=share, where=total > 0)
    return share


def peak_hz(f: np.ndarray, psd: np.ndarray) -> np.ndarray:
    """Frequency of the largest PSD value above DC, per column, (m,); NaN for a constant signal."""
    above = f > 0
    peak = f[above][np.argmax(psd[above], axis=0)]
    return np.where(psd[above].sum(axis=0) > 0, peak, np.nan)


def half_range(x: np.ndarray) -> np.ndarray:
    """Half the 5-95 percentile range of the columns of ``x``: a robust oscillation amplitude."""
    return 0.5 * (np.percentile(x, 95, axis=0) - np.percentile(x, 5, axis=0))


def spectral(x: np.ndarray, fs: float, nperseg: int) -> dict[str, Any]:
    f, psd = spectrum(x, fs, nperseg)
    return {
        "band_power_share": band_share(f, psd).tolist(),
        "peak_hz": peak_hz(f, psd).tolist(),
        "f": f,
        "psd": psd,
    }


def run_metrics(
    trace: Trace, signals: Mapping[str, Any], period_kf1: float, link_length: float, nperseg: int
) -> dict[str, Any]:
    """The measurements of one run (module docstring); ``f`` / ``psd`` entries are for plots."""
    fs = 1.0 / trace.dt
    kf = trace.kf_applied[:, 0]  # the K_f the CPG ran at (options, fixed K_f or an action)
    kf_mean = float(np.mean(kf))
    curvature = spectral(signals["curvature"], fs, nperseg)
    wave = curvature["psd"].sum(axis=1, keepdims=True)
    velocity = signals["body_velocity"]  # (T, M, 2)
    lateral = np.abs(velocity[..., 1]).mean(axis=0)
    speed = np.linalg.norm(velocity, axis=-1).mean(axis=0)
    com, window = signals["com"], round(WINDOW_S / trace.dt)
    windows = np.linalg.norm(com[window::window] - com[:-window:window], axis=1) / WINDOW_S
    stats = tracking_metrics(trace)
    return {
        "kf_mean": kf_mean,
        "kf_values": sorted({float(v) for v in kf}),
        "cpg_frequency_at_kf_hz": 1.0 / (kf_mean * period_kf1),
        "action": spectral(signals["applied_action"], fs, nperseg),
        "policy_action": spectral(signals["policy_action"], fs, nperseg),
        "action_std": signals["applied_action"].std(axis=0).tolist(),
        "curvature": curvature,
        "body_wave_hz": float(peak_hz(curvature["f"], wave)[0]),
        "psi": spectral(signals["psi"], fs, nperseg),
        "bend_amplitude_rad": half_range(signals["curvature"] * link_length).tolist(),
        "psi_amplitude": half_range(signals["psi"]).tolist(),
        "pressure_p95_psi": np.percentile(signals["pressure"], 95, axis=0).tolist(),
        "wheel_slip": {
            "bodies": signals["bodies"],
            "lateral_speed_mps": lateral.tolist(),
            "forward_speed_mps": velocity[..., 0].mean(axis=0).tolist(),
            "slip": (lateral / speed).tolist(),
            "slip_mean": float(np.mean(lateral / speed)),
        },
        "com_speed_mps": stats["speed_mps"],
        "com_speed_1s_mps": float(windows.mean()),
        "com_net_speed_mps": float(np.linalg.norm(com[-1] - com[0]) / ((len(com) - 1) * trace.dt)),
        "goals_reached": int(stats["reached"]),
        "tasks_ended": int(stats["tasks"]),
    }


def without_arrays(value: Any) -> Any:
    """``value`` without the ``f`` / ``psd`` plot arrays."""
    if isinstance(value, dict):
        return {k: without_arrays(v) for k, v in value.items() if k not in ("f", "psd")}
    return value


def label(name: str, runs: Mapping[str, Mapping[str, Any]]) -> str:
    if name == OPEN_LOOP:
        return "open loop a=0, K_f=1"
    spec = runs[name]["tonic_filter"]
    if spec is None:
        return "policy"
    if spec["mode"] == "hold":
        return f"+ hold {spec['hold_fraction']:g} P"
    return f"+ low-pass {spec['cutoff_hz']:g} Hz"


def strongest_filters(runs: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The policy run and, per filter mode, its strongest run (longest hold, lowest cut-off)."""
    out = [POLICY]
    for mode, key, sign in (("hold", "hold_fraction", -1.0), ("lowpass", "cutoff_hz", 1.0)):
        named = [(n, r["tonic_filter"]) for n, r in runs.items() if r["tonic_filter"]]
        named = [(sign * spec[key], n) for n, spec in named if spec["mode"] == mode]
        out += [min(named)[1]] if named else []
    return out


def plot(runs: Mapping[str, Mapping[str, Any]], title: str, path: Path) -> None:
    """Eight panels: the policy's action spectra, every run's body-wave spectrum, action traces,
    body-wave frequency against the CPG's, bend and pressure amplitudes per link, COM speed with
    wheel slip, and the action power share in 0.5-1.5 Hz."""
    names = list(runs)
    colours = {name: f"C{i}" for i, name in enumerate(names)}
    policy = runs[POLICY]
    cpg_hz = policy["cpg_frequency_at_kf_hz"]
    fig, axes = plt.subplots(2, 4, figsize=(21, 9.5))
    (ax_a, ax_k, ax_t, ax_f), (ax_bend, ax_p, ax_v, ax_s) = axes
    x = np.arange(len(names))

    def band(ax: plt.Axes) -> None:
        ax.axvspan(*BAND_HZ, color="0.92", zorder=0)
        ax.axvline(cpg_hz, color="k", ls="--", lw=0.8, label=f"CPG at K_f: {cpg_hz:.2f} Hz")
        ax.set(xlim=(0, SHOW_HZ), xlabel="frequency (Hz)", yscale="log")

    def per_run(ax: plt.Axes) -> None:
        ax.set_xticks(x, [label(n, runs) for n in names], fontsize=7, rotation=35, ha="right")

    f, psd = policy["action"]["f"], policy["action"]["psd"]
    for i in range(psd.shape[1]):
        share = policy["action"]["band_power_share"][i]
        ax_a.plot(f, psd[:, i], lw=1.2, label=f"$a_{i + 1}$: {100 * share:.0f}% in 0.5-1.5 Hz")
    ax_a.axvline(policy["body_wave_hz"], color="tab:red", ls=":", lw=1.2, label="body wave")
    band(ax_a)
    ax_a.set(ylabel="PSD (1/Hz)", title="policy's tonic actions a (no filter)")
    ax_a.legend(fontsize=7)

    for name in names:
        run = runs[name]
        wave = run["curvature"]["psd"].sum(axis=1)
        ax_k.plot(run["curvature"]["f"], wave, color=colours[name], lw=1)
    band(ax_k)
    ax_k.set(ylabel=r"$\sum_i$ PSD of $\kappa_i$ (1/(m$^2$ Hz))", title="body wave spectrum")
    ax_k.legend(fontsize=7)

    dim = int(np.argmax(policy["action"]["band_power_share"]))
    for name in strongest_filters(runs):
        a = runs[name]["trace_action"][:, dim]
        t = np.arange(len(a)) * runs[name]["dt"]
        show = (t >= 5.0) & (t < 15.0) if t[-1] >= 15.0 else slice(None)
        ax_t.plot(t[show], a[show], color=colours[name], lw=1, label=label(name, runs))
    ax_t.set(xlabel="t (s)", ylabel=f"$a_{dim + 1}$ received by the CPG", title="action trace")
    ax_t.legend(fontsize=7)

    ax_f.bar(x, [runs[n]["body_wave_hz"] for n in names], color=[colours[n] for n in names])
    ax_f.axhline(cpg_hz, color="k", ls="--", lw=0.8, label="CPG's own frequency at K_f")
    ax_f.axhline(0.72, color="tab:red", ls=":", lw=1, label="0.72 Hz")
    per_run(ax_f)
    ax_f.set(ylabel="Hz", title="body wave frequency (curvature peak)")
    ax_f.legend(fontsize=7)

    links = np.arange(1, len(policy["bend_amplitude_rad"]) + 1)
    width = 0.8 / len(names)
    for j, name in enumerate(names):
        xj = links + (j - 0.5 * (len(names) - 1)) * width
        bend = runs[name]["bend_amplitude_rad"]
        ax_bend.bar(xj, bend, width, color=colours[name], label=label(name, runs))
        pressure = np.reshape(runs[name]["pressure_p95_psi"], (-1, 2)).max(axis=1)
        ax_p.bar(xj, pressure, width, color=colours[name])
    ax_bend.set(xlabel="link", ylabel="bend amplitude (rad)", title="link bend, half 5-95 % range")
    ax_bend.set_ylim(0, 1.45 * max(max(r["bend_amplitude_rad"]) for r in runs.values()))
    ax_bend.legend(fontsize=7, ncol=3, loc="upper center")
    ax_p.set(xlabel="link", ylabel="psi", title="chamber pressure p95 (larger of e/f)")
    ax_bend.set_xticks(links)
    ax_p.set_xticks(links)

    speed = [runs[n]["com_speed_1s_mps"] for n in names]
    ax_v.bar(x, speed, color=[colours[n] for n in names])
    for xi, n in zip(x, names, strict=True):
        slip = runs[n]["wheel_slip"]["slip_mean"]
        ax_v.annotate(f"slip {slip:.2f}", (xi, speed[xi]), ha="center", va="bottom", fontsize=7)
    per_run(ax_v)
    ax_v.set(ylabel="m/s", title="COM speed over 1 s windows; mean wheel slip")

    for xi, n in zip(x, names, strict=True):
        share = runs[n]["action"]["band_power_share"]
        ax_s.plot(np.full(len(share), xi), share, "o", color=colours[n], ms=4, alpha=0.6)
        ax_s.plot(xi, np.mean(share), "_", color="k", ms=18, mew=2)
    per_run(ax_s)
    ax_s.set(ylim=(0, 1), ylabel="share", title="action power in 0.5-1.5 Hz (dots: a_i, bar: mean)")
    fig.suptitle(title)
    save_figure(fig, path)


def main() -> None:
    parser = make_parser("rhythm_analysis", __doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="a checkpoints/*.pt file")
    parser.add_argument("--steps", type=int, default=1000, help="control steps (20 per s)")
    parser.add_argument("--level", type=int, default=None, help="curriculum level (default: run's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--nperseg", type=int, default=400, help="Welch segment (samples)")
    parser.add_argument(
        "--holds", type=float, nargs="*", default=[0.5, 1.0, 2.0], help="hold fractions h"
    )
    parser.add_argument(
        "--cutoffs", type=float, nargs="*", default=[0.5, 0.25, 0.1], help="low-pass f_c (Hz)"
    )
    args = parser.parse_args()
    steps, holds, cutoffs = args.steps, args.holds, args.cutoffs
    if args.quick:  # 10 s, the strongest filter of each mode
        steps, holds, cutoffs = 200, holds[-1:], cutoffs[-1:]
    torch.set_num_threads(1)
    variants: dict[str, dict[str, Any] | None] = {POLICY: None} | filter_variants(holds, cutoffs)
    runs: dict[str, dict[str, Any]] = {}
    for name, tonic_filter in variants.items():
        overrides = single_snake(steps)
        overrides["factory"]["tonic_filter"] = tonic_filter
        env, policy, _ = load_run(args.checkpoint, overrides, seed=args.seed)
        base = goal_env(env)
        level = base.task.tracking.level if args.level is None else args.level
        config = base.sim.config
        period = cpg_period(base.sim.drive.params, config.cpg_dt)
        policies = {name: policy}
        if name == POLICY:  # the open-loop gait through the same env
            policies = {OPEN_LOOP: open_loop_policy(config.n_links), POLICY: policy}
        for run_name, run_policy in policies.items():
            env.set_seed(args.seed)
            with base.task.tracking.hold_level(level):
                trace, signals = record(env, run_policy, steps)
            runs[run_name] = run_metrics(trace, signals, period, config.link_length, args.nperseg)
            runs[run_name] |= {
                "tonic_filter": None if run_name == OPEN_LOOP else tonic_filter,
                "trace_action": signals["applied_action"],
                "dt": trace.dt,
            }
            print(f"{run_name}: {runs[run_name]['com_speed_1s_mps']:.3f} m/s")
        env.close()
    runs = {OPEN_LOOP: runs.pop(OPEN_LOOP)} | runs
    title = (
        f"{args.checkpoint}: level {level}, {steps} deterministic steps, one snake; "
        "'+ ...': the same policy with env.factory.tonic_filter (P: CPG period at K_f)"
    )
    plot(runs, title, args.out / "rhythm.png")
    filtered = [n for n, r in runs.items() if r["tonic_filter"] is not None]
    miss = {n: abs(runs[n]["body_wave_hz"] - runs[n]["cpg_frequency_at_kf_hz"]) for n in filtered}
    f = runs[POLICY]["action"]["f"]
    metrics = {
        "checkpoint": str(args.checkpoint),
        "level": level,
        "steps": steps,
        "control_hz": 1.0 / runs[POLICY]["dt"],
        "band_hz": list(BAND_HZ),
        "welch_nperseg": min(args.nperseg, steps),
        "frequency_resolution_hz": float(f[1] - f[0]),
        "cpg_period_kf1_s": period,
        "cpg_frequency_kf1_hz": 1.0 / period,
        # the filter run whose body wave is closest to the CPG's own frequency at its K_f
        "closest_to_cpg_rhythm": min(miss, key=miss.get) if miss else None,
        "runs": {
            name: without_arrays({k: v for k, v in run.items() if k not in ("trace_action", "dt")})
            for name, run in runs.items()
        },
        "source": source_revision(),
    }
    write_metrics(args.out / "metrics.json", metrics)
    keys = ("com_speed_1s_mps", "body_wave_hz", "cpg_frequency_at_kf_hz")
    for name, run in metrics["runs"].items():
        print(f"--- {name}")
        print_summary(run, keys)
        print(f"action band share: {np.round(run['action']['band_power_share'], 3).tolist()}")
    print(f"closest_to_cpg_rhythm: {metrics['closest_to_cpg_rhythm']}")


if __name__ == "__main__":
    main()
