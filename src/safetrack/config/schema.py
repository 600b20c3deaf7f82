"""The scenario schema (pydantic, at the configuration edge): one section per block of Fig. 1,
discriminated unions per robot model, sensor and planner, one name per quantity.

The schema checks structure and types (unknown keys, wrong types, a missing ``start``); value
ranges are checked once, by the library's frozen parameter classes that
:mod:`safetrack.config.build` makes from it. The safety layer's parameters are checked by the
layer registry (:func:`safetrack.safety.make_layer`), so a registered plug-in is configurable
here with no change to this file.
"""

from __future__ import annotations

import typing
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    field_validator,
)

#: Matrices take NaN and inf here so that the builder names the matrix (as_matrix).
Matrix = list[list[Annotated[float, Field(allow_inf_nan=True)]]]


def _tagged(key: str, default: str) -> Discriminator:
    """A discriminator on ``key`` that takes ``default`` when the key is left out."""

    def tag(value: Any) -> str:
        if isinstance(value, dict):
            return str(value.get(key, default))
        return str(getattr(value, key, default))

    return Discriminator(tag)


def _accepts_bool(annotation: Any) -> bool:
    return annotation is bool or any(_accepts_bool(a) for a in typing.get_args(annotation))


def _holds_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    return isinstance(value, (list, tuple)) and any(_holds_bool(v) for v in value)


class _Strict(BaseModel):
    # ±inf and NaN are refused wherever a number is meant (a missing limit is null, not inf).
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_booleans_for_numbers(cls, value: Any, info: ValidationInfo) -> Any:
        """``n_beams: true`` is a mistake, not one beam: booleans only where a flag is meant."""
        field = cls.model_fields.get(info.field_name or "")
        if field is not None and _holds_bool(value) and not _accepts_bool(field.annotation):
            raise ValueError("a boolean where a number is meant; write the number")
        return value


class MismatchConfig(_Strict):
    """Relative error of the controller's model: the true mass is (1 + mass)·mass, etc."""

    mass: float = Field(0.0, gt=-1)
    inertia: float = Field(0.0, gt=-1)


class OmniRobotConfig(_Strict):
    """The paper's omnidirectional robot (§6). ``input_limit`` saturates each component of the
    commanded acceleration u [m/s², rad/s²]; ``max_speed`` [m/s] and ``max_acceleration``
    [m/s²] limit the planar velocity and acceleration (norms). Left out, none."""

    model: Literal["omni"] = "omni"
    mass: float = 10.0
    inertia: float = 0.2
    wheel_distance: float = 0.2
    wheel_radius: float = 0.05
    footprint_radius: float = 0.0
    input_limit: float | None = None
    max_speed: float | None = None
    max_acceleration: float | None = None
    mismatch: MismatchConfig = MismatchConfig()
    #: What the certificate absorbs (docs/moving_governor.md, robust tube): an external planar
    #: acceleration ‖w‖ <= ``disturbance`` [m/s²] (applied by the simulator) and a true input
    #: gain in ``input_gain`` [γ_min, γ_max] (the true one follows from ``mismatch.mass``).
    disturbance: float = 0.0
    input_gain: tuple[float, float] = (1.0, 1.0)
    #: The push the simulator applies if it is not ``disturbance`` (an ablation: a certificate
    #: told less than the truth; then set safety.certified: false).
    applied_disturbance: float | None = None
    #: The time [s] from a sample to the application of the input computed there (any value).
    control_delay: float = 0.0
    #: τ [s] of a first-order lag between the command and the acceleration the robot gets
    #: (a motor driver's response; docs/moving_governor.md, actuator lag). 0: none.
    actuator_time_constant: float = 0.0


class LtiRobotConfig(_Strict):
    """Any LTI system (1) given by A, B, C; the first ``n_constrained`` outputs are the
    position the obstacles constrain (Remark 2)."""

    model: Literal["lti"]
    A: Matrix
    B: Matrix
    C: Matrix
    n_constrained: int = 2
    footprint_radius: float = 0.0
    input_limit: float | None = None
    #: Limits on ‖ṗ‖ [m/s] and ‖p̈‖ [m/s²] of the constrained position (a quadrotor's top speed
    #: and thrust margin; the moving governor needs them); for a double integrator p̈ = u₁.
    max_speed: float | None = None
    max_acceleration: float | None = None


class DiffDriveRobotConfig(_Strict):
    """A differential-drive robot seen through its look-ahead point (docs/diffdrive.md):
    wheel base [m], a rectangular body centred on the axle covered by ``body_discs`` discs,
    wheel speed [m/s] and acceleration [m/s²] limits. ``start`` is the axle's pose
    [x, y, θ]; the output (and the goal) is the front disc's centre."""

    model: Literal["diffdrive"]
    wheel_base: float = 0.37
    body_length: float = 0.51
    body_width: float = 0.43
    body_discs: int = 3
    max_wheel_speed: float = 2.0
    max_wheel_acceleration: float = 4.0
    #: An external planar acceleration of the output point the certificate absorbs [m/s²]
    #: (a slope, a wheel's friction; docs/diffdrive.md), and the one the simulator applies if
    #: it is not that (an ablation; then set safety.certified: false).
    disturbance: float = 0.0
    applied_disturbance: float | None = None
    #: The time [s] from a sample to the application of the input computed there (any value;
    #: the moving governor predicts the state and the heading over it).
    control_delay: float = 0.0
    #: τ [s] of a first-order lag between the command and the look-ahead point's acceleration
    #: (modelled; the certificate does not take it for this robot yet). 0: none.
    actuator_time_constant: float = 0.0

    def params(self) -> Any:
        """The robot's :class:`~safetrack.plant.diffdrive.DiffDriveParams` (checked there)."""
        from safetrack.plant.diffdrive import DiffDriveParams

        return DiffDriveParams(
            self.wheel_base,
            self.body_length,
            self.body_width,
            self.body_discs,
            self.max_wheel_speed,
            self.max_wheel_acceleration,
        )

    @property
    def footprint_radius(self) -> float:
        """The radius of each disc covering the body."""
        return self.params().body.radius


RobotConfig = Annotated[
    Annotated[OmniRobotConfig, Tag("omni")]
    | Annotated[LtiRobotConfig, Tag("lti")]
    | Annotated[DiffDriveRobotConfig, Tag("diffdrive")],
    _tagged("model", "omni"),
]


class LqrConfig(_Strict):
    state_weight: Matrix
    input_weight: Matrix


class SdpConfig(_Strict):
    """The speed-cost SDP (:func:`~safetrack.regulator.design.speed_cost_design`): V's decay
    rate [1/s] and the distance [m] over which the input limit must hold."""

    decay_rate: float = Field(0.5, gt=0)
    distance: float = Field(1.0, gt=0)


class ControllerConfig(_Strict):
    """K and P: "paper" (§6, omni only), explicit matrices, designed (LQR / Lyapunov from Q),
    or both "sdp" (chosen together so that motion costs least in the PBF).

    Left out, they are "paper" for the omni robot and designed for an LTI model.
    """

    K: Literal["paper", "lqr", "sdp"] | Matrix | None = None
    P: Literal["paper", "lyapunov", "sdp"] | Matrix | None = None
    Q: Matrix | None = None
    lqr: LqrConfig | None = None
    sdp: SdpConfig = SdpConfig()


class SafetyConfig(BaseModel):
    """The safety layer: ``method`` names a registered layer (``pbf``, the paper's governor, by
    default); the other keys are that layer's parameters (for ``pbf``: l, k_g,
    sampled_data_guard, carry_distance, saturation_aware). ``certified: false`` opts out of
    the checks that the sensing meets the layer's safety argument (the run is then reported
    as not certified)."""

    model_config = ConfigDict(extra="allow", frozen=True)

    method: str = "pbf"
    certified: bool = True

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class CircleConfig(_Strict):
    center: tuple[float, float]
    radius: float = Field(gt=0)


class SphereConfig(_Strict):
    center: tuple[float, float, float]
    radius: float = Field(gt=0)


class BoxConfig(_Strict):
    """A box: its centre, full ``size`` along its own axes, and its orientation as roll, pitch,
    yaw [degrees] (R = Rz·Ry·Rx; all zero: axis-aligned)."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)


class CylinderConfig(_Strict):
    """A vertical cylinder: its axis at ``center`` (x, y), its radius and its z range."""

    center: tuple[float, float]
    radius: float = Field(gt=0)
    z: tuple[float, float]


class RandomWalkConfig(_Strict):
    """A seeded bounded random walk: legs of ``leg_time`` s at speeds up to ``speed`` [m/s],
    kept in ``region`` (xmin, ymin, xmax, ymax; default: the world's bounds)."""

    speed: float = Field(ge=0)
    seed: int = Field(0, ge=0)
    leg_time: float = Field(1.0, gt=0)
    region: tuple[float, float, float, float] | None = None


class MoverConfig(_Strict):
    """A moving disc of ``radius`` [m] with one trajectory: ``keyframes`` [[t, x, y], …]
    (looped every ``duration`` s when ``loop``; ``interpolation`` as the world's), a
    ``velocity`` [vx, vy] from ``start``, or a ``random_walk`` from ``start``."""

    name: str | None = None
    radius: float = Field(0.5, gt=0)
    keyframes: list[tuple[float, float, float]] | None = None
    duration: float | None = None
    loop: bool = True
    start: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None
    random_walk: RandomWalkConfig | None = None


class WorldConfig(_Strict):
    """Obstacles as shapes, or a map ``file`` (ROS map YAML, MovingAI .map, BARN .world, shapes
    YAML; or a triangle mesh .stl/.obj/.ply, a 3-D world, scaled by ``scale`` and shifted by
    ``offset``), relative to the scenario file. ``resolution`` is for MovingAI grids [m/cell].
    For raster maps: ``boundary_wall`` makes the outside of the map a wall, ``unknown_is_free``
    counts a ROS map's unknown pixels as free (default: obstacles). ``spheres``, ``boxes`` and
    ``cylinders`` make a 3-D world; ``bounds`` has 4 numbers in 2-D, 6 in 3-D."""

    circles: list[CircleConfig] = []
    polygons: list[list[tuple[float, float]]] = []
    spheres: list[SphereConfig] = []
    boxes: list[BoxConfig] = []
    cylinders: list[CylinderConfig] = []
    scale: float = Field(1.0, gt=0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bounds: (
        tuple[float, float, float, float] | tuple[float, float, float, float, float, float] | None
    ) = None
    file: str | None = None
    resolution: float | None = Field(None, gt=0)
    boundary_wall: bool = True
    unknown_is_free: bool = False
    #: Moving obstacles (docs/moving_obstacles.md), and the speed bound v̄_o [m/s] the
    #: certificate is told (None: the movers' own top speed). ``interpolation`` of keyframes:
    #: "linear", or "spline" as Gazebo's PoseAnimation (a DynaBARN world's file included).
    #: ``mover_time_offset`` [s]: how far the movers' clock leads the robot's.
    movers: list[MoverConfig] = []
    max_obstacle_speed: float | None = None
    interpolation: Literal["linear", "spline"] = "linear"
    mover_time_offset: float = 0.0


class ExactSensingConfig(_Strict):
    """The true distance d_s of eq. (2) (a known world), truncated at ``sensing_range`` β."""

    type: Literal["exact"] = "exact"
    sensing_range: float = 25.0


class LidarSensingConfig(_Strict):
    """A simulated 2-D lidar at y with range β = ``sensing_range`` (an unknown world)."""

    type: Literal["lidar"]
    sensing_range: float = 25.0
    n_beams: int = 360
    fov_deg: float = 360.0
    #: The first beam's angle [deg]: from the robot's heading for a partial field of view
    #: (default −fov/2, centred ahead), in the world frame for a full circle (default 0).
    angle_min_deg: float | None = None
    noise_std: float = 0.0
    dropout: float = 0.0
    seed: int = Field(0, ge=0)
    margin: float = 0.0
    gap_margin: bool = False
    trusted_range: float | None = None
    noise_k: float = 0.0
    #: The world assumption of the certified estimate (docs/lidar_estimate.md): the least
    #: corner angle [deg] and width [m] of any obstacle.
    min_corner_deg: float = 45.0
    min_obstacle_width: float = 0.1
    #: Free space round the start beyond the footprint [m], known before the first scan (a
    #: partial field of view needs it to start; checked against a known world).
    start_clearance: float = 0.0
    #: Scans per second (null: one every control period) and the delay [s] from a scan's
    #: stamp to its first use.
    scan_rate: float | None = None
    latency: float = 0.0
    #: How long one scan's beams take, first to last [s] (0: cast at once; a spinning lidar
    #: sweeps for its whole period, 1/scan_rate): each beam from the pose at its own time.
    sweep_time: float = 0.0
    #: Turn a moving sweep's beams back by the robot's own turn (odometry), as lidar drivers
    #: do; false: the estimate bounds the turn as well (docs/lidar_estimate.md, sweep).
    deskew: bool = True


class Range3DSensingConfig(_Strict):
    """A simulated 3-D range sensor at y ∈ R³ (:mod:`safetrack.sensor.range3d`): ``n_azimuth``
    × ``n_elevation`` beams covering the sphere plus the poles, a new scan every
    ``scan_every`` control periods."""

    type: Literal["range3d"]
    sensing_range: float = 25.0
    n_azimuth: int = 64
    n_elevation: int = 16
    trusted_range: float | None = None
    margin: float = 0.0
    scan_every: int = 1


SensingConfig = Annotated[
    Annotated[ExactSensingConfig, Tag("exact")]
    | Annotated[LidarSensingConfig, Tag("lidar")]
    | Annotated[Range3DSensingConfig, Tag("range3d")],
    _tagged("type", "exact"),
]


class MappingConfig(_Strict):
    resolution: float = 0.5
    inflation: float = 0.5
    clear_free: bool = False
    #: Scans that must pass through an occupied cell, without a hit, before it is free again
    #: (0: never); None: 3 in a world with movers, 0 in a static one.
    forget_after: int | None = Field(None, ge=0)
    #: Seconds without a hit before an occupied cell is free again; None: 5 s in a world with
    #: movers, never in a static one.
    forget_time: float | None = Field(None, gt=0)
    bounds: (
        tuple[float, float, float, float] | tuple[float, float, float, float, float, float] | None
    ) = None


class FixedPlannerConfig(_Strict):
    """Follow the scenario's ``path``."""

    type: Literal["fixed"] = "fixed"


class AstarPlannerConfig(_Strict):
    """Replan on the occupancy grid to ``goal`` by A* (costs: see
    :class:`~safetrack.planner.grid_planner.GridPlannerParams`)."""

    type: Literal["astar"]
    replan_period: float = 1.0
    backend: Literal["numba", "pyastar2d"] = "numba"
    inflation_cost: float = 10.0
    smooth: bool = True
    clearance_cost: float = 0.0
    clearance_distance: float = 1.0
    #: Stuck (liveness): no progress of ``stuck_progress`` [m] for ``stuck_time`` [s] (0: off;
    #: None: 3 s under the moving governor in a static world, off among movers and under pbf
    #: and the baselines) on a passable
    #: path marks its next ``stuck_block`` [m] impassable for ``stuck_memory`` [s].
    stuck_time: float | None = None
    stuck_progress: float = 0.1
    stuck_block: float = 1.0
    stuck_memory: float = 30.0
    #: End the run (outcome map-blocked) once the goal is unreachable for good — no path on a
    #: map that can only grow, from the governor's cell, even with its lethal zone opened — and
    #: the robot is at rest (or 5 s later); false: hold until the time limit.
    end_when_unreachable: bool = True
    #: Also make impassable what the layer's certificate keeps beyond the sensor's margins once
    #: its error has settled (the moving governor's robust-tube reach and lag trail; nothing
    #: for an exact model), so that the planner's gaps are ones the certificate can clear. Off
    #: by default: on the 50 BARN worlds under --realistic it lowers the omni score from
    #: 0.2496 to 0.23 (the grid's half-cell binning on top blocks gaps the layer can pass).
    certificate_margin: bool = False


PlannerConfig = Annotated[
    Annotated[FixedPlannerConfig, Tag("fixed")] | Annotated[AstarPlannerConfig, Tag("astar")],
    _tagged("type", "fixed"),
]


class SimulationSettings(_Strict):
    """Timing of a run (checked by :class:`~safetrack.simulator.SimulationConfig`); the figure's
    snapshot time."""

    dt: float = 0.01
    t_max: float = 120.0
    substeps: int = 4
    goal_tolerance: float = 0.1
    snapshot_time: float | None = None
    stop_on_collision: bool = False
    control_delay_steps: int = 0
    scan_record_period: float = 0.1
    #: How the simulator draws the robot's external acceleration within robot.disturbance:
    #: "worst" pushes toward the nearest obstacle at the bound, "random" is a seeded piecewise
    #: constant one (a new draw every 0.5 s).
    disturbance_mode: Literal["worst", "random"] = "worst"
    disturbance_seed: int = Field(0, ge=0)


class LocalizationConfig(_Strict):
    """The pose estimate the layer sees (:mod:`safetrack.sensor.localization`): its error bounds
    [m, rad] and how the simulator draws the error ("random": drift and jumps, seeded;
    "worst": the estimate pushed away from the nearest obstacle)."""

    position_error: float = 0.0
    heading_error: float = 0.0
    mode: Literal["random", "worst"] = "random"
    seed: int = Field(0, ge=0)


class Scenario(_Strict):
    """A whole experiment: robot, controller, safety layer, sensing, map, planner, world,
    start, reference and timing."""

    name: str = "scenario"
    description: str = ""
    robot: RobotConfig = OmniRobotConfig()
    controller: ControllerConfig = ControllerConfig()
    safety: SafetyConfig = SafetyConfig()
    world: WorldConfig = WorldConfig()
    sensing: SensingConfig = ExactSensingConfig()
    mapping: MappingConfig = MappingConfig()
    localization: LocalizationConfig = LocalizationConfig()
    planner: PlannerConfig = FixedPlannerConfig()
    start: list[float]
    initial_state: list[float] | None = None
    path: list[list[float]] | None = None
    goal: list[float] | None = None
    simulation: SimulationSettings = SimulationSettings()
    #: The real-robot profile (safetrack.config.realistic), applied under the keys given here.
    realistic: bool = False
    #: Who simulates the robot: safetrack's own integrator of the model, or the MuJoCo physics
    #: engine (extra mujoco; the omni robot in a static 2-D world; safetrack.plant.mujoco_omni).
    physics: Literal["safetrack", "mujoco"] = "safetrack"
    #: Folder that relative file names in the scenario are resolved against.
    base_dir: str | None = Field(None, exclude=True)
    #: Where the scenario came from (a file name), to prefix error messages.
    source: str | None = Field(None, exclude=True)

    def plain_data(self) -> dict[str, Any]:
        """The scenario as a file holds it (JSON types, no unset keys, no base_dir or source):
        what ``parse_scenario`` takes back, after a variant or an override edits it."""
        return self.model_dump(mode="json", exclude_none=True)


#: Keys of earlier scenario files and where their quantity lives now.
MOVED_KEYS = {
    "governor": "the governor's parameters are under safety: {method: pbf, l, k_g, …}",
}
