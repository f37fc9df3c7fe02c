"""examples/training_curves.py on a synthetic csv log: level firsts, stage switch, figure."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _write_scalar(run: Path, name: str, rows: list[tuple[int, float]]) -> None:
    path = run / "logs" / "optionrl" / "scalars" / f"{name}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{step},{value}\n" for step, value in rows))


def test_training_curves_from_logs(tmp_path):
    run = tmp_path / "run"
    frames = [1000, 2000, 3000, 4000]
    _write_scalar(run, "task_count", list(zip(frames, [10, 25, 40, 60], strict=True)))
    _write_scalar(run, "task_level", list(zip(frames, [0, 1, 1, 3], strict=True)))
    _write_scalar(run, "stage", list(zip(frames, [0, 0, 1, 1], strict=True)))
    # episodes finish only in some batches: reward per step is NaN where none ended
    _write_scalar(run, "episode_return", [(2000, 50.0), (4000, 90.0)])
    _write_scalar(run, "episode_length", [(2000, 100.0), (4000, 100.0)])
    out = tmp_path / "fig"
    subprocess.run(
        [
            sys.executable,
            "examples/training_curves.py",
            "--runs",
            str(run),
            "--labels",
            "PPOC",
            "--out",
            str(out),
        ],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    metrics = json.loads((out / "metrics.json").read_text())["PPOC"]
    assert metrics["first_episode_at_level"] == {"0": 10.0, "1": 25.0, "3": 60.0}
    assert metrics["stage_switches"] == [{"stage": 1.0, "episode": 40.0}]
    assert metrics["final_level"] == 3.0 and metrics["tasks"] == 60.0
    assert metrics["final_reward_per_step"] == 0.9
    assert (out / "training_curves.png").stat().st_size > 10_000
