"""Paper Fig. ampfreqvel: average forward velocity over tonic amplitude u and frequency ratio K_f.

Paper Sec. IV-B: 2500 uniform samples of (u, K_f) in [0.4, 0.8] x [0.45, 1.05], all tonic inputs
u_i^q equal to u in one sample. Here the samples are the cell centres of a 50 x 50 grid over that
region (uniform coverage; the curve at u = 0.5 is a grid row). Every sample is one snake of a
batched :class:`optionrl_envs.snake.SnakeSim` started straight at the origin heading +x; after a
transient
the velocity is the centre-of-mass displacement along the initial heading (+x) over a whole
number of CPG periods divided by that time (:func:`_common.whole_period_velocity`).

Run: ``python examples/locomotion_map.py --out docs/figures`` (``--quick`` for a smoke test;
``--snake lagged`` for the first calibration, default ``paper_kf``).
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from _common import (
    add_snake_argument,
    make_parser,
    print_summary,
    save_figure,
    source_revision,
    whole_period_velocity,
    write_metrics,
)
from tqdm import tqdm

from optionrl_envs.snake import SnakeConfig, SnakeSim
from optionrl_envs.snake.action_filter import cpg_period
from optionrl_envs.snake.sensors import com_position

AMPLITUDE_RANGE = (0.4, 0.8)
KF_RANGE = (0.45, 1.05)
REFERENCE_AMPLITUDE = 0.5
PREFIX = "locomotion"


def cell_centres(lo: float, hi: float, n: int) -> np.ndarray:
    """Centres lo + (hi - lo) (k + 1/2) / n, k = 0..n-1, of n equal cells covering [lo, hi]."""
    if n < 1:
        raise ValueError(f"the number of grid cells must be >= 1, got {n}.")
    return lo + (hi - lo) * (np.arange(n) + 0.5) / n


def average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n of ``x``; tied values share the mean of the ranks they occupy."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(x.size)
    ranks[order] = np.arange(1, x.size + 1)
    _, group, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(group, weights=ranks)
    return sums[group] / counts[group]


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation: the Pearson correlation of the average ranks of x and y."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"need two 1-D arrays of equal length >= 2, got {x.shape} and {y.shape}.")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("spearman needs finite values; drop diverged (NaN) samples first.")
    rx, ry = average_ranks(x) - (x.size + 1) / 2, average_ranks(y) - (y.size + 1) / 2
    denom = np.sqrt((rx * rx).sum() * (ry * ry).sum())
    return float((rx * ry).sum() / denom) if denom > 0 else float("nan")


@dataclass(frozen=True)
class MapRun:
    """Timing of one map sample: discard ``transient`` s, then average over ``window`` s
    (whole periods of the CPG, whose period at K_f = 1 is ``period_kf1`` s)."""

    transient: float
    window: float
    period_kf1: float


def run_batch(
    config: SnakeConfig, run: MapRun, amplitude: np.ndarray, kf: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Simulate one batch of snakes with constant tonic inputs u_i^q = amplitude[b] and K_f =
    kf[b]; return (forward COM velocity (B,) in m/s, diverged mask (B,))."""
    batch = amplitude.size
    sim = SnakeSim(config, batch)
    tonic = np.repeat(amplitude[:, None], 2 * config.n_links, axis=1)
    n_steps = int(np.ceil((run.transient + run.window) / config.control_timestep - 1e-9))
    com = [com_position(sim.datas)[:, 0]]
    diverged = np.zeros(batch, dtype=bool)
    for _ in range(n_steps):
        sim.begin_step(None, kf, tonic=tonic)
        sim.step_physics()
        diverged |= sim.end_step()
        com.append(com_position(sim.datas)[:, 0])
    t = np.arange(n_steps + 1) * config.control_timestep
    velocity = whole_period_velocity(
        t, np.stack(com), run.transient, run.window, kf * run.period_kf1
    )
    velocity[diverged] = np.nan
    return velocity, diverged


def locomotion_map(
    config: SnakeConfig,
    run: MapRun,
    amplitudes: np.ndarray,
    kfs: np.ndarray,
    batch_size: int = 50,
    workers: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Forward velocity on the grid amplitudes x kfs, shape (n_u, n_kf), and its diverged mask.

    The flattened grid is cut into batches of ``batch_size`` snakes, run on ``workers``
    processes (in this process if ``workers == 1``)."""
    if batch_size < 1 or workers < 1:
        raise ValueError(f"batch_size and workers must be >= 1, got {batch_size}, {workers}.")
    uu, kk = np.meshgrid(amplitudes, kfs, indexing="ij")
    flat_u, flat_k = uu.ravel(), kk.ravel()
    chunks = [slice(i, i + batch_size) for i in range(0, flat_u.size, batch_size)]
    args = [(config, run, flat_u[c], flat_k[c]) for c in chunks]
    bar = tqdm(total=flat_u.size, desc="locomotion map", unit="snake")
    results = []
    if workers == 1:
        for a in args:
            results.append(run_batch(*a))
            bar.update(a[2].size)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for a, res in zip(args, pool.map(run_batch, *zip(*args, strict=True)), strict=True):
                results.append(res)
                bar.update(a[2].size)
    bar.close()
    velocity = np.concatenate([r[0] for r in results]).reshape(uu.shape)
    diverged = np.concatenate([r[1] for r in results]).reshape(uu.shape)
    return velocity, diverged


def cell_edges(centres: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Edges of the equal cells whose centres are ``centres`` over [lo, hi]."""
    return np.linspace(lo, hi, centres.size + 1)


def plot_map(
    path: Path, amplitudes: np.ndarray, kfs: np.ndarray, velocity: np.ndarray, caption: str
) -> None:
    """Heatmap of forward velocity over (K_f, u) with a colorbar; ``caption`` under the title."""
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    mesh = ax.pcolormesh(
        cell_edges(kfs, *KF_RANGE),
        cell_edges(amplitudes, *AMPLITUDE_RANGE),
        velocity,
        cmap="viridis",
        shading="flat",
    )
    fig.colorbar(mesh, ax=ax, label="average forward COM velocity (m/s)")
    ax.set_xlabel("frequency ratio $K_f$")
    ax.set_ylabel("tonic amplitude $u_i^q$")
    ax.set_title(
        f"Locomotion velocity over amplitude and $K_f$ ({velocity.size} samples)\n{caption}",
        fontsize=10,
    )
    save_figure(fig, path)


def curve_rows(amplitudes: np.ndarray, targets: tuple[float, ...]) -> list[int]:
    """Indices of the grid rows nearest to each target amplitude (duplicates removed)."""
    rows = [int(np.argmin(np.abs(amplitudes - a))) for a in targets]
    return sorted(set(rows))


def plot_curves(
    path: Path,
    amplitudes: np.ndarray,
    kfs: np.ndarray,
    velocity: np.ndarray,
    rows: list[int],
    caption: str,
) -> None:
    """Velocity vs K_f for a few amplitudes (grid rows); ``caption`` under the title."""
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    colors = plt.cm.plasma(np.linspace(0.0, 0.85, len(rows)))
    for row, color in zip(rows, colors, strict=True):
        ax.plot(kfs, velocity[row], "o-", ms=2.5, color=color, label=f"u = {amplitudes[row]:.3f}")
    ax.set_xlabel("frequency ratio $K_f$")
    ax.set_ylabel("average forward COM velocity (m/s)")
    ax.set_title(f"Velocity vs frequency ratio at fixed tonic amplitude\n{caption}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(title="tonic amplitude")
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = make_parser("locomotion_map", __doc__.splitlines()[0])
    parser.add_argument("--n-amplitude", type=int, default=50, help="grid rows over u")
    parser.add_argument("--n-kf", type=int, default=50, help="grid columns over K_f")
    parser.add_argument("--transient", type=float, default=3.0, help="discarded start (s)")
    parser.add_argument("--window", type=float, default=3.3, help="averaging window (s)")
    parser.add_argument("--batch-size", type=int, default=50, help="snakes per SnakeSim batch")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    add_snake_argument(parser)
    args = parser.parse_args(argv)
    source = source_revision()  # before the simulation imports/uses the working tree
    if args.quick:
        args.n_amplitude, args.n_kf, args.transient, args.window = 2, 3, 1.0, 1.2
        args.workers = 1

    config = SnakeConfig.preset(args.snake)
    run = MapRun(
        args.transient, args.window, cpg_period(SnakeSim(config).drive.params, config.cpg_dt)
    )
    amplitudes = cell_centres(*AMPLITUDE_RANGE, args.n_amplitude)
    kfs = cell_centres(*KF_RANGE, args.n_kf)
    start = time.perf_counter()
    velocity, diverged = locomotion_map(config, run, amplitudes, kfs, args.batch_size, args.workers)
    wall = time.perf_counter() - start

    out: Path = args.out
    caption = (
        f"COM velocity along the initial heading, whole CPG periods after {args.transient:g} s"
    )
    plot_map(out / f"{PREFIX}_map.png", amplitudes, kfs, velocity, caption)
    rows = curve_rows(amplitudes, (0.4, REFERENCE_AMPLITUDE, 0.6, 0.7, 0.8))
    plot_curves(out / f"{PREFIX}_velocity_vs_kf.png", amplitudes, kfs, velocity, rows, caption)

    ref = int(np.argmin(np.abs(amplitudes - REFERENCE_AMPLITUDE)))
    valid = ~diverged
    kk = np.broadcast_to(kfs, velocity.shape)
    metrics = {
        "snake": args.snake,
        "figure": "paper Fig. ampfreqvel",
        "velocity_definition": (
            "centre-of-mass displacement along the initial heading (+x) over "
            f"floor({args.window}/P) whole CPG periods P = K_f * {run.period_kf1:.4f} s, "
            f"after a {args.transient} s transient, divided by that time"
        ),
        "n_samples": int(velocity.size),
        "grid": {"n_amplitude": args.n_amplitude, "n_kf": args.n_kf, "layout": "cell centres"},
        "amplitude_range": list(AMPLITUDE_RANGE),
        "kf_range": list(KF_RANGE),
        "cpg_period_kf1_s": run.period_kf1,
        "simulated_seconds_per_sample": args.transient + args.window,
        "simulated_seconds_total": velocity.size * (args.transient + args.window),
        "wall_time_s": wall,
        "workers": args.workers,
        "batch_size": args.batch_size,
        "diverged_samples": int(diverged.sum()),
        "velocity_vs_kf": {
            "amplitude": float(amplitudes[ref]),
            "kf": kfs.tolist(),
            "velocity_m_s": velocity[ref].tolist(),
        },
        "spearman_velocity_kf": spearman(kk[valid], velocity[valid]),
        "spearman_velocity_kf_by_amplitude": {
            f"{amplitudes[r]:.3f}": spearman(kfs[valid[r]], velocity[r][valid[r]]) for r in rows
        },
        "spearman_velocity_amplitude": spearman(
            np.broadcast_to(amplitudes[:, None], velocity.shape)[valid], velocity[valid]
        ),
        "velocity_grid_m_s": {
            "amplitude": amplitudes.tolist(),
            "kf": kfs.tolist(),
            "velocity": velocity.tolist(),
        },
        "velocity_m_s": {
            "min": float(np.nanmin(velocity)),
            "max": float(np.nanmax(velocity)),
            "mean": float(np.nanmean(velocity)),
        },
        "source": source,
    }
    write_metrics(out / f"{PREFIX}_metrics.json", metrics)
    print_summary(
        metrics,
        ("n_samples", "wall_time_s", "spearman_velocity_kf", "velocity_m_s", "diverged_samples"),
    )
    return metrics


if __name__ == "__main__":
    main()
