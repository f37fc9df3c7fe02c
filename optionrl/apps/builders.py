"""Config -> objects for the Hydra apps: environments (via ``_target_``), algorithm, schedule.

The apps are the only place where configs meet code (conf -> apps -> (optionrl, envs));
environments are instantiated from ``env.factory._target_``, so a user's own env plugs in exactly
like Four Rooms or the snake.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import torch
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

from optionrl.apps.algorithms import (
    ALGORITHMS,
    Algorithm,
    build_option_algorithm,
    build_ppo_algorithm,
    env_action_spec,
    observation_shapes,
)
from optionrl.apps.options import OptionTable
from optionrl.apps.schema import ConfigError, with_algo_defaults
from optionrl.normalization import ObservationNormalization, RewardScaling
from optionrl.stages import StageSchedule
from optionrl.train.coefficients import coefficient_schedules
from optionrl.train.env_checks import FiniteObservations
from optionrl.transforms import float64_transforms, make_option_transforms

BATCHING = ("native", "serial", "parallel", "single")


def _instantiate_env(factory_cfg: DictConfig, **kwargs: Any) -> EnvBase:
    return instantiate(factory_cfg, **kwargs)


def _native_batch(env_cfg: DictConfig) -> dict[str, int]:
    """``{env.batch_arg: env.num_envs}``: what a natively batched factory is called with, so
    that ``env.num_envs`` is the one place the batch size is set (also in a checkpoint's
    resolved config, where an interpolation would no longer follow it)."""
    arg = env_cfg.get("batch_arg")
    if arg is None:
        return {}
    if arg in env_cfg.factory:
        raise ConfigError(
            f"env.factory.{arg} duplicates env.num_envs (env.batch_arg={arg!r}: the builder "
            f"passes env.num_envs to the factory as {arg}); remove env.factory.{arg}"
        )
    return {arg: int(env_cfg.num_envs)}


def _positive(env_cfg: DictConfig, key: str, default: float, *, nullable: bool) -> float | None:
    """``env.<key>`` (``default`` when absent): a finite number > 0, or null if ``nullable``."""
    value = env_cfg.get(key, default)
    if value is None and nullable:
        return None
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and value > 0):
        expected = "a finite number > 0" + (" or null (no clipping)" if nullable else "")
        raise ConfigError(f"env.{key} must be {expected}, got {value!r}")
    return float(value)


def _normalization_transforms(env_cfg: DictConfig) -> tuple[list[Any], list[Any]]:
    """``(observation transforms, reward transforms)`` of ``env.normalize_observations`` and
    ``env.scale_rewards`` (both off when absent; ``optionrl/normalization.py``)."""
    observation, reward = [], []
    if env_cfg.get("normalize_observations", False):
        observation.append(
            ObservationNormalization(
                list(env_cfg.observation_keys),
                clip=_positive(env_cfg, "observation_clip", 10.0, nullable=True),
                epsilon=_positive(env_cfg, "observation_epsilon", 1e-8, nullable=False),
            )
        )
    if env_cfg.get("scale_rewards", False):
        gamma = env_cfg.get("reward_gamma")
        if not (isinstance(gamma, int | float) and not isinstance(gamma, bool) and 0 <= gamma <= 1):
            raise ConfigError(
                f"env.reward_gamma must be in [0, 1] with env.scale_rewards=true (the discount "
                f"of the return whose std scales the reward; conf/env/gym.yaml uses "
                f"${{algo.gamma}}), got {gamma!r}"
            )
        reward.append(
            RewardScaling(
                float(gamma),
                clip=_positive(env_cfg, "reward_clip", 10.0, nullable=True),
                epsilon=_positive(env_cfg, "reward_epsilon", 1e-8, nullable=False),
            )
        )
    return observation, reward


def build_env(env_cfg: DictConfig, *, n_options: int | None, seed: int) -> EnvBase:
    """Base env (batched as configured) + [``DoubleToFloat``] + ``transforms`` +
    [``ObservationNormalization``] + StepCounter, RewardSum + [``RewardScaling``] (+ options) +
    ``FiniteObservations``.

    ``FiniteObservations`` (:mod:`optionrl.train.env_checks`) stops the run at the first NaN
    or infinite observation, naming the env, the key and the step, before the policy reads it.
    ``DoubleToFloat`` is added whenever the base env's specs hold float64 entries (MuJoCo
    Gymnasium envs emit float64 observations, dm_control everything), so every env meets the
    float32 networks: :func:`optionrl.transforms.float64_transforms`, the helper the Python
    path's :func:`optionrl.prepare_env` uses too.
    Reward scaling comes after ``RewardSum``: logged episode returns stay in the env's units.
    """
    batching = env_cfg.batching
    if batching in ("serial", "parallel") and not int(env_cfg.num_envs) >= 1:
        raise ConfigError(
            f"env.num_envs must be >= 1 with env.batching={batching}, got {env_cfg.num_envs}; "
            "set the number of envs to step in the batch"
        )
    observation_norm, reward_scaling = _normalization_transforms(env_cfg)
    factory = functools.partial(_instantiate_env, env_cfg.factory)
    if batching == "native":
        base = factory(**_native_batch(env_cfg))
    elif batching == "single":
        base = factory()
    elif batching == "serial":
        base = SerialEnv(int(env_cfg.num_envs), factory)
    elif batching == "parallel":
        base = ParallelEnv(int(env_cfg.num_envs), factory)
    else:
        raise ValueError(f"env.batching must be one of {BATCHING}, got {batching!r}")
    # first of all: a NaN observation is reported naming the env before anything uses it
    transforms = float64_transforms(base)
    transforms += [instantiate(t) for t in env_cfg.get("transforms") or []]
    transforms += [*observation_norm, StepCounter(), RewardSum(), *reward_scaling]
    if n_options is not None:
        transforms.append(make_option_transforms(n_options))
    # last, so that the task-state paths of the transforms before it (transform<i>, saved in
    # checkpoints) are those of runs saved before the check existed
    transforms.append(FiniteObservations.after(base, env_cfg.factory.get("_target_")))
    env = TransformedEnv(base, Compose(*transforms))
    env.set_seed(seed)
    return env


def build_algorithm(cfg: DictConfig, env: EnvBase, options: OptionTable | None) -> Algorithm:
    """The configured algorithm on ``options`` (None for flat PPO); ``algo.loss`` is a
    ``_partial_`` loss class."""
    name = cfg.algo.name
    if name not in ALGORITHMS:
        raise ConfigError(f"algo.name must be one of {ALGORITHMS}, got {name!r}")
    algo_cfg = with_algo_defaults(
        OmegaConf.to_container(cfg.algo, resolve=True), options=options is not None
    )
    loss_factory = instantiate(cfg.algo.loss)
    obs_keys = list(cfg.env.observation_keys)
    action_key = cfg.env.get("action_key", "action")
    if options is None:
        algorithm = build_ppo_algorithm(
            algo_cfg, env, loss_factory, observation_keys=obs_keys, action_key=action_key
        )
    else:
        check_option_features(env, options)
        algo_cfg["n_options"] = options.n_options
        algorithm = build_option_algorithm(
            algo_cfg,
            env,
            loss_factory,
            observation_keys=obs_keys,
            action_key=action_key,
            option_features=None if options.features is None else list(options.features),
            option_feature_key=options.feature_key,
        )
    try:
        algorithm.coefficient_schedules = coefficient_schedules(
            algorithm.loss, algo_cfg.get("coefficient_schedule")
        )
    except ValueError as err:
        raise ConfigError(str(err)) from err
    return algorithm


def check_option_features(env: EnvBase, options: OptionTable) -> None:
    """Each option's feature must lie in the env's action spec at ``env.option_feature_key``
    (the snake's ``kf``: [kf_min, kf_max]); checked when the run is built, not at its first
    step."""
    if options.features is None or options.feature_key is None:
        return
    spec = env_action_spec(env, options.feature_key)
    outside = [
        f
        for f in options.features
        if not spec.is_in(torch.full(spec.shape, f, dtype=spec.dtype, device=spec.device))
    ]
    if outside:
        bounds = (
            f" [{spec.space.low.min().item():g}, {spec.space.high.max().item():g}]"
            if hasattr(spec, "space") and hasattr(spec.space, "low")
            else ""
        )
        raise ConfigError(
            f"env.option_features {list(options.features)}: {outside} outside the env's "
            f"{options.feature_key!r} action range{bounds}; give features inside it"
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
