"""Option modules: networks, encodings, executor behaviour switches, agent factory, errors."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl import make_option_transforms
from optionrl.modules import (
    PART_NAMES,
    EpsilonGreedyOptionPolicy,
    OptionAgent,
    OptionConditionedMLP,
    OptionEncoding,
    OptionExecutor,
    OptionFeature,
    build_option_agent,
    freeze,
)
from optionrl.modules.executor import sample_categorical


def _td(n=6, obs_dim=4, n_options=3, init=None):
    torch.manual_seed(1)
    return TensorDict(
        {
            "observation": torch.randn(n, obs_dim),
            "prev_option": torch.arange(n) % n_options,
            "is_init": (torch.arange(n) == 0 if init is None else init).unsqueeze(-1),
        },
        batch_size=[n],
    )


def test_option_encoding_one_hot_and_table():
    option = torch.tensor([2, 0])
    assert torch.equal(OptionEncoding(3)(option), torch.tensor([[0.0, 0, 1], [1, 0, 0]]))
    kf = OptionEncoding(3, [0.5, 1.0, 1.5])
    assert torch.equal(kf(option), torch.tensor([[1.5], [0.5]]))
    with pytest.raises(ValueError, match="shape"):
        OptionEncoding(3, [1.0, 2.0])


def test_shared_net_sees_the_option_only_through_its_features():
    torch.manual_seed(0)
    net = OptionConditionedMLP(4, 3, 2, hidden=(8,), option_features=[1.0, 1.0, 2.0])
    obs = torch.randn(5, 4)
    same = net(obs, torch.zeros(5, dtype=torch.long)), net(obs, torch.ones(5, dtype=torch.long))
    assert torch.equal(*same)
    assert not torch.allclose(same[0], net(obs, torch.full((5,), 2)))


def test_per_option_heads_select_the_head_of_the_option():
    torch.manual_seed(0)
    net = OptionConditionedMLP(4, 3, 2, hidden=(8,), parameterisation="per_option_heads")
    obs, option = torch.randn(5, 4), torch.tensor([0, 2, 1, 2, 0])
    trunk = net.body(obs)
    weight, bias = net.heads.weight.view(3, 2, 8), net.heads.bias.view(3, 2)
    expected = torch.stack([weight[w] @ trunk[i] + bias[w] for i, w in enumerate(option)])
    torch.testing.assert_close(net(obs, option), expected)


@pytest.mark.parametrize("parameterisation", ["shared", "per_option_heads"])
def test_networks_reject_unknown_options_and_wrong_observation_width(parameterisation):
    net = OptionConditionedMLP(4, 3, 2, hidden=(8,), parameterisation=parameterisation)
    with pytest.raises(ValueError, match=r"unknown option index.*\[0, 2\].*max=3"):
        net(torch.zeros(2, 4), torch.tensor([0, 3]))
    with pytest.raises(ValueError, match="integer"):
        net(torch.zeros(2, 4), torch.tensor([0.0, 1.0]))
    with pytest.raises(ValueError, match=r"expects 4 features.*\(2, 5\)"):
        net(torch.zeros(2, 5), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="parameterisation"):
        OptionConditionedMLP(4, 3, 2, parameterisation="tree")


def test_executor_writes_the_contract_keys_and_switches_only_when_allowed():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16,))
    with set_exploration_type(ExplorationType.RANDOM):
        td = agent.executor(_td())
    for key in ["option", "termination", "termination_prob", "option_log_prob"]:
        assert key in td.keys()
    # the softmax pi_Omega does not read Q_Omega, so acting skips the critic unless asked
    assert "option_values" not in td.keys() and "option_values" not in agent.executor.out_keys
    assert td["option"].dtype == torch.int64 and td["option"].shape == (6,)
    assert td["termination"].dtype == torch.bool and not td["termination"][0]
    a = agent
    asked = OptionExecutor(
        a.policy, a.termination, a.option_policy, a.critic, write_option_values=True
    )
    with set_exploration_type(ExplorationType.RANDOM):
        q = asked(_td())["option_values"]
    torch.testing.assert_close(q, a.critic.values([_td()["observation"]]))
    assert torch.equal(td["next", "prev_option"], td["option"])
    keep = ~td["termination"] & ~td["is_init"].squeeze(-1)
    assert torch.equal(td["option"][keep], td["prev_option"][keep])
    expected = agent.option_policy.get_dist(td).log_prob(td["option"])
    torch.testing.assert_close(td["option_log_prob"], expected)


def test_deterministic_mode_takes_the_mode_of_every_distribution():
    torch.manual_seed(0)
    agent = build_option_agent(
        4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16,), distribution="normal"
    )
    td = _td(n=64)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = agent.executor(td.clone())
    beta = agent.termination.prob([td["observation"]], td["prev_option"])
    is_init = td["is_init"].squeeze(-1)
    assert torch.equal(out["termination"], (beta > 0.5) & ~is_init)
    greedy = agent.option_policy.get_dist(td).probs.argmax(-1)
    switch = out["termination"] | is_init
    assert torch.equal(out["option"], torch.where(switch, greedy, td["prev_option"]))
    assert torch.equal(out["action"], out["loc"])


def test_termination_disabled_never_switches_and_fixed_option_overrides():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16,))
    agent.executor.termination_enabled = False
    with set_exploration_type(ExplorationType.RANDOM):
        td = agent.executor(_td())
    assert not td["termination"].any() and (td["termination_prob"] == 0).all()
    assert torch.equal(td["option"][1:], td["prev_option"][1:])
    agent.executor.fixed_option = 1
    with set_exploration_type(ExplorationType.RANDOM):
        td = agent.executor(_td())
    assert (td["option"] == 1).all() and (td["option_log_prob"] == 0).all()
    agent.executor.fixed_option = np.int64(2)
    assert agent.executor.fixed_option == 2 and type(agent.executor.fixed_option) is int
    for bad in (3, -1, 1.0, True):
        with pytest.raises(ValueError, match="fixed_option"):
            agent.executor.fixed_option = bad


def test_executor_rejects_unknown_previous_option_and_bad_observations():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(16,))
    td = _td()
    td["prev_option"][2] = 7
    with pytest.raises(ValueError, match="unknown option index"):
        agent.executor(td)
    td = _td()
    td["prev_option"][0] = 7  # ignored: is_init there
    agent.executor(td)
    with pytest.raises(ValueError, match="observation shape mismatch"):
        agent.executor(_td(obs_dim=5))


def test_option_feature_maps_the_option_to_its_table_value():
    td = TensorDict(option=torch.tensor([2, 0, 1]), batch_size=[3])
    OptionFeature([0.5, 1.0, 1.5], out_key="kf")(td)
    assert torch.equal(td["kf"], torch.tensor([1.5, 0.5, 1.0]))
    with pytest.raises(ValueError, match="unknown option index"):
        OptionFeature([0.5, 1.0])(td)
    with pytest.raises(ValueError, match="table"):
        OptionFeature([])


def test_epsilon_greedy_option_policy_probabilities():
    policy = EpsilonGreedyOptionPolicy(4, epsilon=0.2)
    q = torch.tensor([[0.0, 3.0, 1.0, -1.0]])
    torch.testing.assert_close(policy.probs(q), torch.tensor([[0.05, 0.85, 0.05, 0.05]]))
    with pytest.raises(ValueError, match="option_values"):
        policy.dist([], None)
    with pytest.raises(ValueError, match="epsilon"):
        EpsilonGreedyOptionPolicy(4, epsilon=1.5)
    agent = build_option_agent(4, Categorical(3), 4, hidden=(8,), option_policy="epsilon_greedy")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = agent.executor(_td(n_options=4))
    assert torch.equal(td["option"][0], td["option_values"][0].argmax())
    assert td["action"].dtype == torch.int64
    a = agent
    with pytest.raises(ValueError, match="reads option_values"):
        OptionExecutor(
            a.policy, a.termination, a.option_policy, a.critic, write_option_values=False
        )


def test_factory_reads_composite_specs_and_validates():
    spec = Composite(observation=Unbounded(shape=(3,)), goal=Unbounded(shape=(2,)))
    agent = build_option_agent(
        spec, Bounded(-2, 2, shape=(1,)), 2, hidden=(8,), observation_keys=("observation", "goal")
    )
    td = TensorDict(
        observation=torch.randn(4, 3),
        goal=torch.randn(4, 2),
        prev_option=torch.zeros(4, dtype=torch.long),
        is_init=torch.ones(4, 1, dtype=torch.bool),
        batch_size=[4],
    )
    with set_exploration_type(ExplorationType.RANDOM):
        out = agent.executor(td)
    assert out["action"].abs().max() <= 2
    with pytest.raises(ValueError, match="not in the observation spec"):
        build_option_agent(spec, Bounded(-1, 1, shape=(1,)), 2, observation_keys=("pixels",))
    with pytest.raises(ValueError, match="n_options"):
        build_option_agent(3, Bounded(-1, 1, shape=(1,)), 0)
    with pytest.raises(ValueError, match="Categorical action spec"):
        build_option_agent(3, Bounded(-1, 1, shape=(1,)), 2, distribution="categorical")
    with pytest.raises(ValueError, match="n_options"):
        make_option_transforms(0)


def test_parts_by_name_and_freeze():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(8,))
    sizes = {name: sum(p.numel() for p in agent.parameters_of(name)) for name in PART_NAMES}
    assert all(v > 0 for v in sizes.values())
    assert sum(sizes.values()) == sum(p.numel() for p in agent.parameters())
    agent.set_trainable("critic", False)
    assert not any(p.requires_grad for p in agent.parameters_of("critic"))
    assert all(p.requires_grad for p in agent.parameters_of("termination"))
    freeze(agent.policy)
    assert not any(p.requires_grad for p in agent.parameters_of("intra_option_policy"))
    with pytest.raises(ValueError, match="unknown agent part"):
        agent.parameters_of("actor")


def test_executor_composes_with_option_feature():
    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(8,))
    kf = [0.5, 1.0, 1.5]
    policy = TensorDictSequential(agent.executor, OptionFeature(kf, out_key="kf"))
    assert "kf" in policy.out_keys and ("next", "prev_option") in policy.out_keys
    with set_exploration_type(ExplorationType.RANDOM):
        td = policy(_td())
    assert torch.equal(td["kf"], torch.tensor(kf)[td["option"]])


def test_gumbel_max_sampler_has_the_categorical_law():
    torch.manual_seed(0)
    probs = torch.tensor([0.1, 0.2, 0.3, 0.4, 0.0])
    draws = sample_categorical(probs.log().expand(40000, 5))
    freq = torch.bincount(draws, minlength=5).float() / draws.numel()
    # 4 sigma of a binomial proportion with n = 40000 is < 0.01
    torch.testing.assert_close(freq, probs, atol=0.01, rtol=0)
    assert freq[-1] == 0


class _UniformOptionPolicy:
    """A custom pi_Omega that implements OptionPolicyPart and nothing else."""

    def __init__(self, n_options, observation_keys=("observation",)):
        self.n_options = n_options
        self.observation_keys = observation_keys

    def dist(self, observations, option_values=None):
        batch = observations[0].shape[:-1]
        return torch.distributions.Categorical(logits=torch.zeros(*batch, self.n_options))


class _NoKeysOptionPolicy:
    """The same without ``observation_keys``: used to be read with getattr(..., [])."""

    n_options = 3

    def dist(self, observations, option_values=None):
        raise AssertionError("never reached")


def test_parts_are_checked_against_their_protocols_at_construction():
    from optionrl import CriticPart, IntraOptionPart, OptionPolicyPart, TerminationPart
    from optionrl.objectives import OptionGAE, PPOCLoss

    agent = build_option_agent(4, Bounded(-1, 1, shape=(2,)), 3, hidden=(8,))
    parts = dict(
        policy=agent.policy,
        termination=agent.termination,
        option_policy=agent.option_policy,
        critic=agent.critic,
    )
    for part, protocol in zip(
        parts.values(),
        (IntraOptionPart, TerminationPart, OptionPolicyPart, CriticPart),
        strict=True,
    ):
        assert isinstance(part, protocol)
    eps = EpsilonGreedyOptionPolicy(3)
    assert isinstance(eps, OptionPolicyPart) and eps.observation_keys == []

    bad = _NoKeysOptionPolicy()
    assert not isinstance(bad, OptionPolicyPart)
    message = r"option_policy: _NoKeysOptionPolicy does not implement OptionPolicyPart; missing: "
    message += r"observation_keys"
    with pytest.raises(TypeError, match=message):
        OptionExecutor(agent.policy, agent.termination, bad)
    with pytest.raises(TypeError, match=message):
        OptionAgent(agent.policy, agent.termination, bad, agent.critic)
    with pytest.raises(TypeError, match=message):
        OptionGAE(
            gamma=0.9,
            lmbda=0.9,
            critic=agent.critic,
            termination=agent.termination,
            option_policy=bad,
        )
    with pytest.raises(TypeError, match="termination: Linear does not implement TerminationPart"):
        OptionExecutor(agent.policy, torch.nn.Linear(2, 2), agent.option_policy)
    with pytest.raises(TypeError, match=r"policy: .* missing: .*get_dist"):
        PPOCLoss(policy=agent.termination, **{k: v for k, v in parts.items() if k != "policy"})
    with pytest.raises(TypeError, match="observation_keys must be a sequence of keys"):
        OptionExecutor(agent.policy, agent.termination, _UniformOptionPolicy(3, "observation"))

    # a custom part that implements the protocol (and nothing more) is enough to act
    executor = OptionExecutor(agent.policy, agent.termination, _UniformOptionPolicy(3))
    td = executor(_td())
    assert td["option"].shape == (6,)
    torch.testing.assert_close(td["option_log_prob"], torch.full((6,), -np.log(3.0)))
