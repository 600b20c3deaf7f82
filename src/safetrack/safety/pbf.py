"""The paper's reference governor as a safety layer (``pbf``): the PBF (10), the local safe zone
(14), the local projected goal (15) and the governor (12), with the sampled-data guard and the
carried distance certificate that make the sampled loop keep ΔE >= 0.

Its state is the distance certificate carried from sample to sample. With a lidar, one step —
distance from the scan, V (8), PBF, local projected goal, guard — is one compiled call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.governor import (
    GovernorParams,
    Status,
    _decision_kernel,
    carried_distance,
    path_arc_lengths,
)
from safetrack.governor.barrier import _lyapunov_single, constrained_coordinates
from safetrack.regulator.design import saturation_distance_cap
from safetrack.safety.base import LayerContext, Observation, SafetyCommand
from safetrack.safety.registry import register_layer
from safetrack.sensor.lidar import LidarDistanceSensor, scan_distance_kernel, scan_kernel_args

_STATUS = (Status.TRACKING, Status.HOLDING)


@register_layer
@dataclass(frozen=True)
class PbfGovernor(GovernorParams):
    """The paper's governor (§5): l, k_g of (14), (12); the sampled-data guard; the carried
    distance certificate; ``saturation_aware`` caps the distance at L√V_max so the regulator
    never reaches the robot's input, acceleration or speed limit
    (:func:`~safetrack.regulator.design.saturation_distance_cap`).
    """

    saturation_aware: bool = False
    name: ClassVar[str] = "pbf"
    #: ΔE = b(x; g) >= 0 (eq. 10) at every sample.
    invariants: ClassVar[tuple[str, ...]] = ("delta_e",)

    @property
    def governor_gain(self) -> float:
        return self.k_g

    def validate(self, context: LayerContext) -> None:
        """Refuse a loop this governor cannot certify (checked when a scenario is built)."""
        self.distance_cap_in(context)

    def distance_cap_in(self, context: LayerContext) -> float:
        """The distance cap in force: ``distance_cap``, and L√V_max when saturation-aware."""
        cap = self.distance_cap
        if self.saturation_aware:
            limits = (context.input_limit, context.acceleration_limit, context.speed_limit)
            if all(math.isinf(v) for v in limits):
                raise InvalidParameterError(
                    "safety.saturation_aware",
                    "needs an input, acceleration or speed limit on the robot",
                    None,
                    "set robot.input_limit, robot.max_acceleration or robot.max_speed",
                )
            maps = context.maps
            acceleration = maps.acceleration_state + maps.acceleration_input @ context.design.K
            cap = min(
                cap,
                saturation_distance_cap(
                    context.design,
                    context.input_limit,
                    acceleration,
                    context.acceleration_limit,
                    maps.velocity,
                    context.speed_limit,
                ),
            )
        return cap

    def begin(self, context: LayerContext) -> PbfRun:
        return PbfRun(self, context)


class PbfRun:
    """One run of the governor: its carried certificate and the path's arc lengths."""

    def __init__(self, params: PbfGovernor, context: LayerContext) -> None:
        self.params = params
        self.context = context
        self.design = d = context.design
        self.m1 = context.maps.n_constrained
        self._constants = np.array(
            [
                d.lipschitz,
                d.x_gain,
                params.l,
                params.k_g,
                context.dt,
                float(params.sampled_data_guard),
                float(params.carry_distance),
                params.distance_cap_in(context),
            ]
        )
        # [has previous, previous distance, previous governor position…]: updated in place.
        self._memory = np.zeros(2 + self.m1)
        self._path: np.ndarray | None = None
        self._arc = np.zeros(0)
        sensor = context.sensor
        # A planar lidar: one step is one compiled call.
        compiled = isinstance(sensor, LidarDistanceSensor) and self.m1 == 2
        self._sensor: LidarDistanceSensor | None = sensor if compiled else None

    def _arc_lengths(self, path: np.ndarray) -> np.ndarray:
        """Arc lengths of the path in force, computed once per path."""
        if path is not self._path:
            self._path, self._arc = path, path_arc_lengths(path)
        return self._arc

    def step(self, observation: Observation) -> SafetyCommand:
        path = observation.path
        arc = self._arc_lengths(path)
        g = observation.g
        scan = observation.scan
        d = self.design
        if self._sensor is not None and scan is not None:
            out = _pbf_scan_step(
                *scan_kernel_args(scan),
                self._sensor.scan_constants(scan),
                observation.x,
                g,
                d.X,
                d.P,
                path,
                arc,
                self._constants,
                self._memory,
            )
        else:
            # Any other distance sensor (e.g. the exact distance of a known world).
            measured = self.context.sensor.distance(scan, constrained_coordinates(g, self.m1))
            out = _pbf_step(
                float(measured),
                observation.x,
                g,
                d.X,
                d.P,
                path,
                arc,
                self._constants,
                self._memory,
            )
        g_bar, sigma, delta_e, radius, code, distance, V = out
        return SafetyCommand(
            g_bar,
            status=_STATUS[code],
            record={
                "sigma": sigma,
                "delta_e": delta_e,
                "distance": distance,
                "lyapunov": V,
                "radius": radius,
            },
        )

    def report(self) -> dict[str, Any]:
        return {}


_carried_jit = numba.njit(cache=True)(carried_distance)


@numba.njit(cache=True)
def _pbf_step(
    measured: float,
    x: np.ndarray,
    g: np.ndarray,
    X: np.ndarray,
    P: np.ndarray,
    path: np.ndarray,
    arc: np.ndarray,
    constants: np.ndarray,
    memory: np.ndarray,
) -> tuple[np.ndarray, float, float, float, int, float, float]:
    """From a measured distance: the carried certificate, the cap, V (8), then the governor
    decision (PBF (10), zone (14), goal (15), guard) — the compiled functions of each module,
    composed. ``memory`` = [has previous, previous distance, previous position…], updated."""
    m1 = memory.shape[0] - 2
    position = g[:m1]
    distance = measured
    if constants[6] != 0.0 and memory[0] != 0.0:
        # np.dot as numpy's ``@`` (the same BLAS), so earlier runs are reproduced bit for bit.
        step = position - memory[2:]
        distance = _carried_jit(distance, memory[1], math.sqrt(np.dot(step, step)))
    distance = min(distance, constants[7])
    memory[0] = 1.0
    memory[1] = distance
    memory[2:] = position
    V = _lyapunov_single(x, g, X, P)
    g_bar, sigma, delta_e, radius, code = _decision_kernel(
        path,
        arc,
        g,
        distance,
        V,
        constants[0],
        constants[1],
        constants[2],
        constants[3],
        constants[4],
        constants[5] != 0.0,
    )
    return g_bar, sigma, delta_e, radius, code, distance, V


@numba.njit(cache=True)
def _pbf_scan_step(
    origin: np.ndarray,
    angles: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    range_max: float,
    full_circle: bool,
    sensor_constants: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    X: np.ndarray,
    P: np.ndarray,
    path: np.ndarray,
    arc: np.ndarray,
    constants: np.ndarray,
    memory: np.ndarray,
) -> tuple[np.ndarray, float, float, float, int, float, float]:
    """:func:`_pbf_step` with the distance measured from the scan in the same compiled call."""
    measured = scan_distance_kernel(
        origin, angles, dirs, ranges, valid, range_max, full_circle, g[:2], sensor_constants
    )
    return _pbf_step(measured, x, g, X, P, path, arc, constants, memory)
