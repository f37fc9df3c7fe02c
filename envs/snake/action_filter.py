"""Rhythm restriction of the snake's CPG action a: the tonic action may only change slowly, so the
body's oscillation is the CPG's own at the option's K_f and not a rhythm the policy imposes
through the decoder u^e = sigmoid(a), u^f = 1 - u^e (paper eq. (decoder); envs/snake/README.md,
"Where the speed comes from").

A filter maps the learner's action a_k (clipped to the env's bound, per env and dimension) to the
action y_k the env receives at control step k (``dt`` = the control step):

- :class:`TonicHold`: ``y_k = a_{k_j}`` for ``k_j <= k < k_{j+1}``: the action is latched at
  ``k_0`` = the first step of an episode and then every ``n_j`` steps, ``k_{j+1} = k_j + n_j``,
  with ``n_j = max(1, floor(h K_f(k_j) P_1 / dt + 1/2))``: ``h`` (``hold_fraction``) of the
  CPG period ``K_f P_1`` at the K_f of the latching step (:func:`cpg_period`: eq. (1) rescales
  time by K_f, so the period at K_f is K_f times the period P_1 at K_f = 1).
- :class:`TonicLowPass`: first-order low-pass ``tau dy/dt = a - y`` with cut-off ``f_c``,
  ``tau = 1 / (2 pi f_c)``, discretised exactly for an input held over each step:
  ``y_k = y_{k-1} + alpha (a_k - y_{k-1})``, ``alpha = 1 - exp(-dt / tau)``, ``y_{-1} = 0``
  (a = 0: the neutral tonic input 0.5 the CPG starts from). A unit step from rest gives
  ``y_k = 1 - exp(-(k + 1) dt / tau)``, the continuous response sampled at the end of step k.

Both are TorchRL transforms on the ``"action"`` entry that act in the inverse (env-bound) pass:
the env receives y_k, while the collector keeps the learner's a_k (its log-probability stays
valid; the filter is part of the environment's dynamics), and K_f passes unchanged. They belong
to the env (``make_snake_goal_env(tonic_filter=...)``, conf key ``env.factory.tonic_filter``), so
PPOC and flat PPO see the same filter. The observation ``prev_action`` reports the filtered
tonic input the CPG received.

State: per env, reset for the rows of every (partial) reset. Like the snake's physical and CPG
state it lives within one physical episode and is not part of the checkpointed task state (no
``task_state`` hook): a resumed collector restarts its envs from a reset (docs/training.md,
"Checkpoints and resume"), which is exactly a fresh filter, so resume stays exact.

Recommended (measured on docs/checkpoints/snake_ppoc_lagged.pt, envs/snake/README.md):
``{mode: lowpass, cutoff_hz: 0.1}``. Under a hold the policy turns the latch steps into its own
square wave at 1 / (2 n dt), so the body wave follows the hold, not the CPG.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform
from torchrl.envs.transforms.utils import _get_reset

from optionrl_envs.checks import check_number
from optionrl_envs.cpg import MatsuokaParams
from optionrl_envs.cpg.analysis import oscillation_period, simulate

#: The ``mode`` values of a ``tonic_filter`` config (None = no filter).
FILTER_MODES = ("hold", "lowpass")


@lru_cache(maxsize=16)
def cpg_period(params: MatsuokaParams, dt: float, duration: float = 20.0) -> float:
    """Period P_1 (s) of the CPG at K_f = 1 with the neutral tonic inputs u^e = u^f = 0.5:
    the mean period of psi_1 (:func:`~optionrl_envs.cpg.analysis.oscillation_period`) over the
    second half of a ``duration``-second run of eq. (1) integrated with RK4 steps ``dt``. The
    period at K_f is ``K_f P_1`` (eq. (1) rescales time by K_f); it does not depend on the tonic
    amplitude (eq. (1) is homogeneous in it). Table I at dt = 5 ms: 1.0228 s (0.978 Hz)."""
    tonic = np.full((1, 2 * params.n_oscillators), 0.5)
    t, psi = simulate(params, tonic, 1.0, duration, dt=dt)
    late = t >= 0.5 * duration
    period = oscillation_period(t[late], psi[late, 0, 0])
    if not math.isfinite(period):
        raise ValueError(f"the CPG does not oscillate with params {params}; no period to hold.")
    return period


class TonicFilter(Transform):
    """Base of the rhythm filters: clips a to ``[-action_bound, action_bound]``, filters it per
    env with :meth:`_filter` and writes y to ``action_key`` of the env-bound tensordict; resets
    the filter state of the rows an env reset resets.

    Args:
        control_dt: the env's control step dt (s).
        action_bound: the env's action bound (a is clipped before filtering, as the env would).
        action_key: the filtered entry.
    """

    def __init__(self, control_dt: float, action_bound: float, action_key: str = "action") -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.control_dt = check_number(
            "control_dt", control_dt, "give the env's control step in s", 0.0, low_open=True
        )
        self.action_bound = check_number(
            "action_bound", action_bound, "give the env's action bound", 0.0, low_open=True
        )
        self.action_key = action_key
        self._state: dict[str, torch.Tensor] | None = None

    def _fresh_state(self, action: torch.Tensor) -> dict[str, torch.Tensor]:
        """The state of an env at the start of an episode, batched like ``action`` (B, n)."""
        raise NotImplementedError

    def _filter(self, action: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        """y_k from the clipped float64 a_k (B, n), updating the state."""
        raise NotImplementedError

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key, None)
        if action is None:  # nothing to filter (e.g. a reset's input)
            return tensordict
        a = action.detach().to(torch.float64).clamp(-self.action_bound, self.action_bound)
        state = self._state
        if state is None or next(iter(state.values())).shape[0] != a.shape[0]:
            self._state = self._fresh_state(a)
        tensordict.set(self.action_key, self._filter(a, tensordict).to(action.dtype))
        return tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        if self._state is not None:
            reset_key = self.parent.reset_keys[0] if self.parent is not None else "_reset"
            rows = _get_reset(reset_key, tensordict).reshape(-1).cpu()
            rows = rows.expand(next(iter(self._state.values())).shape[0])
            for name, fresh in self._fresh_state(self._state["y"]).items():
                self._state[name][rows] = fresh[rows]
        return tensordict_reset


class TonicHold(TonicFilter):
    """Zero-order hold of a over ``hold_fraction`` of the CPG period at the current K_f:
    ``y_k = a_{k_j}`` for ``k_j <= k < k_j + n_j``, ``n_j = max(1, floor(h K_f P_1 / dt + 1/2))``
    with K_f read from ``kf_key`` at the latching step k_j (module docstring). State per env: the
    held action and the steps left until the next latch (0 after a reset: the first action of an
    episode is latched).

    Args:
        hold_fraction: h > 0, the hold as a fraction of the CPG period.
        period_kf1: P_1 (s), the CPG period at K_f = 1 (:func:`cpg_period`).
        control_dt, action_bound, action_key: see :class:`TonicFilter`.
        kf_key: the K_f entry of the env-bound tensordict (the ``kf`` action, or the constant of
            ``ConstantAction`` with ``fixed_kf``).
    """

    def __init__(
        self,
        hold_fraction: float,
        period_kf1: float,
        control_dt: float,
        action_bound: float,
        action_key: str = "action",
        kf_key: str = "kf",
    ) -> None:
        super().__init__(control_dt, action_bound, action_key)
        fix = "give the hold as a fraction of the CPG period, e.g. 0.5"
        self.hold_fraction = check_number("hold_fraction", hold_fraction, fix, 0.0, low_open=True)
        fix = "give the CPG period at K_f = 1 in s (cpg_period)"
        self.period_kf1 = check_number("period_kf1", period_kf1, fix, 0.0, low_open=True)
        self.kf_key = kf_key

    def hold_steps(self, kf: torch.Tensor) -> torch.Tensor:
        """``n = max(1, floor(h K_f P_1 / dt + 1/2))`` control steps, per entry of ``kf``."""
        steps = self.hold_fraction * kf.to(torch.float64) * self.period_kf1 / self.control_dt
        return torch.floor(steps + 0.5).clamp_min(1).to(torch.int64)

    def _fresh_state(self, action: torch.Tensor) -> dict[str, torch.Tensor]:
        b = action.shape[0]
        return {"y": torch.zeros_like(action), "left": torch.zeros(b, dtype=torch.int64)}

    def _filter(self, action: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        kf = tensordict.get(self.kf_key, None)
        if kf is None:
            raise ValueError(
                f"TonicHold needs K_f in {self.kf_key!r} to size the hold (h K_f P_1); place it "
                "before ConstantAction in the transforms, or write K_f to the action"
            )
        y, left = self._state["y"], self._state["left"]
        latch = left <= 0
        y[latch] = action[latch]
        left[latch] = self.hold_steps(kf.detach().cpu().reshape(-1).expand(latch.shape))[latch]
        left -= 1
        return y.clone()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(hold_fraction={self.hold_fraction}, P_1={self.period_kf1})"


class TonicLowPass(TonicFilter):
    """First-order low-pass of a with cut-off ``cutoff_hz``:
    ``y_k = y_{k-1} + alpha (a_k - y_{k-1})``, ``alpha = 1 - exp(-2 pi f_c dt)``, ``y_{-1} = 0``
    (module docstring). State per env: y (0 after a reset).

    Args:
        cutoff_hz: f_c > 0 (Hz); the gain at frequency f is ``1 / sqrt(1 + (f / f_c)^2)`` for
            f well below the control rate.
        control_dt, action_bound, action_key: see :class:`TonicFilter`.
    """

    def __init__(
        self, cutoff_hz: float, control_dt: float, action_bound: float, action_key: str = "action"
    ) -> None:
        super().__init__(control_dt, action_bound, action_key)
        fix = "give the low-pass cut-off in Hz, e.g. 0.25"
        self.cutoff_hz = check_number("cutoff_hz", cutoff_hz, fix, 0.0, low_open=True)
        self.alpha = -math.expm1(-2.0 * math.pi * self.cutoff_hz * self.control_dt)

    def _fresh_state(self, action: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"y": torch.zeros_like(action)}

    def _filter(self, action: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        y = self._state["y"]
        y += self.alpha * (action - y)
        return y.clone()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(cutoff_hz={self.cutoff_hz}, alpha={self.alpha:.6g})"


def tonic_filter_from_config(
    config: Mapping[str, Any] | None,
    control_dt: float,
    action_bound: float,
    cpg_params: MatsuokaParams,
    cpg_dt: float,
) -> TonicFilter | None:
    """The filter of a ``tonic_filter`` config: None (off), ``{mode: hold, hold_fraction: h}``
    or ``{mode: lowpass, cutoff_hz: f_c}``; the hold's P_1 is :func:`cpg_period` of
    ``cpg_params`` at ``cpg_dt``. Unknown modes or keys are errors."""
    if config is None:
        return None
    config = dict(config)
    mode = config.pop("mode", None)
    keys = {"hold": {"hold_fraction"}, "lowpass": {"cutoff_hz"}}
    if mode not in keys:
        raise ValueError(
            f"tonic_filter.mode must be one of {list(FILTER_MODES)}, got {mode!r}; e.g. "
            "{mode: hold, hold_fraction: 0.5} or {mode: lowpass, cutoff_hz: 0.25}, or null for "
            "no filter"
        )
    if set(config) != keys[mode]:
        raise ValueError(
            f"tonic_filter with mode {mode} takes exactly the keys {sorted(keys[mode])}, got "
            f"{sorted(config)}"
        )
    if mode == "hold":
        period = cpg_period(cpg_params, cpg_dt)
        return TonicHold(config["hold_fraction"], period, control_dt, action_bound)
    return TonicLowPass(config["cutoff_hz"], control_dt, action_bound)
