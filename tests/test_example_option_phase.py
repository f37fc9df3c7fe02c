"""examples/option_phase.py: the explained share on hand-computed tables, the phase of a known
oscillation, the decision on synthetic options that do and do not follow it, bad input before
any rollout, and the script end to end on a real (tiny) DAC run."""

import json
import math
from argparse import Namespace

import numpy as np
import pytest

from optionrl.apps.train import compose_config, run
from optionrl.train.checkpoint import save_checkpoint

PERIOD = 40  # steps per cycle of the synthetic gaits


@pytest.fixture(scope="module")
def phase_script():
    from conftest import _example

    yield from _example("option_phase")


def args(**overrides) -> Namespace:
    values = {"burn_in": 50, "bins": 12, "nulls": 300} | overrides
    return Namespace(**values)


def test_explained_share_of_hand_computed_tables(phase_script):
    share = phase_script.explained_share
    # the phase bin determines the option: U = 1
    assert share(np.array([0, 1] * 50), np.array([0, 1] * 50), 2, 2) == pytest.approx(1.0)
    # counts in product form (every option equally often in every bin): U = 0 exactly
    option, bins = np.array([0, 1, 0, 1]), np.array([0, 0, 1, 1])
    assert share(option, bins, 2, 2) == pytest.approx(0.0, abs=1e-15)
    # counts [[3, 1], [1, 3]]: p(w, b) = [[3/8, 1/8], [1/8, 3/8]], p(w) = p(b) = 1/2, so
    # I = 2 (3/8) ln(3/2) + 2 (1/8) ln(1/2) and H = ln 2
    option = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    bins = np.array([0, 0, 0, 1, 0, 1, 1, 1])
    expected = (0.75 * math.log(1.5) - 0.25 * math.log(2)) / math.log(2)
    assert share(option, bins, 2, 2) == pytest.approx(expected)  # 0.18872
    # one option only: no uncertainty to explain, exactly 0 (whatever the bins' rounding)
    assert share(np.zeros(10, dtype=np.int64), np.arange(10) % 2, 2, 2) == 0.0
    # (these bins' shares of the steps sum to 1 - 1e-16: a naive H(W) is 1e-16, not 0)
    bins = np.random.default_rng(2).integers(0, 12, 3500)
    assert share(np.ones(3500, dtype=np.int64), bins, 2, 12) == 0.0


def test_phase_bins_cover_the_circle_evenly(phase_script):
    phase = np.array([0.0, 0.49, 0.51, np.pi, 2 * np.pi - 1e-9]) * 1.0
    assert phase_script.phase_bin(phase, 4).tolist() == [0, 0, 0, 2, 3]


def synthetic_gait(steps: int = 4000, episodes: int = 2, seed: int = 0, period: float = PERIOD):
    """Observations of a noisy oscillation of PERIOD steps (three mixed features and one
    constant), its true phase and the episode of each step."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)
    true = np.mod(2 * np.pi * t / period + 0.3, 2 * np.pi)
    obs = np.stack(
        [np.cos(true), 2 * np.sin(true), np.cos(true) + 0.5 * np.sin(true), np.ones(steps)], -1
    )
    obs[:, :3] += 0.05 * rng.standard_normal((steps, 3))
    episode = np.repeat(np.arange(episodes), steps // episodes)
    return obs, true, episode


@pytest.mark.parametrize("period", [PERIOD, 4.3])  # (4.3: as fast as HalfCheetah-v5's stride)
def test_gait_phase_recovers_a_known_oscillation(phase_script, period):
    obs, true, episode = synthetic_gait(period=period)
    gait = phase_script.gait_phase(obs, episode, burn_in=50)
    # per episode the first 50 and the last EDGE steps are dropped
    assert len(gait.kept) == 2 * (2000 - 50 - phase_script.EDGE)
    assert gait.kept[0] == 50 and gait.kept[-1] == 4000 - phase_script.EDGE - 1
    # the phase is the true one up to a constant offset and the direction of PC1
    lag = np.angle(np.exp(1j * (gait.phase - true[gait.kept])))
    flipped = np.angle(np.exp(1j * (gait.phase + true[gait.kept])))
    coherence = max(abs(np.exp(1j * lag).mean()), abs(np.exp(1j * flipped).mean()))
    assert coherence > 0.98
    assert gait.steps_per_cycle == pytest.approx(period, rel=0.03)
    assert gait.band_power > 0.9
    # too short to have kept steps: a clear error
    with pytest.raises(ValueError, match="--steps"):
        phase_script.gait_phase(obs[:100], episode[:100], burn_in=50)


def test_strides_and_their_rotation(phase_script):
    obs, _, episode = synthetic_gait()
    gait = phase_script.gait_phase(obs, episode, burn_in=50)
    first, second = gait.stride[episode[gait.kept] == 0], gait.stride[episode[gait.kept] == 1]
    # numbered from 0, one number per turn of the phase, never shared between episodes
    assert first.min() == 0 and first.max() < second.min()
    assert first.max() + 1 == pytest.approx((2000 - 50 - phase_script.EDGE) / PERIOD, abs=1.5)
    assert np.all(np.diff(first) >= 0)
    # a rotation moves each stride's phases by one angle: within a stride the differences stay
    rotated = phase_script.rotated_phases(gait, np.random.default_rng(0))
    shift = np.mod(rotated - gait.phase, 2 * np.pi)
    for number in np.unique(gait.stride):
        moved = shift[gait.stride == number]
        assert np.allclose(np.exp(1j * moved), np.exp(1j * moved[0]))
    assert np.unique(np.round(shift, 6)).size > 0.9 * (gait.stride.max() + 1)


def test_white_noise_has_no_gait(phase_script):
    rng = np.random.default_rng(1)
    gait = phase_script.gait_phase(rng.standard_normal((4000, 3)), np.zeros(4000, int), 50)
    assert gait.band_power < phase_script.PERIODIC_BAND_POWER


def test_decision_on_options_that_follow_the_phase_and_on_options_that_do_not(phase_script):
    Rollout = phase_script.Rollout
    obs, true, episode = synthetic_gait()
    rng = np.random.default_rng(2)
    # option 1 in the first half of every cycle, 10% of the steps flipped: phase-locked
    locked = (np.sin(true) > 0).astype(np.int64)
    locked ^= (rng.random(len(locked)) < 0.1).astype(np.int64)
    result = phase_script.analyse(Rollout(obs, locked, episode), 2, args())
    assert result["judged"] and result["follows_phase"]
    assert result["p_value"] == pytest.approx(1 / 301)  # no rotation reaches it
    assert result["explained_share"] > 0.4
    assert result["steps_per_cycle"] == pytest.approx(PERIOD, rel=0.03)

    # a coin every step, whatever the phase: judged, does not follow it
    coin = rng.integers(0, 2, len(true))
    result = phase_script.analyse(Rollout(obs, coin, episode), 2, args())
    assert result["judged"] and not result["follows_phase"]
    assert result["explained_share"] < 0.01 and result["p_value"] > 0.01

    # one option on 97% of the steps: not judged (nothing to follow), reported all the same
    rare = (rng.random(len(true)) < 0.03).astype(np.int64)
    result = phase_script.analyse(Rollout(obs, rare, episode), 2, args())
    assert not result["judged"] and not result["follows_phase"]
    assert result["top_share"] > 0.95


def test_bad_runs_are_refused_before_any_rollout(phase_script, tmp_path, capsys):
    with pytest.raises(SystemExit):
        phase_script.main(["--runs", str(tmp_path), "--out", str(tmp_path / "out")])
    assert "no checkpoints/last.pt" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        phase_script.main(["--runs", str(tmp_path), "--labels", "a", "b"])
    assert "one per run" in capsys.readouterr().err
    # a flat run, and a file that is not a checkpoint, named before anything is rolled out
    flat, broken = tmp_path / "ppo", tmp_path / "broken"
    save_checkpoint(flat / "checkpoints" / "last.pt", {"config": {"algo": {"name": "ppo"}}})
    (broken / "checkpoints").mkdir(parents=True)
    (broken / "checkpoints" / "last.pt").write_bytes(b"not a checkpoint")
    for run_dir, message in (
        (flat, "algo=ppo, which has no options"),
        (broken, "not an optionrl checkpoint"),
    ):
        with pytest.raises(SystemExit):
            phase_script.main(["--runs", str(run_dir), "--out", str(tmp_path / "out")])
        assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_end_to_end_on_a_tiny_dac_run(phase_script, tmp_path):
    run_dir = tmp_path / "dac"
    smoke = [
        "experiment=mujoco_dac",
        "env.factory.env_name=HalfCheetah-v5",  # no early terminations: one 600-step episode
        "total_frames=128",
        "collector.frames_per_batch=64",
        "algo.minibatch_size=32",
        "algo.epochs=1",
        "eval.every=0",
        "checkpoint.every=1",
        "progress_bar=false",
    ]
    run(compose_config([*smoke, f"run_dir={run_dir}"]))
    out = tmp_path / "out"
    flags = ["--steps", "600", "--burn-in", "10", "--nulls", "50"]
    metrics = phase_script.main(
        ["--runs", str(run_dir), "--labels", "DAC", *flags, "--out", str(out)]
    )
    assert (out / "option_phase.png").stat().st_size > 10_000
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["runs"]["DAC"] == json.loads(json.dumps(metrics["runs"]["DAC"]))
    result = saved["runs"]["DAC"]
    assert result["steps"] >= 600 and result["frames"] == 128
    assert sum(result["usage"]) == pytest.approx(1.0)
    assert 1.0 <= result["run_length"] <= result["steps"]
    assert 0.0 <= result["explained_share"] <= 1.0 and 0 < result["p_value"] <= 1
    assert saved["protocol"]["alpha"] == phase_script.ALPHA
    # the rollout is seeded (env and policy samples): the same command gives the same numbers
    again = phase_script.main(["--runs", str(run_dir), *flags, "--out", str(tmp_path / "again")])
    assert again["runs"][str(run_dir)] == metrics["runs"]["DAC"]
