"""Config -> objects for the Hydra apps: environments (via ``_target_``), algorithm, schedule.

The apps are the only place where configs meet code (conf -> apps -> (optionrl, envs));
environments are instantiated from ``env.factory._target_``, so a user's own env plugs in exactly
like Four Rooms or the snake.
"""

from __future__ import annotations

import functools
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import (
    Compose,
    EnvBase,
    ParallelEnv,
    RewardSum,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)

from optionrl.apps.options import OptionTable
from optionrl.apps.schema import ConfigError
from optionrl.stages import StageSchedule
from optionrl.train.algorithms import (
    ALGORITHMS,
    Algorithm,
    build_option_algorithm,
    build_ppo_algorithm,
    env_action_spec,
    observation_shapes,
)
from optionrl.transforms import make_option_transforms

BATCHING = ("native", "serial", "parallel", "single")


def _instantiate_env(factory_cfg: DictConfig) -> EnvBase:
    return instantiate(factory_cfg)


def build_env(env_cfg: DictConfig, *, n_options: int | None, seed: int) -> EnvBase:
    """Base env (batched as configured) + ``transforms`` + StepCounter, RewardSum (+ options)."""
    batching = env_cfg.batching
    if batching in ("serial", "parallel") and not int(env_cfg.num_envs) >= 1:
        raise ConfigError(
            f"env.num_envs must be >= 1 with env.batching={batching}, got {env_cfg.num_envs}; "
            "set the number of envs to step in the batch"
        )
    factory = functools.partial(_instantiate_env, env_cfg.factory)
    if batching == "native" or batching == "single":
        base = factory()
    elif batching == "serial":
        base = SerialEnv(int(env_cfg.num_envs), factory)
    elif batching == "parallel":
        base = ParallelEnv(int(env_cfg.num_envs), factory)
    else:
        raise ValueError(f"env.batching must be one of {BATCHING}, got {batching!r}")
    transforms = [instantiate(t) for t in env_cfg.get("transforms") or []]
    transforms += [StepCounter(), RewardSum()]
    if n_options is not None:
        transforms.append(make_option_transforms(n_options))
    env = TransformedEnv(base, Compose(*transforms))
    env.set_seed(seed)
    return env


def build_algorithm(cfg: DictConfig, env: EnvBase, options: OptionTable | None) -> Algorithm:
    """The configured algorithm on ``options`` (None for flat PPO); ``algo.loss`` is a
    ``_partial_`` loss class."""
    name = cfg.algo.name
    if name not in ALGORITHMS:
        raise ConfigError(f"algo.name must be one of {ALGORITHMS}, got {name!r}")
    algo_cfg = OmegaConf.to_container(cfg.algo, resolve=True)
    loss_factory = instantiate(cfg.algo.loss)
    obs_keys = list(cfg.env.observation_keys)
    action_key = cfg.env.get("action_key", "action")
    if options is None:
        return build_ppo_algorithm(
            algo_cfg, env, loss_factory, observation_keys=obs_keys, action_key=action_key
        )
    algo_cfg["n_options"] = options.n_options
    return build_option_algorithm(
        algo_cfg,
        env,
        loss_factory,
        observation_keys=obs_keys,
        action_key=action_key,
        option_features=None if options.features is None else list(options.features),
        option_feature_key=options.feature_key,
    )


def build_schedule(cfg: DictConfig, options: OptionTable | None) -> StageSchedule:
    """The stage schedule; a stage's ``fixed_option_feature`` is resolved against ``options``."""
    schedule = StageSchedule.from_config(OmegaConf.to_container(cfg.stage.stages, resolve=True))
    if options is not None:
        features = None if options.features is None else list(options.features)
        schedule.resolve(features, options.n_options)
    return schedule


def compat_signature(cfg: DictConfig, env: EnvBase, n_options: int | None) -> dict[str, Any]:
    """Shapes a checkpoint must agree with: observation shapes and the action shape."""
    action_key = cfg.env.get("action_key", "action")
    action = env_action_spec(env, action_key)
    return {
        "observation_shapes": observation_shapes(env, list(cfg.env.observation_keys)),
        "action_shape": tuple(action.shape),
        "action_key": action_key,
        "n_options": n_options,
    }
