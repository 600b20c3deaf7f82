"""Period integrators: advance plant + regulator (5) + set-point flow (12) over one control
period with ḡ held, as the simulator's sampled closed loop (16) needs.

Within a period the regulator acts as continuous state feedback on the set point
g(τ) = ḡ + (g - ḡ)e^{-k_g τ} (eq. 12 in closed form, :func:`~safetrack.governor.governor_flow`),
or a held input replaces it (a sampled controller or a control delay). Three integrators, the
choice made by :func:`period_integrator`: the exact matrix exponential for an unsaturated LTI
plant, compiled RK4 for a plant with :meth:`~safetrack.plant.base.Plant.compiled_period`, and
plain RK4 for any other plant.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.linalg as sla

from safetrack.governor import governor_flow
from safetrack.plant.base import LinearPlant, Plant
from safetrack.regulator import output_regulator_input
from safetrack.regulator.design import RegulatorDesign, zero_order_hold

#: (x, g, ḡ, u_held or None[, disturbance]) -> (x and g after one period, outputs (substeps, m)
#: at sub-step ends). With ``u_held`` the input is that constant over the period instead of
#: the law (5); a ``disturbance`` (a planar acceleration held over the period) is taken by the
#: plants that model one (the omni robot's compiled period).
PeriodIntegrator = Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]


def delay_split(delay: float, dt: float) -> tuple[int, float]:
    """A control delay as (n, φ) with delay = (n + φ)·dt, 0 <= φ < 1: each period then holds the
    input of n + 1 samples before for its first φ·dt and that of n samples before for the rest
    (the simulator's convention, which the moving governor's predictor follows)."""
    ratio = delay / dt
    n = math.floor(ratio + 1e-9)
    return n, (ratio - n if ratio - n > 1e-9 else 0.0)


def period_inputs(
    sent: list[np.ndarray], j: int, n: int, phi: float, width: int
) -> list[tuple[int, np.ndarray]]:
    """The inputs that act over period j under a delay (n + φ)·dt (:func:`delay_split`), each
    with its part of the period (0: the first φ·dt, 1: the other (1 − φ)·dt): the input of
    sample j − n − 1, then that of sample j − n (zero before the first input)."""
    parts = [(0, sent_input(sent, j - n - 1, width))] if phi > 0.0 else []
    return [*parts, (1, sent_input(sent, j - n, width))]


def sent_input(sent: list[np.ndarray], i: int, width: int) -> np.ndarray:
    """The input computed at sample i (zero before the first)."""
    return sent[i] if i >= 0 else np.zeros(width)


def period_integrator(
    plant: Plant, design: RegulatorDesign, k_g: float, dt: float, substeps: int
) -> PeriodIntegrator:
    """The best integrator for ``plant``: its own (a physics engine's), exact, compiled RK4,
    or RK4."""
    own = getattr(type(plant), "period_integrator", None)
    if own is not None:
        return plant.period_integrator(design, k_g, dt, substeps)
    if isinstance(plant, LinearPlant) and plant.linear_exact:
        return exact_linear_period_integrator(design, k_g, dt, substeps)
    compiled = plant.compiled_period()
    if compiled is not None:
        return compiled_rk4_period_integrator(compiled, design, k_g, dt, substeps)
    return rk4_period_integrator(plant, design, k_g, dt, substeps)


def rk4_period_integrator(
    plant: Plant, design: RegulatorDesign, k_g: float, dt: float, substeps: int
) -> PeriodIntegrator:
    """Classical RK4 on x with ``substeps`` steps per period; g follows (12) in closed form."""
    h = dt / substeps
    C = design.system.C

    def step(
        x: np.ndarray, g: np.ndarray, g_bar: np.ndarray, u_held: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        def f(state: np.ndarray, tau: float) -> np.ndarray:
            if u_held is not None:
                return plant.derivative(state, u_held)
            g_tau = governor_flow(g, g_bar, k_g, tau)
            return plant.derivative(state, output_regulator_input(state, g_tau, design))

        outputs = np.empty((substeps, C.shape[0]))
        for i in range(substeps):
            tau = i * h
            k1 = f(x, tau)
            k2 = f(x + 0.5 * h * k1, tau + 0.5 * h)
            k3 = f(x + 0.5 * h * k2, tau + 0.5 * h)
            k4 = f(x + h * k3, tau + h)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            outputs[i] = C @ x
        return x, governor_flow(g, g_bar, k_g, dt), outputs

    return step


def compiled_rk4_period_integrator(
    compiled: tuple[Callable[..., np.ndarray], np.ndarray],
    design: RegulatorDesign,
    k_g: float,
    dt: float,
    substeps: int,
) -> PeriodIntegrator:
    """RK4 as :func:`rk4_period_integrator`, in one compiled call per period.

    ``compiled`` is the plant's compiled period function (e.g.
    :func:`safetrack.plant.omni.omni_period`) and parameters. The set point at the RK4 nodes
    τ = 0, h/2, h, … is (12) in closed form, its factors e^{-k_g τ} tabulated once.
    """
    period, params = compiled
    K = np.ascontiguousarray(design.K)
    F = np.ascontiguousarray(design.feedforward)
    C = np.ascontiguousarray(design.system.C)
    h = dt / substeps
    decay = np.exp(-k_g * h * 0.5 * np.arange(2 * substeps + 1))
    no_hold = np.zeros(K.shape[0])

    def step(
        x: np.ndarray,
        g: np.ndarray,
        g_bar: np.ndarray,
        u_held: np.ndarray | None = None,
        disturbance: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        held = u_held is not None
        u = no_hold if u_held is None else np.asarray(u_held, dtype=float)
        p = params if disturbance is None else np.concatenate([params, disturbance])
        return period(p, x, g, g_bar, K, F, C, h, substeps, decay, held, u)

    # What a compiled loop calls the kernel with (safetrack.compiled_loop): the same arguments.
    step.kernel = period  # type: ignore[attr-defined]
    step.kernel_arguments = (params, K, F, C, h, substeps, decay)  # type: ignore[attr-defined]
    return step


def exact_linear_period_integrator(
    design: RegulatorDesign, k_g: float, dt: float, substeps: int
) -> PeriodIntegrator:
    """Exact flow of (16) for an LTI plant: (x, g, ḡ) evolve linearly, so one matrix
    exponential per sub-step length, computed once, advances them without error; under a held
    input, the exact zero-order hold."""
    sys = design.system
    n, m = sys.n_states, sys.n_outputs
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = design.closed_loop
    M[:n, n : n + m] = sys.B @ design.feedforward
    M[n : n + m, n : n + m] = -k_g * np.eye(m)
    M[n : n + m, n + m :] = k_g * np.eye(m)
    phi = sla.expm(M * (dt / substeps))[: n + m]
    C = sys.C
    # A held input (a sampled layer: the moving governor): the zero-order hold, exact too.
    Phi, Gamma = zero_order_hold(sys, dt / substeps)

    def step(
        x: np.ndarray, g: np.ndarray, g_bar: np.ndarray, u_held: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if u_held is not None:
            state = np.asarray(x, dtype=float)
            u = np.asarray(u_held, dtype=float)
            outputs = np.empty((substeps, m))
            for i in range(substeps):
                state = Phi @ state + Gamma @ u
                outputs[i] = C @ state
            return state, governor_flow(g, g_bar, k_g, dt), outputs
        z = np.concatenate([x, g, g_bar])
        outputs = np.empty((substeps, m))
        for i in range(substeps):
            z = np.concatenate([phi @ z, g_bar])
            outputs[i] = C @ z[:n]
        return z[:n], z[n : n + m], outputs

    return step


__all__ = [
    "PeriodIntegrator",
    "compiled_rk4_period_integrator",
    "exact_linear_period_integrator",
    "period_inputs",
    "period_integrator",
    "rk4_period_integrator",
    "sent_input",
]
