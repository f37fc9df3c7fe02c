"""The fault-injection suite (benchmarks/faults.py): every fault ends clear, on the tiny
experiment in one process and under ``collector.backend=multi``."""

import pytest

from benchmarks import faults


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["single", "multi"])
def test_every_fault_ends_in_a_clear_message_and_loses_nothing(backend):
    names = list(faults.FAULTS) if backend == "single" else faults.RUN_FAULTS
    rows = faults.run_faults(names, backend)
    unclear = [row for row in rows if not row.clear]
    assert not unclear, unclear


def test_the_csv_check_sees_duplicated_and_lost_rows(tmp_path):
    scalars = tmp_path / "logs" / "optionrl" / "scalars"
    scalars.mkdir(parents=True)
    (scalars / "frames_per_s.csv").write_text("64,1\n128,1\n128,1\n256,1\n")
    assert faults._csv_health(tmp_path) == (1, 1)  # 128 twice, 192 missing


def test_a_traceback_or_a_wrong_exit_is_not_clear(tmp_path):
    assert faults._row("f", "boom: the words", 1, 1, "the words", None).clear
    assert not faults._row(
        "f", "Traceback (most recent call last)\nthe words", 1, 1, "the words", None
    ).clear
    assert not faults._row("f", "the words", 2, 1, "the words", None).clear
    assert not faults._row("f", "other", 1, 1, "the words", None).clear
