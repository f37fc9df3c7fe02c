"""examples/options_study.py and its job queue (examples/_runs.py): what is read off the logs,
the statistics of the evaluation, the composed configs of every method, the queue's bounds."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fake_runs import write_checkpoint, write_scalar

from optionrl.apps.train import compose_config
from optionrl.train.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


@pytest.fixture(scope="module")
def study(options_study_script):
    return options_study_script


def _write_training(run: Path, passed_at: int | None, switch_at: int | None, frames=(1, 2, 3, 4)):
    """Logs of batches of 1000 frames ending at ``frames`` (thousands), and the checkpoint of
    the last batch (as the trainer's, whose ``checkpoint.every`` divides the budget)."""
    steps = [1000 * f for f in frames]
    write_checkpoint(run, steps[-1])
    write_scalar(run, "wall_time_min", [(s, s / 1000) for s in steps])
    write_scalar(
        run,
        "task_passed_final",
        [(s, float(passed_at is not None and s >= passed_at)) for s in steps],
    )
    write_scalar(run, "task_count", [(s, 10.0 * i) for i, s in enumerate(steps, start=1)])
    write_scalar(run, "task_level", [(s, float(i)) for i, s in enumerate(steps)])
    write_scalar(
        run, "stage", [(s, float(switch_at is not None and s >= switch_at)) for s in steps]
    )


def test_training_record_reads_the_passing_batch_and_the_stage_switch(study, tmp_path):
    _write_training(tmp_path / "a", passed_at=3000, switch_at=2000)
    record = study.training_record(tmp_path / "a", budget=4000)
    assert record["frames"] == 4000 and record["complete"] and not record["censored"]
    assert record["frames_to_top"] == 3000.0
    assert record["tasks_to_top"] == 30.0  # task_count logged with the passing batch
    assert record["stage_switch_frame"] == 2000
    assert record["wall_minutes"] == 4.0


def test_the_option_record_finds_when_the_freed_options_collapse_for_good(study, tmp_path):
    """10 batches of 1000 frames, switch logged with batch 2 (collected before it): spread in
    batches 3-4, one option above 95% in 5, spread again in 6, collapsed from 7 to the end."""
    run = tmp_path / "o"
    _write_training(run, passed_at=2000, switch_at=2000, frames=range(1, 11))
    top = [1.0, 1.0, 0.5, 0.6, 0.97, 0.9, 0.96, 0.99, 1.0, 1.0]
    steps = [1000 * i for i in range(1, 11)]
    write_scalar(run, "option_usage/0", list(zip(steps, top, strict=True)))
    write_scalar(run, "option_usage/1", [(s, 1 - t) for s, t in zip(steps, top, strict=True)])
    write_scalar(run, "option_duration", [(s, float(s // 100)) for s in steps])
    record = study.training_record(run, budget=10_000)
    assert record["collapse_after_switch"] == 7000 - 2000
    # the last 10% of 10,000 frames: the last batch only
    assert record["top_option_share_final"] == 1.0 and record["option_duration_final"] == 100.0
    # spread in the last batch: it never stayed collapsed
    write_scalar(run, "option_usage/0", [(s, 0.5) for s in steps])
    assert study.training_record(run, budget=10_000)["collapse_after_switch"] is None
    # above 95% in every batch from 7 on, but option 0 in 7-8 and option 1 in 9-10: collapsed
    # to one option only from 9
    top = [1.0, 1.0, 0.5, 0.6, 0.97, 0.9, 0.96, 0.99, 0.02, 0.0]
    write_scalar(run, "option_usage/0", list(zip(steps, top, strict=True)))
    write_scalar(run, "option_usage/1", [(s, 1 - t) for s, t in zip(steps, top, strict=True)])
    assert study.training_record(run, budget=10_000)["collapse_after_switch"] == 9000 - 2000
    # collapsed from the first free batch on (batch 3)
    write_scalar(run, "option_usage/0", [(s, 1.0) for s in steps])
    write_scalar(run, "option_usage/1", [(s, 0.0) for s in steps])
    assert study.training_record(run, budget=10_000)["collapse_after_switch"] == 3000 - 2000
    # a flat method has no option logs: nothing is added
    _write_training(tmp_path / "flat", passed_at=2000, switch_at=None)
    assert "collapse_after_switch" not in study.training_record(tmp_path / "flat", budget=4000)


def test_the_final_option_statistics_count_free_batches_only(study, tmp_path):
    """20 batches of 1000 frames: the last 10% are batches 19-20; the switch is logged with
    batch 19 (collected with the option fixed), so only batch 20 has the options free."""
    run = tmp_path / "late"
    steps = [1000 * i for i in range(1, 21)]
    _write_training(run, passed_at=2000, switch_at=19_000, frames=range(1, 21))
    top = [1.0] * 18 + [0.5, 0.9]
    write_scalar(run, "option_usage/0", list(zip(steps, top, strict=True)))
    write_scalar(run, "option_usage/1", [(s, 1 - t) for s, t in zip(steps, top, strict=True)])
    write_scalar(run, "option_duration", [(s, float(s // 1000)) for s in steps])
    record = study.training_record(run, budget=20_000)
    assert record["top_option_share_final"] == 0.9 and record["option_duration_final"] == 20.0
    # the options never free: nothing to say about how they behaved once free
    _write_training(run, passed_at=2000, switch_at=None, frames=range(1, 21))
    record = study.training_record(run, budget=20_000)
    assert record["top_option_share_final"] is None and record["collapse_after_switch"] is None
    assert record["option_duration_final"] is None


def test_a_run_that_never_passes_is_censored_at_the_budget(study, tmp_path):
    _write_training(tmp_path / "b", passed_at=None, switch_at=None, frames=(1, 2))
    record = study.training_record(tmp_path / "b", budget=4000)
    assert record["censored"] and not record["complete"]
    assert record["frames_to_top"] == 4000.0  # the budget, not the frames it reached
    assert record["tasks_to_top"] == 20.0  # every task it had
    assert record["stage_switch_frame"] is None


def test_tight_level_is_the_last_level_with_the_tight_radius(study):
    levels = [
        {"goal_radius": 0.3, "fan_angle_deg": 90, "distance_low": 0.8, "distance_high": 1.0},
        {"goal_radius": 0.175, "fan_angle_deg": 180, "distance_low": 1.1, "distance_high": 1.26},
    ]
    out = study.with_tight_level(levels, 0.1)
    assert out[:2] == levels and len(out) == 3
    assert out[2] == {**levels[1], "goal_radius": 0.1}
    assert levels[1]["goal_radius"] == 0.175  # the input is not modified


def _trace(study, rho, kf):
    rho, kf = np.asarray(rho, float)[:, None], np.asarray(kf, float)[:, None]
    zeros = np.zeros_like(rho)
    return study.Trace(
        dt=0.05,
        head=np.zeros((len(rho), 1, 2)),
        goal=np.zeros((len(rho), 1, 2)),
        rho=rho,
        speed=zeros,
        reward=zeros,
        kf=kf,
        option=zeros,
        kf_applied=kf,
        psi1=zeros,
        events={},
        done=zeros > 0,
    )


def test_two_phase_spearman_hand_cases(study):
    # large K_f far away: perfectly rank-correlated
    assert study.two_phase_spearman(
        _trace(study, [0.1, 0.5, 1.0], [0.5, 0.75, 1.0])
    ) == pytest.approx(1.0)
    assert study.two_phase_spearman(
        _trace(study, [0.1, 0.5, 1.0], [1.0, 0.75, 0.5])
    ) == pytest.approx(-1.0)
    # ranks (1, 2, 3, 4) against (1, 3, 2, 4): rho = 1 - 6 * 2 / (4 * 15) = 0.8
    trace = _trace(study, [0.1, 0.2, 0.3, 0.4], [0.45, 0.9, 0.6, 1.05])
    assert study.two_phase_spearman(trace) == pytest.approx(0.8)
    # a K_f that never changes says nothing about the claim
    assert np.isnan(study.two_phase_spearman(_trace(study, [0.1, 0.5, 1.0], [1.0, 1.0, 1.0])))


def test_kf_profile_bins_by_distance(study):
    bins = study.DISTANCE_BINS  # 0.1 m wide from 0
    trace = _trace(study, [0.05, 0.06, 0.55, 1.35], [0.5, 1.0, 0.75, 1.05])
    profile = study.kf_profile(trace)
    assert len(profile) == len(bins) - 1
    assert profile[0] == pytest.approx(0.75) and profile[5] == pytest.approx(0.75)
    assert profile[13] == pytest.approx(1.05)
    assert np.isnan(profile[1]) and np.isnan(profile[12])


def _evaluated(frames_to_top, censored, success_top, spearman, complete=True):
    return {
        "frames": 4000 if complete else 2000,
        "complete": complete,
        "censored": censored,
        "frames_to_top": frames_to_top,
        "tasks_to_top": 5.0,
        "stage_switch_frame": None,
        "task_level": [],
        "wall_minutes": 1.0,
        "success_top": success_top,
        "success_tight": 0.5,
        "time_to_goal_top_s": 3.0,
        "speed_mps": 0.1,
        "two_phase_spearman": spearman,
        "kf_usage": {"1": 1.0},
        "body_wave_hz": 0.9,
        "cpg_hz": 0.98,
        "collapse_after_switch": None,
        "top_option_share_final": success_top,  # (any number: checked as it is summarized)
        "option_duration_final": 10.0,
    }


def test_summary_over_seeds_keeps_every_seed_and_lists_the_incomplete_apart(study):
    runs = {
        0: _evaluated(1000.0, False, 0.8, float("nan")),
        1: _evaluated(4000.0, True, 0.6, float("nan")),
        2: _evaluated(2000.0, True, 0.0, 0.3, complete=False),
    }
    m = study.summarize_method(runs, study.METHODS["ppoc"], budget=4000)
    assert m["seeds"] == 2 and m["seed_ids"] == [0, 1]
    assert m["frames_to_top"]["per_seed"] == [1000.0, 4000.0]
    assert m["frames_to_top"]["mean"] == 2500.0
    # two seeds: every bootstrap resample mean lies between them, the ends included
    assert (m["frames_to_top"]["ci_low"], m["frames_to_top"]["ci_high"]) == (1000.0, 4000.0)
    assert m["censored_seeds"] == [1]
    assert m["success_top"]["mean"] == pytest.approx(0.7)
    assert np.isnan(m["two_phase_spearman"]["mean"])  # undefined for every seed
    assert m["incomplete"] == [{"seed": 2, "frames": 2000, "frames_to_top": 2000.0}]
    assert m["stage_switch_frames"] == [None, None]
    assert m["collapse_after_switch"] == [None, None]
    assert m["top_option_share_final"]["mean"] == pytest.approx(0.7)
    assert "stage_switch_frames" not in study.summarize_method(runs, study.METHODS["ppo"], 4000)
    # one seed's Spearman defined: its "interval" rests on that seed, and the table says so
    runs[1]["two_phase_spearman"] = 0.25
    m = study.summarize_method(runs, study.METHODS["ppoc"], budget=4000)
    assert (
        m["two_phase_spearman"]["defined_seeds"] == 1 and m["frames_to_top"]["defined_seeds"] == 2
    )
    row = study.table({"ppoc": m}).splitlines()[2]
    assert "| 0.25 [0.25, 0.25] (1 of 2 seeds) |" in row and "(2 of 2" not in row


def test_collect_counts_run_directories_and_the_records_of_gone_ones(
    study, runs_module, tmp_path, monkeypatch
):
    """Seed 0: a record only (its directory gone); 1: a directory behind its record; 2: an
    unfinished directory; 3: a finished directory, evaluated and recorded; 4: an unfinished run
    known by its parked copy only; 7: outside the protocol's seeds."""
    root, out = tmp_path / "runs", tmp_path / "out"
    records = runs_module.RunRecords(out / runs_module.RECORDS)
    evaluated = {"success_top": 0.5, "kf_by_distance": [float("nan"), 1.0]}
    monkeypatch.setattr(study, "cached_evaluation", lambda run_dir, steps, rhythm: evaluated)
    for seed in (0, 1, 7):
        records.save("ppo", seed, _evaluated(1000.0 + seed, False, 0.9, 0.1))
    _write_training(root / "ppo" / "seed=1", passed_at=None, switch_at=None, frames=(1, 2))
    _write_training(root / "ppo" / "seed=2", passed_at=None, switch_at=None, frames=(1, 2))
    _write_training(root / "ppo" / "seed=3", passed_at=3000, switch_at=None)
    parked = out / runs_module.PARKED / "ppo"
    _write_training(parked / "seed=4", passed_at=None, switch_at=None, frames=(1, 2, 3))
    _write_training(parked / "seed=2", passed_at=None, switch_at=None, frames=(1,))  # root wins
    found = study.collect(root, out, 4000, 10, 10)["ppo"]
    assert sorted(found) == [0, 1, 2, 3, 4]
    assert found[0]["frames_to_top"] == 1000.0 and found[0]["complete"]
    assert found[1]["frames_to_top"] == 1001.0 and found[1]["complete"]
    assert found[2]["frames"] == 2000 and not found[2]["complete"]
    assert found[3]["frames_to_top"] == 3000.0 and found[3]["success_top"] == 0.5
    assert found[4]["frames"] == 3000 and not found[4]["complete"]
    kept = records.load()["ppo"]
    assert sorted(kept) == [0, 1, 3, 7]  # the unfinished runs are not recorded
    assert kept[3]["kf_by_distance"] == [None, 1.0] == found[3]["kf_by_distance"]
    # a budget larger than a record's frames: that record is an unfinished run
    assert not study.collect(root, out, 8000, 10, 10)["ppo"][0]["complete"]


def test_the_committed_records_reproduce_the_committed_report(study, tmp_path):
    """``docs/figures/options``: the report of its run records and parked runs alone (no run
    directory) is its ``metrics.json`` (every method, every seed, the unfinished runs, the
    verdicts): a report written after ``run`` parked its unfinished runs, as it does."""
    shipped = REPO / "docs" / "figures" / "options"
    committed = json.loads((shipped / "metrics.json").read_text())
    for kept in ("runs", "unfinished"):  # records, and the parked copies of unfinished runs
        if (shipped / kept).is_dir():
            shutil.copytree(shipped / kept, tmp_path / kept)
    metrics = study.report(
        tmp_path / "no_runs", tmp_path, committed["frames"], study.EVAL_STEPS, study.RHYTHM_STEPS
    )
    again = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics) == set(committed["methods"])
    assert again["methods"] == committed["methods"]
    assert again["verdicts"] == committed["verdicts"]


@pytest.mark.parametrize(
    "name",
    ["ppoc", "ppoc_until", "ppo", "ppo_kf", "ppoc_rhythm", "ppo_rhythm", "ppoc_until_xi0.01"],
)
def test_every_method_composes_on_the_recalibrated_snake(study, name):
    job = study.train_job(Path("/tmp/study"), name, 3, 614_400, ())
    overrides = [o for o in job.overrides if not o.startswith(("run_dir=", "resume="))]
    cfg = compose_config([*overrides, "run_dir=/tmp/unused"])
    assert cfg.env.factory.snake.fill_rate == 3.5
    assert cfg.seed == 3 and cfg.total_frames == 614_400
    assert job.run_dir == Path("/tmp/study") / name / "seed=3"
    stage_one = cfg.stage.stages[0]
    if name.startswith("ppoc"):
        assert stage_one.fixed_option_feature == 1.0 and stage_one.plateau  # the paper's rule
        until = {"task_passed_final": 1} if name != "ppoc" else {}
        assert dict(stage_one.get("until") or {}) == until
    rhythm = cfg.env.factory.tonic_filter
    assert (rhythm is not None) == name.endswith("rhythm")
    assert cfg.env.factory.kf_action == (name == "ppo_kf")
    if name == "ppoc_until_xi0.01":
        assert cfg.algo.loss.termination_margin == 0.01


def test_the_queue_starts_nothing_once_its_time_is_up(monkeypatch, tmp_path, runs_module):
    runs = runs_module
    started = []
    monkeypatch.setattr(runs, "launch", lambda job, overrides, log: started.append(overrides) or 0)
    done = tmp_path / "done"
    write_scalar(done, "wall_time_min", [(100, 1.0)])
    write_checkpoint(done, 100)
    jobs = [runs.TrainJob(done, ("a",), 100), runs.TrainJob(tmp_path / "new", ("b",), 100)]
    assert runs.run_queue(jobs, workers=1, max_minutes=60) == []
    # the finished run is skipped; the other gets the time that is left as its max_minutes
    assert len(started) == 1 and started[0][0] == "b"
    assert started[0][1].startswith("max_minutes=") and 59 < float(started[0][1][12:]) <= 60
    started.clear()
    runs.run_queue(jobs, workers=1, max_minutes=runs.MIN_JOB_MINUTES / 2)
    assert started == []


@pytest.mark.slow
def test_quick_study_end_to_end(tmp_path):
    """A real 4096-frame PPOC run, then its evaluation and the report; a second report reads
    the cached evaluation."""
    command = [
        sys.executable,
        "examples/options_study.py",
        "run",
        "--quick",
        "--root",
        str(tmp_path),
    ]
    subprocess.run(command, cwd=REPO, check=True, capture_output=True, timeout=600)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    m = metrics["methods"]["ppoc_until"]
    assert metrics["frames"] == 4096 and m["seeds"] == 1
    assert m["censored_seeds"] == [0]  # 4096 frames never pass the top level
    assert m["speed_mps"]["mean"] > 0
    record = json.loads((tmp_path / "runs" / "ppoc_until" / "seed=0.json").read_text())
    # the short evaluation may end no task at the tight radius: then the rate is undefined
    assert (record["success_tight"] is None) == (record["tasks_tight"] == 0)
    assert record["success_tight"] is None or 0.0 <= record["success_tight"] <= 1.0
    assert m["success_tight"]["per_seed"] == [record["success_tight"]]
    assert m["stage_switch_frames"] == [None]
    assert (tmp_path / "options_study.png").stat().st_size > 10_000
    cache = tmp_path / "ppoc_until" / "seed=0" / "study_eval.json"
    assert json.loads(cache.read_text())["checkpoint_frames"] == 4096
    assert record["checkpoint_frames"] == 4096 and record["task_level"]


def test_kf_usage_counts_options_and_bins_a_continuous_kf(study):
    assert study.kf_usage(np.array([1.0, 1.0, 0.75, 0.45])) == {
        "0.45": 0.25,
        "0.75": 0.25,
        "1": 0.5,
    }
    continuous = np.linspace(0.45, 1.05, 600)  # one K_f per step, as PPO with K_f as an action
    usage = study.kf_usage(continuous)
    assert list(usage) == [
        "0.45-0.55",
        "0.55-0.65",
        "0.65-0.75",
        "0.75-0.85",
        "0.85-0.95",
        "0.95-1.05",
    ]
    assert sum(usage.values()) == pytest.approx(1.0)
    assert all(v == pytest.approx(1 / 6, abs=0.01) for v in usage.values())


def _arm(seeds, frames, tight, spearman=(None, None), undefined=()):
    """A method's metrics entry as summarize_method writes it: intervals, and per-seed values
    (the interval's midpoint; NaN for the metrics named in ``undefined`` on the last seed, or
    for all seeds where the interval is undefined)."""

    def entry(key, low_high):
        low, high = low_high
        mid = float("nan") if low is None else (low + high) / 2
        per_seed = [mid] * seeds
        if key in undefined:
            per_seed[-1] = float("nan")
        return {
            "mean": None if low is None else mid,
            "ci_low": low,
            "ci_high": high,
            "per_seed": per_seed,
        }

    return {
        "seeds": seeds,
        "frames_to_top": entry("frames_to_top", frames),
        "success_tight": entry("success_tight", tight),
        "two_phase_spearman": entry("two_phase_spearman", spearman),
    }


def _with_flat_baselines(ppoc):
    """``ppoc`` beside the two flat arms it is judged against (5 seeds each)."""
    ppo, ppo_kf = _arm(5, (300e3, 400e3), (0.90, 0.95)), _arm(5, (350e3, 500e3), (0.85, 0.97))
    return {"ppoc": ppoc, "ppo": ppo, "ppo_kf": ppo_kf}


def test_the_decision_rules_need_every_seed_and_strictly_separated_intervals(study):
    # faster than both: its interval's high end below both low ends; two-phase: Spearman > 0
    metrics = _with_flat_baselines(_arm(5, (200e3, 290e3), (0.9, 0.99), (0.1, 0.4)))
    v = study.verdicts(metrics)["ppoc"]
    assert (v["faster"], v["more_precise"]) == (True, False)
    assert (v["options_help"], v["two_phase"]) == ("yes", "yes")
    # overlapping one baseline (310e3 > 300e3) is not faster; more precise than both is enough
    metrics["ppoc"] = _arm(5, (200e3, 310e3), (0.98, 1.0), (-0.1, 0.3))
    v = study.verdicts(metrics)["ppoc"]
    assert (v["faster"], v["more_precise"], v["options_help"]) == (False, True, "yes")
    assert v["two_phase"] == "not reproduced"  # the interval reaches below 0
    # neither; and K_f that never varied (Spearman undefined) is not two-phase
    metrics["ppoc"] = _arm(5, (200e3, 310e3), (0.96, 1.0))
    v = study.verdicts(metrics)["ppoc"]
    assert (v["options_help"], v["two_phase"]) == ("not reproduced", "not reproduced")


def test_touching_intervals_are_not_separated(study):
    # high end equal to a baseline's low end, low end equal to a baseline's high end, ci_low 0
    metrics = _with_flat_baselines(_arm(5, (200e3, 300e3), (0.97, 1.0), (0.0, 0.4)))
    v = study.verdicts(metrics)["ppoc"]
    assert (v["faster"], v["more_precise"]) == (False, False)
    assert (v["options_help"], v["two_phase"]) == ("not reproduced", "not reproduced")


def test_a_seed_whose_kf_never_varied_is_not_two_phase(study):
    # four seeds clearly two-phase, the fifth undefined: the verdict rests on all five
    metrics = {"ppoc": _arm(5, (200e3, 290e3), (0.9, 0.99), (0.1, 0.4), ("two_phase_spearman",))}
    assert study.verdicts(metrics)["ppoc"]["two_phase"] == "not reproduced"


def test_verdicts_wait_for_the_seeds_they_compare(study):
    ppoc = _arm(5, (200e3, 290e3), (0.9, 0.99), (0.1, 0.4))
    metrics = {"ppoc": ppoc, "ppo": _arm(5, (300e3, 400e3), (0.90, 0.95))}
    metrics["ppo_kf"] = _arm(4, (350e3, 500e3), (0.85, 0.97))
    v = study.verdicts(metrics)["ppoc"]
    # a baseline short of 5 seeds: options_help waits, two-phase (the arm alone) does not
    assert (v["options_help"], v["two_phase"]) == ("pending", "yes")
    # a baseline seed without an evaluation: options_help waits too
    metrics["ppo_kf"] = _arm(5, (350e3, 500e3), (0.85, 0.97), undefined=("success_tight",))
    assert study.verdicts(metrics)["ppoc"]["options_help"] == "pending"
    # the arm short of 5 seeds: both wait
    metrics["ppoc"] = _arm(4, (200e3, 290e3), (0.9, 0.99), (0.1, 0.4))
    v = study.verdicts(metrics)["ppoc"]
    assert (v["options_help"], v["two_phase"]) == ("pending", "pending")
    assert study.verdicts(metrics)["ppoc_rhythm"]["seeds"] == {"ppoc_rhythm": 0, "ppo_rhythm": 0}
    line = next(
        x for x in study.verdict_lines(study.verdicts(metrics)).splitlines() if "`ppoc` vs" in x
    )
    assert "options help: **pending**; two-phase: **pending**" in line


def _unfinished_run(run: Path, frames=(1, 2)) -> None:
    _write_training(run, passed_at=None, switch_at=None, frames=frames)
    (run / "logs" / "optionrl" / "videos").mkdir(parents=True, exist_ok=True)
    (run / "logs" / "optionrl" / "videos" / "clip.mp4").write_bytes(b"big")


def test_unfinished_runs_are_parked_and_put_back_on_a_fresh_machine(runs_module, tmp_path):
    """A: unfinished with a checkpoint (parked, videos left out); B: finished and recorded (its
    old copy dropped); C: no checkpoint yet (nothing to park); D: finished, not recorded yet
    (parked: the report that records it has not run). On a fresh root A and D come back; a run
    directory that exists is never replaced, even by a copy ahead of it."""
    runs, root = runs_module, tmp_path / "root"
    jobs = [runs.TrainJob(root / name / "seed=0", (), 4000) for name in ("a", "b", "c", "d")]
    parked = runs.ParkedRuns(tmp_path / "out" / runs.PARKED, root)
    records = runs.RunRecords(tmp_path / "out" / runs.RECORDS)
    records.save("b", 0, {"frames": 4000})
    _unfinished_run(jobs[0].run_dir)
    _write_training(jobs[1].run_dir, passed_at=None, switch_at=None)  # 4000 frames: finished
    (parked.copy_of(jobs[1]) / "checkpoints").mkdir(parents=True)
    _write_training(jobs[2].run_dir, passed_at=None, switch_at=None, frames=(1,))
    (jobs[2].run_dir / "checkpoints" / "last.pt").unlink()
    _write_training(jobs[3].run_dir, passed_at=None, switch_at=None)
    assert parked.park(jobs, records) == [parked.copy_of(jobs[0]), parked.copy_of(jobs[3])]
    copy = parked.copy_of(jobs[0])
    assert load_checkpoint(copy / "checkpoints" / "last.pt")["counters"]["frames"] == 2000
    assert runs.logged_progress(copy)[0] == 2000 and not (copy / "logs/optionrl/videos").exists()
    assert not parked.copy_of(jobs[1]).exists() and not parked.copy_of(jobs[2]).exists()
    assert not list(parked.directory.glob("*/.*"))  # no staging directory left behind
    fresh = runs.ParkedRuns(parked.directory, tmp_path / "fresh")
    moved = [
        runs.TrainJob(tmp_path / "fresh" / j.run_dir.relative_to(root), (), 4000) for j in jobs
    ]
    assert fresh.restore(moved) == [moved[0].run_dir, moved[3].run_dir]
    assert runs.checkpoint_frames(moved[0].run_dir) == 2000 and moved[3].complete()
    # parked again further on, then put back where the run directory already exists: kept
    _unfinished_run(jobs[0].run_dir, frames=(1, 2, 3))
    parked.park(jobs, records)
    assert fresh.restore(moved) == [] and runs.logged_progress(moved[0].run_dir)[0] == 2000
    # a run directory behind its parked copy (restarted elsewhere) is not parked over it
    assert fresh.park(moved, records) == [fresh.copy_of(moved[3])]
    assert runs.checkpoint_frames(parked.copy_of(jobs[0])) == 3000


def test_the_copy_of_a_run_the_report_recorded_is_dropped(runs_module, tmp_path):
    """``run`` parks a finished run its report has not recorded yet; once the report has
    recorded it, :func:`settle_parked` drops that copy and keeps the unfinished one."""
    runs, root, out = runs_module, tmp_path / "root", tmp_path / "out"
    done, going = (runs.TrainJob(root / "m" / f"seed={s}", (), 4000) for s in (0, 1))
    _write_training(done.run_dir, passed_at=None, switch_at=None)
    _unfinished_run(going.run_dir)
    parked = runs.ParkedRuns(out / runs.PARKED, root)
    assert parked.park([done, going], runs.RunRecords(out / runs.RECORDS)) == [
        parked.copy_of(done),
        parked.copy_of(going),
    ]
    runs.RunRecords(out / runs.RECORDS).save("m", 0, {"frames": 4000})
    assert runs.settle_parked([done, going], root, out) == [parked.copy_of(going)]
    assert not parked.copy_of(done).exists()


def test_a_copy_cut_short_by_a_kill_is_recovered(runs_module, tmp_path):
    """A kill between the two renames of a replacement leaves the old copy set aside and no
    copy: the next restore (or report) puts it back; a new copy built halfway is discarded."""
    runs, root = runs_module, tmp_path / "root"
    job = runs.TrainJob(root / "a" / "seed=0", (), 4000)
    parked = runs.ParkedRuns(tmp_path / "out" / runs.PARKED, root)
    copy = parked.copy_of(job)
    _unfinished_run(copy)
    copy.rename(copy.with_name(".old-seed=0"))  # the old copy set aside, the new one not in place
    _unfinished_run(copy.with_name(".partial-seed=0"), frames=(1,))  # half-built
    assert runs.run_directories(root, tmp_path / "out", "a/seed=*") == [copy]
    assert runs.checkpoint_frames(copy) == 2000
    assert parked.restore([job]) == [job.run_dir] and runs.checkpoint_frames(job.run_dir) == 2000
    _unfinished_run(job.run_dir, frames=(1, 2, 3))
    parked.park([job], runs.RunRecords(tmp_path / "out" / runs.RECORDS))
    assert runs.checkpoint_frames(copy) == 3000
    assert sorted(p.name for p in copy.parent.iterdir()) == ["seed=0"]


def test_a_run_logged_past_its_last_checkpoint_is_not_finished(runs_module, tmp_path):
    """The trainer logs a batch before it checkpoints: a run stopped in between has its budget
    in the logs only; it is resumed (not skipped, recorded or evaluated) until its checkpoint
    has the budget too."""
    runs = runs_module
    job = runs.TrainJob(tmp_path / "a" / "seed=0", (), 4000)
    _write_training(job.run_dir, passed_at=None, switch_at=None)
    assert job.complete()
    write_checkpoint(job.run_dir, 3000)
    assert runs.logged_progress(job.run_dir)[0] == 4000 and not job.complete()
    (job.run_dir / "checkpoints" / "last.pt").unlink()
    assert runs.checkpoint_frames(job.run_dir) == 0 and not job.complete()


def test_a_run_recorded_finished_is_not_trained_again(runs_module, tmp_path, monkeypatch):
    """``run`` on a fresh machine: the recorded run is skipped, the parked one restored and
    queued, the new one queued; a stop signal still parks what is unfinished."""
    runs, root, out = runs_module, tmp_path / "root", tmp_path / "out"
    jobs = [runs.TrainJob(root / "m" / f"seed={s}", (), 4000) for s in (0, 1, 2)]
    runs.RunRecords(out / runs.RECORDS).save("m", 0, {"frames": 4000})
    _unfinished_run(runs.ParkedRuns(out / runs.PARKED, root).copy_of(jobs[1]))
    queued = []

    def stopped(pending, workers, max_minutes, log_name):
        queued.extend(j.run_dir.name for j in pending)
        _unfinished_run(jobs[2].run_dir, frames=(1,))  # started, then stopped
        raise SystemExit("stopped")

    monkeypatch.setattr(runs, "run_queue", stopped)
    with pytest.raises(SystemExit, match="stopped"):
        runs.run_study("run", jobs, root, out, 2, None, "job.log")
    assert queued == ["seed=1", "seed=2"]
    assert runs.logged_progress(jobs[1].run_dir)[0] == 2000  # restored before the queue ran
    assert (out / runs.PARKED / "m" / "seed=2" / "checkpoints" / "last.pt").is_file()
    # a recorded run short of the job's frames (a smaller budget) is trained
    short = runs.RunRecords(tmp_path / "short")
    short.save("m", 0, {"frames": 2000})
    assert [j.run_dir.name for j in runs.unrecorded(jobs, root, short)] == [
        "seed=0",
        "seed=1",
        "seed=2",
    ]
