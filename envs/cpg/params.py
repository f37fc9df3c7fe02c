"""Matsuoka CPG network parameters (paper Sec. III, eq. (1), Table I) and their validation."""

from __future__ import annotations

import math
from dataclasses import dataclass

COUPLING_SIGNALS = ("y", "z")


@dataclass(frozen=True)
class MatsuokaParams:
    """Parameters of a chain of ``n_oscillators`` Matsuoka oscillators (paper eq. (1)).

    Defaults are the paper's Table I. Oscillator 1 is the head. Each oscillator i inhibits its
    nearest neighbours through same-side neurons (e->e, f->f):
    ``w_tail_to_head`` is the weight of the inhibition from oscillator i+1 into oscillator i,
    ``w_head_to_tail`` the weight from oscillator i into i+1 (docs/design.md §4: 8.8669 tail-to-head
    makes the head lead). ``coupling_signal`` selects the coupled quantity: ``"y"`` is the
    self-inhibition state as printed in eq. (1), ``"z"`` the neuron output as in Matsuoka (1987).

    Validation (``__post_init__``): time constants, ``amplitude`` and ``self_inhibition`` must be
    positive, coupling weights non-negative (they are inhibitions), and unless
    ``allow_non_oscillating`` the oscillation conditions must hold:

    - ``1 + tau_r / tau_a < a < 1 + b`` (Matsuoka 2011), and
    - ``(tau_a - tau_r)^2 < 4 tau_r tau_a b`` (paper eq. (oscilexist)).
    """

    n_oscillators: int = 4
    amplitude: float = 4.6062
    self_inhibition: float = 10.0355
    tau_r: float = 0.2888
    tau_a: float = 0.6639
    mutual_inhibition: float = 2.0935
    w_tail_to_head: float = 8.8669
    w_head_to_tail: float = 0.7844
    coupling_signal: str = "y"
    allow_non_oscillating: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.n_oscillators, bool) or not isinstance(self.n_oscillators, int):
            raise ValueError(
                f"n_oscillators must be an int >= 1, got {self.n_oscillators!r}; "
                "pass the number of soft links, e.g. n_oscillators=4."
            )
        if self.n_oscillators < 1:
            raise ValueError(
                f"n_oscillators must be >= 1, got {self.n_oscillators}; "
                "pass the number of soft links, e.g. n_oscillators=4."
            )
        for name in ("amplitude", "self_inhibition", "tau_r", "tau_a"):
            _require_finite(name, getattr(self, name))
            if getattr(self, name) <= 0.0:
                raise ValueError(
                    f"{name} must be > 0, got {getattr(self, name)}; "
                    "use a positive value (see Table I for the paper's choice)."
                )
        for name in ("mutual_inhibition", "w_tail_to_head", "w_head_to_tail"):
            _require_finite(name, getattr(self, name))
            if getattr(self, name) < 0.0:
                raise ValueError(
                    f"{name} must be >= 0 (it is an inhibition weight), got {getattr(self, name)}; "
                    "use a non-negative value."
                )
        if self.coupling_signal not in COUPLING_SIGNALS:
            raise ValueError(
                f"coupling_signal must be one of {COUPLING_SIGNALS}, got {self.coupling_signal!r}; "
                "use 'y' (eq. (1) as printed) or 'z' (Matsuoka's original)."
            )
        if not self.allow_non_oscillating:
            violation = oscillation_violation(self)
            if violation is not None:
                raise ValueError(
                    violation + "; choose parameters that satisfy it, or pass "
                    "allow_non_oscillating=True to accept a network that may not oscillate."
                )


def _require_finite(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite real number, got {value!r}.")


def oscillation_slacks(p: MatsuokaParams) -> tuple[float, float, float]:
    """Slack of each oscillation condition; all three are > 0 exactly when the conditions hold.

    ``(a - (1 + tau_r/tau_a), (1 + b) - a, 4 tau_r tau_a b - (tau_a - tau_r)^2)``: Matsuoka
    (2011) lower and upper bounds on a, and paper eq. (oscilexist).
    """
    a, b = p.mutual_inhibition, p.self_inhibition
    return (
        a - (1.0 + p.tau_r / p.tau_a),
        (1.0 + b) - a,
        4.0 * p.tau_r * p.tau_a * b - (p.tau_a - p.tau_r) ** 2,
    )


def oscillation_violation(p: MatsuokaParams) -> str | None:
    """Describe the first violated oscillation condition (:func:`oscillation_slacks`), or None."""
    low, high, exist = oscillation_slacks(p)
    a, b = p.mutual_inhibition, p.self_inhibition
    if not low > 0.0:
        return (
            f"mutual_inhibition a={a} must exceed 1 + tau_r/tau_a = {a - low:.6g} "
            f"(tau_r={p.tau_r}, tau_a={p.tau_a}; Matsuoka 2011 oscillation condition)"
        )
    if not high > 0.0:
        return (
            f"mutual_inhibition a={a} must be below 1 + self_inhibition = {1.0 + b:.6g} "
            f"(b={b}; Matsuoka 2011 oscillation condition)"
        )
    if not exist > 0.0:
        rhs = 4.0 * p.tau_r * p.tau_a * b
        return (
            f"(tau_a - tau_r)^2 = {rhs - exist:.6g} must be below 4 tau_r tau_a b = {rhs:.6g} "
            f"(tau_r={p.tau_r}, tau_a={p.tau_a}, self_inhibition b={b}; paper eq. (oscilexist))"
        )
    return None


TABLE_I = MatsuokaParams()
"""The paper's Table I configuration (K_f = 1.0 is a run-time input, not a parameter)."""
