"""Is a training run reproducible, and what breaks it? The same short run under several settings.

Runs one short ``optionrl-train`` (``--experiment``, ``--frames``, seed 0) in a fresh process per
setting of :data:`SETTINGS`: twice as is (the same machine, the same process setup), then with
the CPU kernels that torch and MKL pick on another CPU forced here (``ATEN_CPU_CAPABILITY=avx2``:
torch's own vectorised kernels as on a CPU without AVX-512; ``MKL_ENABLE_INSTRUCTIONS=AVX2``:
MKL's BLAS likewise), with 2 torch threads (a reduction split differently), and with MKL's
conditional numerical reproducibility pinned to its AVX2 path (``MKL_CBWR=AVX2``) on both kinds
of kernels. For each it prints the first logged frame at which the run's per-batch losses or
returns differ from the run it is compared with (``identical`` if none) and the last logged
return, then one JSON line.

    python -m benchmarks.reproducibility                     # experiment=snake_quick, 20,480 frames
    python -m benchmarks.reproducibility --frames 8192 --experiment pendulum_ppoc
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from optionrl.train.loggers import read_csv_scalar

#: name -> (extra environment variables, extra overrides, the run it is compared with)
SETTINGS: dict[str, tuple[dict[str, str], tuple[str, ...], str]] = {
    "reference": ({}, (), "reference"),
    "again": ({}, (), "reference"),
    "torch_avx2": ({"ATEN_CPU_CAPABILITY": "avx2"}, (), "reference"),
    "mkl_avx2": ({"MKL_ENABLE_INSTRUCTIONS": "AVX2"}, (), "reference"),
    "torch_threads_2": ({}, ("torch_threads=2",), "reference"),
    # MKL's conditional numerical reproducibility pinned to its AVX2 code path, on this CPU's
    # kernels and on AVX2-only kernels: equal if pinning makes AVX2 and AVX-512 machines agree
    "mkl_cbwr_avx2": ({"MKL_CBWR": "AVX2"}, (), "reference"),
    "mkl_cbwr_avx2_on_avx2": (
        {"MKL_CBWR": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"},
        (),
        "mkl_cbwr_avx2",
    ),
}
COMPARED = ("train/loss_objective", "train/loss_critic", "episode_return")


def train(run_dir: Path, experiment: str, frames: int, env: dict[str, str], extra: tuple) -> None:
    """One ``optionrl-train`` run in a fresh process."""
    command = [
        sys.executable,
        "-m",
        "optionrl.apps.train",
        f"experiment={experiment}",
        "seed=0",
        f"total_frames={frames}",
        "eval.every=0",
        "progress_bar=false",
        f"run_dir={run_dir}",
        *extra,
    ]
    subprocess.run(command, env=os.environ | env, check=True, capture_output=True)


def first_difference(run: Path, reference: Path) -> int | None:
    """The first logged frame at which any :data:`COMPARED` scalar of ``run`` differs from
    ``reference``'s (None if none does)."""
    first = None
    for name in COMPARED:
        a = read_csv_scalar(reference, name).reshape(-1, 2)
        b = read_csv_scalar(run, name).reshape(-1, 2)
        n = min(len(a), len(b))
        differs = np.flatnonzero(np.any(a[:n] != b[:n], axis=1))
        if differs.size:
            frame = int(a[differs[0], 0])
            first = frame if first is None else min(first, frame)
    return first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", default="snake_quick")
    parser.add_argument("--frames", type=int, default=20_480)
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="reproducibility_"))
    results = {}
    for name, (env, extra, reference) in SETTINGS.items():
        train(root / name, args.experiment, args.frames, env, extra)
        differs = first_difference(root / name, root / reference)
        last = float(read_csv_scalar(root / name, "episode_return")[-1, 1])
        results[name] = {
            "compared_with": reference,
            "first_different_frame": differs,
            "last_episode_return": last,
        }
        verdict = "identical" if differs is None else f"differs from frame {differs}"
        print(f"{name:22s} vs {reference:14s} {verdict:26s} last return {last:.4f}", flush=True)
    print(json.dumps({"experiment": args.experiment, "frames": args.frames, **results}))


if __name__ == "__main__":
    main()
