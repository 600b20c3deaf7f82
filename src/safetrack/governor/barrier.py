"""The governor-parameterized barrier function: eq. (2), (8), (10), (14) and Remark 2.

Pure functions on numpy arrays; leading dimensions broadcast. The scalar ones are also compiled
as they stand (numba) inside the governor step, so each equation has this one definition.
"""

from __future__ import annotations

import numba
import numpy as np


def lyapunov_value(x: np.ndarray, g: np.ndarray, X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """V(x; g) = (x - Xg)ᵀ P (x - Xg), eq. (8)."""
    if not isinstance(x, np.ndarray) or not isinstance(g, np.ndarray):
        x, g = np.asarray(x, dtype=float), np.asarray(g, dtype=float)
    if x.ndim == 1 and g.ndim == 1:
        return _lyapunov_single(x, g, X, P)
    xbar = x - g @ X.T
    return np.einsum("...i,ij,...j->...", xbar, P, xbar)


def truncated_signed_distance(signed_distance: np.ndarray, sensing_range: float) -> np.ndarray:
    """d_s of eq. (2): the signed distance to ∂O (negative inside O) truncated to [-β, β]."""
    return np.clip(signed_distance, -sensing_range, sensing_range)


def constrained_coordinates(y: np.ndarray, n_constrained: int) -> np.ndarray:
    """P₁y of Remark 2: the first m₁ output coordinates, the only ones obstacles constrain."""
    return np.asarray(y)[..., :n_constrained]


def parameterized_barrier(
    distance: np.ndarray, lyapunov: np.ndarray, lipschitz: float
) -> np.ndarray:
    """b(x; g) = d_s²(g, O) - L² V(x; g), eq. (10); this is the DSM ΔE of Lemma 2.

    The paper defines b for g ∈ F (d_s >= 0). For g inside O we use -d_s² so that a governor in
    an obstacle never reads as safe; for g ∈ F this is exactly eq. (10).
    """
    return distance * abs(distance) - lipschitz**2 * lyapunov


def local_safe_zone_radius(delta_e: np.ndarray, l: float) -> np.ndarray:
    """Radius √(max(ΔE, 0)/l) of the local safe zone LS(x, g), eq. (14)."""
    return np.sqrt(np.maximum(delta_e, 0.0) / l)


@numba.njit(cache=True)
def _lyapunov_single(x: np.ndarray, g: np.ndarray, X: np.ndarray, P: np.ndarray) -> float:
    """Eq. (8) for one state, compiled: the per-step hot path."""
    n, m = X.shape
    xbar = np.empty(n)
    for i in range(n):
        acc = x[i]
        for j in range(m):
            acc -= X[i, j] * g[j]
        xbar[i] = acc
    v = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += P[i, j] * xbar[j]
        v += xbar[i] * row
    return v
