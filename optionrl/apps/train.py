"""``optionrl-train``: train PPOC / option-critic / PPO from Hydra configs (``conf/train.yaml``).

Examples::

    optionrl-train                                    # PPOC on Pendulum-v1
    optionrl-train experiment=four_rooms_oc           # a preset
    optionrl-train -m algo.lr=1e-4,3e-4 seed=0,1,2    # a sweep (multirun)
    optionrl-train resume=outputs/<date>/<time>/checkpoints/last.pt
"""

from __future__ import annotations

import random
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_module
from omegaconf import DictConfig, OmegaConf

from optionrl.apps.builders import (
    build_algorithm,
    build_env,
    build_schedule,
    compat_signature,
    n_options_of,
    train_settings,
)
from optionrl.train.algorithms import check_policy_on_env
from optionrl.train.checkpoint import load_checkpoint
from optionrl.train.loggers import make_logger
from optionrl.train.trainer import CHECKPOINT_SECTIONS, Trainer


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - third-party code draws from the global generator
    torch.manual_seed(seed)


def compose_config(overrides: list[str], config_name: str = "train") -> DictConfig:
    """The app's config with command-line style ``overrides``, for scripts and notebooks."""
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        return compose(config_name, overrides=overrides)


def run(cfg: DictConfig) -> dict[str, float]:
    """Build everything from ``cfg``, optionally resume, train; return the last metrics."""
    torch.set_num_threads(int(cfg.torch_threads))
    seed_everything(int(cfg.seed))
    n_options = n_options_of(cfg)
    env = build_env(cfg.env, n_options=n_options, seed=int(cfg.seed))
    eval_env = None
    if cfg.eval.every:
        eval_env = build_env(cfg.env, n_options=n_options, seed=int(cfg.seed) + 10_000)
    algorithm = build_algorithm(cfg, env)
    check_policy_on_env(env, algorithm.policy, cfg.env.get("action_key", "action"))
    run_dir = Path(cfg.run_dir)
    state = load_checkpoint(cfg.resume, CHECKPOINT_SECTIONS) if cfg.resume else None
    logger = make_logger(cfg.logger, run_dir, state.get("logger") if state else None)
    trainer = Trainer(
        env,
        algorithm,
        build_schedule(cfg),
        train_settings(cfg),
        run_dir=run_dir,
        eval_env=eval_env,
        logger=logger,
        config=OmegaConf.to_container(cfg, resolve=True),
        compat=compat_signature(cfg, env),
    )
    if state is not None:
        trainer.load_state_dict(state, source=cfg.resume)
    try:
        return trainer.train()
    finally:
        for e in (env, eval_env):
            if e is not None and not e.is_closed:
                e.close()


@hydra.main(config_path="pkg://optionrl.conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the last episode return (for sweepers that optimise it)."""
    metrics = run(cfg)
    return float(metrics.get("eval/episode_return", metrics.get("episode_return", float("nan"))))


if __name__ == "__main__":
    main()
