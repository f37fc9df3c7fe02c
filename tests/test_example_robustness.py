"""examples/robustness.py on synthetic heldout_physics metrics: shared variants, summary, errors."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _heldout(path: Path, rates: dict[str, float]) -> Path:
    metrics = {}
    for variant, rate in rates.items():
        metrics[f"{variant}/level6/success_rate"] = rate
        metrics[f"{variant}/all/success_rate"] = rate
        metrics[f"{variant}/all/speed_mps"] = rate / 10
    path.write_text(json.dumps(metrics | {"frames": 100.0}))
    return path


def _run(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "examples/robustness.py", *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)


def test_robustness_compares_policies_on_shared_variants(tmp_path):
    dr = _heldout(tmp_path / "dr.json", {"nominal": 1.0, "slippery": 0.8, "weak": 0.6})
    nodr = _heldout(tmp_path / "nodr.json", {"nominal": 1.0, "slippery": 0.2})  # no "weak"
    out = tmp_path / "fig"
    done = _run("--metrics", str(dr), str(nodr), "--labels", "DR", "no DR", "--out", str(out))
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "metrics.json").read_text())
    assert list(summary["DR"]["per_variant"]) == ["nominal", "slippery"]
    assert summary["DR"]["mean_success_off_nominal"] == 0.8
    assert summary["no DR"]["per_variant"]["slippery"] == {"success_rate": 0.2, "speed_mps": 0.02}
    assert (out / "robustness.png").stat().st_size > 10_000


def test_robustness_refuses_mismatched_labels_and_other_metrics(tmp_path):
    dr = _heldout(tmp_path / "dr.json", {"nominal": 1.0})
    done = _run("--metrics", str(dr), "--labels", "a", "b", "--out", str(tmp_path))
    assert done.returncode != 0 and "1 metrics files but 2 labels" in done.stderr
    other = tmp_path / "fixed.json"
    other.write_text(json.dumps({"level0/success_rate": 1.0}))
    done = _run("--metrics", str(other), "--labels", "a", "--out", str(tmp_path))
    assert done.returncode != 0 and "not a heldout_physics run" in done.stderr
