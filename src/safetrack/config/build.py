"""From a validated :class:`~safetrack.config.schema.Scenario` to the library's frozen objects
and a :class:`~safetrack.simulator.ClosedLoop`. Value ranges are checked here once, by the
library classes themselves; their errors are reported under the scenario field."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from safetrack.config.budget import check_budget
from safetrack.config.schema import (
    AstarPlannerConfig,
    ControllerConfig,
    DiffDriveRobotConfig,
    LidarSensingConfig,
    LtiRobotConfig,
    OmniRobotConfig,
    Range3DSensingConfig,
    Scenario,
    WorldConfig,
)
from safetrack.config.start_checks import (
    check_body_margin,
    check_certified_sensing,
    check_free,
    check_initial_margin,
    check_initial_state,
    check_movers_clear,
    check_path_start,
    check_true_gain,
    check_tube_at_start,
)
from safetrack.errors import InvalidParameterError, ScenarioError, check_nonnegative
from safetrack.mapping.formats import is_dynabarn_world, load_dynabarn_world, load_world_file
from safetrack.mapping.occupancy import GridParams
from safetrack.planner.grid_planner import GridPlanner, GridPlannerParams
from safetrack.planner.reference import FixedReference, validate_path
from safetrack.planner.voxel_planner import VoxelPlanner
from safetrack.plant import (
    PAPER_GAIN,
    PAPER_LYAPUNOV,
    LinearPlant,
    OmniRobotParams,
    OmniRobotPlant,
)
from safetrack.plant.base import Plant
from safetrack.plant.diffdrive import DiffDrivePlant
from safetrack.regulator.design import RegulatorDesign, design_output_regulator, speed_cost_design
from safetrack.regulator.system import LTISystem, as_matrix
from safetrack.safety.registry import make_layer
from safetrack.sensor.distance import DistanceSensor, ExactDistanceSensor
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams
from safetrack.sensor.localization import LocalizationParams
from safetrack.sensor.range3d import RangeSensor3D, RangeSensor3DParams
from safetrack.simulator import ClosedLoop, SimulationConfig, layer_context
from safetrack.world import Obstacles, RasterWorld, World
from safetrack.world.movers import (
    KeyframeTrajectory,
    Mover,
    MovingWorld,
    constant_velocity,
    random_walk,
    static_part,
)
from safetrack.world.three_d import World3D, load_mesh_world, rotation_from_euler


@contextmanager
def fields_of(section: str, renames: dict[str, str] | None = None) -> Iterator[None]:
    """Report a library error under the scenario field: a plain field name gets the section
    prefix, ``renames`` maps library names to scenario names. Specific error classes (map
    format, assumption, design) keep their class."""
    try:
        yield
    except InvalidParameterError as exc:
        field = exc.field
        for old, new in (renames or {}).items():
            if field == old or (old.endswith(".") and field.startswith(old)):
                field = new + field[len(old) :] if old.endswith(".") else new
                break
        if "." not in field and ":" not in field and " " not in field:
            field = f"{section}.{field}"
        cls = ScenarioError if type(exc) is InvalidParameterError else type(exc)
        raise cls(field, exc.problem, exc.value, exc.fix) from None


def _limit(value: float | None) -> float:
    return math.inf if value is None else value


def build_plant(robot: OmniRobotConfig | LtiRobotConfig | DiffDriveRobotConfig) -> Plant:
    """The plant: the omni robot (20) under (23), the differential drive at its look-ahead
    point, or the LTI system (1)."""
    if isinstance(robot, DiffDriveRobotConfig):
        with fields_of("robot"):
            return DiffDrivePlant(
                robot.params(),
                disturbance=robot.disturbance,
                applied_disturbance=robot.applied_disturbance,
                actuator_time_constant=robot.actuator_time_constant,
            )
    if isinstance(robot, OmniRobotConfig):
        with fields_of("robot"):
            nominal = OmniRobotParams(
                robot.mass, robot.inertia, robot.wheel_distance, robot.wheel_radius
            )
            true = OmniRobotParams(
                robot.mass * (1 + robot.mismatch.mass),
                robot.inertia * (1 + robot.mismatch.inertia),
                robot.wheel_distance,
                robot.wheel_radius,
            )
            return OmniRobotPlant(
                true,
                nominal,
                input_limit=_limit(robot.input_limit),
                speed_limit=_limit(robot.max_speed),
                acceleration_limit=_limit(robot.max_acceleration),
                disturbance=robot.disturbance,
                input_gain=tuple(robot.input_gain),
                applied_disturbance=robot.applied_disturbance,
                actuator_time_constant=robot.actuator_time_constant,
            )
    with fields_of("robot"):
        system = LTISystem(
            as_matrix(robot.A, "robot.A"),
            as_matrix(robot.B, "robot.B"),
            as_matrix(robot.C, "robot.C"),
        )
        return LinearPlant(
            system,
            _limit(robot.input_limit),
            robot.n_constrained,
            speed_limit=_limit(robot.max_speed),
            acceleration_limit=_limit(robot.max_acceleration),
        )


def build_design(
    system: LTISystem, controller: ControllerConfig, model: str, plant: Plant | None = None
) -> RegulatorDesign:
    """K, P, X, U, L from the controller section (see :class:`ControllerConfig`); ``plant``
    gives the input limit the speed-cost SDP respects."""
    kwargs: dict[str, Any] = {}
    # The differential drive's look-ahead point is two of the omni robot's double integrators.
    default = "paper" if model in ("omni", "diffdrive") else None
    n = system.n_states
    K, P = controller.K or default, controller.P or default
    if K == "sdp" or P == "sdp":
        if not (K == "sdp" and P == "sdp"):
            raise ScenarioError(
                "controller.P" if K == "sdp" else "controller.K",
                "'sdp' designs K and P together",
                P if K == "sdp" else K,
                "set both K: sdp and P: sdp",
            )
        limit = math.inf
        if plant is not None:
            limit = min(plant.input_limit, plant.acceleration_limit)
        sdp = controller.sdp
        m1 = plant.maps.n_constrained if plant is not None else 2
        with fields_of("controller.sdp", {"system": "robot (A, B, C)"}):
            K_sdp, P_sdp = speed_cost_design(system, m1, sdp.decay_rate, limit, sdp.distance)
            return design_output_regulator(system, K=K_sdp, P=P_sdp)
    if (K == "paper" or P == "paper") and model not in ("omni", "diffdrive"):
        raise ScenarioError(
            "controller.K" if K == "paper" else "controller.P",
            "'paper' values exist only for the omni and diff-drive robots",
            None,
            "give a matrix, or 'lqr' / 'lyapunov' to design it",
        )
    with fields_of("controller"):
        if K == "paper":
            kwargs["K"] = PAPER_GAIN[: system.n_inputs, :n]
        elif isinstance(K, list):
            kwargs["K"] = np.array(as_matrix(K, "controller.K"))
        elif controller.lqr is not None:
            kwargs["lqr_state_weight"] = as_matrix(controller.lqr.state_weight, "controller.lqr")
            kwargs["lqr_input_weight"] = as_matrix(controller.lqr.input_weight, "controller.lqr")
        if P == "paper":
            kwargs["P"] = PAPER_LYAPUNOV[:n, :n]
        elif isinstance(P, list):
            kwargs["P"] = np.array(as_matrix(P, "controller.P"))
        elif controller.Q is not None:
            kwargs["Q"] = np.array(as_matrix(controller.Q, "controller.Q"))
    with fields_of("controller", {"system": "robot (A, B, C)"}):
        return design_output_regulator(system, **kwargs)


#: Map files that are triangle meshes: a 3-D world.
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")


def _is_3d(world: WorldConfig) -> bool:
    mesh = world.file is not None and Path(world.file).suffix.lower() in MESH_SUFFIXES
    return mesh or bool(world.spheres or world.boxes or world.cylinders)


def build_world_3d(world: WorldConfig, base_dir: str | None = None) -> World3D:
    """A 3-D world: spheres, boxes, cylinders, or a mesh file (scaled, then shifted)."""
    if world.circles or world.polygons:
        raise ScenarioError(
            "world.circles",
            "planar shapes cannot be mixed with 3-D ones (spheres, boxes, cylinders, meshes)",
            None,
            "give a 3-D world only",
        )
    if world.bounds is not None and len(world.bounds) != 6:
        raise ScenarioError(
            "world.bounds",
            "a 3-D world needs 6 numbers",
            list(world.bounds),
            "[xmin, ymin, zmin, xmax, ymax, zmax]",
        )
    with fields_of("world"):
        if world.file is not None:
            if world.spheres or world.boxes or world.cylinders:
                raise ScenarioError(
                    "world.file", "cannot be combined with spheres/boxes/cylinders", None, "use one"
                )
            path = Path(world.file)
            if not path.is_absolute() and base_dir is not None:
                path = Path(base_dir) / path
            return load_mesh_world(path, world.scale, world.offset, world.bounds)
        return World3D(
            sphere_centers=np.array([s.center for s in world.spheres]).reshape(-1, 3),
            sphere_radii=np.array([s.radius for s in world.spheres]),
            box_centers=np.array([b.center for b in world.boxes]).reshape(-1, 3),
            box_half_extents=0.5 * np.array([b.size for b in world.boxes]).reshape(-1, 3),
            box_rotations=np.array(
                [rotation_from_euler(*np.radians(b.rpy_deg)) for b in world.boxes]
            ).reshape(-1, 3, 3),
            cylinder_axes=np.array([c.center for c in world.cylinders]).reshape(-1, 2),
            cylinder_radii=np.array([c.radius for c in world.cylinders]),
            cylinder_z=np.array([c.z for c in world.cylinders]).reshape(-1, 2),
            bounds=world.bounds,
        )


#: Scans through an occupied cell without a hit before a map of a moving world frees it.
FORGET_AFTER = 3
#: Seconds without a hit before a map of a moving world frees a cell.
FORGET_TIME = 5.0
#: Seconds without progress on a passable path before the planner marks the gap blocked, for
#: layers that ask for it (``unsticks``; planner.stuck_time overrides).
STUCK_TIME = 3.0


def build_world(world: WorldConfig, base_dir: str | None = None) -> Obstacles | World3D:
    """The true obstacles: shapes, or the map file (shapes given too are an error); 3-D shapes
    or a mesh file make a :class:`~safetrack.world.three_d.World3D`."""
    if _is_3d(world):
        return build_world_3d(world, base_dir)
    planar = _build_planar_world(world, base_dir)
    if world.mover_time_offset != 0.0:
        if not isinstance(planar, MovingWorld):
            raise ScenarioError(
                "world.mover_time_offset",
                "needs movers",
                world.mover_time_offset,
                "drop it, or give world.movers",
            )
        with fields_of("world"):
            planar = dataclasses.replace(planar, time_offset=world.mover_time_offset)
    return planar


def _build_planar_world(world: WorldConfig, base_dir: str | None) -> Obstacles:
    """The planar world of :func:`build_world`, its movers' clock not yet offset."""
    if world.bounds is not None and len(world.bounds) != 4:
        raise ScenarioError(
            "world.bounds",
            "a planar world needs 4 numbers",
            list(world.bounds),
            "[xmin, ymin, xmax, ymax]",
        )
    if world.file is not None:
        if world.circles or world.polygons:
            raise ScenarioError(
                "world.file", "cannot be combined with circles/polygons", None, "use one"
            )
        path = Path(world.file)
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        with fields_of("world"):
            if path.suffix.lower() == ".world" and is_dynabarn_world(path):
                loaded = load_dynabarn_world(path, world.max_obstacle_speed, world.interpolation)
                if not world.movers:
                    return loaded
                return _with_movers(loaded.static, world, loaded.movers)
            static = load_world_file(
                path, world.resolution, world.unknown_is_free, world.boundary_wall
            )
    else:
        with fields_of("world"):
            static = World.from_shapes(
                circles=[(c.center, c.radius) for c in world.circles],
                polygons=world.polygons,
                bounds=world.bounds,
            )
    if world.movers or world.max_obstacle_speed is not None:
        return _with_movers(static, world, ())
    return static


def _with_movers(static: Obstacles, world: WorldConfig, loaded: tuple[Mover, ...]) -> MovingWorld:
    """The static obstacles and the movers of ``world.movers`` (after ``loaded`` ones)."""
    bounds = tuple(world.bounds) if world.bounds is not None else tuple(static.bounds)
    horizon = 3600.0
    movers = list(loaded)
    for i, m in enumerate(world.movers):
        key = f"world.movers.{i}"
        name = m.name or f"mover_{i}"
        given = [m.keyframes is not None, m.velocity is not None, m.random_walk is not None]
        if sum(given) != 1:
            raise ScenarioError(
                key, "needs exactly one of keyframes, velocity, random_walk", None, ""
            )
        if m.keyframes is None and m.start is None:
            raise ScenarioError(f"{key}.start", "is needed with velocity or random_walk", None, "")
        with fields_of(key):
            if m.keyframes is not None:
                keys = np.asarray(m.keyframes, dtype=float).reshape(-1, 3)
                trajectory = KeyframeTrajectory(
                    keys[:, 0], keys[:, 1:], m.duration, m.loop, world.interpolation, key
                )
            elif m.velocity is not None:
                trajectory = constant_velocity(m.start, m.velocity, horizon, key)
            else:
                walk = m.random_walk
                region = walk.region if walk.region is not None else bounds
                trajectory = random_walk(
                    m.start, walk.speed, region, walk.seed, horizon, walk.leg_time, key
                )
            movers.append(Mover(m.radius, trajectory, name))
    with fields_of("world"):
        return MovingWorld(static, tuple(movers), world.max_obstacle_speed, bounds)


def build_sensor(
    scenario: Scenario,
    world: Obstacles,
    footprint: float | None = None,
    start: np.ndarray | None = None,
) -> DistanceSensor:
    """Exact d_s on a known world, or the lidar and its safe distance estimate, both less the
    ``footprint`` (default the robot's); ``start`` is the start output (default the scenario's
    start), round which ``sensing.start_clearance`` is known free."""
    sensing = scenario.sensing
    if footprint is None:
        footprint = scenario.robot.footprint_radius
    if isinstance(sensing, Range3DSensingConfig):
        if getattr(world, "dimension", 2) != 3:
            raise ScenarioError(
                "sensing.type",
                "range3d senses a 3-D world",
                sensing.type,
                "give spheres, boxes, cylinders or a mesh, or use type: lidar",
            )
        with fields_of("sensing"):
            params = RangeSensor3DParams(
                sensing.n_azimuth, sensing.n_elevation, sensing.sensing_range
            )
            return RangeSensor3D(
                world,
                params,
                footprint,
                sensing.margin,
                sensing.trusted_range,
                sensing.scan_every,
            )
    if isinstance(sensing, LidarSensingConfig) and getattr(world, "dimension", 2) == 3:
        raise ScenarioError(
            "sensing.type",
            "a 2-D lidar cannot sense a 3-D world",
            sensing.type,
            "use type: range3d",
        )
    located = scenario.localization
    if (located.position_error > 0 or located.heading_error > 0) and not isinstance(
        sensing, LidarSensingConfig
    ):
        raise ScenarioError(
            "localization.position_error",
            "a pose estimate's error is modelled for the 2-D lidar only",
            located.position_error,
            "use sensing.type: lidar, or leave the localization errors 0",
        )
    if not isinstance(sensing, LidarSensingConfig):
        if isinstance(world, MovingWorld):
            raise ScenarioError(
                "sensing.type",
                "exact sensing knows a static world only; this one has movers",
                sensing.type,
                "use sensing.type: lidar (it sees the movers where they are)",
            )
        with fields_of("sensing"):
            return ExactDistanceSensor(world, sensing.sensing_range, footprint)
    if not 0 < sensing.fov_deg <= 360:
        raise ScenarioError(
            "sensing.fov_deg",
            "must be in (0, 360] degrees",
            sensing.fov_deg,
            "e.g. 270 for a Hokuyo UST-10LX, 360 for a full circle",
        )
    check_nonnegative("sensing.start_clearance", sensing.start_clearance, error=ScenarioError)
    rate = sensing.scan_rate
    if rate is not None and rate > 0 and sensing.sweep_time > 1.0 / rate + 1e-12:
        raise ScenarioError(
            "sensing.sweep_time",
            f"is longer than the scan period 1/scan_rate = {1.0 / sensing.scan_rate:.4g} s",
            sensing.sweep_time,
            "a lidar sweeps at most once per scan: use at most 1/sensing.scan_rate",
        )
    known_free = (0.0, 0.0, 0.0)
    if sensing.start_clearance > 0:
        centre = np.asarray(scenario.start if start is None else start, dtype=float)
        known_free = (float(centre[0]), float(centre[1]), footprint + sensing.start_clearance)
    with fields_of("sensing", {"lidar.max_range": "sensing.sensing_range", "lidar.": "sensing."}):
        lidar = LidarParams(
            n_beams=sensing.n_beams,
            fov=math.radians(sensing.fov_deg),
            angle_min=math.radians(
                sensing.angle_min_deg
                if sensing.angle_min_deg is not None
                else (-0.5 * sensing.fov_deg if sensing.fov_deg < 360.0 else 0.0)
            ),
            max_range=sensing.sensing_range,
            noise_std=sensing.noise_std,
            dropout=sensing.dropout,
            seed=sensing.seed,
            # The estimate's noise margin is the lidar's worst-case error: simulate within it.
            noise_bound=sensing.noise_k * sensing.noise_std if sensing.noise_k > 0 else math.inf,
            sweep_time=sensing.sweep_time,
            deskew=sensing.deskew,
        )
        return LidarDistanceSensor(
            world,
            lidar,
            footprint,
            sensing.margin,
            sensing.gap_margin,
            sensing.trusted_range,
            sensing.noise_k,
            math.radians(sensing.min_corner_deg),
            sensing.min_obstacle_width,
            known_free,
            sensing.scan_rate,
            sensing.latency,
            (scenario.localization.position_error, scenario.localization.heading_error),
            world.speed_bound if isinstance(world, MovingWorld) else 0.0,
        )


def build_reference(
    scenario: Scenario,
    start: np.ndarray,
    m: int,
    m1: int,
    world: Obstacles,
    margin: float,
    hit_offset: float = 0.0,
    stuck_time: float = 0.0,
) -> FixedReference | GridPlanner:
    """The fixed path, or the planner; ``margin`` is what the sensor subtracts from distances,
    ``hit_offset`` its worst range error (hits are binned that much further), ``stuck_time``
    the stuck rule's time when ``planner.stuck_time`` is not given (the layer's default)."""
    planner = scenario.planner
    if not isinstance(planner, AstarPlannerConfig):
        if scenario.path is None:
            raise ScenarioError(
                "path",
                "is required with planner type 'fixed'",
                None,
                "give the reference path, or set planner.type: astar and a goal",
            )
        with fields_of("path"):
            path = validate_path(scenario.path, m)
        check_path_start(path, start)
        if scenario.goal is not None and np.linalg.norm(path[-1] - scenario.goal) > 1e-9:
            raise ScenarioError("goal", "must be the last waypoint of path", scenario.goal, "")
        return FixedReference(path)
    if scenario.path is not None:
        raise ScenarioError(
            "path",
            "is ignored by planner type 'astar', which plans its own",
            None,
            "give only the goal, or set planner.type: fixed to follow the path",
        )
    if scenario.goal is None:
        raise ScenarioError("goal", "is required with planner type 'astar'", None, "add it")
    goal = np.array(scenario.goal, dtype=float)
    if goal.shape != (m,) or not np.all(np.isfinite(goal)):
        raise ScenarioError("goal", f"must have {m} finite coordinates", scenario.goal, "")
    mapping = scenario.mapping
    bounds = mapping.bounds or _padded_bounds(world.bounds, start, goal)
    if getattr(world, "dimension", 2) == 3:
        if len(bounds) != 6:
            raise ScenarioError(
                "mapping.bounds",
                "a 3-D map needs 6 numbers",
                list(bounds),
                "[xmin, ymin, zmin, xmax, ymax, zmax]",
            )
        with fields_of("planner"):
            lethal = margin + mapping.resolution * math.sqrt(0.75)
            grid = GridParams(mapping.resolution, lethal + mapping.inflation, lethal, False)
            params = GridPlannerParams(
                planner.replan_period,
                "numba",
                planner.inflation_cost,
                planner.smooth,
                end_when_unreachable=planner.end_when_unreachable,
            )
        return VoxelPlanner(goal, tuple(bounds), grid, params, m1)
    with fields_of("planner"):
        # Cell centres within the sensor's margin (footprint included) of a hit are impassable
        # (a hit lies anywhere in its cell: add half a cell diagonal); the paper's inflation is
        # the soft zone beyond that.
        lethal = margin + mapping.resolution * math.sqrt(0.5)
        moves = isinstance(world, MovingWorld)
        forget = mapping.forget_after
        if forget is None:
            forget = FORGET_AFTER if moves else 0
        forget_time = mapping.forget_time
        if forget_time is None:
            forget_time = FORGET_TIME if moves else math.inf
        grid = GridParams(
            mapping.resolution,
            lethal + mapping.inflation,
            lethal,
            mapping.clear_free,
            hit_offset,
            forget,
            forget_time,
        )
        params = GridPlannerParams(
            planner.replan_period,
            planner.backend,
            planner.inflation_cost,
            planner.smooth,
            planner.clearance_cost,
            planner.clearance_distance,
            stuck_time if planner.stuck_time is None else planner.stuck_time,
            planner.stuck_progress,
            planner.stuck_block,
            planner.stuck_memory,
            planner.end_when_unreachable,
        )
    return GridPlanner(goal, bounds, grid, params, m1)


def _map_bounds(
    scenario: Scenario, world: Obstacles, start: np.ndarray
) -> tuple[float, float, float, float] | None:
    """The planner's grid bounds (None without a planner or a usable goal yet)."""
    if not isinstance(scenario.planner, AstarPlannerConfig) or scenario.goal is None:
        return None
    goal = np.array(scenario.goal, dtype=float)
    if goal.shape != start.shape or not np.all(np.isfinite(goal)):
        return None
    return scenario.mapping.bounds or _padded_bounds(world.bounds, start, goal)


def _padded_bounds(
    bounds: tuple[float, ...], start: np.ndarray, goal: np.ndarray
) -> tuple[float, ...]:
    """The world's bounds grown to hold start and goal, plus 2 m (in 2-D or 3-D)."""
    dims = len(bounds) // 2
    low = [min(bounds[i], start[i], goal[i]) - 2.0 for i in range(dims)]
    high = [max(bounds[dims + i], start[i], goal[i]) + 2.0 for i in range(dims)]
    return (*low, *high)


def build_simulation_config(scenario: Scenario, footprint: float | None = None) -> SimulationConfig:
    sim = scenario.simulation
    if footprint is None:
        footprint = scenario.robot.footprint_radius
    with fields_of("simulation"):
        return SimulationConfig(
            dt=sim.dt,
            t_max=sim.t_max,
            substeps=sim.substeps,
            goal_tolerance=sim.goal_tolerance,
            footprint_radius=footprint,
            stop_on_collision=sim.stop_on_collision,
            control_delay_steps=sim.control_delay_steps,
            scan_record_period=sim.scan_record_period,
            disturbance_mode=sim.disturbance_mode,
            disturbance_seed=sim.disturbance_seed,
            control_delay=float(getattr(scenario.robot, "control_delay", 0.0)),
            localization=LocalizationParams(
                scenario.localization.position_error,
                scenario.localization.heading_error,
                scenario.localization.mode,
                scenario.localization.seed,
            ),
        )


def _mujoco_physics(scenario: Scenario, plant: Plant, world: Obstacles) -> tuple[Plant, Any]:
    """The omni robot and a static planar world moved into MuJoCo; the certificate is told the
    joints' friction as a disturbance unless ``robot.disturbance`` says more."""
    import dataclasses

    from safetrack.plant.mujoco_omni import (
        MujocoOmniPlant,
        MujocoParams,
        MujocoWorld,
        build_scene,
        identified_disturbance,
    )
    from safetrack.plant.omni import OmniRobotPlant

    sim = scenario.simulation
    if isinstance(world, World3D) and isinstance(plant, LinearPlant):
        from safetrack.plant.mujoco_3d import (
            MujocoFlyerParams,
            MujocoFlyerPlant,
            MujocoWorld3D,
            build_flyer_scene,
            identified_drag,
        )

        flyer = MujocoFlyerParams()
        if plant.maps.n_constrained != 3 or math.isinf(plant.speed_limit):
            raise ScenarioError(
                "physics",
                "mujoco flies a double integrator in R³ with robot.max_speed (forest3d's robot)",
                "mujoco",
                "give the lti robot n_constrained: 3 and robot.max_speed",
            )
        with fields_of("world"):
            scene = build_flyer_scene(
                world, plant, scenario.robot.footprint_radius, flyer, sim.dt / sim.substeps
            )
        return MujocoFlyerPlant(plant, scene, flyer, identified_drag(plant, flyer)), MujocoWorld3D(
            scene
        )
    if not isinstance(plant, OmniRobotPlant | DiffDrivePlant):
        raise ScenarioError(
            "physics",
            f"mujoco simulates the omni robot and the differential drive (not "
            f"{scenario.robot.model})",
            "mujoco",
            "use physics: safetrack for this robot",
        )
    if plant.actuator_time_constant > 0.0:
        raise ScenarioError(
            "robot.actuator_time_constant",
            "is not modelled on mujoco physics (its actuators take the force at once)",
            plant.actuator_time_constant,
            "leave it 0 with physics: mujoco, or use physics: safetrack",
        )
    if not isinstance(world, World | RasterWorld):
        raise ScenarioError(
            "physics",
            "mujoco builds static worlds only (shapes, BARN, raster maps; 3-D primitives for "
            "an lti flyer), not movers",
            "mujoco",
            "use physics: safetrack for this world",
        )
    if isinstance(plant, DiffDrivePlant):
        from safetrack.plant.mujoco_diffdrive import (
            MujocoDiffDriveParams,
            MujocoDiffDrivePlant,
            build_diffdrive_scene,
            identified_diffdrive_disturbance,
        )

        physics = MujocoDiffDriveParams()
        bound = identified_diffdrive_disturbance(plant, physics)
        scene = build_diffdrive_scene(world, plant, physics, sim.dt / sim.substeps)
        # As for the omni robot: told at least the identified bound; a push the user states is
        # applied (none beyond MuJoCo's own when the bound is what is told).
        told = plant.disturbance >= bound
        wheeled = MujocoDiffDrivePlant(
            plant.params,
            plant.model,
            plant.input_limit,
            disturbance=plant.disturbance if told else bound,
            applied_disturbance=plant.applied_disturbance if told else 0.0,
            scene=scene,
            physics=physics,
        )
        return wheeled, MujocoWorld(scene)
    params = MujocoParams()
    bound = identified_disturbance(plant, params)
    if plant.disturbance < bound:
        plant = dataclasses.replace(plant, disturbance=bound, applied_disturbance=0.0)
    scene = build_scene(
        world, plant, scenario.robot.footprint_radius, params, sim.dt / sim.substeps
    )
    return MujocoOmniPlant(plant, scene), MujocoWorld(scene)


def build(
    scenario: Scenario,
    world: Obstacles | None = None,
    method: str | None = None,
    before_checks: Callable[[ClosedLoop, np.ndarray], object] | None = None,
) -> tuple[ClosedLoop, np.ndarray]:
    """The closed loop and initial state of a scenario; see :func:`build_loop`. Errors name
    the scenario's source (e.g. its file) before the field."""
    try:
        return build_loop(scenario, world, method, before_checks)
    except InvalidParameterError as exc:
        source = scenario.source
        # (a campaign's settings label, "--set", is no source for a field that names its world
        # file, e.g. a DynaBARN mover's)
        named = getattr(scenario.world, "file", None)
        own = named is not None and source.startswith("--")
        prefixes = ("--", f"{source}:") + ((f"{Path(named).name}:",) if own else ())
        if not source or exc.field.startswith(prefixes):
            raise
        raise type(exc)(f"{source}: {exc.field}", exc.problem, exc.value, exc.fix) from None


def build_loop(
    scenario: Scenario,
    world: Obstacles | None = None,
    method: str | None = None,
    before_checks: Callable[[ClosedLoop, np.ndarray], object] | None = None,
) -> tuple[ClosedLoop, np.ndarray]:
    """The closed loop and initial state x0 = X·start (at rest at the start output).

    ``world`` replaces the scenario's own world section (e.g. a generated one); ``method``
    replaces the scenario's safety layer by a registered one with its default parameters.
    Checks the start conditions of eq. (17) (:mod:`safetrack.config.start_checks`): the
    settings first, then, once the loop is built, what needs the world's and the sensor's
    kernels; ``before_checks(loop, x0)`` runs in between (the first run compiles the layer
    there while a helper compiles the checks' kernels: :mod:`safetrack.precompile`).
    """
    plant = build_plant(scenario.robot)
    system = plant.model
    design = build_design(system, scenario.controller, scenario.robot.model, plant)
    m, m1 = system.n_outputs, plant.maps.n_constrained
    dims = world.dimension if world is not None else (3 if _is_3d(scenario.world) else 2)
    if m1 != dims:
        raise ScenarioError(
            "robot.n_constrained",
            f"a {'3-D' if dims == 3 else 'planar'} world constrains {dims} outputs: must be {dims}",
            m1,
            f"order the outputs so that the first {dims} are the position (Remark 2)",
        )
    start = np.array(scenario.start, dtype=float)
    pose = None
    if isinstance(plant, DiffDrivePlant):
        # The start is the axle's pose; the output starts at the look-ahead point.
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ScenarioError(
                "start", "must be the robot's pose [x, y, θ] (3 finite numbers)", scenario.start, ""
            )
        pose = plant.state_from_pose(*start)
        start = system.C @ plant.model_state(pose)
    if start.shape != (m,) or not np.all(np.isfinite(start)):
        raise ScenarioError("start", f"must have {m} finite coordinates", scenario.start, "")
    if world is None:
        world = build_world(scenario.world, scenario.base_dir)
    if scenario.physics == "mujoco":
        plant, world = _mujoco_physics(scenario, plant, world)
        if pose is not None:
            pose = plant.state_from_pose(*scenario.start)  # the multibody's own state
    moving = world if isinstance(world, MovingWorld) else None
    check_budget(scenario, _map_bounds(scenario, world, start))
    if method is None or method == scenario.safety.method:
        safety = make_layer(scenario.safety.method, scenario.safety.params)
    else:
        safety = make_layer(method, {}, field="--method")
    footprint = scenario.robot.footprint_radius
    certifies_body = bool(getattr(safety, "certifies_body", False))
    if isinstance(plant, DiffDrivePlant) and not certifies_body:
        # A layer that certifies only the output point needs one disc that covers the body.
        footprint = plant.body.covering_radius
    sensor = build_sensor(scenario, world, footprint, start)
    certified = bool(safety.invariants) and check_certified_sensing(
        sensor, world, scenario.safety.certified
    )
    moves = moving is not None and moving.speed_bound > 0
    if certified and moves and not getattr(safety, "handles_movers", False):
        raise ScenarioError(
            "world.max_obstacle_speed",
            f"the {safety.name} layer's argument assumes a static world; this one moves",
            round(moving.speed_bound, 6),
            "use safety.method: moving-governor, or set safety.certified: false",
        )
    if certified:
        check_true_gain(plant)
        if getattr(plant, "pushed_by", 0.0) > getattr(plant, "disturbance", 0.0):
            raise ScenarioError(
                "robot.applied_disturbance",
                "is more than the certificate is told (robot.disturbance)",
                plant.pushed_by,  # type: ignore[attr-defined]
                "raise robot.disturbance to it, or set safety.certified: false",
            )
        mismatch = float(getattr(plant, "disturbance", 0.0)) > 0 or tuple(
            getattr(plant, "input_gain", (1.0, 1.0))
        ) != (1.0, 1.0)
        if mismatch and not getattr(safety, "absorbs_mismatch", False):
            raise ScenarioError(
                "robot.disturbance",
                f"the {safety.name} layer's argument assumes the exact model; it cannot absorb "
                "a disturbance or an input-gain range",
                None,
                "use safety.method: moving-governor (its robust tube), or set "
                "safety.certified: false",
            )
    noise = getattr(sensor, "noise_k", 0.0) * getattr(
        getattr(sensor, "lidar", None), "noise_std", 0.0
    )
    # The stuck rule (liveness) is the moving governor's default in a static world; pbf keeps
    # the paper's planner, and among movers a standstill is mostly waiting for one to pass
    # (on DynaBARN the rule cost a medium world: 8 -> 7 of 15 reached).
    stuck = STUCK_TIME if getattr(safety, "unsticks", False) and moving is None else 0.0
    config = build_simulation_config(scenario, footprint)
    # The planner's impassable zone: the sensor's margins and what the layer's certificate
    # keeps beyond them (so that the gaps it plans through are ones the layer can clear).
    margin = sensor.nominal_margin
    planning_margin = getattr(safety, "planning_margin", None)
    wanted = getattr(scenario.planner, "certificate_margin", False)
    if wanted and planning_margin is not None:
        with fields_of("safety"):
            margin += planning_margin(layer_context(plant, design, sensor, config))
    reference = build_reference(scenario, start, m, m1, world, margin, noise, stuck)
    if config.localization.active:
        if not hasattr(plant, "estimated_state"):
            raise ScenarioError(
                "localization.position_error",
                "a pose estimate's error is modelled for the omni robot and the differential "
                f"drive only (not {scenario.robot.model})",
                config.localization.position_error,
                "leave the localization errors 0",
            )
        if certified and not getattr(safety, "absorbs_mismatch", False):
            raise ScenarioError(
                "localization.position_error",
                f"the {safety.name} layer's argument assumes the exact state",
                config.localization.position_error,
                "use safety.method: moving-governor, or set safety.certified: false",
            )
    lag = float(getattr(plant, "actuator_time_constant", 0.0))
    if certified and lag > 0.0:
        if not getattr(safety, "absorbs_lag", False):
            raise ScenarioError(
                "robot.actuator_time_constant",
                f"the {safety.name} layer's argument assumes the robot gets its input at once",
                lag,
                "use safety.method: moving-governor, or set safety.certified: false",
            )
        if pose is not None:
            raise ScenarioError(
                "robot.actuator_time_constant",
                "the differential drive's certificate does not take an actuator lag yet (its "
                "wheel limits and heading prediction assume the command acts at once)",
                lag,
                "leave it 0 for the diffdrive robot, or set safety.certified: false",
            )
    if config.control_delay > 0 and not getattr(safety, "predicts_delay", False):
        raise ScenarioError(
            "robot.control_delay",
            f"needs a layer that holds its input and predicts over the delay ({safety.name} "
            "does not)",
            config.control_delay,
            "use safety.method: moving-governor",
        )
    x0 = design.X @ start if pose is None else pose
    if scenario.initial_state is not None:
        if pose is not None:
            raise ScenarioError(
                "initial_state",
                "is not used by the diffdrive robot (it starts at rest at its pose)",
                None,
                "leave it out; start is the pose [x, y, θ]",
            )
        x0 = np.array(scenario.initial_state, dtype=float)
        check_initial_state(x0, start, design)
    loop = ClosedLoop(plant, design, safety, sensor, reference, config, world, certified)
    if before_checks is not None:
        before_checks(loop, x0)
    # The start is checked against the world at t = 0, the goal against the static part (a
    # mover may pass it).
    still = world if moving is None else moving.at(0.0)
    clearance = getattr(scenario.sensing, "start_clearance", 0.0)
    if clearance > 0 and not still.is_empty:
        room = float(still.clearance(start[:m1], footprint))
        if room < clearance:
            raise ScenarioError(
                "sensing.start_clearance",
                f"an obstacle is {room:.3g} m from the start's footprint, closer than stated",
                clearance,
                f"state at most {max(room, 0.0):.3g} m",
            )
    # The robot as the simulator checks its clearance: its footprint, or a body's covering discs.
    discs = [(start, footprint)]
    if pose is not None:
        centres = plant.body.centres(start[None, :], np.array([plant.heading(pose)]))
        discs = [(centre, plant.body.radius) for centre in centres]
    for centre, radius in discs:
        if moving is not None:
            check_movers_clear(moving, centre[:m1], radius)
        check_free(still, centre, radius, m1, "start")
    if moving is None or moving.static is not None:
        check_free(static_part(world), reference.goal, footprint, m1, "goal")
    heading = float(plant.heading(x0)) if hasattr(plant, "heading") else 0.0
    check_initial_margin(sensor, design, plant.model_state(x0), start, m1, heading)
    if pose is not None and certifies_body:
        check_body_margin(sensor, centres, start, heading)
    with fields_of("safety"):
        safety.validate(loop.layer_context())
    start_radius = getattr(safety, "start_radius", None)
    if start_radius is not None:
        check_tube_at_start(sensor, start, m1, heading, start_radius(loop.layer_context()))
    return loop, x0
