"""Scenario files (YAML) at the configuration edge: validated with pydantic, then turned into
the frozen library objects of a :class:`~safetrack.simulator.ClosedLoop`.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from safetrack.barrier import constrained_coordinates, lyapunov_value, parameterized_barrier
from safetrack.design import RegulatorDesign, design_output_regulator, saturation_distance_cap
from safetrack.errors import InvalidParameterError, ScenarioError
from safetrack.governor import GovernorParams
from safetrack.mapping.formats import load_world_file
from safetrack.mapping.occupancy import GridParams
from safetrack.planner.grid_planner import GridPlanner, GridPlannerParams
from safetrack.planner.reference import FixedReference, validate_path
from safetrack.plant import (
    PAPER_GAIN,
    PAPER_LYAPUNOV,
    LinearPlant,
    OmniRobotParams,
    OmniRobotPlant,
    omni_lti_system,
)
from safetrack.sensor.distance import ExactDistanceSensor
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams
from safetrack.simulator import ClosedLoop, SimulationConfig
from safetrack.system import LTISystem
from safetrack.world import Obstacles, World

Matrix = list[list[float]]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class MismatchConfig(_Strict):
    """Relative error of the controller's model: the true mass is (1 + mass)·mass, etc."""

    mass: float = Field(0.0, gt=-1)
    inertia: float = Field(0.0, gt=-1)


class RobotConfig(_Strict):
    """The plant: the paper's omnidirectional robot, or any LTI system given by A, B, C."""

    model: Literal["omni", "lti"] = "omni"
    mass: float = Field(10.0, gt=0)
    inertia: float = Field(0.2, gt=0)
    wheel_distance: float = Field(0.2, gt=0)
    wheel_radius: float = Field(0.05, gt=0)
    footprint_radius: float = Field(0.0, ge=0)
    max_acceleration: float | None = Field(None, gt=0)
    mismatch: MismatchConfig = MismatchConfig()
    A: Matrix | None = None
    B: Matrix | None = None
    C: Matrix | None = None
    n_constrained: int = Field(2, ge=1)


class LqrConfig(_Strict):
    state_weight: Matrix
    input_weight: Matrix


class ControllerConfig(_Strict):
    """K and P: "paper" (§6, omni only), explicit matrices, or designed (LQR / Lyapunov from Q).

    Left out, they are "paper" for the omni robot and designed for an LTI model.
    """

    K: Literal["paper", "lqr"] | Matrix | None = None
    P: Literal["paper", "lyapunov"] | Matrix | None = None
    Q: Matrix | None = None
    lqr: LqrConfig | None = None


class GovernorConfig(_Strict):
    l: float = 1.001
    k_g: float = 1.0
    beta: float = 25.0
    sampled_data_guard: bool = True
    saturation_aware: bool = False

    @field_validator("l")
    @classmethod
    def _l_above_one(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 1):
            raise ValueError("must be > 1 (Remark 3); use e.g. 1.001")
        return v

    @field_validator("k_g")
    @classmethod
    def _k_g_positive(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 0):
            raise ValueError("must be > 0 (Def. 2); use e.g. 1.0")
        return v

    @field_validator("beta")
    @classmethod
    def _beta_positive(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 0):
            raise ValueError("sensing range must be > 0; use e.g. 25")
        return v


class CircleConfig(_Strict):
    center: tuple[float, float]
    radius: float = Field(gt=0)


class WorldConfig(_Strict):
    """Obstacles as shapes, or a map ``file`` (ROS map YAML, MovingAI .map, BARN .world, shapes
    YAML), relative to the scenario file. ``resolution`` is for MovingAI grids [m/cell]."""

    circles: list[CircleConfig] = []
    polygons: list[list[tuple[float, float]]] = []
    bounds: tuple[float, float, float, float] | None = None
    file: str | None = None
    resolution: float | None = Field(None, gt=0)


class SensingConfig(_Strict):
    """``exact``: the true distance d_s (a known world); ``lidar``: a simulated 2-D lidar at y
    with range β = governor.beta (an unknown world)."""

    type: Literal["exact", "lidar"] = "exact"
    n_beams: int = Field(360, ge=1)
    fov_deg: float = Field(360.0, gt=0, le=360)
    angle_min_deg: float = 0.0
    noise_std: float = Field(0.0, ge=0)
    dropout: float = Field(0.0, ge=0, lt=1)
    seed: int = 0
    margin: float = Field(0.0, ge=0)
    gap_margin: bool = False
    trusted_range: float | None = Field(None, gt=0)
    noise_k: float = Field(0.0, ge=0)


class MappingConfig(_Strict):
    resolution: float = Field(0.5, gt=0)
    inflation: float = Field(0.5, ge=0)
    clear_free: bool = False
    bounds: tuple[float, float, float, float] | None = None


class PlannerConfig(_Strict):
    """``fixed``: follow ``path``; ``astar``: replan on the occupancy grid to ``goal``."""

    type: Literal["fixed", "astar"] = "fixed"
    replan_period: float = Field(1.0, gt=0)
    backend: Literal["numba", "pyastar2d"] = "numba"
    inflation_cost: float = Field(10.0, ge=0)
    smooth: bool = True


class SimulationSettings(_Strict):
    dt: float = Field(0.01, gt=0)
    t_max: float = Field(120.0, gt=0)
    substeps: int = Field(4, ge=1)
    goal_tolerance: float = Field(0.1, gt=0)
    snapshot_time: float | None = None
    stop_on_collision: bool = False
    control_delay_steps: int = Field(0, ge=0, le=1)


class Scenario(_Strict):
    """A whole experiment: robot, controller, governor, world, start, reference and timing."""

    name: str = "scenario"
    description: str = ""
    robot: RobotConfig = RobotConfig()
    controller: ControllerConfig = ControllerConfig()
    governor: GovernorConfig = GovernorConfig()
    world: WorldConfig = WorldConfig()
    sensing: SensingConfig = SensingConfig()
    mapping: MappingConfig = MappingConfig()
    planner: PlannerConfig = PlannerConfig()
    start: list[float]
    initial_state: list[float] | None = None
    path: list[list[float]] | None = None
    goal: list[float] | None = None
    simulation: SimulationSettings = SimulationSettings()
    #: Folder that relative file names in the scenario are resolved against.
    base_dir: str | None = Field(None, exclude=True)


def _format_validation_error(exc: ValidationError, source: str) -> ScenarioError:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"]) or "scenario"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
        return ScenarioError(f"{source}: {loc}", msg, None, "remove it or check its spelling")
    if err["type"] == "missing":
        return ScenarioError(f"{source}: {loc}", "is required", None, "add it")
    return ScenarioError(f"{source}: {loc}", msg, err.get("input"), "")


def parse_scenario(data: Any, source: str = "scenario") -> Scenario:
    """Validate a mapping (e.g. loaded YAML) as a :class:`Scenario`."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "must be a mapping of keys to values", type(data).__name__, "")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise _format_validation_error(exc, source) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ScenarioError(str(p), "file not found", None, "check the path") from None
    except OSError as exc:
        raise ScenarioError(str(p), f"cannot be read ({exc.strerror})", None, "") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "malformed YAML"
        raise ScenarioError(str(p), f"malformed YAML{where}: {problem}", None, "") from None
    if isinstance(data, dict) and "base_dir" not in data:
        data = {**data, "base_dir": str(p.resolve().parent)}
    return parse_scenario(data, p.name)


def builtin_scenarios() -> dict[str, str]:
    """Names and one-line descriptions of the scenarios shipped with safetrack."""
    out = {}
    for entry in sorted(resources.files("safetrack.scenarios").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            data = yaml.safe_load(entry.read_text())
            out[entry.name.removesuffix(".yaml")] = str(data.get("description", ""))
    return out


def load_builtin(name: str) -> Scenario:
    """A built-in scenario by name (see :func:`builtin_scenarios`)."""
    names = builtin_scenarios()
    if name not in names:
        raise ScenarioError(
            "--scenario",
            f"no built-in scenario named {name!r}",
            None,
            f"choose one of: {', '.join(names)}",
        )
    text = resources.files("safetrack.scenarios").joinpath(f"{name}.yaml").read_text()
    return parse_scenario(yaml.safe_load(text), name)


def _matrix(value: Any, field: str) -> np.ndarray:
    from safetrack.system import as_matrix

    try:
        return np.array(as_matrix(value, field))
    except InvalidParameterError as exc:
        raise _rewrap(exc) from None


def build_system(robot: RobotConfig) -> tuple[LTISystem, Any]:
    """The LTI model the regulator sees and the plant that realises it."""
    if robot.model == "omni":
        for key in ("A", "B", "C"):
            if getattr(robot, key) is not None:
                raise ScenarioError(
                    f"robot.{key}", "is only for model: lti", None, "remove it or set model: lti"
                )
        nominal = OmniRobotParams(
            robot.mass, robot.inertia, robot.wheel_distance, robot.wheel_radius
        )
        true = OmniRobotParams(
            robot.mass * (1 + robot.mismatch.mass),
            robot.inertia * (1 + robot.mismatch.inertia),
            robot.wheel_distance,
            robot.wheel_radius,
        )
        limit = math.inf if robot.max_acceleration is None else robot.max_acceleration
        return omni_lti_system(), OmniRobotPlant(true, nominal, max_acceleration=limit)
    missing = [k for k in ("A", "B", "C") if getattr(robot, k) is None]
    if missing:
        raise ScenarioError(f"robot.{missing[0]}", "is required for model: lti", None, "add it")
    try:
        system = LTISystem(
            _matrix(robot.A, "robot.A"), _matrix(robot.B, "robot.B"), _matrix(robot.C, "robot.C")
        )
    except InvalidParameterError as exc:
        field = exc.field if exc.field.startswith("robot.") else f"robot.{exc.field}"
        raise ScenarioError(field, exc.problem, exc.value, exc.fix) from None
    limit = math.inf if robot.max_acceleration is None else robot.max_acceleration
    return system, LinearPlant(system, max_input=limit)


def build_design(system: LTISystem, controller: ControllerConfig, model: str) -> RegulatorDesign:
    """K, P, X, U, L from the controller section (see :class:`ControllerConfig`)."""
    kwargs: dict[str, Any] = {}
    default = "paper" if model == "omni" else None
    controller = controller.model_copy(
        update={"K": controller.K or default, "P": controller.P or default}
    )
    if (controller.K == "paper" or controller.P == "paper") and model != "omni":
        raise ScenarioError(
            "controller.K" if controller.K == "paper" else "controller.P",
            "'paper' values exist only for the omni robot",
            None,
            "give a matrix, or 'lqr' / 'lyapunov' to design it",
        )
    if controller.K == "paper":
        kwargs["K"] = PAPER_GAIN
    elif isinstance(controller.K, list):
        kwargs["K"] = _matrix(controller.K, "controller.K")
    elif controller.lqr is not None:
        kwargs["lqr_state_weight"] = _matrix(controller.lqr.state_weight, "controller.lqr")
        kwargs["lqr_input_weight"] = _matrix(controller.lqr.input_weight, "controller.lqr")
    if controller.P == "paper":
        kwargs["P"] = PAPER_LYAPUNOV
    elif isinstance(controller.P, list):
        kwargs["P"] = _matrix(controller.P, "controller.P")
    elif controller.Q is not None:
        kwargs["Q"] = _matrix(controller.Q, "controller.Q")
    try:
        return design_output_regulator(system, **kwargs)
    except InvalidParameterError as exc:
        field = f"controller.{exc.field}" if exc.field in ("K", "P", "Q") else exc.field
        if field == "system":
            field = "robot (A, B, C)"
        cls = ScenarioError if type(exc) is InvalidParameterError else type(exc)
        raise cls(field, exc.problem, exc.value, exc.fix) from None


def build_world(world: WorldConfig, base_dir: str | None = None) -> Obstacles:
    """The true obstacles: shapes, or the map file (shapes given too are an error)."""
    if world.file is not None:
        if world.circles or world.polygons:
            raise ScenarioError(
                "world.file", "cannot be combined with circles/polygons", None, "use one"
            )
        path = Path(world.file)
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        return load_world_file(path, world.resolution)
    return World.from_shapes(
        circles=[(c.center, c.radius) for c in world.circles],
        polygons=world.polygons,
        bounds=world.bounds,
    )


def _rewrap(exc: InvalidParameterError) -> InvalidParameterError:
    """A plain parameter error becomes a ScenarioError; specific classes (map format,
    assumption, design) keep their class."""
    if type(exc) is not InvalidParameterError:
        return exc
    return ScenarioError(exc.field, exc.problem, exc.value, exc.fix)


def build(scenario: Scenario, world: Obstacles | None = None) -> tuple[ClosedLoop, np.ndarray]:
    """The closed loop and initial state x0 = X·start (at rest at the start output).

    ``world`` replaces the scenario's own world section (e.g. a generated one). Checks the
    conditions of Theorem 2 (eq. 17): the start is collision-free, the path starts at the start,
    and ΔE(x0, g0) > 0.
    """
    system, plant = build_system(scenario.robot)
    design = build_design(system, scenario.controller, scenario.robot.model)
    m = system.n_outputs
    m1 = scenario.robot.n_constrained
    if m1 > m:
        raise ScenarioError("robot.n_constrained", f"must be <= the {m} outputs", m1, "")
    if m1 != 2:
        raise ScenarioError(
            "robot.n_constrained",
            "obstacle worlds are planar: must be 2",
            m1,
            "order the outputs so that the first two are the position",
        )
    start = np.array(scenario.start, dtype=float)
    if start.shape != (m,):
        raise ScenarioError("start", f"must have {m} coordinates", scenario.start, "")
    if world is None:
        try:
            world = build_world(scenario.world, scenario.base_dir)
        except InvalidParameterError as exc:
            raise _rewrap(exc) from None
    gov = scenario.governor
    cap = math.inf
    if gov.saturation_aware:
        if scenario.robot.max_acceleration is None:
            raise ScenarioError(
                "governor.saturation_aware", "needs robot.max_acceleration", None, "set it"
            )
        try:
            cap = saturation_distance_cap(design, scenario.robot.max_acceleration)
        except InvalidParameterError as exc:
            raise _rewrap(exc) from None
    params = GovernorParams(gov.l, gov.k_g, gov.beta, gov.sampled_data_guard, cap)
    footprint = scenario.robot.footprint_radius
    sensor = _build_sensor(scenario, world)
    reference = _build_reference(scenario, start, m, m1, world, sensor.nominal_margin)
    goal = reference.goal
    if not world.is_empty:
        clearance = float(world.clearance(constrained_coordinates(start, m1), footprint))
        if clearance <= 0:
            raise ScenarioError(
                "start",
                f"is in collision (clearance {clearance:.3g} m)",
                scenario.start,
                "move the start into free space",
            )
        goal_clearance = float(world.clearance(constrained_coordinates(goal, m1), footprint))
        if goal_clearance <= 0:
            raise ScenarioError(
                "goal",
                f"is inside an obstacle (clearance {goal_clearance:.3g} m)",
                np.asarray(goal).tolist(),
                "move the goal into free space",
            )
    sim = scenario.simulation
    config = SimulationConfig(
        dt=sim.dt,
        t_max=sim.t_max,
        substeps=sim.substeps,
        goal_tolerance=sim.goal_tolerance,
        n_constrained=m1,
        footprint_radius=footprint,
        stop_on_collision=sim.stop_on_collision,
        control_delay_steps=sim.control_delay_steps,
    )
    x0 = design.X @ start
    if scenario.initial_state is not None:
        x0 = np.array(scenario.initial_state, dtype=float)
        if x0.shape != (system.n_states,):
            raise ScenarioError(
                "initial_state", f"must have {system.n_states} entries", scenario.initial_state, ""
            )
        if np.linalg.norm(system.C @ x0 - start) > 1e-9:
            raise ScenarioError(
                "initial_state",
                f"has output Cx0 = {(system.C @ x0).tolist()}, not the start",
                None,
                "make C·initial_state equal start (eq. 17: g0 = y(t0))",
            )
    d0 = sensor.distance(sensor.sense(start[:m1], 0), start[:m1])
    V0 = lyapunov_value(x0, start, design.X, design.P)
    de0 = float(parameterized_barrier(d0, V0, design.lipschitz))
    if not de0 > 0:
        raise ScenarioError(
            "initial_state",
            f"ΔE(x0, g0) = {de0:.3g} must be > 0 (eq. 17)",
            None,
            "start slower or further from obstacles",
        )
    loop = ClosedLoop(plant, design, params, sensor, reference, config, world)
    return loop, x0


def _build_reference(
    scenario: Scenario, start: np.ndarray, m: int, m1: int, world: Obstacles, margin: float
) -> FixedReference | GridPlanner:
    """The fixed path, or the planner; ``margin`` is what the sensor subtracts from distances."""
    planner = scenario.planner
    if planner.type == "fixed":
        if scenario.path is None:
            raise ScenarioError(
                "path",
                "is required with planner type 'fixed'",
                None,
                "give the reference path, or set planner.type: astar and a goal",
            )
        try:
            path = validate_path(scenario.path, m)
        except InvalidParameterError as exc:
            raise _rewrap(exc) from None
        if np.linalg.norm(path[0] - start) > 1e-9:
            raise ScenarioError(
                "path",
                f"must start at the start {start.tolist()} (Problem 1: r(0) = y(t0))",
                path[0].tolist(),
                "make the first waypoint equal to start",
            )
        if scenario.goal is not None and np.linalg.norm(path[-1] - scenario.goal) > 1e-9:
            raise ScenarioError("goal", "must be the last waypoint of path", scenario.goal, "")
        return FixedReference(path)
    if scenario.goal is None:
        if scenario.path is None:
            raise ScenarioError("goal", "is required with planner type 'astar'", None, "add it")
        goal = np.array(scenario.path[-1], dtype=float)
    else:
        goal = np.array(scenario.goal, dtype=float)
    if goal.shape != (m,) or not np.all(np.isfinite(goal)):
        raise ScenarioError("goal", f"must have {m} finite coordinates", scenario.goal, "")
    mapping = scenario.mapping
    bounds = mapping.bounds or _padded_bounds(world.bounds, start, goal)
    try:
        # Cell centres within the sensor's margin (footprint included) of a hit are impassable
        # (a hit lies anywhere in its cell: add half a cell diagonal); the paper's inflation is
        # the soft zone beyond that.
        lethal = margin + mapping.resolution * math.sqrt(0.5)
        grid = GridParams(
            mapping.resolution, lethal + mapping.inflation, lethal, mapping.clear_free
        )
        params = GridPlannerParams(
            planner.replan_period, planner.backend, planner.inflation_cost, planner.smooth
        )
    except InvalidParameterError as exc:
        raise _rewrap(exc) from None
    return GridPlanner(goal, bounds, grid, params, m1)


def _padded_bounds(
    bounds: tuple[float, float, float, float], start: np.ndarray, goal: np.ndarray
) -> tuple[float, float, float, float]:
    xmin = min(bounds[0], start[0], goal[0]) - 2.0
    ymin = min(bounds[1], start[1], goal[1]) - 2.0
    xmax = max(bounds[2], start[0], goal[0]) + 2.0
    ymax = max(bounds[3], start[1], goal[1]) + 2.0
    return (xmin, ymin, xmax, ymax)


def _build_sensor(scenario: Scenario, world: Obstacles) -> Any:
    sensing = scenario.sensing
    beta = scenario.governor.beta
    footprint = scenario.robot.footprint_radius
    if sensing.type == "exact":
        return ExactDistanceSensor(world, beta, footprint)
    try:
        lidar = LidarParams(
            n_beams=sensing.n_beams,
            fov=math.radians(sensing.fov_deg),
            angle_min=math.radians(sensing.angle_min_deg),
            max_range=beta,
            noise_std=sensing.noise_std,
            dropout=sensing.dropout,
            seed=sensing.seed,
        )
    except InvalidParameterError as exc:
        raise _rewrap(exc) from None
    try:
        return LidarDistanceSensor(
            world,
            lidar,
            footprint,
            sensing.margin,
            sensing.gap_margin,
            sensing.trusted_range,
            sensing.noise_k,
        )
    except InvalidParameterError as exc:
        raise _rewrap(exc) from None


def barn_scenario(world_file: str | Path, footprint_radius: float = 0.2) -> Scenario:
    """The BARN challenge protocol on one world: start (-2.25, 3) heading +y, goal 10 m ahead,
    success within 1 m, 100 s limit, a collision ends the run; lidar and an unknown map."""
    from safetrack.mapping.formats import BARN_GOAL, BARN_HEADING, BARN_START, BARN_TIME_LIMIT

    if footprint_radius < 0:
        raise ScenarioError("--footprint", "must be >= 0", footprint_radius, "")
    path = Path(world_file)
    start = [BARN_START[0], BARN_START[1], BARN_HEADING]
    return parse_scenario(
        {
            "name": f"barn-{path.stem}",
            "description": f"BARN challenge run on {path.name}",
            "robot": {"model": "omni", "footprint_radius": footprint_radius},
            "governor": {"beta": 25.0},
            "sensing": {
                "type": "lidar",
                "n_beams": 360,
                "gap_margin": True,
                "trusted_range": 3.0,
            },
            "mapping": {"resolution": 0.1, "inflation": footprint_radius + 0.15},
            "planner": {"type": "astar", "replan_period": 0.5},
            "world": {"file": str(path.resolve())},
            "start": start,
            "goal": [BARN_GOAL[0], BARN_GOAL[1], BARN_HEADING],
            "simulation": {
                "t_max": BARN_TIME_LIMIT,
                "goal_tolerance": 1.0,
                "stop_on_collision": True,
                "snapshot_time": 10.0,
            },
        },
        path.name,
    )


def barn_verdict(world_file: str | Path, summary: dict[str, Any]) -> dict[str, Any]:
    """The challenge's verdict and navigation score for a finished run."""
    from safetrack.mapping.formats import barn_reference_path, barn_score

    if summary["collisions"] > 0:
        verdict = "collision"
    elif summary["reached_goal"]:
        verdict = "success"
    else:
        verdict = "timeout"
    ref = barn_reference_path(world_file)
    score = barn_score(verdict == "success", summary["time_to_goal"], ref)
    return {"verdict": verdict, **score}
