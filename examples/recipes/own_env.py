"""Recipe: PPOC on your own Gymnasium env, with discrete and with continuous actions.

Two tiny ``gymnasium.Env`` classes stand for yours. Each step shows a cue s in [-1, 1]:

- ``MatchSign`` (``Discrete(2)``): reward 1 for action 1 when s > 0 and action 0 otherwise;
- ``FollowCue`` (``Box(-1, 1)``): reward 1 - |a - s|.

TorchRL's ``GymWrapper`` turns an env instance into a TorchRL env (a ``Discrete`` space becomes
a one-hot action spec, which the option agent samples as such); ``option_env`` in ``_loop.py``
adds ``prepare_env`` (float64 -> float32), the episode counters and the option state;
``build_option_agent`` reads the specs, ``PPOCLoss`` trains it (its defaults are those of
``optionrl-train algo=ppoc``). The same env runs under the CLI through a ``_target_`` factory
(docs/training.md).

    python examples/recipes/own_env.py           # both envs, 8 batches of 256 steps each
    python examples/recipes/own_env.py --quick   # 4 batches each
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from _loop import option_env, train_ppoc

from optionrl import PPOCLoss, build_option_agent

N_OPTIONS = 2
EPISODE_STEPS = 20


class CueEnv(gym.Env):
    """Shows a fresh cue s ~ U(-1, 1) every step; the subclasses pay for acting on it."""

    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def _cue(self) -> np.ndarray:
        self.cue = self.np_random.uniform(-1.0, 1.0, size=(1,)).astype(np.float32)
        return self.cue

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self._cue(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = self.reward(action)
        return self._cue(), reward, False, False, {}

    def reward(self, action: Any) -> float:
        raise NotImplementedError


class MatchSign(CueEnv):
    """Discrete actions: 1 for a positive cue, 0 otherwise."""

    action_space = gym.spaces.Discrete(2)

    def reward(self, action: Any) -> float:
        return float(int(action) == int(self.cue[0] > 0))


class FollowCue(CueEnv):
    """Continuous actions in [-1, 1]: the closer to the cue, the better."""

    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reward(self, action: Any) -> float:
        return 1.0 - float(abs(np.asarray(action).reshape(-1)[0] - self.cue[0]))


def train_on(env: gym.Env, batches: int, seed: int = 0) -> list[dict[str, float]]:
    """PPOC with ``N_OPTIONS`` options on ``env``: the per-batch records of ``train_ppoc``."""
    torch.manual_seed(seed)
    env.reset(seed=seed)
    torchrl_env = option_env(env, N_OPTIONS, EPISODE_STEPS)
    agent = build_option_agent(
        torchrl_env.observation_spec, torchrl_env.action_spec_unbatched, N_OPTIONS, hidden=(32,)
    )
    loss = PPOCLoss(agent)
    loss.make_value_estimator(gamma=0.9, lmbda=0.95)
    return train_ppoc(torchrl_env, agent, loss, batches=batches)


def main(argv: Sequence[str] | None = None) -> dict[str, list[dict[str, float]]]:
    """Train on both envs; print the reward per step of the first and last batch."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 batches per env instead of 8")
    args = parser.parse_args(argv)
    results = {}
    for env in (MatchSign(), FollowCue()):
        records = train_on(env, batches=4 if args.quick else 8)
        results[type(env).__name__] = records
        print(
            f"{type(env).__name__:<10} action space {env.action_space}: reward/step "
            f"{records[0]['reward']:.2f} -> {records[-1]['reward']:.2f}, effective options "
            f"{records[-1]['effective_options']:.2f}"
        )
    return results


if __name__ == "__main__":
    main()
