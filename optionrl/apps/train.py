"""``optionrl-train``: train PPOC / option-critic / PPO from Hydra configs (``conf/train.yaml``).

Examples::

    optionrl-train                                    # PPOC on Pendulum-v1
    optionrl-train experiment=four_rooms_oc           # a preset
    optionrl-train -m algo.lr=1e-4,3e-4 seed=0,1,2    # a sweep (multirun)
    optionrl-train resume=outputs/<date>/<time>/checkpoints/last.pt
    optionrl-train -m experiment=snake_ppoc seed=0,1,2 run_dir=runs/study resume=auto
    optionrl-train experiment=mujoco_ppoc env.factory.env_name=HalfCheetah-v5 \
        +env.factory.forward_reward_weight=-1 init.checkpoint=runs/forward/checkpoints/last.pt

Everything the run writes, Hydra's own ``.hydra/`` and ``train.log`` included, goes under
``run_dir`` (in a sweep: ``run_dir/<what the sweep varies>``, :mod:`optionrl.apps.sweep`).
Resuming restores the saved config (:mod:`optionrl.apps.resume`); ``init.checkpoint`` starts a
new run from another run's weights
(:meth:`~optionrl.train.trainer.Trainer.warm_start`); SIGTERM or Ctrl-C ends the run with a
checkpoint.
"""

from __future__ import annotations

import logging
import random
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

from optionrl.apps.checks import ensure_writable_dir
from optionrl.apps.experiment import build_experiment
from optionrl.apps.options import with_option_count
from optionrl.apps.resume import check_resume_config, checkpoint_to_resume, merge_overrides
from optionrl.apps.run_dir import RunDirLock, check_fresh_run_dir
from optionrl.apps.schema import ConfigError, check_budget, check_ranges, register_schemas
from optionrl.apps.trust import check_trusted_config, check_trusted_overrides, config_targets
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.checkpointing import CHECKPOINT_SECTIONS, WARM_START_SECTIONS, RunAborted
from optionrl.train.loggers import make_logger
from optionrl.train.signals import STOP_SIGNALS

CONFIG_MODULE = "optionrl.conf"
register_schemas()
log = logging.getLogger(__name__)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - third-party code draws from the global generator
    torch.manual_seed(seed)


def compose_config(overrides: Sequence[str], config_name: str = "train") -> DictConfig:
    """The app's config with command-line style ``overrides``, for scripts and notebooks (and
    inside a running app, where Hydra is already initialised)."""
    if GlobalHydra.instance().is_initialized():
        return compose(config_name, overrides=list(overrides))
    with initialize_config_module(config_module=CONFIG_MODULE, version_base="1.3"):
        return compose(config_name, overrides=list(overrides))


def output_dir(cfg: DictConfig) -> Path:
    """Where this run writes: Hydra's output dir inside the app (``run_dir``, or in a sweep
    ``run_dir/<job overrides>``), else ``cfg.run_dir``."""
    if HydraConfig.initialized():
        return Path(HydraConfig.get().runtime.output_dir)
    return Path(cfg.run_dir)


def reconcile_resume(
    cfg: DictConfig, overrides: Sequence[str] | None, state: dict, source: Path
) -> tuple[DictConfig, list[str] | None]:
    """The config (and overrides) of a resumed run: the saved run's overrides with
    ``overrides`` on top, recomposed, and checked against the saved config (refused where a
    resume may not change). Without both lists (a caller that passed a composed config only, or
    a checkpoint migrated from format 1) ``cfg`` itself is checked.

    What comes from the file is checked before it is used (:mod:`optionrl.apps.trust`): the
    saved config and overrides, then the config they compose. Callables that ``cfg`` (this
    invocation's own config) names are trusted, as are ``cfg.trusted_targets``."""
    saved_overrides = state.get("overrides")
    trusting = bool(cfg.trust_checkpoint)
    trusted = config_targets(OmegaConf.to_container(cfg, resolve=True)) | set(cfg.trusted_targets)
    check_trusted_config(
        state["config"], source, trusted_targets=trusted, trust_checkpoint=trusting
    )
    if saved_overrides is not None and overrides is not None:
        if not trusting:
            check_trusted_overrides(saved_overrides, source)
        overrides = merge_overrides(saved_overrides, overrides)
        cfg = with_option_count(compose_config(overrides))
        if not trusting:
            check_trusted_config(
                OmegaConf.to_container(cfg, resolve=True),
                source,
                trusted_targets=trusted,
                what="the config its saved overrides compose",
            )
    check_resume_config(state["config"], OmegaConf.to_container(cfg, resolve=True), source)
    return cfg, overrides


def run(cfg: DictConfig, overrides: Sequence[str] | None = None) -> dict[str, float]:
    """Build everything from ``cfg``, optionally resume, train; return the last metrics.

    ``overrides`` are the command-line overrides that composed ``cfg`` (the app passes them);
    they are saved in the checkpoints, and on resume they are applied on top of the saved run's.
    The run holds its run_dir's lock throughout (:mod:`optionrl.apps.run_dir`): a second run
    there is refused, and so is a fresh run where a run's checkpoint already is.
    """
    check_ranges(cfg)
    cfg = with_option_count(cfg)
    run_dir = ensure_writable_dir(output_dir(cfg), "run_dir")
    with RunDirLock.acquire(run_dir):
        check_fresh_run_dir(run_dir, cfg.resume)
        return _run(cfg, overrides, run_dir)


def _run(cfg: DictConfig, overrides: Sequence[str] | None, run_dir: Path) -> dict[str, float]:
    """:func:`run` in a checked ``run_dir`` that this process holds."""
    resume_from = checkpoint_to_resume(cfg.resume, run_dir)
    state = load_checkpoint(resume_from, CHECKPOINT_SECTIONS) if resume_from else None
    if state is not None:
        cfg, overrides = reconcile_resume(cfg, overrides, state, resume_from)
    check_budget(cfg)
    init_from, source = None, OmegaConf.select(cfg, "init.checkpoint")
    if source and state is None:
        init_from = load_checkpoint(source, WARM_START_SECTIONS)
    elif source:
        log.info("resuming %s (the run started from the weights of %s)", resume_from, source)
    with open_dict(cfg):
        cfg.run_dir = str(run_dir)
    torch.set_num_threads(int(cfg.torch_threads))
    seed_everything(int(cfg.seed))
    experiment = build_experiment(cfg)
    logger_state = None
    if state is not None and state["config"]["logger"]["backend"] == cfg.logger.backend:
        logger_state = state.get("logger")
    logger = make_logger(cfg.logger, run_dir, logger_state)
    trainer = experiment.trainer(
        run_dir,
        logger=logger,
        config=OmegaConf.to_container(cfg, resolve=True),
        overrides=None if overrides is None else list(overrides),
    )
    try:
        if state is not None:
            trainer.load_state_dict(state, source=resume_from)
        elif init_from is not None:
            trainer.warm_start(init_from, source, task_state=not cfg.init.fresh_task_state)
        return trainer.train()
    finally:
        experiment.close()
        if logger is not None:
            logger.close()  # flushes; ends a wandb run (its summary is written then)


@hydra.main(config_path="pkg://optionrl.conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the last episode return (for sweepers that optimise it).

    Exit codes: 1 for bad input and for a run that ended early by a fault
    (:class:`~optionrl.train.checkpointing.RunAborted`), ``128 + signum`` after a stop signal (also
    when a second one stopped the run at once, and 130 for a Ctrl-C while the run is being
    built); each with its message and no traceback. Once a stopped run has returned, further
    stop signals are logged as the same stop and otherwise ignored: the checkpoint is written
    and the process is on its way out."""
    try:
        metrics = run(cfg, overrides=list(HydraConfig.get().overrides.task))
    except (ConfigError, CheckpointError) as err:  # bad input: the message says it all
        log.error("%s", err)
        sys.exit(1)
    except RunAborted as err:  # the message says what is lost and how to continue
        log.error("%s", err)
        sys.exit(err.exit_code)
    except KeyboardInterrupt:  # Ctrl-C outside the trainer's graceful stop (while building)
        log.error(
            "interrupted before training started or after it ended; any checkpoint in %s is "
            "intact (re-run the command with resume=auto to continue)",
            output_dir(cfg),
        )
        sys.exit(128 + signal.SIGINT)
    if "stopped_by_signal" in metrics:
        # the run has stopped and its checkpoint is written: a repeated Ctrl-C (or a signal to
        # the process group) arriving now is the same stop, not a traceback in the last line
        for signum in STOP_SIGNALS:
            signal.signal(signum, _same_stop)
    print(where_the_run_went(output_dir(cfg)))
    if "stopped_by_signal" in metrics:
        sys.exit(128 + int(metrics["stopped_by_signal"]))
    return float(metrics.get("eval/episode_return", metrics.get("episode_return", float("nan"))))


def _same_stop(signum: int, frame: object) -> None:
    """A stop signal after the stopped run returned: logged, otherwise ignored."""
    log.warning(
        "%s after the run stopped: taken as the same stop (the checkpoint is written)",
        signal.Signals(signum).name,
    )


def where_the_run_went(run_dir: Path) -> str:
    """The app's last line: where the run is, and how to continue or evaluate it (a path that
    holds ``=`` or ``,``, as a sweep job's does, quoted for Hydra)."""
    checkpoint = str(run_dir / "checkpoints" / "last.pt")
    value = f"'{checkpoint}'" if set("=,") & set(checkpoint) else checkpoint
    return (
        f"optionrl-train: the run is in {run_dir}; continue it by re-running the same command "
        f'with resume=auto; evaluate it with: optionrl-eval "checkpoint={value}"'
    )


if __name__ == "__main__":
    main()
