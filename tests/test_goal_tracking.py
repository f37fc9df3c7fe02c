"""Goal-tracking task: curriculum ordering, goal sampling, reward (paper Sec. V), failures, and
the evaluation hooks (held level, supplied goals, moved goals)."""

import numpy as np
import pytest

from optionrl_envs.tasks.curriculum import (
    Curriculum,
    CurriculumLevel,
    CurriculumTracker,
    sample_goals,
)
from optionrl_envs.tasks.goal_tracking import (
    GoalTracking,
    GoalTrackingConfig,
    goal_reward,
    wrap_angle,
)


def _levels():
    return Curriculum.from_config(
        [
            dict(
                goal_radius=0.4,
                fan_angle_deg=30,
                distance_low=0.5,
                distance_high=1.0,
                success_rate=0.5,
            ),
            dict(
                goal_radius=0.2,
                fan_angle_deg=90,
                distance_low=0.8,
                distance_high=1.2,
                success_rate=0.5,
            ),
        ],
        window=4,
    )


def test_reward_matches_hand_computation():
    radii = np.array([0.5, 0.25, 0.1])
    # At level 2, 0.2 m from the goal: inside r_0 and r_1, not r_2 -> bonus 1/0.5 + 1/0.25 = 6.
    args = np.array([-0.1]), np.array([np.pi / 3]), np.array([0.2]), radii, 2, 2.0, 3.0
    # Moving away at 0.1 m/s: the signed term costs 2 * 0.1, the paper's |v_g| pays it.
    assert goal_reward(*args) == pytest.approx(-2.0 * 0.1 + 3.0 * 0.5 * 6.0)
    assert goal_reward(*args, velocity_term="absolute") == pytest.approx(2.0 * 0.1 + 9.0)
    # Level 0 only counts r_0 even when closer than r_1.
    r0 = goal_reward(np.array([0.0]), np.array([0.0]), np.array([0.2]), radii, 0, 2.0, 3.0)
    assert r0 == pytest.approx(3.0 * 2.0)
    far = goal_reward(np.array([0.3]), np.array([0.0]), np.array([0.6]), radii, 2, 2.0, 3.0)
    assert far == pytest.approx(0.6)


def test_curriculum_ordering_is_enforced():
    good = dict(
        goal_radius=0.4, fan_angle=0.5, distance_low=0.5, distance_high=1.0, success_rate=0.9
    )
    bad = dict(good, goal_radius=0.5)  # radius grows: harder level must shrink it
    with pytest.raises(ValueError, match="goal_radius must shrink"):
        Curriculum((CurriculumLevel(**good), CurriculumLevel(**bad)))
    with pytest.raises(ValueError, match="success_rate"):
        CurriculumLevel(**dict(good, success_rate=1.5))
    with pytest.raises(ValueError, match="malformed"):
        Curriculum.from_config([dict(goal_radius=0.4)])


def test_goals_uniform_in_fan():
    level = CurriculumLevel(0.2, np.deg2rad(60), 1.0, 2.0, 0.9)
    rng = np.random.default_rng(0)
    n = 20000
    head = np.tile([[1.0, -2.0]], (n, 1))
    heading = np.full(n, np.pi / 2)
    goals = sample_goals(rng, head, heading, level)
    rel = goals - head
    rho = np.linalg.norm(rel, axis=1)
    phi = wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - np.pi / 2)
    assert rho.min() >= 1.0 and rho.max() <= 2.0
    assert np.abs(phi).max() <= np.deg2rad(30) + 1e-12
    # Area-uniform: P(rho < r) = (r^2 - 1) / (4 - 1); the radius median is sqrt(2.5).
    assert np.median(rho) == pytest.approx(np.sqrt(2.5), abs=0.01)
    assert np.mean(phi) == pytest.approx(0.0, abs=0.01)


def test_tracker_levels_up_on_full_window_and_round_trips():
    tracker = CurriculumTracker(_levels())
    assert not tracker.record([True, False, True])  # window of 4 not yet full
    assert tracker.record([False])  # 2/4 = 0.5 >= sigma_0
    assert tracker.level == 1 and tracker.success_rate == 0.0
    tracker.record([True, True])
    state = tracker.state_dict()
    other = CurriculumTracker(_levels())
    other.load_state_dict(state)
    assert other.level == 1 and other.success_rate == 1.0
    tracker.record([True, True])
    assert tracker.passed_final and tracker.level == 1
    with pytest.raises(ValueError, match="does not exist"):
        other.load_state_dict(dict(state, level=7))


def _task(**cfg):
    config = GoalTrackingConfig(**cfg)
    task = GoalTracking(_levels(), config, batch_size=2, control_dt=0.05, seed=0)
    task.goal[:] = [[1.0, 0.0], [0.0, 1.0]]
    return task


def test_observation_parts_and_reached():
    task = _task()
    head = np.array([[0.0, 0.0], [0.0, 0.0]])
    vel = np.array([[0.1, 0.0], [0.1, 0.0]])  # robot 1 moves sideways to its goal
    out = task.step(head, vel, np.zeros(2))
    np.testing.assert_allclose(out["rho_g"], [1.0, 1.0])
    np.testing.assert_allclose(out["v_g"], [0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(out["theta_g"], [0.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(out["rho_g_dot"], 0.0)  # first step of a task
    out = task.step(head + np.array([[0.005, 0.0], [0.0, 0.0]]), vel, np.zeros(2))
    assert out["rho_g_dot"][0] == pytest.approx(-0.1)
    out = task.step(np.array([[0.7, 0.0], [0.0, 0.0]]), vel, np.zeros(2))
    assert out["reached"].tolist() == [True, False]
    assert out["reward"][0] == pytest.approx(0.1 + 1 / 0.4)
    assert task.counts["reached"] == 1
    assert not np.allclose(task.goal[0], [1.0, 0.0])  # a new goal was drawn


def test_missing_and_starving_fail_the_task():
    task = _task(miss_steps=3, starve_time=0.1)
    head = np.zeros((2, 2))
    away = np.array([[-0.1, 0.0], [0.0, 0.0]])  # robot 0 moves away, robot 1 stands still
    flags = [task.step(head, away, np.zeros(2)) for _ in range(4)]
    # 0.1 s = 2 steps still; a new task starts and starves again 2 steps later.
    assert [f["starved"][1] for f in flags] == [False, True, False, True]
    assert [f["missed"][0] for f in flags] == [False, False, False, True]
    assert task.counts["missed"] == 1 and task.counts["starved"] >= 1
    assert task.tracker.success_rate == 0.0


def test_inactive_robots_are_not_advanced():
    task = _task(miss_steps=1)
    head = np.zeros((2, 2))
    away = np.array([[-0.1, 0.0], [-0.1, 0.0]])  # both move away from their goals
    active = np.array([True, False])
    outs = [task.step(head, away, np.zeros(2), active=active) for _ in range(3)]
    assert [o["missed"].tolist() for o in outs][1] == [True, False]
    assert not any(o["task_done"][1] for o in outs)
    assert task._task_steps[1] == 0 and task._fresh[1]
    np.testing.assert_allclose(task.goal[1], [0.0, 1.0])
    with pytest.raises(ValueError, match="active must have shape"):
        task.step(head, away, np.zeros(2), active=np.array([True]))


def test_unknown_velocity_term_is_refused():
    with pytest.raises(ValueError, match="velocity_term must be one of"):
        GoalTrackingConfig(velocity_term="abs")


def test_hold_level_holds_the_level_and_gives_the_learner_back():
    task = _task()
    learner = task.tracker
    away = np.array([[0.1, 0.0], [0.0, 0.1]])
    with task.hold_level(1):
        assert task.level == 1 and task.tracker is not learner
        assert not task.tracker.record([True] * 500)  # the window never fills
        task.step(np.array([[1.0, 0.0], [0.0, 1.0]]), away, np.zeros(2))  # both reach
        assert task.level == 1 and task.counts["reached"] == 2  # counts still accumulate
        assert np.linalg.norm(task.goal[0] - [1.0, 0.0]) >= 0.8  # drawn at level 1
    assert task.tracker is learner and task.level == 0 and learner.success_rate == 0.0
    for level in (-1, 2):
        with pytest.raises(ValueError, match=r"level must be in \[0, 1\]"), task.hold_level(level):
            pass
    task.step(task.goal.copy(), away, np.zeros(2))  # both reach: recorded by the learner
    assert learner.success_rate == 1.0 and task.level == 0


def test_supplied_goals_replace_the_sampler_until_the_block_ends():
    task = _task()
    calls = []

    def source(index, head, heading):
        calls.append((index.tolist(), head.copy(), heading.copy()))
        return head + np.array([0.0, 3.0])

    state = task.rng.bit_generator.state
    heads = np.array([[0.5, 0.0], [2.0, 2.0]])
    with task.supply_goals(source):
        task.new_goals(np.array([1]), heads, np.array([0.0, 0.7]))
        np.testing.assert_allclose(task.goal, [[1.0, 0.0], [2.0, 5.0]])
        out = task.step(np.array([[1.0, 0.0], [2.0, 0.0]]), np.zeros((2, 2)), np.zeros(2))
        assert out["reached"].tolist() == [True, False]  # a new task: its goal from the source
        np.testing.assert_allclose(task.goal[0], [1.0, 3.0])
    assert task.rng.bit_generator.state == state  # the generator drew no goal
    assert [c[0] for c in calls] == [[1], [0]]
    np.testing.assert_allclose(calls[0][1], [[2.0, 2.0]])
    np.testing.assert_allclose(calls[0][2], [0.7])
    task.new_goals(np.array([0]), heads, np.zeros(2))  # the curriculum sampler is back
    assert task.rng.bit_generator.state != state
    assert len(calls) == 2


def test_moved_goals_keep_the_task_running():
    task = _task()
    head, vel = np.zeros((2, 2)), np.array([[0.1, 0.0], [0.0, 0.1]])
    task.step(head, vel, np.zeros(2))
    steps = task._task_steps.copy()
    task.move_goals(np.array([[1.5, 0.0]]), np.array([0]))
    np.testing.assert_allclose(task.goal, [[1.5, 0.0], [0.0, 1.0]])
    out = task.step(head, vel, np.zeros(2))
    assert out["rho_g_dot"][0] == pytest.approx(0.5 / 0.05)  # the goal's motion, no restart
    assert task._task_steps.tolist() == (steps + 1).tolist()
    task.move_goals(np.array([[2.0, 0.0], [0.0, 2.0]]))
    np.testing.assert_allclose(task.goal, [[2.0, 0.0], [0.0, 2.0]])
