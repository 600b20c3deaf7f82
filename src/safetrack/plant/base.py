"""The plant interface (dynamics, input limits, output maps) and the plain LTI plant of eq. (1).

A plant is only its dynamics: the regulator (:mod:`safetrack.regulator`) and the period
integrators (:mod:`safetrack.plant.integrators`) are separate blocks that the simulator wires.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numba
import numpy as np

from safetrack.errors import InvalidParameterError, check_nonnegative
from safetrack.regulator.system import LTISystem

#: A compiled plant: its RK4 period function (see :func:`safetrack.plant.omni.omni_period`)
#: and its parameter vector.
CompiledPeriod = tuple[Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]], np.ndarray]


@dataclass(frozen=True, eq=False)
class OutputMaps:
    """Linear maps from the state of the LTI model (1) to the constrained coordinates P₁y of
    Remark 2: position p = Pₚx, velocity ṗ = Pᵥx, acceleration p̈ = Aₐx + Bₐu.

    Safety layers use these instead of state indices; built by :func:`output_maps`.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration_state: np.ndarray
    acceleration_input: np.ndarray

    @property
    def n_constrained(self) -> int:
        return int(self.position.shape[0])


def output_maps(model: LTISystem, n_constrained: int) -> OutputMaps:
    """The maps of :class:`OutputMaps` from (A, B, C): Pₚ = P₁C, Pᵥ = P₁CA (needs P₁CB = 0, i.e.
    relative degree >= 2, so that the velocity is a function of the state), Aₐ = P₁CA², Bₐ = P₁CAB.
    """
    m = model.n_outputs
    if not (isinstance(n_constrained, int) and 1 <= n_constrained <= m):
        raise InvalidParameterError(
            "robot.n_constrained",
            f"must be a whole number in [1, {m}] (the outputs the obstacles constrain)",
            n_constrained,
            "order the outputs so that the first ones are the position",
        )
    C1 = model.C[:n_constrained]
    if not np.allclose(C1 @ model.B, 0.0):
        raise InvalidParameterError(
            "robot.C",
            "the constrained outputs must have relative degree >= 2 (P₁CB = 0)",
            None,
            "choose position outputs of a second-order model",
        )
    maps = OutputMaps(C1.copy(), C1 @ model.A, C1 @ model.A @ model.A, C1 @ model.A @ model.B)
    for arr in (maps.position, maps.velocity, maps.acceleration_state, maps.acceleration_input):
        arr.setflags(write=False)
    return maps


class Plant(Protocol):
    """A physical system driven by the virtual input u of the LTI model (1) it presents.

    ``derivative(state, u)`` is the true state derivative when the regulator asks for u: the
    plant saturates u at ±``input_limit`` (each component) and, for a feedback-linearised plant,
    passes it through its linearising input. ``maps`` gives the constrained coordinates'
    position, velocity and acceleration. ``compiled_period`` is the plant's compiled RK4
    control period and its parameters (or None: integrate ``derivative`` in Python).
    """

    model: LTISystem
    input_limit: float
    #: Limits on ‖ṗ‖ [m/s] and ‖p̈‖ [m/s²] of the constrained position (inf: none).
    speed_limit: float
    acceleration_limit: float

    @property
    def maps(self) -> OutputMaps: ...

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def compiled_period(self) -> CompiledPeriod | None: ...

    def model_state(self, state: np.ndarray) -> np.ndarray:
        """The LTI model's state x of the plant's state (the same array when they agree)."""
        ...


def _check_limit(field: str, value: float, example: str) -> None:
    """A limit is a positive number (inf: no limit)."""
    if not (isinstance(value, (int, float)) and value > 0 and not math.isnan(value)):
        raise InvalidParameterError(
            field, "must be > 0 (or left out for no limit)", value, f"e.g. {example}"
        )


def check_input_limit(value: float) -> None:
    """The input limit is a positive number (inf: no limit)."""
    _check_limit("robot.input_limit", value, "4.0")


def check_motion_limits(speed_limit: float, acceleration_limit: float) -> None:
    """The speed and acceleration limits are positive numbers (inf: no limit)."""
    _check_limit("robot.max_speed", speed_limit, "2.0")
    _check_limit("robot.max_acceleration", acceleration_limit, "4.0")


def planar_limits(
    velocity: np.ndarray, acceleration: np.ndarray, speed_limit: float, acceleration_limit: float
) -> np.ndarray:
    """The robot's limits on a commanded acceleration a of its position (any dimension;
    modified in place, returned): ‖a‖ is scaled down to ``acceleration_limit`` (traction), and
    at ‖v‖ >= ``speed_limit`` the component of a along v is removed when it would speed the
    robot up (motor top speed), so ‖v‖ does not grow past the limit (integrated by RK4, the
    switch is seen at its nodes: the speed can overshoot by less than ``acceleration_limit`` ×
    the sub-step)."""
    norm2 = 0.0
    for i in range(acceleration.shape[0]):
        norm2 += acceleration[i] * acceleration[i]
    if norm2 > acceleration_limit * acceleration_limit:
        scale = acceleration_limit / math.sqrt(norm2)
        for i in range(acceleration.shape[0]):
            acceleration[i] *= scale
    speed2 = 0.0
    for i in range(velocity.shape[0]):
        speed2 += velocity[i] * velocity[i]
    if speed2 >= speed_limit * speed_limit:
        dot = 0.0
        for i in range(velocity.shape[0]):
            dot += acceleration[i] * velocity[i]
        along = dot / speed2
        if along > 0.0:
            for i in range(velocity.shape[0]):
                acceleration[i] -= along * velocity[i]
    return acceleration


#: :func:`planar_limits` compiled, for the plants' compiled periods.
planar_limits_jit = numba.njit(cache=True)(planar_limits)


@numba.njit(cache=True)
def lag_nodes(
    x: np.ndarray, start: int, u_held: np.ndarray, sat: float, tau: float, t: float, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A lagged command's exact values a(t), a(t + h/2), a(t + h) under a held input, from its
    value x[start:] at the period's start: a = sat(u) + (a₀ − sat(u))e^{−t/τ} (the RK4 nodes
    then see no error of the linear lag itself)."""
    a0 = x[start:]
    target = np.empty(a0.shape[0])
    for i in range(a0.shape[0]):
        target[i] = min(max(u_held[i], -sat), sat)
    return (
        target + (a0 - target) * math.exp(-t / tau),
        target + (a0 - target) * math.exp(-(t + 0.5 * h) / tau),
        target + (a0 - target) * math.exp(-(t + h) / tau),
    )


def check_actuator_time_constant(value: float) -> None:
    """An actuator lag's time constant is a finite number >= 0 [s]."""
    check_nonnegative("robot.actuator_time_constant", value, "s", "e.g. 0.02 (or 0: no lag)")


def with_actuators_at_rest(
    state: np.ndarray, size: int, inputs: int, time_constant: float
) -> np.ndarray:
    """A state of ``size`` entries followed by ``inputs`` zeros (a lagged actuator's command at
    rest) when ``time_constant`` > 0; any other state as it is."""
    state = np.asarray(state, dtype=float)
    if time_constant > 0.0 and state.shape == (size,):
        return np.concatenate([state, np.zeros(inputs)])
    return state


def check_disturbance(disturbance: float, applied: float | None) -> None:
    """The push the certificate is told of and the one applied are finite numbers >= 0."""
    check_nonnegative("robot.disturbance", disturbance, "m/s²")
    if applied is not None:
        check_nonnegative("robot.applied_disturbance", applied, "m/s²")


@dataclass(frozen=True, eq=False)
class LinearPlant:
    """The LTI system (1) itself: ẋ = Ax + Bu with each uⱼ saturated at ±``input_limit``.

    ``exact``: integrate it exactly (matrix exponential) when nothing breaks linearity (no
    input limit, no held input); otherwise RK4.
    """

    model: LTISystem
    input_limit: float = math.inf
    n_constrained: int = 2
    exact: bool = True
    #: Limits on ‖ṗ‖ and ‖p̈‖ of the constrained position (inf: none), applied to the input as
    #: :func:`planar_limits` does for the omni robot (a quadrotor's
    #: top speed and thrust margin): for a model whose constrained outputs are a double
    #: integrator of the first inputs only (p̈ = u₁, as forest3d's).
    speed_limit: float = math.inf
    acceleration_limit: float = math.inf

    def __post_init__(self) -> None:
        check_input_limit(self.input_limit)
        check_motion_limits(self.speed_limit, self.acceleration_limit)
        if math.isfinite(self.speed_limit) or math.isfinite(self.acceleration_limit):
            maps = self.maps
            m1 = maps.n_constrained
            if np.any(maps.acceleration_state != 0.0) or not np.array_equal(
                maps.acceleration_input, np.eye(m1, self.model.n_inputs)
            ):
                key = (
                    "robot.max_speed"
                    if math.isfinite(self.speed_limit)
                    else "robot.max_acceleration"
                )
                raise InvalidParameterError(
                    key,
                    "speed and acceleration limits are modelled for a double integrator of "
                    "the constrained outputs (p̈ = the first inputs) only",
                    self.speed_limit if key == "robot.max_speed" else self.acceleration_limit,
                    "leave it out for this model, or use robot.input_limit",
                )

    @cached_property
    def maps(self) -> OutputMaps:
        return output_maps(self.model, self.n_constrained)

    @cached_property
    def linear_exact(self) -> bool:
        """Whether the exact matrix-exponential flow applies (no saturation to model)."""
        return (
            self.exact
            and math.isinf(self.input_limit)
            and math.isinf(self.speed_limit)
            and math.isinf(self.acceleration_limit)
        )

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        u = np.clip(u, -self.input_limit, self.input_limit)
        if math.isfinite(self.speed_limit) or math.isfinite(self.acceleration_limit):
            m1 = self.maps.n_constrained
            u = np.array(u, dtype=float)
            planar_limits(
                self.maps.velocity @ state, u[:m1], self.speed_limit, self.acceleration_limit
            )
        return self.model.A @ state + self.model.B @ u

    def model_state(self, state: np.ndarray) -> np.ndarray:
        return state

    def compiled_period(self) -> CompiledPeriod | None:
        """The compiled RK4 period when the constrained outputs carry limits (else None: the
        exact flow, or RK4 in Python for an input limit alone, as before)."""
        if math.isinf(self.speed_limit) and math.isinf(self.acceleration_limit):
            return None
        from safetrack.plant.linear_period import linear_params, linear_period

        params = linear_params(
            np.ascontiguousarray(self.model.A, dtype=float),
            np.ascontiguousarray(self.model.B, dtype=float),
            np.ascontiguousarray(self.maps.velocity, dtype=float),
            float(self.input_limit),
            float(self.speed_limit),
            float(self.acceleration_limit),
        )
        return linear_period, params
