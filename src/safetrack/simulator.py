"""The simulator: wires plant, sensor, reference, governor and output regulator (Fig. 1) into
the sampled closed loop (16).

Timing: every control period dt the sensor is read, the reference updated, and the governor
computes ḡ, held until the next sample. Within the period the output regulator (5) acts as
continuous state feedback and g follows (12) exactly (it has a closed form with ḡ held); the
plant is integrated by classical RK4 with ``substeps`` steps per period. The true clearance of the
output is checked at every RK4 sub-step, so between samples as well as at them.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safetrack.barrier import constrained_coordinates, lyapunov_value
from safetrack.design import RegulatorDesign
from safetrack.errors import InvalidParameterError
from safetrack.governor import (
    GovernorDecision,
    GovernorParams,
    Status,
    carried_distance,
    governor_decision,
    path_arc_lengths,
)
from safetrack.planner.reference import ReferenceSource
from safetrack.plant.base import Plant
from safetrack.regulator import output_regulator_input
from safetrack.sensor.distance import DistanceSensor
from safetrack.world import Obstacles

log = logging.getLogger(__name__)

#: Names and meaning of the per-step record (trajectory.npz keys).
RECORD_FIELDS: dict[str, str] = {
    "t": "sample time [s]",
    "x": "plant state at the sample",
    "y": "output y = Cx",
    "g": "governor state",
    "g_bar": "governor input ḡ held over the period (after the sampled-data guard)",
    "sigma": "path parameter σ̄ of the local projected goal (NaN when holding off-path)",
    "delta_e": "ΔE = b(x; g), eq. (10)",
    "distance": "measured d_s(g, O), eq. (2)",
    "lyapunov": "V(x; g), eq. (8)",
    "radius": "local safe zone radius √(ΔE/l), eq. (14)",
    "true_clearance": "least true clearance of y over the period that starts at the sample",
    "status": "0 tracking, 1 holding, 2 goal reached, 3 blocked (no path on the map)",
}


@dataclass(frozen=True)
class SimulationConfig:
    """Timing and termination of a run."""

    dt: float = 0.01
    t_max: float = 120.0
    substeps: int = 4
    goal_tolerance: float = 0.1
    n_constrained: int = 2
    footprint_radius: float = 0.0
    stop_on_collision: bool = False
    control_delay_steps: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise InvalidParameterError(
                "simulation.dt", "control period must be > 0", self.dt, "use e.g. 0.01"
            )
        if not (math.isfinite(self.t_max) and self.t_max > 0):
            raise InvalidParameterError("simulation.t_max", "must be > 0", self.t_max, "")
        if self.substeps < 1:
            raise InvalidParameterError("simulation.substeps", "must be >= 1", self.substeps, "")
        if not self.goal_tolerance > 0:
            raise InvalidParameterError(
                "simulation.goal_tolerance", "must be > 0", self.goal_tolerance, ""
            )
        if self.control_delay_steps not in (0, 1):
            raise InvalidParameterError(
                "simulation.control_delay_steps", "must be 0 or 1", self.control_delay_steps, ""
            )
        if self.footprint_radius < 0:
            raise InvalidParameterError(
                "robot.footprint_radius", "must be >= 0", self.footprint_radius, ""
            )


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The block diagram of Fig. 1: which plant, regulator, governor, sensor and reference."""

    plant: Plant
    design: RegulatorDesign
    governor: GovernorParams
    sensor: DistanceSensor
    reference: ReferenceSource
    config: SimulationConfig = field(default_factory=SimulationConfig)
    world: Obstacles | None = None
    #: A baseline safety layer (safetrack.baselines) in place of the PBF governor; None: PBF.
    method: Any = None


@dataclass
class SimulationResult:
    """The per-step record and how the run ended.

    ``termination`` is one of ``goal_reached``, ``timeout``, ``collision`` (only with
    ``stop_on_collision``), ``interrupted``, ``error``; the last two mark the record as
    incomplete, with the reason in ``incomplete_reason``.
    """

    trajectory: dict[str, np.ndarray]
    termination: str
    time_to_goal: float | None
    wall_time_s: float
    incomplete_reason: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def reached_goal(self) -> bool:
        return self.termination == "goal_reached"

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
            "termination": self.termination,
            "reached_goal": self.reached_goal,
            "time_to_goal": self.time_to_goal,
            "min_delta_e": _nanmin(tr["delta_e"]),
            "path_length": float(np.sum(np.linalg.norm(np.diff(tr["y"][:, :2], axis=0), axis=1)))
            if n
            else 0.0,
            "min_true_clearance": float(np.min(finite)) if finite.size else None,
            "collisions": int(np.count_nonzero(finite < 0)),
            "steps": n,
            "wall_time_s": self.wall_time_s,
            **self.extras,
        }


class _Recorder:
    """Collects per-step rows; turns them into arrays whenever asked, even mid-run."""

    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []

    def add(self, *row: Any) -> None:
        """One row, its values in the order of :data:`RECORD_FIELDS`."""
        self.rows.append(row)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        columns = list(zip(*self.rows, strict=True)) if self.rows else [()] * len(RECORD_FIELDS)
        for key, values in zip(RECORD_FIELDS, columns, strict=True):
            dtype = np.int8 if key == "status" else float
            out[key] = np.array(values, dtype=dtype)
        return out


def simulate(
    loop: ClosedLoop,
    x0: np.ndarray,
    g0: np.ndarray | None = None,
    on_step: Callable[[int, float], None] | None = None,
) -> SimulationResult:
    """Run the closed loop (16) from x0 with g0 = y(t0) (eq. 17) until the goal or t_max.

    An exception or Ctrl-C mid-run does not lose the record: the result comes back marked
    incomplete (``termination`` "error" or "interrupted") with the rows finished so far.
    """
    cfg = loop.config
    design = loop.design
    C = design.system.C
    m1 = cfg.n_constrained
    x = np.array(x0, dtype=float)
    g = C @ x if g0 is None else np.array(g0, dtype=float)
    rec = _Recorder()
    reference = loop.reference.begin()
    advance = loop.plant.period_integrator(design, loop.governor.k_g, cfg.dt, cfg.substeps)
    n_steps = math.ceil(cfg.t_max / cfg.dt - 1e-9)
    termination, reason, time_to_goal = "timeout", None, None
    started = time.perf_counter()
    k = 0
    last_path: np.ndarray | None = None
    u_prev: np.ndarray | None = None
    prev_distance: float | None = None
    step_times: list[float] = []
    method_run = None if loop.method is None else loop.method.begin(loop)
    prev_position = np.zeros(m1)
    tol2 = cfg.goal_tolerance**2
    sub_positions = np.empty((cfg.substeps + 1, m1))
    arc = np.zeros(0)
    try:
        for k in range(n_steps + 1):
            t = k * cfg.dt
            y = C @ x
            position = constrained_coordinates(y, m1)
            observation = loop.sensor.sense(position, k)
            path = reference.update(t, g, observation)
            if path is not last_path:
                last_path, arc = path, path_arc_lengths(path)
            g_position = constrained_coordinates(g, m1)
            distance = loop.sensor.distance(observation, g_position)
            if loop.governor.carry_distance and prev_distance is not None:
                step = g_position - prev_position
                distance = carried_distance(distance, prev_distance, math.sqrt(float(step @ step)))
            distance = min(distance, loop.governor.distance_cap)
            prev_distance, prev_position = distance, g_position
            V = float(lyapunov_value(x, g, design.X, design.P))
            goal = reference.goal
            dy, dg = y - goal, g - goal
            at_goal = float(dy @ dy) <= tol2 and float(dg @ dg) <= tol2
            held: np.ndarray | None = None
            tick = time.perf_counter()
            if method_run is None:
                decision = governor_decision(
                    path,
                    g,
                    distance,
                    V,
                    design.lipschitz,
                    design.x_gain,
                    loop.governor,
                    cfg.dt,
                    arc,
                )
            else:
                # A baseline safety layer in the governor's place: it sets the regulator's set
                # point directly (and may hold an input); the PBF terms do not apply.
                command = method_run.step(t, x, path, observation)
                g = command.g_ref
                held = command.u_held
                decision = GovernorDecision(g, math.nan, math.nan, math.nan, Status.TRACKING)
            step_times.append(time.perf_counter() - tick)
            status = Status.GOAL_REACHED if at_goal else decision.status
            if status == Status.HOLDING and reference.status == "blocked":
                status = Status.BLOCKED
            row = (
                t,
                x,
                y,
                g,
                decision.g_bar,
                decision.sigma,
                decision.delta_e,
                distance,
                V,
                decision.radius,
            )
            if at_goal or k == n_steps:
                clearance = _clearance(loop, cfg, position[None, :])
                rec.add(*row, clearance, int(status))
                if at_goal:
                    termination, time_to_goal = "goal_reached", t
                break
            if held is not None:
                x_next, g_next, outputs = advance(x, g, decision.g_bar, held)
            elif cfg.control_delay_steps:
                # One-step delay: hold over this period the input computed at the last sample.
                u_now = output_regulator_input(x, g, design)
                u_applied = u_now if u_prev is None else u_prev
                u_prev = u_now
                x_next, g_next, outputs = advance(x, g, decision.g_bar, u_applied)
            else:
                x_next, g_next, outputs = advance(x, g, decision.g_bar)
            sub_positions[0] = position
            sub_positions[1:] = outputs[:, :m1]
            clearance = _clearance(loop, cfg, sub_positions)
            rec.add(*row, clearance, int(status))
            x, g = x_next, g_next
            if cfg.stop_on_collision and clearance < 0:
                termination = "collision"
                break
            if not math.isfinite(float(x @ x)):
                raise FloatingPointError(f"the plant state diverged at t = {t:.3f} s")
            if on_step is not None:
                on_step(k, t)
    except KeyboardInterrupt:
        termination, reason = "interrupted", f"interrupted by the user at step {k}"
        log.warning("run interrupted at step %d; keeping the record so far", k)
    except Exception as exc:
        termination, reason = "error", f"{type(exc).__name__} at step {k}: {exc}"
        log.error("run failed at step %d: %s", k, exc)
    wall = time.perf_counter() - started
    result = SimulationResult(rec.arrays(), termination, time_to_goal, wall, reason)
    if hasattr(reference, "report"):
        result.extras.update(reference.report())
    if method_run is not None and hasattr(method_run, "report"):
        result.extras.update(method_run.report())
    if step_times:
        times = np.array(step_times) * 1e6
        result.extras["step_time_median_us"] = float(np.median(times))
        result.extras["step_time_p99_us"] = float(np.percentile(times, 99))
    if hasattr(reference, "arrays"):
        result.arrays.update(reference.arrays())
    return result


def _nanmin(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else None


def _clearance(loop: ClosedLoop, cfg: SimulationConfig, positions: np.ndarray) -> float:
    if loop.world is None or loop.world.is_empty:
        return math.inf
    return float(loop.world.signed_distance(positions).min()) - cfg.footprint_radius
