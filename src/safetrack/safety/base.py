"""The safety-layer protocol: what a layer sees each control period and what it answers.

A layer is a frozen description (its parameters) whose :meth:`SafetyLayer.begin` makes the
per-run object holding its memory (Drake's System / Context split). Each period the simulator
(or a ROS node, or a Gymnasium environment) hands the run an :class:`Observation` and applies
the :class:`SafetyCommand` it returns.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.governor import Status
from safetrack.plant.base import OutputMaps
from safetrack.plant.diffdrive import DiffDriveParams
from safetrack.regulator.design import RegulatorDesign
from safetrack.sensor.distance import DistanceSensor
from safetrack.sensor.scan import LaserScan


class Observation(NamedTuple):
    """What a layer sees at sample ``step`` (time ``t``): the state x of the LTI model, its
    output y = Cx, the regulator's set point g (the governor state), the reference path r in
    force (N, m) and its goal, the scan (None for a known world) and the plant's state. A named
    tuple: one is made every control period."""

    t: float
    step: int
    x: np.ndarray
    y: np.ndarray
    g: np.ndarray
    path: np.ndarray
    goal: np.ndarray
    scan: LaserScan | None
    #: The plant's own state when it differs from the model's (the differential drive's
    #: heading rides along); None when the simulator was not given one.
    plant_state: np.ndarray | None = None
    #: The robot's measured heading [rad] (as the pose estimate has it), from the plant — its
    #: state's layout is the plant's own (a MuJoCo multibody's differs); None: not given.
    heading: float | None = None


class SafetyCommand(NamedTuple):
    """A layer's answer for one control period.

    ``g_bar``: the governor input ḡ, held over the period; the set point follows eq. (12).
    ``setpoint``: if given, the set point jumps to it now (layers that choose the set point
    directly pass it as ``g_bar`` too, so it stays put). ``u_held``: an input held over the
    period instead of the regulator (5) (a sampled controller). ``record``: values for the run
    record (the PBF terms ``sigma, delta_e, distance, lyapunov, radius`` or layer-specific keys).

    A named tuple: one is made every control period, and it is the cheapest immutable record.
    """

    g_bar: np.ndarray
    setpoint: np.ndarray | None = None
    u_held: np.ndarray | None = None
    status: Status = Status.TRACKING
    record: Mapping[str, float] = MappingProxyType({})


@dataclass(frozen=True, eq=False)
class LayerContext:
    """What a layer may know of the loop it runs in, given once at :meth:`SafetyLayer.begin`:
    the regulator design (K, X, U, P, L), the plant's output maps and input limit, the distance
    estimator, the control period, the robot's footprint radius, its limits on the speed and
    acceleration of the constrained position (norms; inf: none), the loop's control delay
    [periods] and, for a differential drive, its body and wheels."""

    design: RegulatorDesign
    maps: OutputMaps
    input_limit: float
    sensor: DistanceSensor
    dt: float
    footprint_radius: float = 0.0
    speed_limit: float = math.inf
    acceleration_limit: float = math.inf
    control_delay_steps: int = 0
    #: The differential drive's geometry and wheel limits (None for other robots): layers that
    #: know it certify the whole body (docs/diffdrive.md).
    diffdrive: DiffDriveParams | None = None
    #: The model mismatch the certificate must absorb: an external planar acceleration
    #: ‖w‖ <= ``disturbance`` [m/s²] and a true input gain in ``input_gain`` [γ_min, γ_max].
    disturbance: float = 0.0
    input_gain: tuple[float, float] = (1.0, 1.0)
    #: The time [s] from a sample to the application of the input computed there.
    control_delay: float = 0.0
    #: The bounds of the pose estimate's position [m] and heading [rad] errors.
    position_error: float = 0.0
    heading_error: float = 0.0
    #: The obstacles' speed bound v̄_o [m/s] (0: a static world; docs/moving_obstacles.md).
    obstacle_speed: float = 0.0
    #: τ [s] of the actuators' first-order lag τȧ = u − a (0: the robot gets u at once).
    actuator_time_constant: float = 0.0


class SafetyRun(Protocol):
    """One run of a layer: its state between periods."""

    def step(self, observation: Observation) -> SafetyCommand: ...

    def report(self) -> dict[str, Any]: ...


class SafetyLayer(Protocol):
    """A safety layer: frozen parameters, a registered ``name``, the rate k_g at which the
    set point follows ḡ (eq. 12; irrelevant for layers that set it directly), and the record
    keys of the ``invariants`` its guarantee rests on (each must be >= 0 at every sample; the
    simulator checks them and the audit counts violations)."""

    name: ClassVar[str]
    invariants: ClassVar[tuple[str, ...]]

    @property
    def governor_gain(self) -> float: ...

    def validate(self, context: LayerContext) -> None:
        """Raise :class:`~safetrack.errors.InvalidParameterError` if the layer cannot run in
        this loop (called when a scenario is built, before any run)."""
        ...

    def begin(self, context: LayerContext) -> SafetyRun: ...


class SetsSetpoint:
    """Mixin for layers that choose the regulator's set point directly (they pass it as both
    ``setpoint`` and ``g_bar``), so the set-point flow's rate does not matter. They certify
    nothing by default (no invariants)."""

    invariants: ClassVar[tuple[str, ...]] = ()

    @property
    def governor_gain(self) -> float:
        return 1.0

    def validate(self, context: LayerContext) -> None:
        """These layers run in any loop the builder accepts."""


def check_finite(layer: object, keys: tuple[str, ...], strictly_positive: bool) -> None:
    """Each parameter in ``keys`` is a finite number > 0 (or >= 0)."""
    for key in keys:
        value = getattr(layer, key)
        ok = isinstance(value, (int, float)) and math.isfinite(value)
        ok = ok and (value > 0 if strictly_positive else value >= 0)
        if not ok:
            bound = "> 0" if strictly_positive else ">= 0"
            raise InvalidParameterError(key, f"must be a finite number {bound}", value, "")
