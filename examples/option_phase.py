"""Do the options follow the gait? The option in force against the phase of the stride.

The MuJoCo benchmark's DAC runs keep both options in use but change option every few steps
(docs/benchmarks.md). A choice remade every 2-4 steps could still be structured: one option for
one part of every stride (stance, say), the other for the rest. This script measures it. Per
run directory (its ``checkpoints/last.pt``), it rolls the policy out as it acted in training
(every distribution sampled, ``ExplorationType.RANDOM``; the observation and reward statistics
frozen, so the rollout changes nothing) and asks how much of the option's uncertainty the phase
of the gait removes.

**Gait phase.** The observations the policy saw (kept steps only, see below) are standardised
per feature and projected on their first principal component x_t, the dominant shared
oscillation of the body (joint angles and velocities move together in a stride). Per episode,
the phase is phi_t = arg(x_t + i H[x_t]), H the Hilbert transform (``scipy.signal.hilbert``) of
the episode's mean-removed x. The first ``--burn-in`` steps of an episode (the start-up, before a
gait settles) and the last ``EDGE`` (the transform's end effect) are dropped. The gait is
periodic enough to have a phase when ``band_power``, the share of x's power (mean removed,
per episode) within +-25% of its peak frequency, is at least ``PERIODIC_BAND_POWER``.

**Statistic.** With the phase cut into ``--bins`` equal bins b_t and the option w_t, the
phase-explained share of the option's entropy (plug-in estimates over the kept steps, nats)

    U = I(W; B) / H(W),   I(W; B) = sum_{w,b} p(w,b) log[p(w,b) / (p(w) p(b))],

0 when the option is independent of the phase, 1 when the phase determines it.

**Null.** U again, ``--nulls`` times (RNG seed 0), with the phase of every stride rotated by its
own random angle: stride c of an episode holds the steps with floor((theta_t - theta_first) /
2 pi) = c, theta the unwrapped phase, and its phases become phi_t + delta_c mod 2 pi with
delta_c uniform on [0, 2 pi). The options, their usage and run lengths stay exactly as rolled
out, and within a stride the phase still advances as it did; only a preference for the same
part of *every* stride is broken. (A circular shift of the option sequence against the phase,
the usual surrogate, realigns them at every lag near a multiple of the stride, so on a regular
gait it hides a real locking.) p = (1 + #{U_null >= U}) / (1 + nulls).

**Decision** (fixed before the benchmark's runs were analysed). A run is judged when both
options are in use (the top option's share of the kept steps at most ``MAX_TOP_SHARE``, as the
trainer's degeneracy rule) and its gait has a phase (``band_power`` >= ``PERIODIC_BAND_POWER``); its
options *follow the gait phase* when p < ``ALPHA`` and U >= ``MIN_SHARE``. Runs that are not
judged are reported all the same.

Writes ``option_phase.png`` (per run: the option's probability over the phase with the null's
95% band; a stretch of x_t with the option in force) and ``metrics.json`` into ``--out``::

    python examples/option_phase.py --runs outputs/benchmarks/mujoco/Walker2d-v5/dac/seed=0 \
        outputs/benchmarks/mujoco/Walker2d-v5/ppoc/seed=0 --labels "Walker2d DAC" "Walker2d PPOC"
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from _common import make_parser, save_figure, source_revision, write_metrics
from scipy.signal import hilbert  # scipy comes with dm-control
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl import keys
from optionrl.apps.algorithms import OPTION_ALGORITHMS
from optionrl.apps.experiment import load_policy
from optionrl.apps.train import seed_everything
from optionrl.normalization import freeze_normalization
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.diagnostics import option_stats

ALPHA = 0.01
MIN_SHARE = 0.10
MAX_TOP_SHARE = 0.95
PERIODIC_BAND_POWER = 0.5
BAND = 0.25  # band_power: within +-25% of the peak frequency
EDGE = 20  # steps dropped at an episode's end (the Hilbert transform's end effect)
TRACE_STRIDES = 6  # strides of x_t drawn per run (20 to 400 steps) ...
TRACE_START = 200  # ... from this kept step on (if there are enough)
BAND_NULLS = 200  # rotations behind the figure's null band
COLUMNS = 4  # runs per row of the figure


@dataclass
class Rollout:
    """The steps of one policy rollout: observations ``(T, D)``, options ``(T,)`` and the
    episode each step belongs to ``(T,)``."""

    observation: np.ndarray
    option: np.ndarray
    episode: np.ndarray


@dataclass
class GaitPhase:
    """Kept steps (indices into the rollout), their first principal component ``x``, phase
    ``phase`` in [0, 2 pi) and stride (a number unique over the episodes), the mean steps per
    stride and ``band_power``."""

    kept: np.ndarray
    x: np.ndarray
    phase: np.ndarray
    stride: np.ndarray
    steps_per_cycle: float
    band_power: float


def gait_phase(observation: np.ndarray, episode: np.ndarray, burn_in: int) -> GaitPhase:
    """PC1 of the standardised kept observations and its per-episode Hilbert phase."""
    keep = np.zeros(len(episode), dtype=bool)
    for e in np.unique(episode):
        steps = np.flatnonzero(episode == e)
        keep[steps[burn_in : len(steps) - EDGE]] = True
    kept = np.flatnonzero(keep)
    if len(kept) < 4 * (EDGE + 1):
        raise ValueError(
            f"only {len(kept)} steps left after dropping {burn_in} + {EDGE} steps per episode: "
            "roll out more steps (--steps) or lower --burn-in"
        )
    obs = observation[kept].astype(np.float64)
    std = obs.std(0)
    varying = std > 1e-8 * max(float(std.max()), 1e-300)
    z = (obs[:, varying] - obs[:, varying].mean(0)) / std[varying]
    _, _, vt = np.linalg.svd(z, full_matrices=False)
    x = z @ vt[0]
    phase = np.empty_like(x)
    stride = np.empty(len(x), dtype=np.int64)
    cycles, band, total, strides = [], 0.0, 0.0, 0
    for e in np.unique(episode[kept]):
        rows = episode[kept] == e
        signal = x[rows] - x[rows].mean()
        angle = np.unwrap(np.angle(hilbert(signal)))
        phase[rows] = np.mod(angle, 2 * np.pi)
        number = np.floor((angle - angle[0]) / (2 * np.pi)).astype(np.int64)
        number -= number.min()  # (the phase may step back below its start)
        stride[rows] = strides + number
        strides += int(number.max()) + 1
        cycles.append((abs(angle[-1] - angle[0]) / (2 * np.pi), len(signal)))
        power = np.abs(np.fft.rfft(signal)) ** 2
        freq = np.fft.rfftfreq(len(signal))
        peak = freq[1:][np.argmax(power[1:])]
        band += power[(freq >= (1 - BAND) * peak) & (freq <= (1 + BAND) * peak)].sum()
        total += power[1:].sum()
    turns = sum(c for c, _ in cycles)
    steps = sum(n for _, n in cycles)
    return GaitPhase(
        kept=kept,
        x=x,
        phase=phase,
        stride=stride,
        steps_per_cycle=steps / turns if turns > 0 else float("inf"),
        band_power=band / total if total > 0 else 0.0,
    )


def phase_bin(phase: np.ndarray, bins: int) -> np.ndarray:
    """Index of the equal bin of [0, 2 pi) each phase falls in."""
    return np.minimum((phase / (2 * np.pi) * bins).astype(np.int64), bins - 1)


def option_phase_counts(
    option: np.ndarray, bin_index: np.ndarray, n_options: int, bins: int
) -> np.ndarray:
    """Steps per (option, phase bin), shape ``(n_options, bins)``."""
    return np.bincount(option * bins + bin_index, minlength=n_options * bins).reshape(
        n_options, bins
    )


def explained_share(option: np.ndarray, bin_index: np.ndarray, n_options: int, bins: int) -> float:
    """``U = I(W; B) / H(W)`` of the module docstring (0 when one option takes every step)."""
    counts = option_phase_counts(option, bin_index, n_options, bins)
    per_option = counts.sum(1)
    if np.count_nonzero(per_option) < 2:  # H(W) = 0 exactly (not a rounding residue of it)
        return 0.0
    joint = counts / len(option)
    p_w, p_b = per_option / len(option), counts.sum(0) / len(option)
    used = p_w > 0
    entropy = -(p_w[used] * np.log(p_w[used])).sum()
    nz = joint > 0
    information = (joint[nz] * np.log(joint[nz] / np.outer(p_w, p_b)[nz])).sum()
    return float(information / entropy)


def rotated_phases(gait: GaitPhase, rng: np.random.Generator) -> np.ndarray:
    """The null's phases: every stride's rotated by its own uniform random angle."""
    delta = rng.uniform(0.0, 2 * np.pi, size=int(gait.stride.max()) + 1)
    return np.mod(gait.phase + delta[gait.stride], 2 * np.pi)


def rotation_null(
    option: np.ndarray, gait: GaitPhase, n_options: int, bins: int, nulls: int
) -> np.ndarray:
    """U of ``option`` against ``nulls`` stride-wise rotations of the phase (RNG seed 0)."""
    rng = np.random.default_rng(0)
    return np.array(
        [
            explained_share(option, phase_bin(rotated_phases(gait, rng), bins), n_options, bins)
            for _ in range(nulls)
        ]
    )


def usage_by_phase(
    option: np.ndarray, bin_index: np.ndarray, n_options: int, bins: int
) -> np.ndarray:
    """``P(w | b)``, shape ``(n_options, bins)`` (NaN for an empty bin)."""
    joint = option_phase_counts(option, bin_index, n_options, bins)
    with np.errstate(invalid="ignore"):
        return joint / joint.sum(0, keepdims=True)


def roll_out(run_dir: Path, steps: int, seed: int) -> tuple[Rollout, int, dict[str, float]]:
    """``(rollout, n_options, summary)`` of ``run_dir``'s last checkpoint, rolled out in rounds
    of at most 1000 steps (each starting with a reset) until ``steps`` are collected; ``summary``
    holds the frames trained and the rollout's mean option run length (``option_run_length`` of
    :func:`~optionrl.train.diagnostics.option_stats`: a run ends at a switch or an episode
    start)."""
    seed_everything(seed)  # the policy's samples (the env is seeded by load_policy)
    experiment, state = load_policy(run_dir / "checkpoints" / "last.pt", seed=seed)
    try:
        n_options = experiment.algorithm.n_options
        freeze_normalization(experiment.env)
        rounds = []
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            while sum(td.numel() for td in rounds) < steps:
                rounds.append(
                    experiment.env.rollout(
                        min(1000, steps), experiment.algorithm.policy, break_when_any_done=False
                    )
                )
    finally:
        experiment.close()
    td = torch.cat(rounds, dim=0)  # (every round's first step is an episode start: is_init)
    rollout = Rollout(
        observation=td.get("observation").reshape(td.shape[0], -1).numpy(),
        option=td.get(keys.OPTION).reshape(-1).numpy(),
        episode=np.cumsum(td.get(keys.IS_INIT).reshape(-1).numpy()) - 1,
    )
    summary = {
        "frames": float(state["counters"]["frames"]),
        "run_length": option_stats(td, n_options)["option_run_length"],
    }
    return rollout, n_options, summary


def analyse(rollout: Rollout, n_options: int, args: argparse.Namespace) -> dict[str, Any]:
    """The module docstring's numbers for one rollout."""
    gait = gait_phase(rollout.observation, rollout.episode, args.burn_in)
    option = rollout.option[gait.kept].astype(np.int64)
    bin_index = phase_bin(gait.phase, args.bins)
    share = explained_share(option, bin_index, n_options, args.bins)
    null = rotation_null(option, gait, n_options, args.bins, args.nulls)
    p_value = (1 + int((null >= share).sum())) / (1 + args.nulls)
    usage = np.bincount(option, minlength=n_options) / len(option)
    judged = bool(usage.max() <= MAX_TOP_SHARE and gait.band_power >= PERIODIC_BAND_POWER)
    return {
        "steps": len(rollout.option),
        "kept_steps": len(option),
        "usage": usage.tolist(),
        "top_share": float(usage.max()),
        "steps_per_cycle": gait.steps_per_cycle,
        "band_power": gait.band_power,
        "explained_share": share,
        "null_quantiles": {q: float(np.quantile(null, q / 100)) for q in (50, 95, 99)},
        "p_value": p_value,
        "judged": judged,
        "follows_phase": bool(judged and p_value < ALPHA and share >= MIN_SHARE),
        "usage_by_phase": usage_by_phase(option, bin_index, n_options, args.bins).tolist(),
        "_plot": {"gait": gait, "option": option, "bin": bin_index},
    }


def null_band(option: np.ndarray, gait: GaitPhase, n_options: int, bins: int) -> np.ndarray:
    """2.5% and 97.5% quantiles of ``P(w = 0 | b)`` over ``BAND_NULLS`` stride-wise rotations
    (RNG seed 1), shape ``(2, bins)``."""
    rng = np.random.default_rng(1)
    curves = [
        usage_by_phase(option, phase_bin(rotated_phases(gait, rng), bins), n_options, bins)[0]
        for _ in range(BAND_NULLS)
    ]
    return np.nanquantile(np.array(curves), [0.025, 0.975], axis=0)


def _verdict(result: dict[str, Any]) -> str:
    if not result["judged"]:
        return "not judged"
    return "follows the phase" if result["follows_phase"] else "does not follow the phase"


def plot(results: dict[str, dict[str, Any]], bins: int, path: Path) -> None:
    """Per run, two panels one above the other (``COLUMNS`` runs a row): P(option 0 | phase)
    with the null's 95% band, and ``TRACE_STRIDES`` strides of x_t under the options."""
    columns = min(COLUMNS, len(results))
    rows = -(-len(results) // columns)
    fig, axes = plt.subplots(2 * rows, columns, figsize=(4.0 * columns, 5.6 * rows), squeeze=False)
    for empty in range(len(results), rows * columns):
        row, column = divmod(empty, columns)
        axes[2 * row, column].set_visible(False)
        axes[2 * row + 1, column].set_visible(False)
    centres = (np.arange(bins) + 0.5) / bins * 360
    for index, (label, result) in enumerate(results.items()):
        row, column = divmod(index, columns)
        top, trace = axes[2 * row, column], axes[2 * row + 1, column]
        data, n_options = result["_plot"], len(result["usage"])
        low, high = null_band(data["option"], data["gait"], n_options, bins)
        top.fill_between(centres, low, high, color="0.85", label="null (strides rotated), 95%")
        top.plot(centres, result["usage_by_phase"][0], "o-", ms=4, label="P(option 0 | phase)")
        top.axhline(result["usage"][0], color="C0", ls=":", lw=1, label="P(option 0)")
        top.set(xlim=(0, 360), ylim=(-0.02, 1.02), xticks=range(0, 361, 90))
        top.set_xlabel("gait phase (deg)", fontsize=8)
        top.set_title(
            f"{label}\nU = {result['explained_share']:.3f}, p = {result['p_value']:.3g}: "
            f"{_verdict(result)}",
            fontsize=9,
        )
        shown = int(np.clip(TRACE_STRIDES * result["steps_per_cycle"], 20, 400))
        first = max(0, min(TRACE_START, len(data["gait"].x) - shown))
        x = data["gait"].x[first : first + shown]
        t = first + np.arange(len(x))
        trace.plot(t, x, ".-", color="k", lw=1, ms=3)
        option = data["option"][first : first + shown]
        starts = np.flatnonzero(np.diff(option, prepend=-1))  # each stretch of one option
        for start, end in zip(starts, [*starts[1:], len(option)], strict=True):
            k = int(option[start])
            trace.axvspan(first + start - 0.5, first + end - 0.5, color=f"C{k}", alpha=0.3, lw=0)
        for k in range(n_options):  # (legend entries)
            trace.axvspan(first, first, color=f"C{k}", alpha=0.3, lw=0, label=f"option {k}")
        trace.set_xlabel("kept step", fontsize=8)
        trace.set_title(
            f"{result['steps_per_cycle']:.1f} steps per stride, option runs of "
            f"{result['run_length']:.1f}",
            fontsize=9,
        )
        if column == 0:
            top.set_ylabel("probability")
            trace.set_ylabel("gait PC1 x_t")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[1, 0].legend(fontsize=7, loc="upper right", ncol=2)
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = make_parser("option_phase", __doc__.splitlines()[0], quick=False)
    parser.add_argument("--runs", type=Path, nargs="+", required=True, help="option run dirs")
    parser.add_argument("--labels", nargs="+", help="one per run (default: the run dirs)")
    parser.add_argument("--steps", type=int, default=4000, help="rollout steps per run")
    parser.add_argument("--burn-in", type=int, default=50, help="steps dropped per episode start")
    parser.add_argument("--bins", type=int, default=12, help="phase bins")
    parser.add_argument("--nulls", type=int, default=1000, help="rotations of the null")
    parser.add_argument("--seed", type=int, default=0, help="the rollouts' seed")
    args = parser.parse_args(argv)
    labels = args.labels or [str(run) for run in args.runs]
    if len(labels) != len(args.runs):
        parser.error(f"{len(labels)} --labels for {len(args.runs)} --runs: give one per run")
    for run in args.runs:  # before any rollout: every run is there and is an option run
        checkpoint = run / "checkpoints" / "last.pt"
        if not checkpoint.is_file():
            parser.error(f"--runs {run}: no checkpoints/last.pt there")
        try:
            algo = load_checkpoint(checkpoint, ("config",))["config"]["algo"]["name"]
        except CheckpointError as err:
            parser.error(f"--runs {run}: {err}")
        if algo not in OPTION_ALGORITHMS:
            parser.error(f"--runs {run}: a run of algo={algo}, which has no options to analyse")
    torch.set_num_threads(1)
    results = {}
    for label, run in zip(labels, args.runs, strict=True):
        rollout, n_options, summary = roll_out(run, args.steps, args.seed)
        results[label] = {"run_dir": str(run), **summary} | analyse(rollout, n_options, args)
        r = results[label]
        print(
            f"{label}: top share {r['top_share']:.2f}, runs of {r['run_length']:.1f} steps, "
            f"{r['steps_per_cycle']:.1f} steps per stride (band power {r['band_power']:.2f}), "
            f"U = {r['explained_share']:.3f} (null 95%: {r['null_quantiles'][95]:.3f}), "
            f"p = {r['p_value']:.3g}, follows phase: {r['follows_phase']}"
            + ("" if r["judged"] else " (not judged)")
        )
    plot(results, args.bins, args.out / "option_phase.png")
    protocol = {
        "alpha": ALPHA,
        "min_share": MIN_SHARE,
        "max_top_share": MAX_TOP_SHARE,
        "periodic_band_power": PERIODIC_BAND_POWER,
        "band": BAND,
        "edge": EDGE,
        **{k: getattr(args, k) for k in ("steps", "burn_in", "bins", "nulls", "seed")},
    }
    metrics = {
        "protocol": protocol,
        "runs": {k: {f: v for f, v in r.items() if f != "_plot"} for k, r in results.items()},
        "source": source_revision(("optionrl", "examples/option_phase.py")),
    }
    write_metrics(args.out / "metrics.json", metrics)
    return metrics


if __name__ == "__main__":
    main()
