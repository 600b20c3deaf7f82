"""The replanning reference source in 3-D (beyond the paper): a voxel map from the 3-D scans
and 26-connected A* on it, replanned every ``replan_period`` and when the path runs into newly
impassable voxels — :mod:`safetrack.planner.grid_planner` one dimension up."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from safetrack.mapping.occupancy import GridParams
from safetrack.mapping.voxels import OCCUPIED, VoxelGrid
from safetrack.planner.astar import astar_voxels, shortcut_path_3d
from safetrack.planner.grid_planner import GridPlannerParams

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class VoxelPlanner:
    """Configuration of the 3-D replanning reference; :meth:`begin` starts a run's state."""

    goal: np.ndarray
    bounds: tuple[float, float, float, float, float, float]
    grid: GridParams = field(default_factory=GridParams)
    params: GridPlannerParams = field(default_factory=GridPlannerParams)
    n_constrained: int = 3

    def begin(self) -> VoxelPlannerRun:
        return VoxelPlannerRun(self)


class VoxelPlannerRun:
    """One run: the voxel map, the current path, replanning bookkeeping."""

    def __init__(self, config: VoxelPlanner) -> None:
        self.config = config
        self.goal = np.asarray(config.goal, dtype=float)
        self.grid = VoxelGrid(config.grid, config.bounds)
        self.path: np.ndarray | None = None
        self._path_cells = np.zeros((0, 3), dtype=np.int64)
        self._last_plan = -math.inf
        self.status = "planning"
        self.replans = 0
        self.blocked_plans = 0
        self.history: list[tuple[float, np.ndarray]] = []

    def _cost(self) -> np.ndarray:
        cost = np.where(self.grid.inflated, 1.0 + self.config.params.inflation_cost, 1.0)
        cost[self.grid.lethal] = np.inf
        return cost

    def plan(self, t: float, g: np.ndarray) -> np.ndarray:
        m1 = self.config.n_constrained
        start = tuple(int(v) for v in self.grid.cells_of(g[None, :m1])[0])
        goal = tuple(int(v) for v in self.grid.cells_of(self.goal[None, :m1])[0])
        cost = self._cost()
        cells = astar_voxels(cost, start, goal)
        self._last_plan = t
        self.replans += 1
        if len(cells) == 0:
            self.status = "blocked"
            self.blocked_plans += 1
            self.path = g[None, :].copy()
            self._path_cells = np.zeros((0, 3), dtype=np.int64)
            log.info("t=%.2f: goal unreachable on the voxel map; governor holds", t)
            return self.path
        xyz = self.grid.centers_of(cells)
        xyz[0] = g[:m1]
        xyz[-1] = self.goal[:m1]
        xyz = xyz[_collinear_keep_3d(np.ascontiguousarray(xyz), 1e-9)]
        if self.config.params.smooth:
            xyz = shortcut_path_3d(
                np.ascontiguousarray(xyz), cost, self.grid.origin, self.grid.resolution
            )
        path = np.repeat(self.goal[None, :], len(xyz), axis=0)
        path[:, :m1] = xyz
        path[0] = g
        if len(path) == 1 or np.linalg.norm(path[-1] - path[0]) == 0:
            path = np.vstack([g, self.goal])
        self.path = path
        self._path_cells = cells
        self.status = "tracking"
        self.history.append((t, path))
        return path

    def update(self, t: float, g: np.ndarray, observation: Any) -> np.ndarray:
        new_cells = np.zeros((0, 3), dtype=np.int64)
        if observation is not None and hasattr(observation, "directions"):
            new_cells = self.grid.integrate(observation)
        due = t - self._last_plan >= self.config.params.replan_period - 1e-9
        hit = (
            len(new_cells) > 0
            and len(self._path_cells) > 0
            and bool(np.any(self.grid.lethal[tuple(self._path_cells.T)]))
        )
        if self.path is None or due or hit:
            return self.plan(t, g)
        return self.path

    def report(self) -> dict[str, Any]:
        return {"replans": self.replans, "blocked_plans": self.blocked_plans}

    def arrays(self) -> dict[str, np.ndarray]:
        """The final voxel map's occupied voxels and every planned path."""
        paths = [p for _, p in self.history] or [np.zeros((0, len(self.goal)))]
        starts = np.cumsum([0] + [len(p) for p in paths[:-1]])
        return {
            "voxel_occupied": np.argwhere(self.grid.state == OCCUPIED),
            "voxel_origin": self.grid.origin,
            "voxel_resolution": np.array(self.grid.resolution),
            "plan_times": np.array([t for t, _ in self.history]),
            "plan_starts": starts,
            "plan_points": np.vstack(paths),
        }


@numba.njit(cache=True)
def _collinear_keep_3d(points: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the waypoints to keep: interior ones on the straight line through their
    neighbours are dropped (``merge_collinear`` in 3-D)."""
    n = points.shape[0]
    keep = np.empty(n, dtype=np.int64)
    keep[0] = 0
    m = 1
    for i in range(1, n - 1):
        a = keep[m - 1]
        u = points[i] - points[a]
        v = points[i + 1] - points[i]
        cx = u[1] * v[2] - u[2] * v[1]
        cy = u[2] * v[0] - u[0] * v[2]
        cz = u[0] * v[1] - u[1] * v[0]
        cross = math.sqrt(cx * cx + cy * cy + cz * cz)
        scale = max(1.0, math.sqrt(np.dot(u, u)) * math.sqrt(np.dot(v, v)))
        if cross > tol * scale or np.dot(u, v) < 0:
            keep[m] = i
            m += 1
    keep[m] = n - 1
    return keep[: m + 1].copy()
