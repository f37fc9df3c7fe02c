"""What ``resume=`` means: the saved run's config, plus only the changes a resume may make.

A checkpoint stores the resolved config of its run and the command-line overrides that composed
it. ``optionrl-train resume=PATH [overrides...]`` recomposes the config from the saved overrides
with the new ones on top (a new value for a key replaces the saved one) and compares the result
with the saved config. Every difference must lie under :data:`RESUME_MAY_CHANGE`, or be a key
*added* to the stage schedule (``+stage.stages.0.max_frames=...``); anything else (a new
``algo.lr``, ``algo.gamma``, env or network) is refused with the list of differences, because
the optimiser state, the critic's targets and the curriculum in the checkpoint belong to the
saved values. The accepted changes then take effect.

Per-invocation settings (:data:`INVOCATION_SETTINGS`: budgets, threads, progress bar, paths)
are not inherited from the saved command line; the others that may change persist.

``resume=auto`` continues from ``<run_dir>/checkpoints/last.pt`` when that file exists and
starts a fresh run otherwise, so re-issuing the same (sweep) command continues unfinished jobs.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from optionrl.apps.schema import OptimizerConfig
from optionrl.train.checkpoint import CheckpointError

#: Settings of one invocation: a resume never inherits them from the saved command line (a
#: first run's ``max_iterations=1`` does not stop every later resume after one iteration).
INVOCATION_SETTINGS = (
    "run_dir",
    "resume",
    "max_minutes",
    "max_iterations",
    "progress_bar",
    "torch_threads",
    "compile",  # the same run, compiled or not (docs/training.md, "Compiling")
    "env.factory.physics_threads",
    "collector.ray_address",  # where this invocation's workers run (same results anywhere)
    "trusted_targets",  # whom this invocation trusts: never read from the file (apps/trust.py)
    "trust_checkpoint",
)
#: Keys whose default came with a later optionrl: what to add to resume a run saved before.
CHANGED_DEFAULTS = {
    "env.factory.snake.fill_rate": "the run is on the lagged snake, saved before paper_kf became "
    "the default: add snake@env.factory.snake=lagged",
}
#: Keys added by a later optionrl at a value other than null or false, each with the value that
#: is what runs saved before the key were trained with: resuming such a run accepts the key at
#: that value (as it accepts a new key at null or false) and refuses any other.
ADDED_AS_BEFORE = {"algo.optimizer.name": OptimizerConfig.name}
#: Config keys (and everything under them) that a resumed run may change.
RESUME_MAY_CHANGE = (
    *INVOCATION_SETTINGS,
    "total_frames",
    "stop_when",
    "eval.every",
    "eval.episodes",
    "eval.max_steps",
    "checkpoint",
    "logger",
)
#: Keys under which a resume may add (never change) entries: extending the stage schedule.
RESUME_MAY_ADD = ("stage.stages",)
#: The resolver conf/train.yaml names Hydra's sweep directory exclusions by.
SWEEP_EXCLUSIONS_RESOLVER = "optionrl_sweep_dirname_excluded"


def sweep_dirname_excluded() -> list[str]:
    """The keys a sweep job's directory name leaves out (Hydra's
    ``hydra.job.config.override_dirname.exclude_keys``, conf/train.yaml): every key a resume may
    change, so re-issuing a sweep with ``resume=auto`` and a larger ``total_frames`` (or another
    logger, thread count, ...) finds each job's checkpoint; plus ``init.checkpoint``, whose path
    would nest the job's directory (the resume check refuses a job directory whose run started
    from another checkpoint). Hydra matches an override's key exactly, so a section of the
    schema (``checkpoint``) is spelt out as its fields (``checkpoint.every``, ...); ``logger``
    is also a config group (``logger=csv``) and is named as such too."""
    from dataclasses import fields, is_dataclass

    from optionrl.apps.schema import TrainConfig

    sections = {
        f.name: f.default_factory for f in fields(TrainConfig) if callable(f.default_factory)
    }
    keys = []
    for key in RESUME_MAY_CHANGE:
        section = sections.get(key)
        if section is not None and is_dataclass(section):
            if key == "logger":
                keys.append(key)
            keys += [f"{key}.{f.name}" for f in fields(section)]
        else:
            keys.append(key)
    return [*keys, "init.checkpoint"]


OmegaConf.register_new_resolver(
    SWEEP_EXCLUSIONS_RESOLVER, sweep_dirname_excluded, replace=True, use_cache=False
)
MISSING = object()


def _added_as_before(key: str, old: Any, new: Any) -> bool:
    """A key the saved run lacks (optionrl added it since) requested at null or false, or at its
    :data:`ADDED_AS_BEFORE` value: new keys arrive switched off, meaning the behaviour the run
    was trained with, so resume accepts them (e.g. ``env.factory.tonic_filter: null``,
    ``algo.interest: false``, ``algo.optimizer.name: adam``)."""
    return old is MISSING and (new is None or new is False or ADDED_AS_BEFORE.get(key) == new)


def checkpoint_to_resume(resume: str | None, run_dir: str | Path) -> Path | None:
    """The checkpoint ``resume`` points at: None for a fresh run; ``auto`` means
    ``<run_dir>/checkpoints/last.pt`` if it exists, else a fresh run."""
    if resume is None or str(resume) == "":
        return None
    if str(resume) == "auto":
        last = Path(run_dir) / "checkpoints" / "last.pt"
        return last if last.is_file() else None
    return Path(resume)


def override_key(override: str) -> str:
    """The config key an override sets: ``+a.b=1`` -> ``a.b``; ``~a`` -> ``a``."""
    return override.split("=", 1)[0].lstrip("+~")


def replayable(override: str) -> str:
    """A saved override as it can be replayed on today's configs: a value appended with ``+``
    (``+a.b=v``) becomes add-or-override (``++a.b=v``), since a later default may hold that key
    by now (as ``env.factory.snake.fill_rate`` does). Config-group appends (``+group=x``,
    ``+group@pkg=x``, ``+group/sub=x``) stay as saved."""
    key = override.split("=", 1)[0]
    if key.startswith("+") and not key.startswith("++") and "." in key and not set("@/") & set(key):
        return "+" + override
    return override


def merge_overrides(saved: Sequence[str], new: Sequence[str]) -> list[str]:
    """``saved`` overrides (:func:`replayable`), less :data:`INVOCATION_SETTINGS` and each key
    that ``new`` sets, followed by ``new``."""
    replaced = {override_key(o) for o in new}
    return [
        replayable(o)
        for o in saved
        if override_key(o) not in replaced and not _under(override_key(o), INVOCATION_SETTINGS)
    ] + list(new)


def _leaves(node: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(node, Mapping) and node:
        for key, value in node.items():
            yield from _leaves(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(node, list) and node:
        for i, value in enumerate(node):
            yield from _leaves(value, f"{prefix}.{i}")
    else:
        yield prefix, node


def config_differences(
    saved: Mapping[str, Any], requested: Mapping[str, Any]
) -> list[tuple[str, Any, Any]]:
    """``(key, saved value, requested value)`` for every leaf that differs (``MISSING`` where a
    side lacks the key), in key order."""
    a, b = dict(_leaves(saved)), dict(_leaves(requested))
    return [
        (key, a.get(key, MISSING), b.get(key, MISSING))
        for key in sorted(a.keys() | b.keys())
        if a.get(key, MISSING) != b.get(key, MISSING)
    ]


def _under(key: str, prefixes: Sequence[str]) -> bool:
    return any(key == p or key.startswith(p + ".") for p in prefixes)


def check_resume_config(
    saved: Mapping[str, Any], requested: Mapping[str, Any], source: str | Path
) -> list[tuple[str, Any, Any]]:
    """Refuse (``CheckpointError`` listing them) differences a resume may not make; return the
    accepted ones."""
    differences = config_differences(saved, requested)
    refused = [
        (key, old, new)
        for key, old, new in differences
        if not _under(key, RESUME_MAY_CHANGE)
        and not (old is MISSING and _under(key, RESUME_MAY_ADD))
        and not _added_as_before(key, old, new)
    ]
    if refused:

        def show(value: Any) -> str:
            return "<absent>" if value is MISSING else repr(value)

        lines = "\n".join(
            f"  {key}: saved {show(old)}, requested {show(new)}"
            + (f" ({CHANGED_DEFAULTS[key]})" if old is MISSING and key in CHANGED_DEFAULTS else "")
            for key, old, new in refused
        )
        raise CheckpointError(
            f"cannot resume {source}: the requested config differs from the saved run's in "
            f"settings a resume may not change:\n{lines}\nResume restores the saved config; "
            f"drop these overrides, or start a new run (without resume=) to use them. Settings "
            f"that may change on resume: {', '.join(RESUME_MAY_CHANGE)}, and additions under "
            f"{', '.join(RESUME_MAY_ADD)}."
        )
    return differences
