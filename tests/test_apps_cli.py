"""The Hydra entry points end to end: config typos (in-process) and a multirun sweep (the real
console script in a subprocess)."""

import shutil
import subprocess
import sys

import pytest

from optionrl.apps import train


def run_main(monkeypatch, *args):
    monkeypatch.setattr(sys, "argv", ["optionrl-train", *args])
    with pytest.raises(SystemExit) as exit_info:
        train.main()
    return exit_info.value.code


def test_config_typo_shows_hydra_struct_message(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    assert run_main(monkeypatch, "algo.lrr=1e-4") == 1
    err = capsys.readouterr().err
    assert "Could not override 'algo.lrr'" in err and "Key 'lrr' is not in struct" in err


def test_unknown_config_group_option(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    assert run_main(monkeypatch, "algo=ppoo") == 1
    assert "Could not find 'algo/ppoo'" in capsys.readouterr().err


def test_multirun_sweep_runs_every_job(tmp_path):
    script = shutil.which("optionrl-train")
    cmd = [script] if script else [sys.executable, "-m", "optionrl.apps.train"]
    args = [
        "-m",
        "experiment=tiny",
        "algo.lr=1e-4,3e-4",
        "seed=0,1",
        "total_frames=64",
        "eval.every=0",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    result = subprocess.run(
        [*cmd, *args], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert len(list((tmp_path / "sweep").glob("*/checkpoints/last.pt"))) == 4
    assert (tmp_path / "sweep" / "multirun.yaml").is_file()
