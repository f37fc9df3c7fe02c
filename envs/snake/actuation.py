"""CPG actuation: action + K_f -> CPG -> chamber pressure commands (paper Sec. III, eq. (decoder)).

Data flow of one control step (docs/design.md §3): u^e = sigmoid(a), u^f = 1 - u^e
(eq. (decoder)) -> the Matsuoka network integrates eq. (1) over the control interval -> psi in
[-1, 1] -> chamber pressure commands lambda * psi on one chamber per link (paper Sec. III).
The chamber pressure follows the command through MuJoCo actuator dynamics: a first-order lag
(default) or, with ``SnakeConfig.fill_rate``, a flow-limited fill / vent at constant rates
(:func:`flow_limited_inputs`).
"""

from __future__ import annotations

import numpy as np

from optionrl_envs.checks import check_number
from optionrl_envs.cpg import MatsuokaNetwork, MatsuokaParams, decode_action, min_stable_kf
from optionrl_envs.snake.config import SnakeConfig

#: Default bound of the CPG action a on every env face (TorchRL, dm_control, Gymnasium): each
#: declares a in ``[-bound, bound]`` and clips a into it. 3 gives tonic inputs u^e = sigmoid(a)
#: in [0.05, 0.95] (paper eq. (decoder)); beyond it the sigmoid saturates. The shared core
#: (:class:`CpgDrive`, ``SnakeSim``) takes any finite a.
ACTION_BOUND = 3.0


def check_action_bound(action_bound: float) -> float:
    """``action_bound`` as a float if it is finite and > 0; else ValueError."""
    return check_number(
        "action_bound",
        action_bound,
        "give the bound of the CPG action a, e.g. 3.0 (tonic inputs in [0.05, 0.95])",
        0.0,
        low_open=True,
    )


def chamber_commands(psi: np.ndarray, max_pressure: float | np.ndarray) -> np.ndarray:
    """Pressure commands (..., 2n) ordered [extensor1, flexor1, extensor2, ...] from psi (..., n).

    Paper Sec. III: psi_i > 0 inflates the extensor to lambda * psi_i with the flexor at 0, and
    psi_i < 0 inflates the flexor to lambda * |psi_i| with the extensor at 0, so at most one
    chamber per link is commanded at any time. ``max_pressure`` (lambda) is a scalar or (..., 1).
    """
    psi = np.asarray(psi, dtype=np.float64)
    out = np.empty((*psi.shape[:-1], 2 * psi.shape[-1]))
    np.maximum(psi, 0.0, out=out[..., 0::2])
    np.maximum(-psi, 0.0, out=out[..., 1::2])
    out *= max_pressure
    return out


def flow_limited_inputs(
    command: np.ndarray, pressure: np.ndarray, fill_rate: float, vent_rate: float
) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo inputs of flow-limited chambers for one control interval with held commands.

    The chamber law (``SnakeConfig.fill_rate``): dp/dt = +r_f while p < c, -r_v while p > c,
    and p stays at c once it gets there. For a command c held over the interval from the
    pressure p_0 this is p(t) = min(c, p_0 + r_f t) when filling and max(c, p_0 - r_v t) when
    venting. An ``integrator`` actuator with ctrl = dp/dt and activation clamped to
    actrange = [min(p_0, c), max(p_0, c)] integrates it exactly (a constant slope, then the
    clamp at c).

    Args:
        command: pressure commands c (..., 2n), psi.
        pressure: chamber pressures p_0 at the start of the interval (same shape), psi.
        fill_rate, vent_rate: r_f, r_v > 0, psi/s.

    Returns:
        (rate (..., 2n) to write to ctrl, actrange (..., 2n, 2)).
    """
    command = np.asarray(command, dtype=np.float64)
    pressure = np.asarray(pressure, dtype=np.float64)
    rate = np.where(command > pressure, fill_rate, np.where(command < pressure, -vent_rate, 0.0))
    actrange = np.stack([np.minimum(pressure, command), np.maximum(pressure, command)], axis=-1)
    return rate, actrange


def snake_cpg_params(config: SnakeConfig, params: MatsuokaParams | None = None) -> MatsuokaParams:
    """The CPG of a snake: ``params`` (default Table I with ``config.n_links`` oscillators),
    checked against the snake: one oscillator per link, and ``config.kf_min`` at least
    :func:`~optionrl_envs.cpg.network.min_stable_kf` (RK4 stability at ``config.cpg_dt``).

    Every K_f an action or an option can send is >= ``kf_min`` (:meth:`CpgDrive.advance`
    refuses smaller ones), so a valid ``kf_min`` keeps every step stable.
    """
    params = params or MatsuokaParams(n_oscillators=config.n_links)
    if params.n_oscillators != config.n_links:
        raise ValueError(
            f"CPG has {params.n_oscillators} oscillators but the snake has "
            f"{config.n_links} links; build MatsuokaParams(n_oscillators={config.n_links})."
        )
    limit = min_stable_kf(params, config.cpg_dt)
    if config.kf_min < limit:
        raise ValueError(
            f"kf_min must be >= {limit:.4g}, the smallest K_f whose RK4 step cpg_dt="
            f"{config.cpg_dt} s is stable for this CPG (min(tau_r, tau_a) = "
            f"{min(params.tau_r, params.tau_a)} s), got {config.kf_min}; raise kf_min or lower "
            "cpg_dt."
        )
    return params


class CpgDrive:
    """Batched CPG actuation for B snakes: (action (B, n), K_f (B,)) -> pressure commands (B, 2n).

    ``kf`` is checked against ``[config.kf_min, config.kf_max]``; the CPG
    (:func:`snake_cpg_params`) is integrated with ``config.cpg_dt`` steps over
    ``config.control_timestep`` and its final psi is held (zero-order hold) as the pressure
    command during the next control interval.
    """

    def __init__(self, config: SnakeConfig, batch_size: int, params: MatsuokaParams | None = None):
        self.config = config
        self.params = snake_cpg_params(config, params)
        self.network = MatsuokaNetwork(self.params, batch_size=batch_size, dt=config.cpg_dt)
        self.psi = np.zeros((batch_size, config.n_links))
        # tonic inputs (B, 2n) of the last control step; neutral u^e = u^f = 0.5 after a reset
        self.tonic = np.full((batch_size, 2 * config.n_links), 0.5)
        # K_f (B,) the last control step ran at (NaN before the first)
        self.kf = np.full(batch_size, np.nan)

    def reset(self, index: np.ndarray | None = None, rng: np.random.Generator | None = None):
        """Reset the CPG state of rows ``index`` (all if None); their psi becomes the new output."""
        self.network.reset(index=index, rng=rng)
        rows = slice(None) if index is None else index
        self.psi[rows] = self.network.output()[rows]
        self.tonic[rows] = 0.5

    def advance(self, action: np.ndarray, kf: np.ndarray) -> np.ndarray:
        """Decode ``action`` (eq. (decoder)), integrate eq. (1) for one control step; return psi."""
        action = np.asarray(action, dtype=np.float64)
        kf = np.asarray(kf, dtype=np.float64)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}.")
        tol = 1e-6  # float32 K_f values (e.g. float32(0.45) < 0.45) must pass
        if np.any(kf < self.config.kf_min - tol) or np.any(kf > self.config.kf_max + tol):
            raise ValueError(
                f"kf must lie in [{self.config.kf_min}, {self.config.kf_max}], got {kf}; "
                "clip K_f to the configured range."
            )
        return self.advance_tonic(decode_action(action), kf)

    def advance_tonic(self, tonic: np.ndarray, kf: np.ndarray) -> np.ndarray:
        """Integrate eq. (1) for one control step with raw tonic inputs (B, 2n); return psi."""
        self.psi = self.network.advance(tonic, kf, self.config.control_timestep)
        self.tonic[:] = tonic
        self.kf[:] = kf
        return self.psi
