"""Domain randomisation (paper Table II): ranges, per-snake draws, the off switch, that a
randomised model equals a model built directly from a SnakeConfig with the drawn values, held
values and their read-back."""

import dataclasses

import mujoco
import numpy as np
import pytest

from optionrl_envs.snake import SnakeConfig, SnakeSim, build_model
from optionrl_envs.tasks.curriculum import Curriculum, CurriculumLevel
from optionrl_envs.tasks.domain_randomization import (
    PAPER_RANGES,
    DomainRandomizationConfig,
    DomainRandomizer,
)
from optionrl_envs.tasks.snake_goal import SnakeGoalTask

CONFIG = SnakeConfig()
CURRICULUM = Curriculum((CurriculumLevel(0.3, 0.5, 0.5, 0.8, 0.5),), window=4)
MODEL_FIELDS = (
    "geom_friction",
    "body_mass",
    "body_inertia",
    "dof_frictionloss",
    "body_subtreemass",
)


def _randomised_sim(batch: int, enabled: bool = True, seed: int = 0):
    sim = SnakeSim(CONFIG, batch_size=batch)
    dr = DomainRandomizationConfig(enabled=enabled)
    task = SnakeGoalTask(CURRICULUM, batch, CONFIG, domain_randomization=dr, seed=seed)
    task.reset(sim, np.arange(batch), None)
    return sim, task


def test_draws_lie_in_table_ii_and_differ_per_snake():
    sim, task = _randomised_sim(6)
    for name, (low, high) in PAPER_RANGES.items():
        values = task.dr_values[name]
        assert np.all((low <= values) & (values <= high)), name
        assert len(np.unique(values)) == 6, name
    floor = sim.models[0].geom("floor").id
    np.testing.assert_allclose(
        [m.geom_friction[floor, 0] for m in sim.models], task.dr_values["ground_friction"]
    )
    metrics = task.metrics()
    assert metrics["dr_head_mass"] == pytest.approx(task.dr_values["head_mass"].mean())


def test_new_draw_at_every_reset_of_that_snake_only():
    sim, task = _randomised_sim(2)
    before = {k: v.copy() for k, v in task.dr_values.items()}
    sim.reset([1])
    task.reset(sim, np.array([1]), None)
    assert task.dr_values["ground_friction"][0] == before["ground_friction"][0]
    assert task.dr_values["ground_friction"][1] != before["ground_friction"][1]


def test_off_switch_leaves_the_nominal_model():
    sim, task = _randomised_sim(2, enabled=False)
    nominal = build_model(CONFIG)
    for m in sim.models:
        for name in (*MODEL_FIELDS, "actuator_gainprm"):
            np.testing.assert_array_equal(getattr(m, name), getattr(nominal, name), err_msg=name)
        np.testing.assert_array_equal(m.opt.gravity, nominal.opt.gravity)
    assert "dr_head_mass" not in task.metrics()


def test_randomised_model_equals_model_built_from_drawn_config():
    sim, task = _randomised_sim(2, seed=3)
    for i, m in enumerate(sim.models):
        drawn = {k: float(task.dr_values[k][i]) for k in PAPER_RANGES if k != "gravity_angle"}
        reference = build_model(dataclasses.replace(CONFIG, **drawn))
        for name in MODEL_FIELDS:
            np.testing.assert_allclose(getattr(m, name), getattr(reference, name), err_msg=name)
        alpha = task.dr_values["gravity_angle"][i]
        g = m.opt.gravity
        assert np.linalg.norm(g) == pytest.approx(9.81)
        assert np.arccos(-g[2] / 9.81) == pytest.approx(abs(alpha), rel=1e-6)
        assert np.arctan2(g[1], g[0]) % (2 * np.pi) == pytest.approx(
            (task.dr_values["gravity_direction"][i] + (np.pi if alpha < 0 else 0)) % (2 * np.pi)
        )


def test_max_pressure_by_gain_bends_like_a_snake_with_that_pressure():
    """lambda_i through the actuator gain drives the same torques as SnakeConfig(max_pressure)."""
    lam = 11.0
    dr = DomainRandomizationConfig(ranges={"max_pressure": (lam, lam)})
    sim = SnakeSim(CONFIG, batch_size=1)
    randomizer = DomainRandomizer(CONFIG, dr, sim.models[0])
    values = randomizer.sample(np.random.default_rng(0))
    randomizer.apply(sim.models[0], sim.datas[0], values)
    reference = SnakeSim(dataclasses.replace(CONFIG, max_pressure=lam), batch_size=1)
    action = np.array([[1.0, -1.0, 0.5, 0.0]])
    for _ in range(4):
        sim.step(action, np.ones(1))
        reference.step(action, np.ones(1))
    np.testing.assert_allclose(sim.qpos, reference.qpos, atol=1e-9)
    assert np.abs(sim.qpos - SnakeSim(CONFIG).qpos).max() > 1e-3  # it did move


def test_apply_keeps_the_snake_state():
    sim = SnakeSim(CONFIG, batch_size=1)
    sim.step(np.ones((1, 4)), np.ones(1))
    qpos = sim.datas[0].qpos.copy()
    randomizer = DomainRandomizer(CONFIG, DomainRandomizationConfig(), sim.models[0])
    randomizer.apply(sim.models[0], sim.datas[0], randomizer.sample(np.random.default_rng(1)))
    np.testing.assert_array_equal(sim.datas[0].qpos, qpos)
    assert mujoco.mj_getTotalmass(sim.models[0]) != pytest.approx(CONFIG.total_mass)


def test_held_values_are_drawn_exactly_and_use_the_generator_like_a_draw():
    sim = SnakeSim(CONFIG, batch_size=1)
    randomizer = DomainRandomizer(CONFIG, DomainRandomizationConfig(), sim.models[0])
    table_ii = randomizer.config
    held, drawn = np.random.default_rng(5), np.random.default_rng(5)
    with randomizer.hold({"ground_friction": 0.05, "head_mass": 0.2}):
        assert randomizer.config.enabled
        values = randomizer.sample(held)
    randomizer.sample(drawn)  # Table II
    assert held.bit_generator.state == drawn.bit_generator.state  # goals stay the same
    assert randomizer.config is table_ii
    nominal = randomizer.nominal()
    expected = nominal | {"ground_friction": 0.05, "head_mass": 0.2}
    assert {k: v for k, v in values.items() if k != "gravity_direction"} == {
        k: v for k, v in expected.items() if k != "gravity_direction"
    }
    assert values["gravity_angle"] == 0.0
    with pytest.raises(ValueError, match="unknown physics parameters"), randomizer.hold({"mu": 1}):
        pass


def test_read_back_returns_what_apply_wrote():
    sim = SnakeSim(CONFIG, batch_size=1)
    randomizer = DomainRandomizer(CONFIG, DomainRandomizationConfig(), sim.models[0])
    assert randomizer.read_back(sim.models[0]) == pytest.approx(
        {name: getattr(CONFIG, name) for name in randomizer.read_back(sim.models[0])}
    )
    values = randomizer.sample(np.random.default_rng(2))
    randomizer.apply(sim.models[0], sim.datas[0], values)
    read = randomizer.read_back(sim.models[0])
    assert set(read) == {"ground_friction", "head_mass", "tail_mass", "module_mass", "max_pressure"}
    assert read == pytest.approx({name: values[name] for name in read}, rel=1e-12)


def test_bad_config_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown domain randomisation parameters"):
        DomainRandomizationConfig(ranges={"wheel_colour": (0, 1)})
    with pytest.raises(ValueError, match="low <= high"):
        DomainRandomizationConfig(ranges={"head_mass": (0.2, 0.1)})
    with pytest.raises(ValueError, match="unknown keys"):
        DomainRandomizationConfig.from_config({"enable": True})
    assert not DomainRandomizationConfig.from_config(None).enabled
