"""Calibration of the soft snake against the paper's claims (docs/design.md §5, paper Sec. IV).

The RL operating point is tonic amplitude 0.5: the paper's decoder u^e = sigmoid(a),
u^f = 1 - u^e makes u^e + u^f = 1. There the snake slithers head-first at 0.06-0.12 m/s at
K_f = 1 (paper: 0.083 m/s in simulation) and speed rises with K_f over [0.45, 1.05]
(Fig. ampfreqvel). Constant tonic inputs 0.4-1.0 slither head-first; speed rises with K_f for
tonic 0.4-0.7; biased amplitudes turn one way and the mirrored input the other; u1/u2
switching with a 1/12 duty cycle of u1 turns clockwise (Fig. turn).

Known deviation (xfail, strict): above tonic ~0.7 the snake switches to a fast low-slip gait
(0.3-0.45 m/s) whose speed falls with K_f, so tonic 1 misses the 0.05-0.15 m/s range and the
K_f monotonicity the paper shows for every amplitude.
"""

import numpy as np
import pytest
from scipy.stats import spearmanr

from optionrl_envs.snake import SnakeConfig, SnakeSim, build_model
from optionrl_envs.snake.openloop import (
    forward_and_sideways,
    heading_change,
    mean_velocity,
    rollout_tonic,
)
from optionrl_envs.snake.speed_table import speed_table

CFG = SnakeConfig()
DT = CFG.control_timestep
STEPS_PER_S = round(1.0 / DT)
U1 = np.array([1.0, 0.0] * 4)
U2 = np.array([0.0, 1.0] * 4)
OPERATING_POINT = 0.5  # tonic amplitude when u^e + u^f = 1 (paper eq. decoder)
FAST_GAIT = "above tonic ~0.7 a fast low-slip gait takes over (see module docstring)"


def _forward_and_sideways(out: dict[str, np.ndarray], skip: int) -> tuple[np.ndarray, np.ndarray]:
    return forward_and_sideways(out["head_position"], out["heading"], DT, skip)


def test_slithers_head_first_with_constant_tonic_inputs():
    amplitudes = np.array([0.4, OPERATING_POINT, 0.8, 1.0])
    sim = SnakeSim(CFG, batch_size=len(amplitudes))
    out = rollout_tonic(sim, amplitudes[:, None] * np.ones(8), 1.0, 10 * STEPS_PER_S)
    assert out["diverged"] == 0
    forward, sideways = _forward_and_sideways(out, skip=3 * STEPS_PER_S)
    assert np.all(forward > 0.01)  # moves the way the head points: head first
    assert np.all(forward > 3 * np.abs(sideways))


@pytest.mark.parametrize("amplitude", [OPERATING_POINT, 1.0])
def test_head_first_over_table_ii_ground_friction_range(amplitude):
    configs = [SnakeConfig(ground_friction=mu) for mu in (0.1, 0.8, 1.5)]
    sim = SnakeSim(CFG, models=[build_model(c) for c in configs])
    out = rollout_tonic(sim, np.full((3, 8), amplitude), 1.0, 10 * STEPS_PER_S)
    assert np.all(_forward_and_sideways(out, skip=3 * STEPS_PER_S)[0] > 0.03)


def test_ratchet_wheels_outrun_free_wheels_at_low_kf():
    """Why the ratchet is the default wheel model: at the operating point free wheels barely
    move at K_f = 0.45."""
    configs = [SnakeConfig(wheel_model=m) for m in ("ratchet", "free")]
    speeds = []
    for cfg in configs:
        sim = SnakeSim(cfg, batch_size=1)
        out = rollout_tonic(sim, np.full((1, 8), OPERATING_POINT), 0.45, 10 * STEPS_PER_S)
        speeds.append(_forward_and_sideways(out, skip=3 * STEPS_PER_S)[0][0])
    assert speeds[0] > 0.03 and abs(speeds[1]) < 0.01


def _straight_line_speed(amplitude: float) -> float:
    sim = SnakeSim(CFG, batch_size=1)
    out = rollout_tonic(sim, np.full((1, 8), amplitude), 1.0, 16 * STEPS_PER_S)
    return float(np.linalg.norm(mean_velocity(out["head_position"], DT, skip=4 * STEPS_PER_S)))


def test_straight_line_speed_at_kf_1_at_the_operating_point_matches_paper():
    assert 0.06 <= _straight_line_speed(OPERATING_POINT) <= 0.12  # paper 0.083 m/s


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=FAST_GAIT)
def test_straight_line_speed_at_kf_1_with_tonic_1_matches_paper_range():
    assert 0.05 <= _straight_line_speed(1.0) <= 0.15


def test_speed_rises_with_kf_at_the_operating_point():
    kfs = np.linspace(0.45, 1.05, 7)
    (speed,) = speed_table(CFG, [OPERATING_POINT], kfs, seconds=10.0)
    assert spearmanr(kfs, speed).statistic > 0.8, speed
    assert speed[-1] > 1.5 * speed[0]


@pytest.mark.slow
def test_speed_rises_with_kf_on_a_fine_grid_of_amplitudes():
    kfs = np.linspace(0.45, 1.05, 13)
    for row in speed_table(CFG, [0.4, 0.5, 0.6, 0.7], kfs, seconds=14.0):
        assert spearmanr(kfs, row).statistic > 0.8, row


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=FAST_GAIT)
def test_speed_rises_with_kf_with_tonic_1():
    kfs = np.linspace(0.45, 1.05, 7)
    (speed,) = speed_table(CFG, [1.0], kfs, seconds=10.0)
    assert spearmanr(kfs, speed).statistic > 0.8, speed


def test_biased_amplitudes_turn_and_mirrored_input_turns_the_other_way():
    bias = np.array([0.4, 0.6, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    mirrored = np.array([0.6, 0.4, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    sim = SnakeSim(CFG, batch_size=2)
    out = rollout_tonic(sim, np.stack([bias, mirrored]), 1.0, 16 * STEPS_PER_S)
    turn = heading_change(out["heading"], window=2 * STEPS_PER_S, skip=2 * STEPS_PER_S)
    # u1e < u1f biases psi_1 negative (flexor): the robot turns clockwise (paper Fig. turn a).
    assert turn[0] < -0.3
    assert turn[1] > 0.3


def _duty_cycle_schedule(config: SnakeConfig, period: float = 0.96):
    """u1 for 1/12 of every period, u2 for the rest (paper Sec. IV-A, Fig. turn b/d)."""
    steps = round(period / config.control_timestep)
    on = round(steps / 12)
    assert on * 12 == steps, "choose a period that is 12 whole control steps"
    return lambda t: U1 if t % steps < on else U2


def test_duty_cycle_switching_turns_clockwise():
    cfg = SnakeConfig(control_timestep=0.02)
    sim = SnakeSim(cfg, batch_size=1)
    out = rollout_tonic(sim, _duty_cycle_schedule(cfg), 1.0, 1500)
    assert out["psi"][300:].mean() < -0.1  # longer flexor bending (Fig. turn d)
    turn = heading_change(out["heading"], window=60, skip=120)
    assert turn[0] < -0.5


@pytest.mark.slow
def test_duty_cycle_switching_makes_a_clockwise_circle():
    cfg = SnakeConfig(control_timestep=0.02)
    sim = SnakeSim(cfg, batch_size=1)
    out = rollout_tonic(sim, _duty_cycle_schedule(cfg), 1.0, 10_000)
    assert heading_change(out["heading"], window=60, skip=120)[0] < -2 * np.pi
    path = out["head_position"][2000:, 0]
    radius = np.linalg.norm(path - path.mean(axis=0), axis=1)
    assert radius.std() < 0.1 * radius.mean()  # a closed circle, not a spiral
