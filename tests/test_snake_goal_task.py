"""SnakeGoalTask on a real snake: observation and reward values from the sim state by hand,
the previous action, goal resampling on reach / miss / divergence, and that every face calls
the task's one step hook once per control step."""

import numpy as np
import pytest

from optionrl_envs.snake import SnakeConfig, SnakeEnv, SnakeSim, load
from optionrl_envs.tasks.curriculum import Curriculum, CurriculumLevel
from optionrl_envs.tasks.goal_tracking import GoalTrackingConfig
from optionrl_envs.tasks.snake_goal import SnakeGoalTask, load_curriculum
from optionrl_envs.tasks.snake_gym import SoftSnakeGoalEnv

CONFIG = SnakeConfig()
DT = CONFIG.control_timestep


def _curriculum() -> Curriculum:
    return Curriculum(
        (
            CurriculumLevel(0.3, np.deg2rad(30), 0.5, 0.8, 0.5),
            CurriculumLevel(0.1, np.deg2rad(60), 0.7, 0.9, 0.5),
        ),
        window=4,
    )


def _task_and_sim(batch: int = 2, **cfg) -> tuple[SnakeGoalTask, SnakeSim]:
    sim = SnakeSim(CONFIG, batch_size=batch)
    task = SnakeGoalTask(_curriculum(), batch, CONFIG, GoalTrackingConfig(**cfg), seed=0)
    task.reset(sim, np.arange(batch), None)
    return task, sim


def _com_by_hand(sim: SnakeSim) -> np.ndarray:
    """Mass-weighted mean of the body COMs (independent of MuJoCo's subtree_com)."""
    out = []
    for m, d in zip(sim.models, sim.datas, strict=True):
        mass = m.body_mass[1:]
        out.append((mass[:, None] * d.xipos[1:, :2]).sum(0) / mass.sum())
    return np.array(out)


def _still_action(env):
    action = env.full_action_spec.zero()
    action["kf"] += 1.0
    return action


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def test_observation_and_reward_equal_hand_formula_on_real_snake():
    task, sim = _task_and_sim(reward_velocity=2.0, reward_goal=3.0)
    rng = np.random.default_rng(1)
    for _ in range(5):  # get the snakes moving
        sim.step(rng.normal(size=(2, 4)), np.ones(2))
        task.step(sim)
    task.tracking.tracker.level = 1  # r = (0.3, 0.1): 0.1 < rho < 0.3 earns 1/r_0, no reach
    task.tracking.goal[:] = sim.qpos[:, :2] + [[0.25, 0.05], [-0.2, 0.3]]
    task.tracking._fresh[:] = True  # a new goal: derivatives restart (set by hand here)
    goal = task.tracking.goal.copy()
    rewards, rhos, thetas = [], [], []
    for _ in range(2):
        com0 = _com_by_hand(sim)
        sim.step(rng.normal(size=(2, 4)), np.ones(2))
        step = task.step(sim)
        rewards.append(step.reward)
        obs = step.observation
        head = sim.datas[0].qpos[:2], sim.datas[1].qpos[:2]
        v = (_com_by_hand(sim) - com0) / DT
        to_goal = goal - np.array(head)
        rho = np.linalg.norm(to_goal, axis=1)
        v_g = (v * to_goal).sum(1) / rho
        theta = _wrap(np.arctan2(to_goal[:, 1], to_goal[:, 0]) - np.arctan2(v[:, 1], v[:, 0]))
        # snake 0's goal is ~0.25 m away: inside r_0 = 0.3, outside r_1 = 0.1
        bonus = np.where(rho < 0.3, 1 / 0.3, 0.0) + np.where(rho < 0.1, 1 / 0.1, 0.0)
        np.testing.assert_allclose(rewards[-1], 2.0 * v_g + 3.0 * np.cos(theta) * bonus)
        np.testing.assert_allclose(obs["goal_state"][:, 0], rho)
        np.testing.assert_allclose(obs["goal_state"][:, 2], theta, atol=1e-9)
        np.testing.assert_allclose(obs["com_velocity"], v, atol=1e-9)
        kappa = [
            [sum(d.joint(f"bend{i}_{k}").qpos[0] for k in range(4)) / 0.1 for i in (1, 2, 3, 4)]
            for d in sim.datas
        ]
        np.testing.assert_allclose(obs["curvature"], kappa, atol=1e-9)
        rhos.append(rho)
        thetas.append(theta)
    assert bonus[0] > 0 and bonus[1] == 0  # both reward branches exercised
    np.testing.assert_array_equal(task.tracking.goal, goal)  # no task ended
    np.testing.assert_allclose(task.observe(sim)["goal_state"][:, 1], (rhos[1] - rhos[0]) / DT)
    np.testing.assert_allclose(
        task.observe(sim)["goal_state"][:, 3], _wrap(thetas[1] - thetas[0]) / DT, atol=1e-9
    )


def test_prev_action_is_the_decoded_previous_action():
    task, sim = _task_and_sim()
    np.testing.assert_array_equal(task.observe(sim)["prev_action"], 0.5)  # a = 0 after reset
    actions = np.array([[-2.0, 0.0, 1.0, 3.0], [0.5, -0.5, 2.0, -3.0]])
    for a in (actions, -actions):
        sim.step(a, np.full(2, 0.75))
        obs = task.step(sim).observation
        np.testing.assert_allclose(obs["prev_action"], 1 / (1 + np.exp(-a)))


def test_goal_resampled_on_reach_and_on_missing():
    task, sim = _task_and_sim(miss_steps=3)
    head = sim.qpos[:, :2].copy()
    # Snake 0: goal on its head (reached); snake 1: goal far behind (moving away -> missed).
    task.tracking.goal[:] = [head[0], head[1] + [-2.0, 0.0]]
    old = task.tracking.goal.copy()
    sim.step(np.zeros((2, 4)), np.ones(2))
    step = task.step(sim)
    obs = step.observation
    assert obs["goal_reached"][:, 0].tolist() == [1.0, 0.0]
    assert step.events["goal_reached"].tolist() == [True, False]
    assert not np.allclose(task.tracking.goal[0], old[0])
    np.testing.assert_allclose(obs["goal"][0], task.tracking.goal[0])
    missed_at = None
    for step in range(2, 30):
        sim.step(np.zeros((2, 4)), np.ones(2))
        if task.step(sim).observation["goal_missed"][1, 0]:
            missed_at = step
            break
    assert missed_at is not None and not np.allclose(task.tracking.goal[1], old[1])
    assert task.metrics()["task_missed"] >= 1 and task.metrics()["task_reached"] >= 1


def test_diverged_snake_gets_a_new_goal_and_is_counted():
    env = SnakeEnv(CONFIG, batch_size=2, task=SnakeGoalTask(_curriculum(), 2, CONFIG, seed=0))
    env.reset()
    task = env.task
    goals = task.tracking.goal.copy()
    steps_before = task.tracking._task_steps.copy()
    env.sim.datas[1].qvel[:] = np.nan
    td = env.step(_still_action(env))
    assert td["next", "diverged"][:, 0].tolist() == [False, True]
    assert td["next", "reward"][1].item() == 0.0
    assert task.metrics()["task_diverged"] == 1.0
    assert not np.allclose(task.tracking.goal[1], goals[1])
    np.testing.assert_allclose(task.tracking.goal[0], goals[0])
    assert task.tracking._task_steps.tolist() == [steps_before[0] + 1, 0]  # 1 not advanced
    assert task.metrics()["task_count"] == 0.0  # a divergence is not a task outcome


class _CallLog:
    """Wraps a task and records the faces' calls of its hooks."""

    def __init__(self, task):
        self.task, self.calls = task, []

    def __getattr__(self, name):
        attr = getattr(self.task, name)
        if name in ("reset", "step", "observe"):

            def logged(*args, **kwargs):
                self.calls.append(name)
                return attr(*args, **kwargs)

            return logged
        return attr


def _per_step(calls):
    """The calls after the reset (and the reset's own observation), one list per control step."""
    calls = calls[len(calls) - calls[::-1].index("reset") :]
    while calls and calls[0] == "observe":
        calls = calls[1:]
    steps = []
    for c in calls:
        if c == "step":
            steps.append([])
        steps[-1].append(c)
    return steps


@pytest.mark.parametrize("face", ["torchrl", "dm_control", "gymnasium"])
def test_every_face_advances_the_task_once_per_step_through_step_only(face):
    log = _CallLog(SnakeGoalTask(_curriculum(), 1, CONFIG, seed=0))
    if face == "torchrl":
        env = SnakeEnv(CONFIG, batch_size=1, task=log)
        env.reset()
        for _ in range(3):
            env.step(_still_action(env))
    elif face == "dm_control":
        env = load(CONFIG, task=log)
        env.reset()
        for _ in range(3):
            env.step(np.r_[np.zeros(4), 1.0])
    else:
        env = SoftSnakeGoalEnv(curriculum=_curriculum())
        log.task = env.task
        env.task = log
        env.reset(seed=0)
        for _ in range(3):
            env.step(np.r_[np.zeros(4), 1.0])
    steps = _per_step(log.calls)
    assert len(steps) == 3
    for calls in steps:
        assert calls == ["step"], calls  # the reward is taken, never re-computed, by the face


def test_batch_size_mismatch_is_a_clear_error():
    task = SnakeGoalTask(_curriculum(), 2, CONFIG)
    with pytest.raises(ValueError, match="built for 2 snakes"):
        task.reset(SnakeSim(CONFIG, batch_size=3), np.arange(3), None)


def test_state_round_trip_restores_level_counts_and_goal_stream():
    task, _ = _task_and_sim()
    task.tracking.tracker.record([True] * 4)
    task.diverged_count = 2
    state = task.state_dict()
    other, _ = _task_and_sim()
    other.load_state_dict(state)
    assert other.metrics()["task_level"] == 1.0 and other.metrics()["task_diverged"] == 2.0
    a = task.tracking.rng.uniform(size=3)
    np.testing.assert_array_equal(other.tracking.rng.uniform(size=3), a)
    with pytest.raises(ValueError, match="missing keys"):
        other.load_state_dict({"tracking": state["tracking"]})


def test_shipped_curricula_follow_the_paper():
    paper = load_curriculum("paper")
    assert paper.levels[-1].goal_radius == pytest.approx(0.175) and paper.window == 100
    assert len(load_curriculum("quick")) >= 2  # ordering is checked when built
    with pytest.raises(ValueError, match="no curriculum table"):
        load_curriculum("missing")
