"""The declared ``in_keys`` / ``out_keys`` of every value estimator and every option loss, on
real Pendulum rollouts: exactly the entries each one reads and writes, and they follow
``set_keys``.

For each module: (a) the forward on the rollout's ``in_keys`` alone gives the outputs of the
forward on the whole rollout; (b) without any one of its ``in_keys`` the forward raises; (c) the
entries it writes are exactly its ``out_keys``; (d) after ``set_keys`` renames the keys, both
lists name the new keys and the forward on the renamed entries gives the same outputs.
"""

from collections.abc import Callable

import pytest
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl import make_option_transforms
from optionrl.modules import ObservationMLP, OptionAgent, build_option_agent
from optionrl.modules.interest import InterestFunction, with_interest
from optionrl.objectives import (
    DACLoss,
    InterestOptionCriticLoss,
    InterestPPOCLoss,
    MOCLoss,
    OptionCriticLoss,
    PPOCLoss,
)
from optionrl.objectives.base import OptionLossBase
from optionrl.objectives.value import OptionGAE

N_OPTIONS = 3
#: What a forward raises without one of its inputs: ``KeyError`` where the loss checks the entry,
#: else the first use of the ``None`` that tensordict's ``get`` returns for a missing key.
MISSING_ENTRY_ERRORS = (KeyError, AttributeError, TypeError)


def _agent(option_policy: str, interest: bool = False) -> OptionAgent:
    torch.manual_seed(0)
    env = _env()
    agent = build_option_agent(
        env.observation_spec,
        env.action_spec_unbatched,
        N_OPTIONS,
        hidden=(8,),
        option_policy=option_policy,
    )
    if not interest:
        return agent
    obs_dim = env.observation_spec["observation"].shape[-1]
    weighted = with_interest(
        agent.option_policy,
        InterestFunction(ObservationMLP(obs_dim, N_OPTIONS, hidden=(8,)), N_OPTIONS),
    )
    return OptionAgent(agent.policy, agent.termination, weighted, agent.critic)


def _env() -> TransformedEnv:
    return TransformedEnv(GymEnv("Pendulum-v1"), make_option_transforms(N_OPTIONS))


def _rollout(agent: OptionAgent) -> TensorDictBase:
    """[2, 12] steps the agent acted in Pendulum (two episodes), as a collector stores them."""
    env = _env()
    env.set_seed(0)
    torch.manual_seed(1)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        return torch.stack([env.rollout(12, agent.executor) for _ in range(2)])


#: name -> (softmax / epsilon-greedy policy over options, interest, loss built from the agent).
LOSSES: dict[str, tuple[str, bool, Callable[[OptionAgent], OptionLossBase]]] = {
    "ppoc": ("softmax", False, lambda a: PPOCLoss(a)),
    "ppoc_variant": (
        "softmax",
        False,
        lambda a: PPOCLoss(
            a,
            option_policy_steps="all",
            clip_option_policy=False,
            option_balance_coeff=0.1,
            termination_objective="diversity",
            termination_rate_coeff=1.0,
        ),
    ),
    "oc": ("epsilon_greedy", False, lambda a: OptionCriticLoss(a)),
    "oc_variant": (
        "epsilon_greedy",
        False,
        lambda a: OptionCriticLoss(
            a, state_value="max", termination_objective="diversity", termination_rate_coeff=0.5
        ),
    ),
    "dac": ("softmax", False, lambda a: DACLoss(a)),
    "dac_balance": ("softmax", False, lambda a: DACLoss(a, option_balance_coeff=0.1)),
    "moc": ("softmax", False, lambda a: MOCLoss(a)),
    "moc_balance": (
        "softmax",
        False,
        lambda a: MOCLoss(a, option_balance_coeff=0.1, termination_rate_coeff=1.0),
    ),
    "ioc": ("softmax", True, lambda a: InterestPPOCLoss(a)),
    "ioc_oc": ("epsilon_greedy", True, lambda a: InterestOptionCriticLoss(a)),
}

#: name -> (loss whose estimator it is, ``make_value_estimator`` hyperparameters).
ESTIMATORS: dict[str, tuple[str, dict[str, float]]] = {
    "option_gae": ("ppoc", {}),
    "option_gae_max": ("oc_variant", {}),
    "option_gae_diversity_bonus": ("ppoc", {"diversity_bonus": 0.5}),
    "dac_gae": ("dac", {}),
    "dac_gae_diversity_bonus": ("dac", {"diversity_bonus": 0.5}),
    "moc": ("moc", {}),
    "moc_diversity_bonus": ("moc", {"diversity_bonus": 0.5}),
}


def _loss(name: str, **hyperparams: float) -> tuple[OptionLossBase, TensorDictBase]:
    option_policy, interest, make = LOSSES[name]
    agent = _agent(option_policy, interest)
    loss = make(agent).make_value_estimator(gamma=0.9, lmbda=0.8, **hyperparams)
    return loss, _rollout(agent)


def _estimator(name: str) -> tuple[OptionGAE, TensorDictBase]:
    loss_name, hyperparams = ESTIMATORS[name]
    loss, rollout = _loss(loss_name, **hyperparams)
    return loss.value_estimator, rollout


def _seeded(module, tensordict: TensorDictBase) -> TensorDictBase:
    """``module(tensordict)`` with the global seed reset: the tanh-normal policy's entropy is a
    one-sample estimate, so two calls compare only from the same random state."""
    torch.manual_seed(2)
    return module(tensordict)


def _leaves(tensordict: TensorDictBase) -> set[NestedKey]:
    return set(tensordict.keys(include_nested=True, leaves_only=True))


def _assert_same_outputs(ours: TensorDictBase, theirs: TensorDictBase, keys: list) -> None:
    for key in keys:
        torch.testing.assert_close(ours.get(key), theirs.get(key), rtol=0, atol=0)


def _renamed(key: NestedKey, names: dict[str, str]) -> NestedKey:
    """``key`` with its last part renamed by ``names`` (``("next", "reward")`` included)."""
    if isinstance(key, str):
        return names.get(key, key)
    return (*key[:-1], names.get(key[-1], key[-1]))


def _rename_all(module, names: dict[str, str]) -> dict[str, str]:
    """``set_keys`` each accepted key in ``names`` to its new name; returns the default
    name -> new name map the entries follow."""
    defaults = {n: getattr(module.tensor_keys, n) for n in names}
    module.set_keys(**names)
    return {defaults[n]: new for n, new in names.items()}


# ---------------------------------------------------------------------------------------------
# The value estimators.
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ESTIMATORS)
def test_estimator_reads_only_its_in_keys_and_writes_exactly_its_out_keys(name):
    estimator, rollout = _estimator(name)
    assert rollout.batch_size == (2, 12)
    full = estimator(rollout.clone())
    selected = rollout.select(*estimator.in_keys, strict=True)
    assert _leaves(selected) == set(estimator.in_keys)
    out = estimator(selected)
    assert _leaves(out) - set(estimator.in_keys) == set(estimator.out_keys)  # (c)
    _assert_same_outputs(out, full, estimator.out_keys)  # (a)


@pytest.mark.parametrize(
    ("kind", "name"), [*(("estimator", n) for n in ESTIMATORS), *(("loss", n) for n in LOSSES)]
)
def test_each_declared_in_key_is_needed(kind, name):
    module, rollout = _estimator(name) if kind == "estimator" else _loss(name)
    selected = rollout.select(*module.in_keys)
    for key in module.in_keys:  # (b)
        with pytest.raises(MISSING_ENTRY_ERRORS):
            module(selected.exclude(key))


@pytest.mark.parametrize("name", ESTIMATORS)
def test_estimator_keys_follow_set_keys(name):
    estimator, rollout = _estimator(name)
    before_in, before_out = estimator.in_keys, estimator.out_keys
    reference = estimator(rollout.select(*before_in))
    fields = type(estimator)._AcceptedKeys.__dataclass_fields__
    names = _rename_all(estimator, {n: f"{n}_renamed" for n in fields})  # (d)
    assert estimator.in_keys == [_renamed(k, names) for k in before_in]
    assert estimator.out_keys == [_renamed(k, names) for k in before_out]
    assert "advantage_renamed" in estimator.out_keys
    renamed = rollout.select(*before_in)
    for key in before_in:
        if _renamed(key, names) != key:
            renamed.rename_key_(key, _renamed(key, names))
    out = estimator(renamed)
    assert _leaves(out) - set(estimator.in_keys) == set(estimator.out_keys)
    for key in before_out:
        torch.testing.assert_close(out.get(_renamed(key, names)), reference.get(key))


def test_estimator_set_keys_is_checked():
    estimator, _ = _estimator("option_gae")
    with pytest.raises(ValueError, match="not an accepted key"):
        estimator.set_keys(advantage="a", rewards="r")
    with pytest.raises(ValueError, match="tensordict key"):
        estimator.set_keys(advantage=3)
    assert estimator.tensor_keys.advantage == "advantage"  # a refused call changes nothing
    estimator.set_keys(reward=("extra", "reward"))
    assert ("next", "extra", "reward") in estimator.in_keys


# ---------------------------------------------------------------------------------------------
# The losses.
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", LOSSES)
def test_loss_reads_only_its_in_keys_and_writes_exactly_its_out_keys(name):
    loss, rollout = _loss(name)
    full = _seeded(loss, rollout)
    selected = rollout.select(*loss.in_keys, strict=True)
    assert _leaves(selected) == set(loss.in_keys)
    out = _seeded(loss, selected)
    assert _leaves(out) == set(loss.out_keys)  # (c)
    assert len(loss.out_keys) == len(set(loss.out_keys))
    _assert_same_outputs(out, full, loss.out_keys)  # (a)
    assert not set(loss.in_keys) & set(loss.value_estimator.out_keys)


@pytest.mark.parametrize("name", LOSSES)
def test_loss_keys_follow_set_keys(name):
    loss, rollout = _loss(name)
    before_in, before_out = loss.in_keys, loss.out_keys
    reference = _seeded(loss, rollout.select(*before_in))
    # every accepted key but those the networks read too (the policy reads "option" itself)
    network_keys = set(loss.policy.in_keys)
    fields = [
        n
        for n in type(loss)._AcceptedKeys.__dataclass_fields__
        if getattr(loss.tensor_keys, n) not in network_keys
    ]
    names = _rename_all(loss, {n: f"{n}_renamed" for n in fields})  # (d)
    assert loss.in_keys == [_renamed(k, names) for k in before_in]
    assert loss.out_keys == before_out  # the output entries are the loss's own names
    assert ("next", "reward_renamed") in loss.in_keys
    assert "advantage_renamed" in loss.value_estimator.out_keys
    renamed = rollout.select(*before_in)
    for key in before_in:
        if _renamed(key, names) != key:
            renamed.rename_key_(key, _renamed(key, names))
    out = _seeded(loss, renamed)
    assert _leaves(out) == set(loss.out_keys)
    _assert_same_outputs(out, reference, before_out)


def test_loss_in_keys_follow_an_estimator_made_later():
    loss, rollout = _loss("ppoc")
    assert ("next", "option_diversity") not in loss.value_estimator.out_keys
    loss.make_value_estimator(diversity_bonus=0.5)
    assert ("next", "option_diversity") in loss.value_estimator.out_keys
    out = loss(rollout.select(*loss.in_keys))
    assert _leaves(out) == set(loss.out_keys)
