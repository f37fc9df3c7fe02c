"""The deliberation cost in its reward form (Harb et al. 2018), inside every option estimator;
and DEOC's diversity bonus eta D(s_{t+1}) added to the reward (Kamat & Precup 2020).

U_c(s', w) = (1 - beta(s', w)) Q(s', w) + beta(s', w) (V(s') - c): with lambda = 0 the
advantage is the one-step TD error, so the cost changes A_t by exactly
-gamma c beta(s_{t+1}, w_t) (1 - terminated_{t+1}); DAC's master advantage also pays
c beta(s_t, w_{t-1}) at the states where w_{t-1} may end; MOC's per-option one-step targets pay
-gamma c beta(s_{t+1}, w) for every w. c = 0 is today's estimator bit for bit.
"""

import pytest
import torch
from torchrl.data import Bounded
from torchrl.envs import GymEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl import DACLoss, MOCLoss, OptionCriticLoss, PPOCLoss, build_option_agent
from optionrl.objectives.value import continuation_value
from optionrl.transforms import make_option_transforms

GAMMA, COST = 0.9, 0.3


@pytest.fixture(scope="module")
def agent_and_rollout():
    torch.manual_seed(0)
    env = TransformedEnv(GymEnv("Pendulum-v1"), StepCounter(7))
    env.append_transform(make_option_transforms(3))
    env.set_seed(0)
    agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, 3, hidden=(16,))
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        rollout = env.rollout(20, agent.executor, break_when_any_done=False)
    env.close()
    assert rollout["next", "terminated"].sum() == 0 and rollout["next", "truncated"].any()
    return agent, rollout


def _estimate(loss, rollout, cost=None):
    kwargs = {} if cost is None else {"deliberation_cost": cost}
    loss.make_value_estimator(gamma=GAMMA, lmbda=0.0, **kwargs)
    return loss.value_estimator(rollout.clone())


def _beta(agent, td, option):
    with torch.no_grad():
        return agent.termination.prob([td["observation"]], option)


def test_continuation_value_by_hand():
    q, v, beta = torch.tensor([2.0, -1.0]), torch.tensor([1.0, 0.5]), torch.tensor([0.25, 1.0])
    expected = torch.tensor([0.75 * 2.0 + 0.25 * (1.0 - 0.3), 0.0 * -1.0 + 1.0 * (0.5 - 0.3)])
    assert torch.allclose(continuation_value(q, v, beta, 0.3), expected)
    assert torch.equal(continuation_value(q, v, beta), (1 - beta) * q + beta * v)


@pytest.mark.parametrize("loss_class", [PPOCLoss, OptionCriticLoss, MOCLoss, DACLoss])
def test_the_cost_moves_each_one_step_advantage_by_gamma_c_beta_next(agent_and_rollout, loss_class):
    agent, rollout = agent_and_rollout
    if loss_class is OptionCriticLoss:
        action = Bounded(-2.0, 2.0, shape=(1,))
        agent = build_option_agent(3, action, 3, hidden=(16,), option_policy="epsilon_greedy")
    free = _estimate(loss_class(agent), rollout)
    priced = _estimate(loss_class(agent), rollout, COST)
    beta_next = _beta(agent, rollout["next"], rollout["option"])
    expected = free["advantage"].squeeze(-1) - GAMMA * COST * beta_next
    assert torch.allclose(priced["advantage"].squeeze(-1), expected, atol=1e-6)
    # the critic's targets price the switches in too: value_target = A + Q
    shift = priced["value_target"] - free["value_target"]
    assert torch.allclose(shift.squeeze(-1), -GAMMA * COST * beta_next, atol=1e-6)


def test_dac_master_advantage_pays_at_both_ends(agent_and_rollout):
    agent, rollout = agent_and_rollout
    free = _estimate(DACLoss(agent), rollout)
    priced = _estimate(DACLoss(agent), rollout, COST)
    is_init = rollout["is_init"].squeeze(-1)
    prev = torch.where(is_init, 0, rollout["prev_option"])
    beta_now = _beta(agent, rollout, prev) * (~is_init)
    beta_next = _beta(agent, rollout["next"], rollout["option"])
    # A^H = r + gamma V^H_c(s', w_t) - V^H_c(s, w_{t-1}), V^H_c = V^H - c beta 1[not init]
    expected = free["master_advantage"].squeeze(-1) - GAMMA * COST * beta_next + COST * beta_now
    assert torch.allclose(priced["master_advantage"].squeeze(-1), expected, atol=1e-6)


def test_moc_per_option_targets_pay_for_every_option(agent_and_rollout):
    agent, rollout = agent_and_rollout
    free = _estimate(MOCLoss(agent), rollout)
    priced = _estimate(MOCLoss(agent), rollout, COST)
    options = torch.arange(3).expand(rollout.shape[0], 3)
    obs = rollout["next", "observation"].unsqueeze(-2).expand(-1, 3, -1)
    with torch.no_grad():
        beta_every = agent.termination.prob([obs], options)
    shift = priced["multi_value_target"] - free["multi_value_target"]
    assert torch.allclose(shift, -GAMMA * COST * beta_every, atol=1e-6)


def test_no_termination_means_no_cost(agent_and_rollout):
    """A stage with termination off (beta = 0): nothing to pay, the targets are unchanged."""
    agent, rollout = agent_and_rollout
    agent.executor.termination_enabled = False
    try:
        free = _estimate(PPOCLoss(agent), rollout)
        priced = _estimate(PPOCLoss(agent), rollout, COST)
    finally:
        agent.executor.termination_enabled = True
    assert torch.equal(priced["advantage"], free["advantage"])


@pytest.mark.parametrize("loss_class", [PPOCLoss, MOCLoss, DACLoss])
def test_zero_cost_is_todays_estimator_bit_for_bit(agent_and_rollout, loss_class):
    agent, rollout = agent_and_rollout
    lmbda = {"gamma": 0.99, "lmbda": 0.95}
    default = loss_class(agent).make_value_estimator(**lmbda).value_estimator(rollout.clone())
    zero = loss_class(agent).make_value_estimator(**lmbda, deliberation_cost=0.0)
    zero = zero.value_estimator(rollout.clone())
    for key in default.keys(True, True):
        assert torch.equal(default[key], zero[key]), key


def test_a_negative_cost_is_refused(agent_and_rollout):
    agent, _ = agent_and_rollout
    with pytest.raises(ValueError, match="deliberation_cost must be >= 0"):
        PPOCLoss(agent).make_value_estimator(deliberation_cost=-0.1)


def _experiment(*overrides):
    from optionrl.apps.experiment import build_experiment
    from optionrl.apps.train import compose_config

    return build_experiment(compose_config(["experiment=tiny", "eval.every=0", *overrides]))


def test_the_config_sets_the_cost_on_the_estimator():
    experiment = _experiment("algo.deliberation_cost=0.25")
    try:
        assert experiment.algorithm.loss.value_estimator.deliberation_cost == 0.25
    finally:
        experiment.close()
    experiment = _experiment()  # null: none
    try:
        assert experiment.algorithm.loss.value_estimator.deliberation_cost == 0.0
    finally:
        experiment.close()


def test_a_termination_learning_rate_gives_the_termination_head_its_own_group():
    experiment = _experiment("algo.termination_lr=5e-7", "algo.lr=1e-3", "algo.critic_lr=2e-3")
    try:
        agent = experiment.algorithm.agent
        groups = experiment.algorithm.param_groups
        ids = [{id(p) for p in g["params"]} for g in groups]
        assert [g["lr"] for g in groups] == [1e-3, 5e-7, 2e-3]
        assert ids[1] == {id(p) for p in agent.parameters_of("termination")}
        assert ids[2] == {id(p) for p in agent.parameters_of("critic")}
        every = {id(p) for p in agent.parameters()}
        assert set().union(*ids) == every and sum(map(len, ids)) == len(every)  # a partition
    finally:
        experiment.close()
    experiment = _experiment()  # null: two groups, as before the key existed
    try:
        assert len(experiment.algorithm.param_groups) == 2
    finally:
        experiment.close()


BONUS = 0.7


def _estimate_with(loss, rollout, **hyperparams):
    loss.make_value_estimator(gamma=GAMMA, lmbda=0.0, **hyperparams)
    return loss.value_estimator(rollout.clone())


@pytest.mark.parametrize("loss_class", [PPOCLoss, MOCLoss, DACLoss])
def test_the_diversity_bonus_adds_eta_d_next_to_each_one_step_advantage(
    agent_and_rollout, loss_class
):
    from optionrl.objectives.diversity import option_diversity

    agent, rollout = agent_and_rollout
    free = _estimate_with(loss_class(agent), rollout)
    bonus = _estimate_with(loss_class(agent), rollout, diversity_bonus=BONUS)
    d_next = option_diversity(agent.policy, rollout["next"])
    shift = (bonus["advantage"] - free["advantage"]).squeeze(-1)
    assert torch.allclose(shift, BONUS * d_next, atol=1e-6)
    assert torch.allclose(bonus["next", "option_diversity"].squeeze(-1), d_next)
    if loss_class is DACLoss:  # the master advantage's reward is the same shaped one
        master = (bonus["master_advantage"] - free["master_advantage"]).squeeze(-1)
        assert torch.allclose(master, BONUS * d_next, atol=1e-6)
    if loss_class is MOCLoss:  # every option's one-step target
        multi = bonus["multi_value_target"] - free["multi_value_target"]
        assert torch.allclose(multi, (BONUS * d_next).unsqueeze(-1).expand_as(multi), atol=1e-6)


def test_zero_bonus_is_todays_estimator_and_a_negative_one_is_refused(agent_and_rollout):
    agent, rollout = agent_and_rollout
    default = _estimate_with(PPOCLoss(agent), rollout)
    zero = _estimate_with(PPOCLoss(agent), rollout, diversity_bonus=0.0)
    assert ("next", "option_diversity") not in zero.keys(True)
    for key in default.keys(True, True):
        assert torch.equal(default[key], zero[key]), key
    with pytest.raises(ValueError, match="diversity_bonus must be >= 0"):
        PPOCLoss(agent).make_value_estimator(diversity_bonus=-1.0)


def test_the_config_sets_the_diversity_bonus():
    experiment = _experiment("algo.diversity_bonus=0.5")
    try:
        estimator = experiment.algorithm.loss.value_estimator
        assert (
            estimator.diversity_bonus == 0.5
            and estimator.policy is experiment.algorithm.agent.policy
        )
    finally:
        experiment.close()
