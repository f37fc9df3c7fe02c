"""Bad input to the environments: a clear error where the value enters, naming what was wrong.

Also the env contracts: every action inside an env's declared bounds is accepted on every face
(TorchRL, dm_control, Gymnasium) and everything an env returns matches its declared spec.
"""

import logging
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from optionrl_envs.cpg import TABLE_I, MatsuokaNetwork, min_stable_kf
from optionrl_envs.four_rooms import FourRoomsEnv, parse_layout
from optionrl_envs.snake import SnakeConfig, SnakeEnv, SnakeSim, load
from optionrl_envs.snake.actuation import ACTION_BOUND
from optionrl_envs.tasks.curriculum import Curriculum, CurriculumLevel
from optionrl_envs.tasks.domain_randomization import MAX_GRAVITY_ANGLE, DomainRandomizationConfig
from optionrl_envs.tasks.goal_tracking import GoalTrackingConfig
from optionrl_envs.tasks.snake_goal import SnakeGoalTask, load_curriculum, make_snake_goal_env
from optionrl_envs.tasks.snake_gym import SoftSnakeGoalEnv

NAN, INF = float("nan"), float("inf")
LEVEL = {
    "goal_radius": 0.3,
    "fan_angle_deg": 30.0,
    "distance_low": 0.5,
    "distance_high": 0.8,
    "success_rate": 0.6,
}
QUICK = {"levels": [LEVEL], "window": 4}


def _goal_env(**kwargs):
    return make_snake_goal_env(**({"num_envs": 1, "curriculum": QUICK, "seed": 0} | kwargs))


# ------------------------------------------------------------------ 1. curriculum radii/distances
@pytest.mark.parametrize(
    "field, value",
    [
        ("goal_radius", NAN),
        ("goal_radius", -0.1),
        ("goal_radius", 0.0),
        ("goal_radius", 0.9),  # >= distance_high: every goal would be reached at once
        ("fan_angle", NAN),
        ("fan_angle", 7.0),
        ("distance_low", NAN),
        ("distance_low", -0.5),
        ("distance_high", INF),
        ("distance_high", 0.4),  # below distance_low
        ("success_rate", NAN),
        ("success_rate", 0.0),
    ],
)
def test_curriculum_level_rejects_nan_and_out_of_range_values(field, value):
    row = {"goal_radius": 0.3, "fan_angle": 0.5, "distance_low": 0.5, "distance_high": 0.8}
    row |= {"success_rate": 0.6, field: value}
    with pytest.raises(ValueError, match=rf"{field} must be a finite number .*got {value}"):
        CurriculumLevel(**row)


@pytest.mark.parametrize(
    "field, value",
    [
        ("goal_radius", NAN),
        ("distance_low", -0.1),
        ("distance_high", INF),
        ("fan_angle_deg", 400.0),
        ("fan_angle_deg", NAN),
    ],
)
def test_curriculum_config_error_names_the_level_and_the_field(field, value):
    levels = [LEVEL, LEVEL | {"goal_radius": 0.2, "fan_angle_deg": 40.0, field: value}]
    with pytest.raises(ValueError, match=rf"curriculum level 1: {field} must be .*got {value}"):
        Curriculum.from_config(levels, check_ordering=False)
    with pytest.raises(ValueError, match=rf"curriculum level 1: {field}"):  # before any sim
        _goal_env(curriculum={"levels": levels, "check_ordering": False})


def test_curriculum_table_and_window_shapes_are_checked():
    with pytest.raises(ValueError, match=r"curriculum level 0 must be a mapping"):
        Curriculum.from_config([0.3])
    with pytest.raises(ValueError, match=r"curriculum level 0 must be a CurriculumLevel"):
        Curriculum((LEVEL,))
    with pytest.raises(ValueError, match=r"window must be an int >= 1, got 2\.5"):
        Curriculum.from_config([LEVEL], window=2.5)


# ------------------------------------------------------- 2. reward weights and failure rules
@pytest.mark.parametrize(
    "field",
    [
        "reward_velocity",
        "reward_goal",
        "starve_speed",
        "still_speed",
        "starve_time",
        "max_task_time",
    ],
)
@pytest.mark.parametrize("value", [NAN, INF, -1.0])
def test_goal_tracking_config_rejects_non_finite_and_negative_values(field, value):
    with pytest.raises(ValueError, match=rf"{field} must be a finite number .*got {value}"):
        GoalTrackingConfig(**{field: value})


@pytest.mark.parametrize("field, value", [("starve_time", 0.0), ("max_task_time", 0.0)])
def test_goal_tracking_times_must_be_positive(field, value):
    with pytest.raises(ValueError, match=rf"{field} must be a finite number > 0"):
        GoalTrackingConfig(**{field: value})


@pytest.mark.parametrize("value", [NAN, 0, 2.5, True])
def test_miss_steps_must_be_a_positive_int(value):
    with pytest.raises(ValueError, match=rf"miss_steps must be an int >= 1, got {value}"):
        GoalTrackingConfig(miss_steps=value)


def test_nan_reward_weight_is_refused_when_the_env_is_built():
    with pytest.raises(ValueError, match=r"reward_velocity must be a finite number >= 0, got nan"):
        _goal_env(task={"reward_velocity": NAN})


def test_zero_weights_stay_allowed():
    GoalTrackingConfig(reward_velocity=0.0, reward_goal=0.0, starve_speed=0.0)


# -------------------------------------------------------- 3. domain randomisation ranges
@pytest.mark.parametrize(
    "ranges, match",
    [
        ({"ground_friction": 0.5}, r"ranges\.ground_friction must be a \[low, high\] pair"),
        ({"head_mass": (0.1, 0.2, 0.3)}, r"ranges\.head_mass must be a \[low, high\] pair"),
        ({"head_mass": "heavy"}, r"ranges\.head_mass must be a \[low, high\] pair"),
        ({"ground_friction": (1.5, 0.1)}, r"ranges\.ground_friction must have low <= high"),
        ({"ground_friction": (NAN, 1.0)}, r"ranges\.ground_friction low must be a finite"),
        ({"max_pressure": (5.0, INF)}, r"ranges\.max_pressure high must be a finite"),
        ({"head_mass": (0.0, 0.1)}, r"ranges\.head_mass low must be a finite number > 0"),
        ({"module_mass": (-0.01, 0.1)}, r"ranges\.module_mass low must be a finite number > 0"),
        ({"ground_friction": (0.0, 1.0)}, r"ranges\.ground_friction low must be .* > 0"),
        ({"wheel_friction": (-0.1, 0.1)}, r"ranges\.wheel_friction low must be .* >= 0"),
        ({"max_pressure": (0.0, 8.0)}, r"ranges\.max_pressure low must be .* > 0"),
        ({"gravity_angle": (-10.0, 10.0)}, r"ranges\.gravity_angle low must be .*radians"),
        ({"gravity_angle": (0.0, MAX_GRAVITY_ANGLE)}, r"ranges\.gravity_angle high must be"),
    ],
)
def test_domain_randomisation_ranges_are_checked(ranges, match):
    with pytest.raises(ValueError, match=match):
        DomainRandomizationConfig(ranges=ranges)
    with pytest.raises(ValueError, match=match):
        DomainRandomizationConfig.from_config({"enabled": True, "ranges": ranges})


def test_scalar_range_is_refused_when_the_env_is_built():
    dr = {"enabled": True, "ranges": {"ground_friction": 0.5}}
    with pytest.raises(ValueError, match=r"ranges\.ground_friction must be a \[low, high\] pair"):
        _goal_env(domain_randomization=dr)


def test_domain_randomisation_switch_and_mapping_are_checked():
    with pytest.raises(ValueError, match=r"domain_randomization\.enabled must be true or false"):
        DomainRandomizationConfig.from_config({"enabled": "no"})
    with pytest.raises(ValueError, match=r"domain_randomization\.ranges must be a mapping"):
        DomainRandomizationConfig(ranges=[0.1, 1.5])


def test_physical_edge_ranges_stay_allowed():
    DomainRandomizationConfig(
        ranges={
            "wheel_friction": (0.0, 0.1),  # frictionless wheels, as SnakeConfig accepts
            "gravity_angle": (-1.5, 1.5),
            "ground_friction": (0.05, 0.05),  # a fixed value, as the held-out physics use
        }
    )


# ------------------------------------------------------------ 4. CPG integrator stability
def test_stable_kf_bound_follows_the_fastest_time_constant():
    limit = min_stable_kf(TABLE_I, 0.005)
    assert limit == pytest.approx(2.0 * 0.005 / (2.785 * TABLE_I.tau_r))
    assert min_stable_kf(TABLE_I, 0.01) == pytest.approx(2 * limit)


def test_network_refuses_an_unstable_kf_and_stays_bounded_at_the_limit():
    net = MatsuokaNetwork(TABLE_I, 1, dt=0.005)
    with pytest.raises(ValueError, match=r"kf must be >= 0\.01243 .*dt=0\.005"):
        net.advance(np.full((1, 8), 0.5), 0.001, 0.05)
    for _ in range(200):
        net.advance(np.full((1, 8), 0.5), net.min_stable_kf, 0.05)
    assert not net.diverged().any()
    net.state[0, 2, 1] = 1e7  # finite but far beyond any exact trajectory
    assert net.diverged().tolist() == [True]


@pytest.mark.parametrize(
    "config",
    [
        {"kf_min": 0.005},  # K_f too small for cpg_dt = 5 ms
        {"cpg_dt": 0.25, "control_timestep": 0.25},  # RK4 step too long for kf_min = 0.45
    ],
)
def test_kf_min_below_the_stable_limit_is_refused_when_the_snake_is_built(config):
    snake = SnakeConfig(**config)
    match = r"kf_min must be >= [0-9.]+, the smallest K_f whose RK4 step .*got"
    with pytest.raises(ValueError, match=match):
        SnakeEnv(snake)
    with pytest.raises(ValueError, match=match):
        load(snake)  # the dm_control face checks at load(), not at the first reset
    with pytest.raises(ValueError, match=match):
        _goal_env(snake=config)


def test_non_finite_or_runaway_cpg_state_is_a_divergence(caplog):
    env = SnakeEnv(batch_size=3)
    td = env.reset()
    td["action"], td["kf"] = torch.zeros(3, 4), torch.ones(3)
    td = env.step(td)["next"]
    env.sim.drive.network.state[1] = np.nan
    env.sim.drive.network.state[2, 0, 0] = 1e9
    td["action"], td["kf"] = torch.zeros(3, 4), torch.ones(3)
    with caplog.at_level(logging.WARNING, logger="optionrl_envs.snake.simulator"):
        out = env.step(td)["next"]
    assert "diverged for snakes [1 2]" in caplog.text
    assert out["diverged"].ravel().tolist() == [False, True, True]
    assert out["done"].ravel().tolist() == [False, True, True]
    assert torch.isfinite(out["psi"]).all()
    assert not env.sim.drive.network.diverged().any()  # reset to the initial CPG state
    np.testing.assert_array_equal(env.sim.drive.network.state[1, 0], 0.1)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # inf - inf
def test_diverged_cpg_state_is_counted_by_the_goal_task_and_ends_a_dm_control_episode():
    env = _goal_env()
    td = env.reset()
    td["action"], td["kf"] = torch.zeros(1, 4), torch.ones(1)
    env.base_env.sim.drive.network.state[0] = np.nan
    out = env.step(td)["next"]
    assert out["diverged"].item() and env.base_env.metrics()["task_diverged"] == 1.0
    dm_env = load()
    dm_env.reset()
    dm_env.task.sim.drive.network.state[0] = np.inf
    timestep = dm_env.step(np.r_[np.zeros(4), 1.0])
    assert timestep.last() and timestep.discount == 0.0
    assert all(np.isfinite(v).all() for v in timestep.observation.values())


# ------------------------------------------------------------------------- 5. Four Rooms
def _four_rooms(batch_size=1, **kwargs):
    env = FourRoomsEnv(batch_size=batch_size, slip=0.0, goal_change_every=None, **kwargs)
    env.reset()
    return env


def _act(env, actions):
    return env.step(TensorDict({"action": torch.tensor(actions)}, batch_size=env.batch_size))


@pytest.mark.parametrize("actions", [[1.7], [NAN], [0.5]])
def test_four_rooms_refuses_non_integer_actions(actions):
    with pytest.raises(
        ValueError, match=rf"action must be an integer in 0\.\.3.*got \[{actions[0]}"
    ):
        _act(_four_rooms(), actions)


@pytest.mark.parametrize("actions", [[4], [-1]])
def test_four_rooms_refuses_out_of_range_actions(actions):
    with pytest.raises(
        ValueError, match=rf"action must be an integer in 0\.\.3.*got \[{actions[0]}"
    ):
        _act(_four_rooms(), actions)


def test_four_rooms_accepts_integral_floats_and_refuses_one_hot_actions():
    assert _act(_four_rooms(), [1.0])["next", "cell"].shape == (1,)
    with pytest.raises(ValueError, match=r"action must hold one index in 0\.\.3 per walker"):
        _act(_four_rooms(), [[0, 1, 0, 0]])


def test_four_rooms_step_of_a_done_walker_without_reset_is_an_error():
    env = _four_rooms(2, goal=0)
    _, cell_index = parse_layout()
    env._cell = torch.tensor([int(cell_index[2, 1]), int(cell_index[3, 3])])  # 0 under the goal
    out = _act(env, [0, 0])
    assert out["next", "done"].ravel().tolist() == [True, False]
    with pytest.raises(ValueError, match=r"walkers \[0\] must be reset before they step"):
        _act(env, [0, 0])
    cell_1 = env._cell[1].item()
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]))
    assert env._cell[1].item() == cell_1  # only the done walker was reset
    _act(env, [0, 0])


def test_four_rooms_step_before_the_first_reset_is_an_error():
    env = FourRoomsEnv(batch_size=1)
    with pytest.raises(ValueError, match=r"walkers \[0\] must be reset before they step"):
        _act(env, [0])


def test_four_rooms_auto_reset_by_torchrl_still_works():
    env = FourRoomsEnv(batch_size=2, max_steps=3, seed=0)
    td = env.rollout(10, break_when_any_done=False)
    assert td["next", "done"].sum() >= 6
    serial = SerialEnv(2, lambda: FourRoomsEnv(batch_size=1, max_steps=2))
    serial.rollout(7, break_when_any_done=False)
    serial.close()
    collector = Collector(env, None, frames_per_batch=20, total_frames=60)
    frames = sum(batch.numel() for batch in collector)
    collector.shutdown()
    assert frames == 60


# ---------------------------------------------------------------- 6. missing kf action entry
def test_missing_kf_names_the_key_and_fixed_kf():
    env = _goal_env()
    td = env.reset()
    td["action"] = torch.zeros(1, 4)
    match = r"kf must be in the action tensordict.*K_f as an action.*fixed_kf=<value>"
    with pytest.raises(ValueError, match=match):
        env.step(td)


def test_missing_cpg_action_names_the_key():
    env = _goal_env(fixed_kf=1.0)
    with pytest.raises(ValueError, match=r"action must be in the action tensordict"):
        env.step(env.reset())


# ------------------------------------------------------------------------ 7. env contracts
def _bound_actions(low: np.ndarray, high: np.ndarray, rng: np.random.Generator) -> list:
    """The exact low and high, the midpoint and a uniform draw inside."""
    return [low, high, (low + high) / 2, rng.uniform(low, high).astype(low.dtype)]


def test_every_face_declares_the_same_finite_bounds():
    config = SnakeConfig()
    n, bound = config.n_links, ACTION_BOUND
    torchrl_spec = SnakeEnv(config).full_action_spec
    goal_spec = _goal_env().full_action_spec
    dm_spec = load(config).action_spec()
    gym_space = SoftSnakeGoalEnv(curriculum="quick").action_space
    for spec in (torchrl_spec, goal_spec):
        assert spec["action"].space.low.min() == -bound and spec["action"].space.high.max() == bound
        kf = spec["kf"].space
        assert math.isclose(kf.low.min(), config.kf_min, rel_tol=1e-6)
        assert math.isclose(kf.high.max(), config.kf_max, rel_tol=1e-6)
    expected_low, expected_high = [-bound] * n + [config.kf_min], [bound] * n + [config.kf_max]
    np.testing.assert_allclose(dm_spec.minimum, expected_low)
    np.testing.assert_allclose(dm_spec.maximum, expected_high)
    np.testing.assert_allclose(gym_space.low, expected_low, rtol=1e-6)
    np.testing.assert_allclose(gym_space.high, expected_high, rtol=1e-6)


@pytest.mark.parametrize("factory", ["snake", "goal", "goal_fixed_kf"])
def test_torchrl_faces_accept_every_action_inside_their_spec(factory):
    env = {
        "snake": lambda: SnakeEnv(batch_size=2),
        "goal": lambda: _goal_env(num_envs=2),
        "goal_fixed_kf": lambda: _goal_env(num_envs=2, fixed_kf=0.75),
    }[factory]()
    check_env_specs(env, seed=0)
    rng = np.random.default_rng(0)
    spec = env.full_action_spec
    draws = {
        key: _bound_actions(spec[key].space.low.numpy(), spec[key].space.high.numpy(), rng)
        for key in spec.keys()
    }
    td = env.reset()
    for i in range(4):
        for key, values in draws.items():
            td[key] = torch.as_tensor(values[i])
        assert spec.is_in(td.select(*spec.keys()))
        out = env.step(td)["next"]
        assert env.full_observation_spec.is_in(out)
        assert env.full_reward_spec.is_in(out) and env.full_done_spec.is_in(out)
        assert torch.isfinite(out["reward"]).all()
        td = out


def test_four_rooms_accepts_every_action_of_its_spec():
    env = FourRoomsEnv(batch_size=4, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    td["action"] = torch.arange(4)
    assert env.full_action_spec.is_in(td.select("action"))
    out = env.step(td)["next"]
    assert env.full_observation_spec.is_in(out) and env.full_done_spec.is_in(out)


@pytest.mark.parametrize("goal_task", [False, True])
def test_dm_control_face_accepts_every_action_inside_its_spec(goal_task):
    config = SnakeConfig()
    task = SnakeGoalTask(load_curriculum("quick"), 1, config, seed=0) if goal_task else None
    env = load(config, task=task)
    spec, obs_spec = env.action_spec(), env.observation_spec()
    assert np.isfinite(spec.minimum).all() and np.isfinite(spec.maximum).all()
    timestep = env.reset()
    rng = np.random.default_rng(0)
    for action in _bound_actions(spec.minimum, spec.maximum, rng):
        spec.validate(action)
        for key, value in timestep.observation.items():
            obs_spec[key].validate(value)
        assert set(timestep.observation) == set(obs_spec)
        timestep = env.step(action)
        assert np.isfinite(timestep.reward) and not timestep.last()


def test_gymnasium_face_accepts_every_action_inside_its_space():
    env = SoftSnakeGoalEnv(curriculum="quick")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    space = env.action_space
    space.seed(0)
    for action in [space.low, space.high, (space.low + space.high) / 2, space.sample()]:
        assert space.contains(action)
        obs, reward, terminated, _, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert np.isfinite(reward) and not terminated and not info["diverged"]


# ------------------------------------------------------------------------------ 8. num_envs
@pytest.mark.parametrize("num_envs", [0, -2, 2.5])
def test_num_envs_must_be_a_positive_int(num_envs):
    with pytest.raises(ValueError, match=rf"num_envs must be an int >= 1, got {num_envs}"):
        make_snake_goal_env(num_envs, QUICK)
    with pytest.raises(
        ValueError, match=rf"batch_size must be an int >= 1, got {num_envs}.*num_envs"
    ):
        FourRoomsEnv(batch_size=num_envs)
    with pytest.raises(
        ValueError, match=rf"batch_size must be an int >= 1, got {num_envs}.*num_envs"
    ):
        SnakeEnv(batch_size=num_envs)
    with pytest.raises(ValueError, match=r"batch_size must be an int >= 1.*num_envs"):
        SnakeSim(SnakeConfig(), batch_size=num_envs)
