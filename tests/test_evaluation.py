"""optionrl_envs.tasks.evaluation: task bookkeeping by hand, target paths, held level and
physics, and the three scenarios on a tiny trained checkpoint (paper Sec. VI)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from optionrl.apps.train import compose_config, run
from optionrl_envs.snake import SnakeConfig
from optionrl_envs.snake.torchrl_env import SnakeEnv
from optionrl_envs.tasks.evaluation import (
    FixedGoals,
    HeldoutPhysics,
    MovingTarget,
    Trace,
    goal_env,
    target_path,
    task_outcomes,
    tracking_metrics,
)
from optionrl_envs.tasks.goal_tracking import TASK_OUTCOMES
from optionrl_envs.tasks.snake_goal import load_curriculum, make_snake_goal_env

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "experiment=snake_quick",
    "env.num_envs=2",
    "env.factory.max_steps=64",
    "algo.hidden=[16,16]",
    "algo.epochs=1",
    "algo.minibatch_size=64",
    "collector.frames_per_batch=128",
    "total_frames=128",
    "checkpoint.every=1",
    "progress_bar=false",
]
NO_DR = {"factory": {"max_steps": 100_000, "domain_randomization": {"enabled": False}}}


def make_tiny_checkpoint(run_dir: Path) -> Path:
    """A snake_quick PPOC checkpoint after one 128-frame iteration (about 4 s)."""
    run(compose_config([*TINY, f"run_dir={run_dir}"]))
    return run_dir / "checkpoints" / "last.pt"


@pytest.fixture(scope="module")
def trained(tmp_path_factory, trajectory_script):
    """(env, policy) of the tiny checkpoint: 2 snakes, DR off, no time limit in the tests."""
    path = make_tiny_checkpoint(tmp_path_factory.mktemp("run"))
    env, policy, _ = trajectory_script.load_run(path, NO_DR, seed=0)
    yield env, policy
    env.close()


def _events(t, b, **where):
    events = {name: np.zeros((t, b), bool) for name in TASK_OUTCOMES}
    for name, cells in where.items():
        for k, i in cells:
            events[name][k, i] = True
    return events


# ------------------------------------------------------------------ bookkeeping by hand
def test_task_outcomes_and_metrics_by_hand():
    t, b, dt = 6, 2, 0.05
    # snake 0: reached at step 2 (steps 0-2: 3 steps), starved at step 4 (steps 3-4: 2 steps);
    # snake 1: episode ends at step 1 (task abandoned), reached at step 5 (steps 2-5: 4 steps).
    events = _events(t, b, reached=[(2, 0), (5, 1)], starved=[(4, 0)])
    done = np.zeros((t, b), bool)
    done[1, 1] = True
    assert sorted(task_outcomes(events, done)) == [("reached", 3), ("reached", 4), ("starved", 2)]
    speed = np.arange(t * b, dtype=float).reshape(t, b) / 100
    nan = np.full((t, b), np.nan)
    trace = Trace(
        dt=dt,
        head=np.zeros((t, b, 2)),
        goal=np.zeros((t, b, 2)),
        rho=nan,
        speed=speed,
        reward=nan,
        kf=nan,
        option=nan,
        kf_applied=nan,
        psi1=nan,
        events=events,
        done=done,
    )
    m = tracking_metrics(trace)
    assert m["tasks"] == 3 and m["reached"] == 2 and m["starved"] == 1 and m["missed"] == 0
    assert m["success_rate"] == pytest.approx(2 / 3)
    assert m["mean_time_to_goal_s"] == pytest.approx(dt * 3.5)
    assert m["speed_mps"] == pytest.approx(0.055)
    np.testing.assert_allclose(trace.time, dt * np.arange(1, 7))


def test_target_path_line_and_arc_by_hand():
    start = np.array([1.0, 2.0])
    np.testing.assert_allclose(
        target_path("line", start, math.pi / 2, 0.03, 10.0, 1.0), [1.0, 2.3], atol=1e-12
    )
    # quarter of a unit circle turning left from heading +x: (0, 0) -> (1, 1)
    np.testing.assert_allclose(
        target_path("arc", np.zeros(2), 0.0, 1.0, math.pi / 2, 1.0), [1.0, 1.0], atol=1e-12
    )
    p = [target_path("arc", start, 0.7, 0.04, s, 0.5) for s in (3.0, 3.001)]
    assert np.linalg.norm(p[1] - p[0]) / 0.001 == pytest.approx(0.04, rel=1e-6)
    centre = start + 0.5 * np.array([-math.sin(0.7), math.cos(0.7)])
    assert np.linalg.norm(p[0] - centre) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="'line' or 'arc'"):
        target_path("spiral", start, 0.0, 0.03, 1.0, 1.0)
    with pytest.raises(ValueError, match="radius"):
        MovingTarget(radius=0.0)


# ------------------------------------------------------------------ held level and physics
def test_hold_level_holds_the_level_and_restores_the_tracker():
    env = make_snake_goal_env(1, load_curriculum("quick"), seed=0)
    task = goal_env(env).task
    learner = task.tracking.tracker
    with task.tracking.hold_level(3):
        assert task.tracking.level == 3
        assert not task.tracking.tracker.record([True] * 500)  # window never fills
        assert task.tracking.level == 3
    assert task.tracking.tracker is learner and task.tracking.level == 0
    with pytest.raises(ValueError, match="level must be in"), task.tracking.hold_level(6):
        pass
    env.close()


def test_held_physics_writes_the_models_and_restores_dr():
    env = make_snake_goal_env(2, load_curriculum("quick"), seed=0)
    base = goal_env(env)
    randomizer = base.task.randomizer
    nominal = SnakeConfig()
    values = {"ground_friction": 0.1, "max_pressure": 5.0, "head_mass": 0.15}
    with randomizer.hold(values):
        env.reset()
        for model in base.sim.models:
            read = randomizer.read_back(model)
            assert read["ground_friction"] == model.geom_friction[model.geom("floor").id, 0]
            assert read == pytest.approx(
                values | {"tail_mass": nominal.tail_mass, "module_mass": nominal.module_mass}
            )
            assert model.opt.gravity == pytest.approx([0.0, 0.0, -9.81], abs=1e-9)
    env.reset()
    assert not base.task.dr_config.enabled
    assert randomizer.read_back(base.sim.models[1])["ground_friction"] == pytest.approx(
        nominal.ground_friction
    )
    with pytest.raises(ValueError, match="unknown physics"), randomizer.hold({"mu": 1}):
        pass
    env.close()


def test_metric_computation_does_not_import_matplotlib():
    """Only the evaluators' last step (evaluation_plots) draws; the metrics need no matplotlib."""
    code = (
        "import sys; import optionrl_envs.tasks.evaluation; "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_goal_env_rejects_a_snake_env_without_goal_task():
    env = SnakeEnv(batch_size=1)
    with pytest.raises(ValueError, match="SnakeGoalEnv"):
        goal_env(env)
    env.close()


# ------------------------------------------------------------------ scenarios on a checkpoint
def test_fixed_goals_is_plausible_and_reproducible(trained, tmp_path):
    env, policy = trained
    evaluator = FixedGoals(steps=40, levels=[0, 2], seed=3)
    metrics = evaluator(env, policy, tmp_path)
    for level in (0, 2):
        m = {k.split("/")[1]: v for k, v in metrics.items() if k.startswith(f"level{level}/")}
        assert m["tasks"] == sum(m[name] for name in TASK_OUTCOMES)
        assert 0 <= m["speed_mps"] < 0.5
        assert math.isnan(m["success_rate"]) or 0 <= m["success_rate"] <= 1
    assert json.loads((tmp_path / "metrics.json").read_text())["all/speed_mps"] == pytest.approx(
        metrics["all/speed_mps"]
    )
    again = evaluator.evaluate(env, policy)
    assert json.dumps(again) == json.dumps(metrics)  # same seed, deterministic policy


def test_moving_target_error_is_the_head_target_distance(trained, tmp_path):
    env, policy = trained
    scenario = MovingTarget(path="line", speed=0.04, start_distance=0.3, steps=30, level=1)
    trace, metrics = scenario.evaluate(env, policy)
    dt = trace.dt
    step = np.linalg.norm(np.diff(trace.goal, axis=0), axis=-1)
    np.testing.assert_allclose(step, 0.04 * dt, rtol=1e-9)  # the goal moved, never resampled
    error = np.linalg.norm(trace.head - trace.goal, axis=-1)
    np.testing.assert_allclose(trace.rho, error, atol=1e-5)  # the task tracked the written goal
    assert metrics["mean_error_m"] == pytest.approx(error.mean())
    assert metrics["final_error_m"] == pytest.approx(error[-1].mean())
    assert metrics["initial_error_m"] == pytest.approx(0.3 + 0.04 * dt, abs=0.02)
    # both snakes start alike and their first observation already holds the path's goal p(0),
    # so they move alike (the reset's random goal would make their first actions differ)
    np.testing.assert_allclose(trace.head[:10, 0], trace.head[:10, 1], atol=1e-6)
    written = scenario(env, policy, tmp_path)
    assert (tmp_path / "moving_target.png").stat().st_size > 0
    assert json.loads((tmp_path / "metrics.json").read_text()) == pytest.approx(written)


def test_heldout_physics_from_the_scenario_config(trained, tmp_path):
    env, policy = trained
    cfg = OmegaConf.load(REPO / "conf" / "scenario" / "heldout_physics.yaml")
    assert set(cfg.evaluator.variants) >= {
        "nominal",
        "ground_friction_0.1",
        "ground_friction_1.5",
        "max_pressure_5psi",
        "light",
        "heavy",
    }
    cfg.evaluator.variants = {
        "slippery": {"ground_friction": 0.1},
        "weak_heavy": {"max_pressure": 5.0, "module_mass": 0.075},
    }
    evaluator = instantiate(cfg.evaluator, steps=20, levels=[0])
    assert isinstance(evaluator, HeldoutPhysics)
    metrics = evaluator(env, policy, tmp_path)
    assert metrics["slippery/model/ground_friction"] == pytest.approx(0.1)
    assert metrics["weak_heavy/model/max_pressure"] == pytest.approx(5.0)
    assert metrics["weak_heavy/model/module_mass"] == pytest.approx(0.075)
    assert metrics["weak_heavy/model/ground_friction"] == pytest.approx(
        SnakeConfig().ground_friction
    )
    assert all(0 <= metrics[f"{v}/all/speed_mps"] < 0.5 for v in ("slippery", "weak_heavy"))
    assert (tmp_path / "heldout_physics.png").stat().st_size > 0
    assert not goal_env(env).task.dr_config.enabled  # restored


@pytest.mark.parametrize("name", ["fixed_goals", "moving_target", "heldout_physics"])
def test_scenario_configs_build_their_evaluators(name):
    cfg = OmegaConf.load(REPO / "conf" / "scenario" / f"{name}.yaml")
    evaluator = instantiate(cfg.evaluator)
    assert callable(evaluator)
    assert cfg.env_overrides.factory.domain_randomization.enabled is False
    assert "num_envs" not in cfg.env_overrides.factory  # env.num_envs alone sets the batch
