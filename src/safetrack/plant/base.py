"""The plant interface, the period integrators, and the plain LTI plant of eq. (1)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.linalg as sla

from safetrack.design import RegulatorDesign
from safetrack.governor import governor_flow
from safetrack.regulator import output_regulator_input
from safetrack.system import LTISystem

#: (x, g, ḡ[, u_held]) -> (x and g after one period, outputs (substeps, m) at sub-step ends).
#: With ``u_held`` the input is that constant over the period instead of the law (5).
PeriodIntegrator = Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]


class Plant(Protocol):
    """A plant driven by the virtual input u of the LTI model (1) it presents to the regulator.

    ``derivative(state, u)`` is the true state derivative when the regulator asks for u (for a
    feedback-linearised plant, u passes through its linearising input first).
    ``period_integrator`` returns a function advancing the closed loop (16) one control period
    with ḡ held; :func:`rk4_period_integrator` serves any plant.
    """

    model: LTISystem

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def period_integrator(
        self, design: RegulatorDesign, k_g: float, dt: float, substeps: int
    ) -> PeriodIntegrator: ...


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


def exact_linear_period_integrator(
    design: RegulatorDesign, k_g: float, dt: float, substeps: int
) -> PeriodIntegrator:
    """Exact flow of (16) for an LTI plant: (x, g, ḡ) evolve linearly, so one matrix
    exponential per sub-step length, computed once, advances them without error."""
    sys = design.system
    n, m = sys.n_states, sys.n_outputs
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = design.closed_loop
    M[:n, n : n + m] = sys.B @ design.feedforward
    M[n : n + m, n : n + m] = -k_g * np.eye(m)
    M[n : n + m, n + m :] = k_g * np.eye(m)
    phi = sla.expm(M * (dt / substeps))[: n + m]
    C = sys.C

    def step(
        x: np.ndarray, g: np.ndarray, g_bar: np.ndarray, u_held: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if u_held is not None:
            raise ValueError("the exact LTI integrator has no input hold; use RK4")
        z = np.concatenate([x, g, g_bar])
        outputs = np.empty((substeps, m))
        for i in range(substeps):
            z = np.concatenate([phi @ z, g_bar])
            outputs[i] = C @ z[:n]
        return z[:n], z[n : n + m], outputs

    return step


@dataclass(frozen=True, eq=False)
class LinearPlant:
    """The LTI system (1) itself: ẋ = Ax + Bu, integrated exactly — or by RK4 when the input
    saturates at ±``max_input`` or is held (control delay), which break linearity."""

    model: LTISystem
    max_input: float = math.inf
    exact: bool = True

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        u = np.clip(u, -self.max_input, self.max_input)
        return self.model.A @ state + self.model.B @ u

    def period_integrator(
        self, design: RegulatorDesign, k_g: float, dt: float, substeps: int
    ) -> PeriodIntegrator:
        if self.exact and math.isinf(self.max_input):
            return exact_linear_period_integrator(design, k_g, dt, substeps)
        return rk4_period_integrator(self, design, k_g, dt, substeps)
