"""Soft snake MJCF model: structure, masses, friction mapping, tendons, chambers, pressure lag."""

import math

import mujoco
import numpy as np
import pytest

from optionrl_envs.snake import SnakeConfig, SnakeLayout, SnakeSim, build_model, chamber_commands
from optionrl_envs.snake.model import GRAVITY
from optionrl_envs.snake.sensors import curvatures


def _forward(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return data


@pytest.mark.parametrize("n_links", [3, 4, 6])
def test_model_builds_with_expected_structure(n_links):
    cfg = SnakeConfig(n_links=n_links, segments_per_link=3)
    model = build_model(cfg)
    n_modules, n_wheels = n_links + 1, 2 * (n_links + 1)
    assert model.njnt == 1 + n_links * 3 + n_wheels
    assert model.ntendon == n_links
    assert model.na == 2 * n_links  # one pressure state per chamber
    assert model.nu == 2 * n_links + n_wheels  # chambers + ratchets
    assert model.nbody == 1 + n_links * 3 + n_modules + n_wheels  # world + bodies
    head = model.body("head").id
    assert model.body_subtreemass[head] == pytest.approx(cfg.total_mass, rel=1e-9)
    assert model.body("head").mass[0] == pytest.approx(cfg.head_mass)
    assert model.body("tail").mass[0] == pytest.approx(cfg.tail_mass)
    for i in range(1, n_links):
        assert model.body(f"module{i}").mass[0] == pytest.approx(cfg.module_mass)
    assert cfg.outside_table_ii() == []
    data = _forward(model)
    height = data.qpos[2]
    mujoco.mj_step(model, data, 200)
    assert np.isfinite(data.qpos).all()
    assert data.qpos[2] == pytest.approx(height, abs=2e-3)  # rests on its wheels


def test_default_masses_are_inside_table_ii_and_outside_is_reported():
    assert SnakeConfig().outside_table_ii() == []
    assert SnakeConfig(head_mass=0.2).outside_table_ii() == ["head_mass=0.2 not in [0.075, 0.125]"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_links": 1}, "n_links must be >= 2"),
        ({"wheel_model": "magic"}, "wheel_model must be one of"),
        ({"control_timestep": 0.051}, "whole multiple of timestep"),
        ({"pressure_lag": -0.1}, "pressure_lag must be a positive"),
        ({"kf_min": 1.2, "kf_max": 1.0}, "kf_min"),
        ({"max_link_bend": 0.0}, "max_link_bend must be a positive"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SnakeConfig(**kwargs)


def test_wheel_contacts_use_ground_friction_and_only_wheels_touch():
    cfg = SnakeConfig(ground_friction=0.37)
    model = build_model(cfg)
    data = _forward(model)
    assert data.ncon == 2 * cfg.n_modules
    floor = model.geom("floor").id
    for contact in data.contact[: data.ncon]:
        other = contact.geom2 if contact.geom1 == floor else contact.geom1
        assert floor in (contact.geom1, contact.geom2)
        assert "wheel" in model.geom(other).name
        assert contact.friction[0] == pytest.approx(0.37)  # floor priority, not max of the pair


def test_wheel_rolling_resistance_is_crr_times_static_load_times_radius():
    cfg = SnakeConfig(wheel_friction=0.08)
    model = build_model(cfg)
    load = cfg.total_mass * GRAVITY / (2 * cfg.n_modules)
    dof = model.jnt_dofadr[model.joint("module2_wheel_left").id]
    assert model.dof_frictionloss[dof] == pytest.approx(0.08 * load * cfg.wheel_radius)


def test_ratchet_resists_backward_rolling_only():
    cfg = SnakeConfig(wheel_model="ratchet", ratchet_damping=0.02)
    model = build_model(cfg)
    data = mujoco.MjData(model)
    joint = model.joint("head_wheel_left")
    act = model.actuator("ratchet_head_wheel_left").id
    for qvel, expected in ((3.0, 0.0), (-3.0, 0.06)):
        data.qvel[:] = 0.0
        data.qvel[joint.dofadr[0]] = qvel
        mujoco.mj_forward(model, data)
        assert data.actuator_force[act] == pytest.approx(expected)
    assert SnakeConfig(wheel_model="free").wheel_model == "free"
    assert build_model(SnakeConfig(wheel_model="free")).nu == 2 * cfg.n_links


def test_curvature_is_tendon_bend_over_link_length():
    cfg = SnakeConfig(n_links=3, segments_per_link=5, link_length=0.12)
    model = build_model(cfg)
    layout = SnakeLayout.from_model(model, cfg)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[layout.bend_qpos.ravel()] = rng.uniform(-0.3, 0.3, layout.bend_qpos.size)
    mujoco.mj_forward(model, data)
    kappa = curvatures(data.qpos[None], layout)[0]
    np.testing.assert_allclose(kappa, data.ten_length[:3] / 0.12, rtol=1e-12)
    by_hand = data.qpos[layout.bend_qpos].sum(axis=1) / 0.12
    np.testing.assert_allclose(kappa, by_hand, rtol=1e-12)


def test_chamber_pressure_spreads_torque_evenly_and_bends_link_by_tau_over_stiffness():
    cfg = SnakeConfig(bend_stiffness=0.04, torque_per_psi=0.01, bend_damping=0.002)
    model = build_model(cfg)
    layout = SnakeLayout.from_model(model, cfg)
    data = mujoco.MjData(model)
    data.act[layout.chamber_act[2]] = 3.0  # extensor of link 2 at 3 psi
    mujoco.mj_forward(model, data)
    dofs = model.jnt_dofadr[[model.joint(f"bend2_{k}").id for k in range(4)]]
    np.testing.assert_allclose(data.qfrc_actuator[dofs], 0.03, rtol=1e-12)
    others = model.jnt_dofadr[[model.joint(f"bend1_{k}").id for k in range(4)]]
    np.testing.assert_allclose(data.qfrc_actuator[others], 0.0, atol=1e-15)
    # Static bend under a held pressure: delta = tau / K_link, whatever the segmentation
    # (without gravity, so that no wheel friction resists the bending).
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    data.ctrl[layout.chamber_ctrl[3]] = 4.0  # flexor of link 2: negative bend
    mujoco.mj_step(model, data, 2500)
    delta = data.qpos[layout.bend_qpos[1]].sum()
    assert delta == pytest.approx(-4.0 * 0.01 / 0.04, rel=0.02)


def test_segment_hinge_limits_saturate_the_link_bend_near_max_link_bend():
    cfg = SnakeConfig(max_link_bend=0.8, segments_per_link=4)
    model = build_model(cfg)
    layout = SnakeLayout.from_model(model, cfg)
    hinge = model.joint("bend3_2").id
    assert model.jnt_limited[hinge]
    np.testing.assert_allclose(model.jnt_range[hinge], [-0.2, 0.2], rtol=1e-12)  # radians
    # A held pressure whose free bend tau / K = 8 * 0.05 / 0.05 = 8 rad would far exceed the
    # limit; the limit holds the link near 0.8 rad (the soft limit yields ~0.25 rad at 0.4 N m).
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    data.ctrl[layout.chamber_ctrl[4]] = cfg.max_pressure  # extensor of link 3
    mujoco.mj_step(model, data, 2500)
    delta = data.qpos[layout.bend_qpos[2]].sum()
    assert 0.8 <= delta <= 1.1
    # Below the limit the bend is the linear tau / K (limits are inactive).
    data = mujoco.MjData(model)
    data.ctrl[layout.chamber_ctrl[4]] = 0.5
    mujoco.mj_step(model, data, 2500)
    assert data.qpos[layout.bend_qpos[2]].sum() == pytest.approx(0.5 * 0.05 / 0.05, rel=0.02)


def test_chamber_commands_match_hand_values_and_are_exclusive():
    psi = np.array([[0.5, -0.25, 0.0, 1.0]])
    expected = np.array([[4.0, 0.0, 0.0, 2.0, 0.0, 0.0, 8.0, 0.0]])
    np.testing.assert_allclose(chamber_commands(psi, 8.0), expected)
    sim = SnakeSim(SnakeConfig(), batch_size=2)
    rng = np.random.default_rng(1)
    for _ in range(40):
        sim.step(rng.normal(0, 2, (2, 4)), rng.uniform(0.45, 1.05, 2))
        commands = np.stack([d.ctrl[sim.layout.chamber_ctrl] for d in sim.datas])
        pairs = commands.reshape(2, 4, 2)
        assert np.all(pairs.min(axis=-1) == 0.0)  # never both chambers of a link commanded
        assert np.all(commands >= 0.0) and np.all(commands <= sim.config.max_pressure)


@pytest.mark.parametrize("lag", [0.08, 0.15])
def test_pressure_lag_time_constant_from_step_response(lag):
    cfg = SnakeConfig(pressure_lag=lag)
    model = build_model(cfg)
    layout = SnakeLayout.from_model(model, cfg)
    data = mujoco.MjData(model)
    chamber = layout.chamber_act[0]
    data.ctrl[layout.chamber_ctrl[0]] = cfg.max_pressure
    trace = []
    for _ in range(300):
        mujoco.mj_step(model, data)
        trace.append(data.act[chamber])
    t = cfg.timestep * np.arange(1, 301)
    trace = np.asarray(trace)
    target = (1.0 - math.exp(-1.0)) * cfg.max_pressure
    k = int(np.argmax(trace >= target))
    t63 = t[k - 1] + (target - trace[k - 1]) / (trace[k] - trace[k - 1]) * cfg.timestep
    assert t63 == pytest.approx(lag, rel=0.01)
    np.testing.assert_allclose(trace, cfg.max_pressure * (1 - np.exp(-t / lag)), rtol=1e-9)


def test_per_snake_max_pressure_scales_commands():
    sim = SnakeSim(SnakeConfig(max_pressure=12.0), batch_size=2)
    sim.max_pressure[1] = 6.0
    sim.step(np.zeros((2, 4)), np.ones(2))
    ctrl = np.stack([d.ctrl[sim.layout.chamber_ctrl] for d in sim.datas])
    np.testing.assert_allclose(ctrl[1], 0.5 * ctrl[0], rtol=1e-12)
    assert ctrl[0].max() > 0.0
