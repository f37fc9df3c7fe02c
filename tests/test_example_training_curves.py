"""examples/training_curves.py on a synthetic csv log: level firsts, stage switch, figure."""

import json
import subprocess
import sys
from pathlib import Path

from fake_runs import write_scalar

REPO = Path(__file__).resolve().parents[1]


def test_training_curves_from_logs(tmp_path):
    run = tmp_path / "run"
    frames = [1000, 2000, 3000, 4000]
    write_scalar(run, "task_count", list(zip(frames, [10, 25, 40, 60], strict=True)))
    write_scalar(run, "task_level", list(zip(frames, [0, 1, 1, 3], strict=True)))
    write_scalar(run, "stage", list(zip(frames, [0, 0, 1, 1], strict=True)))
    # episodes finish only in some batches: reward per step is NaN where none ended
    write_scalar(run, "episode_return", [(2000, 50.0), (4000, 90.0)])
    write_scalar(run, "episode_length", [(2000, 100.0), (4000, 100.0)])
    write_scalar(run, "effective_options", list(zip(frames, [3.0, 2.7, 1.1, 1.05], strict=True)))
    write_scalar(run, "option_duration", list(zip(frames, [2.0, 2.5, 80.0, 90.0], strict=True)))
    write_scalar(run, "option_collapsed", list(zip(frames, [0, 0, 0, 1], strict=True)))
    write_scalar(run, "option_dithering", list(zip(frames, [1, 1, 0, 0], strict=True)))
    # the first batch's option was fixed by the stage: it is left out of the option health
    write_scalar(run, "option_forced", list(zip(frames, [1, 0, 0, 0], strict=True)))
    flat = tmp_path / "flat"  # a flat PPO run: no option logs, no panel (c) entries
    for name in ("task_count", "task_level", "stage", "episode_return", "episode_length"):
        source = run / "logs" / "optionrl" / "scalars" / f"{name}.csv"
        (flat / "logs" / "optionrl" / "scalars").mkdir(parents=True, exist_ok=True)
        (flat / "logs" / "optionrl" / "scalars" / f"{name}.csv").write_text(source.read_text())
    out = tmp_path / "fig"
    subprocess.run(
        [
            sys.executable,
            "examples/training_curves.py",
            "--runs",
            str(run),
            str(flat),
            "--labels",
            "PPOC",
            "PPO",
            "--out",
            str(out),
        ],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    both = json.loads((out / "metrics.json").read_text())
    assert "final_effective_options" not in both["PPO"]
    metrics = both["PPOC"]
    assert metrics["first_episode_at_level"] == {"0": 10.0, "1": 25.0, "3": 60.0}
    assert metrics["stage_switches"] == [{"stage": 1.0, "episode": 40.0}]
    assert metrics["final_level"] == 3.0 and metrics["tasks"] == 60.0
    assert metrics["final_reward_per_step"] == 0.9
    assert metrics["final_effective_options"] == 1.05
    assert metrics["final_option_duration"] == 90.0
    # of the 3 batches not forced: 1 collapsed, 1 dithering
    assert metrics["collapsed_batch_fraction"] == metrics["dithering_batch_fraction"] == 1 / 3
    assert (out / "training_curves.png").stat().st_size > 10_000
