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
from safetrack.planner.grid_planner import GridPlannerParams, ReplanningRun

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


class VoxelPlannerRun(ReplanningRun):
    """One run: the voxel map, the current path, replanning bookkeeping."""

    _occupied = OCCUPIED

    def __init__(self, config: VoxelPlanner) -> None:
        super().__init__(config.goal, 3)
        self.config = config
        self.grid = VoxelGrid(config.grid, config.bounds)

    def _cost(self) -> np.ndarray:
        cost = np.where(self.grid.inflated, 1.0 + self.config.params.inflation_cost, 1.0)
        cost[self.grid.lethal] = np.inf
        return cost

    def _search(
        self, cost: np.ndarray, start: tuple[int, ...], goal: tuple[int, ...]
    ) -> np.ndarray:
        return astar_voxels(cost, start, goal)

    def plan(self, t: float, g: np.ndarray) -> np.ndarray:
        m1 = self.config.n_constrained
        start, goal = self._start_cell(g), self._cell_of(self.goal)
        cells, cost = self._plan_cells(self._cost(), start, goal, t)
        self._last_plan = t
        self.replans += 1
        if len(cells) == 0:
            return self._blocked(t, g)
        xyz = self.grid.centers_of(cells)
        xyz[0] = g[:m1]
        xyz[-1] = self.goal[:m1]
        xyz = xyz[_collinear_keep_3d(np.ascontiguousarray(xyz), 1e-9)]
        if self.config.params.smooth:
            xyz = shortcut_path_3d(
                np.ascontiguousarray(xyz), cost, self.grid.origin, self.grid.resolution
            )
        return self._adopt(t, g, xyz, cells)

    def update(self, t: float, g: np.ndarray, observation: Any) -> np.ndarray:
        new_cells = np.zeros((0, 3), dtype=np.int64)
        if observation is not None and hasattr(observation, "directions"):
            new_cells = self.grid.integrate(observation)
        hit = (
            len(new_cells) > 0
            and len(self._path_cells) > 0
            and bool(np.any(self.grid.lethal[tuple(self._path_cells.T)]))
        )
        if self._due(t, self.config.params.replan_period) or hit:
            return self.plan(t, g)
        return self.path

    def arrays(self) -> dict[str, np.ndarray]:
        """The final voxel map's occupied voxels and every planned path."""
        return {
            "voxel_occupied": np.argwhere(self.grid.state == OCCUPIED),
            "voxel_origin": self.grid.origin,
            "voxel_resolution": np.array(self.grid.resolution),
            **self.plan_arrays(),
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
