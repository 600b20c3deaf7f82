"""A differential-drive robot (unicycle) seen through a look-ahead point (beyond the paper).

The robot: axle centre (x, y), heading θ, forward speed v and yaw rate ω, driven by the
accelerations of its two wheels, each limited in speed and acceleration. Its output is the
point p = (x, y) + ℓ·h(θ) at a look-ahead ℓ > 0 ahead of the axle (h = (cos θ, sin θ), n the
left normal). With ṗ = v·h + ℓω·n and p̈ = (a − ℓω²)·h + (vω + ℓα)·n, the input

    a = h·u + ℓω²,   α = (n·u − vω)/ℓ                                         (feedback law)

makes p̈ = u exactly: p is a double integrator in the plane, the LTI model of eq. (1) with
x̄ = [pₓ, ṗₓ, p_y, ṗ_y], and θ is the internal dynamics θ̇ = n(θ)·ṗ/ℓ (the decoupling matrix
[[h], [ℓ n]] has determinant ℓ, so the transform needs only ℓ ≠ 0). This is the classical
look-ahead (off-axle point) linearisation of the unicycle: B. d'Andréa-Novel, G. Bastin,
G. Campion, "Dynamic feedback linearization of nonholonomic wheeled mobile robots", ICRA 1992;
A. De Luca, G. Oriolo, M. Vendittelli, "Control of wheeled mobile robots: an experimental
overview", in *RAMSETE*, LNCIS 270, Springer 2001, §4.

The simulated state is z = [pₓ, ṗₓ, p_y, ṗ_y, θ] (a diffeomorphic image of (x, y, θ, v, ω) for
ℓ > 0), so the LTI model's state is z[:4]. Wheel i's speed is v ± ωb/2 and its acceleration
a ± αb/2 (b the wheel base); the motors saturate each at its limit, and then p̈ ≠ u.

The body is a rectangle centred on the axle, covered by ``body_discs`` equal discs along its
length (:class:`DiffDriveBody`); the output point is the front disc's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.plant.base import (
    CompiledPeriod,
    OutputMaps,
    check_actuator_time_constant,
    check_disturbance,
    lag_nodes,
    output_maps,
    with_actuators_at_rest,
)
from safetrack.regulator import regulator_law_into
from safetrack.regulator.system import LTISystem

#: The heading θ's place in the simulated state z = [pₓ, ṗₓ, p_y, ṗ_y, θ].
HEADING = 4


@dataclass(frozen=True)
class DiffDriveParams:
    """A Jackal-like robot by default: wheels 0.37 m apart, a 0.51 × 0.43 m body covered by
    three discs, wheel speeds up to 2 m/s and wheel accelerations up to 4 m/s²."""

    wheel_base: float = 0.37
    body_length: float = 0.51
    body_width: float = 0.43
    body_discs: int = 3
    max_wheel_speed: float = 2.0
    max_wheel_acceleration: float = 4.0

    def __post_init__(self) -> None:
        for name in (
            "wheel_base",
            "body_length",
            "body_width",
            "max_wheel_speed",
            "max_wheel_acceleration",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0
            ):
                raise InvalidParameterError(
                    f"robot.{name}", "must be a positive finite number", value, "e.g. the default"
                )
        if not (
            isinstance(self.body_discs, int)
            and not isinstance(self.body_discs, bool)
            and self.body_discs >= 2
        ):
            raise InvalidParameterError(
                "robot.body_discs", "must be a whole number >= 2", self.body_discs, "e.g. 3"
            )

    @property
    def body(self) -> DiffDriveBody:
        n, length = self.body_discs, self.body_length
        radius = math.hypot(0.5 * length / n, 0.5 * self.body_width)
        lookahead = 0.5 * length - 0.5 * length / n
        # Disc centres behind the output point along the heading: 0, L/n, 2L/n, …
        offsets = tuple(k * length / n for k in range(n))
        return DiffDriveBody(lookahead, offsets, radius)


@dataclass(frozen=True)
class DiffDriveBody:
    """The body as discs of ``radius`` centred at p − ``offsets[k]``·h(θ) (offset 0 is the
    output point p itself), p being ``lookahead`` ahead of the axle."""

    lookahead: float
    offsets: tuple[float, ...]
    radius: float

    @property
    def rear_offsets(self) -> np.ndarray:
        """The offsets of the discs behind the output point (> 0), whose centres the moving
        governor certifies by their own chains."""
        return np.asarray([o for o in self.offsets if o > 0.0])

    @property
    def covering_radius(self) -> float:
        """The radius of one disc around p that covers every body disc (for layers that
        certify only the output point)."""
        return max(self.offsets) + self.radius

    def centres(self, p: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Disc centres (k·n_discs, 2) for positions p (k, 2) and headings θ (k,)."""
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        theta = np.asarray(theta, dtype=float).reshape(-1)
        h = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        offsets = np.asarray(self.offsets)
        return (p[:, None, :] - offsets[None, :, None] * h[:, None, :]).reshape(-1, 2)


def diffdrive_lti_system() -> LTISystem:
    """The look-ahead point's LTI model: two decoupled double integrators, x̄ = [pₓ, ṗₓ, p_y,
    ṗ_y], y = p."""
    Ai = np.array([[0.0, 1.0], [0.0, 0.0]])
    bi = np.array([[0.0], [1.0]])
    ci = np.array([[1.0, 0.0]])
    eye = np.eye(2)
    return LTISystem(np.kron(eye, Ai), np.kron(eye, bi), np.kron(eye, ci))


@numba.njit(cache=True)
def unicycle_rates(theta: float, vx: float, vy: float, lookahead: float) -> tuple[float, float]:
    """(v, ω) of the unicycle whose look-ahead point moves at (vx, vy)."""
    return unicycle_rates_cs(math.cos(theta), math.sin(theta), vx, vy, lookahead)


@numba.njit(cache=True)
def unicycle_rates_cs(
    c: float, s: float, vx: float, vy: float, lookahead: float
) -> tuple[float, float]:
    """:func:`unicycle_rates` at the heading whose cosine and sine are (c, s)."""
    return c * vx + s * vy, (-s * vx + c * vy) / lookahead


@numba.njit(cache=True)
def wheel_speeds(
    theta: float, vx: float, vy: float, lookahead: float, wheel_base: float
) -> tuple[float, float]:
    """(right, left) wheel speeds v ± ωb/2."""
    return wheel_speeds_cs(math.cos(theta), math.sin(theta), vx, vy, lookahead, wheel_base)


@numba.njit(cache=True)
def wheel_speeds_cs(
    c: float, s: float, vx: float, vy: float, lookahead: float, wheel_base: float
) -> tuple[float, float]:
    """:func:`wheel_speeds` at the heading whose cosine and sine are (c, s) (a caller that has
    them need not evaluate them again)."""
    v, omega = unicycle_rates_cs(c, s, vx, vy, lookahead)
    return v + 0.5 * wheel_base * omega, v - 0.5 * wheel_base * omega


@numba.njit(cache=True)
def wheel_accelerations(
    theta: float, vx: float, vy: float, ux: float, uy: float, lookahead: float, wheel_base: float
) -> tuple[float, float]:
    """(right, left) wheel accelerations a ± αb/2 that make p̈ = u (the feedback law)."""
    return wheel_accelerations_cs(
        math.cos(theta), math.sin(theta), vx, vy, ux, uy, lookahead, wheel_base
    )


@numba.njit(cache=True)
def wheel_accelerations_cs(
    c: float,
    s: float,
    vx: float,
    vy: float,
    ux: float,
    uy: float,
    lookahead: float,
    wheel_base: float,
) -> tuple[float, float]:
    """:func:`wheel_accelerations` at the heading whose cosine and sine are (c, s)."""
    v, omega = unicycle_rates_cs(c, s, vx, vy, lookahead)
    a = c * ux + s * uy + lookahead * omega * omega
    alpha = (-s * ux + c * uy - v * omega) / lookahead
    return a + 0.5 * wheel_base * alpha, a - 0.5 * wheel_base * alpha


@numba.njit(cache=True)
def _motors(z: np.ndarray, u: np.ndarray, params: np.ndarray) -> tuple[float, float, float, float]:
    """The wheel accelerations the feedback law asks for and what the motors give: each
    saturated at its limit and cut when it would push the wheel past its top speed."""
    lookahead, wheel_base, v_max, a_max = params[0], params[1], params[2], params[3]
    theta = z[4]
    v, omega = unicycle_rates(theta, z[1], z[3], lookahead)
    want_r, want_l = wheel_accelerations(theta, z[1], z[3], u[0], u[1], lookahead, wheel_base)
    a_r = min(max(want_r, -a_max), a_max)
    a_l = min(max(want_l, -a_max), a_max)
    v_r, v_l = v + 0.5 * wheel_base * omega, v - 0.5 * wheel_base * omega
    if (v_r >= v_max and a_r > 0.0) or (v_r <= -v_max and a_r < 0.0):
        a_r = 0.0
    if (v_l >= v_max and a_l > 0.0) or (v_l <= -v_max and a_l < 0.0):
        a_l = 0.0
    return want_r, want_l, a_r, a_l


@numba.njit(cache=True)
def diffdrive_dynamics(z: np.ndarray, u: np.ndarray, params: np.ndarray) -> np.ndarray:
    """ż of the robot when the regulator asks for p̈ = u: the feedback law, the motors
    (:func:`_motors`), then the unicycle. params = [ℓ, b, wheel speed limit, wheel
    acceleration limit], then (entries 4, 5) an external planar acceleration of the output
    point, world frame, when it carries one (a slope or a wheel's friction: the decoupling
    matrix is invertible, so any error of the wheels' accelerations is one)."""
    out = np.empty(5)
    _diffdrive_dynamics_into(z, u, params, out)
    return out


@numba.njit(cache=True, inline="always")
def _diffdrive_dynamics_into(
    z: np.ndarray, u: np.ndarray, params: np.ndarray, out: np.ndarray
) -> float:
    """:func:`diffdrive_dynamics` written into ``out[:5]``; returns how much the motors cut
    the wheel accelerations the feedback law asks for [m/s²] (0 when p̈ = u holds; the same
    :func:`_motors` call): the simulator's independent check of the wheel limits."""
    lookahead, wheel_base = params[0], params[1]
    theta = z[4]
    c, s = math.cos(theta), math.sin(theta)
    v, omega = unicycle_rates(theta, z[1], z[3], lookahead)
    want_r, want_l, a_r, a_l = _motors(z, u, params)
    a = 0.5 * (a_r + a_l)
    alpha = (a_r - a_l) / wheel_base
    along = a - lookahead * omega * omega
    across = v * omega + lookahead * alpha
    out[0] = z[1]
    out[1] = c * along - s * across
    out[2] = z[3]
    out[3] = s * along + c * across
    out[4] = omega
    if params.shape[0] > 5:
        out[1] += params[5]
        out[3] += params[6]
    return max(abs(want_r - a_r), abs(want_l - a_l))


@numba.njit(cache=True, inline="always")
def _regulated_into(
    params: np.ndarray,
    z: np.ndarray,
    g: np.ndarray,
    K: np.ndarray,
    F: np.ndarray,
    held: bool,
    u_held: np.ndarray,
    lagged: np.ndarray,
    kx: np.ndarray,
    fg: np.ndarray,
    u: np.ndarray,
    out: np.ndarray,
) -> float:
    """ż under the law (5) or a held input, into ``out``, and the wheels' clipping; with an
    actuator lag (params[4] = τ > 0) the feedback law gets the lagged command ``lagged`` (its
    value at this node) and ȧ = (u − a)/τ. ``kx``, ``fg``, ``u`` are work space for the
    input."""
    if held:
        u[:] = u_held
    else:
        regulator_law_into(K, F, z[:4], g, kx, fg, u)
    tau = params[4]
    if tau > 0.0:
        clipping = _diffdrive_dynamics_into(z, lagged, params, out)
        out[5] = (u[0] - lagged[0]) / tau
        out[6] = (u[1] - lagged[1]) / tau
        return clipping
    return _diffdrive_dynamics_into(z, u, params, out)


@numba.njit(cache=True)
def diffdrive_period(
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
    :func:`safetrack.plant.omni.omni_period`, its stage loop and work arrays too); the outputs
    at the sub-step ends are [p, θ, c]: the heading too (the simulator checks the whole body)
    and c, the most the motors cut a wheel's acceleration at the sub-step's four RK4
    evaluations."""
    offset = g - g_bar
    m = C.shape[0]
    outputs = np.empty((substeps, m + 2))
    tau = params[4]
    exact = held and tau > 0.0  # a held input: the lag in closed form at the nodes
    start = x.copy()
    x = x.copy()
    nx = x.shape[0]
    a0 = am = a1 = np.zeros(nx - 5)
    slopes = np.empty((4, nx))  # k₁ … k₄
    node = np.empty(nx)
    mg = g.shape[0]
    g_node = np.empty(mg)
    kx, fg, u = np.empty(K.shape[0]), np.empty(K.shape[0]), np.empty(K.shape[0])
    position = np.empty(4)
    # The stage loop is omni_period's, written out again: shared as inlined helpers
    # (plant.base) it ran 25–40 % slower (omni 7.7–8.4 against 6.0 µs a period, diff-drive
    # 5.4–6.2 against 3.9 µs, measured side by side in session 16).
    reach = (0.0, 0.5 * h, 0.5 * h, h)  # the nodes x + c·h·k, as omni_period
    sixth = h / 6.0
    for i in range(substeps):
        if exact:
            a0, am, a1 = lag_nodes(start, 5, u_held, math.inf, tau, i * h, h)
        clipping = 0.0
        for stage in range(4):
            if stage == 0:
                node[:] = x
            else:
                c = reach[stage]
                for j in range(nx):
                    node[j] = x[j] + c * slopes[stage - 1, j]
            d = decay[2 * i + (stage + 1) // 2]
            for j in range(mg):
                g_node[j] = g_bar[j] + offset[j] * d
            lagged = (a0 if stage == 0 else a1 if stage == 3 else am) if exact else node[5:]
            cut = _regulated_into(
                params, node, g_node, K, F, held, u_held, lagged, kx, fg, u, slopes[stage]
            )
            clipping = cut if stage == 0 else max(clipping, cut)
        for j in range(nx):
            x[j] = x[j] + sixth * (
                slopes[0, j] + 2.0 * slopes[1, j] + 2.0 * slopes[2, j] + slopes[3, j]
            )
        if exact:
            x[5:] = a1
        position[:] = x[:4]
        np.dot(C, position, outputs[i, :m])
        outputs[i, m] = x[4]
        outputs[i, m + 1] = clipping
    return x, g_bar + offset * decay[2 * substeps], outputs


@dataclass(frozen=True, eq=False)
class DiffDrivePlant:
    """The differential-drive robot driven through the feedback law at its look-ahead point.

    Its planar limits for layers: the look-ahead point moves at most at the wheel speed limit
    (ℓ ≤ b/2 keeps |ṗ|² = v² + ℓ²ω² inside it) and accelerates straight at most at the wheel
    acceleration limit; the wheel limits themselves are in :attr:`params` for layers that
    check them (the moving governor).
    """

    params: DiffDriveParams = field(default_factory=DiffDriveParams)
    model: LTISystem = field(default_factory=diffdrive_lti_system)
    input_limit: float = math.inf
    #: An external planar acceleration of the output point the certificate absorbs [m/s²]
    #: (docs/diffdrive.md, disturbance), and the one the simulator applies if it differs.
    disturbance: float = 0.0
    applied_disturbance: float | None = None
    #: τ [s] of a first-order lag τȧ = u − a between the command u and the command a the
    #: feedback law turns into wheel accelerations; the state then carries a after z. 0: none.
    actuator_time_constant: float = 0.0

    def __post_init__(self) -> None:
        check_disturbance(self.disturbance, self.applied_disturbance)
        check_actuator_time_constant(self.actuator_time_constant)
        body = self.params.body
        if body.lookahead > 0.5 * self.params.wheel_base:
            raise InvalidParameterError(
                "robot.body_length",
                f"puts the output point {body.lookahead:.3g} m ahead of the axle, beyond half "
                f"the wheel base ({0.5 * self.params.wheel_base:g} m)",
                self.params.body_length,
                "use more body_discs or a wider wheel_base",
            )

    @property
    def pushed_by(self) -> float:
        """The bound of the external acceleration the simulator applies."""
        return self.disturbance if self.applied_disturbance is None else self.applied_disturbance

    @property
    def speed_limit(self) -> float:
        return self.params.max_wheel_speed

    @property
    def acceleration_limit(self) -> float:
        return self.params.max_wheel_acceleration

    @property
    def body(self) -> DiffDriveBody:
        return self.params.body

    @property
    def diffdrive_params(self) -> DiffDriveParams:
        """What layers that certify the whole body need (:class:`LayerContext.diffdrive`)."""
        return self.params

    @cached_property
    def maps(self) -> OutputMaps:
        return output_maps(self.model, 2)

    def state_from_pose(self, x: float, y: float, theta: float) -> np.ndarray:
        """z at rest for the axle centre (x, y) and heading θ."""
        ell = self.body.lookahead
        return np.array([x + ell * math.cos(theta), 0.0, y + ell * math.sin(theta), 0.0, theta])

    def model_state(self, z: np.ndarray) -> np.ndarray:
        """The LTI model's state x̄ = z[:4]."""
        return z[:4]

    def initial_state(self, z: np.ndarray) -> np.ndarray:
        """The simulated state for z: the actuators (if lagged) at rest."""
        return with_actuators_at_rest(z, 5, 2, self.actuator_time_constant)

    def heading(self, z: np.ndarray) -> float:
        """θ of the simulated state z."""
        return float(z[HEADING])

    def estimated_state(self, z: np.ndarray, error: np.ndarray) -> np.ndarray:
        """z as a pose estimate off by ``error`` = (Δx, Δy, Δθ) of the axle's pose shows it:
        the output point at ĉ + ℓ·h(θ̂), so off by up to ε_p + 2ℓ·sin(ε_θ/2); the velocity
        ṗ (world frame, from odometry) exact."""
        ell = self.body.lookahead
        theta = float(z[HEADING])
        seen = np.array(z, dtype=float)
        turned = theta + float(error[2])
        seen[0] += float(error[0]) + ell * (math.cos(turned) - math.cos(theta))
        seen[2] += float(error[1]) + ell * (math.sin(turned) - math.sin(theta))
        seen[HEADING] = turned
        return seen

    def poses(self, states: np.ndarray) -> np.ndarray:
        """The axle's pose (x, y, θ) of each state z (rows)."""
        z = np.asarray(states, dtype=float)
        ell = self.body.lookahead
        theta = z[:, HEADING]
        return np.column_stack(
            [z[:, 0] - ell * np.cos(theta), z[:, 2] - ell * np.sin(theta), theta]
        )

    def _params(self) -> np.ndarray:
        p = self.params
        return np.array(
            [
                self.body.lookahead,
                p.wheel_base,
                p.max_wheel_speed,
                p.max_wheel_acceleration,
                self.actuator_time_constant,
            ]
        )

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        z, u = np.asarray(state, dtype=float), np.asarray(u, dtype=float)
        tau = self.actuator_time_constant
        if tau > 0.0:
            lag = (u - z[5:7]) / tau
            return np.concatenate([diffdrive_dynamics(z[:5], z[5:7].copy(), self._params()), lag])
        return diffdrive_dynamics(z, u, self._params())

    def compiled_period(self) -> CompiledPeriod:
        return diffdrive_period, self._params()
