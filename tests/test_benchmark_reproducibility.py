"""benchmarks/reproducibility.py: the first logged frame at which two runs differ."""

from pathlib import Path

from benchmarks.reproducibility import COMPARED, first_difference


def _write(run: Path, values: dict[str, list[float]]) -> None:
    for name in COMPARED:
        path = run / "logs" / "optionrl" / "scalars" / f"{name}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        rows = values.get(name, [1.0, 2.0, 3.0])
        path.write_text("".join(f"{1000 * (i + 1)},{v!r}\n" for i, v in enumerate(rows)))


def test_first_difference_is_the_earliest_over_every_compared_scalar(tmp_path):
    _write(tmp_path / "ref", {})
    _write(tmp_path / "same", {})
    assert first_difference(tmp_path / "same", tmp_path / "ref") is None
    # one ulp in the critic loss at the third batch, the return already at the second
    _write(
        tmp_path / "other",
        {COMPARED[1]: [1.0, 2.0, 3.0000000000000004], COMPARED[2]: [1.0, 2.5, 3.0]},
    )
    assert first_difference(tmp_path / "other", tmp_path / "ref") == 2000
    # a run cut short is compared over the batches both logged
    _write(tmp_path / "short", {name: [1.0, 2.0] for name in COMPARED})
    assert first_difference(tmp_path / "short", tmp_path / "ref") is None
