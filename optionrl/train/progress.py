"""What the training loop shows a person: the progress bar's fields and the warning for a
``stop_when`` metric that is never logged."""

from __future__ import annotations

import difflib
import logging

log = logging.getLogger(__name__)


def warn_if_not_logged(name: str | None, metrics: dict[str, float]) -> None:
    """Warn (once, after the first iteration) when the ``stop_when`` metric was not logged: a
    typo would otherwise let the run go on to ``total_frames`` silently."""
    if name is None or name in metrics:
        return
    close = difflib.get_close_matches(name, list(metrics), n=3)
    hint = f"did you mean {close}?" if close else f"logged: {sorted(metrics)}"
    log.warning(
        "stop_when=%r was not logged in the first iteration, so the run stops on it only if it "
        "appears later; %s",
        name,
        hint,
    )


def progress_postfix(
    metrics: dict[str, float], stage: str, shown: dict[str, str]
) -> dict[str, str]:
    """The progress bar's fields: the return of the last batch in which episodes finished (a
    batch where none did keeps the previous value instead of showing nan), the task level when
    the env logs one, and the stage. ``shown`` carries the values across iterations."""
    value = metrics.get("episode_return", float("nan"))
    if value == value:  # not NaN: some episode finished in this batch
        shown["ret"] = f"{value:.3g}"
    if "task_level" in metrics:
        shown["level"] = f"{metrics['task_level']:.0f}"
    level = {"level": shown["level"]} if "level" in shown else {}
    return {"ret": shown.get("ret", "-"), **level, "stage": stage}
