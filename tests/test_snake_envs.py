"""The two faces of the snake (TorchRL SnakeEnv, dm_control OpenLoopLocomotion) on one core."""

import logging

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from optionrl_envs.snake import SnakeConfig, SnakeEnv, load
from optionrl_envs.snake.openloop import forward_and_sideways
from optionrl_envs.snake.speed_table import speed_table


def _step(env: SnakeEnv, td, action, kf):
    td = td.clone()
    td["action"] = torch.as_tensor(action, dtype=torch.float32)
    td["kf"] = torch.as_tensor(kf, dtype=torch.float32)
    return env.step(td)["next"]


@pytest.mark.parametrize("batch_size", [1, 3])
def test_check_env_specs(batch_size):
    env = SnakeEnv(SnakeConfig(n_links=3), batch_size=batch_size)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td["curvature"].shape == (batch_size, 3)
    assert td["pressure"].shape == (batch_size, 6)
    assert td["head_position"].dtype == torch.float32


def test_dm_control_and_torchrl_faces_give_the_same_trajectory():
    cfg = SnakeConfig()
    dm_env = load(cfg)
    timestep = dm_env.reset()
    env = SnakeEnv(cfg, batch_size=2)
    td = env.reset()
    np.testing.assert_allclose(timestep.observation["psi"], td["psi"][0].numpy(), rtol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.normal(0.0, 1.5, 4).astype(np.float32)
        kf = np.float32(rng.uniform(0.45, 1.05))
        timestep = dm_env.step(np.r_[a, kf].astype(np.float64))
        td = _step(env, td, np.stack([a, a]), [kf, kf])
        for key, value in timestep.observation.items():
            np.testing.assert_allclose(td[key][0].numpy(), value, rtol=1e-5, atol=1e-6)
        assert td["reward"][0, 0].item() == pytest.approx(timestep.reward, rel=1e-5, abs=1e-7)
    np.testing.assert_allclose(env.sim.qpos[0], dm_env.physics.data.qpos, atol=1e-9)
    np.testing.assert_array_equal(env.sim.qpos[0], env.sim.qpos[1])
    assert np.abs(env.sim.qpos[0, :2]).max() > 0.01  # it actually moved


def test_reward_is_head_velocity_along_start_heading():
    env = SnakeEnv(batch_size=1)
    td = env.reset()
    for _ in range(5):
        td = _step(env, td, np.zeros((1, 4)), [1.0])
    vx, vy = env.sim.qvel[0, :2]
    assert td["reward"].item() == pytest.approx(vx, rel=1e-5)  # start heading is +x
    assert td["head_velocity"][0].numpy() == pytest.approx([vx, vy], rel=1e-5)


def test_partial_reset_resets_only_selected_snakes():
    env = SnakeEnv(batch_size=3)
    td = env.reset()
    for _ in range(20):
        td = _step(env, td, np.zeros((3, 4)), np.ones(3))
    before = env.sim.qpos.copy()
    td["_reset"] = torch.tensor([[True], [False], [False]])
    out = env.reset(td)
    np.testing.assert_array_equal(env.sim.qpos[1:], before[1:])
    np.testing.assert_allclose(out["head_position"][0].numpy(), [0.0, 0.0], atol=1e-12)
    assert not out["done"].any()
    assert np.abs(out["head_position"][1].numpy()).max() > 0.01


def test_seeded_cpg_noise_is_reproducible():
    def rollout(seed):
        env = SnakeEnv(batch_size=2, randomize_cpg=True)
        env.set_seed(seed)
        td = env.reset()
        for _ in range(10):
            td = _step(env, td, np.zeros((2, 4)), np.ones(2))
        return td["head_position"].numpy()

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.allclose(rollout(3), rollout(4))


def test_float32_kf_at_the_range_ends_is_accepted():
    env = SnakeEnv(batch_size=2)
    td = _step(env, env.reset(), np.zeros((2, 4)), np.array([0.45, 1.05], dtype=np.float32))
    assert torch.isfinite(td["psi"]).all()


def test_bad_inputs_raise_clear_errors():
    env = SnakeEnv(batch_size=2)
    td = env.reset()
    with pytest.raises(ValueError, match=r"kf must lie in \[0.45, 1.05\]"):
        _step(env, td, np.zeros((2, 4)), [1.0, 2.0])
    with pytest.raises(ValueError, match="action must be finite"):
        _step(env, td, np.full((2, 4), np.nan), [1.0, 1.0])
    dm_env = load()
    dm_env.reset()
    with pytest.raises(ValueError, match=r"action must have shape \(5,\)"):
        dm_env.step(np.zeros(4))


def test_divergence_flags_resets_and_never_emits_nan(caplog):
    env = SnakeEnv(batch_size=3)
    td = env.reset()
    for _ in range(5):
        td = _step(env, td, np.zeros((3, 4)), np.ones(3))
    env.sim.datas[1].qvel[:] = 1e12  # force an explosion of snake 1
    with caplog.at_level(logging.WARNING, logger="optionrl_envs.snake.simulator"):
        out = _step(env, td, np.zeros((3, 4)), np.ones(3))
    assert "diverged for snakes [1]" in caplog.text
    assert out["diverged"].ravel().tolist() == [False, True, False]
    assert out["done"].ravel().tolist() == [False, True, False]
    assert out["terminated"].ravel().tolist() == [False, True, False]
    assert out["reward"][1].item() == 0.0
    for key in ("head_position", "head_velocity", "curvature", "psi", "pressure"):
        assert torch.isfinite(out[key]).all()
    np.testing.assert_allclose(out["head_position"][1].numpy(), [0.0, 0.0], atol=1e-12)
    out = _step(env, out, np.zeros((3, 4)), np.ones(3))
    assert not out["diverged"].any()  # the reset snake carries on


def test_divergence_in_nan_state_is_caught(caplog):
    env = SnakeEnv(batch_size=2)
    td = env.reset()
    env.sim.datas[0].qpos[0] = np.nan
    with caplog.at_level(logging.WARNING):
        out = _step(env, td, np.zeros((2, 4)), np.ones(2))
    assert out["diverged"].ravel().tolist() == [True, False]
    assert torch.isfinite(out["head_position"]).all()


def test_dm_control_face_ends_episode_on_divergence():
    dm_env = load()
    dm_env.reset()
    dm_env.step(np.r_[np.zeros(4), 1.0])
    dm_env.physics.data.qvel[:] = 1e12
    timestep = dm_env.step(np.r_[np.zeros(4), 1.0])
    assert timestep.last() and timestep.discount == 0.0
    assert all(np.isfinite(v).all() for v in timestep.observation.values())
    assert dm_env.step(np.r_[np.zeros(4), 1.0]).first()  # dm_control resets after LAST


def test_threaded_physics_gives_identical_results():
    def rollout(n_threads):
        env = SnakeEnv(batch_size=4, n_threads=n_threads)
        td = env.reset()
        rng = np.random.default_rng(5)
        for _ in range(10):
            td = _step(env, td, rng.normal(0, 1, (4, 4)), rng.uniform(0.45, 1.05, 4))
        return env.sim.qpos.copy()

    np.testing.assert_array_equal(rollout(1), rollout(2))


@pytest.mark.parametrize("n_links", [2, 6])
def test_other_link_counts_step_and_move(n_links):
    env = SnakeEnv(SnakeConfig(n_links=n_links), batch_size=1)
    td = env.reset()
    for _ in range(40):
        td = _step(env, td, np.zeros((1, n_links)), [1.0])
    assert td["curvature"].shape == (1, n_links)
    assert not td["diverged"].any()
    assert np.abs(td["curvature"].numpy()).max() > 0.5  # the links bend


def test_forward_and_sideways_resolve_mean_velocity_along_mean_heading():
    # Two snakes, 3 samples at dt = 0.5: snake 0 moves (+1, 0) m per step heading 0;
    # snake 1 moves (0, -1) per step while its heading swings -pi/2 +- 0.3 (mean -pi/2).
    position = np.array([[[0, 0], [0, 0]], [[1, 0], [0, -1]], [[2, 0], [0, -2]]], float)
    heading = np.array([[0.0, -np.pi / 2 - 0.3], [0.0, -np.pi / 2 + 0.3], [0.0, -np.pi / 2]])
    forward, sideways = forward_and_sideways(position, heading, dt=0.5)
    np.testing.assert_allclose(forward, [2.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(sideways, [0.0, 0.0], atol=1e-12)
    # Skipping the first step: mean heading of snake 1 is -pi/2 + 0.15, velocity still (0, -2).
    forward, sideways = forward_and_sideways(position, heading, dt=0.5, skip=1)
    np.testing.assert_allclose(forward, [2.0, 2.0 * np.cos(0.15)], atol=1e-12)
    np.testing.assert_allclose(sideways, [0.0, -2.0 * np.sin(0.15)], atol=1e-12)


def test_speed_table_shape_sign_and_bad_window():
    table = speed_table(SnakeConfig(), [0.5], [0.6, 1.0], seconds=3.0, skip_seconds=1.0)
    assert table.shape == (1, 2) and np.all(table > 0)  # head first
    with pytest.raises(ValueError, match="skip_seconds < seconds"):
        speed_table(SnakeConfig(), [0.5], [1.0], seconds=1.0, skip_seconds=2.0)


def test_cpg_drive_records_the_tonic_inputs_it_applied():
    from optionrl_envs.cpg import decode_action
    from optionrl_envs.snake import CpgDrive, SnakeConfig

    drive = CpgDrive(SnakeConfig(), batch_size=2)
    np.testing.assert_allclose(drive.tonic, 0.5)  # neutral u^e = u^f = 0.5 before any step
    action = np.array([[1.0, -2.0, 0.0, 3.0], [0.5, 0.5, 0.5, 0.5]])
    drive.advance(action, np.ones(2))
    np.testing.assert_allclose(drive.tonic, decode_action(action))
    drive.reset(np.array([1]))
    np.testing.assert_allclose(drive.tonic[1], 0.5)
    np.testing.assert_allclose(drive.tonic[0], decode_action(action)[0])
