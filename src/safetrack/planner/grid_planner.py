"""Replanning on the growing occupancy grid (§6, Remark 1): A* from the governor to the goal,
periodically and at once when the current path runs into newly occupied cells."""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.mapping.occupancy import OCCUPIED, GridParams, OccupancyGrid
from safetrack.planner.astar import (
    astar_grid,
    astar_pyastar2d,
    merge_collinear,
    shortcut_path,
)
from safetrack.sensor.scan import LaserScan

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GridPlannerParams:
    """Replanning period [s], the A* backend, and the extra cost per metre in inflated cells.

    Cells within ``lethal_radius`` of a hit are impassable; cells within the inflation radius
    cost ``1 + inflation_cost`` per metre, so paths keep the inflation margin where the map
    allows and can still leave a start that lies inside it. ``smooth`` shortcuts the grid path
    by line of sight where that crosses no costlier cells (see
    :func:`~safetrack.planner.astar.shortcut_path`). ``clearance_cost`` adds, per metre, up to
    this much in cells nearer than ``clearance_distance`` [m] to an occupied cell (from the
    distance transform, falling linearly to 0 at that distance), so that paths run along the
    middle of gaps (:func:`clearance_costs`).

    Stuck (liveness, not safety): when the governor has not moved ``stuck_progress`` [m] for
    ``stuck_time`` [s] (0: never) on a path the map calls passable, away from the goal, the
    gap the path runs into is what the certificate does not clear — its next ``stuck_block`` [m]
    of path cells are marked impassable for ``stuck_memory`` [s] and the planner replans.

    ``end_when_unreachable``: the run may end once the goal is unreachable for good
    (:meth:`ReplanningRun.goal_lost`): a search that fails on a map that can only grow, with
    no temporary marks, even with the start's lethal zone opened, fails again from that cell
    on every later map.
    """

    replan_period: float = 1.0
    backend: str = "numba"
    inflation_cost: float = 10.0
    smooth: bool = True
    clearance_cost: float = 0.0
    clearance_distance: float = 1.0
    stuck_time: float = 3.0
    stuck_progress: float = 0.1
    stuck_block: float = 1.0
    stuck_memory: float = 30.0
    end_when_unreachable: bool = True

    def __post_init__(self) -> None:
        for key in ("stuck_time", "stuck_progress", "stuck_block", "stuck_memory"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise InvalidParameterError(f"planner.{key}", "must be >= 0", value, "e.g. 3")
        if not (math.isfinite(self.replan_period) and self.replan_period > 0):
            raise InvalidParameterError(
                "planner.replan_period", "must be > 0", self.replan_period, "use e.g. 1.0"
            )
        if self.backend not in ("numba", "pyastar2d"):
            raise InvalidParameterError(
                "planner.backend", "must be 'numba' or 'pyastar2d'", self.backend, ""
            )
        for key in ("inflation_cost", "clearance_cost"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise InvalidParameterError(f"planner.{key}", "must be >= 0", value, "e.g. 10")
        if not (math.isfinite(self.clearance_distance) and self.clearance_distance > 0):
            raise InvalidParameterError(
                "planner.clearance_distance", "must be > 0", self.clearance_distance, "e.g. 1.0"
            )


def clearance_costs(occupied: np.ndarray, resolution: float, distance: float) -> np.ndarray:
    """max(0, 1 - d/``distance``) per cell, d [m] its distance to the nearest occupied cell
    centre (scipy.ndimage's exact Euclidean distance transform); 0 everywhere on an empty map."""
    if not occupied.any():
        return np.zeros(occupied.shape)
    from scipy import ndimage  # (imported where used: 60 ms a process that never needs it)

    d = ndimage.distance_transform_edt(~occupied) * resolution
    return np.maximum(0.0, 1.0 - d / distance)


def opens_nothing(cost: np.ndarray, start: tuple[int, ...], force: bool = False) -> bool:
    """Whether :func:`escape_start` returns None: the start is off the grid, or passable and
    not ``force``."""
    inside = all(0 <= s < n for s, n in zip(start, cost.shape, strict=True))
    return not inside or (bool(np.isfinite(cost[tuple(start)])) and not force)


def escape_start(
    cost: np.ndarray,
    start: tuple[int, ...],
    radius_cells: float,
    escape_cost: float,
    force: bool = False,
    obstacles: np.ndarray | None = None,
) -> np.ndarray | None:
    """A copy of ``cost`` with the impassable cells within ``radius_cells`` of ``start`` made
    passable at ``escape_cost`` per metre — or None when the start cell is not impassable (or
    off the grid): a governor that rests inside the lethal zone (it may: only its certificate
    decides where it goes) is planned out of it by the cheapest way instead of the search
    failing next to its first cell. Used only when the plain search fails, so plans that
    succeed are unchanged. Any number of dimensions (the grid's cells or the voxels). ``force``
    opens the zone round a passable start too (None only off the grid). ``obstacles`` (a mask
    of the cost's shape): cells that stay impassable, the obstacles' own."""
    if opens_nothing(cost, start, force):
        return None
    cost = cost.copy()
    box, opened = start_zone(cost, start, radius_cells)
    if obstacles is not None:
        opened &= ~obstacles[box]
    cost[box][opened] = escape_cost
    return cost


def start_zone(
    cost: np.ndarray, start: tuple[int, ...], radius_cells: float
) -> tuple[tuple[slice, ...], np.ndarray]:
    """The box of cells round ``start`` (``radius_cells`` each way) and, in it, the mask of the
    impassable cells within ``radius_cells`` of it: what :func:`escape_start` opens."""
    r = int(math.ceil(radius_cells))
    box = tuple(
        slice(max(0, s - r), min(n, s + r + 1)) for s, n in zip(start, cost.shape, strict=True)
    )
    offsets = np.mgrid[box]
    d2 = sum((axis - s) ** 2 for axis, s in zip(offsets, start, strict=True))
    near = d2 <= radius_cells * radius_cells + 1e-9
    return box, near & ~np.isfinite(cost[box])


@dataclass(frozen=True, eq=False)
class GridPlanner:
    """Configuration of the replanning reference source; :meth:`begin` starts a run's state."""

    goal: np.ndarray
    bounds: tuple[float, float, float, float]
    grid: GridParams = field(default_factory=GridParams)
    params: GridPlannerParams = field(default_factory=GridPlannerParams)
    n_constrained: int = 2

    def begin(self) -> GridPlannerRun:
        return GridPlannerRun(self)


class ReplanningRun:
    """What every replanning reference keeps (the grid planner's and the voxel planner's): the
    current path and its cells, when it last planned, its status, counters and every plan."""

    #: Set by the subclass: its configuration (grid, params, n_constrained), its map, and the
    #: map's state value of an occupied cell.
    config: Any
    grid: Any
    _occupied: int

    def __init__(self, goal: np.ndarray, n_cells: int) -> None:
        self.goal = np.asarray(goal, dtype=float)
        self.path: np.ndarray | None = None
        self._path_cells = np.zeros((0, n_cells), dtype=np.int64)
        self._last_plan = -math.inf
        self.status = "planning"
        self.replans = 0
        self.blocked_plans = 0
        self.history: list[tuple[float, np.ndarray]] = []
        # Since when, and from which start cell, the goal is unreachable for good (None: not).
        self.unreachable_since: float | None = None
        self._unreachable_from: tuple[int, ...] | None = None

    def _search(
        self, cost: np.ndarray, start: tuple[int, ...], goal: tuple[int, ...]
    ) -> np.ndarray:
        raise NotImplementedError

    def _cell_of(self, point: np.ndarray) -> tuple[int, ...]:
        """The map cell of a point (its constrained coordinates)."""
        m1 = self.config.n_constrained
        return tuple(int(v) for v in self.grid.cells_of(np.asarray(point)[None, :m1])[0])

    def _start_cell(self, g: np.ndarray) -> tuple[int, ...]:
        """The cell a plan from the governor ``g`` starts in: its own, or, when it has left the
        map (only the certificate decides where it goes: evading a mover, it may leave the
        mapped area), the map's cell nearest to it — the path then runs from g straight back
        to that cell, instead of no plan at all until the run ends."""
        cell = self._cell_of(g)
        return tuple(min(max(v, 0), n - 1) for v, n in zip(cell, self.grid.shape, strict=True))

    def _plan_cells(
        self, cost: np.ndarray, start: tuple[int, ...], goal: tuple[int, ...], t: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """A* on ``cost``; when it fails from a start inside the lethal zone, once more with that
        zone round the start opened at ten times the dearest passable cost (escape_start) —
        the obstacles' own cells stay impassable, so an escape never plans through a wall.
        Returns the cells and the costs they were found on (the opened ones after an escape:
        smoothing on the map's own costs would see the start's infinite cost and let every
        shortcut through). A failure also settles whether the goal is lost for good (at ``t``)."""
        cells = self._search(cost, start, goal)
        if len(cells):
            self.unreachable_since = None
            return cells, cost
        radius = self._escape_radius_cells()
        finite = cost[np.isfinite(cost)]
        escape = 10.0 * float(np.max(finite)) if finite.size else 10.0
        obstacles = self._obstacle_cells()
        opened = escape_start(cost, start, radius, escape, obstacles=obstacles)
        if opened is not None:
            cells = self._search(opened, start, goal)
            if len(cells):
                self.unreachable_since = None
                return cells, opened
        if not self._lost_for_good(cost, start, goal, radius, escape, opened):
            self.unreachable_since = None
        elif self.unreachable_since is None or self._unreachable_from != start:
            self.unreachable_since, self._unreachable_from = t, start
        return cells, cost

    def _lost_for_good(
        self,
        cost: np.ndarray,
        start: tuple[int, ...],
        goal: tuple[int, ...],
        radius: float,
        escape: float,
        opened: np.ndarray | None,
    ) -> bool:
        """After a failed search (and a failed escape when ``opened``): the goal is lost for
        good when the map can only grow, the cost holds no temporary marks and the search fails
        even with the start's lethal zone opened — every later cost is then at least as blocked
        outside that zone and the same inside it, so every later search from this cell fails
        too."""
        if not self._map_only_grows():
            return False
        if opened is None:
            opened = escape_start(
                cost, start, radius, escape, force=True, obstacles=self._obstacle_cells()
            )
            return opened is not None and len(self._search(opened, start, goal)) == 0
        return True

    def _escape_radius_cells(self) -> float:
        """The radius [cells] of the zone round a start that an escape (and the smoothing)
        opens: the lethal radius and a cell."""
        grid = self.config.grid
        return (grid.lethal_radius + grid.resolution) / grid.resolution

    def _map_only_grows(self) -> bool:
        """Whether no impassable cell of the cost can become passable again."""
        return True

    def _obstacle_cells(self) -> np.ndarray:
        """The map's occupied cells (a mask of the cost's shape): impassable even in an
        escape."""
        return self.grid.state == self._occupied

    def goal_lost(self, g: np.ndarray | None = None) -> float | None:
        """When the goal became unreachable for good from the cell of the last plan, if the run
        is to end then (``end_when_unreachable``) and the governor ``g`` (when given) is still
        in that cell; None otherwise (a governor that braked into another cell waits for the
        next plan's verdict)."""
        if not self.config.params.end_when_unreachable or self.unreachable_since is None:
            return None
        if g is not None and self._start_cell(g) != self._unreachable_from:
            return None
        return self.unreachable_since

    def _due(self, t: float, replan_period: float) -> bool:
        return self.path is None or t - self._last_plan >= replan_period - 1e-9

    def _blocked(self, t: float, g: np.ndarray) -> np.ndarray:
        """No path on the map: the path is the single point g (the governor holds)."""
        self.status = "blocked"
        self.blocked_plans += 1
        self.path = g[None, :].copy()
        self._path_cells = np.zeros((0, self._path_cells.shape[1]), dtype=np.int64)
        log.info("t=%.2f: goal unreachable on the current map; governor holds", t)
        return self.path

    def _adopt(self, t: float, g: np.ndarray, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """The path through ``points`` (its constrained coordinates), from g exactly to the goal."""
        m1 = points.shape[1]
        path = np.repeat(self.goal[None, :], len(points), axis=0)
        path[:, :m1] = points
        path[0] = g
        if len(path) == 1 or np.linalg.norm(path[-1] - path[0]) == 0:
            path = np.vstack([g, self.goal])
        self.path = path
        self._path_cells = cells
        self.status = "tracking"
        self.history.append((t, path))
        return path

    def report(self) -> dict[str, Any]:
        out = {"replans": self.replans, "blocked_plans": self.blocked_plans}
        stuck = getattr(self, "stuck_events", None)
        if stuck is not None:
            out["stuck_events"] = stuck
        return out

    def plan_arrays(self) -> dict[str, np.ndarray]:
        """Every planned path (concatenated, with start indices and times)."""
        paths = [p for _, p in self.history] or [np.zeros((0, len(self.goal)))]
        starts = np.cumsum([0] + [len(p) for p in paths[:-1]])
        return {
            "plan_times": np.array([t for t, _ in self.history]),
            "plan_starts": starts,
            "plan_points": np.vstack(paths),
        }


#: Where :meth:`GridPlannerRun.steady_state` keeps what: the last plan's time, the replan
#: period, the stuck progress and time, the stuck anchor's time, then from ``STEADY_ANCHOR``
#: the anchor's point (m₁ entries), whether there is one, and whether the path is "blocked".
STEADY_LAST_PLAN, STEADY_REPLAN_PERIOD, STEADY_PROGRESS, STEADY_TIME, STEADY_ANCHOR_TIME = range(5)
STEADY_ANCHOR = 5


class GridPlannerRun(ReplanningRun):
    """The mutable state of one run: the map, the current path, replanning bookkeeping."""

    _occupied = OCCUPIED

    def __init__(self, config: GridPlanner) -> None:
        super().__init__(config.goal, 2)
        self.config = config
        self.grid = OccupancyGrid(config.grid, config.bounds)
        # Stuck detection: where the governor last made progress and when; cells a stuck
        # governor could not pass, with the time their mark expires.
        self._anchor: tuple[float, np.ndarray] | None = None
        self._stuck_cells = np.zeros((0, 2), dtype=np.int64)
        self._stuck_until = np.zeros(0)
        self.stuck_events = 0
        # The zones' costs, kept between plans and redone where the map's zones changed
        # (a whole warehouse-sized grid's costs were 0.3–0.6 ms a plan). Never written but
        # here: a plan that changes costs (stuck marks, an escape) changes a copy.
        self._zone_costs: np.ndarray | None = None

    def _cost(self) -> np.ndarray:
        params = self.config.params
        if params.clearance_cost > 0:
            # (the clearance term changes everywhere a new obstacle is near: made anew)
            occupied = self.grid.state == OCCUPIED
            extra = params.clearance_cost * clearance_costs(
                occupied, self.grid.resolution, params.clearance_distance
            )
            cost = _cell_costs(self.grid.inflated, self.grid.lethal, params.inflation_cost, extra)
        else:
            cost = self._kept_zone_costs(params.inflation_cost)
        if len(self._stuck_cells):
            cost = cost.copy()
            cost[self._stuck_cells[:, 0], self._stuck_cells[:, 1]] = np.inf
        return cost

    def _kept_zone_costs(self, inflation_cost: float) -> np.ndarray:
        """:func:`_cell_costs` of the map's zones (no extra term), kept and brought up to date
        in the window where the zones changed since the last plan."""
        grid = self.grid
        changed = grid.take_zones_changed()
        if self._zone_costs is None:
            self._zone_costs = np.empty(grid.shape)
            lo, hi = (0, 0), grid.shape
        elif changed is None:
            return self._zone_costs
        else:
            lo, hi = changed
        _zone_costs_into(
            self._zone_costs,
            grid.inflated,
            grid.lethal,
            inflation_cost,
            None,
            lo[0],
            hi[0],
            lo[1],
            hi[1],
        )
        return self._zone_costs

    def _map_only_grows(self) -> bool:
        grid = self.config.grid
        forgets = grid.forget_after > 0 or math.isfinite(grid.forget_time)
        return not forgets and len(self._stuck_cells) == 0

    def _search(
        self, cost: np.ndarray, start: tuple[int, ...], goal: tuple[int, ...]
    ) -> np.ndarray:
        if self.config.params.backend == "numba":
            return astar_grid(cost, start, goal)
        return astar_pyastar2d(cost, start, goal)

    def plan(self, t: float, g: np.ndarray) -> np.ndarray:
        m1 = self.config.n_constrained
        start, goal = self._start_cell(g), self._cell_of(self.goal)
        cells, cost = self._plan_cells(self._cost(), start, goal, t)
        self._last_plan = t
        self.replans += 1
        if len(cells) == 0:
            return self._blocked(t, g)
        xy = self.grid.centers_of(cells)
        xy[0] = g[:m1]
        xy[-1] = self.goal[:m1]
        xy = merge_collinear(xy)
        if self.config.params.smooth:
            x0, y0 = self.grid.origin
            with self._smoothing_cost(cost, start) as smooth:
                xy = shortcut_path(np.ascontiguousarray(xy), smooth, x0, y0, self.grid.resolution)
        return self._adopt(t, g, xy, cells)

    @contextlib.contextmanager
    def _smoothing_cost(self, cost: np.ndarray, start: tuple[int, ...]) -> Iterator[np.ndarray]:
        """The cost the path is smoothed on: round a start inside the lethal zone, that zone
        (what an escape would open) counts nothing — the governor is in it already, and how
        near an obstacle it goes is the certificate's to decide — but an obstacle's own cells
        stay impassable, so no cut runs through a wall. The zone is opened in ``cost`` itself
        and shut again on leaving (a copy of a warehouse-sized cost took 0.7 ms a plan)."""
        if opens_nothing(cost, start):
            yield cost
            return
        box, opened = start_zone(cost, start, self._escape_radius_cells())
        opened &= self.grid.state[box] != self._occupied
        window = cost[box]
        shut = window[opened]
        window[opened] = 0.0
        try:
            yield cost
        finally:
            window[opened] = shut

    def _path_hit(self, new_cells: np.ndarray) -> bool:
        if len(new_cells) == 0 or len(self._path_cells) == 0:
            return False
        return self.grid.any_lethal(self._path_cells)

    def update(self, t: float, g: np.ndarray, observation: LaserScan | None) -> np.ndarray:
        new_cells = np.zeros((0, 2), dtype=np.int64)
        if isinstance(observation, LaserScan):
            new_cells = self.grid.integrate(observation)
        return self.update_after_hits(t, g, new_cells)

    def update_marked(
        self, t: float, g: np.ndarray, new_cells: np.ndarray, stamp: float
    ) -> np.ndarray:
        """:meth:`update` for a scan (stamped ``stamp``) whose hits a compiled loop has already
        marked on the map (``new_cells``: the cells they occupied anew): the rest of the map's
        integration, then :meth:`update_after_hits`."""
        self.grid.after_hits(new_cells, stamp)
        return self.update_after_hits(t, g, new_cells)

    def update_after_hits(self, t: float, g: np.ndarray, new_cells: np.ndarray) -> np.ndarray:
        """:meth:`update` once the scan is on the map (``new_cells``: the cells it occupied
        anew): the stuck test, then a plan if stuck, due or the path is hit."""
        stuck = self._stuck(t, g)
        if stuck or self._due(t, self.config.params.replan_period) or self._path_hit(new_cells):
            return self.plan(t, g)
        return self.path

    def steady_state(self) -> np.ndarray | None:
        """While nothing but a scan's hits can change the plan — a map that only marks hits, a
        path in force, no stuck marks, the goal not lost — what a compiled loop needs to tell
        when the next sample needs :meth:`update_after_hits` (new cells, a plan due, the stuck
        test's clock run out), laid out as the ``STEADY_*`` indices say; None otherwise."""
        params = self.config.params
        if (
            not self.grid.only_marks_hits
            or self.path is None
            or len(self._stuck_until)
            or self.unreachable_since is not None
        ):
            return None
        m1 = self.config.n_constrained
        anchor = (
            np.zeros(m1 + 1)
            if self._anchor is None
            else np.array([self._anchor[0], *self._anchor[1]])
        )
        return np.array(
            [
                self._last_plan,
                params.replan_period,
                params.stuck_progress,
                params.stuck_time,
                *anchor,
                float(self._anchor is not None),
                float(self.status == "blocked"),
            ]
        )

    def took_periods(self, steady: np.ndarray) -> None:
        """The stuck test's anchor after periods a compiled loop ran (:meth:`steady_state`)."""
        m1 = self.config.n_constrained
        if steady[STEADY_ANCHOR + m1] > 0.0:
            point = steady[STEADY_ANCHOR : STEADY_ANCHOR + m1].copy()
            self._anchor = (float(steady[STEADY_ANCHOR_TIME]), point)

    def _stuck(self, t: float, g: np.ndarray) -> bool:
        """Whether the governor has stood still on a passable path for ``stuck_time``; if so,
        mark the path's next cells impassable for a while (and forget expired marks)."""
        params = self.config.params
        if len(self._stuck_until):
            keep = self._stuck_until > t
            self._stuck_cells, self._stuck_until = self._stuck_cells[keep], self._stuck_until[keep]
        m1 = self.config.n_constrained
        here = np.asarray(g[:m1], dtype=float)
        moved = here - self._anchor[1] if self._anchor is not None else None
        # (√(d·d): np.linalg.norm's own arithmetic, without its call)
        if moved is None or math.sqrt(float(moved @ moved)) > params.stuck_progress:
            self._anchor = (t, here.copy())
            return False
        if params.stuck_time <= 0 or t - self._anchor[0] < params.stuck_time:
            return False
        if self.status != "tracking" or self.path is None or len(self._path_cells) < 2:
            return False
        if np.linalg.norm(here - self.goal[:m1]) < params.stuck_block + self.grid.resolution:
            return False
        ahead = self._cells_ahead(here, params.stuck_block)
        self._anchor = (t, here.copy())
        if len(ahead) == 0:
            return False
        self._stuck_cells = np.vstack([self._stuck_cells, ahead])
        self._stuck_until = np.concatenate(
            [self._stuck_until, np.full(len(ahead), t + params.stuck_memory)]
        )
        self.stuck_events += 1
        log.info(
            "t=%.2f: stuck for %.1f s; %d cells ahead marked impassable",
            t,
            params.stuck_time,
            len(ahead),
        )
        return True

    def _cells_ahead(self, here: np.ndarray, length: float) -> np.ndarray:
        """The current path's cells from half a metre ahead of ``here`` to ``length`` beyond
        (the governor's own cell stays open: it must be able to leave)."""
        cells = self._path_cells
        centres = self.grid.centers_of(cells)
        distance = np.linalg.norm(centres - here, axis=1)
        nearest = int(np.argmin(distance))
        steps = np.linalg.norm(np.diff(centres[nearest:], axis=0), axis=1)
        along = np.concatenate([[0.0], np.cumsum(steps)])
        pick = (along >= 0.5) & (along <= 0.5 + length)
        return cells[nearest:][pick]

    def arrays(self) -> dict[str, np.ndarray]:
        """The final map and every planned path (concatenated, with start indices and times)."""
        return {
            "map_state": self.grid.state,
            "map_inflated": self.grid.inflated,
            "map_origin": self.grid.origin,
            "map_resolution": np.array(self.grid.resolution),
            **self.plan_arrays(),
        }


@numba.njit(cache=True)
def _zone_costs_into(
    cost: np.ndarray,
    inflated: np.ndarray,
    lethal: np.ndarray,
    inflation_cost: float,
    extra: np.ndarray | None,
    x_lo: int,
    x_hi: int,
    y_lo: int,
    y_hi: int,
) -> None:
    """:func:`_cell_costs` written into ``cost`` over the window [x_lo, x_hi) × [y_lo, y_hi)
    only (the planner's kept costs are redone where the map's zones changed)."""
    for i in range(x_lo, x_hi):
        for j in range(y_lo, y_hi):
            if lethal[i, j]:
                cost[i, j] = np.inf
            else:
                c = 1.0 + inflation_cost if inflated[i, j] else 1.0
                if extra is not None:
                    c += extra[i, j]
                cost[i, j] = c


@numba.njit(cache=True)
def _cell_costs(
    inflated: np.ndarray, lethal: np.ndarray, inflation_cost: float, extra: np.ndarray | None
) -> np.ndarray:
    """1 per metre, plus ``inflation_cost`` in the inflated zone and ``extra`` where given;
    inf where lethal (one pass: on a warehouse-sized grid numpy's four passes were 10 % of a
    run)."""
    nx, ny = inflated.shape
    cost = np.empty((nx, ny))
    _zone_costs_into(cost, inflated, lethal, inflation_cost, extra, 0, nx, 0, ny)
    return cost
