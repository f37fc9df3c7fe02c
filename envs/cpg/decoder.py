"""Action decoder of paper eq. (decoder): u_i^e = sigmoid(a_i), u_i^f = 1 - u_i^e."""

from __future__ import annotations

import numpy as np


def decode_action(a: np.ndarray) -> np.ndarray:
    """Map actions (..., n) to tonic inputs (..., 2n) ordered ``[u1e, u1f, u2e, u2f, ...]``.

    Paper eq. (decoder): ``u_i^e = 1 / (1 + exp(-a_i))`` and ``u_i^f = 1 - u_i^e`` (eq. (bvec)
    order). Computed in a numerically stable way for large |a_i|.
    """
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        raise ValueError("action must have at least one dimension (..., n), got a scalar.")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a}.")
    ue = np.exp(-np.logaddexp(0.0, -a))
    uf = np.exp(-np.logaddexp(0.0, a))
    return np.stack((ue, uf), axis=-1).reshape(*a.shape[:-1], 2 * a.shape[-1])
