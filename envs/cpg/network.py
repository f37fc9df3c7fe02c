"""Batched Matsuoka CPG network: paper eq. (1) integrated with fixed-step RK4 in numpy float64."""

from __future__ import annotations

import math

import numpy as np

from optionrl_envs.cpg.params import MatsuokaParams

# Small asymmetric default initial activation of the extensors; breaks the e/f symmetry so that
# the network leaves the (unstable) symmetric equilibrium and oscillates.
_DEFAULT_X_EXTENSOR = 0.1

#: RK4's stability limit on the negative real axis: ``|R(-r)| <= 1`` for ``0 <= r <= 2.785``.
RK4_REAL_LIMIT = 2.785
#: Safety factor of :func:`min_stable_kf` on that limit.
STABILITY_MARGIN = 2.0
#: ``|state|`` beyond which a CPG state has blown up (:meth:`MatsuokaNetwork.diverged`).
RUNAWAY_STATE = 1e6


def whole_steps(duration: float, step: float) -> int:
    """``duration / step`` as a positive int; ValueError if it is not a whole number."""
    steps = round(duration / step) if math.isfinite(duration) else -1
    if steps < 1 or abs(steps * step - duration) > 1e-9 * max(1.0, abs(duration)):
        raise ValueError(
            f"duration must be a positive integer multiple of dt={step}, got {duration}; "
            "choose a control interval that is a whole number of CPG steps."
        )
    return steps


def min_stable_kf(params: MatsuokaParams, dt: float) -> float:
    """Smallest K_f for which RK4 steps of ``dt`` integrate eq. (1) stably:
    ``STABILITY_MARGIN * dt / (RK4_REAL_LIMIT * min(tau_r, tau_a))``.

    Derivation. K_f multiplies both time constants of eq. (1), so the fastest linear decay of the
    network is ``dx/dt = -x / (K_f tau_min)``, ``tau_min = min(tau_r, tau_a)`` (e.g. the x rows
    while no neuron fires). One classical RK4 step of ``dt`` multiplies such an x by
    ``R(-r) = 1 - r + r^2/2 - r^3/6 + r^4/24`` with ``r = dt / (K_f tau_min)``, and
    ``|R(-r)| <= 1`` exactly for ``r <= 2.785`` (:data:`RK4_REAL_LIMIT`): stability needs
    ``K_f >= dt / (2.785 tau_min)``. Firing neurons couple x and y through the inhibition
    weights, which moves eigenvalues off the real axis and beyond ``1 / tau_min``; the factor
    :data:`STABILITY_MARGIN` = 2 covers that. Measured: Table I blows up at ``r ~ 2.1``; of 400
    random parameter sets from the CMA-ES box of ``examples/tune_cpg.py``, some blew up at 1.5
    times the unmargined limit, none at 1.75 or 2. Table I at dt = 5 ms needs K_f >= 0.0124
    (the snake's ``kf_min`` is 0.45). This bounds stability, not accuracy.
    """
    return STABILITY_MARGIN * dt / (RK4_REAL_LIMIT * min(params.tau_r, params.tau_a))


def chain_coupling_matrix(params: MatsuokaParams) -> np.ndarray:
    """Nearest-neighbour inhibition weights ``W[i, j]`` = weight of the inhibition from j into i.

    ``W[i, i+1] = w_tail_to_head`` (tail-side neighbour into head-side one) and
    ``W[i+1, i] = w_head_to_tail``; all other entries are zero. In eq. (1) this is ``w_ji``.
    """
    n = params.n_oscillators
    w = np.zeros((n, n))
    idx = np.arange(n - 1)
    w[idx, idx + 1] = params.w_tail_to_head
    w[idx + 1, idx] = params.w_head_to_tail
    return w


def eq1_matrix(params: MatsuokaParams) -> np.ndarray:
    """Eq. (1) at K_f = 1 as one linear map: ``ds/dt = M @ [s; z; u]``, M of shape (4n, 8n).

    Column vectors: ``s = [x^e; x^f; y^e; y^f]`` (4n), ``z = [z^e; z^f] = max(0, [x^e; x^f])``
    (2n), ``u = [u^e; u^f]`` (2n). Dividing by K_f gives eq. (1) for any frequency ratio.
    """
    n = params.n_oscillators
    tr, ta = params.tau_r, params.tau_a
    a, b = params.mutual_inhibition, params.self_inhibition
    w = chain_coupling_matrix(params)
    eye = np.eye(n)
    m = np.zeros((4 * n, 8 * n))
    xe, xf, ye, yf, ze, zf, ue, uf = (slice(k * n, (k + 1) * n) for k in range(8))
    for x_q, y_q, z_q, z_other, u_q in ((xe, ye, ze, zf, ue), (xf, yf, zf, ze, uf)):
        coupled = y_q if params.coupling_signal == "y" else z_q
        m[x_q, x_q] = -eye / tr
        m[x_q, y_q] = -b * eye / tr
        m[x_q, z_other] = -a * eye / tr
        m[x_q, coupled] -= w / tr
        m[x_q, u_q] = eye / tr
        m[y_q, y_q] = -eye / ta
        m[y_q, z_q] = eye / ta
    return m


class MatsuokaNetwork:
    """Batch of B independent Matsuoka CPG networks (paper eq. (1)), numpy float64, RK4.

    For each batch row and oscillator i, with q in {e, f} and q' the opposite neuron:

        K_f tau_r dx_i^q/dt = -x_i^q - a z_i^q' - b y_i^q - sum_j w_ji c_j^q + u_i^q
        K_f tau_a dy_i^q/dt = z_i^q - y_i^q,         z = max(0, x),
        psi_i = A (z_i^e - z_i^f), clipped to [-1, 1]  (docs/design.md §4),

    where ``c = y`` (eq. (1) as printed) or ``c = z`` (``params.coupling_signal``) and ``w_ji`` is a
    nearest-neighbour chain (:func:`chain_coupling_matrix`). K_f multiplies both time constants,
    so it rescales time exactly: the period is proportional to K_f (not to sqrt(K_f) as paper
    eq. (kf_property) states).

    ``state`` has shape (B, 4, n) with rows x^e, x^f, y^e, y^f. Tonic inputs are (B, 2n) ordered
    as paper eq. (bvec): ``[u_1^e, u_1^f, u_2^e, u_2^f, ...]``; K_f is (B,) or a scalar, at least
    ``min_stable_kf`` (:func:`min_stable_kf` of ``params`` and ``dt``).
    """

    def __init__(self, params: MatsuokaParams, batch_size: int, dt: float = 0.005) -> None:
        if not isinstance(params, MatsuokaParams):
            raise ValueError(f"params must be a MatsuokaParams, got {type(params).__name__}.")
        if isinstance(batch_size, bool) or not isinstance(batch_size, int | np.integer):
            raise ValueError(f"batch_size must be an int >= 1, got {batch_size!r}.")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}.")
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}.")
        self.params = params
        self.batch_size = int(batch_size)
        self.dt = float(dt)
        self.n = params.n_oscillators
        self.min_stable_kf = min_stable_kf(params, self.dt)
        self._m = eq1_matrix(params)
        self._scaled: tuple[float, np.ndarray, np.ndarray] | None = None
        self.state = np.zeros((self.batch_size, 4, self.n))
        self.reset()

    def reset(
        self,
        index: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        noise_scale: float = 0.05,
    ) -> None:
        """Reset rows ``index`` (all rows if None) to the default initial state.

        Default: ``x^e = 0.1``, ``x^f = y^e = y^f = 0`` for every oscillator (deterministic,
        asymmetric between extensor and flexor so that oscillation starts). With ``rng``, Gaussian
        noise of standard deviation ``noise_scale`` is added to every state entry of the reset rows.
        ``index`` may be integer row indices or a boolean mask of length B.
        """
        rows = self._rows(index)
        fresh = np.zeros((self.batch_size, 4, self.n))[rows]
        fresh[:, 0, :] = _DEFAULT_X_EXTENSOR
        if rng is not None:
            fresh = fresh + noise_scale * rng.standard_normal(fresh.shape)
        self.state[rows] = fresh

    def _rows(self, index: np.ndarray | None) -> np.ndarray | slice:
        if index is None:
            return slice(None)
        idx = np.asarray(index)
        if idx.size == 0:
            return np.zeros(0, dtype=int)
        if idx.dtype == bool:
            if idx.shape != (self.batch_size,):
                raise ValueError(
                    f"boolean reset mask must have shape ({self.batch_size},), got {idx.shape}."
                )
            return idx
        if not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"reset index must be integer rows or a boolean mask, got {idx.dtype}")
        if idx.min() < -self.batch_size or idx.max() >= self.batch_size:
            raise ValueError(
                f"reset index {idx.tolist()} out of range for batch_size {self.batch_size}."
            )
        return idx

    def derivative(self, state: np.ndarray, tonic: np.ndarray, kf: np.ndarray) -> np.ndarray:
        """Right-hand side of eq. (1): d state/dt, shape (B, 4, n). Pure (does not touch ``state``).

        ``state`` is (B, 4, n), ``tonic`` (B, 2n) in eq. (bvec) order, ``kf`` (B,) or scalar.
        """
        state = np.asarray(state, dtype=np.float64)
        if state.ndim != 3 or state.shape[1:] != (4, self.n):
            raise ValueError(f"state must have shape (B, 4, {self.n}), got {state.shape}.")
        batch = state.shape[0]
        buf = self._augmented(state, self._check_tonic(tonic, batch))
        ds = (self._m @ buf) / self._check_kf(kf, batch)
        return ds.T.reshape(batch, 4, self.n)

    def _augmented(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Column buffer ``[s; z; u]`` of shape (8n, B) with ``z = max(0, x)`` filled in."""
        n = self.n
        buf = np.empty((8 * n, state.shape[0]))
        buf[: 4 * n] = state.reshape(state.shape[0], 4 * n).T
        np.maximum(buf[: 2 * n], 0.0, out=buf[4 * n : 6 * n])
        buf[6 * n :] = u.T
        return buf

    def _step_matrices(self, kf: float) -> tuple[np.ndarray, np.ndarray]:
        """``(h/2) M`` and ``h M`` for ``h = dt / kf``, cached for the last K_f value."""
        if self._scaled is None or self._scaled[0] != kf:
            h = self.dt / kf
            self._scaled = (kf, 0.5 * h * self._m, h * self._m)
        return self._scaled[1], self._scaled[2]

    def advance(self, tonic: np.ndarray, kf: np.ndarray | float, duration: float) -> np.ndarray:
        """Integrate eq. (1) for ``duration`` seconds (an integer number of ``dt`` RK4 steps).

        Tonic inputs and K_f are held constant over the interval. Returns psi, shape (B, n).
        Classical RK4 with step ``h = dt / K_f`` in eq. (1)'s K_f = 1 time, written with
        ``g_1 = (h/2) f(s)``, ``g_2 = (h/2) f(s + g_1)``, ``g_3 = h f(s + g_2)``,
        ``g_4 = (h/2) f(s + g_3)``: ``s <- s + (g_1 + 2 g_2 + g_3 + g_4) / 3``.
        """
        n_steps = self.steps_for(duration)
        kf_rows = self._check_stable(self._check_kf(kf, self.batch_size))
        n = self.n
        buf = self._augmented(self.state, self._check_tonic(tonic, self.batch_size))
        kf0 = float(kf_rows[0])
        half_m, full_m = self._step_matrices(kf0)
        # Rows with a different K_f get their step rescaled after each product (h_b = h kf0/kf_b).
        ratio = None if np.all(kf_rows == kf0) else kf0 / kf_rows
        s = buf[: 4 * n].copy()
        x_stage, z_stage, stage = buf[: 2 * n], buf[4 * n : 6 * n], buf[: 4 * n]

        def f(mat: np.ndarray) -> np.ndarray:
            np.maximum(x_stage, 0.0, out=z_stage)
            g = mat @ buf
            if ratio is not None:
                g *= ratio
            return g

        for _ in range(n_steps):
            g1 = f(half_m)
            np.add(s, g1, out=stage)
            g2 = f(half_m)
            np.add(s, g2, out=stage)
            g3 = f(full_m)
            np.add(s, g3, out=stage)
            g4 = f(half_m)
            g2 *= 2.0
            g1 += g2
            g1 += g3
            g1 += g4
            g1 *= 1.0 / 3.0
            s += g1
            stage[...] = s
        self.state = s.T.reshape(self.batch_size, 4, n).copy()
        return self.output()

    def diverged(self) -> np.ndarray:
        """(B,) mask of rows whose state is non-finite or beyond :data:`RUNAWAY_STATE`.

        An exact trajectory stays within about ``(1 + a + b + w_tail_to_head + w_head_to_tail)``
        times the largest tonic input or initial state (every term of eq. (1) is bounded by
        them; 23 for Table I with decoded inputs <= 1), so only a blown-up integration gets
        near 1e6.
        """
        return ~np.all(np.abs(self.state) <= RUNAWAY_STATE, axis=(1, 2))

    def output(self) -> np.ndarray:
        """psi = A (z^e - z^f) clipped to [-1, 1] (eq. (1), docs/design.md §4), shape (B, n)."""
        return np.clip(self.raw_output(), -1.0, 1.0)

    def raw_output(self) -> np.ndarray:
        """Unclipped psi = A (z^e - z^f) (eq. (1)), shape (B, n)."""
        z = np.maximum(self.state[:, :2, :], 0.0)
        return self.params.amplitude * (z[:, 0, :] - z[:, 1, :])

    def steps_for(self, duration: float) -> int:
        """Number of RK4 steps of ``dt`` in ``duration`` (error if not a whole number)."""
        return whole_steps(duration, self.dt)

    def _check_tonic(self, tonic: np.ndarray, batch: int) -> np.ndarray:
        """Validate (B, 2n) tonic inputs and return them as ``[u^e, u^f]`` blocks, shape (B, 2n)."""
        u = np.asarray(tonic, dtype=np.float64)
        if u.shape != (batch, 2 * self.n):
            raise ValueError(
                f"tonic must have shape ({batch}, {2 * self.n}) ordered [u1e, u1f, u2e, u2f, ...], "
                f"got {u.shape}."
            )
        if not np.all(np.isfinite(u) & (u >= 0.0)):
            raise ValueError(
                f"tonic inputs must be finite and >= 0 (Matsuoka tonic inputs are excitatory), got "
                f"min {u.min()}; map actions through decode_action first."
            )
        return np.concatenate((u[:, 0::2], u[:, 1::2]), axis=1)

    def _check_stable(self, kf: np.ndarray) -> np.ndarray:
        """``kf`` unchanged if every entry is >= ``min_stable_kf`` (to float32 rounding)."""
        if np.any(kf < self.min_stable_kf * (1.0 - 1e-6)):
            raise ValueError(
                f"kf must be >= {self.min_stable_kf:.4g} for a stable RK4 step of dt={self.dt} s "
                f"(min_stable_kf), got {kf}; raise K_f or build the network with a smaller dt."
            )
        return kf

    @staticmethod
    def _check_kf(kf: np.ndarray | float, batch: int) -> np.ndarray:
        k = np.asarray(kf, dtype=np.float64)
        if k.shape not in ((), (batch,)):
            raise ValueError(f"kf must be a scalar or have shape ({batch},), got {k.shape}.")
        if not np.all(np.isfinite(k) & (k > 0.0)):
            raise ValueError(f"kf (frequency ratio K_f) must be finite and > 0, got {k}.")
        return np.broadcast_to(k, (batch,))
