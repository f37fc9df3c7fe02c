"""Wall clock to the curriculum's top level, one core against both cores.

Run: ``python -m benchmarks.time_to_top [--experiment snake_ppoc] [--seeds 0 1 2] [--setups
one_core both_cores both_cores_overlap] [--json]``.

For every seed, each setup of :data:`SETUPS` named by ``--setups`` (default: all) trains
``--experiment`` in a fresh ``optionrl-train`` process (the setups' order reversed from seed to
seed, so that load from other jobs hits all alike) until the logged ``--stop-when`` metric
reaches 1 (default ``task_passed_final``: the top level passed) or ``--total-frames``, and the
run's own records are read back: the trainer's wall clock (``wall_time_min``: collection,
learning and periodic evaluation, not the start-up), the frames it took, and the process's wall
clock from start to exit. It prints one line per run, then per seed and setup the ratio setup /
``one_core`` of the trainer's wall clock (the scale issue's target for both cores: at most 0.65;
none for a seed where a run ran out of budget first), and with ``--json`` one JSON object as the
last line.

The setups do not collect the same batches: with ``collector.backend=multi`` the workers' seeds
derive from the run seed (``optionrl.train.collector_workers.worker_seeds``), and with
``collector.overlap`` every batch is collected one update behind, so a seed's runs are draws of
the same experiment and may need different numbers of frames. The frames and frames/s are
printed beside the wall clock for that reason.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from optionrl.train.loggers import read_csv_scalar

MULTI = ["collector.backend=multi", "collector.workers=2"]
#: name -> overrides of ``optionrl-train`` (the learner on one torch thread in both).
SETUPS: dict[str, list[str]] = {
    "one_core": [],
    "both_cores": MULTI,
    "both_cores_overlap": [*MULTI, "collector.overlap=true"],
}
BASELINE = "one_core"


def time_run(
    experiment: str,
    seed: int,
    overrides: list[str],
    stop_when: str,
    total_frames: int,
    max_minutes: float,
) -> dict[str, float]:
    """Train once in a subprocess; the trainer's minutes, the frames, whether ``stop_when``
    reached 1, and the process's own wall clock (minutes)."""
    with tempfile.TemporaryDirectory() as run_dir:
        command = [
            sys.executable,
            "-m",
            "optionrl.apps.train",
            f"experiment={experiment}",
            f"seed={seed}",
            f"run_dir={run_dir}",
            f"stop_when={stop_when}",
            f"total_frames={total_frames}",
            f"max_minutes={max_minutes}",
            "torch_threads=1",
            "progress_bar=false",
            *overrides,
        ]
        start = time.monotonic()
        done = subprocess.run(command, capture_output=True, text=True)
        process_minutes = (time.monotonic() - start) / 60
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
        wall = read_csv_scalar(run_dir, "wall_time_min").reshape(-1, 2)
        reached = read_csv_scalar(run_dir, stop_when).reshape(-1, 2)
    return {
        "trainer_minutes": float(wall[-1, 1]),
        "frames": int(wall[-1, 0]),
        "reached": bool(reached[-1, 1] >= 1.0),
        "process_minutes": process_minutes,
    }


def measure(
    experiment: str,
    seeds: list[int],
    stop_when: str,
    total_frames: int,
    max_minutes: float,
    names: list[str] | None = None,
) -> dict:
    """Every setup of ``names`` (default all; :data:`BASELINE` always) for every seed (order
    reversed every other seed); per seed and setup the ratio ``setup / one_core`` of the
    trainer's minutes (``<setup>_over_one_core``) and its median over the seeds."""
    runs: dict[str, dict[str, dict[str, float]]] = {}
    names = [BASELINE, *(n for n in names or SETUPS if n != BASELINE)]
    for i, seed in enumerate(seeds):
        for name in names if i % 2 == 0 else names[::-1]:
            run = time_run(experiment, seed, SETUPS[name], stop_when, total_frames, max_minutes)
            run["frames_per_s"] = run["frames"] / (60 * run["trainer_minutes"])
            runs.setdefault(str(seed), {})[name] = run
            print(
                f"  seed {seed} {name:10s}: {run['trainer_minutes']:6.1f} min to "
                f"{'the top' if run['reached'] else 'the budget'} ({run['frames']} frames, "
                f"{run['frames_per_s']:.0f} frames/s; process {run['process_minutes']:.1f} min)",
                flush=True,
            )
    result = {
        "experiment": experiment,
        "stop_when": stop_when,
        "total_frames": total_frames,
        "cpu_count": os.cpu_count(),
        "runs": runs,
    }
    for name in names[1:]:
        ratios: dict[str, float | None] = {}
        for seed, by_setup in runs.items():
            one, other = by_setup[BASELINE], by_setup[name]
            # a run that ran out of budget has no time to the top
            reached = one["reached"] and other["reached"]
            ratios[seed] = (
                round(other["trainer_minutes"] / one["trainer_minutes"], 3) if reached else None
            )
        reached = [r for r in ratios.values() if r is not None]
        result[f"{name}_over_one_core"] = ratios
        result[f"{name}_over_one_core_median"] = (
            round(statistics.median(reached), 3) if reached else None
        )
    return result


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", default="snake_ppoc")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--stop-when", default="task_passed_final", help="logged metric -> 1")
    parser.add_argument("--total-frames", type=int, default=614_400, help="budget per run")
    parser.add_argument("--max-minutes", type=float, default=60.0, help="bound per run")
    parser.add_argument(
        "--setups", nargs="+", choices=sorted(SETUPS), help="setups to time (default: all)"
    )
    parser.add_argument("--json", action="store_true", help="end with one JSON object")
    args = parser.parse_args(argv)
    load = round(os.getloadavg()[0], 2)
    result = measure(
        args.experiment,
        args.seeds,
        args.stop_when,
        args.total_frames,
        args.max_minutes,
        args.setups,
    )
    result["load_average_1min_at_start"] = load  # (before the first run)
    for name in (n for n in SETUPS if f"{n}_over_one_core" in result):
        for seed, ratio in result[f"{name}_over_one_core"].items():
            told = "a run did not reach the top" if ratio is None else f"{ratio:.2f}"
            print(f"seed {seed}: {name} / one core = {told} (the trainer's wall clock)")
        median = result[f"{name}_over_one_core_median"]
        print(f"{name}: median {'-' if median is None else f'{median:.2f}'} (target <= 0.65)")
    if args.json:
        print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
