"""End-to-end training speed: the option algorithms against flat PPO and a plain-torch floor.

Run: ``python -m benchmarks.end_to_end --json [--task halfcheetah|snake|all] [--rounds 3]
[--frames N] [--compile] [--quick]``.

Each measurement is one training run in a fresh subprocess (so peak RSS is its own), through
the CLI's own path (``compose_config`` + ``run``, the settings of the experiment presets, no
evaluation, csv logger, one torch thread):

- ``halfcheetah``: ``experiment=mujoco_<algo> env.factory.env_name=HalfCheetah-v5`` for
  ``ppo``, ``ppoc``, ``dac`` and ``moc`` (one env, 2048 frames per batch, 10 epochs, minibatch
  64: the MuJoCo benchmark's settings), and ``plain_torch``: :mod:`benchmarks.plain_ppo`, the
  same networks and update schedule in plain torch and Gymnasium, the floor of the Python/torch
  stack;
- ``snake``: ``experiment=snake_ppo`` and ``experiment=snake_ppoc`` with 8 snakes.

With ``--compile`` the flat PPO and PPOC runs are also measured with ``compile=true``
(``ppo_compiled``, ``ppoc_compiled``). The runs of a round go in a rotated order, round after
round (interleaved, so a slow minute of the machine hits every algorithm alike); each number is
the median over the rounds. Per run, frames/s is measured over the batches after the first (the
first carries warm-up and, with compile, compilation): their frames over their
``time/collect_s + time/learn_s``; the same batches give the split of that clock into
collection, value estimation (the advantages) and learning (the epochs of updates).

One JSON object is printed per task (with ``--json``, one line each; HalfCheetah-v5's first,
the snake's last): ``task``, ``frames``, ``rounds``, ``<algo>_fps``
for every algorithm, ``ratios`` (each option algorithm over flat PPO, flat PPO and PPOC over the
plain-torch floor), ``split`` (per algorithm the fractions ``collect``, ``advantage``,
``learn``), ``peak_rss_mb`` per algorithm, and ``load_average_1min_at_start``.
``--quick`` (a smoke run: one round, two batches, two algorithms) gives no meaningful numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from typing import Any

import torch

TASK_ALGORITHMS = {
    "halfcheetah": ("plain_torch", "ppo", "ppoc", "dac", "moc"),
    "snake": ("ppo", "ppoc"),
}
COMPILED = ("ppo", "ppoc")
DEFAULT_FRAMES = {"halfcheetah": 6 * 2048, "snake": 6 * 4096}
OPTION_ALGORITHMS = ("ppoc", "dac", "moc")


def experiment_overrides(task: str, algorithm: str) -> list[str]:
    """The CLI overrides of one measured run (no evaluation, one torch thread, csv logger)."""
    name, _, compiled = algorithm.partition("_")
    common = ["eval.every=0", "logger=csv", "progress_bar=false", "torch_threads=1"]
    common += ["compile=true"] if compiled else []
    if task == "halfcheetah":
        return [f"experiment=mujoco_{name}", "env.factory.env_name=HalfCheetah-v5", *common]
    return [f"experiment=snake_{name}", "env.num_envs=8", *common]


def peak_rss_mb() -> float:
    """This process's peak resident set size in MiB (Linux reports ``ru_maxrss`` in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def steady_clocks(batches: Sequence[dict[str, float]], frames_per_batch: int) -> dict[str, Any]:
    """Frames/s and the clock's split over every batch after the first."""
    steady = batches[1:] or batches
    collect = sum(b["collect_s"] for b in steady)
    advantage = sum(b["advantage_s"] for b in steady)
    learn = sum(b["learn_s"] for b in steady) - advantage
    total = collect + advantage + learn
    return {
        "fps": frames_per_batch * len(steady) / total,
        "split": {
            "collect": collect / total,
            "advantage": advantage / total,
            "learn": learn / total,
        },
    }


def measure_plain(frames: int) -> dict[str, Any]:
    from benchmarks.plain_ppo import FRAMES_PER_BATCH as plain_batch
    from benchmarks.plain_ppo import train

    torch.set_num_threads(1)
    result = train("HalfCheetah-v5", frames)
    batches = [
        {
            "collect_s": b["collect_s"],
            "advantage_s": b["advantage_s"],
            "learn_s": b["advantage_s"] + b["update_s"],
        }
        for b in result["batches"]
    ]
    return steady_clocks(batches, plain_batch)


def measure_library(task: str, algorithm: str, frames: int) -> dict[str, Any]:
    from optionrl.apps.train import compose_config, run
    from optionrl.train.loggers import read_csv_scalar

    with tempfile.TemporaryDirectory() as run_dir:
        overrides = [*experiment_overrides(task, algorithm), f"run_dir={run_dir}"]
        cfg = compose_config([*overrides, f"total_frames={frames}"])
        run(cfg)
        columns = {
            "collect_s": "time/collect_s",
            "advantage_s": "time/advantage_s",
            "learn_s": "time/learn_s",
        }
        series = {k: read_csv_scalar(run_dir, v)[:, 1].tolist() for k, v in columns.items()}
        batch_frames = int(cfg.collector.frames_per_batch)
    batches = [
        dict(zip(series, values, strict=True)) for values in zip(*series.values(), strict=True)
    ]
    return steady_clocks(batches, batch_frames)


def measure_one(task: str, algorithm: str, frames: int) -> dict[str, Any]:
    """One measured run in this process: frames/s, the split, peak RSS."""
    if algorithm == "plain_torch":
        result = measure_plain(frames)
    else:
        result = measure_library(task, algorithm, frames)
    return result | {"peak_rss_mb": peak_rss_mb()}


def measure_in_subprocess(task: str, algorithm: str, frames: int) -> dict[str, Any]:
    command = [sys.executable, "-m", "benchmarks.end_to_end", "--one", algorithm]
    command += ["--task", task, "--frames", str(frames)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{task}/{algorithm} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def ratio(numerator: float, denominator: float) -> float:
    return round(numerator / denominator, 3)


def benchmark_task(
    task: str, algorithms: Sequence[str], frames: int, rounds: int
) -> dict[str, Any]:
    """Interleaved rounds of every algorithm on one task; medians over the rounds."""
    runs: dict[str, list[dict[str, Any]]] = {a: [] for a in algorithms}
    for r in range(rounds):
        order = list(algorithms[r % len(algorithms) :]) + list(algorithms[: r % len(algorithms)])
        for algorithm in order:
            runs[algorithm].append(measure_in_subprocess(task, algorithm, frames))
            print(
                f"{task} round {r} {algorithm}: {runs[algorithm][-1]['fps']:.1f} frames/s",
                file=sys.stderr,
            )
    fps = {a: statistics.median(x["fps"] for x in runs[a]) for a in algorithms}
    result: dict[str, Any] = {"task": task, "frames": frames, "rounds": rounds}
    result |= {f"{a}_fps": round(v, 1) for a, v in fps.items()}
    ratios = {f"{a}_vs_ppo": ratio(fps[a], fps["ppo"]) for a in OPTION_ALGORITHMS if a in fps}
    if "plain_torch" in fps:
        ratios |= {f"{a}_vs_plain_torch": ratio(fps[a], fps["plain_torch"]) for a in fps}
        del ratios["plain_torch_vs_plain_torch"]
    for a in COMPILED:
        if f"{a}_compiled" in fps:
            ratios[f"{a}_compiled_vs_{a}"] = ratio(fps[f"{a}_compiled"], fps[a])
    result["ratios"] = ratios
    result["split"] = {
        a: {
            k: round(statistics.median(x["split"][k] for x in runs[a]), 3)
            for k in ("collect", "advantage", "learn")
        }
        for a in algorithms
    }
    result["peak_rss_mb"] = {
        a: round(max(x["peak_rss_mb"] for x in runs[a]), 1) for a in algorithms
    }
    result["fps_per_round"] = {a: [round(x["fps"], 1) for x in runs[a]] for a in algorithms}
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=[*TASK_ALGORITHMS, "all"], default="all")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--frames", type=int, help="frames per run (default: six batches)")
    parser.add_argument("--compile", action="store_true", help="also ppo/ppoc with compile=true")
    parser.add_argument("--quick", action="store_true", help="smoke run: no meaningful numbers")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        task = "halfcheetah" if args.task == "all" else args.task
        print(json.dumps(measure_one(task, args.one, args.frames)))
        return {}
    tasks = list(TASK_ALGORITHMS) if args.task == "all" else [args.task]
    load = os.getloadavg()[0]
    results = []
    for task in tasks:
        algorithms = list(TASK_ALGORITHMS[task])
        if args.compile:
            algorithms += [f"{a}_compiled" for a in COMPILED]
        frames = args.frames or DEFAULT_FRAMES[task]
        rounds = args.rounds
        if args.quick:
            algorithms, rounds = algorithms[:2], 1
            frames = args.frames or 2 * DEFAULT_FRAMES[task] // 6
        results.append(benchmark_task(task, algorithms, frames, rounds))
    context = {"load_average_1min_at_start": load, "torch": torch.__version__}
    for result in results:
        result |= context
        print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return {"results": results}


if __name__ == "__main__":
    main()
