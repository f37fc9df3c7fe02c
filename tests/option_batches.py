"""What the tests that reduce a one-option loss to TorchRL's ``ClipPPOLoss`` (PPOC, DAC) share:
the agent and a batch it just acted on, the TorchRL loss, and the gradients compared."""

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded, Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import ClipPPOLoss

from optionrl.modules import build_option_agent


def single_option_batch(distribution: str, seed: int = 0, n: int = 64):
    """``(agent, batch)``: a 1-option agent over 5-d observations (4 discrete actions, or a 3-d
    box) and ``n`` steps it sampled, with the behaviour log-probs perturbed so that some ratios
    are clipped, and random ``advantage`` and ``value_target``."""
    torch.manual_seed(seed)
    spec = Categorical(4) if distribution == "categorical" else Bounded(-2, 2, shape=(3,))
    agent = build_option_agent(5, spec, 1, hidden=(32, 32), distribution=distribution)
    td = TensorDict(
        {
            "observation": torch.randn(n, 5),
            "prev_option": torch.zeros(n, dtype=torch.int64),
            "is_init": torch.rand(n, 1) < 0.1,
        },
        batch_size=[n],
    )
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        agent.executor(td)
    td["action_log_prob"] = td["action_log_prob"] + 0.4 * torch.randn(n)
    td["advantage"] = torch.randn(n, 1)
    td["value_target"] = torch.randn(n, 1)
    return agent, td.exclude("next")


def torchrl_clip_ppo(agent, entropy: bool, normalize_advantage: bool) -> ClipPPOLoss:
    """TorchRL's ``ClipPPOLoss`` on the agent's intra-option policy and critic network (clip
    0.2, entropy 0.01 if ``entropy``, critic coefficient 1): what a one-option loss reduces to."""
    critic = TensorDictModule(
        agent.critic.module, in_keys=["observation"], out_keys=["state_value"]
    )
    return ClipPPOLoss(
        agent.policy,
        critic,
        clip_epsilon=0.2,
        entropy_bonus=entropy,
        entropy_coeff=0.01,
        critic_coeff=1.0,
        normalize_advantage=normalize_advantage,
        functional=False,
    )


def policy_and_critic_gradients(agent, out) -> list[torch.Tensor]:
    """The gradients of the sum of a loss output's ``loss_*`` terms on the intra-option policy's
    and the critic's parameters."""
    agent.zero_grad()
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    return [p.grad.clone() for p in [*agent.policy.parameters(), *agent.critic.parameters()]]


def acted_batch(agent, obs_dim: int, n: int, seed: int):
    """``n`` steps the option ``agent`` sampled at random ``obs_dim``-d observations (random
    ``prev_option``, about 20% episode starts), with random ``advantage``, ``value_target``,
    ``option_advantage`` and ``master_advantage``: the input of one loss call."""
    torch.manual_seed(seed)
    td = TensorDict(
        {
            "observation": torch.randn(n, obs_dim),
            "prev_option": torch.randint(0, agent.critic.n_options, (n,)),
            "is_init": torch.rand(n, 1) < 0.2,
        },
        batch_size=[n],
    )
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        agent.executor(td)
    for key in ("advantage", "value_target", "option_advantage", "master_advantage"):
        td[key] = torch.randn(n, 1)
    return td.exclude("next")


def moc_input(agent, obs_dim: int, n: int, seed: int):
    """:func:`acted_batch` as one ``[1, n]`` trajectory with random next observations and
    rewards, no episode end, and no advantages: the input of a ``MOCLoss`` that computes its own
    per-option targets."""
    td = acted_batch(agent, obs_dim=obs_dim, n=n, seed=seed).unsqueeze(0)
    td["next"] = td.select("observation").clone()
    td["next", "observation"] = torch.randn_like(td["observation"])
    td["next", "reward"] = torch.randn(*td.shape, 1)
    td["next", "done"] = torch.zeros(*td.shape, 1, dtype=torch.bool)
    td["next", "terminated"] = torch.zeros(*td.shape, 1, dtype=torch.bool)
    return td.exclude("advantage", "value_target", "option_advantage")
