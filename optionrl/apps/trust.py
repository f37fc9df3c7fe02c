"""What a file may make optionrl build: an allowlist of the callables a saved config may name.

A checkpoint carries the config of its run (YAML text) and the command-line overrides that
composed it; ``optionrl-eval``, ``resume=`` and :func:`~optionrl.apps.experiment.load_policy`
build envs, transforms and losses from them through Hydra's ``instantiate``, which calls the
``_target_`` of every node. Left unchecked, an edited checkpoint could name any importable
callable (``pathlib.Path.touch``, ``builtins.open``, ``torch.load``) and have it run. So every
config read from a file is walked, before anything is built, by :func:`check_trusted_config`:

* each ``_target_``, at any depth (nested factory arguments, ``_args_`` lists, ``_partial_``
  nodes), must be in :data:`TRUSTED_TARGETS` (the callables optionrl's own configs instantiate,
  and the TorchRL constructors a run's ``env.transforms`` may use) or in the caller's
  ``trusted_targets``;
* no string may hold an interpolation (``${...}``): a saved config is stored resolved, so one
  there was put in by hand, and a resolver (``oc.decode``) could turn it into new nodes;
* a Gymnasium id may not name a module to import (``GymEnv``'s ``env_name: "module:Env-v0"``
  imports ``module``).

Saved overrides (:func:`check_trusted_overrides`) may not set Hydra's own keys (``hydra.*``, a
search path that would bring config files from elsewhere) or hold interpolations; the config they
compose is then walked like any other. A refusal names every offending key path and callable and
says how to trust a file you made yourself: ``trusted_targets=[pkg.make_env]`` (just those
callables), or ``trust_checkpoint=true`` (the whole file, with a warning). Both are settings of
one invocation: a checkpoint's own copy of them is never read.

What the user composes on the command line and in config files is theirs and is not checked:
the trust boundary is the file someone else may have written (docs/training.md, "What optionrl
trusts").
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from optionrl.train.checkpoint import CheckpointError

log = logging.getLogger(__name__)

#: Callables a config read from a file may name as ``_target_``: those the configs under
#: ``conf/`` instantiate (tests/test_trust.py checks that each of them is here), the env
#: constructors of TorchRL's Gymnasium and dm_control wrappers, and TorchRL transforms that
#: only compute (no file, process or network access) for ``env.transforms``.
TRUSTED_TARGETS: frozenset[str] = frozenset(
    {
        # losses (algo.loss)
        "optionrl.objectives.PPOCLoss",
        "optionrl.objectives.OptionCriticLoss",
        "optionrl.objectives.DACLoss",
        "optionrl.objectives.MOCLoss",
        "optionrl.objectives.InterestPPOCLoss",
        "optionrl.objectives.InterestOptionCriticLoss",
        "torchrl.objectives.ClipPPOLoss",
        # env factories (env.factory)
        "optionrl_envs.four_rooms.FourRoomsEnv",
        "optionrl_envs.tasks.snake_goal.make_snake_goal_env",
        "torchrl.envs.GymEnv",
        "torchrl.envs.DMControlEnv",
        # evaluation scenarios (conf/scenario)
        "optionrl_envs.tasks.evaluation.FixedGoals",
        "optionrl_envs.tasks.evaluation.HeldoutPhysics",
        "optionrl_envs.tasks.evaluation.MovingTarget",
        # TorchRL transforms (env.transforms)
        *(
            f"torchrl.envs.{name}"
            for name in (
                "CatFrames",
                "CatTensors",
                "ClipTransform",
                "DoubleToFloat",
                "DTypeCastTransform",
                "ExcludeTransform",
                "FlattenObservation",
                "FrameSkipTransform",
                "InitTracker",
                "ObservationNorm",
                "PermuteTransform",
                "RenameTransform",
                "RewardClipping",
                "RewardScaling",
                "RewardSum",
                "SelectTransform",
                "SignTransform",
                "SqueezeTransform",
                "StepCounter",
                "UnsqueezeTransform",
            )
        ),
    }
)
#: Env constructors whose ``env_name`` is a Gymnasium id, which may name a module to import.
GYMNASIUM_ID_TARGETS = frozenset({"torchrl.envs.GymEnv"})
#: Override keys a saved command line may not set: Hydra's own (its search path, launcher...).
HYDRA_PREFIXES = ("hydra.", "hydra/")


class UntrustedConfigError(CheckpointError):
    """A config read from a file names a callable optionrl does not trust (or an interpolation);
    nothing was built. The message lists each key path."""


def _problems(node: Any, trusted: frozenset[str], path: str = "") -> Iterator[str]:
    """``"<key path>: <what is wrong>"`` for every untrusted entry under ``node``."""
    where = path or "<root>"
    if isinstance(node, str):
        if "${" in node:
            yield f"{where}: an interpolation {node!r} (a saved config is stored resolved)"
        return
    if isinstance(node, Mapping):
        target = node.get("_target_")
        named = isinstance(target, str)
        if "_target_" in node and not (named and target in trusted):
            yield f"{path + '.' if path else ''}_target_: {target!r} is not a trusted callable"
        if named and target in GYMNASIUM_ID_TARGETS and ":" in str(node.get("env_name", "")):
            yield (
                f"{path + '.' if path else ''}env_name: {node['env_name']!r} names a module for "
                "Gymnasium to import"
            )
        for key, value in node.items():
            if key != "_target_":
                yield from _problems(value, trusted, f"{path}.{key}" if path else str(key))
    elif isinstance(node, Sequence):
        for i, value in enumerate(node):
            yield from _problems(value, trusted, f"{path}.{i}" if path else str(i))


def _refuse(source: str | Path, what: str, problems: list[str]) -> UntrustedConfigError:
    lines = "\n".join(f"  {p}" for p in problems)
    return UntrustedConfigError(
        f"{source}: {what} names what optionrl does not build from a file, since building it "
        f"would run code the file chose:\n{lines}\nNothing was built. A saved config may name "
        "only the callables optionrl's own configs use (optionrl.apps.trust.TRUSTED_TARGETS). If "
        "you made this file yourself, name the callables you trust, e.g. "
        "trusted_targets=[mypkg.make_env], or trust the whole file with trust_checkpoint=true."
    )


def check_trusted_config(
    config: Mapping[str, Any],
    source: str | Path,
    *,
    trusted_targets: Iterable[str] = (),
    trust_checkpoint: bool = False,
    what: str = "its config",
) -> None:
    """Raise :class:`UntrustedConfigError` listing every entry of ``config`` (a plain, resolved
    mapping read from ``source``) that names a callable outside :data:`TRUSTED_TARGETS` and
    ``trusted_targets``, holds an interpolation, or has Gymnasium import a module; nothing when
    ``trust_checkpoint`` (a warning then)."""
    if trust_checkpoint:
        log.warning(
            "trust_checkpoint=true: building %s's config unchecked; it can run any callable it "
            "names",
            source,
        )
        return
    problems = list(_problems(config, TRUSTED_TARGETS | frozenset(trusted_targets)))
    if problems:
        raise _refuse(source, what, problems)


def check_trusted_overrides(overrides: Sequence[str], source: str | Path) -> None:
    """Raise :class:`UntrustedConfigError` if saved ``overrides`` set a Hydra key or hold an
    interpolation (the config they compose is checked by :func:`check_trusted_config`)."""
    problems = [
        f"{o!r}: sets Hydra's own configuration"
        for o in overrides
        if o.split("=", 1)[0].lstrip("+~").startswith(HYDRA_PREFIXES)
    ] + [f"{o!r}: an interpolation" for o in overrides if "${" in o]
    if problems:
        raise _refuse(source, "its saved command-line overrides", problems)


def config_targets(config: Any) -> set[str]:
    """Every ``_target_`` string under ``config`` (a plain mapping): what a config the user
    composed names, and so trusts, when a resume recomposes it with a file's overrides."""
    if isinstance(config, Mapping):
        found = {config["_target_"]} if isinstance(config.get("_target_"), str) else set()
        return found.union(*(config_targets(v) for v in config.values()))
    if isinstance(config, Sequence) and not isinstance(config, str):
        return set().union(*(config_targets(v) for v in config))
    return set()
