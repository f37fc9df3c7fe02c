"""Sweeps through Hydra's cluster launchers (docs/scaling.md): a 2-job ``-m`` sweep of
``experiment=tiny`` with ``hydra/launcher=submitit_local`` and with ``hydra/launcher=ray``, each
job writing its own run directory. Skipped where the launcher plugin is not installed
(``submitit``: the ``distributed`` extra; the Ray launcher: installed apart, without its
dependencies, by ``scripts/setup.sh``; docs/scaling.md).
"""

import os
import subprocess
import sys

import pytest

from optionrl.train.checkpoint import load_checkpoint

SWEEP = ["experiment=tiny", "eval.every=0", "seed=0,1"]
#: Ray on the loopback interface only (no address of this machine's network).
LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
TIMEOUT_S = 300


def sweep(run_dir, *launcher, env=None):
    """Run the 2-job sweep; return each job's last checkpoint, by seed."""
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "optionrl.apps.train",
            "-m",
            *launcher,
            *SWEEP,
            f"run_dir={run_dir}",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return {
        seed: load_checkpoint(run_dir / f"seed={seed}" / "checkpoints" / "last.pt")
        for seed in (0, 1)
    }


def check_jobs(states):
    for seed, state in states.items():
        assert state["config"]["seed"] == seed
        assert state["counters"]["frames"] == 128  # experiment=tiny's total_frames
    assert states[0]["model"].keys() == states[1]["model"].keys()


def test_submitit_local_sweep(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    launcher = [
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=5",
        "hydra.launcher.cpus_per_task=1",
    ]
    check_jobs(sweep(tmp_path, *launcher))
    assert (tmp_path / ".submitit").is_dir()  # the jobs ran as submitit jobs


@pytest.mark.slow  # (a local Ray instance: about a minute on a quiet 2-core machine)
def test_ray_launcher_sweep(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    launcher = [
        "hydra/launcher=ray",
        "+hydra.launcher.ray.init.num_cpus=2",
        "+hydra.launcher.ray.init.include_dashboard=false",
    ]
    check_jobs(sweep(tmp_path, *launcher, env=LOOPBACK_ENV))
