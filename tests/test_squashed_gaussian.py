"""The acting step's squashed-Gaussian draw equals TorchRL's TanhNormal bit for bit."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, NormalParamExtractor, ProbabilisticActor, TanhNormal

from optionrl.modules import OptionConditionedMLP
from optionrl.modules.intra_option import IntraOptionPolicy
from optionrl.modules.squashed_gaussian import SquashedGaussianSampler, TanhNormalActor

BOUNDS = [
    (torch.full((3,), -1.0), torch.full((3,), 1.0)),  # TorchRL applies no affine map here
    (torch.tensor([-2.0, -1.0, 0.0]), torch.tensor([2.0, 0.5, 3.0])),
]


@pytest.mark.parametrize("low, high", BOUNDS)
@pytest.mark.parametrize("shape", [(3,), (5, 3), (2, 4, 3)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sampler_equals_tanh_normal_rsample_and_log_prob(low, high, shape, dtype):
    loc = 3 * torch.randn(shape, dtype=dtype)  # far into the saturated tanh, too
    scale = torch.rand(shape, dtype=dtype) + 0.05
    low, high = low.to(dtype), high.to(dtype)
    torch.manual_seed(7)
    expected = TanhNormal(loc, scale, low=low, high=high).rsample_and_log_prob()
    torch.manual_seed(7)
    action, log_prob = SquashedGaussianSampler(low, high)(loc, scale)
    assert torch.equal(action, expected[0])
    assert torch.equal(log_prob, expected[1])


def test_sampler_refuses_empty_bounds():
    with pytest.raises(ValueError, match="high > low"):
        SquashedGaussianSampler(torch.tensor([0.0, 1.0]), torch.tensor([1.0, 1.0]))


def _same_outputs(policy, td, sampler_owner):
    """The policy's RANDOM step with the sampler and through TorchRL's distribution."""
    torch.manual_seed(3)
    with set_exploration_type(ExplorationType.RANDOM):
        lean = policy(td.clone())
    sampler, sampler_owner.sampler = sampler_owner.sampler, None
    try:
        torch.manual_seed(3)
        with set_exploration_type(ExplorationType.RANDOM):
            reference = policy(td.clone())
    finally:
        sampler_owner.sampler = sampler
    assert set(lean.keys(True, True)) == set(reference.keys(True, True))
    for key in reference.keys(True, True):
        assert torch.equal(lean[key], reference[key]), key


@pytest.mark.parametrize("batch", [(), (1,), (6,)])
def test_intra_option_policy_acting_step_is_torchrl_s(batch):
    net = OptionConditionedMLP(4, 3, 4, hidden=(8,))
    policy = IntraOptionPolicy(net, action_low=torch.tensor([-2.0, 0.0]), action_high=2.0)
    td = TensorDict(
        observation=torch.randn(*batch, 4), option=torch.randint(0, 3, batch), batch_size=batch
    )
    with torch.no_grad():
        _same_outputs(policy, td, policy)
    # with gradients too (the sampler path is differentiable like rsample)
    _same_outputs(policy, td, policy)


def _flat_params(in_dim: int, act_dim: int) -> TensorDictModule:
    net = nn.Sequential(
        MLP(in_features=in_dim, out_features=2 * act_dim, num_cells=[8]), NormalParamExtractor()
    )
    return TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])


def test_flat_actor_acting_step_and_state_dict_are_torchrl_s():
    spec = Bounded(torch.tensor([-1.0, -3.0]), torch.tensor([1.0, 2.0]), shape=(2,))
    params = _flat_params(5, 2)
    actor = TanhNormalActor(params, spec)
    td = TensorDict(observation=torch.randn(7, 5), batch_size=[7])
    with torch.no_grad():
        _same_outputs(actor, td, actor)
    reference = ProbabilisticActor(
        _flat_params(5, 2),
        in_keys=["loc", "scale"],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=True,
    )
    # the same checkpoint layout: the sampler holds no state
    assert list(actor.state_dict()) == list(reference.state_dict())


def test_deterministic_step_keeps_the_torchrl_path():
    spec = Bounded(-1.0, 1.0, shape=(2,))
    actor = TanhNormalActor(_flat_params(3, 2), spec)
    td = TensorDict(observation=torch.randn(4, 3), batch_size=[4])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = actor(td.clone())
        loc = out["loc"]
    assert torch.allclose(out["action"], loc.tanh(), atol=1e-6)
