"""The BARN challenge protocol (Perille et al. 2020; its run.py): where a run starts and ends,
its time limit, and the navigation score.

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
from safetrack.errors import ScenarioError

BARN_START = (-2.25, 3.0)
BARN_HEADING = math.pi / 2
BARN_GOAL = (-2.25, 13.0)
BARN_SUCCESS_RADIUS = 1.0
BARN_TIME_LIMIT = 100.0
#: T* = L / BARN_SPEED: the challenge's optimal time assumes the Jackal's 2 m/s.
BARN_SPEED = 2.0


def barn_scenario(world_file: str | Path, footprint_radius: float = 0.2) -> Scenario:
    """The BARN challenge protocol on one world: start (-2.25, 3) heading +y, goal 10 m ahead,
    success within 1 m, 100 s limit, a collision ends the run; lidar and an unknown map."""
    if not (math.isfinite(footprint_radius) and footprint_radius >= 0):
        raise ScenarioError("--footprint", "must be a finite number >= 0", footprint_radius, "")
    path = Path(world_file)
    start = [BARN_START[0], BARN_START[1], BARN_HEADING]
    return parse_scenario(
        {
            "name": f"barn-{path.stem}",
            "description": f"BARN challenge run on {path.name}",
            "robot": {"model": "omni", "footprint_radius": footprint_radius},
            "safety": {"method": "pbf"},
            "sensing": {
                "type": "lidar",
                "sensing_range": 25.0,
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
                "goal_tolerance": BARN_SUCCESS_RADIUS,
                "stop_on_collision": True,
                "snapshot_time": 10.0,
            },
        },
        path.name,
    )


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
    t_star = length / BARN_SPEED
    score = 0.0
    if success and time_s is not None:
        score = t_star / float(np.clip(time_s, 2 * t_star, 8 * t_star))
    return {
        "path_length": length,
        "optimal_time": t_star,
        "score": score,
        "reference_path": "challenge" if path_xy is not None else "straight-line",
    }


def barn_verdict(world_file: str | Path, summary: dict[str, Any]) -> dict[str, Any]:
    """The run's outcome and the challenge's score for a finished run (summary.json)."""
    outcome = summary["outcome"]
    ref = barn_reference_path(world_file)
    score = barn_score(outcome == "reached", summary["time_to_goal"], ref)
    return {"outcome": outcome, **score}
