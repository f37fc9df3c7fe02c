"""OptionExecutor in real TorchRL rollouts: a Collector over a SerialEnv of a tiny custom env.

Checks option persistence (w_t = w_{t-1} unless terminated or is_init), is_init at every
episode start, no stale option across episodes, and no mixing of option state between workers.
"""

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import ClipTransform, EnvBase, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl import make_option_transforms
from optionrl.modules import OptionExecutor, PolicyOverOptions, StageBehaviour, build_option_agent

K = 4


class EpisodeIndexEnv(EnvBase):
    """observation = [t, episode index mod K, episode length]; terminates after a fixed length."""

    def __init__(self, episode_length: int):
        super().__init__(batch_size=[])
        self.episode_length = episode_length
        self.episode = -1
        self.t = 0
        self.received_actions: list[torch.Tensor] = []
        self.observation_spec = Composite(observation=Unbounded(shape=(3,)))
        self.action_spec = Bounded(-1.0, 1.0, shape=(1,))
        self.reward_spec = Unbounded(shape=(1,))
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.full_done_spec = Composite(done=flag.clone(), terminated=flag.clone())

    def _obs(self) -> torch.Tensor:
        return torch.tensor([self.t, self.episode % K, self.episode_length], dtype=torch.float32)

    def _reset(self, tensordict):
        self.episode += 1
        self.t = 0
        false = torch.zeros(1, dtype=torch.bool)
        return TensorDict(observation=self._obs(), done=false, terminated=false.clone())

    def _step(self, tensordict):
        self.received_actions.append(tensordict["action"].clone())
        self.t += 1
        done = torch.tensor([self.t >= self.episode_length])
        return TensorDict(
            observation=self._obs(), reward=torch.zeros(1), done=done, terminated=done.clone()
        )

    def _set_seed(self, seed):
        return seed


class EpisodeIndexOptionNet(nn.Module):
    """pi_Omega logits that put (almost) all mass on option = episode index mod K."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return 50.0 * nn.functional.one_hot(obs[..., 1].long(), K).float()


class MatchBitEnv(EnvBase):
    """Batched: observe one-hot(bit), reward 1 if action == bit; fixed-length episodes."""

    def __init__(self, n_envs: int = 16, length: int = 8):
        super().__init__(batch_size=[n_envs])
        self.length = length
        self.observation_spec = Composite(observation=Unbounded(shape=(n_envs, 2)), shape=(n_envs,))
        self.action_spec = Categorical(2, shape=(n_envs,))
        self.reward_spec = Unbounded(shape=(n_envs, 1))
        flag = Categorical(2, shape=(n_envs, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=(n_envs,)
        )
        self.bit = torch.zeros(n_envs, dtype=torch.long)
        self.t = torch.zeros(n_envs, dtype=torch.long)

    def _observation(self) -> torch.Tensor:
        return torch.nn.functional.one_hot(self.bit, 2).float()

    def _reset(self, tensordict):
        mask = torch.ones(self.batch_size, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(self.batch_size)
        self.t[mask] = 0
        self.bit[mask] = torch.randint(0, 2, (int(mask.sum()),))
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        return TensorDict(
            observation=self._observation(),
            done=false,
            terminated=false.clone(),
            truncated=false.clone(),
            batch_size=self.batch_size,
        )

    def _step(self, tensordict):
        reward = (tensordict["action"] == self.bit).float().unsqueeze(-1)
        self.t += 1
        self.bit = torch.randint(0, 2, self.batch_size)
        truncated = (self.t >= self.length).unsqueeze(-1)
        return TensorDict(
            observation=self._observation(),
            reward=reward,
            done=truncated,
            terminated=torch.zeros_like(truncated),
            truncated=truncated,
            batch_size=self.batch_size,
        )

    def _set_seed(self, seed):
        torch.manual_seed(seed)
        return seed


def _collect(executor, lengths=(3, 5), frames_per_batch=40):
    def make(length):
        return lambda: TransformedEnv(EpisodeIndexEnv(length), make_option_transforms(K))

    env = SerialEnv(len(lengths), [make(n) for n in lengths])
    collector = Collector(
        env, executor, frames_per_batch=frames_per_batch, total_frames=frames_per_batch
    )
    batch = next(iter(collector))
    collector.shutdown()
    return batch


def _agent():
    torch.manual_seed(0)
    return build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), K, hidden=(16,))


def test_option_persists_and_is_init_marks_episode_starts():
    agent = _agent()
    batch = _collect(agent.executor)  # [workers, time]
    is_init = batch["is_init"].squeeze(-1)
    done = batch["next", "done"].squeeze(-1)
    option, prev = batch["option"], batch["prev_option"]
    keep = ~is_init & ~batch["termination"]
    assert torch.equal(option[keep], prev[keep])
    assert not batch["termination"][is_init].any()
    # is_init exactly after each done; prev_option at t+1 is w_t inside an episode
    assert torch.equal(is_init[:, 1:], done[:, :-1])
    assert torch.equal(prev[:, 1:][~is_init[:, 1:]], option[:, :-1][~is_init[:, 1:]])
    assert torch.equal(batch["next", "prev_option"], option)
    # the random beta of an untrained head gives switches inside episodes
    assert batch["termination"].any()


def test_no_stale_option_across_episodes_and_no_mixing_across_workers():
    """With beta disabled and pi_Omega picking the episode index, w_t must equal each worker's
    own episode index: a stale option or a mask taken from another worker breaks this."""
    agent = _agent()
    executor = OptionExecutor(
        agent.policy, agent.termination, PolicyOverOptions(EpisodeIndexOptionNet(), K)
    )
    executor.termination_enabled = False
    batch = _collect(executor, lengths=(2, 3))
    episode_index = batch["observation"][..., 1].long()
    assert torch.equal(batch["option"], episode_index)
    assert not batch["termination"].any()
    # both workers changed option at different times (different episode lengths)
    changes = batch["option"][:, 1:] != batch["option"][:, :-1]
    assert not torch.equal(changes[0], changes[1])


def test_fixed_option_in_rollout():
    agent = _agent()
    agent.executor.fixed_option = 2
    agent.executor.termination_enabled = False
    batch = _collect(agent.executor)
    assert (batch["option"] == 2).all()
    assert (batch["option_log_prob"] == 0).all()
    assert (batch["termination_prob"] == 0).all()


def test_a_stage_behaviour_set_mid_rollout_forces_switches_then_holds_the_option():
    """A fixed stage that begins mid-episode: each env's first step under it terminates its
    option for certain (beta = 1) unless it already held w*, and every later step holds w*."""
    agent = _agent()
    make = lambda: TransformedEnv(EpisodeIndexEnv(50), make_option_transforms(K))  # noqa: E731
    env = SerialEnv(2, [make, make])
    collector = Collector(env, agent.executor, frames_per_batch=20, total_frames=40)
    batches = iter(collector)
    free = next(batches)
    agent.executor.stage_behaviour = StageBehaviour(fixed_option=3, termination_enabled=False)
    batch = next(batches)  # the same episodes, continued
    collector.shutdown()
    assert (batch["option"] == 3).all() and (batch["option_log_prob"] == 0).all()
    beta, prev = batch["termination_prob"], batch["prev_option"]
    overridden = (prev != 3) & ~batch["is_init"].squeeze(-1)
    assert overridden[:, 0].any() and not overridden[:, 1:].any()
    assert torch.equal(prev[:, 0], free["option"][:, -1])  # (w_{t-1} from the free stage)
    assert (beta[overridden] == 1).all() and batch["termination"][overridden].all()
    assert (beta[~overridden] == 0).all() and not batch["termination"][~overridden].any()
    assert agent.executor.fixed_option == 3 and agent.executor.termination_enabled is False


def test_executor_needs_the_option_transforms():
    agent = _agent()
    td = TensorDict(observation=torch.zeros(2, 3), batch_size=[2])
    with pytest.raises(KeyError, match="make_option_transforms"):
        agent.executor(td)


def test_option_state_in_a_batched_env():
    """A batch-locked env with batch_size [N]: the primer expands, options persist per env."""
    torch.manual_seed(0)
    env = TransformedEnv(MatchBitEnv(n_envs=5, length=3), make_option_transforms(K))
    agent = build_option_agent(2, Categorical(2), K, hidden=(8,))
    collector = Collector(env, agent.executor, frames_per_batch=50, total_frames=50)
    batch = next(iter(collector))
    collector.shutdown()
    assert batch["option"].shape == (5, 10)
    is_init = batch["is_init"].squeeze(-1)
    assert torch.equal(is_init[:, 1:], batch["next", "done"].squeeze(-1)[:, :-1])
    keep = ~is_init & ~batch["termination"]
    assert torch.equal(batch["option"][keep], batch["prev_option"][keep])


def test_clipped_gaussian_keeps_the_sampled_action_and_its_log_prob():
    """distribution="normal" + ClipTransform: env gets clip(a), the data keeps a and log pi(a)."""
    torch.manual_seed(0)
    base = EpisodeIndexEnv(50)
    env = TransformedEnv(base, make_option_transforms(K))
    env.append_transform(ClipTransform(in_keys_inv=["action"], low=-1, high=1))
    agent = build_option_agent(
        3, Bounded(-1.0, 1.0, shape=(1,)), K, hidden=(8,), distribution="normal"
    )
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        rollout = env.rollout(40, agent.executor)
        log_prob = agent.policy.get_dist(rollout).log_prob(rollout["action"])
    assert (rollout["action"].abs() > 1).any()
    torch.testing.assert_close(rollout["action_log_prob"], log_prob)
    received = torch.stack(base.received_actions)
    torch.testing.assert_close(received, rollout["action"].clamp(-1, 1))
