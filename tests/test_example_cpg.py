"""Smoke-and-sanity test of examples/cpg_analysis.py --quick."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "cpg_analysis.py"


def test_cpg_analysis_quick(tmp_path: Path) -> None:
    subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path)],
        check=True,
        capture_output=True,
        text=True,
    )
    for name in ("fig_bias.png", "fig_frequency_kf.png", "fig_waveforms.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    m = json.loads((tmp_path / "metrics.json").read_text())
    freq = m["frequency_hz"]
    assert set(freq) == {"0.45", "0.6", "0.75", "0.9", "1", "1.05"}
    # Reference 0.978 Hz from an independent DOP853 solve (tests/test_cpg_network.py).
    assert freq["1"] == pytest.approx(0.978, rel=0.05)
    for kf, hz in freq.items():  # period proportional to K_f
        assert hz * float(kf) == pytest.approx(freq["1"], rel=0.01)
    assert m["period_kf_exponent"] == pytest.approx(1.0, abs=0.01)
    assert m["bias_slope"] > 0.5 and m["bias_r2"] > 0.99
    lags = m["phase_lag_deg"]
    assert lags[0] == 0.0 and 0.0 < lags[1] < lags[2] < lags[3] < 180.0


def test_tune_cpg_quick(tmp_path: Path) -> None:
    script = SCRIPT.parent / "tune_cpg.py"
    subprocess.run(
        [sys.executable, str(script), "--quick", "--out", str(tmp_path)],
        check=True,
        capture_output=True,
        text=True,
    )
    assert (tmp_path / "fig_fitness.png").stat().st_size > 10_000
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["best_params"]) == set(m["table_i_params"]) and len(m["best_params"]) == 7
    assert len(m["history"]) == 2 and m["settings"]["popsize"] == 4
    assert np.isfinite(m["best_fitness"]) and np.isfinite(m["table_i_fitness"])
    assert m["best_fitness"] == pytest.approx(m["history"][-1]["best_so_far"])
    v, theta, s = (m["best_measured"][k] for k in ("v_d", "theta_d", "s_d"))
    assert m["best_fitness"] == pytest.approx(40 * abs(v) - 100 * abs(theta) + 50 * abs(s))
