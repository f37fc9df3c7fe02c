"""The schema of ``optionrl-train``'s config: types checked at compose time, ranges before work.

The dataclasses below are stored in Hydra's ConfigStore as ``train_schema`` and are the first
entry of ``conf/train.yaml``'s defaults list, so every value from a YAML file or the command
line is type-checked while Hydra composes the config (``algo.lr=abc`` fails with Hydra's
"Error merging override algo.lr=abc ... full_key: algo.lr", before anything is built). Hydra
checks no ranges; :func:`check_ranges` does, naming the key, and the apps call it before they
build an env. ``env``, ``stage``, ``algo.loss`` and ``logger.kwargs`` stay free-form: they are
passed to user-supplied ``_target_`` factories, which check their own arguments.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from optionrl.modules.networks import DEFAULT_HIDDEN
from optionrl.objectives.value import DEFAULT_GAMMA
from optionrl.train.collectors import BACKENDS
from optionrl.train.settings import OPTIMIZERS, OptimizerSettings


class ConfigError(ValueError):
    """A config value is out of range or inconsistent; the message names the key."""


@dataclass
class CollectorConfig:
    frames_per_batch: int = 2048
    reset_at_each_iter: bool = False
    backend: str = "single"
    workers: int = 2
    ray_address: str | None = None  # backend=ray: null (a local instance), auto, host:port
    overlap: bool = False  # backend=multi|ray: collect the next batch while learning this one


@dataclass
class CheckpointConfig:
    every: int = 10
    keep_every: int | None = None


@dataclass
class EvalConfig:
    every: int = 10
    episodes: int = 4
    max_steps: int = 1000


@dataclass
class InitConfig:
    checkpoint: str | None = None  # start a fresh run from this run's weights (transfer)
    fresh_task_state: bool = False  # true: not the source's normalisation / curriculum state


@dataclass
class LoggerConfig:
    backend: str = "csv"
    experiment_name: str = "optionrl"
    kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass
class OptimizerConfig:
    """``algo.optimizer``: the torch optimiser over the algorithm's param groups, each at its own
    learning rate (``lr``, ``critic_lr``, ``termination_lr``). A null hyperparameter is the named
    optimiser's torch default; one the optimiser does not take is refused
    (:class:`~optionrl.train.settings.OptimizerSettings`)."""

    name: str = "adam"  # adam | adamw | sgd; adam at torch's defaults: every run's until now
    betas: list[float] | None = None  # adam, adamw: [beta1, beta2]; null: [0.9, 0.999]
    eps: float | None = None  # adam, adamw: added to the denominator; null: 1e-8
    weight_decay: float | None = None  # null: 0 (adam, sgd), 0.01 (adamw: decoupled)
    momentum: float | None = None  # sgd: heavy-ball momentum; null: 0 (plain SGD)


@dataclass
class AlgoConfig:
    """Keys every algorithm preset sets (the schema of flat ``algo=ppo``: no option keys)."""

    name: str = "ppo"
    hidden: list[int] = field(default_factory=lambda: list(DEFAULT_HIDDEN))
    distribution: str = "tanh_normal"
    lr: float = 3.0e-4
    critic_lr: float | None = None
    gamma: float = DEFAULT_GAMMA  # the discount; its one default, optionrl/objectives/value.py
    lmbda: float = 0.95
    epochs: int = 10
    minibatch_size: int | None = 256
    max_grad_norm: float | None = 0.5
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    loss: Any = None
    # {loss coefficient: {start, end, frames}}: linear in frames (optionrl/train/coefficients.py)
    coefficient_schedule: Any = None


@dataclass
class OptionAlgoConfig(AlgoConfig):
    """:class:`AlgoConfig` plus the option machinery (``algo=ppoc``, ``oc``, ...)."""

    name: str = "ppoc"
    n_options: int | None = None  # None: one per env.option_features, else DEFAULT_N_OPTIONS
    parameterisation: str = "shared"
    option_policy: str = "softmax"
    epsilon: float = 0.05
    interest: bool = False  # interest-weighted policy over options (algo=ioc, ioc_oc)
    # cost c charged at each termination inside the return (Harb et al. 2018); null: none
    deliberation_cost: float | None = None
    termination_lr: float | None = None  # the termination head's own learning rate; null: lr
    diversity_bonus: float | None = None  # DEOC's eta D(s') added to the reward; null: none


@dataclass
class TrainConfig:
    seed: int = 0
    torch_threads: int = 1
    compile: bool = False
    total_frames: int = 100_000
    max_iterations: int | None = None
    max_minutes: float | None = None
    stop_when: str | None = None
    run_dir: str = "outputs"
    resume: str | None = None
    init: InitConfig = field(default_factory=InitConfig)
    trusted_targets: list[str] = field(default_factory=list)  # optionrl/apps/trust.py
    trust_checkpoint: bool = False  # build a file's config unchecked (one you made yourself)
    progress_bar: bool = True
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    algo: Any = None  # typed by the preset: algo/_flat_schema or algo/_option_schema
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    env: Any = None
    stage: Any = None


def with_algo_defaults(algo: Mapping[str, Any], options: bool) -> dict[str, Any]:
    """``algo`` (a plain dict) with every key of its schema (:class:`OptionAlgoConfig` if
    ``options``, else :class:`AlgoConfig`) that it lacks set to the schema's default: the one
    place an algo default lives, for the configs composed today (which hold every key) and for
    those saved by runs from before a key existed (which are read as that default)."""
    schema = OptionAlgoConfig() if options else AlgoConfig()
    return {**dataclasses.asdict(schema), **algo}


def register_schemas() -> None:
    """Store :class:`TrainConfig` as ``train_schema`` (``conf/train.yaml`` builds on it) and the
    two algorithm schemas as ``algo/_flat_schema`` and ``algo/_option_schema``, which each
    ``conf/algo`` preset names first in its defaults list: a key the algorithm does not read
    (``algo=ppo algo.n_options=2``) is then refused at compose time."""
    store = ConfigStore.instance()
    store.store(name="train_schema", node=TrainConfig)
    store.store(group="algo", name="_flat_schema", node=AlgoConfig)
    store.store(group="algo", name="_option_schema", node=OptionAlgoConfig)


# ---------------------------------------------------------------------------- ranges
def _at_least(low: float) -> Callable[[Any], bool]:
    return lambda v: v >= low


def _positive(v: Any) -> bool:
    return v > 0 and math.isfinite(v)


def _unit(v: Any) -> bool:
    return 0.0 <= v <= 1.0


def _betas(v: Any) -> bool:
    return len(v) == 2 and all(0.0 <= b < 1.0 for b in v)


def _ray_address(v: Any) -> bool:
    return v == "auto" or v.startswith("ray://") or v.rpartition(":")[2].isdigit()


#: ``key: (rule, what the rule says)``; None passes where the schema allows it.
RANGES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "seed": (_at_least(0), "an integer >= 0"),
    "torch_threads": (_at_least(1), ">= 1"),
    "total_frames": (_at_least(1), ">= 1"),
    "max_iterations": (_at_least(1), ">= 1 or null (no limit)"),
    "max_minutes": (_positive, "> 0 or null (no limit)"),
    "collector.frames_per_batch": (_at_least(1), ">= 1"),
    "collector.backend": (lambda v: v in BACKENDS, f"one of {', '.join(BACKENDS)}"),
    "collector.workers": (_at_least(1), ">= 1 (processes of collector.backend=multi|ray)"),
    "collector.ray_address": (
        _ray_address,
        "null (start a local Ray instance), auto, host:port or ray://host:port",
    ),
    "checkpoint.every": (_at_least(1), ">= 1 (iterations)"),
    "checkpoint.keep_every": (_at_least(1), ">= 1 or null (keep only last.pt)"),
    "eval.every": (_at_least(0), ">= 0 (0 disables evaluation)"),
    "eval.episodes": (_at_least(1), ">= 1"),
    "eval.max_steps": (_at_least(1), ">= 1"),
    "algo.lr": (_positive, "a finite number > 0"),
    "algo.critic_lr": (_positive, "a finite number > 0 or null (= algo.lr)"),
    "algo.gamma": (_unit, "in [0, 1]"),
    "algo.lmbda": (_unit, "in [0, 1]"),
    "algo.epochs": (_at_least(1), ">= 1"),
    "algo.minibatch_size": (_at_least(1), ">= 1 or null (the whole batch)"),
    "algo.max_grad_norm": (_positive, "a finite number > 0 or null (no clipping)"),
    "algo.optimizer.name": (lambda v: v in OPTIMIZERS, f"one of {', '.join(OPTIMIZERS)}"),
    "algo.optimizer.betas": (_betas, "two numbers in [0, 1) or null (torch's default)"),
    "algo.optimizer.eps": (_positive, "a finite number > 0 or null (torch's default)"),
    "algo.optimizer.weight_decay": (_at_least(0.0), ">= 0 or null (torch's default)"),
    "algo.optimizer.momentum": (_at_least(0.0), ">= 0 or null (torch's default: 0)"),
    "algo.n_options": (_at_least(1), ">= 1"),
    "algo.epsilon": (_unit, "in [0, 1]"),
    "algo.deliberation_cost": (_at_least(0.0), ">= 0 or null (no deliberation cost)"),
    "algo.termination_lr": (_positive, "a finite number > 0 or null (= algo.lr)"),
    "algo.diversity_bonus": (_at_least(0.0), ">= 0 or null (no diversity bonus)"),
}


def check_ranges(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` naming the first key of :data:`RANGES` (or a hidden width) whose
    value is out of range (NaN is out of every range), or an ``algo.optimizer`` hyperparameter
    its optimiser does not take (:func:`optimizer_settings`)."""
    for key, (rule, expected) in RANGES.items():
        value = OmegaConf.select(cfg, key)
        if value is None:
            continue
        if (isinstance(value, float) and math.isnan(value)) or not rule(value):
            raise ConfigError(f"{key} must be {expected}, got {value!r}")
    optimizer_settings(cfg)
    hidden = list(OmegaConf.select(cfg, "algo.hidden") or [])
    if not hidden or any(width < 1 for width in hidden):
        raise ConfigError(
            f"algo.hidden must list layer widths >= 1 (e.g. [64, 64]), got {hidden!r}"
        )


def optimizer_settings(cfg: DictConfig) -> OptimizerSettings:
    """The learner's optimiser of ``algo.optimizer``, or :class:`ConfigError` naming the key
    (an unknown name, a hyperparameter the named optimiser does not take); without the key (a
    checkpoint's config from before it existed), the default: Adam at torch's defaults."""
    section = OmegaConf.select(cfg, "algo.optimizer")
    values = {} if section is None else OmegaConf.to_container(section, resolve=True)
    try:
        return OptimizerSettings(**values)
    except ValueError as err:  # (its message names the key)
        raise ConfigError(str(err)) from err


def check_budget(cfg: DictConfig) -> None:
    """``total_frames`` must hold one batch (``collector.frames_per_batch``); checked on the
    run's final config (on ``resume=``, the saved batch size), before anything is built."""
    total, batch = cfg.total_frames, cfg.collector.frames_per_batch
    if total < batch:
        raise ConfigError(
            f"total_frames={total} is smaller than collector.frames_per_batch={batch}: the run "
            f"would not collect one batch; raise total_frames to at least {batch} or lower "
            "collector.frames_per_batch"
        )
