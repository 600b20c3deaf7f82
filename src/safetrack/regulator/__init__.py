"""The output regulator of Theorem 1: k(x, g) = Kx + (U - KX)g, eq. (5). The LTI system (1)
is :mod:`~safetrack.regulator.system`; the regulator equations (3)–(4), the Lyapunov function
and the error bounds are :mod:`~safetrack.regulator.design`."""

from __future__ import annotations

import numba
import numpy as np

from safetrack.regulator.design import RegulatorDesign


def regulator_law(
    K: np.ndarray, feedforward: np.ndarray, x: np.ndarray, g: np.ndarray
) -> np.ndarray:
    """u = Kx + (U - KX)g, eq. (5), with ``feedforward`` = U - KX; drives y = Cx to a constant
    g exponentially (eq. 6). Compiled as it stands for the integrators (:data:`regulator_law_jit`).
    """
    return K @ x + feedforward @ g


#: :func:`regulator_law` compiled, for compiled integrators; the same single definition.
regulator_law_jit = numba.njit(cache=True)(regulator_law)


@numba.njit(cache=True)
def regulator_law_into(
    K: np.ndarray,
    feedforward: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    kx: np.ndarray,
    fg: np.ndarray,
    u: np.ndarray,
) -> None:
    """:func:`regulator_law` written into ``u`` (the same two products, through the same BLAS
    calls, and their sum), for compiled integrators that call it at every RK4 node; ``kx``
    and ``fg`` are work arrays for Kx and (U − KX)g."""
    np.dot(K, x, kx)
    np.dot(feedforward, g, fg)
    for i in range(u.shape[0]):
        u[i] = kx[i] + fg[i]


@numba.njit(cache=True)
def clipped_law_on_decay(
    K: np.ndarray,
    feedforward: np.ndarray,
    x: np.ndarray,
    g_bar: np.ndarray,
    offset: np.ndarray,
    decay: float,
    limit: float,
) -> np.ndarray:
    """Eq. (5) at the set point ḡ + (g − ḡ)·decay of the governor's flow (12), each input
    clipped to ±``limit``: a physics engine's input at one of its steps."""
    u = regulator_law_jit(K, feedforward, x, g_bar + offset * decay)
    return np.minimum(np.maximum(u, -limit), limit)


def output_regulator_input(x: np.ndarray, g: np.ndarray, design: RegulatorDesign) -> np.ndarray:
    """Eq. (5) for a :class:`~safetrack.regulator.design.RegulatorDesign`."""
    return regulator_law(design.K, design.feedforward, x, g)
