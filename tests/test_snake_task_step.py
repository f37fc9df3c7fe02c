"""The snake tasks' one step protocol: ``TaskStep`` and its divergence contract, a diverged
snake's step on the goal task, and the TorchRL, dm_control and Gymnasium faces converting the
same step of the same goal task identically."""

import dataclasses

import numpy as np
import pytest
import torch

from optionrl_envs.snake import SnakeConfig, SnakeEnv, SnakeSim, load
from optionrl_envs.snake.task_protocol import DIVERGED, ForwardLocomotion, TaskStep
from optionrl_envs.tasks.curriculum import Curriculum, CurriculumLevel
from optionrl_envs.tasks.snake_goal import EVENT_KEYS, POLICY_KEYS, SnakeGoalTask
from optionrl_envs.tasks.snake_gym import SoftSnakeGoalEnv

CONFIG = SnakeConfig()
CURRICULUM = Curriculum(
    (
        CurriculumLevel(0.3, np.deg2rad(30), 0.5, 0.8, 0.5),
        CurriculumLevel(0.1, np.deg2rad(60), 0.7, 0.9, 0.5),
    ),
    window=4,
)


def test_assemble_applies_the_divergence_contract():
    obs = {"x": np.zeros((3, 2))}
    step = TaskStep.assemble(
        np.array([1.0, 2.0, 3.0]),
        obs,
        diverged=np.array([False, True, False]),
        events={"goal_reached": np.array([True, False, False])},
        done=np.array([False, False, True]),
    )
    assert step.reward.tolist() == [1.0, 0.0, 3.0]
    assert step.terminated.tolist() == [False, True, True]
    assert step.truncated.tolist() == [False, False, False] and step.truncated.dtype == bool
    assert list(step.events) == ["goal_reached", DIVERGED]
    assert step.events[DIVERGED].tolist() == [False, True, False]
    assert step.observation is obs
    with pytest.raises(dataclasses.FrozenInstanceError):
        step.reward = np.zeros(3)
    plain = TaskStep.assemble(np.ones(2), obs, np.zeros(2, dtype=bool))
    assert not plain.terminated.any() and list(plain.events) == [DIVERGED]


def test_goal_task_step_restarts_a_diverged_snake_and_advances_the_others():
    sim = SnakeSim(CONFIG, batch_size=2)
    task = SnakeGoalTask(CURRICULUM, 2, CONFIG, seed=0)
    task.reset(sim, np.arange(2), None)
    for _ in range(3):
        sim.step(np.ones((2, 4)), np.ones(2))
        task.step(sim)
    goals = task.tracking.goal.copy()
    sim.datas[1].qvel[:] = np.nan
    sim.step(np.ones((2, 4)), np.ones(2))
    step = task.step(sim)
    assert step.events[DIVERGED].tolist() == [False, True]
    assert step.terminated.tolist() == [False, True] and not step.truncated.any()
    assert step.reward[1] == 0.0 and step.reward[0] != 0.0
    assert set(step.events) == {*EVENT_KEYS, DIVERGED}
    for key in EVENT_KEYS:  # the events and their 0/1 observation agree
        np.testing.assert_array_equal(step.events[key], step.observation[key][:, 0] > 0.5)
    np.testing.assert_allclose(step.observation["head_position"][1], [0.0, 0.0], atol=1e-12)
    assert step.observation["goal_state"][1, [1, 3]].tolist() == [0.0, 0.0]  # fresh goal
    assert step.observation["prev_action"][1].tolist() == [0.5] * 4
    assert not np.allclose(task.tracking.goal[1], goals[1])
    np.testing.assert_allclose(task.tracking.goal[0], goals[0])
    assert task.metrics()["task_diverged"] == 1.0
    for value in step.observation.values():
        assert np.isfinite(value).all()


def test_forward_locomotion_step_zeroes_a_diverged_snake():
    sim = SnakeSim(CONFIG, batch_size=2)
    task = ForwardLocomotion()
    task.reset(sim, np.arange(2), None)
    sim.step(np.ones((2, 4)), np.ones(2))
    sim.diverged[:] = [True, False]  # as end_step reports after resetting snake 0
    step = task.step(sim)
    assert step.reward[0] == 0.0 and step.terminated.tolist() == [True, False]
    assert step.reward[1] == pytest.approx(sim.sensors()["head_velocity"][1, 0])


def test_three_faces_convert_the_same_goal_task_step():
    """Same seed, same actions, a divergence at the last step: the faces agree on rewards,
    observations and flags. (The dm_control face's COM, hence its velocity terms, is one
    physics substep ahead: dm_control's legacy step ends with ``mj_step1``; its reward is
    not compared.)"""
    torchrl = SnakeEnv(CONFIG, batch_size=1, task=SnakeGoalTask(CURRICULUM, 1, CONFIG, seed=0))
    dm = load(CONFIG, task=SnakeGoalTask(CURRICULUM, 1, CONFIG, seed=0))
    gym = SoftSnakeGoalEnv(curriculum=CURRICULUM, domain_randomization={"enabled": False})
    td = torchrl.reset()
    dm.reset()
    gym.reset(seed=0)
    datas = (torchrl.sim.datas[0], dm.physics.data.ptr, gym.sim.datas[0])
    rng = np.random.default_rng(0)
    steps = 6
    for k in range(steps):
        action = np.r_[rng.normal(0.0, 1.5, 4), rng.uniform(0.5, 1.0)].astype(np.float32)
        if k == steps - 1:
            for data in datas:
                data.qvel[:] = np.nan
        td["action"] = torch.as_tensor(action[None, :4])
        td["kf"] = torch.as_tensor(action[4:])
        out = torchrl.step(td)["next"]
        timestep = dm.step(action.astype(np.float64))
        flat, reward, terminated, truncated, info = gym.step(action)
        diverged = k == steps - 1
        assert terminated == info[DIVERGED] == out[DIVERGED].item() == diverged
        assert out["terminated"].item() == out["done"].item() == diverged
        assert timestep.last() == diverged and (timestep.discount == 0.0) == diverged
        assert not truncated and not out["truncated"].item()
        assert out["reward"].item() == pytest.approx(reward, rel=1e-5, abs=1e-7)
        assert (reward == 0.0) == diverged and (timestep.reward == 0.0) == diverged
        policy = torch.cat([out[key][0] for key in POLICY_KEYS]).numpy()
        np.testing.assert_allclose(flat, policy, rtol=1e-5, atol=1e-6)
        for key in ("head_position", "curvature", "goal", "prev_action", *EVENT_KEYS):
            value = timestep.observation[key]
            np.testing.assert_allclose(out[key][0].numpy(), value, rtol=1e-5, atol=1e-6)
        for key in EVENT_KEYS:
            assert info[key] == bool(out[key].item())
        td = out
