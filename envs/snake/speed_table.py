"""Open-loop speed table (paper Fig. ampfreqvel): head-first speed over tonic amplitude x K_f.

``python -m optionrl_envs.snake.speed_table [--amplitudes 0.4,0.5,0.8,1.0] [--kfs 0.45,...]
[--seconds 12] [--preset paper_kf|lagged]`` prints one row per amplitude (m/s along the mean
heading, negative = tail first) and the Spearman correlation of speed with K_f. All snakes of
the table run as one batch. ``--preset`` picks a named :class:`SnakeConfig`
(:data:`~optionrl_envs.snake.config.PRESETS`; ``paper_kf`` = the recalibration on which K_f is
the speed lever).
"""

from __future__ import annotations

import argparse

import numpy as np

from optionrl_envs.snake.config import PRESETS, SnakeConfig
from optionrl_envs.snake.openloop import forward_and_sideways, rollout_tonic
from optionrl_envs.snake.simulator import SnakeSim


def speed_table(
    config: SnakeConfig,
    amplitudes: np.ndarray | list[float],
    kfs: np.ndarray | list[float],
    seconds: float,
    skip_seconds: float = 4.0,
) -> np.ndarray:
    """Head-first speed (len(amplitudes), len(kfs)) with all 2n tonic inputs equal to the
    amplitude, averaged from ``skip_seconds`` to ``seconds``."""
    amplitudes, kfs = np.asarray(amplitudes, float), np.asarray(kfs, float)
    if not 0 <= skip_seconds < seconds:
        raise ValueError(f"need 0 <= skip_seconds < seconds, got {skip_seconds}, {seconds}.")
    dt = config.control_timestep
    sim = SnakeSim(config, batch_size=amplitudes.size * kfs.size)
    tonic = np.repeat(amplitudes, kfs.size)[:, None] * np.ones(2 * config.n_links)
    out = rollout_tonic(sim, tonic, np.tile(kfs, amplitudes.size), round(seconds / dt))
    forward, _ = forward_and_sideways(
        out["head_position"], out["heading"], dt, skip=round(skip_seconds / dt)
    )
    return forward.reshape(amplitudes.size, kfs.size)


def main(argv: list[str] | None = None) -> np.ndarray:
    """Print the table with each row's Spearman correlation with K_f (needs scipy: the dev
    extra; the importable ``speed_table`` does not)."""
    from scipy.stats import spearmanr

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--amplitudes", default="0.4,0.5,0.6,0.8,1.0")
    parser.add_argument("--kfs", default="0.45,0.6,0.75,0.9,1.0,1.05")
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--preset", default="paper_kf", choices=sorted(PRESETS))
    args = parser.parse_args(argv)
    amplitudes = np.array([float(a) for a in args.amplitudes.split(",")])
    kfs = np.array([float(k) for k in args.kfs.split(",")])
    table = speed_table(SnakeConfig.preset(args.preset), amplitudes, kfs, args.seconds)
    print("amp \\ K_f " + " ".join(f"{k:6.2f}" for k in kfs) + "  spearman")
    for amplitude, row in zip(amplitudes, table, strict=True):
        rho = spearmanr(kfs, row).statistic if kfs.size > 1 else float("nan")
        print(f"{amplitude:9.2f} " + " ".join(f"{v:6.3f}" for v in row) + f"  {rho:8.2f}")
    return table


if __name__ == "__main__":
    main()
