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
    assert "Could not override 'algo.lrr'" in err and "Key 'lrr' not in 'OptionAlgoConfig'" in err


def test_flat_ppo_refuses_option_keys(monkeypatch, capsys, tmp_path):
    """algo=ppo's schema has no option keys: setting one is an error, not silently ignored."""
    monkeypatch.chdir(tmp_path)
    assert run_main(monkeypatch, "algo=ppo", "algo.n_options=2") == 1
    assert "Key 'n_options' not in 'AlgoConfig'" in capsys.readouterr().err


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
        f"run_dir={tmp_path / 'sweep'}",
    ]
    result = subprocess.run(
        [*cmd, *args], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert len(list((tmp_path / "sweep").glob("*/checkpoints/last.pt"))) == 4
    assert (tmp_path / "sweep" / "multirun.yaml").is_file()


def train_command():
    script = shutil.which("optionrl-train")
    return [script] if script else [sys.executable, "-m", "optionrl.apps.train"]


def test_everything_the_run_writes_goes_under_run_dir(tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    args = ["experiment=tiny", "eval.every=0", f"run_dir={tmp_path / 'run'}"]
    result = subprocess.run(
        [*train_command(), *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert list(cwd.iterdir()) == []  # no ./outputs/<date>/<time>/.hydra, no train.log
    for name in (".hydra/config.yaml", "train.log", "checkpoints/last.pt", "last_metrics.json"):
        assert (tmp_path / "run" / name).is_file(), name


def test_reissued_sweep_with_resume_auto_continues_every_job(tmp_path):
    """A 2-job sweep, issued twice: each job's folder names what the sweep varies, key shortened
    (``lr=0.001``, not ``algo.lr=0.001`` nor ``experiment=tiny,algo.lr=0.001``), and the second
    issue finds each job's checkpoint there."""
    sweep = tmp_path / "study"
    args = ["-m", "experiment=tiny", "eval.every=0", "algo.lr=1e-3,3e-4", f"run_dir={sweep}"]
    for total_frames in (64, 128):  # a later session re-issues the command with a larger budget
        result = subprocess.run(
            [*train_command(), *args, "resume=auto", f"total_frames={total_frames}"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert result.returncode == 0, result.stderr[-2000:]
    from optionrl.train.checkpoint import load_checkpoint

    assert sorted(p.name for p in sweep.iterdir()) == ["lr=0.0003", "lr=0.001", "multirun.yaml"]
    for lr in (0.001, 0.0003):
        state = load_checkpoint(sweep / f"lr={lr}" / "checkpoints" / "last.pt")
        assert state["counters"]["frames"] == 128 and state["config"]["algo"]["lr"] == lr
    assert "resumed" in (sweep / "lr=0.001" / "train.log").read_text()


def test_a_quiet_run_ends_with_where_it_went_and_how_to_go_on(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "optionrl.apps.train",
            "experiment=tiny",
            "eval.every=0",
            "run_dir='job,seed=1'",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    last = result.stdout.strip().splitlines()[-1]
    checkpoint = tmp_path / "job,seed=1" / "checkpoints" / "last.pt"
    assert last.startswith(f"optionrl-train: the run is in {tmp_path / 'job,seed=1'};")
    assert "resume=auto" in last and f"optionrl-eval \"checkpoint='{checkpoint}'\"" in last
