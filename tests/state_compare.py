"""Comparing saved states in tests: nested containers of tensors and plain values."""

from pathlib import Path

import torch

from optionrl.train.checkpoint import load_checkpoint
from optionrl.train.trainer import CLOCK_METRICS

#: What a resumed run with collector workers must share with its uninterrupted twin.
WORKER_RUN_SECTIONS = (
    "model",
    "optimizer",
    "schedule",
    "rng",
    "env_task_state",
    "collector_workers",
)


def assert_same(a, b, path="") -> None:
    """Nested dicts/lists of tensors and plain values are equal (tensors exactly)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    else:
        assert a == b, path


def assert_same_runs(a: Path, b: Path, sections=WORKER_RUN_SECTIONS) -> tuple[dict, dict]:
    """The last checkpoints of run directories ``a`` and ``b`` agree in ``sections``, frames
    and every last metric but the clock's; returns both checkpoints."""
    first = load_checkpoint(Path(a) / "checkpoints" / "last.pt")
    second = load_checkpoint(Path(b) / "checkpoints" / "last.pt")
    for section in sections:
        assert_same(first[section], second[section], section)
    assert first["counters"]["frames"] == second["counters"]["frames"]
    assert_same(
        {k: v for k, v in first["metrics"].items() if k not in CLOCK_METRICS},
        {k: v for k, v in second["metrics"].items() if k not in CLOCK_METRICS},
    )
    return first, second
