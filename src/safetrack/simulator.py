"""The simulator: wires plant, sensor, reference, safety layer and output regulator (Fig. 1)
into the sampled closed loop (16).

:class:`ClosedLoop` is the frozen description of the diagram (Drake's System);
:class:`LoopRun` holds one run's state (its Context) and advances it with :meth:`LoopRun.step`,
so a run can be driven from outside (a Gymnasium environment, a ROS node, a notebook);
:func:`simulate` is the plain loop over it.

Timing: every control period dt the sensor is read, the reference updated, and the safety layer
answers with ḡ (and possibly a set point or a held input), held until the next sample. Within
the period the output regulator (5) acts as continuous state feedback and g follows (12) exactly;
the plant is integrated by :mod:`safetrack.plant.integrators`. The true clearance of the output is
checked at every integrator sub-step, so between samples as well as at them.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, NamedTuple

import numpy as np

from safetrack.errors import InvalidParameterError, check_nonnegative
from safetrack.governor import Status
from safetrack.governor.barrier import constrained_coordinates
from safetrack.planner.reference import ReferenceSource
from safetrack.plant.base import Plant
from safetrack.plant.integrators import delay_split, period_inputs, period_integrator
from safetrack.regulator import output_regulator_input
from safetrack.regulator.design import RegulatorDesign
from safetrack.safety.base import LayerContext, Observation, SafetyCommand, SafetyLayer
from safetrack.sensor.distance import DistanceSensor
from safetrack.sensor.localization import LocalizationParams, next_error, placed_scan
from safetrack.sensor.scan import LaserScan
from safetrack.world import Obstacles
from safetrack.world.movers import MovingWorld

log = logging.getLogger(__name__)

#: Names and meaning of the per-step record (trajectory.npz keys).
RECORD_FIELDS: dict[str, str] = {
    "t": "sample time [s]",
    "x": "plant state at the sample",
    "y": "output y = Cx",
    "g": "governor state (the regulator's set point at the sample)",
    "g_bar": "governor input ḡ held over the period (after the sampled-data guard)",
    "sigma": "path parameter σ̄ of the local projected goal (NaN when holding off-path)",
    "delta_e": "ΔE = b(x; g), eq. (10) (moving governor: its chain slack [m])",
    "distance": "measured d_s(g, O), eq. (2) (moving governor: certified d̂ at g)",
    "lyapunov": "V(x; g), eq. (8) (moving governor: V of the sampled error)",
    "radius": "local safe zone radius √(ΔE/l), eq. (14) (moving governor: error bound c_p√V)",
    "true_clearance": "least true clearance of y over the period that starts at the sample",
    "status": (
        "0 tracking, 1 holding, 2 goal reached, 3 blocked (no path on the map), "
        "4 evading (out of a tracked mover's way)"
    ),
}
#: The record fields a safety layer fills through :attr:`SafetyCommand.record` (NaN otherwise).
LAYER_FIELDS = ("sigma", "delta_e", "distance", "lyapunov", "radius")


def record_column(key: str) -> str:
    """The trajectory column of a layer's record key (its own keys get a ``layer_`` prefix)."""
    return key if key in LAYER_FIELDS else f"layer_{key}"


#: A contact while the robot moves faster than this [m/s] is the robot's fault (DynaBARN's
#: at-fault collisions; docs/moving_obstacles.md).
AT_FAULT_SPEED = 0.01
#: A run whose goal is lost for good ends when the robot rests, or this long [s] after.
LOST_GOAL_HOLD = 5.0


class Outcome(StrEnum):
    """How a run ended — one vocabulary for runs, audits, benches and BARN verdicts."""

    REACHED = "reached"
    COLLISION = "collision"
    TIMEOUT = "timeout"
    MAP_BLOCKED = "map-blocked"
    ERROR = "error"
    INTERRUPTED = "interrupted"
    INVALID_START = "invalid-start"


@dataclass(frozen=True)
class SimulationConfig:
    """Timing and termination of a run; ``scan_record_period`` [s] subsamples the scans kept in
    the record (0: keep none)."""

    dt: float = 0.01
    t_max: float = 120.0
    substeps: int = 4
    goal_tolerance: float = 0.1
    footprint_radius: float = 0.0
    stop_on_collision: bool = False
    control_delay_steps: int = 0
    scan_record_period: float = 0.1
    disturbance_mode: str = "worst"
    disturbance_seed: int = 0
    control_delay: float = 0.0
    localization: LocalizationParams = field(default_factory=LocalizationParams)

    def __post_init__(self) -> None:
        check_nonnegative("robot.control_delay", self.control_delay, "s", "e.g. 0.02")
        if self.control_delay > 0 and self.control_delay_steps:
            raise InvalidParameterError(
                "simulation.control_delay_steps",
                "cannot be combined with robot.control_delay",
                self.control_delay_steps,
                "give the delay once, in seconds, as robot.control_delay",
            )
        if self.disturbance_mode not in ("worst", "random"):
            raise InvalidParameterError(
                "simulation.disturbance_mode",
                "must be 'worst' or 'random'",
                self.disturbance_mode,
                "",
            )
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise InvalidParameterError(
                "simulation.dt", "control period must be > 0", self.dt, "use e.g. 0.01"
            )
        if not (math.isfinite(self.t_max) and self.t_max > 0):
            raise InvalidParameterError("simulation.t_max", "must be > 0", self.t_max, "")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise InvalidParameterError("simulation.substeps", "must be >= 1", self.substeps, "")
        if not (math.isfinite(self.goal_tolerance) and self.goal_tolerance > 0):
            raise InvalidParameterError(
                "simulation.goal_tolerance", "must be > 0", self.goal_tolerance, ""
            )
        if self.control_delay_steps not in (0, 1):
            raise InvalidParameterError(
                "simulation.control_delay_steps", "must be 0 or 1", self.control_delay_steps, ""
            )
        if not (math.isfinite(self.footprint_radius) and self.footprint_radius >= 0):
            raise InvalidParameterError(
                "robot.footprint_radius", "must be >= 0", self.footprint_radius, ""
            )
        if not (math.isfinite(self.scan_record_period) and self.scan_record_period >= 0):
            raise InvalidParameterError(
                "simulation.scan_record_period", "must be >= 0", self.scan_record_period, ""
            )

    @property
    def n_steps(self) -> int:
        return math.ceil(self.t_max / self.dt - 1e-9)


def layer_context(
    plant: Plant, design: RegulatorDesign, sensor: DistanceSensor, config: SimulationConfig
) -> LayerContext:
    """What a safety layer is told of the loop it runs in (the reference is not part of it)."""
    return LayerContext(
        design,
        plant.maps,
        plant.input_limit,
        sensor,
        config.dt,
        config.footprint_radius,
        plant.speed_limit,
        plant.acceleration_limit,
        config.control_delay_steps,
        getattr(plant, "diffdrive_params", None),
        float(getattr(plant, "disturbance", 0.0)),
        tuple(getattr(plant, "input_gain", (1.0, 1.0))),
        config.control_delay,
        config.localization.position_error,
        config.localization.heading_error,
        float(getattr(sensor, "obstacle_speed", 0.0)),
        float(getattr(plant, "actuator_time_constant", 0.0)),
    )


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The block diagram of Fig. 1: plant, regulator design, safety layer, sensor, reference;
    ``world`` (the true obstacles) only for checking the true clearance; ``certified`` whether
    the run carries the layer's certificate (a certifying layer whose sensing meets its
    argument; :func:`~safetrack.config.start_checks.check_certified_sensing`)."""

    plant: Plant
    design: RegulatorDesign
    safety: SafetyLayer
    sensor: DistanceSensor
    reference: ReferenceSource
    config: SimulationConfig = field(default_factory=SimulationConfig)
    world: Obstacles | None = None
    certified: bool = False

    @functools.cached_property
    def n_constrained(self) -> int:
        # (kept: the simulator asks every step, and a wrapped plant answers through __getattr__)
        return self.plant.maps.n_constrained

    def layer_context(self) -> LayerContext:
        return layer_context(self.plant, self.design, self.sensor, self.config)

    def begin(self, x0: np.ndarray, g0: np.ndarray | None = None) -> LoopRun:
        """A run from x0 with g0 = y(t0) (eq. 17) unless given; call :meth:`LoopRun.reset`."""
        return LoopRun(self, x0, g0)


@dataclass
class SimulationResult:
    """The per-step record and how the run ended.

    ``outcome`` is an :class:`Outcome`; ``incomplete_reason`` says why a record is incomplete
    (interrupted or failed). ``arrays`` holds the map, the plans and the recorded scans.
    """

    trajectory: dict[str, np.ndarray]
    outcome: Outcome
    reached_goal: bool
    time_to_goal: float | None
    wall_time_s: float
    incomplete_reason: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    #: How many of the outputs are the position (the path length is measured in them).
    n_constrained: int = 2

    @property
    def steps(self) -> int:
        return int(self.trajectory["t"].shape[0])

    def summary(self) -> dict[str, Any]:
        tr = self.trajectory
        n = self.steps
        clearance = tr["true_clearance"] if n else np.zeros(0)
        finite = clearance[np.isfinite(clearance)]
        return {
            "complete": self.incomplete_reason is None,
            "incomplete_reason": self.incomplete_reason,
            "outcome": self.outcome.value,
            "reached_goal": self.reached_goal,
            "time_to_goal": self.time_to_goal,
            "min_delta_e": _nanmin(tr["delta_e"]),
            "path_length": float(
                np.sum(np.linalg.norm(np.diff(tr["y"][:, : self.n_constrained], axis=0), axis=1))
            )
            if n
            else 0.0,
            "min_true_clearance": float(np.min(finite)) if finite.size else None,
            "collisions": int(np.count_nonzero(finite < 0)),
            "steps": n,
            "wall_time_s": self.wall_time_s,
            **self.extras,
        }


def _unwrapped(angles: np.ndarray) -> np.ndarray:
    """``np.unwrap(angles)``, without its passes when no step reaches π (it then adds 0 to
    every entry after the first, which this does too)."""
    if angles.shape[0] < 2 or not np.all(np.abs(np.diff(angles)) < math.pi):
        return np.unwrap(angles)
    out = angles.copy()
    out[1:] += 0.0
    return out


def run_outcome(stop: Outcome, status: np.ndarray, clearance: np.ndarray, dt: float) -> Outcome:
    """The outcome from why the loop stopped and what the record shows: a failed or
    interrupted run says so; any sample with negative true clearance is a collision; a run
    that ended because the goal was lost for good, or ends holding on a blocked map (over half
    of its last 5 s), is map-blocked."""
    if stop in (Outcome.ERROR, Outcome.INTERRUPTED):
        return stop
    if np.any(clearance < 0):
        return Outcome.COLLISION
    if stop in (Outcome.REACHED, Outcome.MAP_BLOCKED):
        return stop
    tail = status[-max(1, int(5.0 / dt)) :]
    if len(tail) and np.mean(tail == Status.BLOCKED) > 0.5:
        return Outcome.MAP_BLOCKED
    return Outcome.TIMEOUT


class StepResult(NamedTuple):
    """What :meth:`LoopRun.step` did: the command applied at the sample, the least true
    clearance over the period, whether the run is over, and the next observation."""

    command: SafetyCommand
    status: Status
    true_clearance: float
    done: bool
    observation: Observation | None


class TowardResult(NamedTuple):
    """What :meth:`LoopRun.step_toward` did: the periods run, the last one's status and ḡ, the
    least ``delta_e`` and true clearance over them, and the observation the next period starts
    from (the last period's own when the run ended in it)."""

    periods: int
    status: Status
    g_bar: np.ndarray
    min_delta_e: float
    min_true_clearance: float
    observation: Observation


#: The most periods :meth:`LoopRun.run` runs in one compiled call (a plan due, a scan that
#: marks new cells or the end of the run ends one sooner).
RUN_PERIODS = 200

#: A compiled loop's map and planner arguments for a run without a map (empty: none).
_NO_HITS = (
    (np.zeros((0, 0), dtype=np.int8), np.zeros(0), np.zeros(0)),
    (np.zeros(2), 1.0, 0.0, np.zeros((0, 0), dtype=np.int32), np.zeros((0, 0))),
)
_NO_STEADY = np.zeros(0)
#: A compiled loop's world arguments for the kind of world a run does not have (empty).
_NO_SHAPES = (np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)), np.zeros(0, dtype=np.int64), 0)
_NO_RASTER = (
    np.zeros((0, 0), dtype=bool),
    np.zeros((0, 0)),
    np.zeros(0, dtype=np.uint8),
    0.0,
    0.0,
    1.0,
)
_NO_RASTER[0].setflags(write=False)  # (as a RasterWorld's own cells: one signature)


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """Inside: Ctrl-C (SIGINT) is held and delivered on leaving, so a block of bookkeeping is
    never left half done (the main thread only: signals are not delivered elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[Any] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(frame))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if held:
        if callable(previous):
            previous(signal.SIGINT, held[0])
        elif previous == signal.SIG_DFL:
            raise KeyboardInterrupt


def _selects(matrix: np.ndarray) -> bool:
    """Whether each row of ``matrix`` is one 1 and zeros (its product picks entries exactly)."""
    ones = matrix == 1.0
    return bool(np.all(ones | (matrix == 0.0)) and np.all(ones.sum(axis=1) == 1))


class _Recorder:
    """Per-step rows; arrays on demand, even mid-run."""

    _ROW = ("t", "x", "y", "g", "g_bar", "true_clearance", "status")

    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []
        self.records: list[Any] = []
        self.scans: list[tuple[int, LaserScan]] = []

    def add(self, row: tuple[Any, ...], record: Any) -> None:
        """A row in the order of ``_ROW`` and the layer's record (a mapping, kept as is)."""
        self.rows.append(row)
        self.records.append(record)

    def arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        cols = list(zip(*self.rows, strict=True)) if self.rows else [()] * len(self._ROW)
        for key, values in zip(self._ROW, cols, strict=True):
            out[key] = np.array(values, dtype=np.int8 if key == "status" else float)
        keys = list(LAYER_FIELDS)
        for record in self.records:
            keys.extend(k for k in record if k not in keys)
        nan = math.nan
        for key in keys:
            values = np.array([r.get(key, nan) for r in self.records], dtype=float)
            out[record_column(key)] = values
        return {**{key: out[key] for key in RECORD_FIELDS}, **out}

    def scan_arrays(self) -> dict[str, np.ndarray]:
        """The kept scans as LaserScan fields (one row per scan; ``scan_step`` its sample)."""
        if not self.scans:
            return {}
        # Scans of different lengths (fed in from outside) are padded with NaN (invalid).
        width = max(s.n_beams for _, s in self.scans)
        ranges = np.full((len(self.scans), width), np.nan)
        for i, (_, s) in enumerate(self.scans):
            ranges[i, : s.n_beams] = s.ranges
        return {
            "scan_step": np.array([k for k, _ in self.scans], dtype=np.int64),
            "scan_stamp": np.array([s.stamp for _, s in self.scans]),
            "scan_pose": np.array([s.pose for _, s in self.scans]),
            "scan_ranges": ranges,
            "scan_n_beams": np.array([s.n_beams for _, s in self.scans], dtype=np.int64),
            "scan_angle_min": np.array([s.angle_min for _, s in self.scans]),
            "scan_angle_increment": np.array([s.angle_increment for _, s in self.scans]),
            "scan_range_min": np.array([s.range_min for _, s in self.scans]),
            "scan_range_max": np.array([s.range_max for _, s in self.scans]),
        }


def recorded_scan(arrays: dict[str, np.ndarray], step: int) -> LaserScan | None:
    """The recorded scan nearest sample ``step`` (None if the run kept none)."""
    steps = arrays.get("scan_step")
    if steps is None or len(steps) == 0:
        return None
    i = int(np.argmin(np.abs(steps - step)))
    return LaserScan(
        arrays["scan_ranges"][i, : int(arrays["scan_n_beams"][i])],
        float(arrays["scan_angle_min"][i]),
        float(arrays["scan_angle_increment"][i]),
        float(arrays["scan_range_min"][i]),
        float(arrays["scan_range_max"][i]),
        arrays["scan_pose"][i],
        float(arrays["scan_stamp"][i]),
    )


class LoopRun:
    """One run of a :class:`ClosedLoop` (its Context): plant state x, set point g, the sample
    index, the reference's and the safety layer's run objects, and the record.

    ``reset(seed)`` starts over and returns the first observation; each ``step()`` applies the
    layer's command for one control period; ``run()`` steps until the goal, a collision stop or
    t_max; ``result()`` is the record so far (also after an exception or an interrupt).
    """

    def __init__(self, loop: ClosedLoop, x0: np.ndarray, g0: np.ndarray | None = None) -> None:
        self.loop = loop
        # A lagged actuator's command starts at rest (the plant appends it to a model state).
        initial = getattr(loop.plant, "initial_state", None)
        self.x0 = np.array(x0 if initial is None else initial(x0), dtype=float)
        self.g0 = None if g0 is None else np.array(g0, dtype=float)
        cfg = loop.config
        self._advance = period_integrator(
            loop.plant, loop.design, loop.safety.governor_gain, cfg.dt, cfg.substeps
        )
        self._scan_stride = (
            max(1, round(cfg.scan_record_period / cfg.dt)) if cfg.scan_record_period > 0 else 0
        )
        self.observation: Observation | None = None
        #: step_toward's periods in one compiled call when the run is its case (False: always
        #: one step() at a time, the reference).
        self.compiled_periods = True
        self._toward: tuple[Any, ...] | None = None
        self._loop_ready: bool | None = None  # (asked once a run)
        self.reference: Any = None
        self.layer: Any = None
        self._clear(None)
        self.done = True

    # -- state ---------------------------------------------------------------------------
    def _clear(self, seed: int | None) -> None:
        """An empty record at sample 0, the state at x0 and g0."""
        self.seed = seed
        self.k = 0
        self.x = self.x0.copy()
        scene = getattr(self.loop.plant, "scene", None)
        if scene is not None:
            scene.contact_steps = 0  # a physics engine's own contact report, per run
        model_state = self.loop.plant.model_state(self.x)
        self.g = self.loop.design.system.C @ model_state if self.g0 is None else self.g0.copy()
        self.recorder = _Recorder()
        self.stop = Outcome.TIMEOUT
        self.time_to_goal: float | None = None
        self.incomplete_reason: str | None = None
        self.step_times: list[float] = []
        self._u_prev: np.ndarray | None = None
        self._last_scan: Any = None
        self._scan_every = int(getattr(self.loop.sensor, "scan_every", 1))
        # A lidar's own rate and latency: scans taken when due, used once they have arrived.
        self._scan_period = 1.0 / float(getattr(self.loop.sensor, "scan_rate", 0.0) or math.inf)
        self._latency = float(getattr(self.loop.sensor, "latency", 0.0))
        if self._latency > 0.0 and self._scan_period == 0.0:
            self._scan_period = self.loop.config.dt  # no rate given: one scan a period
        self._next_scan = 0.0
        self._in_flight: list[Any] = []
        self._localization = self.loop.config.localization
        self._pose_error = np.zeros(3) if self._localization.active else None
        self._truth: tuple[np.ndarray, np.ndarray] | None = None
        self._seen: tuple[np.ndarray, np.ndarray, np.ndarray] = (np.zeros(0),) * 3
        lidar = getattr(self.loop.sensor, "lidar", None)
        self._turning_sensor = (
            lidar is not None and not lidar.full_circle and hasattr(self.loop.plant, "heading")
        )
        # A lidar that sweeps while the robot moves: the true poses of the last sweep_time
        # (rows t, x, y, θ at every integrator sub-step), each beam cast from its own.
        self._sweep_time = float(getattr(lidar, "sweep_time", 0.0))
        self._pose_history = np.zeros((0, 4))
        self._beam_ages: np.ndarray | None = None  # each beam's age at the scan's stamp
        self.invariant_violations = 0
        self.wheel_clipping = 0.0
        # Moving obstacles: their centres at every sample, contacts while the robot moves, and
        # samples where a mover broke its speed bound (docs/moving_obstacles.md).
        world = self.loop.world
        self._moving = world if isinstance(world, MovingWorld) else None
        self._mover_rows: list[np.ndarray] = []
        self._contact_moving: list[bool] = []
        self.obstacle_speed_violations = 0
        self.obstacle_speed_seen = 0.0
        # When each mover last broke its bound, and at-fault contact samples with a mover that
        # had broken it in the second before (outside the claim: a violated assumption).
        self._mover_broke_at = np.full(
            0 if self._moving is None else len(self._moving.movers), -math.inf
        )
        self.at_fault_after_violation = 0
        self._started = time.perf_counter()
        self._wall = 0.0

    def reset(self, seed: int | None = None) -> Observation:
        """Start the run over from x0 (``seed`` replaces the sensor's noise seed)."""
        loop = self.loop
        self._clear(seed)
        self.reference = loop.reference.begin()
        self.layer = loop.safety.begin(loop.layer_context())
        self._toward = None
        self._loop_ready = None
        self._sub_positions = np.empty((loop.config.substeps + 1, loop.n_constrained))
        self._delayed = self._delay_integrators()
        self._substeps_held: dict[int, np.ndarray] = {}
        self._periods_held: dict[int, np.ndarray] = {}
        #: The last point checked (point, time, its true signed distance): the next period
        #: starts where this one ended, so its first point is not asked again.
        self._end_distance: tuple[tuple[float, ...], float, float] | None = None
        self._sent: list[np.ndarray] = []
        # A plant with a body (the differential drive) is checked over its covering discs.
        self._body = getattr(loop.plant, "body", None)
        self._certifies_body = bool(getattr(loop.safety, "certifies_body", False))
        self.done = False
        self._remember_poses(0.0, None)
        self.observation = self._observe()
        return self.observation

    def _delay_integrators(self) -> tuple[int, float, Any, Any] | None:
        """For ``control_delay`` = (n + φ)·dt: n, φ and the integrators of the period's two
        parts, [0, φ·dt) under the input of n + 1 samples ago and the rest under that of n
        samples ago (None without a delay)."""
        cfg = self.loop.config
        if cfg.control_delay <= 0.0:
            return None
        n, phi = delay_split(cfg.control_delay, cfg.dt)
        loop = self.loop
        gain = loop.safety.governor_gain

        def part(length: float) -> Any:
            steps = max(1, math.ceil(length / cfg.dt * cfg.substeps - 1e-9))
            self._delay_substeps.append((length, steps))
            return period_integrator(loop.plant, loop.design, gain, length, steps)

        self._delay_substeps: list[tuple[float, int]] = []

        first = part(phi * cfg.dt) if phi > 0.0 else None
        return n, phi, first, part((1.0 - phi) * cfg.dt)

    def _advance_delayed(
        self, g: np.ndarray, g_bar: np.ndarray, u: np.ndarray | None, extra: tuple[Any, ...]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One period under the inputs computed ``control_delay`` ago (zero before the first)."""
        if u is None:
            raise InvalidParameterError(
                "robot.control_delay",
                f"needs a layer that holds its input over the period ({self.loop.safety.name} "
                "does not)",
                self.loop.config.control_delay,
                "use safety.method: moving-governor",
            )
        assert self._delayed is not None
        n, phi, first, second = self._delayed
        self._sent.append(np.asarray(u, dtype=float))
        k = len(self._sent) - 1
        x, outputs = self.x, []
        parts = (first, second)
        for part, held in period_inputs(self._sent, k, n, phi, self._sent[0].shape[0]):
            x, g, out = parts[part](x, g, g_bar, held, *extra)
            outputs.append(out)
        return x, g, np.concatenate(outputs)

    def _disturbance(self, position: np.ndarray, k: int) -> np.ndarray | None:
        """The external planar acceleration held over period k (None without one): at the bound
        toward the nearest obstacle ("worst"; along the velocity in an empty world), or a seeded
        draw within the bound, renewed every 0.5 s ("random")."""
        bound = float(getattr(self.loop.plant, "pushed_by", 0.0))
        if bound <= 0.0:
            return None
        cfg = self.loop.config
        if cfg.disturbance_mode == "random":
            period = max(1, round(0.5 / cfg.dt))
            rng = np.random.default_rng((cfg.disturbance_seed, k // period))
            angle, size = rng.uniform(0.0, 2.0 * math.pi), rng.uniform(0.0, bound)
            return np.array([size * math.cos(angle), size * math.sin(angle)])
        direction = self._toward_obstacle(position)
        if direction is None:
            direction = self.loop.plant.maps.velocity @ self.loop.plant.model_state(self.x)
        norm = math.sqrt(float(direction @ direction))
        return bound * direction / norm if norm > 0.0 else np.zeros(2)

    def _timed_scan(self, position: np.ndarray, t: float) -> tuple[Any, bool]:
        """The newest scan that has arrived by ``t`` (taken when due at ``scan_rate``, from the
        pose of that sample, arriving ``latency`` later) and whether it is new. The run's clock
        starts with the first scan in hand (a robot waits for it, at rest)."""
        eps = 1e-9 * self.loop.config.dt
        if t + eps >= self._next_scan:
            scan = self._sense(position, t)
            if self._last_scan is None:
                self._next_scan = self._scan_period
                return scan, True
            self._in_flight.append(scan)
            while self._next_scan <= t + eps:
                self._next_scan += self._scan_period
        arrived = [s for s in self._in_flight if s.stamp + self._latency <= t + eps]
        if not arrived:
            return self._last_scan, False
        self._in_flight = [s for s in self._in_flight if s.stamp + self._latency > t + eps]
        return arrived[-1], True

    def _sense(self, position: np.ndarray, t: float) -> Any:
        """A scan from the true pose (each beam from its own over a moving sweep), placed in the
        world by the estimate when there is one."""
        if self._sweep_time > 0.0:
            scan = self.loop.sensor.sense(
                position, self.k, self.seed, t, *self._heading(), beam_poses=self._beam_poses(t)
            )
        else:
            scan = self.loop.sensor.sense(position, self.k, self.seed, t, *self._heading())
        if self._pose_error is None or not isinstance(scan, LaserScan):
            return scan
        believed = self._seen[2]
        return placed_scan(scan, believed[:2], float(self._pose_error[2]))

    def _remember_poses(self, t: float, outputs: np.ndarray | None) -> None:
        """Add the true poses of the period from ``t`` (its sub-steps' outputs; None: the
        start's, held since before the first scan) to the sweep's history."""
        if self._sweep_time <= 0.0:
            return
        m1, dt = self.loop.n_constrained, self.loop.config.dt
        if outputs is None:
            y = self.loop.design.system.C @ self.loop.plant.model_state(self.x)
            yaw = self._heading()[0] if self._turning_sensor else 0.0
            rows = np.array([[-math.inf, y[0], y[1], yaw]])
        else:
            yaw = outputs[:, m1] if self._turning_sensor else np.zeros(outputs.shape[0])
            times = t + self._substep_times(outputs.shape[0], dt)
            rows = np.column_stack([times, outputs[:, :2], yaw])
        history = np.concatenate([self._pose_history, rows])
        # Keep the sweep's window and the newest pose before it (it stands for the window's
        # first beams).
        inside = np.flatnonzero(history[:, 0] >= t + dt - self._sweep_time - 1e-9 * dt)
        first = max(int(inside[0]) - 1, 0) if inside.size else history.shape[0] - 1
        self._pose_history = history[first:]

    def _substep_times(self, rows: int, dt: float) -> np.ndarray:
        """The times after the sample of the integrator's output rows (the same every period:
        kept once computed)."""
        held = self._substeps_held.get(rows)
        if held is None:
            held = self._substeps_held[rows] = self._substep_times_of(rows, dt)
            held.setflags(write=False)
        return held

    def _clearance(self, points: np.ndarray, times: np.ndarray) -> float:
        """The least true clearance of the footprint at ``points`` (each at its time); the
        first point's distance is reused when it is the last point checked (at its time, in
        a moving world)."""
        loop = self.loop
        world = loop.world
        if world is None or world.is_empty:
            return math.inf
        known = self._end_distance
        if (
            known is not None
            and points.shape[0] > 1
            and known[0] == tuple(points[0].tolist())
            and (known[1] == times[0] or not isinstance(world, MovingWorld))
        ):
            d = _signed_distance(loop, points[1:], times[1:])
            least = min(float(d.min()), known[2])
        else:
            d = _signed_distance(loop, points, times)
            least = float(d.min())
        self._end_distance = (tuple(points[-1].tolist()), float(times[-1]), float(d[-1]))
        return least - loop.config.footprint_radius

    def _period_times(self, rows: int, dt: float) -> np.ndarray:
        """0 and :meth:`_substep_times`: the times after the sample of a period's clearance
        checks (kept once computed)."""
        held = self._periods_held.get(rows)
        if held is None:
            held = np.concatenate([[0.0], self._substep_times(rows, dt)])
            held.setflags(write=False)
            self._periods_held[rows] = held
        return held

    def _substep_times_of(self, rows: int, dt: float) -> np.ndarray:
        if self._delayed is None:
            return dt * np.arange(1, rows + 1) / rows
        times, start = [], 0.0
        for length, steps in self._delay_substeps:
            times.append(start + length * np.arange(1, steps + 1) / steps)
            start += length
        return np.concatenate(times)

    def _beam_poses(self, t: float) -> np.ndarray:
        """The true pose of each beam of a scan stamped at ``t``: beam j at t − T·(1 − j/(n−1))
        (the sweep ends with the newest beam), its origin from the latest sub-step at or before
        it and its heading interpolated between the sub-steps (a lidar's beams turn smoothly with
        the robot)."""
        if self._beam_ages is None:
            n = self.loop.sensor.lidar.n_beams
            self._beam_ages = self._sweep_time * (1.0 - np.arange(n) / max(n - 1, 1))
        times = t - self._beam_ages
        history = self._pose_history
        index = np.searchsorted(history[:, 0], times + 1e-9 * self.loop.config.dt, side="right")
        poses = history[np.maximum(index - 1, 0), 1:].copy()
        # The first row stands for the start, at rest until time 0.
        known = np.where(np.isfinite(history[:, 0]), history[:, 0], 0.0)
        # (unwrapped first: a plant may report its heading in (−π, π], as MuJoCo's quaternion)
        poses[:, 2] = np.interp(times, known, _unwrapped(history[:, 3]))
        return poses

    def _world_now(self) -> Any:
        """The true world at this sample (a moving one frozen at its time)."""
        if self._moving is not None:
            return self._moving.at(self.k * self.loop.config.dt)
        return self.loop.world

    def _toward_obstacle(self, position: np.ndarray) -> np.ndarray | None:
        """The direction from ``position`` toward the nearest obstacle (None in an empty world)."""
        world = self._world_now()
        if world is None or world.is_empty:
            return None
        h = 1e-4
        probes = position[None, :2] + h * np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])
        sd = world.signed_distance(probes)
        direction = -np.array([sd[0] - sd[1], sd[2] - sd[3]])
        return direction if float(direction @ direction) > 0.0 else None

    def _heading(self) -> tuple[float, ...]:
        """The robot's heading, for a sensor that turns with it (a partial field of view)."""
        if not self._turning_sensor:
            return ()
        return (float(self.loop.plant.heading(self.x)),)

    def _observe(self, sensed: tuple[np.ndarray, np.ndarray | None] | None = None) -> Observation:
        """The observation at this sample; ``sensed``: its scan's ranges as a compiled loop
        cast them, and the cells they occupied anew on the reference's map (None: no map)."""
        loop = self.loop
        t = self.k * loop.config.dt
        x = loop.plant.model_state(self.x)
        y = loop.design.system.C @ x
        position = constrained_coordinates(y, loop.n_constrained)
        if self._pose_error is not None:
            worst = self._localization.mode == "worst"
            toward = self._toward_obstacle(position) if worst else None
            self._pose_error = next_error(
                self._localization, self._pose_error, self.k, loop.config.dt, toward
            )
            # What the layer sees (and what places the scans): the state as the estimate has it.
            seen_state = loop.plant.estimated_state(self.x, self._pose_error)
            seen = loop.plant.model_state(seen_state)
            self._seen = (seen_state, seen, loop.design.system.C @ seen)
        # A sensor may scan every few periods (the 3-D one): in between, the last scan stands
        # (a static world: it still bounds the distance from below) and the map is not fed.
        if sensed is not None:
            scan, fresh = self._scan_from(sensed[0], y, t), True
        elif self._scan_period > 0.0 or self._latency > 0.0:
            scan, fresh = self._timed_scan(position, t)
        else:
            fresh = self._last_scan is None or self.k % self._scan_every == 0
            scan = self._sense(position, t) if fresh else self._last_scan
        self._last_scan = scan
        if isinstance(scan, LaserScan) and self._scan_stride and self.k % self._scan_stride == 0:
            self.recorder.scans.append((self.k, scan))
        if sensed is not None and sensed[1] is not None:
            path = self.reference.update_marked(t, self.g, sensed[1], scan.stamp)
        else:
            path = self.reference.update(t, self.g, scan if fresh else None)
        state = self.x
        if self._pose_error is not None:
            # The layer sees the estimate; the step checks and records the truth.
            self._truth = (x, y)
            state, x, y = self._seen
        heading = getattr(loop.plant, "heading", None)
        theta = None if heading is None else float(heading(state))
        return Observation(t, self.k, x, y, self.g, path, self.reference.goal, scan, state, theta)

    def step(self, target: np.ndarray | None = None) -> StepResult:
        """Advance one control period.

        ``target``: a point in the output space (or its constrained coordinates) that replaces
        the reference for this period — the layer then sees the straight path from g to it (the
        agent's proposal that a shield makes safe).
        """
        if self.done or self.observation is None:
            raise RuntimeError("the run is over (or not started): call reset()")
        loop, cfg = self.loop, self.loop.config
        obs = self.observation
        if target is not None:
            obs = self._with_target(obs, target)
        x, g, y, t, k = obs.x, obs.g, obs.y, obs.t, obs.step
        if self._truth is not None:
            x, y = self._truth  # what the layer saw was the estimate
        goal = obs.goal
        dy, dg = y - goal, g - goal
        tol2 = cfg.goal_tolerance**2
        at_goal = float(dy @ dy) <= tol2 and float(dg @ dg) <= tol2
        tick = time.perf_counter()
        command = self.layer.step(obs)
        self.step_times.append(time.perf_counter() - tick)
        self._check_invariants(command.record, t)
        if command.setpoint is not None:
            g = np.asarray(command.setpoint, dtype=float)
        status = Status.GOAL_REACHED if at_goal else command.status
        if status == Status.HOLDING and self.reference.status == "blocked":
            status = Status.BLOCKED
        position = constrained_coordinates(y, loop.n_constrained)
        last = at_goal or k == cfg.n_steps
        body = self._body
        if last:
            # The final sample: nothing is integrated, only the output there is checked.
            now = np.array([t])
            clearance = (
                self._clearance(position[None, :], now)
                if body is None
                else _body_clearance(
                    loop, body, position[None, :], [loop.plant.heading(self.x)], now
                )
            )
            moved = 0.0
        else:
            u = command.u_held
            if cfg.control_delay_steps:
                # One-step delay: hold over this period the input computed at the last sample.
                u_now = output_regulator_input(x, g, loop.design) if u is None else u
                u, self._u_prev = (u_now if self._u_prev is None else self._u_prev), u_now
            push = self._disturbance(position, k)
            extra = () if push is None else (push,)
            if self._delayed is None:
                x_next, g_next, outputs = self._advance(self.x, g, command.g_bar, u, *extra)
                subs = self._sub_positions
            else:
                x_next, g_next, outputs = self._advance_delayed(g, command.g_bar, u, extra)
                subs = np.empty((outputs.shape[0] + 1, loop.n_constrained))
            subs[0] = position
            subs[1:] = outputs[:, : loop.n_constrained]
            moved = 0.0
            self._remember_poses(t, outputs)
            times = t + self._period_times(outputs.shape[0], cfg.dt)
            if body is None:
                clearance = self._clearance(subs, times)
            else:
                m1 = loop.n_constrained
                headings = np.concatenate([[loop.plant.heading(self.x)], outputs[:, m1]])
                clearance = _body_clearance(loop, body, subs, headings, times)
                self._check_wheels(float(outputs[:, m1 + 1].max()), t)
            if clearance < 0:
                # Only a contact asks how fast the robot went (at-fault collisions).
                steps = np.diff(subs, axis=0)
                moved = float(np.max(np.hypot(steps[:, 0], steps[:, 1]) / np.diff(times)))
        record = command.record
        if self._pose_error is not None:
            e = self._pose_error
            estimate = {"pose_error_x": e[0], "pose_error_y": e[1], "pose_error_heading": e[2]}
            record = {**record, **estimate}
        self.recorder.add((t, self.x, y, g, command.g_bar, clearance, int(status)), record)
        speed = max(moved, self._speed_now(obs)) if clearance < 0 else 0.0
        self._record_movers(t, clearance, speed, y, last)
        if last:
            if at_goal:
                self.stop, self.time_to_goal = Outcome.REACHED, t
            return self._finish(command, status, clearance)
        self.x, self.g = x_next, g_next
        self.k += 1
        if cfg.stop_on_collision and clearance < 0:
            self.stop = Outcome.COLLISION
            return self._finish(command, status, clearance)
        if not math.isfinite(float(x_next @ x_next)):
            raise FloatingPointError(f"the plant state diverged at t = {t:.3f} s")
        if self._goal_lost(t + cfg.dt, obs):
            self.stop = Outcome.MAP_BLOCKED
            return self._finish(command, status, clearance)
        self.observation = self._observe()
        return StepResult(command, status, clearance, False, self.observation)

    def _goal_lost(self, t: float, obs: Observation) -> bool:
        """Whether the planner has lost the goal for good (no later map can reopen it) and the
        robot has come to rest, or :data:`LOST_GOAL_HOLD` has passed since: holding to the time
        limit would change nothing but the wall time."""
        lost = getattr(self.reference, "goal_lost", None)
        since = None if lost is None else lost(self.g)
        if since is None:
            return False
        if t - since < LOST_GOAL_HOLD and self._speed_now(obs) > AT_FAULT_SPEED:
            return False
        log.info("t=%.2f: the goal is unreachable for good since t=%.2f; run ends", t, since)
        return True

    def _speed_now(self, obs: Observation) -> float:
        """The robot's true planar speed at this sample."""
        x = self.loop.plant.model_state(self.x)
        v = self.loop.plant.maps.velocity @ x
        return math.sqrt(float(v @ v))

    def _record_movers(
        self, t: float, clearance: float, speed: float, y: np.ndarray, last: bool
    ) -> None:
        """A contact while the robot moves (> :data:`AT_FAULT_SPEED`) is at fault; in a moving
        world, the movers' centres at this sample, whether one breaks its speed bound over the
        period the clearance covered (to the next sample; a violated assumption, reported),
        and whether an at-fault contact's nearest mover broke it in the second before."""
        at_fault = bool(clearance < 0 and speed > AT_FAULT_SPEED)
        self._contact_moving.append(at_fault)
        world = self._moving
        if world is None:
            return
        dt = self.loop.config.dt
        if last:
            centres, seen = world.positions(t), []
        else:
            centres, after = world.positions_at(np.array([t, t + dt]))
            seen = [after]
        # Since the last sample, and over the period to the next one (its sub-steps were
        # checked against where the movers are then).
        seen += [self._mover_rows[-1]] if self._mover_rows else []
        self._mover_rows.append(centres)
        if not seen or not centres.shape[0]:
            return
        step = np.max([np.hypot(*(c - centres).T) for c in seen], axis=0) / dt
        fastest = float(step.max())
        self.obstacle_speed_seen = max(self.obstacle_speed_seen, fastest)
        broke = step > world.speed_bound * (1.0 + 1e-9) + 1e-12
        self._mover_broke_at[broke] = t
        if at_fault:
            gaps = np.hypot(*(centres - y[:2]).T) - world.radii
            if t - self._mover_broke_at[int(np.argmin(gaps))] <= 1.0:
                self.at_fault_after_violation += 1
        if np.any(broke):
            if self.obstacle_speed_violations == 0:
                log.warning(
                    "a mover moved at %.3g m/s > the bound %.3g m/s at t = %.3f s",
                    fastest,
                    world.speed_bound,
                    t,
                )
            self.obstacle_speed_violations += 1

    def _check_invariants(self, record: dict[str, Any], t: float) -> None:
        """Every invariant the layer's guarantee rests on is >= 0 at this sample (a missing or
        NaN value counts as a violation); samples with a violation are counted and the first is
        logged."""
        for key in self.loop.safety.invariants:
            value = record.get(key, math.nan)
            if not value >= 0:
                if self.invariant_violations == 0:
                    log.warning("invariant %s = %.3g < 0 at t = %.3f s", key, value, t)
                # Counted per sample (as the audit reports them), however many fail there.
                self.invariant_violations += 1
                return

    def _check_wheels(self, clipping: float, t: float) -> None:
        """A layer that certifies a differential drive's body keeps its wheels inside their
        limits: the motors must never have cut an acceleration over the period (checked at every
        RK4 evaluation, independently of the layer's own grid check); a sample where they did
        counts as an invariant violation."""
        self.wheel_clipping = max(self.wheel_clipping, clipping)
        if clipping > 1e-9 and self._certifies_body:
            if self.invariant_violations == 0:
                log.warning(
                    "the motors cut a wheel's acceleration by %.3g m/s² at t = %.3f s", clipping, t
                )
            self.invariant_violations += 1

    def _with_target(self, obs: Observation, target: np.ndarray) -> Observation:
        return obs._replace(path=np.array((obs.g, self._target_point(obs, target)), dtype=float))

    def _target_point(self, obs: Observation, target: np.ndarray) -> np.ndarray:
        """The point in the output space a target names (its coordinates over the goal's)."""
        target = np.asarray(target, dtype=float).reshape(-1)
        point = obs.goal.copy()
        if target.shape[0] not in (point.shape[0], self.loop.n_constrained):
            raise InvalidParameterError(
                "target",
                f"must have {self.loop.n_constrained} or {point.shape[0]} coordinates",
                target.shape,
                "",
            )
        point[: target.shape[0]] = target
        return point

    # -- periods toward a held target ------------------------------------------------------
    def step_toward(self, target: np.ndarray, periods: int) -> TowardResult:
        """Up to ``periods`` control periods of :meth:`step` with the same ``target`` (a
        shield holding an agent's proposal), stopping early when the run ends.

        In the common case (see :mod:`safetrack.compiled_loop`) the periods run in one
        compiled call with the same kernels, inputs and order as :meth:`step`'s, so the record
        is the same; otherwise (or with ``compiled_periods`` set False) they are :meth:`step`.
        """
        if self.done or self.observation is None:
            raise RuntimeError("the run is over (or not started): call reset()")
        if not (isinstance(periods, int) and periods >= 1):
            raise InvalidParameterError("periods", "must be a whole number >= 1", periods, "")
        plan = self._compiled_periods_now(require_ready=False)
        if plan is None:
            return self._step_toward_each(target, periods)
        return self._periods_compiled(plan, self._target_point(self.observation, target), periods)

    def _step_toward_each(self, target: np.ndarray, periods: int) -> TowardResult:
        """:meth:`step_toward` one :meth:`step` at a time."""
        delta_e = clearance = math.inf
        last = self.observation
        assert last is not None
        status, g_bar, done = Status.HOLDING, last.g, 0
        for _ in range(periods):
            out = self.step(target)
            done += 1
            status, g_bar = out.status, out.command.g_bar
            value = float(out.command.record.get("delta_e", math.inf))
            # (min's choice: the first unless the next is less, so NaN never wins)
            delta_e = value if value < delta_e else delta_e
            clearance = out.true_clearance if out.true_clearance < clearance else clearance
            if out.done:
                break
            last = out.observation
        return TowardResult(done, status, np.asarray(g_bar, dtype=float), delta_e, clearance, last)

    def _toward_plan(self) -> tuple[Any, ...] | None:
        """What :func:`safetrack.compiled_loop.periods_to_target` takes that stays the same
        over the run (from the polygons to the velocity map, then ``run`` and ``statuses``),
        or None if the run is not its case (:mod:`safetrack.compiled_loop`); made once a run."""
        if self._toward is None:
            self._toward = self._make_toward_plan() or ()
        return self._toward or None

    def _make_toward_plan(self) -> tuple[Any, ...] | None:
        import numba

        if numba.config.DISABLE_JIT:
            return None  # (pure Python: step() is the loop)
        from safetrack.planner.grid_planner import GridPlannerRun
        from safetrack.planner.reference import FixedReference
        from safetrack.plant.omni import omni_period
        from safetrack.safety.moving import _NO_POLYGONS, MovingGovernorRun
        from safetrack.sensor.lidar import LidarDistanceSensor
        from safetrack.world import RasterWorld, World
        from safetrack.world.raycast import beam_trig

        loop, cfg = self.loop, self.loop.config
        sensor, world, plant = loop.sensor, loop.world, loop.plant
        lidar = getattr(sensor, "lidar", None)
        C = np.ascontiguousarray(loop.design.system.C, dtype=float)
        velocity = np.ascontiguousarray(plant.maps.velocity, dtype=float)
        if not (
            isinstance(self.layer, MovingGovernorRun)
            and self.layer.steps_in_one_call
            and getattr(self._advance, "kernel", None) is omni_period
            and self.x.shape[0] == loop.design.system.n_states  # (no lagged actuator)
            and float(getattr(plant, "pushed_by", 0.0)) <= 0.0
            and isinstance(sensor, LidarDistanceSensor)
            and isinstance(world, (World, RasterWorld))
            and sensor.world is world
            and not world.is_empty
            and sensor.obstacle_speed == 0.0
            and lidar.full_circle
            and lidar.noise_std == 0.0
            and lidar.dropout == 0.0
            and self._sweep_time == 0.0
            and self._scan_period == 0.0
            and self._latency == 0.0
            and self._scan_every == 1
            and self._pose_error is None
            and self._delayed is None
            and not cfg.control_delay_steps
            and self._body is None
            and (isinstance(self.reference, (FixedReference, GridPlannerRun)))
            and _selects(C)
            and _selects(velocity)
        ):
            return None
        beams = (
            lidar.angle_min,
            lidar.angle_step,
            lidar.n_beams,
            lidar.max_range,
            True,
            *beam_trig(lidar.angle_min, lidar.angle_step, lidar.n_beams),
        )
        # (the loop takes both kinds of world's arrays, the other one empty: one signature)
        if isinstance(world, World):
            shapes, raster = world.kernel_arrays, _NO_RASTER
        else:
            shapes, raster = _NO_SHAPES, world.kernel_arrays
        run = np.array(
            [
                cfg.dt,
                cfg.n_steps,
                cfg.goal_tolerance**2,
                cfg.footprint_radius,
                float(cfg.stop_on_collision),
                AT_FAULT_SPEED,
                loop.n_constrained,
            ]
        )
        statuses = np.array([Status.TRACKING, Status.HOLDING, Status.GOAL_REACHED, Status.BLOCKED])
        return (
            _NO_POLYGONS,
            lidar.angles,
            lidar.directions,
            lidar.all_valid,
            sensor.estimator_constants,
            beams,
            shapes,
            raster,
            self._advance.kernel_arguments,
            C,
            velocity,
            run,
            statuses,
        )

    def _compiled_periods_now(self, require_ready: bool = True) -> tuple[Any, ...] | None:
        """:meth:`_toward_plan` and the reference's part for periods from this sample on, or
        None if they cannot run compiled now (a planner between plans only: see
        ``GridPlannerRun.steady_state``). ``require_ready``: and only once the compiled loop
        is compiled or in numba's cache (a first run does not wait ~30 s for it to compile;
        its helper compiles it for the runs after, :mod:`safetrack.precompile`)."""
        plan = self._toward_plan() if self.compiled_periods else None
        if plan is None:
            return None
        if require_ready:
            if self._loop_ready is None:
                from safetrack.precompile import loop_kernel_cached

                self._loop_ready = loop_kernel_cached()
            if not self._loop_ready:
                return None
        grid = getattr(self.reference, "grid", None)
        if grid is None:
            return (*plan, _NO_HITS, _NO_STEADY)
        steady = self.reference.steady_state()
        if steady is None:
            return None
        return (*plan, grid.hits_kernel_arguments(self.loop.sensor.lidar.angles), steady)

    def _periods_compiled(
        self, plan: tuple[Any, ...], point: np.ndarray | None, periods: int
    ) -> TowardResult:
        """Up to ``periods`` periods in one compiled call (:mod:`safetrack.compiled_loop`),
        toward ``point`` (None: along the reference's path); ``plan`` from
        :meth:`_compiled_periods_now`. Keeps their record as :meth:`step` would."""
        from safetrack.compiled_loop import (
            COLLIDED,
            DIVERGED,
            RAN,
            REACHED,
            TIMED_OUT,
            periods_to_target,
        )

        *fixed, run_array, statuses, hits, steady = plan
        planning = steady.shape[0] > 0
        cfg = self.loop.config
        obs = self.observation
        assert obs is not None
        layer_fixed, *layer_state = self.layer.one_call_state(obs)
        # (every array as the kernel's one signature has it: fresh, writable copies)
        goal = np.array(obs.goal, dtype=float)
        follow_target = point is not None
        if point is None:
            path = np.array(obs.path, dtype=float)
            arc = self.layer.path_arc_lengths(obs.path)
            point = goal
        else:
            path, arc = np.empty((2, goal.shape[0])), np.zeros(2)
        known = np.zeros(4)
        if self._end_distance is not None:
            (kx, ky), _, kd = self._end_distance
            known[:] = (kx, ky, kd, 1.0)
        ranges = obs.scan.ranges
        k0 = self.k
        # (an interrupt waits till the state and the rows agree: the record never runs past
        # the sample the run stands at, nor the kernel's in-place arrays past the record)
        with _interrupts_deferred():
            (
                n,
                ended,
                times,
                xs,
                ys,
                g_at,
                setpoints,
                clearances,
                codes,
                values,
                at_fault,
                scans,
                x,
                g,
                *layer_after,
                fallbacks,
                sent,
                new_cells,
            ) = periods_to_target(
                layer_fixed,
                *layer_state,
                *fixed,
                self.x,
                self.g,
                ranges if ranges.flags.writeable else ranges.copy(),
                k0,
                periods,
                run_array,
                goal,
                path,
                arc,
                follow_target,
                point,
                hits,
                steady,
                known,
                statuses,
            )
            layer_g, layer_w, *cert = layer_after
            self.layer.took_steps(layer_g, layer_w, tuple(cert), fallbacks)
            if planning:
                self.reference.took_periods(steady)
            self._end_distance = ((float(known[0]), float(known[1])), math.nan, float(known[2]))
            for i in range(n):
                record = self.layer.record_of(tuple(values[i].tolist()))
                self._check_invariants(record, float(times[i]))
                row = (float(times[i]), xs[i], ys[i], setpoints[i], setpoints[i])
                self.recorder.add((*row, float(clearances[i]), int(codes[i])), record)
                self._contact_moving.append(bool(at_fault[i]))
                # (the layer's step is not timed alone inside the compiled loop)
                self.step_times.append(math.nan)
            # The scans cast inside the call, kept as _observe keeps them (the last one is the
            # next observation's, kept there).
            for i in range(min(scans.shape[0], n - 1)):
                k = k0 + i + 1
                if self._scan_stride and k % self._scan_stride == 0:
                    scan = self._scan_from(scans[i].copy(), ys[i + 1], k * cfg.dt)
                    self.recorder.scans.append((k, scan))
            status = Status(int(codes[-1]))
            delta_e = math.inf
            for value in values[:, 0].tolist():
                delta_e = value if value < delta_e else delta_e
            clearance = math.inf
            for value in clearances.tolist():
                clearance = value if value < clearance else clearance
            g_bar = setpoints[-1].copy()
            if ended in (REACHED, TIMED_OUT):
                # The final sample: the state stays there (nothing integrated).
                self.x, self.g, self.k = xs[-1].copy(), g_at[-1].copy(), k0 + n - 1
                if ended == REACHED:
                    self.stop, self.time_to_goal = Outcome.REACHED, float(times[-1])
            else:
                self.x, self.g, self.k = x, g, k0 + n
        if ended == DIVERGED:
            raise FloatingPointError(f"the plant state diverged at t = {times[-1]:.3f} s")
        if ended == COLLIDED:
            self.stop = Outcome.COLLISION
        if ended == RAN:
            sensed = (scans[-1].copy(), new_cells if planning else None)
            self.observation = last = self._observe(sensed)
        else:
            command = self.layer.command_of(g_bar, sent, status, {}, tuple(values[-1].tolist()))
            self._finish(command, status, float(clearances[-1]))
            last = obs if n == 1 else self._inner_observation(k0, n - 1, times, xs, ys, g_at, scans)
            self.observation = last  # (as step() leaves it: the last period's own)
        return TowardResult(n, status, g_bar, delta_e, clearance, last)

    def _scan_from(self, ranges: np.ndarray, y: np.ndarray, stamp: float) -> LaserScan:
        """The scan a compiled loop cast from the output ``y`` at ``stamp`` (lidar.scan's)."""
        from safetrack.sensor.lidar import scan_from_ranges

        lidar = self.loop.sensor.lidar
        return scan_from_ranges(
            ranges, y, lidar, stamp, lidar.angle_min, lidar.angles, lidar.directions
        )

    def _inner_observation(
        self,
        k0: int,
        i: int,
        times: np.ndarray,
        xs: np.ndarray,
        ys: np.ndarray,
        g_at: np.ndarray,
        scans: np.ndarray,
    ) -> Observation:
        """The observation a compiled loop's period ``i`` (> 0) started from (:meth:`_observe`'s
        for that sample)."""
        t, state = float(times[i]), xs[i].copy()
        scan = self._scan_from(scans[i - 1].copy(), ys[i], t)
        # (the path in force then: the call ran on it, nothing replanned since)
        path = self.reference.path
        x = self.loop.plant.model_state(state)
        theta = float(self.loop.plant.heading(state))
        y, g = ys[i].copy(), g_at[i].copy()
        return Observation(t, k0 + i, x, y, g, path, self.reference.goal, scan, state, theta)

    def _finish(self, command: SafetyCommand, status: Status, clearance: float) -> StepResult:
        self.done = True
        self._wall = time.perf_counter() - self._started
        return StepResult(command, status, clearance, True, None)

    # -- whole runs ----------------------------------------------------------------------
    def run(
        self, on_step: Callable[[int, float], None] | None = None, seed: int | None = None
    ) -> SimulationResult:
        """Reset (with ``seed``) if not yet started, then step to the end. An exception or
        Ctrl-C does not lose the record: the result comes back marked incomplete (outcome error
        or interrupted)."""
        k = 0
        try:
            if self.observation is None:
                self.reset(seed)
            dt = self.loop.config.dt
            while not self.done:
                k = self.k
                plan = self._compiled_periods_now()
                if plan is None:
                    out = self.step()
                    if on_step is not None and not out.done:
                        on_step(k, k * dt)
                    continue
                try:
                    ran = self._periods_compiled(plan, None, RUN_PERIODS).periods
                except Exception:
                    k = self.k - 1  # (the period that failed, as step() would name it)
                    raise
                if on_step is not None:
                    for j in range(ran - 1 if self.done else ran):
                        on_step(k + j, (k + j) * dt)
        except KeyboardInterrupt:
            self._interrupted(k)
        except Exception as exc:
            if _caused_by_interrupt(exc):
                # Ctrl-C inside a compiled kernel surfaces as a SystemError ("returned a result
                # with an exception set") around the KeyboardInterrupt.
                self._interrupted(k)
            else:
                self._abort(Outcome.ERROR, f"{type(exc).__name__} at step {k}: {exc}")
                log.error("run failed at step %d: %s", k, exc)
        return self.result()

    def _interrupted(self, k: int) -> None:
        self._abort(Outcome.INTERRUPTED, f"interrupted by the user at step {k}")
        log.warning("run interrupted at step %d; keeping the record so far", k)

    def _abort(self, stop: Outcome, reason: str) -> None:
        self.stop, self.incomplete_reason = stop, reason
        self.done = True
        self._wall = time.perf_counter() - self._started

    def result(self) -> SimulationResult:
        """The record so far and how the run ended (or stands)."""
        tr = self.recorder.arrays()
        keys = [f"layer_pose_error_{a}" for a in ("x", "y", "heading")]
        if keys[0] in tr:
            # What the layer believed has its own key: the estimated pose (x, y, θ).
            error = np.column_stack([tr.pop(k) for k in keys])
            tr["pose_estimate"] = self.loop.plant.poses(tr["x"]) + error
        outcome = run_outcome(self.stop, tr["status"], tr["true_clearance"], self.loop.config.dt)
        wall = self._wall if self.done else time.perf_counter() - self._started
        result = SimulationResult(
            tr,
            outcome,
            self.stop == Outcome.REACHED,
            self.time_to_goal,
            wall,
            self.incomplete_reason,
            n_constrained=self.loop.n_constrained,
        )
        if self.reference is not None:
            result.extras.update(self.reference.report())
            result.arrays.update(self.reference.arrays())
        result.extras["certified"] = self.loop.certified
        scene = getattr(self.loop.plant, "scene", None)
        if scene is not None:
            # MuJoCo's contact list: physics steps with a robot–obstacle contact.
            result.extras["mujoco_contacts"] = int(scene.contact_steps)
        assumption = getattr(self.loop.sensor, "world_assumption", None)
        if self.loop.certified and assumption is not None:
            result.extras["world_assumption"] = {
                "min_corner_deg": math.degrees(assumption[0]),
                "min_obstacle_width": assumption[1],
            }
        if self.layer is not None:
            result.extras.update(self.layer.report())
            result.extras.update(invariant_summary(tr, self.loop.safety.invariants))
            result.extras["invariant_violations"] = self.invariant_violations
            if self._body is not None:
                result.extras["wheel_clipping_max"] = self.wheel_clipping
        times = np.array(self.step_times) * 1e6
        times = times[np.isfinite(times)]  # (NaN: a compiled loop's period, not timed alone)
        if times.size:
            result.extras["step_time_median_us"] = float(np.median(times))
            result.extras["step_time_p99_us"] = float(np.percentile(times, 99))
        result.arrays.update(self.recorder.scan_arrays())
        result.extras["at_fault_collisions"] = int(np.count_nonzero(self._contact_moving))
        if self._moving is not None:
            movers = len(self._moving.movers)
            rows = self._mover_rows
            result.arrays["obstacle_positions"] = (
                np.stack(rows) if rows else np.zeros((0, movers, 2))
            )
            result.arrays["obstacle_radii"] = self._moving.radii.copy()
            result.extras["moving_obstacles"] = {
                "movers": movers,
                "speed_bound": self._moving.speed_bound,
                "fastest_seen": self.obstacle_speed_seen,
                "speed_violations": self.obstacle_speed_violations,
                "at_fault_after_violation": self.at_fault_after_violation,
            }
        return result


def simulate(
    loop: ClosedLoop,
    x0: np.ndarray,
    g0: np.ndarray | None = None,
    on_step: Callable[[int, float], None] | None = None,
    seed: int | None = None,
    compiled_periods: bool = True,
) -> SimulationResult:
    """Run the closed loop (16) from x0 with g0 = y(t0) (eq. 17) until the goal or t_max.
    ``compiled_periods`` False steps every period in Python (:attr:`LoopRun.compiled_periods`:
    the same record, and each layer step timed alone)."""
    run = loop.begin(x0, g0)
    run.compiled_periods = compiled_periods
    return run.run(on_step, seed)


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in the exception's chain of causes."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        if isinstance(current, KeyboardInterrupt):
            return True
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return False


def invariant_summary(trajectory: dict[str, np.ndarray], keys: tuple[str, ...]) -> dict[str, Any]:
    """The least value of each invariant over the record (``min_invariant``: of all)."""
    mins: dict[str, float | None] = {}
    for key in keys:
        column = record_column(key)
        mins[key] = _nanmin(trajectory[column]) if column in trajectory else None
    present = [v for v in mins.values() if v is not None]
    return {"min_invariant": min(present) if present else None, "invariants": mins}


def _nanmin(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else None


def _signed_distance(loop: ClosedLoop, points: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The true signed distance of each point at its time (a static world ignores the time)."""
    world = loop.world
    if isinstance(world, MovingWorld):
        return world.signed_distance_at(points, times)
    return world.signed_distance(points)


def _body_clearance(
    loop: ClosedLoop, body: Any, positions: np.ndarray, headings: Any, times: np.ndarray
) -> float:
    """The least true clearance of the discs that cover a body (a lower bound on the body's)."""
    if loop.world is None or loop.world.is_empty:
        return math.inf
    centres = body.centres(positions, np.asarray(headings, dtype=float))
    # The centres come per disc, per position: each disc at its position's time.
    per_disc = centres.shape[0] // max(positions.shape[0], 1)
    return float(_signed_distance(loop, centres, np.repeat(times, per_disc)).min()) - body.radius
