"""Run directories written by hand for the study tests: what the trainer would leave."""

from pathlib import Path

from optionrl.train.checkpoint import save_checkpoint


def write_checkpoint(run: Path, frames: int) -> None:
    """``run/checkpoints/last.pt`` with only its frame counter (what the study helpers read)."""
    save_checkpoint(run / "checkpoints" / "last.pt", {"counters": {"frames": frames}})


def write_scalar(run: Path, name: str, rows: list[tuple[int, float]]) -> None:
    """One logged scalar, ``run/logs/optionrl/scalars/<name>.csv``: a ``step,value`` row each."""
    path = run / "logs" / "optionrl" / "scalars" / f"{name}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{step},{value}\n" for step, value in rows))
