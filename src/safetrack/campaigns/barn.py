"""The BARN challenge protocol (Perille et al. 2020; its run.py): where a run starts and ends,
its time limit, and the navigation score. The campaign over many worlds is
:func:`safetrack.campaigns.audit.run_barn` (an audit of kind "barn").

Outcomes use the run vocabulary (:class:`~safetrack.simulator.Outcome`): the challenge's
"success" is ``reached``; a collision ends a run (``collision``); everything else scores 0.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from safetrack.config.loaders import parse_scenario
from safetrack.config.schema import Scenario
from safetrack.errors import ScenarioError, check_nonnegative
from safetrack.mapping.formats import is_dynabarn_world
from safetrack.safety import DEFAULT_LAYER

BARN_START = (-2.25, 3.0)
BARN_HEADING = math.pi / 2
BARN_GOAL = (-2.25, 13.0)
BARN_SUCCESS_RADIUS = 1.0
BARN_TIME_LIMIT = 100.0
#: T* = L / BARN_SPEED: the challenge's optimal time assumes the Jackal's 2 m/s.
BARN_SPEED = 2.0
#: The robot's acceleration limit under the protocol [m/s²]: about 0.4 g, what traction allows
#: a small wheeled robot (the challenge states none; the Jackal's motors give about this).
BARN_ACCELERATION = 4.0
#: The layer a BARN run uses unless told otherwise.
BARN_METHOD = DEFAULT_LAYER
#: DynaBARN (the challenge's run.py for worlds 300-359): start, heading, goal 20 m ahead. The
#: straight start-goal distance is the path length (run.py's GOAL_POSITION[0] -
#: INIT_POSITION[0] = -31 m is a sign slip: a relative goal minus an absolute start).
DYNABARN_START = (11.0, 0.0)
DYNABARN_HEADING = math.pi
DYNABARN_GOAL = (-9.0, 0.0)
DYNABARN_PATH_LENGTH = 20.0


def check_footprint(footprint_radius: float) -> None:
    """The robot radius of a BARN run is a finite number >= 0."""
    check_nonnegative("--footprint", footprint_radius, error=ScenarioError)


def barn_scenario(
    world_file: str | Path, footprint_radius: float = 0.2, robot: str = "omni"
) -> Scenario:
    """The BARN challenge protocol on one world: start (-2.25, 3) heading +y, goal 10 m ahead,
    success within 1 m, 100 s limit, a collision ends the run; lidar and an unknown map; the
    robot limited to 2 m/s and 4 m/s²; the moving governor. ``robot`` "diffdrive" is the
    Jackal-like differential drive (its body, not ``footprint_radius``, sets its size)."""
    from safetrack.config.schema import DiffDriveRobotConfig
    from safetrack.config.variants import robot_variant

    check_footprint(footprint_radius)
    path = Path(world_file)
    dynamic = is_dynabarn_world(path)
    origin, heading, goal = (
        (DYNABARN_START, DYNABARN_HEADING, DYNABARN_GOAL)
        if dynamic
        else (BARN_START, BARN_HEADING, BARN_GOAL)
    )
    start = [origin[0], origin[1], heading]
    if robot == "diffdrive":
        # Its body's covering discs, for the planner's inflation.
        footprint_radius = DiffDriveRobotConfig(model="diffdrive").footprint_radius
    data = robot_variant(
        {
            "name": f"barn-{path.stem}",
            "description": f"BARN challenge run on {path.name}",
            "robot": {
                "model": "omni",
                "footprint_radius": footprint_radius,
                "max_speed": BARN_SPEED,
                "max_acceleration": BARN_ACCELERATION,
            },
            "safety": {"method": BARN_METHOD},
            "sensing": {
                "type": "lidar",
                "sensing_range": 25.0,
                "n_beams": 360,
                "gap_margin": True,
                "trusted_range": 3.0,
                # BARN's obstacles are cylinders of 0.075 m radius: no corners, 0.15 m wide;
                # DynaBARN's are 0.5 m walls (right-angled corners; 0.45 m below it, as the
                # check measures the polygons to rounding) and 1 m wide movers.
                "min_corner_deg": 90.0,
                "min_obstacle_width": 0.45 if dynamic else 0.15,
            },
            "mapping": {"resolution": 0.1, "inflation": footprint_radius + 0.15},
            "planner": {"type": "astar", "replan_period": 0.5},
            "world": {"file": str(path.resolve())},
            "start": start,
            "goal": [goal[0], goal[1], heading],
            "simulation": {
                "t_max": BARN_TIME_LIMIT,
                "goal_tolerance": BARN_SUCCESS_RADIUS,
                "stop_on_collision": True,
                "snapshot_time": 10.0,
            },
        },
        robot,
    )
    return parse_scenario(data, path.name)


def barn_reference_path(world_path: str | Path) -> np.ndarray | None:
    """The challenge's reference path for world N (``path_files/path_N.npy`` beside it), in
    world coordinates; None when there is no such file."""
    p = Path(world_path)
    stem = p.stem
    if not stem.startswith("world_"):
        return None
    npy = p.parent / "path_files" / f"path_{stem.removeprefix('world_')}.npy"
    if not npy.exists():
        return None
    cells = np.load(npy)
    return np.column_stack([0.15 * cells[:, 0] - 4.575, 0.15 * cells[:, 1] + 5.075])


def barn_score(success: bool, time_s: float | None, path_xy: np.ndarray | None) -> dict[str, Any]:
    """The BARN navigation score: success · T*/clip(t, 2T*, 8T*), T* = L/(2 m/s), L the length
    of start → reference path → goal (the straight start-goal distance without a path)."""
    pts = [np.array(BARN_START)]
    if path_xy is not None and len(path_xy):
        pts.extend(path_xy)
    pts.append(np.array(BARN_GOAL))
    pts = np.vstack(pts)
    length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    return _score(length, success, time_s, "challenge" if path_xy is not None else "straight-line")


def dynabarn_score(success: bool, time_s: float | None) -> dict[str, Any]:
    """The score on a DynaBARN world: as BARN's with L the straight 20 m to the goal."""
    return _score(DYNABARN_PATH_LENGTH, success, time_s, "straight-line")


def _score(length: float, success: bool, time_s: float | None, reference: str) -> dict[str, Any]:
    """success · T*/clip(t, 2T*, 8T*) with T* = L / (2 m/s)."""
    t_star = length / BARN_SPEED
    score = 0.0
    if success and time_s is not None:
        score = t_star / float(np.clip(time_s, 2 * t_star, 8 * t_star))
    return {
        "path_length": length,
        "optimal_time": t_star,
        "score": score,
        "reference_path": reference,
    }


def barn_verdict(world_file: str | Path, summary: dict[str, Any]) -> dict[str, Any]:
    """The run's outcome and the challenge's score for a finished run (summary.json)."""
    outcome = summary["outcome"]
    if is_dynabarn_world(world_file):
        return {"outcome": outcome, **dynabarn_score(outcome == "reached", summary["time_to_goal"])}
    ref = barn_reference_path(world_file)
    score = barn_score(outcome == "reached", summary["time_to_goal"], ref)
    return {"outcome": outcome, **score}


def barn_worlds(folder: str | Path) -> tuple[str, ...]:
    """The ``world_N.world`` files of a folder, by N; raises if there are none."""
    root = Path(folder)
    if not root.is_dir():
        raise ScenarioError(
            "DIR", "is not a folder", str(folder), "give the folder of world_N.world"
        )
    found = []
    for p in root.glob("world_*.world"):
        suffix = p.stem.removeprefix("world_")
        if suffix.isdigit():
            found.append((int(suffix), str(p)))
    if not found:
        raise ScenarioError("DIR", "holds no world_N.world file", str(folder), "")
    return tuple(p for _, p in sorted(found))


def barn_aggregates(rows: list[dict[str, Any]]) -> dict[str, float | int]:
    """The challenge's report (its report_test.py): means over all runs of the run time, the
    metric (score), success, collision and timeout (anything else that is not a success)."""

    def value(r: dict[str, Any], key: str) -> float:
        v = r.get(key)
        return 0.0 if v in (None, "") else float(v)

    n = len(rows)
    if n == 0:
        return {"runs": 0}
    success = [r["outcome"] == "reached" for r in rows]
    collision = [r["outcome"] == "collision" for r in rows]
    return {
        "runs": n,
        "avg_time": sum(value(r, "run_time") for r in rows) / n,
        "avg_metric": sum(value(r, "barn_score") for r in rows) / n,
        "avg_success": sum(success) / n,
        "avg_collision": sum(collision) / n,
        "avg_timeout": sum(not s and not c for s, c in zip(success, collision, strict=True)) / n,
        # Not the challenge's either: contacts while the robot moved (> 1 cm/s).
        "at_fault_collisions": sum(int(value(r, "at_fault_collisions") > 0) for r in rows),
        # Not the challenge's: runs that failed with an error count as timeouts there; say so.
        "errors": sum(r["outcome"] == "error" for r in rows),
        # A physics engine's own report: runs whose MuJoCo contact list touched an obstacle.
        **(
            {"mujoco_contact_runs": sum(int(value(r, "mujoco_contacts") > 0) for r in rows)}
            if any(r.get("mujoco_contacts") not in (None, "") for r in rows)
            else {}
        ),
    }


def format_barn_aggregates(method: str, agg: dict[str, float | int]) -> str:
    """One line per method, as the challenge prints it."""
    return (
        f"{method}: Avg Time: {agg['avg_time']:.4f}, Avg Metric: {agg['avg_metric']:.4f}, "
        f"Avg Success: {agg['avg_success']:.4f}, Avg Collision: {agg['avg_collision']:.4f}, "
        f"Avg Timeout: {agg['avg_timeout']:.4f} ({agg['runs']} worlds"
        f", {agg.get('at_fault_collisions', 0)} with an at-fault collision"
        + (
            f", {agg['mujoco_contact_runs']} with a contact in MuJoCo's list"
            if "mujoco_contact_runs" in agg
            else ""
        )
        + ")"
        + (
            f"; {agg['errors']} runs FAILED with an error (see runs.csv)"
            if agg.get("errors")
            else ""
        )
    )
