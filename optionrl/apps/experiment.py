"""One experiment spine: a composed config -> env, eval env, algorithm, schedule, loop settings.

:func:`build_experiment` is the only place that turns a training config into objects, for both
apps and the examples; :func:`load_policy` rebuilds a checkpoint's policy the same way.

The option table (:class:`~optionrl.apps.options.OptionTable`) is built once here and handed to
the algorithm, the schedule and the checkpoint's compatibility record.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.envs import EnvBase

from optionrl.apps.algorithms import (
    Algorithm,
    check_env_matches,
    check_policy_on_env,
)
from optionrl.apps.builders import build_algorithm, build_env, build_schedule, compat_signature
from optionrl.apps.options import OptionTable
from optionrl.apps.schema import optimizer_settings
from optionrl.apps.trust import check_trusted_config
from optionrl.stages import StageSchedule
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.settings import TrainSettings
from optionrl.train.task_hooks import restore_task_state
from optionrl.train.trainer import Trainer

#: The eval env's seed is the run's seed plus this (its episodes differ from training's).
EVAL_SEED_OFFSET = 10_000
#: Checkpoint sections needed to rebuild a policy (:func:`load_policy`).
CHECKPOINT_POLICY_SECTIONS = ("model", "config", "compat", "schedule", "env_task_state")
#: ``TrainSettings`` field -> config key.
SETTINGS_KEYS = {
    "total_frames": "total_frames",
    "frames_per_batch": "collector.frames_per_batch",
    "epochs": "algo.epochs",
    "minibatch_size": "algo.minibatch_size",
    "max_grad_norm": "algo.max_grad_norm",
    "reset_at_each_iter": "collector.reset_at_each_iter",
    "max_iterations": "max_iterations",
    "max_minutes": "max_minutes",
    "stop_when": "stop_when",
    "checkpoint_every": "checkpoint.every",
    "keep_every": "checkpoint.keep_every",
    "eval_every": "eval.every",
    "eval_episodes": "eval.episodes",
    "eval_max_steps": "eval.max_steps",
    "progress_bar": "progress_bar",
    "torch_threads": "torch_threads",
    "collector_backend": "collector.backend",
    "collector_workers": "collector.workers",
    "collector_overlap": "collector.overlap",
    "ray_address": "collector.ray_address",
    "compile": "compile",
    "seed": "seed",
}


@dataclass
class Experiment:
    """Everything a training run (or an evaluation) is made of."""

    env: EnvBase
    eval_env: EnvBase | None
    algorithm: Algorithm
    schedule: StageSchedule
    settings: TrainSettings
    options: OptionTable | None
    compat: dict[str, Any]

    def trainer(self, run_dir: str | Path, **kwargs: Any) -> Trainer:
        """A :class:`~optionrl.train.trainer.Trainer` of this experiment's env, eval env,
        algorithm, schedule, settings and compatibility record, writing to ``run_dir``;
        ``kwargs`` (``logger``, ``config``, ``overrides``) go to the trainer."""
        return Trainer(
            self.env,
            self.algorithm,
            self.schedule,
            self.settings,
            run_dir=run_dir,
            eval_env=self.eval_env,
            compat=self.compat,
            **kwargs,
        )

    def close(self) -> None:
        for env in (self.env, self.eval_env):
            if env is not None and not env.is_closed:
                env.close()


def build_worker_env(cfg: DictConfig, n_options: int | None, num_envs: int, seed: int) -> EnvBase:
    """One collector worker's env (``collector.backend=multi``): ``cfg``'s env with
    ``env.num_envs = num_envs``, seeded ``seed``."""
    cfg = cfg.copy()
    with open_dict(cfg):
        cfg.env.num_envs = num_envs
    return build_env(cfg.env, n_options=n_options, seed=seed)


def train_settings(cfg: DictConfig, n_options: int | None = None) -> TrainSettings:
    """The loop settings of ``cfg`` (:data:`SETTINGS_KEYS`, and the optimiser of
    :func:`~optionrl.apps.schema.optimizer_settings`); the collector workers' env factory builds
    ``cfg``'s env with ``n_options`` options."""
    # a key absent from cfg (a checkpoint's config from before the key existed) keeps the
    # TrainSettings default
    absent = object()
    values = {
        name: value
        for name, key in SETTINGS_KEYS.items()
        if (value := OmegaConf.select(cfg, key, default=absent)) is not absent
    }
    return TrainSettings(
        **values,
        eval_seed=int(cfg.seed) + EVAL_SEED_OFFSET,
        optimizer=optimizer_settings(cfg),
        worker_env=functools.partial(build_worker_env, cfg, n_options),
    )


def build_experiment(
    cfg: DictConfig,
    *,
    seed: int | None = None,
    with_eval_env: bool | None = None,
    expected: Mapping[str, Any] | None = None,
) -> Experiment:
    """Build env (seeded ``seed``, default ``cfg.seed``), the eval env (when
    ``with_eval_env``, default: when ``eval.every`` > 0), algorithm, schedule and settings once;
    check the policy on the env before returning. ``expected`` (a checkpoint's ``compat``)
    checks the env's observation and action shapes before the networks are built."""
    seed = int(cfg.seed) if seed is None else seed
    options = OptionTable.from_config(cfg)
    n_options = None if options is None else options.n_options
    settings = train_settings(cfg, n_options)  # (a bad setting is refused before any env)
    env = build_env(cfg.env, n_options=n_options, seed=seed)
    if expected is not None:
        check_env_matches(
            env, expected["observation_shapes"], expected["action_shape"], expected["action_key"]
        )
    eval_env = None
    if cfg.eval.every if with_eval_env is None else with_eval_env:
        eval_env = build_env(cfg.env, n_options=n_options, seed=seed + EVAL_SEED_OFFSET)
    algorithm = build_algorithm(cfg, env, options)
    check_policy_on_env(env, algorithm.policy, cfg.env.get("action_key", "action"))
    return Experiment(
        env=env,
        eval_env=eval_env,
        algorithm=algorithm,
        schedule=build_schedule(cfg, options),
        settings=settings,
        options=options,
        compat=compat_signature(cfg, env, n_options),
    )


def load_policy(
    checkpoint: str | Path,
    env_overrides: Mapping[str, Any] | None = None,
    *,
    seed: int = 0,
    restore_task: bool = True,
    trusted_targets: Iterable[str] = (),
    trust_checkpoint: bool = False,
) -> tuple[Experiment, dict[str, Any]]:
    """``(experiment, checkpoint state)`` of a checkpoint file (:func:`experiment_from_state`)."""
    path = Path(checkpoint)
    state = load_checkpoint(path, CHECKPOINT_POLICY_SECTIONS)
    return experiment_from_state(
        state,
        path,
        env_overrides,
        seed=seed,
        restore_task=restore_task,
        trusted_targets=trusted_targets,
        trust_checkpoint=trust_checkpoint,
    )


def experiment_from_state(
    state: Mapping[str, Any],
    source: str | Path,
    env_overrides: Mapping[str, Any] | None = None,
    *,
    seed: int = 0,
    restore_task: bool = True,
    trusted_targets: Iterable[str] = (),
    trust_checkpoint: bool = False,
) -> tuple[Experiment, dict[str, Any]]:
    """The experiment of a loaded checkpoint (from ``source``): its env config merged with
    ``env_overrides`` (seeded ``seed``), the weights, the stage (and its behaviour overrides)
    and, if ``restore_task``, the env's task state (e.g. the curriculum level). The returned
    state's ``config`` is the merged one.

    The saved config is built only if it names no callable outside
    :data:`~optionrl.apps.trust.TRUSTED_TARGETS` and ``trusted_targets``
    (:func:`~optionrl.apps.trust.check_trusted_config`; ``trust_checkpoint`` skips the check);
    ``env_overrides`` are the caller's own and are not checked."""
    check_trusted_config(
        state["config"], source, trusted_targets=trusted_targets, trust_checkpoint=trust_checkpoint
    )
    cfg = OmegaConf.create(state["config"])
    if env_overrides:
        cfg.env = OmegaConf.merge(cfg.env, env_overrides)
    experiment = build_experiment(cfg, seed=seed, with_eval_env=False, expected=state["compat"])
    try:
        experiment.algorithm.model.load_state_dict(state["model"])
        experiment.schedule.load_state_dict(state["schedule"])
    except (RuntimeError, ValueError, KeyError) as err:
        experiment.close()
        raise CheckpointError(
            f"checkpoint {source}: its weights or stage state do not fit the objects built from "
            f"its own config ({err}); the file is incompatible with this optionrl version"
        ) from err
    if experiment.algorithm.agent is not None:
        experiment.schedule.apply(experiment.algorithm.agent)
    if restore_task:
        restore_task_state(experiment.env, state["env_task_state"])
    experiment.env.set_seed(seed)
    return experiment, {**state, "config": OmegaConf.to_container(cfg, resolve=True)}
