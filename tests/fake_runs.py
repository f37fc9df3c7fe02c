"""Run directories written by hand for the study tests: what the trainer would leave."""

from pathlib import Path

from optionrl.train.checkpoint import save_checkpoint


def write_checkpoint(run: Path, frames: int) -> None:
    """``run/checkpoints/last.pt`` with only its frame counter (what the study helpers read)."""
    save_checkpoint(run / "checkpoints" / "last.pt", {"counters": {"frames": frames}})
