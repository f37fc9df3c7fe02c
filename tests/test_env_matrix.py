"""Every kind of env, every algorithm: trains, resumes and evaluates through the CLI, and trains
through the Python API's documented path (issue 35, section 1).

- the matrix {ppo, ppoc, oc, dac, moc, ioc} x {CartPole-v1 (Gymnasium ``Discrete``, a one-hot
  action), Pendulum-v1 (a bounded ``Box``), dm_control cartpole/swingup (``env=dmc``: float64
  specs, an observation dict), the snake (two natively batched MuJoCo snakes; each algorithm
  with a snake experiment runs that preset, ``experiment=snake_<algo>``: its stage schedule,
  curriculum and K_f options, flat PPO with K_f fixed; option-critic has none and runs
  ``env=snake_goal``)} runs one 64-frame batch, resumes with ``resume=auto`` to 128 frames and
  evaluates the checkpoint with ``optionrl-eval``'s ``run_eval``;
- one ``optionrl-train`` subprocess per env kind;
- the Python API (``GymEnv``/``DMControlEnv`` + ``prepare_env`` + ``TransformedEnv`` +
  ``make_option_transforms`` + ``build_option_agent`` + a loss + a TorchRL ``Collector``) on
  CartPole and on a dm_control task, for every option loss; ``DMControlEnv`` without
  ``prepare_env`` now stops with errors naming the fix (it was a raw float64 matmul error);
- ``conf/env/dmc.yaml``'s table of suite observation entries is dm_control's own.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf
from tiny_cli import TINY_OVERRIDES
from torchrl.collectors import Collector
from torchrl.envs import (
    DMControlEnv,
    GymEnv,
    GymWrapper,
    RewardSum,
    StepCounter,
    TransformedEnv,
)

from optionrl import (
    DACLoss,
    InterestPPOCLoss,
    MOCLoss,
    OptionCriticLoss,
    PPOCLoss,
    build_option_agent,
    make_option_transforms,
    prepare_env,
)
from optionrl.apps.eval import run_eval
from optionrl.apps.train import compose_config, run

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ["ppo", "ppoc", "oc", "dac", "moc", "ioc"]
ENVS = {
    "cartpole": ["env=gym", "env.factory.env_name=CartPole-v1"],
    "pendulum": ["env=gym", "env.factory.env_name=Pendulum-v1"],
    "dmc": ["env=dmc", "env.factory.env_name=cartpole", "env.factory.task_name=swingup"],
    # its options are its K_f values (env.option_features): no algo.n_options
    "snake": ["env=snake_goal"],
}
#: The algorithms the snake's experiments use (conf/experiment/snake_<algo>.yaml).
SNAKE_EXPERIMENTS = {
    path.stem.removeprefix("snake_") for path in (ROOT / "conf" / "experiment").glob("snake_*")
} & set(ALGOS)
TINY = TINY_OVERRIDES


def _overrides(algo: str, env: str) -> list[str]:
    if env == "snake" and algo in SNAKE_EXPERIMENTS:
        chosen = [f"experiment=snake_{algo}"]
    else:
        chosen = [f"algo={algo}", *ENVS[env]]
    option = [] if algo == "ppo" or env == "snake" else ["algo.n_options=2"]
    return [*chosen, *option, *TINY]


@pytest.mark.parametrize("env", sorted(ENVS))
@pytest.mark.parametrize("algo", ALGOS)
def test_cli_trains_resumes_and_evaluates(tmp_path, algo, env):
    overrides = [*_overrides(algo, env), f"run_dir={tmp_path}"]
    first = run(compose_config([*overrides, "total_frames=64"]))
    assert "train/loss_objective" in first
    resumed = run(compose_config([*overrides, "total_frames=128", "resume=auto"]))
    assert "train/loss_objective" in resumed
    checkpoint = tmp_path / "checkpoints" / "last.pt"
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        cfg = compose(
            "eval",
            overrides=[
                f"checkpoint={checkpoint}",
                f"output={tmp_path}/eval.json",
                "episodes=1",
                "max_steps=20",
            ],
        )
    evaluation = run_eval(cfg)
    assert evaluation["frames"] == 128, "the resumed run went on to the larger total_frames"
    assert torch.isfinite(torch.tensor(evaluation["eval/episode_return"]))


def test_the_snake_cases_run_the_snake_experiments():
    """A renamed or moved preset must not quietly turn the snake's cases into ``env=snake_goal``
    runs: the paper's method and the docs' baselines have one."""
    assert {"ppoc", "ppo", "dac", "moc", "ioc"} <= SNAKE_EXPERIMENTS
    assert _overrides("ppo", "snake")[0] == "experiment=snake_ppo"
    assert _overrides("oc", "snake")[:2] == ["algo=oc", "env=snake_goal"]


@pytest.mark.parametrize("env", sorted(ENVS))
def test_optionrl_train_subprocess(tmp_path, env):
    """The command a user types, one per env kind (``algo=ppoc``; CartPole as the issue quotes
    it, with no ``categorical_action_encoding``)."""
    cmd = [
        str(Path(sys.executable).with_name("optionrl-train")),
        *_overrides("ppoc", env),
        "total_frames=128",
        f"run_dir={tmp_path}",
    ]
    done = subprocess.run(
        cmd,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "checkpoints" / "last.pt").exists()


# -- the Python API's documented path -------------------------------------------------------


def _loss(name: str, agent):
    if name == "ppoc":
        return PPOCLoss(agent, clip_epsilon=0.2, termination_margin=0.01)
    return {
        "oc": OptionCriticLoss,
        "dac": DACLoss,
        "moc": MOCLoss,
        "ioc": InterestPPOCLoss,
    }[name](agent)


def _python_env(kind: str):
    if kind == "cartpole":  # the README's lines; a one-hot action, float32 observations
        env = TransformedEnv(GymEnv("CartPole-v1"), StepCounter(200))
    else:  # float64 specs and an observation dict -> one float32 observation
        env = prepare_env(DMControlEnv("cartpole", "swingup"))
        env.append_transform(StepCounter(200))
    env.append_transform(RewardSum())
    env.append_transform(make_option_transforms(2))
    return env


@pytest.mark.parametrize("kind", ["cartpole", "dmc"])
@pytest.mark.parametrize("name", ["ppoc", "oc", "dac", "moc", "ioc"])
def test_python_api_documented_path_trains(kind, name):
    torch.manual_seed(0)
    env = _python_env(kind)
    env.set_seed(0)
    agent = build_option_agent(
        env.observation_spec,
        env.action_spec_unbatched,
        2,
        hidden=(16,),
        option_policy="epsilon_greedy" if name == "oc" else "softmax",
        interest=name == "ioc",
    )
    loss = _loss(name, agent)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    before = [p.detach().clone() for p in agent.policy.parameters()]
    collector = Collector(env, agent.executor, frames_per_batch=64, total_frames=128)
    batches = 0
    for batch in collector:
        assert bool(env.action_spec.is_in(batch["action"][0])), "the env's own encoding"
        loss.value_estimator(batch)
        terms = loss(batch.reshape(-1))
        total = sum(v for k, v in terms.items() if k.startswith("loss_"))
        assert torch.isfinite(total)
        optim.zero_grad()
        total.backward()
        optim.step()
        batches += 1
    collector.shutdown()
    assert batches == 2
    assert any(
        not torch.equal(a, b) for a, b in zip(before, agent.policy.parameters(), strict=True)
    )


def test_dm_control_without_prepare_env_names_the_fix():
    """Was: ``RuntimeError: mat1 and mat2 must have the same dtype, but got Double and Float``
    from inside termination.py, once past the observation keys."""
    env = TransformedEnv(DMControlEnv("cartpole", "swingup"), make_option_transforms(2))
    with pytest.raises(ValueError, match=r"'observation'\] not in the observation spec") as err:
        build_option_agent(env.observation_spec, env.action_spec_unbatched, 2)
    assert "position" in str(err.value) and "velocity" in str(err.value)
    keys = ("position", "velocity")
    with pytest.raises(ValueError, match=r"float64.*optionrl\.prepare_env"):
        build_option_agent(
            env.observation_spec, env.action_spec_unbatched, 2, observation_keys=keys
        )
    # prepare_env: float32, one flat observation, and the env still takes the policy's actions
    env = prepare_env(DMControlEnv("cartpole", "swingup"))
    env = env.append_transform(make_option_transforms(2))
    agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 2, hidden=(8,))
    td = env.rollout(5, agent.executor)
    assert td["observation"].dtype == torch.float32 and td["observation"].shape == (5, 5)
    assert td["action"].dtype == torch.float32


class _PixelsEnv(gym.Env):
    """A Gymnasium env whose observation dict holds an image: nothing to concatenate it with."""

    observation_space = gym.spaces.Dict(
        pixels=gym.spaces.Box(0.0, 1.0, (3, 8, 8), np.float32),
        velocity=gym.spaces.Box(-1.0, 1.0, (2,), np.float32),
    )
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def test_prepare_env_refuses_what_it_cannot_flatten_naming_the_entries():
    with pytest.raises(ValueError, match="pixels") as err:
        prepare_env(GymWrapper(_PixelsEnv()))
    assert "(3, 8, 8)" in str(err.value) and "observation_keys" in str(err.value)


def test_prepare_env_leaves_a_ready_env_alone_and_casts_float64():
    cartpole = GymEnv("CartPole-v1")
    assert prepare_env(cartpole) is cartpole
    env = prepare_env(DMControlEnv("walker", "walk"))  # height (1), orientations (14), velocity (9)
    assert env.observation_spec["observation"].shape == (24,)
    leaves = [*env.output_spec.values(True, True), *env.input_spec.values(True, True)]
    assert all(leaf.dtype != torch.float64 for leaf in leaves)
    td = env.rand_step(env.reset())
    assert td["next", "observation"].dtype == torch.float32


# -- conf/env/dmc.yaml ---------------------------------------------------------------------------


def test_dmc_group_observation_table_is_dm_controls():
    from dm_control import suite

    table = OmegaConf.load(ROOT / "conf" / "env" / "dmc.yaml").suite_observations
    listed = {(d, t) for d in table for t in table[d]}
    for domain, task in suite.BENCHMARKING:
        spec = suite.load(domain, task).observation_spec()
        if any(len(v.shape) > 1 for v in spec.values()):
            assert (domain, task) not in listed, f"{domain}/{task} is not flat"
            continue
        assert list(table[domain][task]) == sorted(spec), f"{domain}/{task}"
    assert ("cartpole", "swingup") in listed


def test_dmc_group_reads_the_task_and_refuses_an_unlisted_one_naming_the_key(tmp_path):
    cfg = compose_config(["env=dmc", "env.factory.env_name=walker", "env.factory.task_name=walk"])
    assert list(cfg.env.transforms[0].in_keys) == ["height", "orientations", "velocity"]
    assert cfg.env.factory._target_ == "torchrl.envs.DMControlEnv"
    cfg = compose_config(["env=dmc", "env.factory.env_name=manipulator"])
    with pytest.raises(Exception, match=r"env\.suite_observations\.manipulator\.swingup"):
        OmegaConf.to_container(cfg.env, resolve=True)
    named = ["env=dmc", "env.factory.env_name=cartpole", "env.observation_entries=[position]"]
    assert list(compose_config(named).env.transforms[0].in_keys) == ["position"]
