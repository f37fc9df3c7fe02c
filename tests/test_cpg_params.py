"""Validation of MatsuokaParams (oscillation conditions, paper eq. (oscilexist)) and the decoder."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.special import expit

from optionrl_envs.cpg import (
    TABLE_I,
    MatsuokaParams,
    decode_action,
    oscillation_slacks,
    oscillation_violation,
)


def test_table_i_defaults() -> None:
    p = TABLE_I
    assert (p.n_oscillators, p.amplitude, p.self_inhibition) == (4, 4.6062, 10.0355)
    assert (p.tau_r, p.tau_a, p.mutual_inhibition) == (0.2888, 0.6639, 2.0935)
    assert (p.w_tail_to_head, p.w_head_to_tail, p.coupling_signal) == (8.8669, 0.7844, "y")
    assert oscillation_violation(p) is None
    # 2.0935 - (1 + 0.2888/0.6639), 11.0355 - 2.0935, 4*0.2888*0.6639*10.0355 - 0.3751^2
    np.testing.assert_allclose(oscillation_slacks(p), (0.65849, 8.9420, 7.55590), rtol=0, atol=5e-5)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"tau_r": 0.0}, "tau_r must be > 0, got 0.0"),
        ({"tau_a": -1.0}, "tau_a must be > 0, got -1.0"),
        ({"self_inhibition": 0.0}, "self_inhibition must be > 0"),
        ({"amplitude": -2.0}, "amplitude must be > 0"),
        ({"tau_r": math.nan}, "tau_r must be a finite real number"),
        ({"w_head_to_tail": -0.1}, "w_head_to_tail must be >= 0"),
        ({"mutual_inhibition": -1.0}, "mutual_inhibition must be >= 0"),
        ({"coupling_signal": "x"}, "coupling_signal must be one of"),
        ({"n_oscillators": 0}, "n_oscillators must be >= 1, got 0"),
        ({"n_oscillators": 2.0}, "n_oscillators must be an int"),
        # 1 + tau_r/tau_a = 1.435 (Table I time constants): a = 1.2 is too weak to alternate.
        ({"mutual_inhibition": 1.2}, r"a=1.2 must exceed 1 \+ tau_r/tau_a = 1.43501"),
        # a >= 1 + b: one neuron wins forever.
        ({"mutual_inhibition": 12.0}, r"a=12.0 must be below 1 \+ self_inhibition = 11.0355"),
        # (10 - 0.01)^2 = 99.8 >= 4 * 0.01 * 10 * 1 = 0.4 while 1.001 < a = 1.5 < 2 holds.
        (
            {"tau_r": 0.01, "tau_a": 10.0, "self_inhibition": 1.0, "mutual_inhibition": 1.5},
            r"\(tau_a - tau_r\)\^2 = 99.8001 must be below 4 tau_r tau_a b = 0.4",
        ),
    ],
)
def test_invalid_parameters_raise_clear_errors(changes: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(TABLE_I, **changes)


def test_oscillation_errors_suggest_the_escape_hatch_which_works() -> None:
    with pytest.raises(ValueError, match="allow_non_oscillating=True"):
        MatsuokaParams(mutual_inhibition=1.2)
    p = MatsuokaParams(mutual_inhibition=1.2, allow_non_oscillating=True)
    assert "must exceed" in oscillation_violation(p)
    # Positivity is still enforced when non-oscillating settings are allowed.
    with pytest.raises(ValueError, match="tau_a must be > 0"):
        MatsuokaParams(tau_a=0.0, allow_non_oscillating=True)


def test_oscillation_condition_boundaries_are_strict() -> None:
    # a exactly on 1 + tau_r/tau_a with tau_r = tau_a / 2: a = 1.5 is rejected, 1.5001 accepted.
    base = {"tau_r": 0.5, "tau_a": 1.0, "self_inhibition": 2.0}
    with pytest.raises(ValueError, match="must exceed"):
        MatsuokaParams(mutual_inhibition=1.5, **base)
    MatsuokaParams(mutual_inhibition=1.5001, **base)


def test_decoder_values_and_interleaving() -> None:
    a = np.array([0.0, math.log(3.0), -math.log(3.0)])
    u = decode_action(a)
    np.testing.assert_allclose(u, [0.5, 0.5, 0.75, 0.25, 0.25, 0.75], rtol=0, atol=1e-15)


def test_decoder_batched_shape_extreme_values_and_complement() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(scale=5.0, size=(3, 2, 4))
    a[0, 0] = [1e3, -1e3, 40.0, -40.0]
    u = decode_action(a)
    assert u.shape == (3, 2, 8)
    assert np.all(np.isfinite(u)) and np.all((u >= 0.0) & (u <= 1.0))
    np.testing.assert_allclose(u[..., 0::2] + u[..., 1::2], 1.0, atol=1e-15)
    np.testing.assert_allclose(u[..., 0::2], expit(a), atol=1e-15)
    np.testing.assert_array_equal(u[0, 0, :4], [1.0, 0.0, 0.0, 1.0])


def test_decoder_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="scalar"):
        decode_action(np.float64(1.0))
    with pytest.raises(ValueError, match="finite"):
        decode_action(np.array([0.0, np.nan]))
