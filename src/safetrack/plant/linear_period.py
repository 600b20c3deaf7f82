"""The compiled RK4 period of an LTI plant (1) whose constrained outputs carry speed and
acceleration limits (:class:`~safetrack.plant.base.LinearPlant` with ``speed_limit`` or
``acceleration_limit``): the exact flow cannot model the limits, and RK4 in Python costs the
forest3d run two thirds of its wall time (measured: 1.0 of 1.7 s)."""

from __future__ import annotations

import math

import numba
import numpy as np

from safetrack.plant.base import planar_limits_jit
from safetrack.regulator import regulator_law_jit


def linear_params(
    A: np.ndarray,
    B: np.ndarray,
    velocity: np.ndarray,
    input_limit: float,
    speed_limit: float,
    acceleration_limit: float,
) -> np.ndarray:
    """The parameter vector of :func:`linear_dynamics`: [n, m, m₁, input limit, speed limit,
    acceleration limit, A, B, Pᵥ (row-major)]."""
    n, m = B.shape
    m1 = velocity.shape[0]
    head = [n, m, m1, input_limit, speed_limit, acceleration_limit]
    return np.concatenate([np.array(head, dtype=float), A.ravel(), B.ravel(), velocity.ravel()])


@numba.njit(cache=True)
def linear_dynamics(x: np.ndarray, u: np.ndarray, params: np.ndarray) -> np.ndarray:
    """ẋ = Ax + B·u with each uⱼ saturated and the constrained outputs' acceleration u[:m₁]
    limited by :func:`~safetrack.plant.base.planar_limits` at their velocity Pᵥx."""
    n, m, m1 = int(params[0]), int(params[1]), int(params[2])
    sat, vmax, amax = params[3], params[4], params[5]
    A = params[6 : 6 + n * n].reshape(n, n)
    B = params[6 + n * n : 6 + n * n + n * m].reshape(n, m)
    Pv = params[6 + n * n + n * m : 6 + n * n + n * m + m1 * n].reshape(m1, n)
    v = u.copy()
    for i in range(m):
        v[i] = min(max(v[i], -sat), sat)
    if vmax < math.inf or amax < math.inf:
        head = v[:m1].copy()
        planar_limits_jit(Pv @ x, head, vmax, amax)
        v[:m1] = head
    return A @ x + B @ v


@numba.njit(cache=True)
def _regulated(
    params: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    K: np.ndarray,
    F: np.ndarray,
    held: bool,
    u_held: np.ndarray,
) -> np.ndarray:
    u = u_held.copy() if held else regulator_law_jit(K, F, x, g)
    return linear_dynamics(x, u, params)


@numba.njit(cache=True)
def linear_period(
    params: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    g_bar: np.ndarray,
    K: np.ndarray,
    F: np.ndarray,
    C: np.ndarray,
    h: float,
    substeps: int,
    decay: np.ndarray,
    held: bool,
    u_held: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One compiled RK4 control period (the contract of
    :func:`safetrack.plant.integrators.compiled_rk4_period_integrator`, as
    :func:`safetrack.plant.omni.omni_period`)."""
    offset = g - g_bar
    outputs = np.empty((substeps, C.shape[0]))
    for i in range(substeps):
        g0 = g_bar + offset * decay[2 * i]
        gm = g_bar + offset * decay[2 * i + 1]
        g1 = g_bar + offset * decay[2 * i + 2]
        k1 = _regulated(params, x, g0, K, F, held, u_held)
        k2 = _regulated(params, x + 0.5 * h * k1, gm, K, F, held, u_held)
        k3 = _regulated(params, x + 0.5 * h * k2, gm, K, F, held, u_held)
        k4 = _regulated(params, x + h * k3, g1, K, F, held, u_held)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        outputs[i] = C @ x
    return x, g_bar + offset * decay[2 * substeps], outputs
