"""examples/tune_cpg.py: the paper's fitness, the penalty for non-oscillating candidates, CMA-ES
with an injected fitness, and the snake rollout measurements."""

import dataclasses
import itertools

import numpy as np
import pytest
from example_loader import load_example

from optionrl_envs.cpg import TABLE_I, MatsuokaParams


@pytest.fixture(scope="module")
def tune_cpg():
    return load_example("tune_cpg.py")


def test_fitness_formula_by_hand(tune_cpg) -> None:
    w = tune_cpg.FitnessWeights()
    f = tune_cpg.locomotion_fitness(
        np.array([0.1, -0.2]), np.array([0.05, -0.1]), np.array([0.5, -1.0]), w
    )
    # 40*0.1 - 100*0.05 + 50*0.5 = 24;  40*0.2 - 100*0.1 + 50*1 = 48
    np.testing.assert_allclose(f, [24.0, 48.0], rtol=0, atol=1e-12)


def test_search_vector_round_trip(tune_cpg) -> None:
    x = tune_cpg.vector_from_params(TABLE_I)
    np.testing.assert_allclose(x[0], np.log(0.2888))
    back = tune_cpg.params_from_vector(x)
    for name in tune_cpg.TUNED:
        assert getattr(back, name) == pytest.approx(getattr(TABLE_I, name), rel=1e-12)
    assert back.coupling_signal == TABLE_I.coupling_signal


def test_invalid_candidates_are_penalised_not_simulated(tune_cpg) -> None:
    calls = []

    def fitness(pop):
        calls.append(list(pop))
        return np.array([3.0] * len(pop))

    weak = MatsuokaParams(mutual_inhibition=1.3, allow_non_oscillating=True)  # a < 1.435
    weaker = MatsuokaParams(mutual_inhibition=1.0, allow_non_oscillating=True)
    c = tune_cpg.costs([TABLE_I, weak, weaker], fitness)
    assert calls == [[TABLE_I]]
    assert c[0] == -3.0
    assert tune_cpg.PENALTY < c[1] < c[2]
    np.testing.assert_allclose(c[1] - tune_cpg.PENALTY, 1.0 + 0.2888 / 0.6639 - 1.3)


def test_failed_rollouts_get_the_penalty(tune_cpg) -> None:
    c = tune_cpg.costs([TABLE_I, TABLE_I], lambda pop: np.array([np.nan, 2.0]))
    np.testing.assert_array_equal(c, [tune_cpg.PENALTY, -2.0])


def test_cma_es_improves_an_injected_fitness(tune_cpg) -> None:
    """Fitness peaked at Table I in log space; CMA-ES from the box centre must approach it."""
    target = tune_cpg.vector_from_params(TABLE_I)

    def fitness(pop):
        return np.array([-np.sum((tune_cpg.vector_from_params(p) - target) ** 2) for p in pop])

    centre = {name: float(np.sqrt(lo * hi)) for name, (lo, hi) in tune_cpg.BOUNDS.items()}
    start = dataclasses.replace(TABLE_I, **centre)
    result = tune_cpg.tune(fitness, start, generations=60, popsize=10, seed=3)
    assert result.best_fitness > -1e-2 > fitness([start])[0]
    assert result.best.allow_non_oscillating is False  # a validated, oscillating parameter set
    best_so_far = [h["best_so_far"] for h in result.history]
    assert all(b2 >= b1 for b1, b2 in itertools.pairwise(best_so_far))
    assert len(result.history) == 60


def test_tune_rejects_bad_settings(tune_cpg) -> None:
    with pytest.raises(ValueError, match="seed must be >= 1"):
        tune_cpg.tune(lambda pop: np.zeros(len(pop)), TABLE_I, 1, 4, seed=0)
    with pytest.raises(ValueError, match="popsize >= 2"):
        tune_cpg.tune(lambda pop: np.zeros(len(pop)), TABLE_I, 1, 1)


def test_snake_fitness_measures_the_head_at_t(tune_cpg) -> None:
    from optionrl_envs.snake import SnakeConfig, SnakeSim

    weights = tune_cpg.FitnessWeights(duration=0.5)
    fit = tune_cpg.SnakeFitness(weights=weights)
    v_d, theta_d, s_d = fit.measure(TABLE_I)
    # The same open-loop rollout written out directly against SnakeSim.
    sim = SnakeSim(SnakeConfig(), cpg_params=TABLE_I)
    x0 = sim.sensors()["head_position"][0, 0]
    for _ in range(10):  # 0.5 s of 50 ms control steps
        sim.step(np.zeros((1, 4)), np.ones(1))  # action 0 -> u^e = u^f = 0.5, not tonic 1
    sensors = sim.sensors()
    assert s_d != pytest.approx(sensors["head_position"][0, 0] - x0, abs=1e-9)
    sim.reset()
    for _ in range(10):
        sim.begin_step(None, np.ones(1), tonic=np.ones((1, 8)))
        sim.step_physics()
        sim.end_step()
    sensors = sim.sensors()
    assert v_d == pytest.approx(sensors["head_velocity"][0, 0], abs=1e-12)
    assert theta_d == pytest.approx(sensors["heading"][0, 0], abs=1e-12)
    assert s_d == pytest.approx(sensors["head_position"][0, 0] - x0, abs=1e-12)
    f = fit([TABLE_I])[0]
    assert f == pytest.approx(40 * abs(v_d) - 100 * abs(theta_d) + 50 * abs(s_d))
