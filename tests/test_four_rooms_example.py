"""examples/four_rooms.py: the quick run writes its figure and metrics; option-critic learns."""

import json

import pytest
from example_loader import load_example

from optionrl.apps.train import compose_config, run
from optionrl.train.loggers import read_csv_scalar


def test_quick_run_writes_png_and_metrics(tmp_path):
    metrics = load_example("four_rooms.py").main(
        ["--quick", "--out", str(tmp_path), "--seeds", "0", "1"]
    )
    assert (tmp_path / "four_rooms.png").stat().st_size > 10_000
    written = json.loads((tmp_path / "metrics.json").read_text())
    assert written == metrics and written["seeds"] == [0, 1]
    windows = (
        "steps_to_goal_first_goal_start",
        "steps_to_goal_first_goal_end",
        "steps_to_goal_after_move_start",
    )
    checked = 0
    for agent in ("option-critic", "interest option-critic", "flat PPO"):
        assert len(written[agent]["episodes"]) == 2 and min(written[agent]["episodes"]) >= 1
        for name in windows:
            window = written[agent][name]
            assert len(window["per_seed"]) == 2
            # a seed whose quick run ended no episode in the window has null there
            values = [v for v in window["per_seed"] if v is not None]
            assert all(1 <= v <= 100 for v in values)  # quick max_steps = 100
            if values:  # the mean and interval over the seeds that have a value
                assert window["mean"] == pytest.approx(sum(values) / len(values))
                assert (window["ci_low"], window["ci_high"]) == (min(values), max(values))
                checked += len(values) == 2
            else:
                assert window["mean"] is None
    assert checked  # some window has both seeds, so the two-seed aggregate was checked
    # one run directory per agent and seed
    assert (tmp_path / "four_rooms_ioc" / "seed=1" / "checkpoints" / "last.pt").is_file()


@pytest.mark.slow
def test_option_critic_learns_short_paths(tmp_path):
    """Uniformly random actions need 288 steps on average (measured: 64 walkers x 2000 steps,
    500-step cap); after 60k frames option-critic reaches the east doorway in under 60."""
    cfg = compose_config(
        [
            "experiment=four_rooms_oc",
            f"run_dir={tmp_path}",
            "total_frames=60000",
            "env.factory.goal_change_every=null",
            "progress_bar=false",
        ]
    )
    run(cfg)
    lengths = read_csv_scalar(tmp_path, "episode_length")[:, 1]
    assert lengths[-20:].mean() < 60
