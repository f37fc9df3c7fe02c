"""A plain-torch PPO loop: the floor of the Python/torch stack for ``benchmarks.end_to_end``.

No TensorDict, no TorchRL, no optionrl: Gymnasium, ``torch.nn`` and a hand-written update, with
the networks and the update schedule of ``experiment=mujoco_ppo`` (conf/experiment/
mujoco_ppo.yaml, which cites its sources), so that its frames per second bound what the
library's own PPO on the same settings could reach:

- one env; observations normalised by running statistics (Gymnasium ``NormalizeObservation``,
  epsilon 1e-8) and clipped to [-10, 10]; rewards scaled by the running standard deviation of
  the discounted return (Gymnasium ``NormalizeReward``, gamma 0.99) and clipped to [-10, 10];
- actor: a 2x64 tanh MLP writing (loc, raw scale); scale = softplus(raw + inv_softplus(1 -
  1e-4)) + 1e-4, the TorchRL ``biased_softplus_1.0`` mapping; a = low + (high - low)(tanh(u) +
  1)/2 with u ~ N(loc, scale), the tanh-squashed Gaussian of ``IntraOptionPolicy``;
- critic: a 2x64 tanh MLP V(s); GAE (gamma 0.99, lambda 0.95) on 2048-step batches; episodes
  continue across batches;
- 10 epochs of shuffled minibatches of 64: clipped surrogate (epsilon 0.2) with the advantage
  normalised per minibatch, value loss 0.25 (V - G)^2, no entropy bonus, one Adam (3e-4) over
  both networks, gradient norm clipped to 0.5.

The log-density of the squashed Gaussian is computed in closed form:
log p(a) = log N(u; loc, scale) - sum_i log(1 - tanh(u_i)^2) - sum_i log((high_i - low_i) / 2),
with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)).

``train(env_name, frames, seed)`` returns, per batch, the seconds spent collecting, estimating
advantages and updating, and the last finished episode's (unnormalised) return.
"""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

HIDDEN = 64
FRAMES_PER_BATCH = 2048
EPOCHS = 10
MINIBATCH = 64
GAMMA, LAMBDA = 0.99, 0.95
CLIP_EPSILON = 0.2
CRITIC_COEFF = 0.25
LR = 3e-4
MAX_GRAD_NORM = 0.5
SCALE_LB = 1e-4
_SCALE_BIAS = math.log(math.expm1(1.0 - SCALE_LB))  # inv_softplus(1 - lb): scale(0) = 1


def mlp(in_dim: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(in_dim, HIDDEN),
        nn.Tanh(),
        nn.Linear(HIDDEN, HIDDEN),
        nn.Tanh(),
        nn.Linear(HIDDEN, out_dim),
    )


class SquashedGaussianActor(nn.Module):
    """(loc, scale) of u, and the action and log-density of a = low + (high - low)(tanh u + 1)/2."""

    def __init__(self, obs_dim: int, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.net = mlp(obs_dim, 2 * len(low))
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("half_range", torch.as_tensor((high - low) / 2, dtype=torch.float32))

    def params(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = self.net(obs).chunk(2, -1)
        return loc, nn.functional.softplus(raw + _SCALE_BIAS) + SCALE_LB

    def log_prob(self, loc: torch.Tensor, scale: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        gaussian = -((u - loc) ** 2) / (2 * scale**2) - scale.log() - 0.5 * math.log(2 * math.pi)
        log_det = 2 * (math.log(2.0) - u - nn.functional.softplus(-2 * u)) + self.half_range.log()
        return (gaussian - log_det).sum(-1)

    def action(self, u: torch.Tensor) -> torch.Tensor:
        return self.low + self.half_range * (torch.tanh(u) + 1)


def make_env(env_name: str, seed: int) -> gym.Env:
    env = gym.make(env_name)
    env = gym.wrappers.NormalizeObservation(env)
    env = gym.wrappers.TransformObservation(
        env, lambda o: np.clip(o, -10, 10), env.observation_space
    )
    env = gym.wrappers.NormalizeReward(env, gamma=GAMMA)
    env = gym.wrappers.TransformReward(env, lambda r: float(np.clip(r, -10, 10)))
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def advantages(
    rewards: torch.Tensor, values: torch.Tensor, next_values: torch.Tensor, dones: torch.Tensor
) -> torch.Tensor:
    """GAE: A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}, delta_t = r_t + gamma (1 -
    terminated_t) V(s_{t+1}) - V(s_t); ``dones`` ends the recursion, ``next_values`` are 0
    where the episode terminated."""
    deltas = rewards + GAMMA * next_values - values
    out = torch.empty_like(deltas)
    running = 0.0
    for t in range(len(deltas) - 1, -1, -1):
        running = float(deltas[t]) + GAMMA * LAMBDA * (1.0 - float(dones[t])) * running
        out[t] = running
    return out


def train(env_name: str, frames: int, seed: int = 0) -> dict[str, Any]:
    """Train PPO for ``frames`` frames (whole batches); per batch, the clocks of its phases."""
    torch.manual_seed(seed)
    env = make_env(env_name, seed)
    obs_dim = env.observation_space.shape[0]
    actor = SquashedGaussianActor(obs_dim, env.action_space.low, env.action_space.high)
    critic = mlp(obs_dim, 1)
    params = [*actor.parameters(), *critic.parameters()]
    optimizer = torch.optim.Adam(params, lr=LR)
    obs, _ = env.reset(seed=seed)
    batches: list[dict[str, float]] = []
    returns: list[float] = []
    done_frames = 0
    while done_frames < frames:
        start = time.perf_counter()
        batch_obs = torch.empty(FRAMES_PER_BATCH, obs_dim)
        batch_u = torch.empty(FRAMES_PER_BATCH, len(env.action_space.low))
        batch_logp = torch.empty(FRAMES_PER_BATCH)
        rewards = torch.empty(FRAMES_PER_BATCH)
        dones = torch.empty(FRAMES_PER_BATCH)
        terminated_at = torch.zeros(FRAMES_PER_BATCH, dtype=torch.bool)
        next_obs = torch.empty(FRAMES_PER_BATCH, obs_dim)
        for t in range(FRAMES_PER_BATCH):
            obs_t = torch.as_tensor(obs, dtype=torch.float32)
            with torch.no_grad():
                loc, scale = actor.params(obs_t)
                u = loc + scale * torch.randn_like(loc)
                logp = actor.log_prob(loc, scale, u)
                action = actor.action(u)
            obs, reward, terminated, truncated, info = env.step(action.numpy())
            batch_obs[t], batch_u[t], batch_logp[t], rewards[t] = obs_t, u, logp, reward
            next_obs[t] = torch.as_tensor(obs, dtype=torch.float32)
            dones[t] = float(terminated or truncated)
            terminated_at[t] = terminated
            if terminated or truncated:
                returns.append(float(info["episode"]["r"]))
                obs, _ = env.reset()
        collected = time.perf_counter()
        with torch.no_grad():
            values = critic(batch_obs).squeeze(-1)
            next_values = critic(next_obs).squeeze(-1).masked_fill(terminated_at, 0.0)
            adv = advantages(rewards, values, next_values, dones)
            value_targets = adv + values
        estimated = time.perf_counter()
        for _ in range(EPOCHS):
            for index in torch.randperm(FRAMES_PER_BATCH).split(MINIBATCH):
                loc, scale = actor.params(batch_obs[index])
                ratio = (actor.log_prob(loc, scale, batch_u[index]) - batch_logp[index]).exp()
                a = adv[index]
                a = (a - a.mean()) / (a.std() + 1e-8)
                surrogate = torch.min(
                    ratio * a, ratio.clamp(1 - CLIP_EPSILON, 1 + CLIP_EPSILON) * a
                )
                value = critic(batch_obs[index]).squeeze(-1)
                loss = (
                    -surrogate.mean() + CRITIC_COEFF * ((value - value_targets[index]) ** 2).mean()
                )
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(params, MAX_GRAD_NORM)
                optimizer.step()
        learned = time.perf_counter()
        batches.append(
            {
                "collect_s": collected - start,
                "advantage_s": estimated - collected,
                "update_s": learned - estimated,
            }
        )
        done_frames += FRAMES_PER_BATCH
    env.close()
    return {
        "frames": done_frames,
        "batches": batches,
        "episode_return": returns[-1] if returns else None,
    }
