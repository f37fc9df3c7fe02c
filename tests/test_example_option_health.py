"""examples/option_health.py: every arm builds what docs/option_health.md says it is, and the
pre-registered rules judge hand-made runs as written."""

import numpy as np
import pytest

from optionrl.apps.experiment import build_experiment
from optionrl.apps.train import compose_config


@pytest.fixture(scope="module")
def study():
    import sys
    from pathlib import Path

    examples = Path(__file__).resolve().parents[1] / "examples"
    sys.path.insert(0, str(examples))
    try:
        import option_health

        yield option_health
    finally:
        sys.path.remove(str(examples))


def _built(study, overrides):
    cfg = compose_config(
        ["experiment=mujoco_ppoc", "env.factory.env_name=HalfCheetah-v5", *overrides]
    )
    return build_experiment(cfg, with_eval_env=False)


def test_every_arm_builds_its_mechanism(study):
    budget = 300_000
    checks = {
        "ppoc": lambda a: (
            a.loss.value_estimator.deliberation_cost == 0.0 and not a.coefficient_schedules
        ),
        "delib_0.1": lambda a: a.loss.value_estimator.deliberation_cost == 0.1,
        "delib_1": lambda a: a.loss.value_estimator.deliberation_cost == 1.0,
        "entropy": lambda a: a.coefficient_schedules["option_entropy_coeff"].frames == budget // 2,
        "balance": lambda a: a.loss.option_balance_coeff == 0.1,
        "term_lr": lambda a: [g["lr"] for g in a.param_groups][1] == 5e-7,
        "combo": lambda a: (
            a.loss.option_balance_coeff == 0.1
            and a.loss.value_estimator.deliberation_cost == 0.1
            and "option_entropy_coeff" in a.coefficient_schedules
        ),
        "deoc": lambda a: a.loss.value_estimator.diversity_bonus == 0.1,
        "tdeoc": lambda a: a.loss.termination_objective == "diversity",
        "rate": lambda a: (a.loss.termination_rate_coeff, a.loss.target_duration) == (1.0, 10.0),
        "rate_balance": lambda a: (
            a.loss.termination_rate_coeff == 1.0 and a.loss.option_balance_coeff == 0.1
        ),
        "ppoc_k1": lambda a: a.n_options == 1,
        "ppoc_no_option_entropy": lambda a: a.loss.option_entropy_coeff == 0.0,
    }
    arms = study.ARMS | study.ABLATIONS
    assert set(arms) == set(checks) | {"ppoc_no_term"}
    for arm, check in checks.items():
        experiment = _built(study, arms[arm](budget))
        try:
            assert check(experiment.algorithm), arm
        finally:
            experiment.close()
    experiment = _built(study, study.ABLATIONS["ppoc_no_term"](budget))
    try:
        (stage,) = experiment.schedule.stages
        assert stage.termination_enabled is False and "termination" not in stage.train
    finally:
        experiment.close()


def _run(study, second, duration, returns=1000.0, frames=1000, seed=0):
    rows = np.array([[f, 0.0] for f in (900, 950, 1000)], dtype=float)

    def filled(value):
        out = rows.copy()
        out[:, 1] = value
        return out

    options = {
        "second_share": filled(second),
        "top_share": filled(1 - second),
        "duration": filled(duration),
        "usage_entropy": filled(0.5),
    }
    return study.Run(seed, frames, 1.0, filled(returns), options)


def test_seed_health_applies_the_thresholds(study):
    healthy = study.seed_health(_run(study, 0.3, 6.0))
    assert healthy["alive"] and healthy["extended"] and healthy["healthy"]
    assert not healthy["collapsed"] and not healthy["dithering"]
    assert healthy["effective_options"] == pytest.approx(np.exp(0.5))
    collapsed = study.seed_health(_run(study, 0.02, 50.0))
    assert collapsed["collapsed"] and not collapsed["alive"] and not collapsed["healthy"]
    dithering = study.seed_health(_run(study, 0.4, 2.0))
    assert dithering["dithering"] and dithering["alive"] and not dithering["extended"]
    # only the last 10% of the frames count: earlier batches are ignored
    run = _run(study, 0.3, 6.0)
    run.options["duration"][0, 0] = 100  # now outside the last 10%
    run.options["duration"][0, 1] = 0.001
    assert study.seed_health(run)["mean_duration"] == pytest.approx(6.0)


def test_judge_and_select_follow_rules_s(study):
    reference = {"mean": 1000.0, "ci_low": 900.0, "ci_high": 1100.0, "seeds": 3}
    good = study.summarize_arm(
        [_run(study, 0.3, 6.0, 950.0, seed=s) for s in (0, 1)], 1000, reference
    )
    assert good["verdict"] == "passes" and good["healthy_seeds"] == 2
    low = study.summarize_arm(
        [_run(study, 0.3, 6.0, 800.0, seed=s) for s in (0, 1)], 1000, reference
    )
    assert low["verdict"] == "fails: return 800 below PPO's 900"
    half = study.summarize_arm(
        [_run(study, 0.3, 6.0, 1200.0), _run(study, 0.01, 60.0, 1200.0, seed=1)], 1000, reference
    )
    assert half["verdict"] == "fails: 1 of 2 seeds healthy" and half["collapsed_share"] == 0.5
    tasks = {
        t: {"ppo_reference": reference, "arms": {"a": good, "b": low, "c": half}}
        for t in ("x", "y")
    }
    assert study.select(tasks, ("x", "y")) == {"selected": ["a"], "label": "passes"}
    tasks = {t: {"ppo_reference": reference, "arms": {"b": low, "c": half}} for t in ("x", "y")}
    chosen = study.select(tasks, ("x", "y"))
    assert chosen["selected"] == ["b"] and "best available" in chosen["label"]  # 2+2 healthy


def test_the_ppo_reference_at_a_budget_reads_the_recorded_runs(study):
    at_300k = study.ppo_reference("HalfCheetah-v5", 300_000)
    at_1m = study.ppo_reference("HalfCheetah-v5", 1_000_000)
    assert at_300k["seeds"] == at_1m["seeds"] == 3
    assert at_1m["mean"] == pytest.approx(2047.7, abs=0.1)  # docs/benchmarks.md's table
    assert at_300k["mean"] < at_1m["mean"]


@pytest.mark.slow
def test_quick_study_runs_and_reports(study, tmp_path):
    metrics = study.main(["run", "--quick", "--root", str(tmp_path)])
    arms = metrics["tasks"]["HalfCheetah-v5"]["arms"]
    assert set(arms) == {"ppoc", "combo"} and all(a["seeds"] == 1 for a in arms.values())
    assert (tmp_path / "quick" / "health_curves.png").stat().st_size > 10_000
