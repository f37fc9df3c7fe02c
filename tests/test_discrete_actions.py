"""Discrete actions handled by the library, on the CLI and the Python API alike.

- every TorchRL discrete spec gets the distribution that writes the encoding it declares
  (``action_layout``): ``Categorical`` -> an index, ``OneHot`` (``GymEnv``'s default for a
  Gymnasium ``Discrete``) -> a one-hot code, ``MultiCategorical``/``Binary``/``MultiOneHot``
  (Gymnasium ``MultiDiscrete``/``MultiBinary``) -> independent categoricals; anything else is
  refused naming the spec and what to do;
- the one-hot and index policies are the same law (same draws under the same seed);
- the issue's quoted failures (issue 35, section 1) now work: ``optionrl-train env=gym
  env.factory.env_name=CartPole-v1 algo=ppoc|ppo``, ``GymEnv("CartPole-v1")`` through the
  Python API, ``DMControlEnv`` through ``prepare_env`` (and a clear error without it).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from omegaconf import open_dict
from tensordict import TensorDict
from tiny_cli import TINY_OVERRIDES
from torchrl.data import (
    Binary,
    Bounded,
    Categorical,
    Composite,
    MultiCategorical,
    MultiOneHot,
    OneHot,
    Unbounded,
)
from torchrl.envs import ExplorationType, GymEnv, TransformedEnv, set_exploration_type
from torchrl.objectives import ClipPPOLoss

from optionrl import PPOCLoss, build_option_agent, make_option_transforms
from optionrl.apps.algorithms import build_ppo_algorithm
from optionrl.apps.experiment import build_experiment
from optionrl.apps.train import compose_config, run
from optionrl.modules.intra_option import MultiCategorical as MultiCategoricalDist
from optionrl.modules.intra_option import action_layout

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

TINY = ["total_frames=128", *TINY_OVERRIDES]


def _obs_td(n: int = 6, dim: int = 3, option: int | None = None) -> TensorDict:
    options = torch.arange(n) % 2 if option is None else torch.full((n,), option)
    return TensorDict(observation=torch.randn(n, dim), option=options, batch_size=[n])


# -- action_layout: which distribution each spec needs ------------------------------------------


@pytest.mark.parametrize(
    ("spec", "distribution", "width", "nvec"),
    [
        (Categorical(4), "categorical", 4, None),
        (OneHot(4), "one_hot", 4, None),
        (MultiCategorical(nvec=[3, 2]), "multi_categorical", 5, (3, 2)),
        (MultiOneHot(nvec=[3, 2]), "multi_one_hot", 5, (3, 2)),
        (Binary(3), "multi_categorical", 6, (2, 2, 2)),
        (Categorical(3, shape=(2,)), "multi_categorical", 6, (3, 3)),
        (Bounded(-2.0, 2.0, shape=(3,)), None, 6, None),
        (Unbounded(shape=(2,)), None, 4, None),
    ],
)
def test_action_layout_of_each_spec(spec, distribution, width, nvec):
    layout = action_layout(spec)
    assert (layout.distribution, layout.width, layout.nvec) == (distribution, width, nvec)


@pytest.mark.parametrize(
    ("spec", "named"),
    [
        (Bounded(0, 4, shape=(1,), dtype=torch.int64), "integer"),
        (Composite(a=Categorical(3)), "Composite"),
        (OneHot(3, shape=(2, 3)), "1-D OneHot"),
        (Categorical(3, shape=(2, 2)), "at most one dimension"),
    ],
)
def test_unsupported_action_specs_are_refused_naming_them(spec, named):
    with pytest.raises(ValueError, match=named) as err:
        build_option_agent(3, spec, 2, hidden=(8,))
    assert type(spec).__name__ in str(err.value) and "Supported:" in str(err.value)
    assert "IntraOptionPart" in str(err.value)  # what to do instead


def test_a_discrete_distribution_with_a_continuous_spec_is_refused():
    with pytest.raises(ValueError, match="needs a discrete action spec"):
        build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, distribution="one_hot")


# -- the multi-discrete distribution -------------------------------------------------------------


def test_multi_categorical_is_the_product_of_its_categoricals():
    torch.manual_seed(0)
    logits = torch.randn(7, 5)
    parts = [torch.distributions.Categorical(logits=p) for p in logits.split([3, 2], -1)]
    dist = MultiCategoricalDist(logits, nvec=(3, 2))
    value = dist.sample()
    assert value.shape == (7, 2) and value.dtype == torch.int64
    assert bool((value[:, 0] < 3).all() and (value[:, 1] < 2).all())
    expected = parts[0].log_prob(value[:, 0]) + parts[1].log_prob(value[:, 1])
    torch.testing.assert_close(dist.log_prob(value), expected)
    torch.testing.assert_close(dist.entropy(), parts[0].entropy() + parts[1].entropy())
    mode = torch.stack([p.probs.argmax(-1) for p in parts], -1)
    assert torch.equal(dist.mode, mode) and torch.equal(dist.deterministic_sample, mode)
    # one-hot: the concatenated codes of the same indices, with the same log-probabilities
    hot = MultiCategoricalDist(logits, nvec=(3, 2), one_hot=True)
    code = torch.cat([torch.nn.functional.one_hot(value[:, 0], 3), torch.eye(2)[value[:, 1]]], -1)
    torch.testing.assert_close(hot.log_prob(code.long()), expected)
    assert hot.sample().shape == (7, 5) and bool((hot.sample().sum(-1) == 2).all())
    assert dist.sample((4,)).shape == (4, 7, 2)
    with pytest.raises(ValueError, match="nvec"):
        MultiCategoricalDist(logits, nvec=(3, 3))


# -- the option agent over each discrete spec ----------------------------------------------------


DISCRETE_SPECS = {
    "categorical": Categorical(4),
    "one_hot": OneHot(4),
    "multi_categorical": MultiCategorical(nvec=[3, 2]),
    "multi_one_hot": MultiOneHot(nvec=[3, 2]),
    "binary": Binary(3),
}


@pytest.mark.parametrize("name", sorted(DISCRETE_SPECS))
def test_option_agent_acts_in_the_spec_it_was_given(name):
    spec = DISCRETE_SPECS[name]
    torch.manual_seed(0)
    agent = build_option_agent(3, spec, 2, hidden=(8,))
    td = agent.policy(_obs_td())
    action = td["action"]
    assert action.shape == (6, *spec.shape) and action.dtype == spec.dtype
    assert bool(spec.is_in(action[0])), f"{name}: {action[0]} not in the spec"
    dist = agent.policy.get_dist(td)
    torch.testing.assert_close(dist.log_prob(action), td["action_log_prob"])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        mode = agent.policy(_obs_td())["action"]
    assert bool(spec.is_in(mode[0]))


def test_one_hot_and_index_policies_are_the_same_law():
    torch.manual_seed(0)
    index_agent = build_option_agent(3, Categorical(4), 2, hidden=(8,))
    torch.manual_seed(0)
    hot_agent = build_option_agent(3, OneHot(4), 2, hidden=(8,))
    obs = _obs_td(n=50)
    torch.manual_seed(1)
    index = index_agent.policy(obs.clone())
    torch.manual_seed(1)
    hot = hot_agent.policy(obs.clone())
    assert torch.equal(hot["action"].long().argmax(-1), index["action"])
    torch.testing.assert_close(hot["action_log_prob"], index["action_log_prob"])
    assert hot_agent.policy.distribution == "one_hot"


# -- flat PPO over discrete specs ----------------------------------------------------------------


class _MultiDiscreteEnv(gym.Env):
    """A Gymnasium MultiDiscrete([3, 2]) env: reward 1 when the action is (2, 1)."""

    def __init__(self, binary: bool = False) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.action_space = (
            gym.spaces.MultiBinary(3) if binary else gym.spaces.MultiDiscrete([3, 2])
        )
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(3, np.float32), {}

    def step(self, action):
        action = np.asarray(action)
        assert self.action_space.contains(action.astype(self.action_space.dtype)), action
        self.t += 1
        reward = float(tuple(action.tolist()) == (2, 1))
        return np.full(3, 0.1 * self.t, np.float32), reward, self.t >= 8, False, {}


@pytest.mark.parametrize("algo", ["ppo", "ppoc"])
@pytest.mark.parametrize(("categorical", "binary"), [(False, False), (True, False), (False, True)])
def test_gymnasium_multi_discrete_trains_through_the_cli(tmp_path, algo, categorical, binary):
    """MultiDiscrete as MultiOneHot (GymWrapper's default) or MultiCategorical, and MultiBinary:
    the env checks each action it receives lies in its own space."""
    cfg = compose_config(["env=gym", f"algo={algo}", *TINY, f"run_dir={tmp_path}"])
    with open_dict(cfg):
        cfg.env.factory = {
            "_target_": "torchrl.envs.GymWrapper",
            "env": {"_target_": f"{__name__}._MultiDiscreteEnv", "binary": binary},
            "categorical_action_encoding": categorical,
        }
    experiment = build_experiment(cfg)
    try:
        spec = experiment.env.action_spec
        kind = Binary if binary else MultiCategorical if categorical else MultiOneHot
        assert type(spec) is kind, spec
    finally:
        experiment.close()
    metrics = run(cfg)
    assert "train/loss_objective" in metrics and (tmp_path / "checkpoints" / "last.pt").exists()


def test_flat_ppo_writes_one_hot_actions_for_a_one_hot_spec():
    cfg = compose_config(["algo=ppo", "env=gym", "env.factory.env_name=CartPole-v1"])
    env = GymEnv("CartPole-v1")
    algo = build_ppo_algorithm(
        {**cfg.algo, "hidden": [8]},
        env,
        ClipPPOLoss,
        observation_keys=["observation"],
    )
    td = algo.policy(env.reset())
    assert td["action"].shape == (2,) and int(td["action"].sum()) == 1
    assert bool(env.action_spec.is_in(td["action"]))
    env.rand_step(td)  # the env takes it
    with torch.no_grad():
        rollout = env.rollout(8, algo.policy, break_when_any_done=False)
    out = algo.loss(rollout.reshape(-1))
    assert torch.isfinite(out["loss_objective"])


# -- the quoted failures -----------------------------------------------------------------


@pytest.mark.parametrize(
    "overrides",
    [
        # was: ValueError: OneHot action specs are not supported; use a Categorical spec
        ["env=gym", "env.factory.env_name=CartPole-v1", "algo=ppoc", "algo.n_options=3"],
        # was: AttributeError: 'CategoricalBox' object has no attribute 'low'
        ["algo=ppo", "env=gym", "env.factory.env_name=CartPole-v1"],
    ],
    ids=["ppoc", "ppo"],
)
def test_quoted_cli_cartpole_commands_build_and_act_one_hot(tmp_path, overrides):
    experiment = build_experiment(compose_config([*overrides, *TINY, f"run_dir={tmp_path}"]))
    try:
        env = experiment.env
        td = experiment.algorithm.policy(env.reset())
        action = td["action"]
        assert action.shape == (2, 2) and action.dtype == torch.int64
        assert bool((action.sum(-1) == 1).all()), "the env receives the one-hot code it declares"
        assert bool(env.action_spec.is_in(action))
    finally:
        experiment.close()


def test_quoted_python_api_cartpole_trains_a_ppoc_update():
    """``GymEnv("CartPole-v1")`` through the README's path (was: the OneHot ValueError)."""
    torch.manual_seed(0)
    env = TransformedEnv(GymEnv("CartPole-v1"), make_option_transforms(3))
    agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 3, hidden=(16,))
    assert agent.policy.distribution == "one_hot"
    loss = PPOCLoss(agent, clip_epsilon=0.2, termination_margin=0.01)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    batch = env.rollout(32, agent.executor, break_when_any_done=False)
    assert bool((batch["action"].sum(-1) == 1).all())
    loss.value_estimator(batch)
    terms = loss(batch.reshape(-1))
    total = sum(v for k, v in terms.items() if k.startswith("loss_"))
    total.backward()
    assert torch.isfinite(total)
