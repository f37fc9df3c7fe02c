"""Gymnasium envs out of the box: float64 casting, running normalisation, the MuJoCo presets.

- every env whose specs hold float64 (MuJoCo's observations, a float64 Box env's actions) gets
  ``DoubleToFloat`` in ``build_env`` and meets the float32 networks;
- ``env.normalize_observations`` / ``env.scale_rewards`` (``optionrl/normalization.py``) match a
  hand computation and Gymnasium's wrappers, checkpoint their statistics, restore them on resume
  and in ``load_policy``, and freeze them in evaluation;
- ``algo=ppo``/``ppoc`` and ``experiment=mujoco_ppo``/``mujoco_ppoc`` differ only in the option
  machinery, and each MuJoCo preset trains for two small iterations.
"""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf, open_dict
from torchrl.envs import ExplorationType, GymWrapper, SerialEnv, set_exploration_type
from torchrl.envs.utils import RandomPolicy

from optionrl.apps import eval as eval_app
from optionrl.apps.builders import build_env
from optionrl.apps.experiment import build_experiment, load_policy
from optionrl.apps.resume import config_differences
from optionrl.apps.schema import ConfigError
from optionrl.apps.train import compose_config, run
from optionrl.normalization import (
    PRIOR_COUNT,
    ObservationNormalization,
    RewardScaling,
    freeze_normalization,
    normalization_transforms,
)
from optionrl.train.checkpoint import load_checkpoint
from optionrl.train.evaluation import evaluate
from optionrl.train.task_hooks import collect_task_state

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

EPS = 1e-8


class ScriptedGymEnv(gym.Env):
    """A float64 Box env with known rewards: step t (1, 2, ... over the env's life) pays
    ``offset + 2 sin(t) + 0.1 t``; episodes terminate after ``episode_length`` steps."""

    def __init__(self, episode_length: int = 5, offset: float = 0.0) -> None:
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.episode_length, self.offset = episode_length, offset
        self.t = self.k = 0

    @staticmethod
    def reward_at(t: int, offset: float) -> float:
        return offset + 2.0 * math.sin(t) + 0.1 * t

    def _obs(self) -> np.ndarray:
        return np.array([self.t, math.cos(self.t), self.offset + self.k], dtype=np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return self._obs(), {}

    def step(self, action):
        assert np.asarray(action).dtype == np.float64, "the env receives its own action dtype"
        self.t += 1
        self.k += 1
        reward = self.reward_at(self.t, self.offset)
        return self._obs(), reward, self.k >= self.episode_length, False, {}


def scripted_factory(episode_length: int = 5, offset: float = 0.0) -> dict:
    env = {"_target_": f"{__name__}.ScriptedGymEnv", "episode_length": episode_length}
    return {"_target_": "torchrl.envs.GymWrapper", "env": {**env, "offset": offset}}


def env_cfg(factory: dict, **keys) -> OmegaConf:
    base = {
        "factory": factory,
        "batching": "single",
        "num_envs": 1,
        "observation_keys": ["observation"],
        "action_key": "action",
        "transforms": [],
    }
    return OmegaConf.create({**base, **keys})


def pooled_var(samples: list[float]) -> float:
    """Variance of ``samples`` pooled with the prior (count PRIOR_COUNT, mean 0, var 1)."""
    n, c0 = len(samples), PRIOR_COUNT
    total = c0 + n
    mean = sum(samples) / total
    return (c0 * (1.0 + mean**2) + sum((x - mean) ** 2 for x in samples)) / total


def normalizers(env):
    found = {type(t): t for t in normalization_transforms(env)}
    return found.get(ObservationNormalization), found.get(RewardScaling)


# ---------------------------------------------------------------------------- dtype
FLOAT64_PENDULUM = {
    "_target_": "torchrl.envs.GymWrapper",
    "env": {
        "_target_": "gymnasium.wrappers.DtypeObservation",
        "env": {"_target_": "gymnasium.make", "id": "Pendulum-v1"},
        "dtype": "float64",
    },
}


@pytest.mark.parametrize("env_name", ["Hopper-v5", "HalfCheetah-v5"])
def test_mujoco_env_trains_without_flags(env_name):
    # The issue's command: `env=gym env.factory.env_name=<MuJoCo>-v5 algo=ppoc algo.n_options=2`
    # stopped in the first forward pass (float64 observations); build_experiment runs it.
    issue = ["env=gym", f"env.factory.env_name={env_name}", "algo=ppoc", "algo.n_options=2"]
    cfg = compose_config([*issue, "env.num_envs=2", "eval.every=0", "run_dir=/tmp/unused"])
    experiment = build_experiment(cfg)
    try:
        assert experiment.env.base_env.observation_spec["observation"].dtype == torch.float64
        assert experiment.env.observation_spec["observation"].dtype == torch.float32
        with torch.no_grad():
            td = experiment.env.rollout(5, experiment.algorithm.policy)
        assert td["next", "observation"].dtype == torch.float32
        assert td["next", "reward"].dtype == torch.float32
    finally:
        experiment.close()


@pytest.mark.parametrize("factory", [FLOAT64_PENDULUM, scripted_factory()], ids=["pendulum", "box"])
def test_float64_observations_and_actions_are_cast(factory):
    env = build_env(env_cfg(factory), n_options=None, seed=0)
    base = env.base_env
    assert base.observation_spec["observation"].dtype == torch.float64
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.action_spec.dtype == torch.float32  # a float64 Box action is cast back on step
    td = env.rollout(6)  # ScriptedGymEnv asserts that it receives float64 actions
    assert td["next", "observation"].dtype == torch.float32
    env.close()


def test_float32_envs_get_no_cast():
    # keeps the transform stack (and the task-state paths of old checkpoints) of float32 envs:
    # the NaN check comes last, after every transform an old checkpoint knows
    env = build_env(
        env_cfg({"_target_": "torchrl.envs.GymEnv", "env_name": "CartPole-v1"}),
        n_options=None,
        seed=0,
    )
    names = [type(t).__name__ for t in env.transform]
    assert names == ["StepCounter", "RewardSum", "FiniteObservations"]
    env.close()


# ---------------------------------------------------------------------------- normalisation
LENGTHS, OFFSETS = (3, 4), (0.0, 1.5)


def two_scripted_envs():
    """A SerialEnv of two scripted envs with different episode lengths and rewards."""
    return SerialEnv(
        2,
        [
            functools.partial(lambda n, o: GymWrapper(ScriptedGymEnv(n, o)), n, o)
            for n, o in zip(LENGTHS, OFFSETS, strict=True)
        ],
    )


def test_reward_scaling_matches_hand_computed_discounted_return_std():
    gamma, steps = 0.9, 11
    cfg = env_cfg(
        {"_target_": f"{__name__}.two_scripted_envs"},
        batching="native",
        scale_rewards=True,
        reward_gamma=gamma,
        reward_clip=None,
    )
    env = build_env(cfg, n_options=None, seed=0)
    td = env.rollout(steps, break_when_any_done=False)  # per-env returns, partial resets
    scaled = td["next", "reward"].squeeze(-1).double()
    done = td["next", "done"].squeeze(-1)
    assert done.any(-1).all()  # both envs finished episodes
    # by hand: R_t = r_t + gamma R_{t-1}, restarted after each done; the variance of every R
    # seen so far (both envs, the prior included) scales r_t
    returns, seen = [0.0, 0.0], []
    for t in range(steps):
        rewards = [ScriptedGymEnv.reward_at(t + 1, o) for o in OFFSETS]
        returns = [r + gamma * big_r for r, big_r in zip(rewards, returns, strict=True)]
        seen += returns
        scale = math.sqrt(pooled_var(seen) + EPS)
        for i in range(2):
            assert scaled[i, t].item() == pytest.approx(rewards[i] / scale, rel=1e-5, abs=1e-6)
            if done[i, t]:
                returns[i] = 0.0
    # episode returns stay in the env's units (RewardSum sits before the scaling)
    raw_first = sum(ScriptedGymEnv.reward_at(t, 0.0) for t in (1, 2, 3))
    assert td["next", "episode_reward"][0, 2].item() == pytest.approx(raw_first, rel=1e-5)
    _, scaling = normalizers(env)
    assert scaling.stats.count.item() == pytest.approx(PRIOR_COUNT + 2 * steps)
    env.close()


def test_normalisation_matches_gymnasium_wrappers_before_any_episode_end():
    # Gymnasium's NormalizeObservation / NormalizeReward (what cleanrl wraps MuJoCo envs with)
    # on the same data; identical up to the first episode end, where Gymnasium >= 0.26 drops
    # the accumulated return (optionrl/normalization.py). Clipping off on both sides.
    length = 8
    cfg = env_cfg(
        scripted_factory(length),
        normalize_observations=True,
        observation_clip=None,
        scale_rewards=True,
        reward_gamma=0.99,
        reward_clip=None,
    )
    env = build_env(cfg, n_options=None, seed=0)
    td = env.rollout(length - 1)  # the episode ends at step `length`
    ref = gym.wrappers.NormalizeReward(
        gym.wrappers.NormalizeObservation(ScriptedGymEnv(length), epsilon=EPS),
        gamma=0.99,
        epsilon=EPS,
    )
    obs, _ = ref.reset(seed=0)
    assert td["observation"][0].numpy() == pytest.approx(obs, rel=1e-5, abs=1e-5)
    for t in range(length - 1):
        obs, reward, *_ = ref.step(td["action"][t].double().numpy())
        assert td["next", "observation"][t].numpy() == pytest.approx(obs, rel=1e-5, abs=1e-5)
        assert td["next", "reward"][t].item() == pytest.approx(reward, rel=1e-5)
    env.close()


def test_frozen_statistics_normalise_but_do_not_update():
    cfg = env_cfg(scripted_factory(4), normalize_observations=True, scale_rewards=True)
    with open_dict(cfg):
        cfg.reward_gamma = 0.99
    raw_env = build_env(env_cfg(scripted_factory(4)), n_options=None, seed=0)
    env = build_env(cfg, n_options=None, seed=0)
    for e in (env, raw_env):  # training: the statistics move (10 steps, 3 resets)
        e.rollout(10, break_when_any_done=False)
    state = collect_task_state(env)
    obs_norm, scaling = normalizers(env)
    assert obs_norm.stats("observation").count.item() == pytest.approx(PRIOR_COUNT + 10 + 3)
    # deterministic rollouts (evaluation) normalise with the statistics, do not update them
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(10, break_when_any_done=False)
    raw = raw_env.rollout(10, break_when_any_done=False)
    saved = state["transform1"]["observation"]
    expected = (raw["next", "observation"].double() - saved["mean"]) / (saved["var"] + EPS).sqrt()
    torch.testing.assert_close(td["next", "observation"], expected.clamp(-10, 10).float())
    assert_same_state(state, collect_task_state(env))
    # nor does any rollout once frozen
    assert freeze_normalization(env) == 2
    env.rollout(5)
    assert_same_state(state, collect_task_state(env))
    freeze_normalization(env, False)
    env.rollout(1)
    assert scaling.stats.count.item() > state["transform4"]["count"].item()
    env.close()
    raw_env.close()


@pytest.mark.parametrize("exploration", [ExplorationType.RANDOM, ExplorationType.DETERMINISTIC])
def test_evaluate_never_moves_the_statistics_and_puts_back_the_flags(exploration):
    cfg = env_cfg(scripted_factory(4), normalize_observations=True, scale_rewards=True)
    with open_dict(cfg):
        cfg.reward_gamma = 0.99
    env = build_env(cfg, n_options=None, seed=0)
    env.rollout(10, break_when_any_done=False)  # training: the statistics move
    obs_norm, scaling = normalizers(env)
    scaling.freeze()  # frozen by its owner before the evaluation: stays frozen after it
    state = collect_task_state(env)
    metrics = evaluate(env, RandomPolicy(env.action_spec), max_steps=10, exploration=exploration)
    assert metrics["eval/episodes"] >= 1
    assert_same_state(state, collect_task_state(env))
    assert not obs_norm.frozen and scaling.frozen
    count = obs_norm.stats("observation").count.item()
    env.rollout(3)  # training again: the unfrozen one moves
    assert obs_norm.stats("observation").count.item() == pytest.approx(count + 3 + 1)
    env.close()


def test_evaluating_with_statistics_never_restored_warns():
    # e.g. optionrl-eval with +env_overrides (it then skips the task state): the policy would
    # see raw observations
    cfg = env_cfg(scripted_factory(4), normalize_observations=True)
    env = build_env(cfg, n_options=None, seed=0)
    with pytest.warns(UserWarning, match="never restored"):
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            env.rollout(3)
    env.close()


def assert_same_state(expected: dict, actual: dict) -> None:
    flat_expected, flat_actual = dict(_leaves(expected)), dict(_leaves(actual))
    assert flat_expected.keys() == flat_actual.keys()
    for name, value in flat_expected.items():
        assert torch.equal(value, flat_actual[name]), name


def _leaves(node, prefix=""):
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, f"{prefix}.{key}")
    else:
        yield prefix, node


def test_bad_normalisation_settings_are_config_errors():
    for keys, message in [
        ({"scale_rewards": True}, "env.reward_gamma must be in [0, 1]"),
        ({"scale_rewards": True, "reward_gamma": 1.5}, "env.reward_gamma must be in [0, 1]"),
        ({"normalize_observations": True, "observation_clip": -1.0}, "env.observation_clip"),
        ({"normalize_observations": True, "observation_epsilon": None}, "observation_epsilon"),
    ]:
        with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
            build_env(env_cfg(scripted_factory(), **keys), n_options=None, seed=0)


# ---------------------------------------------------------------------------- presets
OPTION_MACHINERY = {
    "algo.name",
    "algo.n_options",
    "algo.parameterisation",
    "algo.option_policy",
    "algo.epsilon",
    "algo.loss._target_",
    "algo.loss.option_entropy_coeff",
    "algo.loss.option_policy_steps",
    "algo.loss.option_policy_coeff",
    "algo.loss.clip_option_policy",
    "algo.loss.termination_margin",
    "algo.loss.termination_coeff",
    "algo.loss.state_value",
    "algo.interest",  # ioc
    "algo.loss.eta",  # moc
    "algo.loss.master_entropy_coeff",  # dac
    "algo.loss.master_coeff",
    "algo.loss.interest_coeff",  # ioc_oc
    # the option regularisers (off: null), which flat PPO's schema does not have
    "algo.deliberation_cost",
    "algo.termination_lr",
    "algo.diversity_bonus",
}
#: On the snake the options are K_f values (flat PPO holds K_f = 1.0) and the option methods
#: free them in stages (stage/paper); flat PPO has one stage.
SNAKE_OPTION_SETUP = {"env.option_features", "env.option_feature_key", "env.factory.fixed_kf"}


@pytest.mark.parametrize(
    ("flat", "options"),
    [
        (["algo=ppo"], ["algo=ppoc"]),
        (["experiment=mujoco_ppo"], ["experiment=mujoco_ppoc"]),
        (["experiment=pendulum_ppo"], ["experiment=pendulum_ppoc"]),
        *[(["algo=ppo"], [f"algo={algo}"]) for algo in ("dac", "moc", "ioc")],
        *[(["experiment=mujoco_ppo"], [f"experiment=mujoco_{a}"]) for a in ("dac", "moc", "ioc")],
        *[
            (["experiment=snake_ppo"], [f"experiment=snake_{algo}"])
            for algo in ("ppoc", "dac", "moc", "ioc")
        ],
    ],
)
def test_flat_and_option_presets_differ_only_in_the_option_machinery(flat, options):
    """Every setting that is not about options (network, optimiser, advantage normalisation,
    epochs, minibatch, entropy, observation normalisation, env, budget) is shared."""

    def composed(overrides):
        cfg = compose_config([*overrides, "run_dir=/tmp/unused"])
        return OmegaConf.to_container(cfg, resolve=True)

    differences = {key for key, _, _ in config_differences(composed(flat), composed(options))}
    allowed = (*OPTION_MACHINERY, *SNAKE_OPTION_SETUP, "stage")
    unexpected = {
        key
        for key in differences
        if not any(key.split(".")[: len(a.split("."))] == a.split(".") for a in allowed)
    }
    assert not unexpected, unexpected


def test_option_methods_on_one_setting_differ_only_in_their_own_terms():
    """snake_moc / snake_ioc are snake_ppoc plus their one change, four_rooms_ioc is
    four_rooms_oc plus the interest; the DAC loss has no deliberation cost or option-policy
    terms of PPOC's."""

    def composed(experiment):
        cfg = compose_config([f"experiment={experiment}", "run_dir=/tmp/unused"])
        return OmegaConf.to_container(cfg, resolve=True)

    ppoc = composed("snake_ppoc")
    for name, own in [
        ("snake_moc", {"algo.name", "algo.loss._target_", "algo.loss.eta"}),
        ("snake_ioc", {"algo.name", "algo.loss._target_", "algo.interest"}),
    ]:
        assert {k for k, _, _ in config_differences(ppoc, composed(name))} == own, name
    own = {"algo.name", "algo.loss._target_", "algo.interest", "algo.loss.interest_coeff"}
    oc, ioc = composed("four_rooms_oc"), composed("four_rooms_ioc")
    assert {k for k, _, _ in config_differences(oc, ioc)} == own


def test_mujoco_preset_settings():
    cfg = compose_config(["experiment=mujoco_ppo", "run_dir=/tmp/unused"])
    assert cfg.env.factory.env_name == "Hopper-v5" and cfg.total_frames == 1_000_000
    assert cfg.collector.frames_per_batch == 2048 and cfg.env.num_envs == 1
    assert (cfg.algo.epochs, cfg.algo.minibatch_size, cfg.algo.lr) == (10, 64, 3e-4)
    assert cfg.env.normalize_observations and cfg.env.scale_rewards
    assert cfg.env.reward_gamma == cfg.algo.gamma == 0.99


SMOKE = [
    "collector.frames_per_batch=64",
    "total_frames=128",
    "algo.minibatch_size=32",
    "algo.epochs=2",
    "collector.reset_at_each_iter=true",
    "eval.every=1",
    "eval.episodes=1",
    "eval.max_steps=20",
    "checkpoint.every=1",
    "progress_bar=false",
]


def stats_of(state: dict) -> dict[str, torch.Tensor]:
    return {
        f"{path}{name}": value
        for path, sub in state["env_task_state"].items()
        for name, value in _leaves(sub)
    }


@pytest.mark.parametrize("preset", ["mujoco_ppo", "mujoco_ppoc"])
def test_mujoco_preset_trains_checkpoints_resumes_and_evaluates_with_its_statistics(
    tmp_path, preset
):
    overrides = [f"experiment={preset}", *SMOKE]
    straight, split = tmp_path / "straight", tmp_path / "split"
    run(compose_config([*overrides, f"run_dir={straight}"]))
    state = load_checkpoint(straight / "checkpoints" / "last.pt")  # weights_only=True
    assert state["counters"]["iteration"] == 2
    stats = stats_of(state)
    # observation and reward statistics, plain tensors, moved by the 128 training frames
    assert all(isinstance(v, torch.Tensor) for v in stats.values())
    counts = {k: v.item() for k, v in stats.items() if k.endswith(".count")}
    assert len(counts) == 2 and min(counts.values()) >= 128, counts
    assert any(k.endswith(".observation.mean") and v.abs().sum() > 0 for k, v in stats.items())

    # a resumed run continues from them (Gymnasium's own RNG is not checkpointed, so the
    # values differ from the uninterrupted run's; the counts show where they started from):
    # one reset (reset_at_each_iter) + 64 steps + the resets after episode ends
    run(compose_config([*overrides, f"run_dir={split}", "max_iterations=1"]))
    half = stats_of(load_checkpoint(split / "checkpoints" / "last.pt"))
    resume = f"resume={split / 'checkpoints' / 'last.pt'}"
    run(compose_config([*overrides, f"run_dir={split / 'resumed'}", resume]))
    resumed = stats_of(load_checkpoint(split / "resumed" / "checkpoints" / "last.pt"))
    obs_key = next(k for k in stats if k.endswith(".observation.count"))
    reward_key = next(k for k in stats if k.endswith(".count") and k != obs_key)
    assert half[reward_key].item() == pytest.approx(PRIOR_COUNT + 64)
    assert resumed[reward_key].item() == pytest.approx(half[reward_key].item() + 64)
    assert half[obs_key] + 65 <= resumed[obs_key] <= half[obs_key] + 65 + 64

    # load_policy sees the saved statistics; evaluating leaves them as they are
    experiment, _ = load_policy(straight / "checkpoints" / "last.pt")
    try:
        assert_same_state(state["env_task_state"], collect_task_state(experiment.env))
        evaluate(experiment.env, experiment.algorithm.policy, max_steps=20, episodes=1)
        assert_same_state(state["env_task_state"], collect_task_state(experiment.env))
    finally:
        experiment.close()


@pytest.mark.parametrize("exploration", ["deterministic", "random"])
def test_optionrl_eval_uses_the_saved_statistics_and_does_not_update_them(
    tmp_path, monkeypatch, exploration
):
    run(compose_config(["experiment=mujoco_ppo", *SMOKE, f"run_dir={tmp_path}"]))
    ckpt = tmp_path / "checkpoints" / "last.pt"
    saved = load_checkpoint(ckpt)["env_task_state"]
    seen = []

    def recording_evaluate(env, policy, **kwargs):
        seen.append(collect_task_state(env))
        metrics = evaluate(env, policy, **kwargs)
        seen.append(collect_task_state(env))
        return metrics

    monkeypatch.setattr(eval_app, "evaluate", recording_evaluate)
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        overrides = [
            f"checkpoint={ckpt}",
            "episodes=1",
            "max_steps=20",
            f"exploration={exploration}",
        ]
        cfg = compose("eval", overrides=[*overrides, f"output={tmp_path / 'm.json'}"])
        metrics = eval_app.run_eval(cfg)
    assert "eval/episode_return" in metrics and len(seen) == 2
    for state in seen:
        assert_same_state(saved, state)
