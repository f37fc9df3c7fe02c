"""A sweep job's folder: named after the overrides the sweep varies, keys shortened.

``optionrl-train -m env=gym env.factory.env_name=CartPole-v1 algo.n_options=2,4 seed=0,1
run_dir=runs/study`` writes its four jobs to ``runs/study/n_options=2,seed=0``, ...: the
overrides every job shares are the study's, not the job's, and each key is shortened to its last
component (``algo.n_options`` -> ``n_options``), or to as many trailing components as tell it
apart from the sweep's other keys (``algo.hidden`` and ``algo.critic.hidden`` ->
``algo.hidden``, ``critic.hidden``).

The name is a function of the job's own overrides and of which keys the sweep varies, so
re-issuing the same sweep (with ``resume=auto`` and, say, a larger ``total_frames``) finds each
job's checkpoint again. To re-run part of a sweep into the same folders, keep its swept keys
sweeps, e.g. ``seed=choice(2)`` (a sweep of one value) rather than ``seed=2``.

How it is wired (``conf/train.yaml``): ``hydra.sweep.subdir`` is ``${optionrl_sweep_subdir:...}``
(:func:`job_dirname` over the job's ``hydra.overrides.task``, leaving out
``hydra.job.config.override_dirname.exclude_keys``, Hydra's own knob for this). A job's config
is composed from its expanded overrides alone (``seed=1``, not ``seed=0,1``), so which keys the
sweep varies is read once from the sweep's own config, by :func:`exclude_unswept_keys` at the
start of the multirun (``RunDirCallback``), and reaches every job as a Hydra override that adds
the keys the sweep holds fixed to ``exclude_keys``: Hydra passes the sweep's Hydra overrides on to
each job's config, whatever the launcher. (Without that step, a job's name holds all of its
overrides: longer, still deterministic and unique.)
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable, Sequence

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from omegaconf import DictConfig, OmegaConf, read_write

from optionrl.apps.schema import ConfigError

#: The resolver conf/train.yaml names a sweep job's folder by.
SUBDIR_RESOLVER = "optionrl_sweep_subdir"
#: The Hydra key whose list a job's folder name leaves out.
EXCLUDE_KEYS = "hydra.job.config.override_dirname.exclude_keys"
#: Longest readable folder name; a longer one is cut and given a hash suffix.
MAX_NAME = 96
#: Characters a readable folder name may hold (no path separator, space or quote).
SAFE_CHARS = r"A-Za-z0-9_.,=+\-\[\]@~"
_HASH_CHARS = 8


def _parse(overrides: Iterable[str]) -> list[Override]:
    return OverridesParser.create().parse_overrides([str(o) for o in overrides])


def _short_keys(keys: Sequence[str]) -> list[str]:
    """Each key's shortest run of trailing components (split at ``.`` and ``/``) that no other
    key of ``keys`` ends with; the whole key if none is."""
    parts = [re.split(r"[./]", key) for key in keys]
    short = []
    for i, own in enumerate(parts):
        others = [p for j, p in enumerate(parts) if j != i]
        n = next(
            (n for n in range(1, len(own)) if all(p[-n:] != own[-n:] for p in others)),
            len(own),
        )
        short.append(".".join(own[-n:]))
    return short


def job_dirname(overrides: Sequence[str], exclude_keys: Sequence[str] = ()) -> str:
    """The folder name of a sweep job with these (expanded) ``overrides``: ``short_key=value``
    for each override whose key is not in ``exclude_keys``, sorted, joined by ``,`` (``+`` and
    ``++`` dropped, ``~`` kept for a deletion). Keys are shortened by :func:`_short_keys`. A
    name that would be longer than :data:`MAX_NAME`, hold a character outside
    :data:`SAFE_CHARS` (``/``, a space, a quote) or name two overrides alike is cut to its safe
    readable part and ends in ``-`` and 8 hex digits of a SHA-256 of the overrides it names, so
    jobs that differ in any named value get different folders. No override named: ``""`` (the
    job writes to the sweep's ``run_dir`` itself)."""
    excluded = {str(k) for k in exclude_keys}
    named = [o for o in _parse(overrides) if o.key_or_group not in excluded]
    shorts = _short_keys([o.key_or_group for o in named])
    items = []
    for override, short in zip(named, shorts, strict=True):
        line = override.input_line
        value = line.split("=", 1)[1] if "=" in line else None
        key = f"~{short}" if override.is_delete() else short
        items.append(key if value is None else f"{key}={value}")
    name = ",".join(sorted(items))
    readable = re.sub(f"[^{SAFE_CHARS}]", "_", name)
    if len(name) <= MAX_NAME and readable == name and len(set(shorts)) == len(shorts):
        return name
    digest = hashlib.sha256("\n".join(sorted(o.input_line for o in named)).encode()).hexdigest()
    return f"{readable[: MAX_NAME - _HASH_CHARS - 1]}-{digest[:_HASH_CHARS]}"


def swept_keys(overrides: Sequence[str]) -> set[str]:
    """The keys that ``overrides`` (a sweep's command line, in order) sweep: a key's last
    override decides, as in Hydra's basic sweeper (``seed=0,1 seed=2`` sweeps nothing)."""
    last = {o.key_or_group: o for o in _parse(overrides)}
    return {key for key, override in last.items() if override.is_sweep_override()}


def exclude_unswept_keys(config: DictConfig) -> None:
    """At the start of a multirun, on the sweep's own config: add to :data:`EXCLUDE_KEYS` the
    keys of ``hydra.overrides.task`` (and ``hydra.sweeper.params``) that the sweep does not
    vary, as a Hydra override that every job's config composes with, so each job's folder
    names only what the sweep varies. Raises :class:`ConfigError` naming the key if the sweep
    varies a key that folder names leave out (one a resume may change, or ``init.checkpoint``):
    its jobs would share one folder."""
    params = config.hydra.sweeper.get("params") or {}
    overrides = [*(f"{k}={v}" for k, v in params.items()), *config.hydra.overrides.task]
    excluded = [str(k) for k in OmegaConf.select(config, EXCLUDE_KEYS)]
    swept = swept_keys(overrides)
    shared = sorted(swept & set(excluded))
    if shared:
        raise ConfigError(
            f"{', '.join(shared)} varies across this sweep, but job folder names leave it out "
            f"({EXCLUDE_KEYS}: the keys a re-issued sweep may change and still find its jobs, "
            "optionrl/apps/resume.py), so its jobs would share one folder. Run one sweep per "
            "value, each with its own run_dir."
        )
    fixed = sorted({o.key_or_group for o in _parse(overrides)} - swept - set(excluded))
    if fixed:
        keys = ",".join(f"'{key}'" for key in [*excluded, *fixed])
        with read_write(config.hydra.overrides):
            config.hydra.overrides.hydra.append(f"{EXCLUDE_KEYS}=[{keys}]")


OmegaConf.register_new_resolver(SUBDIR_RESOLVER, job_dirname, replace=True, use_cache=False)
