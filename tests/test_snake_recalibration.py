"""Issue 8 §2 recalibration: flow-limited chambers make K_f the speed lever (paper Sec. IV-C).

The mechanism (``SnakeConfig.fill_rate`` / ``vent_rate``, psi/s): a chamber pressure p driven
by a held command c follows dp/dt = +r_f while p < c, -r_v while p > c and stays at c once it
gets there (choked valve flow into a soft chamber of compliance C: dp/dt = Q / C). Fast tests
check it by hand on one actuator and against the CPG-driven commands on every face; the slow
tests assert the targets fixed before measuring (envs/snake/README.md "K_f as the speed lever")
on the :data:`PAPER_KF_CALIBRATION` preset:

1. speed rises with K_f in every amplitude row (Spearman >= 0.9) and over the map
   Spearman(v, K_f) > Spearman(v, u);
2. at every K_f the fastest amplitude is at most 1.6x the slowest;
3. 0.06-0.12 m/s at K_f = 1, u = 0.5 (paper 0.083 m/s), head first everywhere on the grid;
4. Fig. turn: biased amplitudes and the 1/12 duty cycle turn clockwise, mirrors the other way.

The defaults (lagged chambers) are not changed; tests/test_snake_calibration.py covers them.
"""

import dataclasses

import mujoco
import numpy as np
import pytest
from scipy.stats import spearmanr

from optionrl_envs.snake import SnakeConfig, SnakeLayout, SnakeSim, build_model, load
from optionrl_envs.snake.actuation import flow_limited_inputs
from optionrl_envs.snake.config import PAPER_KF_CALIBRATION, PRESETS
from optionrl_envs.snake.openloop import forward_and_sideways, heading_change, rollout_tonic

PRESET = PAPER_KF_CALIBRATION
DT = PRESET.control_timestep
STEPS_PER_S = round(1.0 / DT)
AMPLITUDES = np.array([0.4, 0.5, 0.6, 0.7, 0.8])  # the paper's grid u in [0.4, 0.8]
KFS = np.linspace(0.45, 1.05, 5)  # and K_f in [0.45, 1.05]
REFERENCE = (0.5, 1.0)  # (u, K_f) of target 3


# ----------------------------------------------------------------------------- configuration
def test_new_fields_default_to_todays_lagged_chambers():
    cfg = SnakeConfig()
    assert cfg.fill_rate is None and cfg.vent_rate is None and not cfg.flow_limited
    model = build_model(cfg)
    layout = SnakeLayout.from_model(model, cfg)
    ids = layout.chamber_ctrl
    assert np.all(model.actuator_dyntype[ids] == mujoco.mjtDyn.mjDYN_FILTEREXACT)
    np.testing.assert_array_equal(model.actuator_dynprm[ids, 0], cfg.pressure_lag)
    np.testing.assert_array_equal(model.actuator_ctrlrange[ids], [[0.0, cfg.max_pressure]] * 8)


def test_preset_changes_only_the_chamber_flow():
    assert SnakeConfig.preset("paper_kf") is PRESET and PRESETS["lagged"] == SnakeConfig()
    changed = {
        f.name
        for f in dataclasses.fields(SnakeConfig)
        if getattr(PRESET, f.name) != getattr(SnakeConfig(), f.name)
    }
    assert changed == {"fill_rate"}
    assert PRESET.flow_limited and PRESET.vent_rate_or_fill == PRESET.fill_rate == 3.5
    assert PRESET.outside_table_ii() == []
    with pytest.raises(ValueError, match="unknown snake preset"):
        SnakeConfig.preset("fast")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fill_rate": 0.0}, "fill_rate must be None or a positive"),
        ({"fill_rate": float("inf")}, "fill_rate must be None or a positive"),
        ({"fill_rate": True}, "fill_rate must be None or a positive"),
        ({"fill_rate": 3.0, "vent_rate": -1.0}, "vent_rate must be None or a positive"),
        ({"vent_rate": 2.0}, "vent_rate needs fill_rate"),
    ],
)
def test_bad_flow_rates_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SnakeConfig(**kwargs)


def test_flow_limited_model_is_an_integrator_clamped_to_its_pressure_range():
    cfg = SnakeConfig(fill_rate=3.0, vent_rate=2.0)
    model = build_model(cfg)
    ids = SnakeLayout.from_model(model, cfg).chamber_ctrl
    assert np.all(model.actuator_dyntype[ids] == mujoco.mjtDyn.mjDYN_INTEGRATOR)
    assert np.all(model.actuator_actlimited[ids] == 1)
    np.testing.assert_array_equal(model.actuator_ctrlrange[ids], [[-2.0, 3.0]] * 8)
    np.testing.assert_array_equal(model.actuator_actrange[ids], [[0.0, cfg.max_pressure]] * 8)


# --------------------------------------------------------------------------------- mechanism
def test_flow_limited_inputs_by_hand():
    command = np.array([4.0, 0.0, 2.0, 0.0])
    pressure = np.array([1.0, 3.0, 2.0, 0.0])
    rate, actrange = flow_limited_inputs(command, pressure, fill_rate=3.5, vent_rate=2.0)
    np.testing.assert_array_equal(rate, [3.5, -2.0, 0.0, 0.0])
    np.testing.assert_array_equal(actrange, [[1.0, 4.0], [0.0, 3.0], [2.0, 2.0], [0.0, 0.0]])


def test_one_chamber_fills_and_vents_at_constant_rates_and_stops_at_the_command():
    """Extensor 1 commanded to 4 psi for 1.5 s, then to 1 psi for 2 s, r_f 3.5, r_v 2 psi/s:
    p(t) = min(4, 3.5 t), then p(t) = max(1, 4 - 2 (t - 1.5)) (it reached 4 psi at 8/7 s),
    at every physics step; the flexor stays at 0."""
    cfg = SnakeConfig(fill_rate=3.5, vent_rate=2.0)
    model = build_model(cfg)
    data = mujoco.MjData(model)
    layout = SnakeLayout.from_model(model, cfg)
    ids, acts = layout.chamber_ctrl, layout.chamber_act
    n_fill, n_vent = 30, 40  # control intervals of 0.05 s
    trace = []
    for k in range(n_fill + n_vent):
        command = np.zeros(8)
        command[0] = 4.0 if k < n_fill else 1.0
        rate, actrange = flow_limited_inputs(command, data.act[acts], 3.5, 2.0)
        data.ctrl[ids] = rate
        model.actuator_actrange[ids] = actrange
        for _ in range(cfg.n_substeps):
            mujoco.mj_step(model, data)
            trace.append(data.act[acts].copy())
    trace = np.asarray(trace)
    t = cfg.timestep * np.arange(1, trace.shape[0] + 1)
    t_switch = n_fill * cfg.control_timestep
    expected = np.where(
        t <= t_switch + 1e-12,
        np.minimum(4.0, 3.5 * t),
        np.maximum(1.0, 4.0 - 2.0 * (t - t_switch)),
    )
    np.testing.assert_allclose(trace[:, 0], expected, atol=1e-9)
    np.testing.assert_array_equal(trace[:, 1:], 0.0)


def _exact_flow_step(pressure, command, cfg):
    """Chamber pressures one held control interval T later: min(c, p + r_f T) when filling,
    max(c, p - r_v T) when venting."""
    up = np.minimum(command, pressure + cfg.fill_rate * cfg.control_timestep)
    down = np.maximum(command, pressure - cfg.vent_rate_or_fill * cfg.control_timestep)
    return np.where(command > pressure, up, np.where(command < pressure, down, pressure))


@pytest.mark.parametrize("vent_rate", [None, 1.5])
def test_cpg_driven_pressures_follow_the_flow_law_exactly(vent_rate):
    cfg = SnakeConfig(fill_rate=3.5, vent_rate=vent_rate)
    sim = SnakeSim(cfg, batch_size=2)
    rng = np.random.default_rng(3)
    pressure = sim.sensors()["pressure"].copy()
    np.testing.assert_array_equal(pressure, 0.0)
    moved = False
    for k in range(60):
        sim.step(rng.normal(0.0, 1.5, (2, 4)), rng.uniform(0.45, 1.05, 2))
        command = sim.ctrl.copy()  # the commands held during this step were set by begin_step
        new = sim.sensors()["pressure"]
        np.testing.assert_allclose(new, _exact_flow_step(pressure, command, cfg), atol=1e-9)
        moved |= bool(np.abs(new - pressure).max() > 0.1)
        pressure = new.copy()
        if k == 30:
            sim.reset(np.array([1]))
            pressure[1] = 0.0
            np.testing.assert_array_equal(sim.sensors()["pressure"][1], 0.0)
    assert moved
    # the commands themselves are still exclusive per link (paper Sec. III)
    assert np.all(sim.ctrl.reshape(2, 4, 2).min(axis=-1) == 0.0)


def test_dm_control_face_gets_the_same_flow_limited_physics():
    """The dm_control face lets control.Environment step the physics; the chamber inputs are
    written in begin_step, so both faces give the same trajectory."""
    dm_env = load(PRESET)
    dm_env.reset()
    sim = SnakeSim(PRESET, batch_size=1)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a, kf = np.clip(rng.normal(0.0, 1.5, 4), -3.0, 3.0), rng.uniform(0.45, 1.05)
        timestep = dm_env.step(np.r_[a, kf])
        sim.step(a[None], np.array([kf]))
    np.testing.assert_allclose(timestep.observation["pressure"], sim.sensors()["pressure"][0])
    np.testing.assert_allclose(dm_env.physics.data.qpos, sim.qpos[0], atol=1e-9)


def test_flow_limited_snakes_need_their_own_models_and_matching_dynamics():
    model = build_model(PRESET)
    with pytest.raises(ValueError, match="one MjModel per snake"):
        SnakeSim(PRESET, models=[model, model])
    with pytest.raises(ValueError, match="do not match the config"):
        SnakeSim(SnakeConfig(), models=[model])
    with pytest.raises(ValueError, match="do not match the config"):
        SnakeSim(PRESET, models=[build_model(SnakeConfig())])


# ------------------------------------------------------------------- targets on the preset
@pytest.fixture(scope="module")
def preset_grid():
    """Head-first and sideways speeds on AMPLITUDES x KFS plus REFERENCE, 12 s, first 4 s
    skipped, one batch."""
    u = np.concatenate([np.repeat(AMPLITUDES, KFS.size), [REFERENCE[0]]])
    kf = np.concatenate([np.tile(KFS, AMPLITUDES.size), [REFERENCE[1]]])
    sim = SnakeSim(PRESET, batch_size=u.size)
    out = rollout_tonic(sim, u[:, None] * np.ones(8), kf, 12 * STEPS_PER_S)
    assert out["diverged"] == 0
    forward, sideways = forward_and_sideways(
        out["head_position"], out["heading"], DT, skip=4 * STEPS_PER_S
    )
    shape = (AMPLITUDES.size, KFS.size)
    return forward[:-1].reshape(shape), sideways[:-1].reshape(shape), forward[-1]


@pytest.mark.slow
def test_target_1_speed_rises_with_kf_in_every_row_and_kf_beats_amplitude(preset_grid):
    speed, _, _ = preset_grid
    for row in speed:
        assert spearmanr(KFS, row).statistic >= 0.9, row
    uu, kk = np.meshgrid(AMPLITUDES, KFS, indexing="ij")
    s_kf = spearmanr(kk.ravel(), speed.ravel()).statistic
    s_u = spearmanr(uu.ravel(), speed.ravel()).statistic
    assert s_kf > s_u, (s_kf, s_u)


@pytest.mark.slow
def test_target_2_amplitude_hardly_matters_at_any_kf(preset_grid):
    speed, _, _ = preset_grid
    assert np.all(speed.max(axis=0) <= 1.6 * speed.min(axis=0)), speed


@pytest.mark.slow
def test_target_3_paper_speed_at_the_operating_point_and_head_first_everywhere(preset_grid):
    speed, sideways, reference = preset_grid
    assert 0.06 <= reference <= 0.12  # paper 0.083 m/s
    assert np.all(speed > 0.02)  # head first
    assert np.all(speed > 3 * np.abs(sideways))


@pytest.mark.slow
def test_target_4_biased_amplitudes_turn_clockwise_and_the_mirror_counter_clockwise():
    bias = np.array([0.4, 0.6, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    mirrored = np.array([0.6, 0.4, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    sim = SnakeSim(PRESET, batch_size=2)
    out = rollout_tonic(sim, np.stack([bias, mirrored]), 1.0, 16 * STEPS_PER_S)
    turn = heading_change(out["heading"], window=2 * STEPS_PER_S, skip=2 * STEPS_PER_S)
    assert turn[0] < -0.3 and turn[1] > 0.3, turn


@pytest.mark.slow
def test_target_4_duty_cycle_turns_clockwise_and_the_mirror_counter_clockwise():
    """u1 for 1/12 of a 0.96 s period and u2 the rest (paper Sec. IV-A), and its mirror."""
    cfg = dataclasses.replace(PRESET, control_timestep=0.02)
    u1, u2 = np.array([1.0, 0.0] * 4), np.array([0.0, 1.0] * 4)
    steps, on = 48, 4  # 0.96 s period, 1/12 of it

    def schedule(t):
        slot = t % steps < on
        return np.stack([u1 if slot else u2, u2 if slot else u1])

    sim = SnakeSim(cfg, batch_size=2)
    out = rollout_tonic(sim, schedule, 1.0, 1500)
    psi_mean = out["psi"][300:].mean(axis=(0, 2))
    assert psi_mean[0] < -0.1 and psi_mean[1] > 0.1  # longer flexor bending (Fig. turn d)
    turn = heading_change(out["heading"], window=60, skip=120)
    assert turn[0] < -0.5 and turn[1] > 0.5, turn
