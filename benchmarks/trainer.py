"""Trainer throughput: ``python -m benchmarks.trainer [--quick]`` prints one JSON object.

Trains ``experiment=four_rooms_oc`` and ``experiment=pendulum_ppoc`` for a fixed frame budget
with ``torch_threads`` = 1 and 2 and reports training frames per second (collection + updates,
no evaluation) of each. Needs the ``envs`` package (Four Rooms) next to optionrl.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Sequence
from typing import Any

import torch

from optionrl.apps.train import compose_config, run
from optionrl.train.loggers import read_csv_scalar


def frames_per_second(
    experiment: str, frames: int, threads: int, overrides: Sequence[str] = ()
) -> float:
    """Training frames per second of ``experiment`` over ``frames`` frames (collection and
    updates, no evaluation; the trainer's own loop clock, so building the env is not counted)."""
    return frames / (60 * train_briefly(experiment, frames, threads, overrides)["wall_time_min"])


def train_briefly(
    experiment: str, frames: int, threads: int, overrides: Sequence[str] = ()
) -> dict[str, Any]:
    """The last metrics of ``experiment`` trained for ``frames`` frames in a temporary run
    directory (no evaluation): ``wall_time_min`` and the last batch's ``time/collect_s`` /
    ``time/learn_s`` among them, and ``batch_frames_per_s``, every batch's logged
    ``frames_per_s`` (its frames over the time from the end of the previous batch's update to
    the end of its own), in order."""
    with tempfile.TemporaryDirectory() as run_dir:
        cfg = compose_config(
            [
                f"experiment={experiment}",
                f"run_dir={run_dir}",
                f"total_frames={frames}",
                f"torch_threads={threads}",
                "eval.every=0",
                "logger=csv",
                "progress_bar=false",
                *overrides,
            ]
        )
        metrics = run(cfg)
        per_batch = read_csv_scalar(run_dir, "frames_per_s")[:, 1].tolist()
    return metrics | {"batch_frames_per_s": per_batch}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    budgets = {"four_rooms_oc": 2048, "pendulum_ppoc": 4096}
    if args.quick:
        budgets = {"four_rooms_oc": 512, "pendulum_ppoc": 2048}
    default_threads = torch.get_num_threads()
    result = {
        f"{exp}/threads={t}": round(frames_per_second(exp, frames, t), 1)
        for exp, frames in budgets.items()
        for t in (1, 2)
    }
    torch.set_num_threads(default_threads)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
