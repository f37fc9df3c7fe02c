"""algo.coefficient_schedule: a loss coefficient set from the frame count before each update,
c(n) = start + (end - start) min(n / frames, 1) (optionrl/train/coefficients.py)."""

import pytest

from optionrl.apps.experiment import build_experiment
from optionrl.apps.schema import ConfigError
from optionrl.apps.train import compose_config, run
from optionrl.train.coefficients import LinearSchedule
from optionrl.train.loggers import read_csv_scalar

TINY = ["experiment=tiny", "eval.every=0"]
ENTROPY = "algo.coefficient_schedule={option_entropy_coeff: {start: 0.1, end: 0.0, frames: 128}}"


def test_the_schedule_by_hand():
    schedule = LinearSchedule(start=0.3, end=0.1, frames=200)
    assert schedule.value(0) == 0.3
    assert schedule.value(50) == pytest.approx(0.25)
    assert schedule.value(200) == pytest.approx(0.1) and schedule.value(10_000) == 0.1
    with pytest.raises(ValueError, match="frames must be >= 1"):
        LinearSchedule(0.1, 0.0, 0)


def test_a_run_sets_and_logs_the_scheduled_coefficient(tmp_path):
    overrides = [*TINY, ENTROPY, "total_frames=192", f"run_dir={tmp_path}"]
    run(compose_config(overrides), overrides=overrides)
    rows = read_csv_scalar(tmp_path, "coeff/option_entropy_coeff")
    # each batch of 64 frames is learned with c(frames after it): 64 -> 0.05, 128 -> 0, 192 -> 0
    assert rows[:, 0].tolist() == [64, 128, 192]
    assert rows[:, 1] == pytest.approx([0.05, 0.0, 0.0])


def test_without_a_schedule_the_coefficient_stays(tmp_path):
    experiment = build_experiment(compose_config(TINY))
    try:
        assert experiment.algorithm.coefficient_schedules == {}
        assert experiment.algorithm.loss.option_entropy_coeff == 0.01  # algo/ppoc.yaml
    finally:
        experiment.close()


@pytest.mark.parametrize(
    "schedule, message",
    [
        ("{no_such_coeff: {start: 1, end: 0, frames: 10}}", "has no float coefficient"),
        ("{option_entropy_coeff: {start: 1, end: 0}}", "needs exactly start, end and frames"),
        ("{option_entropy_coeff: {start: 1, end: 0, frames: 0}}", "frames must be >= 1"),
    ],
)
def test_a_bad_schedule_names_the_key_before_any_work(schedule, message):
    cfg = compose_config([*TINY, f"algo.coefficient_schedule={schedule}"])
    with pytest.raises(ConfigError, match=rf"algo\.coefficient_schedule\..*{message}"):
        build_experiment(cfg)
