"""Config to :class:`~optionrl.train.algorithm.Algorithm`: what the trainer trains, built from
an ``algo`` config (the one place where algorithm settings become objects).

The algorithms share one interface (:class:`~optionrl.train.algorithm.Algorithm`):

- the option algorithms ``ppoc``, ``oc``, ``dac``, ``moc``, ``ioc`` (interest PPOC) and
  ``ioc_oc`` (interest option-critic): an :class:`~optionrl.modules.OptionAgent`
  (``build_option_agent``, with ``algo.interest`` for the interest variants) and the loss of the
  config's ``loss`` partial built from the agent (``PPOCLoss``, ``OptionCriticLoss``,
  ``DACLoss``, ``MOCLoss``, ``InterestPPOCLoss``, ``InterestOptionCriticLoss``), whose value
  estimator (the option-aware GAE :class:`~optionrl.objectives.OptionGAE`, or its DAC / MOC
  extension) runs on the whole batch before the minibatches;
- ``ppo``: the flat baseline, TorchRL's ``ClipPPOLoss`` + ``GAE`` with the same MLP sizes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import LossModule, ValueEstimators

from optionrl.modules import OptionAgent, OptionFeature, build_option_agent
from optionrl.modules.intra_option import action_layout, discrete_distribution
from optionrl.modules.squashed_gaussian import TanhNormalActor
from optionrl.train.algorithm import Algorithm

OPTION_ALGORITHMS = ("ppoc", "oc", "dac", "moc", "ioc", "ioc_oc")
ALGORITHMS = (*OPTION_ALGORITHMS, "ppo")


def observation_shapes(env: EnvBase, observation_keys: Sequence[str]) -> dict[str, tuple]:
    """Per-env shape of each observation key (batch dims dropped); a clear error if missing."""
    spec = env.observation_spec
    missing = [k for k in observation_keys if k not in spec.keys(True)]
    if missing:
        raise ValueError(
            f"observation keys {missing} are not produced by the env (it has "
            f"{sorted(map(str, spec.keys(True, True)))}); fix env.observation_keys"
        )
    nb = len(env.batch_size)
    return {k: tuple(spec[k].shape[nb:]) for k in observation_keys}


def env_action_spec(env: EnvBase, action_key: str) -> TensorSpec:
    """The env's per-env (unbatched) action spec at ``action_key`` (the snake's action is a
    Composite of several keys)."""
    spec = env.full_action_spec_unbatched
    if action_key not in spec.keys(True):
        raise ValueError(
            f"action key {action_key!r} is not in the env's action spec "
            f"(keys {sorted(map(str, spec.keys(True, True)))}); fix env.action_key"
        )
    return spec[action_key]


def check_env_matches(
    env: EnvBase,
    expected_obs: Mapping[str, Sequence[int]],
    expected_action: Sequence[int],
    action_key: str = "action",
) -> None:
    """Raise ValueError naming both shapes when env and policy disagree."""
    keys = list(expected_obs)
    env_obs = observation_shapes(env, keys)
    for key in keys:
        if tuple(env_obs[key]) != tuple(expected_obs[key]):
            raise ValueError(
                f"observation shape mismatch for {key!r}: the env produces "
                f"{tuple(env_obs[key])} but the policy expects {tuple(expected_obs[key])}; "
                "use the env config the policy was trained with"
            )
    env_action = tuple(env_action_spec(env, action_key).shape)
    if env_action != tuple(expected_action):
        raise ValueError(
            f"action shape mismatch: the env takes actions of shape {env_action} but the policy "
            f"outputs {tuple(expected_action)}; use the env config the policy was trained with"
        )


def _flat_input_dim(shapes: Mapping[str, tuple]) -> int:
    bad = {k: s for k, s in shapes.items() if len(s) != 1}
    if bad:
        raise ValueError(f"MLP policies need flat (1-D) observations, got shapes {bad}")
    return sum(s[0] for s in shapes.values())


def build_option_algorithm(
    cfg: Mapping[str, Any],
    env: EnvBase,
    loss_factory: Callable[[OptionAgent], LossModule],
    *,
    observation_keys: Sequence[str],
    action_key: str = "action",
    option_features: Sequence[float] | None = None,
    option_feature_key: str | None = None,
) -> Algorithm:
    """PPOC / option-critic from an algo config (keys as in ``conf/algo/ppoc.yaml``).

    ``option_features`` (``env.option_features``) are the shared networks' option input and,
    with ``option_feature_key``, what the policy writes to the env for its option (the snake's
    K_f); per-option heads (``parameterisation: per_option_heads``, option-critic's default)
    take no option input, so they get the features for the env only."""
    shapes = observation_shapes(env, observation_keys)
    n_options = int(cfg["n_options"])
    if option_features is not None and len(option_features) != n_options:
        raise ValueError(
            f"env.option_features has {len(option_features)} entries but algo.n_options is "
            f"{n_options}; they must agree (one feature per option)"
        )
    parameterisation = cfg["parameterisation"]
    agent = build_option_agent(
        _flat_input_dim(shapes),
        env_action_spec(env, action_key),
        n_options,
        hidden=tuple(cfg["hidden"]),
        parameterisation=parameterisation,
        option_features=option_features if parameterisation == "shared" else None,
        observation_keys=list(observation_keys),
        distribution=cfg["distribution"],
        option_policy=cfg["option_policy"],
        epsilon=float(cfg["epsilon"]),
        interest=bool(cfg["interest"]),
    )
    policy: nn.Module = agent.executor
    if option_feature_key is not None:
        if option_features is None:
            raise ValueError("env.option_feature_key is set but env.option_features is null")
        policy = TensorDictSequential(
            agent.executor, OptionFeature(option_features, out_key=option_feature_key)
        )
    loss = loss_factory(agent)
    loss.make_value_estimator(
        gamma=float(cfg["gamma"]),
        lmbda=float(cfg["lmbda"]),
        deliberation_cost=float(cfg["deliberation_cost"] or 0.0),  # null: none
        diversity_bonus=float(cfg["diversity_bonus"] or 0.0),  # null: none
    )
    return Algorithm(
        name=cfg["name"],
        policy=policy,
        model=nn.ModuleDict({"agent": agent}),
        loss=loss,
        advantage=loss.value_estimator,
        param_groups=option_param_groups(agent, cfg),
        agent=agent,
        n_options=n_options,
    )


def option_param_groups(agent: OptionAgent, cfg: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The optimiser's groups: the critic at ``critic_lr``, the termination head at
    ``termination_lr`` (PPOC's original code trains it far slower than the rest), everything
    else at ``lr``; a null rate is ``lr``, and without ``termination_lr`` the termination head
    stays in the first group (the groups of runs saved before the key existed)."""
    lr = float(cfg["lr"])
    own = {"critic": cfg["critic_lr"]}
    if cfg["termination_lr"] is not None:
        own["termination"] = cfg["termination_lr"]
    parts = {name: list(agent.parameters_of(name)) for name in own}
    taken = {id(p) for params in parts.values() for p in params}
    others = [p for p in agent.parameters() if id(p) not in taken]
    groups = [{"params": others, "lr": lr}]
    if "termination" in parts:
        groups.append({"params": parts["termination"], "lr": float(own["termination"])})
    return [*groups, {"params": parts["critic"], "lr": float(own["critic"] or lr)}]


def build_ppo_algorithm(
    cfg: Mapping[str, Any],
    env: EnvBase,
    loss_factory: Callable[..., LossModule],
    *,
    observation_keys: Sequence[str],
    action_key: str = "action",
) -> Algorithm:
    """Flat PPO baseline: a categorical actor for discrete actions, else a Gaussian one whose
    ``cfg["distribution"]`` is ``"tanh_normal"`` (squashed into the action bounds, the default)
    or ``"normal"`` (unbounded), as for the option agent; and a value MLP.

    The discrete actors are the option agent's
    (:func:`~optionrl.modules.intra_option.action_layout`): ``Categorical`` -> index,
    ``OneHot`` (``GymEnv``'s default for ``Discrete``) -> one-hot code (TorchRL
    ``OneHotCategorical``), ``MultiCategorical``/``Binary``/``MultiOneHot`` -> independent
    categoricals; any other spec is refused naming it."""
    obs_keys = list(observation_keys)
    in_dim = _flat_input_dim(observation_shapes(env, obs_keys))
    hidden = list(cfg["hidden"])
    action_spec = env_action_spec(env, action_key)
    layout = action_layout(action_spec)
    if layout.distribution is not None:
        net = MLP(
            in_features=in_dim,
            out_features=layout.width,
            num_cells=hidden,
            activation_class=nn.Tanh,
        )
        dist_class, dist_kwargs = discrete_distribution(
            layout.distribution, layout.nvec, layout.dtype
        )
        actor = ProbabilisticActor(
            TensorDictModule(net, in_keys=obs_keys, out_keys=["logits"]),
            in_keys=["logits"],
            spec=action_spec,
            distribution_class=dist_class,
            distribution_kwargs=dist_kwargs or None,
            return_log_prob=True,
        )
    else:
        act_dim = int(action_spec.shape[-1])
        net = nn.Sequential(
            MLP(
                in_features=in_dim,
                out_features=2 * act_dim,
                num_cells=hidden,
                activation_class=nn.Tanh,
            ),
            NormalParamExtractor(),
        )
        params = TensorDictModule(net, in_keys=obs_keys, out_keys=["loc", "scale"])
        distribution = cfg["distribution"]
        if distribution == "tanh_normal":
            actor = TanhNormalActor(params, action_spec)
        elif distribution == "normal":
            actor = ProbabilisticActor(
                params,
                in_keys=["loc", "scale"],
                spec=action_spec,
                distribution_class=IndependentNormal,
                distribution_kwargs={},
                return_log_prob=True,
            )
        else:
            raise ValueError(
                f"algo.distribution must be 'tanh_normal' or 'normal' for continuous actions, "
                f"got {distribution!r}"
            )
    critic = ValueOperator(
        MLP(in_features=in_dim, out_features=1, num_cells=hidden, activation_class=nn.Tanh),
        in_keys=obs_keys,
    )
    loss = loss_factory(actor_network=actor, critic_network=critic)
    loss.make_value_estimator(
        ValueEstimators.GAE, gamma=float(cfg["gamma"]), lmbda=float(cfg["lmbda"])
    )
    return Algorithm(
        name="ppo",
        policy=actor,
        model=nn.ModuleDict({"actor": actor, "critic": critic}),
        loss=loss,
        advantage=loss.value_estimator,
        param_groups=[
            {"params": list(actor.parameters()), "lr": float(cfg["lr"])},
            {"params": list(critic.parameters()), "lr": float(cfg["critic_lr"] or cfg["lr"])},
        ],
    )


def check_policy_on_env(env: EnvBase, policy: nn.Module, action_key: str = "action") -> None:
    """Run the policy once on a reset of ``env``; the action shape must match the env's spec."""
    expected = (*env.batch_size, *env_action_spec(env, action_key).shape)
    with torch.no_grad():
        td = policy(env.reset())
    action = td.get(action_key)
    if tuple(action.shape) != expected:
        raise ValueError(
            f"action shape mismatch: the policy outputs {tuple(action.shape)} for {action_key!r} "
            f"but the env expects {expected}; check the env's action spec and the policy"
        )
