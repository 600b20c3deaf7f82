"""The moving governor as a safety layer (``moving-governor``; beyond the paper).

The governor has its own velocity: (g, ġ) is a double integrator whose acceleration the layer
chooses each period; the regulator is fed its moving equilibrium
(:func:`~safetrack.regulator.design.moving_equilibrium`), so a robot that moves with the
governor has no error and V stays 0 at any speed. Safety comes from a stopping argument
(:mod:`safetrack.governor.moving`, docs/moving_governor.md): every sample the layer commits to a
trajectory that ends at rest and that the current measurement certifies free; when no new
motion can be certified it follows the last committed one, which an earlier measurement
certified. The input is held over each period (a sampled controller) and stays inside the
robot's limits, so the plant's saturation never acts.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.governor import Status, path_arc_lengths
from safetrack.governor.moving import (
    body_chains,
    braking_acceleration,
    chain_slack,
    chain_times,
    heading_rk4_step,
    moved_obstacle_distances,
    stopping_trajectory,
    tracking_acceleration,
)
from safetrack.plant.base import OutputMaps
from safetrack.plant.diffdrive import HEADING, wheel_accelerations, wheel_speeds
from safetrack.plant.integrators import delay_split, period_inputs, sent_input
from safetrack.regulator.design import (
    DisturbanceTube,
    FreeResponse,
    MovingEquilibrium,
    RegulatorDesign,
    SampledErrorBounds,
    disturbance_tube,
    free_response,
    moving_equilibrium,
    sampled_error_bounds,
    zero_order_hold,
)
from safetrack.safety import moving_step as ms
from safetrack.safety.base import (
    LayerContext,
    Observation,
    SafetyCommand,
    SetsSetpoint,
    check_finite,
)
from safetrack.safety.moving_step import compiled_step, polygon_search
from safetrack.safety.registry import register_layer
from safetrack.sensor.lidar import (
    LidarDistanceSensor,
    ScanPolygons,
    scan_kernel_args,
    scan_polygons,
)
from safetrack.sensor.tracking import MoverTracker, TrackerParams, evasive_velocity

#: Fractions of the wanted speed tried in turn; 0 brakes as hard as the budget allows.
SPEED_FACTORS = (1.0, 0.7, 0.5, 0.35, 0.25, 0.15, 0.08, 0.0)
_SPEED_FACTOR_ARRAY = np.array(SPEED_FACTORS)  # as the compiled search takes them
_SPEED_FACTOR_ARRAY.setflags(write=False)
#: Wheel checks per control period along a differential drive's committed trajectory: at
#: 16 (0.6 ms apart at dt = 0.01 s) a wheel acceleration can drift between checks by jerk ×
#: 0.3 ms, about 0.05 m/s² at the 150 m/s³ a tight turn at speed reaches, inside the 2 % (0.08
#: m/s²) margin of the check (docs/diffdrive.md).
_WHEEL_CHECKS_PER_PERIOD = 16
#: How far below zero [fraction of the wheel speed limit] a differential drive's predicted
#: forward speed h(θ̂)·ġ may round before the motion counts as backing up: turning in place
#: makes it 0 exactly in exact arithmetic, a few ε·v̄ in floating point; 10⁻⁹ is far above
#: that and far below any motion (2 nm/s at 2 m/s).
_FORWARD_SLACK = 1e-9


def _writable(array: np.ndarray) -> np.ndarray:
    """``array`` itself when it is writable, else a copy (one signature of a kernel)."""
    return array if array.flags.writeable else array.copy()


#: No scan polygons (ScanPolygons.arrays' types, none counted): the compiled step then builds
#: the newest scan's.
_NO_POLYGONS = (
    np.zeros((0, 0)),
    np.zeros((0, 0)),
    np.zeros(0, dtype=np.int64),
    np.zeros(0),
    np.zeros((0, 2)),
    np.zeros(0),
    np.zeros((0, 0)),
    np.zeros((0, 4)),
    np.zeros(1, dtype=np.int64),
)
#: Tracks slower than this [m/s] are left to the map (static, or nearly).
_TRACKED_SPEED = 0.3


@register_layer
@dataclass(frozen=True)
class MovingGovernor(SetsSetpoint):
    """Parameters: braking ``deceleration`` [m/s²] (default ¾ of robot.max_acceleration, or of
    what the robust tube leaves of it; the rest is the regulator's headroom), the governor's
    ``max_speed`` (default robot.max_speed),
    the carrot ``lookahead`` [m] plus ``lookahead_time`` × speed, the chain's ``spacing`` [m]
    and ``period_samples``, the rate ``free_gain`` [1/s] at which outputs that obstacles do not
    constrain (the heading) follow the path, and ``stopping`` (False drops the braking from the
    certificate: an ablation that is not safe).

    Liveness, not safety: closer than ``comfort_distance`` [m] of certified clearance the wanted
    velocity is pushed up the clearance's gradient at ``repulsion_gain`` [1/s] per metre, and a
    new motion must keep a chain slack of ``keep_margin`` [m] (or half the current clearance,
    if less), so that the governor does not creep into a corner it cannot leave (at zero
    clearance no chain can start). Among movers the comfort distance is at least
    ``mover_comfort_time`` × the obstacles' speed bound: the governor steps out of a mover's
    way while a certified motion still exists. Among movers the layer also tracks the scan's
    compact clusters (:mod:`safetrack.sensor.tracking`) and, at every new scan, wants the
    velocity of :func:`~safetrack.sensor.tracking.evasive_velocity` over ``evasion_horizon``
    [s] (0: never) with ``evasion_margin`` [m] beyond the footprint and each mover's radius —
    the wanted one unless going on so would leave the robot in a tracked mover's way; the
    certificate still decides every motion (docs/moving_obstacles.md, "Liveness").

    ``compiled`` (default True) runs the step of the omni robot in a static world with a lidar
    as one compiled call, and the candidate search of the others compiled where it can be;
    False runs the Python reference — the same trajectories bit for bit, only slower."""

    deceleration: float | None = None
    max_speed: float | None = None
    lookahead: float = 0.6
    lookahead_time: float = 0.4
    spacing: float = 0.05
    period_samples: int = 2
    free_gain: float = 2.0
    comfort_distance: float = 0.15
    mover_comfort_time: float = 1.0
    repulsion_gain: float = 4.0
    keep_margin: float = 0.02
    evasion_horizon: float = 1.5
    evasion_margin: float = 0.2
    stopping: bool = True
    scan_memory: int | None = None
    memory_spacing: float = 0.25
    compiled: bool = True
    name: ClassVar[str] = "moving-governor"
    #: It certifies a differential drive's whole body, not only its output point.
    certifies_body: ClassVar[bool] = True
    #: Its error bound becomes a robust tube under a bounded disturbance and input-gain error.
    absorbs_mismatch: ClassVar[bool] = True
    #: It decides for the state predicted over robot.control_delay from the inputs in flight.
    predicts_delay: ClassVar[bool] = True
    #: It certifies a robot whose actuators lag (robot.actuator_time_constant) through the
    #: lead state x̃ = x + τẋ (docs/moving_governor.md, actuator lag).
    absorbs_lag: ClassVar[bool] = True
    #: Its chains lose what movers at world.max_obstacle_speed can close by the time the
    #: governor gets there: passive safety (docs/moving_obstacles.md).
    handles_movers: ClassVar[bool] = True
    #: Its planner answers being stuck (no progress on a passable path) by marking the gap
    #: blocked and replanning (liveness; planner.stuck_time).
    unsticks: ClassVar[bool] = True
    #: The committed stopping trajectory is certified (chain slack, ``delta_e``), the held input
    #: and the robot's speed are inside the limits, and V has not grown (docs/moving_governor.md).
    invariants: ClassVar[tuple[str, ...]] = (
        "delta_e",
        "input_margin",
        "speed_margin",
        "lyapunov_decrease",
    )

    def __post_init__(self) -> None:
        check_finite(
            self,
            (
                "lookahead",
                "lookahead_time",
                "comfort_distance",
                "mover_comfort_time",
                "repulsion_gain",
                "keep_margin",
                "evasion_horizon",
                "evasion_margin",
            ),
            strictly_positive=False,
        )
        check_finite(self, ("spacing", "free_gain", "memory_spacing"), strictly_positive=True)
        if self.scan_memory is not None and not (
            isinstance(self.scan_memory, int) and self.scan_memory >= 0
        ):
            raise InvalidParameterError(
                "scan_memory", "must be a whole number >= 0", self.scan_memory, "e.g. 4"
            )
        for key in ("stopping", "compiled"):
            if not isinstance(getattr(self, key), bool):
                raise InvalidParameterError(key, "must be true or false", getattr(self, key), "")
        for key in ("deceleration", "max_speed"):
            if getattr(self, key) is not None:
                check_finite(self, (key,), strictly_positive=True)
        if not (isinstance(self.period_samples, int) and self.period_samples >= 1):
            raise InvalidParameterError(
                "period_samples", "must be a whole number >= 1", self.period_samples, "e.g. 2"
            )

    def planning_margin(self, context: LayerContext) -> float:
        """How far beyond the sensor's margins the certified motions keep the output from every
        obstacle once the error has settled: the robust tube's forced reach (the error bound
        r never falls below it) and an actuator lag's trail; 0 for an exact model and state.
        The planner makes cells that close to a hit impassable, so that the gaps it plans
        through are ones the certificate can clear (docs/moving_governor.md, "planning")."""
        speed, _, accel = self.limits_in(context)
        tube = robust_tube(context, accel)
        reach = 0.0 if tube is None else tube.position + tube.offset_position
        return reach + context.actuator_time_constant * speed

    def limits_in(self, context: LayerContext) -> tuple[float, float, float]:
        """(speed limit of the governor, braking deceleration, the robot's acceleration limit)."""
        speed = self.max_speed if self.max_speed is not None else context.speed_limit
        if not math.isfinite(speed):
            raise InvalidParameterError(
                "safety.max_speed",
                "the moving governor needs a finite top speed",
                speed,
                "set robot.max_speed (e.g. 2.0) or safety.max_speed",
            )
        speed = min(speed, context.speed_limit)
        # In the model's units (the layer sends u/c, c = gain_centre): no more than the robot has.
        accel = min(context.acceleration_limit, context.input_limit) * min(
            1.0, gain_centre(context)
        )
        if context.diffdrive is not None:
            # A differential drive's wheels turn ‖u‖ into up to k‖u‖ of wheel acceleration
            # (k = √(1 + (b/2ℓ)²), at rest, in the worst direction): the governor's planar
            # budget, and its braking, stay inside 98 % of the wheels' limit in any direction.
            dd = context.diffdrive
            k = math.hypot(1.0, 0.5 * dd.wheel_base / dd.body.lookahead)
            accel = min(accel, 0.98 * dd.max_wheel_acceleration / k)
        if not math.isfinite(accel):
            # Its input budget, braking and the tube's input bound are all shares of ā.
            raise InvalidParameterError(
                "robot.max_acceleration",
                "the moving governor needs the robot's acceleration limit (its input budget)",
                None,
                "set robot.max_acceleration (e.g. 4.0) or robot.input_limit",
            )
        if self.deceleration is None:
            decel = 0.75 * accel
            tube = robust_tube(context, accel)
            held = 0.0 if tube is None else tube.offset_input + tube.input
            if tube is not None and held < accel:
                # What the regulator may need to hold the robot on its governor comes first.
                # Half of the rest, so that the regulator's answer to the error it sees fits too.
                decel = min(decel, 0.5 * (accel - held))
        else:
            decel = self.deceleration
        if not decel < accel:
            raise InvalidParameterError(
                "safety.deceleration",
                f"must be below the robot's acceleration limit {accel:g} m/s² (the regulator "
                "needs headroom)",
                decel,
                f"e.g. {0.75 * accel:g}",
            )
        return speed, decel, accel

    def validate(self, context: LayerContext) -> None:
        """Refuse a loop this layer cannot certify (checked when a scenario is built)."""
        if context.control_delay_steps:
            raise InvalidParameterError(
                "simulation.control_delay_steps",
                "the moving governor's certificate assumes the input it computes is applied "
                "at once",
                context.control_delay_steps,
                "set it to 0, or use pbf",
            )
        if np.any(context.maps.acceleration_state != 0.0):
            raise InvalidParameterError(
                "safety.method",
                "the moving governor needs the position's acceleration to depend on u only",
                None,
                "use pbf for this system",
            )
        eq, _ = _design_terms(context.design, context.maps, context.dt)
        maps = context.maps
        m1 = maps.n_constrained
        n_out = context.design.system.n_outputs
        if not (
            eq.F_acceleration.shape == (n_out, n_out)
            and np.allclose(eq.F_acceleration, np.eye(n_out))
            and np.allclose(maps.acceleration_input, np.eye(m1, n_out))
        ):
            raise InvalidParameterError(
                "safety.method",
                "the moving governor needs the input to be the outputs' acceleration (ÿ = u)",
                None,
                "use pbf for this system",
            )
        speed, decel, accel = self.limits_in(context)
        tube = robust_tube(context, accel)
        if tube is not None:
            if context.diffdrive is not None and tuple(context.input_gain) != (1.0, 1.0):
                # (23)'s centripetal terms scale with the gain too: not in the tube yet.
                raise InvalidParameterError(
                    "robot.input_gain",
                    "the differential drive's certificate does not take an input-gain range yet",
                    list(context.input_gain),
                    "leave it [1, 1] for the diffdrive robot",
                )
            need = tube.offset_input + tube.input + decel
            if not need < accel:
                terms = tube_error_terms(context, accel)
                key, _ = max(terms, key=lambda term: term[1])
                parts = ", ".join(f"{k} {v:.3g}" for k, v in terms if v > 0)
                raise InvalidParameterError(
                    key,
                    f"the tube must absorb {tube.bound:.3g} m/s² of acceleration error ({parts}): "
                    f"the regulator may need {tube.offset_input + tube.input:.3g} m/s² to hold the "
                    f"robot on its governor, and braking {decel:g} m/s², {need:.3g} of the "
                    f"{accel:g} m/s² the robot has",
                    {
                        "robot.disturbance": context.disturbance,
                        "robot.input_gain": list(context.input_gain),
                        "localization.position_error": context.position_error,
                        "localization.heading_error": context.heading_error,
                    }[key],
                    f"narrow {key} (the largest term), lower the braking (safety.deceleration) "
                    "or stiffen the regulator",
                )
            if not tube.velocity < speed:
                raise InvalidParameterError(
                    "robot.disturbance",
                    "the error's tube leaves no speed inside robot.max_speed",
                    context.disturbance,
                    "narrow the bounds or stiffen the regulator (controller.K)",
                )
        if speed / (decel * context.dt) > 1e5:
            raise InvalidParameterError(
                "safety.deceleration",
                f"braking from {speed:g} m/s would take over 10⁵ control periods",
                decel,
                "raise it (e.g. ¾ of robot.max_acceleration)",
            )

    def start_radius(self, context: LayerContext) -> float:
        """The error radius r at rest at the start (e = 0 seen): what the robust tube, the
        pose estimate's offset and an actuator lag's trail leave; the start needs a certified
        distance above it."""
        speed, _, accel = self.limits_in(context)
        tube = robust_tube(context, accel)
        lag = context.actuator_time_constant * speed  # how far a lagged robot may trail
        if tube is None:
            return lag
        return tube.offset_position + tube.position + lag

    def begin(self, context: LayerContext) -> MovingGovernorRun:
        return MovingGovernorRun(self, context)


class _ByValue:
    """A design and its output maps, hashed and compared by their numbers: the terms below
    are pure functions of them, so the runs of one robot (an audit's, a campaign's, each
    building its own design) compute them once per process."""

    __slots__ = ("_key", "design", "maps")

    def __init__(self, design: RegulatorDesign, maps: OutputMaps) -> None:
        self.design, self.maps = design, maps
        s = design.system
        arrays = (s.A, s.B, s.C, design.K, design.X, design.U, design.P, design.Q)
        arrays += (maps.position, maps.velocity, maps.acceleration_state, maps.acceleration_input)
        numbers = tuple((a.shape, a.dtype.str, a.tobytes()) for a in map(np.asarray, arrays))
        self._key = (numbers, design.lipschitz, design.x_gain)

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _ByValue) and self._key == other._key


def _design_terms(
    design: RegulatorDesign, maps: OutputMaps, dt: float
) -> tuple[MovingEquilibrium, SampledErrorBounds]:
    """The design's moving equilibrium and sampled error bounds (200 matrix exponentials),
    computed once per design: validate() at build time and begin() for its run share them."""
    return _design_terms_of(_ByValue(design, maps), dt)


@functools.lru_cache(maxsize=16)
def _design_terms_of(robot: _ByValue, dt: float) -> tuple[MovingEquilibrium, SampledErrorBounds]:
    design, maps = robot.design, robot.maps
    return moving_equilibrium(design), sampled_error_bounds(
        design, maps.position, maps.velocity, dt
    )


@dataclass(frozen=True)
class DelayPredictor:
    """The model state ``control_delay`` = (n + φ)·dt after a sample, from the inputs in flight:
    each period holds the input of n + 1 samples before for its first φ·dt and that of n
    samples before for the rest (zero before the first input), as the simulator applies them.
    ``parts`` are the exact hold maps (Φ, Γ) of the lengths φ·dt and (1 − φ)·dt."""

    n: int
    phi: float
    parts: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]

    dt: float = 0.0

    def _schedule(self, sent: list[np.ndarray]) -> list[tuple[int, np.ndarray]]:
        """The inputs in flight in the order they act over the delay, each with its part
        (0: φ·dt, 1: (1 − φ)·dt)."""
        k = len(sent)  # the input about to be computed is number k
        width = self.parts[0][1].shape[1]
        out = []
        for j in range(k, k + self.n):
            out.extend(period_inputs(sent, j, self.n, self.phi, width))
        if self.phi > 0.0:
            # The delay ends φ·dt into period k + n, under the input of sample k − 1.
            out.append((0, sent_input(sent, k - 1, width)))
        return out

    def holds(self, sent: list[np.ndarray]) -> list[tuple[float, np.ndarray]]:
        """The inputs in flight as (length [s], input) in the order they act over the delay."""
        lengths = (self.phi * self.dt, (1.0 - self.phi) * self.dt)
        return [(lengths[part], u) for part, u in self._schedule(sent)]

    def predict(self, x: np.ndarray, sent: list[np.ndarray]) -> np.ndarray:
        for part, u in self._schedule(sent):
            Phi, Gamma = self.parts[part]
            x = Phi @ x + Gamma @ u
        return x

    def heading(
        self,
        theta: float,
        velocity: np.ndarray,
        sent: list[np.ndarray],
        lookahead: float,
        push: float,
        initial: float = 0.0,
        substeps: int = 16,
    ) -> tuple[float, float]:
        """The differential drive's heading after the delay, θ̇ = n(θ)·ṗ/ℓ along the velocity
        the inputs in flight give (p̈ = u), and a bound on its error when a push of up to
        ``push`` acts meanwhile: ṗ is then off by at most push·τ after τ, so by Grönwall
        |δ| <= (``initial`` + push·T²/(2ℓ))·e^{S/ℓ} over the delay T and the distance S, with
        ``initial`` the measured heading's error (docs/diffdrive.md)."""
        v = np.asarray(velocity, dtype=float)[:2].copy()
        total, travel = 0.0, 0.0
        for length, u in self.holds(sent):
            h = length / substeps
            for _ in range(substeps):
                end = v + h * u[:2]
                theta = heading_rk4_step(theta, v[0], v[1], end[0], end[1], h, lookahead)
                travel += h * max(math.hypot(v[0], v[1]), math.hypot(end[0], end[1]))
                v = end
            total += length
        error = (initial + push * total * total / (2.0 * lookahead)) * math.exp(travel / lookahead)
        return theta, min(error, math.pi)


def _delay_predictor(design: RegulatorDesign, dt: float, delay: float) -> DelayPredictor | None:
    if delay <= 0.0:
        return None
    n, phi = delay_split(delay, dt)
    parts = (
        zero_order_hold(design.system, phi * dt),
        zero_order_hold(design.system, (1.0 - phi) * dt),
    )
    return DelayPredictor(n, phi, parts, dt)


@dataclass(frozen=True)
class RobustTube(DisturbanceTube):
    """The moving governor's error bounds under a bounded planar acceleration error
    ‖f‖ <= ``bound`` = w̄ + max|γ − 1|·ā (docs/moving_governor.md, "robust tube"): at any time
    after sample k the position error is at most c_p·√V_k + ``position``, the velocity error
    c_v·√V_k + ``velocity``, the held input's error part κ·√V_k + ``input`` (free response
    from e_k plus the forced response of every later disturbance)."""

    #: The planar acceleration error's bound D the terms are scaled by.
    bound: float = 0.0


def robust_tube(context: LayerContext, accel: float) -> RobustTube | None:
    """The tube for the context's disturbance, input-gain range and pose error (None for an
    exact model and state). A position estimate off by ε acts on the true error as the force
    K₁·ε (the regulator answers the error it sees), and the error seen differs from the true
    one by ε: its free response is the tube's offset."""
    terms = dict(tube_error_terms(context, accel))
    bound = sum(terms.values())
    if bound <= 0.0:
        return None
    force = terms["localization.position_error"]
    point = point_error(context)
    return _tube_terms(
        context.design,
        context.maps,
        context.dt,
        float(bound),
        context.control_delay,
        point,
        force,
        context.actuator_time_constant,
    )


def gain_centre(context: LayerContext) -> float:
    """c = (γ_min + γ_max)/2: the layer sends u/c, so that the true gain relative to the model
    is γ/c ∈ [γ_min/c, γ_max/c], whose largest |γ/c − 1| = (γ_max − γ_min)/(γ_max + γ_min) is
    the least any scaling leaves (0.202 for [0.83, 1.25], against 0.25 unscaled); 1 exactly
    for an exact gain."""
    low, high = context.input_gain
    return 0.5 * (low + high)


def tube_error_terms(context: LayerContext, accel: float) -> list[tuple[str, float]]:
    """The planar acceleration error D the tube absorbs, term by term [m/s²], named by the key
    that sets each: the push, the input-gain range (relative to the gain's centre, which the
    layer divides out), the force K₁·ε of the position estimate's error (the regulator answers
    the error it sees), and the heading estimate's error (on the true, scaled input)."""
    low, high = context.input_gain
    centre = gain_centre(context)
    low, high = low / centre, high / centre
    gain = max(abs(low - 1.0), abs(high - 1.0))
    m1 = context.maps.n_constrained
    force = 0.0
    point = point_error(context)
    if point > 0:
        shift = context.maps.position.T  # a planar position error, in the state
        force = float(np.linalg.norm(context.design.K[:m1] @ shift, 2)) * point
    heading = 0.0
    if context.heading_error > 0:
        # The linearising input (23) turns u by the heading it believes: the true planar
        # acceleration is R(−ε_θ)·u, off by 2·sin(ε_θ/2)·‖u‖ (odometry's velocity taken exact).
        turn = 2.0 * math.sin(0.5 * context.heading_error)
        heading = turn * accel * max(high, 1.0)
        if context.diffdrive is not None:
            # The look-ahead feedback law's ℓω² and vω, from rates computed with the believed
            # heading: each off by up to 2·turn·‖ṗ‖²/ℓ, at right angles (docs/diffdrive.md).
            ell = context.diffdrive.body.lookahead
            heading += 2.0 * math.sqrt(2.0) * turn * context.speed_limit**2 / ell
    return [
        ("robot.disturbance", float(context.disturbance)),
        # (an exact gain costs nothing, also on a robot without an acceleration limit)
        ("robot.input_gain", gain * accel if gain > 0.0 else 0.0),
        ("localization.position_error", force),
        ("localization.heading_error", heading),
    ]


def point_error(context: LayerContext) -> float:
    """How far the estimate may put the constrained point: the position error, and for the
    differential drive's look-ahead point ℓ ahead of the axle also 2ℓ·sin(ε_θ/2)."""
    error = context.position_error
    if context.diffdrive is not None and context.heading_error > 0:
        error += 2.0 * context.diffdrive.body.lookahead * math.sin(0.5 * context.heading_error)
    return error


def _free_terms(design: RegulatorDesign, maps: OutputMaps, dt: float) -> FreeResponse:
    return _free_terms_of(_ByValue(design, maps), dt)


@functools.lru_cache(maxsize=16)
def _free_terms_of(robot: _ByValue, dt: float) -> FreeResponse:
    _, bounds = _design_terms_of(robot, dt)
    return free_response(robot.design, bounds, robot.maps.position, robot.maps.velocity, dt)


def _tube_terms(
    design: RegulatorDesign,
    maps: OutputMaps,
    dt: float,
    bound: float,
    delay: float,
    pose: float,
    force: float = 0.0,
    lag: float = 0.0,
) -> RobustTube:
    """The tube's terms for the bound D; the pose error's free response, and (``force``) the
    K₁·ε̃ it adds to every later input the layer holds (the error it sees includes ε̃). Under an
    actuator lag τ the model's errors enter the lead state x̃ = x + τẋ through (I + τA)·B, the
    force (an error of u itself) through B: each part is bounded through its own channel."""
    robot = _ByValue(design, maps)
    unit = _unit_tube(robot, dt, delay)
    model = unit if lag <= 0.0 else _unit_tube(robot, dt, delay, lag)
    rest = bound - force

    def part(name: str) -> float:
        return getattr(model, name) * rest + getattr(unit, name) * force

    return RobustTube(
        position=part("position"),
        velocity=part("velocity"),
        input=part("input"),
        offset_position=unit.offset_position * pose,
        offset_velocity=unit.offset_velocity * pose,
        offset_input=unit.offset_input * pose + force,
        bound=bound,
    )


@functools.lru_cache(maxsize=16)
def _unit_tube(robot: _ByValue, dt: float, delay: float, lag: float = 0.0) -> DisturbanceTube:
    """The tube per unit D (2 s of numerics for the realistic profile: once per robot); under
    an actuator lag τ for a push entering the lead state through (I + τA)·B."""
    design, maps = robot.design, robot.maps
    _, bounds = _design_terms_of(robot, dt)
    system = design.system
    channel = (np.eye(system.n_states) + lag * system.A) @ system.B @ maps.acceleration_input.T
    return disturbance_tube(design, bounds, maps.position, maps.velocity, channel, dt, delay)


class MovingGovernorRun:
    """One run: the governor (g, ġ), the committed stopping trajectory and its certificate."""

    def __init__(self, params: MovingGovernor, context: LayerContext) -> None:
        self.params = params
        self.context = context
        design, maps = context.design, context.maps
        self.m1 = maps.n_constrained
        self.speed, self.decel, self.accel = params.limits_in(context)
        eq, self.bounds = _design_terms(design, maps, context.dt)
        self.K, self.X = design.K, design.X
        self.Xv, self.Fa = eq.X_velocity, eq.F_acceleration
        self.CA = design.system.C @ design.system.A
        self.g: np.ndarray | None = None
        self.w = np.zeros(0)
        # The committed trajectory's chain: points, piece bounds, certified distances.
        self.cert: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._path: np.ndarray | None = None
        self._path_view = np.zeros((0, 0))
        self._arc = np.zeros(0)
        self.fallbacks = 0
        # A differential drive's rear discs (docs/diffdrive.md): their chains along the
        # committed trajectory, and the sample at which it was committed.
        self.diffdrive = context.diffdrive
        self.body = None if self.diffdrive is None else self.diffdrive.body
        self._rear = np.zeros(0) if self.body is None else self.body.rear_offsets
        self.body_cert: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None
        self._committed_step = 0
        # The step count and the last V (moving_step.remember_position, lyapunov_decrease).
        self._counters = np.array([0.0, math.nan])
        self._p_norm = float(np.linalg.eigvalsh(self.bounds.P)[-1])
        self.tube = robust_tube(context, self.accel)
        # The layer's inputs are in the model's units; it sends u/c (gain_centre), so the box
        # limit on what it sends is one of c·limit on u.
        centre = gain_centre(context)
        self._send_scale = 1.0 / centre
        self._box = context.input_limit * min(1.0, centre)
        self._sent_accel = self.accel / min(1.0, centre)
        self._free = None if self.tube is None else _free_terms(design, maps, context.dt)
        self._predictor = _delay_predictor(design, context.dt, context.control_delay)
        self._sent: list[np.ndarray] = []
        # An actuator lag τ: the layer's model of the lagged command a (exact: it knows what it
        # sent), the lead state's speed over the true one (‖v‖ <= ‖ṽ‖ + τ‖a‖) and how far the
        # true position lags the lead one (p = p̃ − τv, ‖v‖ <= the governor's top speed).
        self._lag = context.actuator_time_constant
        self._lagged = np.zeros(design.system.n_inputs)
        self._lag_speed = self._lag * self.accel
        self._lag_margin = self._lag * self.speed
        # The differential drive's heading predicted over the delay and its error bound.
        self._predicted_heading: tuple[float, float] | None = None
        # Under a held input the robot's velocity is affine in time; a disturbance adds at most
        # its bound × dt by the period's end.
        self._v_end_cap = (
            context.speed_limit
            - (0.0 if self.tube is None else (context.dt + context.control_delay) * self.tube.bound)
            - self._lag_speed
        )
        # Earlier scans that still certify (static world), the newest last.
        lidar = getattr(context.sensor, "lidar", None)
        partial = lidar is not None and not lidar.full_circle
        self._memory_size = params.scan_memory if params.scan_memory is not None else 4 * partial
        # Movers: an older scan certifies less each instant; only the newest one is used.
        self._obstacle_speed = context.obstacle_speed
        if self._obstacle_speed > 0.0:
            self._memory_size = 0
        self._age = 0.0
        self._tracker = (
            MoverTracker(TrackerParams(max_speed=self._obstacle_speed))
            if self._obstacle_speed > 0.0 and params.evasion_horizon > 0.0
            else None
        )
        self._evading = False
        self._evasive: np.ndarray | None = None
        self._tracked_anew = False
        # The governor's positions over the last half second, for the status.
        self._creep_window = max(1, round(0.5 / context.dt))
        self._recent_positions = np.zeros((self._creep_window, self.m1))
        self._memory: list[Any] = []
        self._polygons: ScanPolygons | None = None
        # The omni robot in a static world with a lidar and a scan memory: the candidate search
        # in one compiled call (the same arithmetic as the loop in _search, bit for bit).
        self._compiled_search = (
            params.compiled
            and context.diffdrive is None
            and isinstance(context.sensor, LidarDistanceSensor)
            and self._obstacle_speed <= 0.0
        )
        self._polygon_cache: dict[int, tuple[Any, Any, Any]] = {}
        # A heading output to turn the lidar with (the omni robot's θ; not the diff-drive's).
        self._face_travel = partial and self.diffdrive is None and design.system.n_outputs > self.m1
        self._constants = self._step_constants()
        self._matrices = tuple(
            np.ascontiguousarray(m, dtype=float)
            for m in (
                self.X,
                self.Xv,
                self.bounds.P,
                self.K,
                self.Fa,
                self.bounds.input,
                context.maps.position,
                context.maps.velocity,
            )
        )
        free = self._free
        self._free_arrays = (
            (np.zeros((0, 0, 0)), np.zeros((0, 0, 0)), np.zeros(0), np.zeros(0))
            if free is None
            else (free.stack, free.inputs, free.stack_rest, free.inputs_rest)
        )
        self._reach_array = np.full(3, math.inf)
        # What the compiled step takes first, the same every step.
        self._step_arguments = (
            self._constants,
            _SPEED_FACTOR_ARRAY,
            *self._matrices,
            *self._free_arrays,
            self._reach_array,
        )
        self._no_cert = (np.zeros((0, self.m1)), np.zeros(0), np.zeros(0))
        # The omni robot in a static world with a lidar, without a delay or a lag: the whole
        # step in one compiled call (moving_step.compiled_step, the same arithmetic).
        self._one_call = (
            self._compiled_search
            and self._lag == 0.0
            and self._predictor is None
            and self._tracker is None
        )

    def _step_constants(self) -> np.ndarray:
        """The constants of moving_step's compiled pieces (indexed by its names)."""
        p, ctx, tube, free = self.params, self.context, self.tube, self._free
        c = np.zeros(ms.N_CONSTANTS)
        c[ms.DT] = ctx.dt
        c[ms.LOOKAHEAD], c[ms.LOOKAHEAD_TIME] = p.lookahead, p.lookahead_time
        c[ms.FREE_GAIN], c[ms.INPUT_LIMIT] = p.free_gain, ctx.input_limit
        c[ms.ACCEL], c[ms.DECEL], c[ms.SPEED], c[ms.BOX] = (
            self.accel,
            self.decel,
            self.speed,
            self._box,
        )
        c[ms.LAG_SPEED], c[ms.LAG_MARGIN] = self._lag_speed, self._lag_margin
        c[ms.POSITION_BOUND] = self.bounds.position
        c[ms.VELOCITY_BOUND] = self.bounds.velocity
        c[ms.KICK_BOUND] = self.bounds.planar_input
        if tube is not None:
            c[ms.TUBE] = 1.0
            c[ms.TUBE_OFFSET_POSITION], c[ms.TUBE_POSITION] = tube.offset_position, tube.position
            c[ms.TUBE_OFFSET_VELOCITY], c[ms.TUBE_VELOCITY] = tube.offset_velocity, tube.velocity
            c[ms.TUBE_OFFSET_INPUT], c[ms.TUBE_INPUT] = tube.offset_input, tube.input
            c[ms.POINT_ERROR] = point_error(ctx)
            # (the error seen may exceed the true one by the estimate's error, and a predicted
            # one misses the push over the delay)
            held = ctx.dt + ctx.control_delay
            c[ms.MISSED] = (
                tube.bound * held * (0.5 * held + self._lag) if ctx.control_delay else 0.0
            )
            c[ms.TAIL_POSITION], c[ms.TAIL_VELOCITY], c[ms.TAIL_INPUT] = (
                float(free.tail[0]),
                float(free.tail[1]),
                float(free.tail[2]),
            )
        c[ms.FACE_TRAVEL] = float(self._face_travel)
        c[ms.M1] = self.m1
        c[ms.COMFORT] = max(p.comfort_distance, p.mover_comfort_time * self._obstacle_speed)
        c[ms.REPULSION], c[ms.KEEP] = p.repulsion_gain, p.keep_margin
        c[ms.PERIOD_SAMPLES], c[ms.SPACING] = p.period_samples, p.spacing
        c[ms.STOPPING] = float(p.stopping)
        c[ms.V_END_CAP] = self._v_end_cap
        c[ms.SEND_SCALE], c[ms.SENT_ACCEL] = self._send_scale, self._sent_accel
        c[ms.SPEED_LIMIT] = ctx.speed_limit
        c[ms.CREEP_REACH] = 0.25 * ms.CREEP_SPEED * self._creep_window * ctx.dt
        c[ms.P_NORM] = self._p_norm
        return c

    def _arc_lengths(self, path: np.ndarray) -> np.ndarray:
        """Planar arc lengths of the path in force, computed once per path."""
        if path is not self._path:
            self._path = path
            self._arc = path_arc_lengths(np.ascontiguousarray(path[:, : self.m1]))
            # (writable, as a compiled loop's own path is: one signature of the compiled step)
            self._path_view = path if path.flags.writeable else path.copy()
        return self._arc

    def step(self, observation: Observation) -> SafetyCommand:
        if self._one_call:
            return self._step_in_one_call(observation)
        ctx, m1 = self.context, self.m1
        dt = ctx.dt
        x = observation.x
        record: dict[str, float] = {}
        if self._lag > 0.0:
            x = self._lead_state(x)
            # What the layer believes has its own key: the lead position p̃ = p + τv now.
            lead = ctx.maps.position @ x
            record = {"lead_position_x": float(lead[0]), "lead_position_y": float(lead[1])}
        self._predicted_heading = None
        if self._obstacle_speed > 0.0:
            # How old the scan is when the input computed now starts to act.
            stamp = getattr(observation.scan, "stamp", observation.t)
            self._age = max(observation.t + ctx.control_delay - float(stamp), 0.0)
            if self._tracker is not None:
                self._tracked_anew = self._tracker.update(observation.scan)
        if self._predictor is not None:
            # The input computed now acts only after the delay: decide for the state then,
            # predicted from the inputs already in flight (the simulator's convention); the
            # differential drive's heading too, with the bound of its error.
            if self.diffdrive is not None:
                push = 0.0 if self.tube is None else self.tube.bound
                self._predicted_heading = self._predictor.heading(
                    self._measured_heading(observation),
                    ctx.maps.velocity @ x,
                    self._sent,
                    self.body.lookahead,
                    push,
                    ctx.heading_error,
                )
            x = self._predictor.predict(x, self._sent)
        self._start_on(observation, x)
        g, w = self.g, self.w
        c, m = self._constants, self._matrices
        path = np.ascontiguousarray(observation.path, dtype=float)
        (
            V,
            r,
            spread,
            kick,
            tube_margin,
            Ke,
            carrot,
            remaining,
            a_free,
            budget,
            brake_ok,
            speed_cap,
            speed_now,
            v_robot,
        ) = ms.step_terms(
            c,
            *m[:4],
            *m[5:],
            *self._free_arrays,
            self._reach_array,
            g,
            w,
            np.ascontiguousarray(x, dtype=float),
            path,
            self._arc_lengths(path),
        )
        gp, wp = g[:m1].copy(), w[:m1].copy()
        # The clearance the chains need: the error bound, and how far a lagged robot trails.
        r_clear = r + self._lag_margin
        accepted = None
        if brake_ok and budget > 0.0 and speed_cap > 0.0:
            accepted = self._search(
                observation,
                v_robot,
                gp,
                wp,
                carrot,
                remaining,
                r_clear,
                Ke,
                budget,
                speed_cap,
                (spread, kick),
            )
        if accepted is not None:
            a, slack, dhat0, heading_on = accepted
            code = ms.layer_status(
                heading_on, wp + dt * a, speed_now, self._oldest(), gp, c[ms.CREEP_REACH]
            )
            status = Status.TRACKING if code == ms.TRACKING else Status.HOLDING
            if status == Status.TRACKING and self._evading:
                status = Status.EVADING
        else:
            a, slack, dhat0 = self._fallback(observation, gp, wp, r_clear, Ke, (spread, kick))
            status = Status.HOLDING
            self.fallbacks += 1
        self._remember_position(gp)
        u, sent, g_next, w_next, input_margin, speed_margin, g_scale = ms.step_finish(
            c, m[4], m[7], g, w, a, a_free, Ke, np.ascontiguousarray(observation.x, dtype=float)
        )
        setpoint = g.copy()
        self.g, self.w = g_next, w_next
        if self.diffdrive is not None:
            wheel_speed, wheel_accel = self._wheel_margins(observation, v_robot, u)
            input_margin = min(input_margin, wheel_accel)
            speed_margin = min(speed_margin, wheel_speed)
        decrease = self._decrease(V, g_scale, tube_margin)
        self._remember(observation)
        if self._predictor is not None or self._lag > 0.0:
            self._sent.append(u)
        values = (slack, dhat0, V, r_clear, speed_now, input_margin, speed_margin, decrease)
        return self.command_of(setpoint, sent, status, record, tuple(map(float, values)))

    @property
    def steps_in_one_call(self) -> bool:
        """Whether each step is one compiled call that keeps nothing between steps but its own
        arrays (no scan memory): what a compiled loop of periods can run
        (safetrack.compiled_loop)."""
        return self._one_call and self._memory_size == 0

    def one_call_state(
        self, observation: Observation, x: np.ndarray | None = None
    ) -> tuple[Any, ...]:
        """The compiled step's fixed arguments and the layer's state (g, w, the ring of recent
        positions, the counters, the committed chain) as moving_step.compiled_step takes them;
        the layer starts on ``observation`` (its state ``x``, contiguous) if it has not yet."""
        if x is None:
            x = np.ascontiguousarray(observation.x, dtype=float)
        self._start_on(observation, x)
        cert = self.cert if self.cert is not None else self._no_cert
        return (self._step_arguments, self.g, self.w, self._recent_positions, self._counters, *cert)

    def path_arc_lengths(self, path: np.ndarray) -> np.ndarray:
        """The arc lengths of ``path`` as the step takes them (kept while the path stays)."""
        return self._arc_lengths(np.ascontiguousarray(path, dtype=float))

    def took_steps(
        self, g: np.ndarray, w: np.ndarray, cert: tuple[np.ndarray, ...], fallbacks: int
    ) -> None:
        """The layer's state after steps a compiled loop took for it (:meth:`one_call_state`)."""
        self.g, self.w, self.cert = g, w, cert
        self.fallbacks += fallbacks

    def _start_on(self, observation: Observation, x: np.ndarray) -> None:
        """Start on the robot: e = 0 when the state is its position and velocity."""
        if self.g is None:
            self.g = np.array(observation.y, dtype=float)
            self.w = self.CA @ x

    def _step_in_one_call(self, observation: Observation) -> SafetyCommand:
        """:meth:`step` for the omni robot in a static world with a lidar, without a delay or
        a lag: one compiled call (moving_step.compiled_step), the same arithmetic."""
        x = np.ascontiguousarray(observation.x, dtype=float)
        fixed, g, w, recent, counters, *cert = self.one_call_state(observation, x)
        scan = observation.scan
        arc = self._arc_lengths(np.ascontiguousarray(observation.path, dtype=float))
        polygons = self._held_polygons(observation).arrays if self._memory else _NO_POLYGONS
        # (the scan's beams as read-only views, its origin and ranges writable: some come
        # cached read-only, some fresh, and each combination of flags would be a compile of
        # its own; a compiled loop of periods casts fresh origins and ranges)
        _, angles, dirs, _, valid, beta, full = scan_kernel_args(scan, read_only=True)
        (
            code,
            fell_back,
            slack,
            dhat0,
            V,
            r_clear,
            speed_now,
            sent,
            self.g,
            self.w,
            input_margin,
            speed_margin,
            decrease,
            *chain,
        ) = compiled_step(
            *fixed,
            g,
            w,
            x,
            self._path_view,
            arc,
            recent,
            counters,
            *cert,
            polygons,
            _writable(scan.origin),
            angles,
            dirs,
            _writable(scan.ranges),
            valid,
            beta,
            full,
            self.context.sensor.scan_constants(scan),
        )
        self.cert = tuple(chain)
        self.fallbacks += fell_back
        self._remember(observation)
        return self.command_of(
            g.copy(),
            sent,
            Status.TRACKING if code == ms.TRACKING else Status.HOLDING,
            {},
            (slack, dhat0, V, r_clear, speed_now, input_margin, speed_margin, decrease),
        )

    @staticmethod
    def command_of(
        setpoint: np.ndarray,
        sent: np.ndarray,
        status: Status,
        record: dict[str, float],
        values: tuple[float, ...],
    ) -> SafetyCommand:
        """The command and its record (``values`` as :meth:`record_of` takes them)."""
        values = MovingGovernorRun.record_of(values)
        return SafetyCommand(
            setpoint,
            setpoint=setpoint,
            u_held=sent,
            status=status,
            record=record | values if record else values,
        )

    @staticmethod
    def record_of(values: tuple[float, ...]) -> dict[str, float]:
        """A step's record from its values (Python floats, as the record keeps them): the
        chain slack, d̂ at g, V, the radius, the speed, the input and speed margins and V's
        decrease — the order of the compiled step's results (and of a compiled loop's)."""
        slack, dhat0, V, r_clear, speed_now, input_margin, speed_margin, decrease = values
        return {
            "sigma": math.nan,
            "delta_e": slack,
            "distance": dhat0,
            "lyapunov": V,
            "radius": r_clear,
            "speed": speed_now,
            "input_margin": input_margin,
            "speed_margin": speed_margin,
            "lyapunov_decrease": decrease,
        }

    @property
    def steps(self) -> int:
        """The steps taken so far."""
        return int(self._counters[0])

    def _decrease(self, V: float, g_scale: float, tube_margin: float) -> float:
        """V's decrease since the last sample, to rounding (moving_step.lyapunov_decrease)."""
        return ms.lyapunov_decrease(
            self._counters, V, g_scale, self._p_norm, tube_margin, self.tube is not None
        )

    def _oldest(self) -> np.ndarray:
        """The governor's position half a second ago (empty before half a second has passed)."""
        return ms.oldest_position(self._recent_positions, self._counters)

    def _remember_position(self, gp: np.ndarray) -> None:
        ms.remember_position(self._recent_positions, self._counters, gp)

    def _lead_state(self, x: np.ndarray) -> np.ndarray:
        """x̃ = x + τ(Ax + Bâ), the lead state of a robot whose actuators lag by τ: it obeys the
        model exactly, x̃' = Ax̃ + Bu (docs/moving_governor.md, actuator lag). â is first
        advanced over the period just past by the inputs that acted in it (zero before the
        first; a control delay (n + φ)·dt held the one of n + 1 samples before for φ·dt)."""
        tau, dt = self._lag, self.context.dt
        n, phi = delay_split(self.context.control_delay, dt)
        k = len(self._sent)
        if k:
            lengths = (phi * dt, (1.0 - phi) * dt)
            for part, u in period_inputs(self._sent, k - 1, n, phi, self._lagged.shape[0]):
                self._lagged = u + (self._lagged - u) * math.exp(-lengths[part] / tau)
        system = self.context.design.system
        return x + tau * (system.A @ x + system.B @ self._lagged)

    def _distances(self, observation: Observation, points: np.ndarray) -> np.ndarray:
        """d̂ at each point: the largest of the newest scan's and the remembered scans'."""
        sensor = self.context.sensor
        if not self._memory:
            return sensor.distances(observation.scan, points)
        if not isinstance(sensor, LidarDistanceSensor):
            d = sensor.distances(observation.scan, points)
            for earlier in self._memory:
                d = np.maximum(d, sensor.distances(earlier, points))
            return d
        return self._held_polygons(observation).distances(points)

    def _held_polygons(self, observation: Observation) -> ScanPolygons:
        """The newest scan's and the remembered scans' polygons (a lidar's estimate)."""
        scans = (observation.scan, *self._memory)
        held = self._polygons
        if (
            held is None
            or len(held.scans) != len(scans)
            or any(a is not b for a, b in zip(held.scans, scans, strict=True))
        ):
            # Built once per new scan, queried many times (each candidate, each chain).
            held = self._polygons = scan_polygons(self.context.sensor, scans, self._polygon_cache)
        return held

    def _for_movers(self, dhat: np.ndarray, w_end: np.ndarray, period_samples: int) -> np.ndarray:
        """The chain's d̂ less what movers can close by when the governor gets to each point
        (unchanged in a static world)."""
        if self._obstacle_speed <= 0.0:
            return dhat
        speed_end = math.sqrt(float(w_end @ w_end))
        times = chain_times(speed_end, self.decel, self.context.dt, period_samples, dhat.shape[0])
        return moved_obstacle_distances(dhat, times, self._age, self._obstacle_speed)

    def _remember(self, observation: Observation) -> None:
        """Keep this sample's scan, if one is due, for later samples (after it has served)."""
        scan = observation.scan
        if self._memory_size == 0 or scan is None:
            return
        if self._memory:
            moved = scan.origin - self._memory[-1].origin
            if float(moved @ moved) < self.params.memory_spacing**2:
                return
        self._memory.append(scan)
        del self._memory[: -self._memory_size]

    def _gradient(self, observation: Observation, gp: np.ndarray) -> np.ndarray:
        """The certified clearance's gradient at gp (central differences, 1 cm), unit length
        (zero where it is flat)."""
        probes = ms.gradient_probes(gp, 0.01)
        return ms.unit_gradient(self._distances(observation, probes), gp, 0.01)

    def _search(
        self,
        observation: Observation,
        v_robot: np.ndarray,
        gp: np.ndarray,
        wp: np.ndarray,
        carrot: np.ndarray,
        remaining: float,
        r: float,
        Ke: np.ndarray,
        budget: float,
        speed_cap: float,
        errors: tuple[float, float],
    ) -> tuple[np.ndarray, float, float, bool] | None:
        """The first candidate acceleration whose stopping trajectory the scan certifies and
        that keeps the input and the robot's speed inside the limits; stores its certificate.
        Returns (a, chain slack, d̂ at g, whether it heads on rather than brakes)."""
        p, ctx, m1 = self.params, self.context, self.m1
        dt = ctx.dt
        self._evading = False
        if self._compiled_search and self._memory:
            # All compiled, d̂ from the held polygons (a memoryless lidar's one polygon is built
            # more cheaply inside each distance call than held: 71 against 80 µs a fig4 step).
            found, a, slack, points, lengths, dhat = polygon_search(
                self._constants,
                _SPEED_FACTOR_ARRAY,
                carrot,
                gp,
                wp,
                remaining,
                v_robot,
                Ke,
                budget,
                speed_cap,
                r,
                self._held_polygons(observation).arrays,
            )
            if found < 0:
                return None
            self.cert = (points, lengths, dhat)
            return a, slack, float(dhat[0]), SPEED_FACTORS[found] > 0
        unit, wanted = ms.search_direction(carrot, gp, remaining, speed_cap, self.decel)
        if self._tracker is not None:
            unit, wanted = self._evasion(observation, unit, wanted, speed_cap)
        # d̂ at g once: every candidate's chain starts there (its first point is g exactly).
        d_here = float(self._distances(observation, gp[None, :])[0])
        here = d_here - r
        push = np.zeros(m1)
        comfort = self._constants[ms.COMFORT]
        if here < comfort and p.repulsion_gain > 0:
            push = p.repulsion_gain * (comfort - here) * self._gradient(observation, gp)
        # Never below 0: the certificate itself needs slack >= 0 whatever the liveness rule says.
        keep = max(0.0, min(p.keep_margin, 0.5 * here))
        ahead = None
        if self.diffdrive is not None:
            theta = self._heading(observation)
            ahead = np.array([math.cos(theta), math.sin(theta)])
        tried: tuple[np.ndarray, float] | None = None
        for factor in SPEED_FACTORS:
            velocity = (factor * wanted) * unit + (push if factor > 0 else 0.0)
            if ahead is not None:
                velocity = _turned_ahead(velocity, ahead)
            needed = keep if factor > 0 else 0.0
            # A candidate is a function of its velocity and the slack it needs: the one just
            # tried failed, so its repeat would (a governor at rest on a blocked path asks the
            # same velocity of every factor).
            if tried is not None and needed == tried[1] and np.array_equal(velocity, tried[0]):
                continue
            tried = (velocity, needed)
            a = tracking_acceleration(wp, velocity, dt, budget)
            w_end = wp + dt * a
            if float(w_end @ w_end) > speed_cap * speed_cap:
                continue
            # Under a held input the robot's velocity is affine in time: check the period's end.
            v_end = v_robot + dt * (Ke[:m1] + a)
            if float(v_end @ v_end) > self._v_end_cap * self._v_end_cap:
                continue
            points, lengths = stopping_trajectory(
                gp, wp, a, dt, self.decel, p.period_samples, p.spacing, p.stopping
            )
            dhat = np.empty(points.shape[0])
            dhat[0] = d_here
            dhat[1:] = self._distances(observation, points[1:])
            dhat = self._for_movers(dhat, w_end, p.period_samples)
            slack = chain_slack(dhat, lengths, r, 0)
            if not slack >= needed:
                continue
            body = None
            if self.diffdrive is not None:
                body = self._body_certificate(observation, gp, wp, a, Ke + a, r, errors)
                if body is None or not body[0] >= needed:
                    continue
                slack = min(slack, body[0])
            self.cert = (points, lengths, dhat)
            if body is not None:
                self.body_cert, self._committed_step = body[1], observation.step
            return a, slack, float(dhat[0]), factor > 0
        return None

    def _evasion(
        self, observation: Observation, unit: np.ndarray, wanted: float, speed_cap: float
    ) -> tuple[np.ndarray, float]:
        """The wanted direction and speed, turned out of the way of a tracked mover that would
        meet the robot within ``evasion_horizon`` (liveness; unchanged when none would),
        decided anew when the tracker has taken a scan."""
        m1 = self.m1
        if self._tracked_anew:
            self._evasive = self._evasive_velocity(observation, unit * wanted, speed_cap)
        chosen = self._evasive
        if chosen is None:
            return unit, wanted
        self._evading = True
        speed = math.sqrt(float(chosen @ chosen))
        if speed == 0.0:
            return np.zeros(m1), 0.0
        return chosen / speed, speed

    def _evasive_velocity(
        self, observation: Observation, wanted: np.ndarray, speed_cap: float
    ) -> np.ndarray | None:
        """:func:`~safetrack.sensor.tracking.evasive_velocity` for the tracks now."""
        p, m1 = self.params, self.m1
        centres, velocities, radii = self._tracker.movers(observation.t, _TRACKED_SPEED)
        if centres.shape[0] == 0:
            return None
        reach = radii + self.context.footprint_radius + p.evasion_margin
        return evasive_velocity(
            np.asarray(observation.y[:m1], dtype=float),
            wanted,
            centres,
            velocities,
            reach,
            p.evasion_horizon,
            speed_cap * (1.0 - 1e-6),
            self._evasive,
        )

    def _heading(self, observation: Observation) -> float:
        """The differential drive's heading when the input computed now acts: measured, or
        predicted over a control delay."""
        if self._predicted_heading is not None:
            return self._predicted_heading[0]
        return self._measured_heading(observation)

    @staticmethod
    def _measured_heading(observation: Observation) -> float:
        """The differential drive's measured heading θ (the plant's, or its state's entry)."""
        if observation.heading is not None:
            return float(observation.heading)
        if observation.plant_state is None or np.shape(observation.plant_state) != (5,):
            raise InvalidParameterError(
                "observation.plant_state",
                "the moving governor needs the differential drive's heading",
                None,
                "pass observation.heading (or the plant state z = [pₓ, ṗₓ, p_y, ṗ_y, θ])",
            )
        return float(observation.plant_state[HEADING])

    def _body_certificate(
        self,
        observation: Observation,
        gp: np.ndarray,
        wp: np.ndarray,
        a: np.ndarray,
        u_first: np.ndarray,
        r: float,
        errors: tuple[float, float],
    ) -> tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] | None:
        """The rear discs' chains along the stopping trajectory from (gp, wp) under a, and the
        wheels along it (docs/diffdrive.md): (least rear chain slack, the certificate), or None
        when a wheel would leave its limits or the robot would back up."""
        dd, body = self.diffdrive, self.body
        p = self.params
        points, lengths, times, speed_margin, accel_margin, dtheta, forward = body_chains(
            self._heading(observation),
            gp,
            wp,
            a,
            np.asarray(u_first[: self.m1], dtype=float),
            self.context.dt,
            self.decel,
            body.lookahead,
            self._rear,
            dd.wheel_base,
            dd.max_wheel_speed,
            dd.max_wheel_acceleration,
            p.spacing,
            _WHEEL_CHECKS_PER_PERIOD,
            errors[0],
            errors[1],
            self.context.heading_error
            if self._predicted_heading is None
            else self._predicted_heading[1],
        )
        # Forward only: the certificate is argued for a robot that does not back up
        # (docs/diffdrive.md).
        backing = forward < -_FORWARD_SLACK * dd.max_wheel_speed
        if not (speed_margin >= 0.0 and accel_margin >= 0.0) or backing:
            return None
        n_rear, n_nodes = points.shape[0], points.shape[1]
        dhat = self._distances(observation, points.reshape(-1, self.m1)).reshape(n_rear, n_nodes)
        if self._obstacle_speed > 0.0:
            for k in range(n_rear):
                dhat[k] = moved_obstacle_distances(dhat[k], times, self._age, self._obstacle_speed)
        radii = r + self._rear * dtheta
        slack = min(chain_slack(dhat[k], lengths[k], radii[k], 0) for k in range(n_rear))
        return slack, (lengths, dhat, times, dtheta)

    def _body_slack_braking(
        self,
        observation: Observation,
        gp: np.ndarray,
        wp: np.ndarray,
        a: np.ndarray,
        Ke: np.ndarray,
        r: float,
        errors: tuple[float, float],
        off: float,
    ) -> float:
        """The rear discs' slack while braking along the committed trajectory: the rest of its
        stored chains while it lasts (their heading bound Δθ holds up to its end; the governor
        ``off`` its line by rounding); past its end, without a stored certificate, or where the
        stored one fails, a fresh certificate from the measured heading (−inf when a wheel would
        leave its limits)."""
        if self.body_cert is not None:
            times = self.body_cert[2]
            within = (observation.step - self._committed_step) * self.context.dt <= times[-1]
            # Among movers a governor at rest keeps the certificate it came to rest under: the
            # claim is passive safety, and a mover may close in on a robot at rest
            # (docs/moving_obstacles.md).
            resting = self._obstacle_speed > 0.0 and not np.any(wp)
            if within or resting:
                stored = self._body_slack_committed(observation.step, r + off)
                if stored >= 0.0:
                    return stored
        body = self._body_certificate(observation, gp, wp, a, Ke + a, r, errors)
        if body is None:
            self.body_cert = None
            return -math.inf
        self.body_cert, self._committed_step = body[1], observation.step
        return body[0]

    def _body_slack_committed(self, step: int, r: float) -> float:
        """The rear chains' slack over what is left of the committed trajectory."""
        lengths, dhat, times, dtheta = self.body_cert
        elapsed = (step - self._committed_step) * self.context.dt
        start = int(np.searchsorted(times[1:], elapsed + 1e-12, side="right"))
        return min(
            chain_slack(dhat[k], lengths[k], r + self._rear[k] * dtheta, start)
            for k in range(dhat.shape[0])
        )

    def _wheel_margins(
        self, observation: Observation, v_robot: np.ndarray, u: np.ndarray
    ) -> tuple[float, float]:
        """The wheels' speed and acceleration margins at this sample under the held input."""
        dd = self.diffdrive
        theta = self._heading(observation)
        ell = self.body.lookahead
        v_r, v_l = wheel_speeds(theta, float(v_robot[0]), float(v_robot[1]), ell, dd.wheel_base)
        a_r, a_l = wheel_accelerations(
            theta,
            float(v_robot[0]),
            float(v_robot[1]),
            float(u[0]),
            float(u[1]),
            ell,
            dd.wheel_base,
        )
        return (
            dd.max_wheel_speed - max(abs(v_r), abs(v_l)),
            dd.max_wheel_acceleration - max(abs(a_r), abs(a_l)),
        )

    def _fallback(
        self,
        observation: Observation,
        gp: np.ndarray,
        wp: np.ndarray,
        r: float,
        Ke: np.ndarray,
        errors: tuple[float, float],
    ) -> tuple[np.ndarray, float, float]:
        """Brake along the committed trajectory. The invariant is re-checked: the rest of the
        committed chain against its stored certificate with the current error bound r. Off
        the committed trajectory (only the first sample, or the ablation without the braking
        in the certificate) the braking trajectory is certified afresh, and a negative slack
        reports that the invariant failed."""
        p, dt = self.params, self.context.dt
        a = braking_acceleration(wp, self.decel, dt)
        if self.cert is not None:
            points, lengths, dhat = self.cert
            piece, off = ms.piece_index(points, lengths, p.period_samples, gp, wp)
            if piece >= 0:
                # Off the line by rounding: the governor's path runs along the committed one,
                # `off` from it (to the next period's rounding), so the chain certifies it with
                # the radius r + off.
                slack = chain_slack(dhat, lengths, r + off, piece)
                if self.diffdrive is not None:
                    slack = min(
                        slack,
                        self._body_slack_braking(observation, gp, wp, a, Ke, r, errors, off),
                    )
                return a, slack, math.nan
        points, lengths = stopping_trajectory(
            gp, wp, a, dt, self.decel, p.period_samples, p.spacing, True
        )
        dhat = self._for_movers(self._distances(observation, points), wp + dt * a, p.period_samples)
        self.cert = (points, lengths, dhat)
        slack = chain_slack(dhat, lengths, r, 0)
        if self.diffdrive is not None:
            # Braking afresh: its rear chains and wheels certified now (a wheel that would leave
            # its limits reports the invariant failing: −inf).
            body = self._body_certificate(observation, gp, wp, a, Ke + a, r, errors)
            if body is None:
                self.body_cert = None
                slack = -math.inf
            else:
                self.body_cert, self._committed_step = body[1], observation.step
                slack = min(slack, body[0])
        return a, slack, float(dhat[0])

    def report(self) -> dict[str, Any]:
        return {"fallback_fraction": self.fallbacks / self.steps if self.steps else 0.0}


def _turned_ahead(velocity: np.ndarray, ahead: np.ndarray) -> np.ndarray:
    """A differential drive's wanted velocity, turned to the side when it points behind the
    heading ``ahead``: the same speed along the normal on its side (the left one straight
    behind), so the output point swings round the axle and the robot turns toward it instead
    of backing up (docs/diffdrive.md)."""
    if float(velocity @ ahead) >= 0.0:
        return velocity
    left = np.array([-ahead[1], ahead[0]])
    side = left if float(velocity @ left) >= 0.0 else -left
    return math.sqrt(float(velocity @ velocity)) * side
