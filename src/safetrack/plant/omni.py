"""The omnidirectional robot of §6: nonlinear model (20), linearising input (23), LTI model (24).

State order is the paper's: x = [x, ẋ, y, ẏ, θ, θ̇]; output y = [x, y, θ]. With an actuator
lag the simulated state is x followed by the lagged command a = [aₓ, a_y, a_θ].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.plant.base import (
    CompiledPeriod,
    OutputMaps,
    check_actuator_time_constant,
    check_disturbance,
    check_input_limit,
    check_motion_limits,
    lag_nodes,
    output_maps,
    planar_limits,
    planar_limits_jit,
    with_actuators_at_rest,
)
from safetrack.regulator import regulator_law_into
from safetrack.regulator.system import LTISystem

#: K = -I ⊗ [2.553, 1.9478] of §6 (u = K x̄).
PAPER_GAIN = -np.kron(np.eye(3), np.array([[2.553, 1.9478]]))
#: P of eq. (25).
PAPER_LYAPUNOV = np.kron(np.eye(3), np.array([[1.7508, 0.7769], [0.7769, 0.9739]]))

_SQ3_2 = math.sqrt(3.0) / 2.0


def rotation(theta: float) -> np.ndarray:
    """R(θ) of eq. (20)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wheel_jacobian(wheel_distance: float) -> np.ndarray:
    """J₁ of eq. (20) for three wheels at 120° and distance d from the centre."""
    d = wheel_distance
    return np.array([[-_SQ3_2, 0.5, d], [0.0, -1.0, d], [_SQ3_2, 0.5, d]])


@dataclass(frozen=True)
class OmniRobotParams:
    """Physical parameters of the three-wheel omnidirectional robot (Fig. 2).

    The paper gives none; the defaults describe a small research platform: 10 kg, inertia
    0.2 kg·m² (a 0.2 m radius disc: ½·m·r²), wheels 0.2 m from the centre, wheel radius 0.05 m.
    """

    mass: float = 10.0
    inertia: float = 0.2
    wheel_distance: float = 0.2
    wheel_radius: float = 0.05

    def __post_init__(self) -> None:
        for name in ("mass", "inertia", "wheel_distance", "wheel_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidParameterError(
                    f"robot.{name}", "must be a positive finite number", value, "e.g. the default"
                )


def omni_accelerations(
    state: np.ndarray, forces: np.ndarray, params: OmniRobotParams
) -> np.ndarray:
    """[ẍ, ÿ, θ̈] from eq. (20): M₁Rᵀ(θ)q̈ = -J₁ᵀJ₃⁻¹μ."""
    theta = state[4]
    M1 = np.array([params.mass, params.mass, params.inertia])
    rhs = -(wheel_jacobian(params.wheel_distance).T @ forces) / params.wheel_radius
    return rotation(theta) @ (rhs / M1)


def linearizing_input(state: np.ndarray, u: np.ndarray, params: OmniRobotParams) -> np.ndarray:
    """Generalised forces μ that make q̈ = u, eq. (23).

    Eq. (23) as printed, μ = J₃J₁⁻ᵀM₁Rᵀ(θ)u, gives q̈ = -u under the sign of eq. (20); we use
    μ = -J₃J₁⁻ᵀM₁Rᵀ(θ)u so that the closed loop is exactly the LTI model (24).
    """
    theta = state[4]
    M1 = np.array([params.mass, params.mass, params.inertia])
    body = M1 * (rotation(theta).T @ u)
    return -params.wheel_radius * np.linalg.solve(wheel_jacobian(params.wheel_distance).T, body)


def omni_lti_system() -> LTISystem:
    """Eq. (24): three decoupled double integrators, A = diag(Aᵢ), B = diag(bᵢ), C = diag(cᵢᵀ)."""
    Ai = np.array([[0.0, 1.0], [0.0, 0.0]])
    bi = np.array([[0.0], [1.0]])
    ci = np.array([[1.0, 0.0]])
    eye = np.eye(3)
    return LTISystem(np.kron(eye, Ai), np.kron(eye, bi), np.kron(eye, ci))


@dataclass(frozen=True, eq=False)
class OmniRobotPlant:
    """The nonlinear robot (20) driven through the linearising input (23).

    ``model_params`` are what the controller believes (used in (23)); ``params`` are the true
    ones (used in (20)). They differ only to study model mismatch. ``input_limit`` saturates
    each component of u (the commanded acceleration) at ±this; ``acceleration_limit`` and
    ``speed_limit`` are the robot's planar limits (:func:`planar_limits`). ``disturbance``
    bounds an external planar acceleration (a slope, friction; the simulator applies one within
    it) and ``input_gain`` the range [γ_min, γ_max] the true input gain is known to lie in: what
    a certificate must absorb.
    """

    params: OmniRobotParams = field(default_factory=OmniRobotParams)
    model_params: OmniRobotParams | None = None
    model: LTISystem = field(default_factory=omni_lti_system)
    input_limit: float = math.inf
    speed_limit: float = math.inf
    acceleration_limit: float = math.inf
    disturbance: float = 0.0
    input_gain: tuple[float, float] = (1.0, 1.0)
    #: The bound of the push the simulator applies, when it differs from what the certificate
    #: is told (``disturbance``): to show what an unaware certificate does.
    applied_disturbance: float | None = None
    #: τ [s] of a first-order lag τȧ = sat(u) − a between the command u and the command a
    #: that the linearising input (23) turns into wheel forces (a motor driver's response);
    #: the state then carries a after the model's six entries. 0: none.
    actuator_time_constant: float = 0.0

    def __post_init__(self) -> None:
        check_input_limit(self.input_limit)
        check_motion_limits(self.speed_limit, self.acceleration_limit)
        check_disturbance(self.disturbance, self.applied_disturbance)
        check_actuator_time_constant(self.actuator_time_constant)
        low, high = self.input_gain
        if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
            raise InvalidParameterError(
                "robot.input_gain",
                "must be [γ_min, γ_max] with 0 < γ_min <= γ_max",
                list(self.input_gain),
                "e.g. [0.83, 1.25] for a mass known to ±20 %",
            )

    @property
    def pushed_by(self) -> float:
        """The bound of the external acceleration the simulator applies."""
        return self.disturbance if self.applied_disturbance is None else self.applied_disturbance

    @property
    def true_input_gain(self) -> float:
        """The planar input gain the true robot has under the believed linearising input (23):
        believed mass / true mass."""
        if self.model_params is None:
            return 1.0
        return self.model_params.mass / self.params.mass

    @cached_property
    def maps(self) -> OutputMaps:
        """The planar position (x, y) is constrained; θ is free (Remark 2, eq. 21)."""
        return output_maps(self.model, 2)

    #: Where the pose (x, y, θ) sits in the state: what a pose estimate's error shifts.
    pose_indices: ClassVar[tuple[int, int, int]] = (0, 2, 4)

    def estimated_state(self, state: np.ndarray, error: np.ndarray) -> np.ndarray:
        """The state as a pose estimate off by ``error`` = (Δx, Δy, Δθ) shows it (the
        velocities from odometry, exact)."""
        seen = np.array(state, dtype=float)
        seen[list(self.pose_indices)] += error
        return seen

    def poses(self, states: np.ndarray) -> np.ndarray:
        """The pose (x, y, θ) of each state (rows)."""
        return np.asarray(states)[:, list(self.pose_indices)]

    def heading(self, state: np.ndarray) -> float:
        """θ of the state [x, ẋ, y, ẏ, θ, θ̇] (eq. 20): where a body-mounted sensor looks."""
        return float(state[4])

    def model_state(self, state: np.ndarray) -> np.ndarray:
        """The LTI model's state (24): the robot's state without a lagged actuator's part."""
        return state[:6]

    def initial_state(self, x: np.ndarray) -> np.ndarray:
        """The simulated state for the model state x: the actuators (if lagged) at rest."""
        return with_actuators_at_rest(x, 6, 3, self.actuator_time_constant)

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        believed = self.params if self.model_params is None else self.model_params
        u = np.clip(u, -self.input_limit, self.input_limit)
        tau = self.actuator_time_constant
        if tau > 0.0:
            lag = (u - state[6:9]) / tau
            return np.concatenate([self._model_derivative(state[:6], state[6:9], believed), lag])
        return self._model_derivative(state, u, believed)

    def _model_derivative(
        self, state: np.ndarray, u: np.ndarray, believed: OmniRobotParams
    ) -> np.ndarray:
        u = np.concatenate(
            [
                planar_limits(
                    state[[1, 3]], u[:2].copy(), self.speed_limit, self.acceleration_limit
                ),
                u[2:],
            ]
        )
        forces = linearizing_input(state, u, believed)
        acc = omni_accelerations(state, forces, self.params)
        return np.array([state[1], acc[0], state[3], acc[1], state[5], acc[2]])

    def compiled_period(self) -> CompiledPeriod:
        """(20) under (23) compiled: :func:`omni_period` (the generic compiled RK4 period of
        :mod:`safetrack.plant.integrators` bound to :func:`omni_dynamics`) and its parameters
        [W (3×3, row-major), input limit, speed limit, acceleration limit, lag τ].

        μ = -r_b J₁⁻ᵀ (M_b ⊙ Rᵀu) and q̈ = R(-J₁ᵀμ / r_t) / M_t collapse, for the wheel part,
        to q̈ = R (W ⊙ (Rᵀu)) with W = J₁ᵀJ₁⁻ᵀ·diag(M_b)·(r_b/r_t) / M_t row-wise.
        """
        believed = self.params if self.model_params is None else self.model_params
        true = self.params
        J1_true = wheel_jacobian(true.wheel_distance)
        J1_model = wheel_jacobian(believed.wheel_distance)
        M_model = np.array([believed.mass, believed.mass, believed.inertia])
        M_true = np.array([true.mass, true.mass, true.inertia])
        W = (J1_true.T @ np.linalg.inv(J1_model.T)) * M_model[None, :]
        W *= believed.wheel_radius / true.wheel_radius
        W /= M_true[:, None]
        limits = [
            float(self.input_limit),
            float(self.speed_limit),
            float(self.acceleration_limit),
            float(self.actuator_time_constant),
        ]
        params = np.concatenate([np.ascontiguousarray(W).ravel(), limits])
        return omni_period, params


@numba.njit(cache=True)
def omni_dynamics(x: np.ndarray, u: np.ndarray, params: np.ndarray) -> np.ndarray:
    """ẋ of the robot (20) when the regulator asks for u (saturated, limited by
    :func:`planar_limits`, then through (23)), plus an external planar acceleration when
    ``params`` carries one (entries 13, 14)."""
    out = np.empty(6)
    _omni_dynamics_into(x, u, params, np.empty(2), np.empty(2), np.empty(3), np.empty(3), out)
    return out


@numba.njit(cache=True, inline="always")
def _omni_dynamics_into(
    x: np.ndarray,
    u: np.ndarray,
    params: np.ndarray,
    velocity: np.ndarray,
    accel: np.ndarray,
    body: np.ndarray,
    wb: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`omni_dynamics` written into ``out[:6]`` (the same arithmetic, no allocation);
    ``velocity``, ``accel``, ``body``, ``wb`` are work arrays (2, 2, 3, 3)."""
    W = params[:9].reshape(3, 3)
    sat = params[9]
    u0 = min(max(u[0], -sat), sat)
    u1 = min(max(u[1], -sat), sat)
    u2 = min(max(u[2], -sat), sat)
    if params[10] < math.inf or params[11] < math.inf:
        velocity[0], velocity[1] = x[1], x[3]
        accel[0], accel[1] = u0, u1
        planar = planar_limits_jit(velocity, accel, params[10], params[11])
        u0, u1 = planar[0], planar[1]
    c, s = np.cos(x[4]), np.sin(x[4])
    body[0] = c * u0 + s * u1
    body[1] = -s * u0 + c * u1
    body[2] = u2
    np.dot(W, body, wb)
    out[0] = x[1]
    out[1] = c * wb[0] - s * wb[1]
    out[2] = x[3]
    out[3] = s * wb[0] + c * wb[1]
    out[4] = x[5]
    out[5] = wb[2]
    if params.shape[0] > 13:
        # An external planar acceleration (a slope, friction, a push), world frame: params[13:15].
        out[1] += params[13]
        out[3] += params[14]


@numba.njit(cache=True, inline="always")
def _regulated_dynamics_into(
    params: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    K: np.ndarray,
    F: np.ndarray,
    held: bool,
    u_held: np.ndarray,
    lagged: np.ndarray,
    velocity: np.ndarray,
    accel: np.ndarray,
    body: np.ndarray,
    wb: np.ndarray,
    kx: np.ndarray,
    fg: np.ndarray,
    u: np.ndarray,
    out: np.ndarray,
) -> None:
    """ẋ under the law (5) or a held input, into ``out``; with an actuator lag (params[12] =
    τ > 0) the robot gets the lagged command ``lagged`` (its value at this node) and
    ȧ = (sat(u) − a)/τ. The arrays after ``lagged`` are work space (the input's last)."""
    tau = params[12]
    if tau > 0.0:
        if held:
            u[:] = u_held
        else:
            regulator_law_into(K, F, x[:6], g, kx, fg, u)
        _omni_dynamics_into(x, lagged, params, velocity, accel, body, wb, out)
        sat = params[9]
        for i in range(3):
            out[6 + i] = (min(max(u[i], -sat), sat) - lagged[i]) / tau
        return
    if held:
        _omni_dynamics_into(x, u_held, params, velocity, accel, body, wb, out)
    else:
        regulator_law_into(K, F, x, g, kx, fg, u)
        _omni_dynamics_into(x, u, params, velocity, accel, body, wb, out)


@numba.njit(cache=True)
def omni_period(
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
    """One compiled RK4 control period of the robot, the contract of
    :func:`safetrack.plant.integrators.compiled_rk4_period_integrator`: the regulator's law is
    :func:`~safetrack.regulator.regulator_law` (compiled) on the set point (12) at the RK4 nodes
    (``decay`` = e^{-k_g τ}); the dynamics are :func:`omni_dynamics`.

    The RK4 steps live here, beside the dynamics they call, because numba can neither cache a
    kernel that takes the dynamics as a function argument (3.5 s to compile in every process)
    nor call such an argument cheaply (20 µs per period, measured). The four RK4 stages run
    as one loop round a single, inlined evaluation of the dynamics that writes into work
    arrays allocated once per period (the same elementwise arithmetic in the same order, the
    products through the same BLAS calls): fig4's period took 11.7 µs with fresh arrays and a
    call at every node; the evaluation inlined at each of the four stages ran in 6.6 µs but took
    30 s to compile; inlined once, in the loop, it runs as fast and compiles in 7 s
    (docs/design.md, "Speed").
    """
    offset = g - g_bar
    outputs = np.empty((substeps, C.shape[0]))
    nx = x.shape[0]
    n = C.shape[1]
    tau = params[12]
    exact = held and tau > 0.0  # a held input: the lag in closed form at the nodes
    start = x.copy()
    x = x.copy()
    a0 = am = a1 = np.zeros(nx - n)
    slopes = np.empty((4, nx))  # k₁ … k₄
    node = np.empty(nx)
    m = g.shape[0]
    g_node = np.empty(m)
    velocity, accel, body, wb = np.empty(2), np.empty(2), np.empty(3), np.empty(3)
    kx, fg, u = np.empty(K.shape[0]), np.empty(K.shape[0]), np.empty(K.shape[0])
    position = np.empty(n)
    # The nodes x + c·h·k (c = 0, ½, ½, 1) at the set point's times 0, h/2, h/2, h.
    reach = (0.0, 0.5 * h, 0.5 * h, h)
    sixth = h / 6.0
    for i in range(substeps):
        if exact:
            a0, am, a1 = lag_nodes(start, n, u_held, params[9], tau, i * h, h)
        for stage in range(4):
            if stage == 0:
                node[:] = x
            else:
                c = reach[stage]
                for j in range(nx):
                    node[j] = x[j] + c * slopes[stage - 1, j]
            d = decay[2 * i + (stage + 1) // 2]
            for j in range(m):
                g_node[j] = g_bar[j] + offset[j] * d
            lagged = (a0 if stage == 0 else a1 if stage == 3 else am) if exact else node[n:]
            _regulated_dynamics_into(
                params,
                node,
                g_node,
                K,
                F,
                held,
                u_held,
                lagged,
                velocity,
                accel,
                body,
                wb,
                kx,
                fg,
                u,
                slopes[stage],
            )
        for j in range(nx):
            x[j] = x[j] + sixth * (
                slopes[0, j] + 2.0 * slopes[1, j] + 2.0 * slopes[2, j] + slopes[3, j]
            )
        if exact:
            x[n:] = a1
        position[:] = x[:n]
        np.dot(C, position, outputs[i])
    return x, g_bar + offset * decay[2 * substeps], outputs
