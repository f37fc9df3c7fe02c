"""Learning proofs on Pendulum-v1 (slow): PPOC reaches the stated return within the budget.

Measured with ``python examples/pendulum.py --frames 100000`` (seed 0): see docs/training.md and
the report; the quick test only checks that the example runs end to end.
"""

import json

import pytest
from example_loader import load_example

from optionrl.apps.train import compose_config, run
from optionrl.train.loggers import read_csv_scalar


def test_pendulum_example_quick(tmp_path):
    module = load_example("pendulum.py")
    metrics = module.main(["--quick", "--out", str(tmp_path)])
    written = json.loads((tmp_path / "metrics.json").read_text())
    assert "not a measurement" in written.pop("quick_run")  # (examples/_common.py)
    assert written == metrics
    assert (tmp_path / "pendulum.png").is_file()
    for agent in ("PPOC", "flat PPO"):
        assert -2000 < metrics[agent]["eval_return_final"] <= 0  # Pendulum rewards are <= 0


@pytest.mark.slow
def test_ppoc_reaches_minus_400_within_100k_frames(tmp_path):
    cfg = compose_config(
        [
            "experiment=pendulum_ppoc",
            f"run_dir={tmp_path}",
            "total_frames=100000",
            "progress_bar=false",
        ]
    )
    run(cfg)
    curve = read_csv_scalar(tmp_path, "eval/episode_return")
    assert curve[:, 1].max() >= -400.0, curve
