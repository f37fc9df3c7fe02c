"""examples/benchmark_mujoco.py: the bootstrap interval, the report on synthetic csv logs (hand-
computed final returns, complete and incomplete runs kept apart) and the --quick end-to-end run."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from example_loader import load_example
from fake_runs import write_checkpoint, write_scalar

from optionrl.apps.train import compose_config
from optionrl.train.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[1]
ALGOS = ("ppo", "ppoc", "dac")


def _write_run(run: Path, wall: list[tuple[int, float]], returns: list[tuple[int, float]]) -> None:
    """Logs and the checkpoint of the last logged batch."""
    write_scalar(run, "wall_time_min", wall)
    write_scalar(run, "episode_return", returns)
    write_checkpoint(run, wall[-1][0])


def test_bootstrap_interval_hand_checkable_cases():
    bootstrap_ci = load_example("benchmark_mujoco.py").bootstrap_ci
    # all seeds equal: every resample mean is that value
    assert bootstrap_ci([3.5, 3.5, 3.5]) == (3.5, 3.5)
    assert bootstrap_ci([7.0]) == (7.0, 7.0)
    # two values: the resample means are 0, 0.5, 1 with probability 1/4, 1/2, 1/4, so the 2.5%
    # and 97.5% quantiles are the two values themselves
    assert bootstrap_ci([0.0, 1.0]) == (0.0, 1.0)
    low, high = bootstrap_ci([2.0, 10.0, 4.0])
    assert 2.0 <= low < np.mean([2.0, 10.0, 4.0]) < high <= 10.0
    # fixed RNG seed: reproducible; another seed draws other resamples
    values = np.arange(10.0) ** 2
    assert bootstrap_ci(values) == bootstrap_ci(values)
    assert bootstrap_ci(values) != bootstrap_ci(values, seed=1)
    with pytest.raises(ValueError, match="non-empty"):
        bootstrap_ci([])


def test_report_on_synthetic_logs(tmp_path):
    root = tmp_path / "runs"
    ppo = root / "Hopper-v5" / "ppo"
    # final return = mean of the episode_return rows after 90% of the seed's frames
    _write_run(ppo / "seed=0", [(500, 1.0), (1000, 2.0)], [(500, 10.0), (950, 20.0), (1000, 40.0)])
    _write_run(ppo / "seed=1", [(500, 0.5), (1000, 1.0)], [(800, 0.0), (1000, 50.0)])
    # short of the 1000-frame budget: its last 10% are frames > 450
    _write_run(ppo / "seed=2", [(500, 1.0)], [(400, 3.0), (450, 5.0), (500, 7.0)])
    ppoc = root / "Hopper-v5" / "ppoc" / "seed=0"
    _write_run(ppoc, [(1000, 4.0)], [(1000, 12.0)])
    # option health: the last 10% are the batches logged at 950 and 1000 frames; the largest
    # share is option 1's there (0.9, 0.98)
    for name, values in {
        "option_usage/0": (0.5, 0.1, 0.02),
        "option_usage/1": (0.5, 0.9, 0.98),
        "option_duration": (1.5, 3.0, 6.0),
        "option_run_length": (2.0, 6.0, 12.0),
        "option_usage_entropy": (0.69, 0.33, 0.1),
    }.items():
        write_scalar(ppoc, name, list(zip((500, 950, 1000), values, strict=True)))
    _write_run(root / "Walker2d-v5" / "ppo" / "seed=0", [(600, 1.0)], [(600, 1.0)])
    # a transfer run is judged by --transfer-frames after the change: 300 of 300 is complete
    transfer = root / "HalfCheetahBackward-v5" / "ppo" / "seed=0"
    _write_run(transfer, [(150, 1.0), (300, 2.0)], [(150, -5.0), (300, 9.0)])
    out = tmp_path / "report"
    subprocess.run(
        [
            sys.executable,
            "examples/benchmark_mujoco.py",
            "report",
            "--root",
            str(root),
            "--out",
            str(out),
            "--frames",
            "1000",
            "--transfer-frames",
            "300",
        ],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics) == ["Hopper-v5", "Walker2d-v5", "HalfCheetahBackward-v5"]
    back = metrics["HalfCheetahBackward-v5"]["ppo"]
    assert back["frames"] == 300 and back["complete"] is True and back["per_seed"] == [9.0]
    assert list(metrics["Hopper-v5"]) == ["ppo", "ppoc"]
    m = metrics["Hopper-v5"]["ppo"]
    assert m["seeds"] == 2 and m["frames"] == 1000 and m["complete"] is False
    assert m["seed_ids"] == [0, 1] and m["per_seed"] == [30.0, 50.0]
    assert m["final_return_mean"] == 40.0
    assert (m["ci_low"], m["ci_high"]) == (30.0, 50.0)  # two seeds: the interval is [min, max]
    assert m["wall_minutes"] == [2.0, 1.0]
    assert m["frames_per_s"] == pytest.approx([1000 / 120, 1000 / 60])
    assert m["options"] is None  # a flat algorithm
    # the short run is listed apart with its own frames, not averaged in
    assert m["incomplete"] == [
        {
            "seed": 2,
            "frames": 500,
            "complete": False,
            "final_return": 7.0,
            "wall_minutes": 1.0,
            "frames_per_s": pytest.approx(500 / 60),
            "options": None,
        }
    ]
    one = metrics["Hopper-v5"]["ppoc"]
    assert one["complete"] is True and one["seeds"] == 1 and one["incomplete"] == []
    assert one["final_return_mean"] == one["ci_low"] == one["ci_high"] == 12.0
    assert one["options"] == {
        "top_share": [pytest.approx(0.94)],
        # steps per option execution, pooled over the two batches: 2 / (1/3 + 1/6) = 4 (the
        # mean of the batches' values would be 4.5)
        "duration": [4.0],
        "run_length": [8.0],
        "usage_entropy": [pytest.approx(0.215)],
        # read off the rows: exp(entropy) averaged; top share 0.9, 0.98 against 0.95; duration
        # 3.0, 6.0 against 3
        "effective_options": [pytest.approx((math.exp(0.33) + math.exp(0.1)) / 2)],
        "collapsed": [0.5],
        "dithering": [0.0],
    }
    none = metrics["Walker2d-v5"]["ppo"]
    assert none["seeds"] == 0 and none["complete"] is False and none["per_seed"] == []
    assert none["final_return_mean"] is None and none["ci_low"] is None  # NaN -> null
    assert none["incomplete"][0]["frames"] == 600
    table = (out / "table.md").read_text()
    assert "| Hopper-v5 | PPO | 2 | 40.0 [30.0, 50.0] | 1.5 | 12 | - | 2: 500 |" in table
    assert (
        "| Hopper-v5 | PPOC | 1 | 12.0 [12.0, 12.0] | 4.0 | 4 | 0.94 / 1.25 / 4.0 / 8.0 / 50% / 0% "
        "| - |" in table
    )
    assert "| Walker2d-v5 | PPO | 0 | - | - | - | - | 0: 600 |" in table
    assert (out / "learning_curves.png").stat().st_size > 10_000
    # every finished run is recorded beside the report; the unfinished ones are not
    kept = sorted(p.relative_to(out / "runs").as_posix() for p in out.glob("runs/**/*.json"))
    assert kept == [
        "HalfCheetahBackward-v5/ppo/seed=0.json",
        "Hopper-v5/ppo/seed=0.json",
        "Hopper-v5/ppo/seed=1.json",
        "Hopper-v5/ppoc/seed=0.json",
    ]
    # the run directories gone (a fresh machine), the records alone give the same results
    example = load_example("benchmark_mujoco.py")
    again = example.report(tmp_path / "gone", out, 1000, {"HalfCheetahBackward-v5": 300})
    assert list(again) == ["Hopper-v5", "HalfCheetahBackward-v5"]  # Walker2d never finished
    kept_ppo = again["Hopper-v5"]["ppo"]
    for key in ("seed_ids", "per_seed", "final_return_mean", "ci_low", "wall_minutes"):
        assert kept_ppo[key] == m[key]
    assert kept_ppo["complete"] and kept_ppo["incomplete"] == []  # seed 2 left with its dir
    assert again["Hopper-v5"]["ppoc"] == one
    # a directory behind its record (a re-run started over) does not replace it
    _write_run(ppo / "seed=0", [(500, 1.0)], [(500, -100.0)])
    behind = example.report(root, out, 1000, {"HalfCheetahBackward-v5": 300})["Hopper-v5"]["ppo"]
    assert behind["per_seed"] == [30.0, 50.0] and behind["incomplete"][0]["seed"] == 2


def test_options_cell_shows_a_statistic_no_seed_logged_as_a_dash():
    # (records written before the run length was logged: null in metrics.json)
    cell = load_example("benchmark_mujoco.py").options_cell
    options = {
        "top_share": [1.0, 0.9],
        "effective_options": [1.0, 1.5],
        "duration": [2.0, 4.0],
        "collapsed": [1.0, 0.5],
        "dithering": [1.0, 0.0],
    }
    assert cell(options | {"run_length": [None, None]}) == "0.95 / 1.25 / 3.0 / - / 75% / 50%"
    assert cell(options | {"run_length": [None, 7.0]}) == "0.95 / 1.25 / 3.0 / 7.0 / 75% / 50%"
    assert cell(None) == "-"


def test_report_refuses_logs_of_two_attempts(tmp_path):
    run = tmp_path / "Hopper-v5" / "ppo" / "seed=0"
    _write_run(run, [(500, 1.0), (1000, 2.0), (500, 0.9)], [(500, 1.0)])
    with pytest.raises(SystemExit, match="do not increase"):
        load_example("benchmark_mujoco.py").main(
            ["report", "--root", str(tmp_path), "--frames", "1000"]
        )


def test_each_transfer_run_continues_its_source_after_it(tmp_path):
    """Seed-major jobs; the backward run of (algo, seed) waits for that forward run and starts
    from its last checkpoint on the same env with the reward reversed."""
    bench = load_example("benchmark_mujoco.py")
    (transfer,) = bench.TRANSFERS
    queue = bench.benchmark_jobs(
        tmp_path,
        ("HalfCheetah-v5", "Hopper-v5"),
        ("ppo", "ppoc", "moc"),
        (0, 1),
        1000,
        bench.TRANSFERS,
        500,
    )
    names = [(j.run_dir.parent.parent.name, j.run_dir.parent.name, j.run_dir.name) for j in queue]
    forward = [(t, a) for t in ("HalfCheetah-v5", "Hopper-v5") for a in ("ppo", "ppoc", "moc")]
    backward = [(transfer.name, a) for a in ("ppo", "ppoc")]  # (MOC has no transfer run)
    assert names == [(*n, f"seed={s}") for s in (0, 1) for n in [*forward, *backward]]
    job = queue[6]  # HalfCheetahBackward-v5, ppo, seed 0
    (source,) = job.after
    assert source is queue[0] and job.frames == 500 and source.frames == 1000
    cfg = compose_config([o for o in job.overrides if not o.startswith("resume")])
    assert cfg.env.factory.env_name == "HalfCheetah-v5"
    assert cfg.env.factory.forward_reward_weight == -1.0
    assert cfg.init.checkpoint == str(source.run_dir / "checkpoints" / "last.pt")
    assert cfg.total_frames == 500 and cfg.seed == 0


def test_the_queue_starts_a_job_once_the_runs_it_waits_for_are_complete(
    tmp_path, monkeypatch, runs_module
):
    """Two slots, a source and its dependent: the dependent starts only after the source
    finished (never beside it); a dependent of a failed source is not started, and named."""
    runs = runs_module
    events = []

    def fake_launch(job, overrides, log_name):
        events.append(("start", job.run_dir.name))
        time.sleep(0.2)
        if job.run_dir.name != "broken":
            write_scalar(job.run_dir, "wall_time_min", [(job.frames, 1.0)])
            write_checkpoint(job.run_dir, job.frames)
        events.append(("end", job.run_dir.name))
        return 0 if job.run_dir.name != "broken" else 1

    monkeypatch.setattr(runs, "launch", fake_launch)
    source = runs.TrainJob(tmp_path / "source", ("a",), 100)
    broken = runs.TrainJob(tmp_path / "broken", ("b",), 100)
    jobs = [
        runs.TrainJob(tmp_path / "after_source", ("c",), 50, (source,)),
        runs.TrainJob(tmp_path / "after_broken", ("d",), 50, (broken,)),
        source,
        broken,
    ]
    failed = runs.run_queue(jobs, workers=2)
    assert failed == [broken]
    assert events.index(("start", "after_source")) > events.index(("end", "source"))
    assert ("start", "after_broken") not in events
    # re-issued: the finished runs are skipped, the waiting one is still not startable
    events.clear()
    assert runs.run_queue(jobs, workers=2) == [broken]
    assert ("start", "source") not in events and ("start", "after_source") not in events


@pytest.mark.slow
def test_no_job_starts_after_a_stop_signal(tmp_path, monkeypatch):
    """A Ctrl-C while the first job runs: that job is waited for, the queued ones never start."""
    bench = load_example("benchmark_mujoco.py")
    started = []

    def fake_launch(job, overrides, log_name):
        started.append(job)
        os.kill(os.getpid(), signal.SIGINT)  # as the terminal's Ctrl-C during the job
        time.sleep(0.2)
        return 130  # the job's own graceful stop

    runs = sys.modules["_runs"]
    monkeypatch.setattr(runs, "launch", fake_launch)
    jobs = [bench.Job("Hopper-v5", algo, 0, 100).train_job(tmp_path, ()) for algo in ALGOS]
    before = signal.getsignal(signal.SIGINT)  # (SIG_IGN when pytest runs in a background job)
    with pytest.raises(SystemExit, match="re-issue the same command"):
        runs.run_queue(jobs, workers=1)
    assert started == jobs[:1]
    assert signal.getsignal(signal.SIGINT) is before  # the caller's handler is restored


@pytest.mark.slow
def test_quick_run_end_to_end(tmp_path):
    """Two real 4096-frame Hopper-v5 jobs (PPO, PPOC) side by side, each then continued for
    2048 frames rewarded backward, then the report; re-issuing the command skips every run."""
    command = [sys.executable, "examples/benchmark_mujoco.py", "run", "--quick"]
    start = time.perf_counter()
    subprocess.run([*command, "--root", str(tmp_path)], cwd=REPO, check=True, capture_output=True)
    print(f"quick run: {time.perf_counter() - start:.0f} s")
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert "not a measurement" in metrics.pop("quick_run")  # (examples/_common.py)
    assert list(metrics) == ["Hopper-v5", "HopperBackward-v5"]
    for task, frames in (("Hopper-v5", 4096), ("HopperBackward-v5", 2048)):
        assert list(metrics[task]) == ["ppo", "ppoc"]
        for algo, m in metrics[task].items():
            assert m["complete"] is True and m["seeds"] == 1 and m["frames"] == frames, algo
            assert np.isfinite(m["final_return_mean"]) and m["frames_per_s"][0] > 0
            assert (tmp_path / task / algo / "seed=0" / "checkpoints" / "last.pt").is_file()
    backward = load_checkpoint(
        tmp_path / "HopperBackward-v5" / "ppo" / "seed=0" / "checkpoints" / "last.pt"
    )
    source = tmp_path / "Hopper-v5" / "ppo" / "seed=0" / "checkpoints" / "last.pt"
    assert backward["config"]["init"]["checkpoint"] == str(source)
    assert backward["config"]["env"]["factory"]["forward_reward_weight"] == -1.0
    assert backward["counters"]["frames"] == 2048
    assert (tmp_path / "learning_curves.png").stat().st_size > 10_000
    again = subprocess.run(
        [*command, "--root", str(tmp_path)], cwd=REPO, check=True, capture_output=True, text=True
    )
    assert again.stdout.count("skip ") == 4


def test_a_finished_source_stays_parked_until_its_transfer_run_finishes(runs_module, tmp_path):
    runs, root = runs_module, tmp_path / "root"
    source = runs.TrainJob(root / "Hopper-v5" / "ppo" / "seed=0", (), 1000)
    transfer = runs.TrainJob(root / "HopperBackward-v5" / "ppo" / "seed=0", (), 500, (source,))
    _write_run(source.run_dir, [(1000, 1.0)], [(1000, 1.0)])
    parked, records = runs.ParkedRuns(tmp_path / "parked", root), runs.RunRecords(tmp_path / "r")
    records.save("Hopper-v5/ppo", 0, {"frames": 1000})  # recorded, but the transfer needs it
    assert parked.park([source, transfer], records) == [parked.copy_of(source)]
    _write_run(transfer.run_dir, [(500, 1.0)], [(500, 1.0)])  # the transfer finished
    # the source is no longer needed; the transfer is kept until a report records it
    assert parked.park([source, transfer], records) == [parked.copy_of(transfer)]
    assert not parked.copy_of(source).exists()
    records.save("HopperBackward-v5/ppo", 0, {"frames": 500})
    assert parked.park([source, transfer], records) == []
    assert not parked.copy_of(transfer).exists()
