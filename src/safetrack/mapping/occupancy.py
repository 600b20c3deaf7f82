"""Occupancy grid from lidar hits (§6: 0.5 m cells, 0.5 m inflation), inflated with
scipy.ndimage.

Cells are -1 unknown, 0 free, 1 occupied; unknown counts as free for planning. Occupied cells are
never cleared (the worlds are static); the optional free-space clearing marks the unknown cells
that beams passed through as free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.sensor.scan import LaserScan

#: How far beyond a hit, in cells along its beam, the hit is binned (see ``_mark_hits``).
HIT_BIN_DEPTH = 1e-3

UNKNOWN, FREE, OCCUPIED = -1, 0, 1


#: How much of a cell a beam must cross to count a miss there (half-width in cells: 0.5 is
#: the whole cell): its inner half. A static obstacle's edge covers only part of its cells, and
#: a beam through the free part of such a cell is no sign that the obstacle has gone: counted
#: (the whole cell, until session 15), the edges of the obstacles round a robot were forgotten
#: and seen again scan after scan, the cheapest way round them flipped with each, and the robot
#: swung between the two until the time ran out (2 of the dynamic audit's first 200 runs;
#: with the inner half, all 200 reach their goals). A mover's trace fills its cells, and beams
#: still cross their inner half; where they are too far apart to, forget_time frees the cell.
FORGET_INNER = 0.25


@dataclass(frozen=True)
class GridParams:
    """Grid resolution [m/cell], the inflation radius [m] (cells within it of a hit cost more),
    the lethal radius [m] (cells within it are impassable: the robot centre may not go there),
    and whether beams clear unknown cells. Radii are measured between cell centres.
    ``hit_offset`` [m] bins each hit that much further along its beam: a lidar whose range error
    is at most that shows the surface at most that far in front of where it is, so the hit is
    binned where the surface can be furthest (noisy hits do not grow obstacles toward the robot;
    the certificate, not the map, accounts for the error).

    ``forget_after`` (0: never): an occupied cell that beams have passed through, clear of a
    hit, in that many scans since its last hit becomes free again — a map of a world with
    movers shows where they are now. A beam counts only when it crosses the cell's inner half
    (:data:`FORGET_INNER`) and stops a cell short of its own hit, so a static obstacle's cell,
    hit again whenever it is seen, stays occupied, and one its edge covers only in part is not
    forgotten by the beams through its free part. ``forget_time`` [s] (inf: never): an
    occupied cell not hit for that long is free again too — far away a lidar's beams are
    wider apart than a cell, and a mover's trace there would block the planner for ever
    (docs/moving_obstacles.md)."""

    resolution: float = 0.5
    inflation: float = 0.5
    lethal_radius: float = 0.0
    clear_free: bool = False
    hit_offset: float = 0.0
    forget_after: int = 0
    forget_time: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise InvalidParameterError("mapping.resolution", "must be > 0", self.resolution, "")
        if not self.inflation >= 0:
            raise InvalidParameterError("mapping.inflation", "must be >= 0", self.inflation, "")
        if not self.lethal_radius >= 0:
            raise InvalidParameterError("mapping.lethal_radius", "must be >= 0", None, "")
        if not (math.isfinite(self.hit_offset) and self.hit_offset >= 0):
            raise InvalidParameterError("mapping.hit_offset", "must be >= 0", self.hit_offset, "")
        if not (isinstance(self.forget_after, int) and self.forget_after >= 0):
            raise InvalidParameterError(
                "mapping.forget_after",
                "must be a whole number of scans >= 0",
                self.forget_after,
                "e.g. 3 in a world with movers, 0 to never forget",
            )
        if not (self.forget_time > 0):
            raise InvalidParameterError(
                "mapping.forget_time", "must be > 0 [s] (inf: never)", self.forget_time, "e.g. 5"
            )


def disk(radius_cells: float) -> np.ndarray:
    """Boolean disk structuring element of the given radius in cells."""
    r = int(math.floor(radius_cells + 1e-9))
    ii, jj = np.mgrid[-r : r + 1, -r : r + 1]
    return ii * ii + jj * jj <= radius_cells * radius_cells + 1e-9


def inflate(occupied: np.ndarray, radius: float, resolution: float) -> np.ndarray:
    """Cells within ``radius`` of an occupied cell centre (scipy.ndimage binary dilation)."""
    if radius <= 0:
        return occupied.copy()
    from scipy import ndimage  # (imported where used: the map itself stamps discs)

    return ndimage.binary_dilation(occupied, structure=disk(radius / resolution))


class OccupancyGrid:
    """A growing occupancy grid over ``bounds`` (xmin, ymin, xmax, ymax). One per run."""

    def __init__(self, params: GridParams, bounds: tuple[float, float, float, float]) -> None:
        xmin, ymin, xmax, ymax = bounds
        if not (xmax > xmin and ymax > ymin):
            raise InvalidParameterError(
                "mapping.bounds", "must have xmax > xmin, ymax > ymin", bounds, ""
            )
        self.params = params
        self.origin = np.array([xmin, ymin], dtype=float)
        res = params.resolution
        self.shape = (int(math.ceil((xmax - xmin) / res)), int(math.ceil((ymax - ymin) / res)))
        self.state = np.full(self.shape, UNKNOWN, dtype=np.int8)
        # The zones are the map's to write (its stamps report where they changed, and the
        # planner keeps costs made from them): outside, they are read-only views.
        self._lethal = np.zeros(self.shape, dtype=bool)
        self._inflated = np.zeros(self.shape, dtype=bool)
        self._lethal_offsets = _disk_offsets(disk(params.lethal_radius / res))
        self._inflation_offsets = _disk_offsets(
            disk(max(params.inflation, params.lethal_radius) / res)
        )
        # How far a cell's stamps reach (the inflation disc holds the lethal one).
        self._stamp_reach = int(np.abs(self._inflation_offsets).max(initial=0))
        # Forgetting: scans that passed through each occupied cell since its last hit, and the
        # last scan that counted there (a cell counts once per scan).
        self.misses = np.zeros(self.shape, dtype=np.int32)
        self._counted = np.full(self.shape, -1, dtype=np.int64)
        self._scans = 0
        self.forgotten = 0
        # Cells marked occupied from outside (mark_occupied): never forgotten.
        self._pinned: np.ndarray | None = None
        self.last_hit = np.full(self.shape, -np.inf)
        # The beams' (cos, sin) of the last read-only angles seen (a lidar's, the same array
        # every scan): computed once, not at every scan.
        self._kept_trig: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # The window (lo, hi cells) where the lethal or inflated zone changed since it was last
        # taken (the planner's costs are kept and redone there only).
        self._zones_changed: tuple[tuple[int, int], tuple[int, int]] | None = None

    def take_zones_changed(self) -> tuple[tuple[int, int], tuple[int, int]] | None:
        """The window [lo, hi) of cells where the lethal or inflated zone may have changed
        since the last call (None: nowhere), and forget it. For the one planner that keeps
        costs derived from the zones. Only the map writes its zones (``lethal`` and
        ``inflated`` are read-only views), so every change is reported here."""
        window, self._zones_changed = self._zones_changed, None
        return window

    def _zones_change(self, lo: tuple[int, int], hi: tuple[int, int]) -> None:
        """Widen the changed window to hold [lo, hi) (already inside the grid)."""
        if self._zones_changed is not None:
            (a, b), (c, d) = self._zones_changed
            lo, hi = (min(lo[0], a), min(lo[1], b)), (max(hi[0], c), max(hi[1], d))
        self._zones_changed = (lo, hi)

    @property
    def lethal(self) -> np.ndarray:
        """Cells within the lethal radius of an occupied cell (impassable), read-only: add an
        obstacle with :meth:`mark_occupied`."""
        return _read_only(self._lethal)

    @property
    def inflated(self) -> np.ndarray:
        """Cells within the inflation radius of an occupied cell, read-only (see
        :attr:`lethal`)."""
        return _read_only(self._inflated)

    def mark_occupied(self, points: np.ndarray) -> np.ndarray:
        """Mark the cells of ``points`` (k, 2) [m] occupied, with their lethal and inflated
        zones, as hits would — a keep-out zone or a wall known beforehand. Such a cell is never
        forgotten (a forgetting map's beams pass through a keep-out zone). Points off the grid
        are left out; returns the cells newly occupied (k', 2). The zone steers the planner
        only: the safety certificate reads the lidar, not the map, so it does not keep the
        robot out of a zone that holds no obstacle."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise InvalidParameterError(
                "points",
                "must be finite (k, 2) positions [m]",
                pts.shape,
                "give one (x, y) row per point to mark",
            )
        cells = self.cells_of(pts)
        cells = np.unique(cells[self.in_grid(cells)], axis=0).reshape(-1, 2)
        if self._pinned is None:
            self._pinned = np.zeros(self.shape, dtype=bool)
        self._pinned[cells[:, 0], cells[:, 1]] = True
        new = cells[self.state[cells[:, 0], cells[:, 1]] != OCCUPIED]
        self.state[new[:, 0], new[:, 1]] = OCCUPIED
        if len(new):
            self._dilate_around(new)
        return new

    def any_lethal(self, cells: np.ndarray) -> bool:
        """Whether any of ``cells`` (k, 2) lies in the lethal zone (the first found ends the
        look)."""
        return bool(_any_marked(self._lethal, cells))

    @property
    def resolution(self) -> float:
        return self.params.resolution

    @property
    def extent(self) -> tuple[float, float, float, float]:
        x0, y0 = self.origin
        return (x0, x0 + self.shape[0] * self.resolution, y0, y0 + self.shape[1] * self.resolution)

    def cells_of(self, points: np.ndarray) -> np.ndarray:
        """Integer (ix, iy) of each point (k, 2); may lie outside the grid."""
        return np.floor((np.asarray(points)[:, :2] - self.origin) / self.resolution).astype(
            np.int64
        )

    def centers_of(self, cells: np.ndarray) -> np.ndarray:
        return (np.asarray(cells, dtype=float) + 0.5) * self.resolution + self.origin

    def in_grid(self, cells: np.ndarray) -> np.ndarray:
        return (
            (cells[:, 0] >= 0)
            & (cells[:, 0] < self.shape[0])
            & (cells[:, 1] >= 0)
            & (cells[:, 1] < self.shape[1])
        )

    def _beam_trig(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(cos, sin) of each beam's world angle (:func:`_cos_sin`), kept while the scans share
        one read-only array of angles that owns its data (no one can change it)."""
        kept = self._kept_trig
        if kept is not None and kept[0] is angles:
            return kept[1], kept[2]
        cosines, sines = _cos_sin(angles)
        if not angles.flags.writeable and angles.base is None:
            self._kept_trig = (angles, cosines, sines)
        return cosines, sines

    def integrate(self, scan: LaserScan) -> np.ndarray:
        """Mark the scan's hit cells occupied (and clear beams if asked); returns the newly
        occupied cells (k, 2)."""
        cosines, sines = self._beam_trig(scan.angles)
        if self.params.clear_free:
            _clear_beams(
                self.state,
                scan.origin,
                cosines,
                sines,
                scan.ranges,
                scan.valid,
                scan.range_max,
                self.origin,
                self.resolution,
            )
        if self.params.forget_after > 0:
            _pass_through(
                self.state,
                self.misses,
                self._counted,
                self._scans,
                scan.origin,
                cosines,
                sines,
                scan.ranges,
                scan.valid,
                scan.range_max,
                self.origin,
                self.resolution,
                FORGET_INNER,
            )
            self._scans += 1
        new = _mark_hits(
            self.state,
            scan.origin,
            cosines,
            sines,
            scan.ranges,
            scan.valid,
            self.origin,
            self.resolution,
            self.params.hit_offset,
            self.misses,
            self.last_hit,
            float(scan.stamp),
        )
        self.after_hits(new, float(scan.stamp))
        return new

    @property
    def only_marks_hits(self) -> bool:
        """Whether a scan only marks its hits (no beams cleared, nothing forgotten): all
        :meth:`integrate` does then is :func:`_mark_hits` and :meth:`after_hits`."""
        p = self.params
        return not p.clear_free and p.forget_after <= 0 and not math.isfinite(p.forget_time)

    def hits_kernel_arguments(self, angles: np.ndarray) -> tuple[Any, ...]:
        """What :func:`_mark_hits` takes besides the scan's origin, ranges, valid mask and
        stamp, in its order split round them: (state, cos, sin) and (origin, resolution, hit
        offset, misses, last hit) for beams at ``angles`` (the arrays themselves: a kernel
        marking hits marks this map)."""
        cosines, sines = self._beam_trig(angles)
        return (
            (self.state, cosines, sines),
            (self.origin, self.resolution, self.params.hit_offset, self.misses, self.last_hit),
        )

    def after_hits(self, new: np.ndarray, stamp: float) -> None:
        """What :meth:`integrate` does once a scan's hits are marked (``new``: the cells newly
        occupied, at the scan's ``stamp``): their zones, and forgetting."""
        forget = self.params.forget_after > 0 or math.isfinite(self.params.forget_time)
        if len(new):
            self._dilate_around(new)
        if forget:
            after = (
                self.params.forget_after if self.params.forget_after > 0 else np.iinfo(np.int32).max
            )
            old = (self.misses >= after) | (self.last_hit <= stamp - self.params.forget_time)
            if self._pinned is not None:
                old &= ~self._pinned
            stale = np.argwhere((self.state == 1) & old)
            if len(stale):
                self._forget(stale)

    def _forget(self, cells: np.ndarray) -> None:
        """Free ``cells`` and rebuild the lethal and inflated zones around them from the
        occupied cells that still reach there."""
        self.state[cells[:, 0], cells[:, 1]] = 0
        self.misses[cells[:, 0], cells[:, 1]] = 0
        self.forgotten += len(cells)
        reach = self._stamp_reach
        lo = np.maximum(cells.min(axis=0) - reach, 0)
        hi = np.minimum(cells.max(axis=0) + reach + 1, self.shape)
        self._inflated[lo[0] : hi[0], lo[1] : hi[1]] = False
        self._lethal[lo[0] : hi[0], lo[1] : hi[1]] = False
        self._zones_change((int(lo[0]), int(lo[1])), (int(hi[0]), int(hi[1])))
        # Every occupied cell within reach of the window stamps its discs again.
        wlo = np.maximum(lo - reach, 0)
        whi = np.minimum(hi + reach, self.shape)
        near = np.argwhere(self.state[wlo[0] : whi[0], wlo[1] : whi[1]] == 1) + wlo
        if len(near):
            self._dilate_around(near.astype(np.int64))

    def _dilate_around(self, new: np.ndarray) -> None:
        # Dilation distributes over union, so stamping each new cell's disc gives the full
        # dilation. (scipy's binary_dilation of the new cells' bounding window did the same
        # work over the window: a full scan's window is the whole scan area, 83 % of a run on
        # a warehouse-sized map; the stamps touch k · disc cells.)
        x_lo, y_lo, x_hi, y_hi = _stamp_zones(
            self._inflated,
            self._lethal,
            new,
            self._inflation_offsets,
            self._lethal_offsets,
            self._stamp_reach,
        )
        self._zones_change((x_lo, y_lo), (x_hi, y_hi))


def _read_only(array: np.ndarray) -> np.ndarray:
    """A read-only view of ``array`` (made at each call: a view kept beside its array would
    stop being one in a deep copy of the map)."""
    view = array.view()
    view.setflags(write=False)
    return view


@numba.njit(cache=True)
def _any_marked(mask: np.ndarray, cells: np.ndarray) -> bool:
    """Whether any of ``cells`` (k, 2) is marked in ``mask``: the first found ends the look
    (a long path's every cell gathered, then tested, cost 6 µs a period on the warehouse)."""
    for i in range(cells.shape[0]):  # noqa: SIM110 (numba compiles no generator into any())
        if mask[cells[i, 0], cells[i, 1]]:
            return True
    return False


def _disk_offsets(structure: np.ndarray) -> np.ndarray:
    """Offsets (k, 2) of a centred structuring element's True cells."""
    return (np.argwhere(structure) - np.asarray(structure.shape) // 2).astype(np.int64)


@numba.njit(cache=True)
def _stamp_zones(
    inflated: np.ndarray,
    lethal: np.ndarray,
    cells: np.ndarray,
    inflation_offsets: np.ndarray,
    lethal_offsets: np.ndarray,
    reach: int,
) -> tuple[int, int, int, int]:
    """Stamp each of ``cells`` (k ≥ 1, 2)'s inflation and lethal discs; returns the window
    (x_lo, y_lo, x_hi, y_hi) of the cells the stamps can reach, clipped to the grid (numpy's
    min, max and clips of the cells cost 7 µs a scan on a warehouse-sized map)."""
    _stamp_offsets(inflated, cells, inflation_offsets)
    _stamp_offsets(lethal, cells, lethal_offsets)
    x_lo, y_lo = cells[0, 0], cells[0, 1]
    x_hi, y_hi = x_lo, y_lo
    for i in range(1, cells.shape[0]):
        x_lo, x_hi = min(x_lo, cells[i, 0]), max(x_hi, cells[i, 0])
        y_lo, y_hi = min(y_lo, cells[i, 1]), max(y_hi, cells[i, 1])
    nx, ny = inflated.shape
    return (
        max(x_lo - reach, 0),
        max(y_lo - reach, 0),
        min(x_hi + reach + 1, nx),
        min(y_hi + reach + 1, ny),
    )


@numba.njit(cache=True)
def _stamp_offsets(mask: np.ndarray, cells: np.ndarray, offsets: np.ndarray) -> None:
    nx, ny = mask.shape
    for i in range(cells.shape[0]):
        cx, cy = cells[i, 0], cells[i, 1]
        for k in range(offsets.shape[0]):
            x, y = cx + offsets[k, 0], cy + offsets[k, 1]
            if 0 <= x < nx and 0 <= y < ny:
                mask[x, y] = True


@numba.njit(cache=True)
def _cos_sin(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """math.cos and math.sin of each angle: what the beam kernels computed beam by beam."""
    cosines, sines = np.empty(angles.shape[0]), np.empty(angles.shape[0])
    for j in range(angles.shape[0]):
        cosines[j], sines[j] = math.cos(angles[j]), math.sin(angles[j])
    return cosines, sines


@numba.njit(cache=True)
def _clear_beams(
    state: np.ndarray,
    origin: np.ndarray,
    cosines: np.ndarray,
    sines: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    grid_origin: np.ndarray,
    res: float,
) -> None:
    nx, ny = state.shape
    for j in range(cosines.shape[0]):
        if not valid[j]:
            continue
        r = min(ranges[j], max_range)
        n_samples = int(r / (0.5 * res))
        c, s = cosines[j], sines[j]
        for i in range(n_samples):
            t = i * 0.5 * res
            ix = int(math.floor((origin[0] + t * c - grid_origin[0]) / res))
            iy = int(math.floor((origin[1] + t * s - grid_origin[1]) / res))
            if 0 <= ix < nx and 0 <= iy < ny and state[ix, iy] == -1:
                state[ix, iy] = 0


@numba.njit(cache=True)
def _mark_hits(
    state: np.ndarray,
    origin: np.ndarray,
    cosines: np.ndarray,
    sines: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    grid_origin: np.ndarray,
    res: float,
    offset: float,
    misses: np.ndarray,
    last_hit: np.ndarray,
    stamp: float,
) -> np.ndarray:
    """Mark the cells of valid finite returns occupied; return the cells that were not yet.

    A hit lies on the obstacle's surface, which on a raster world is a cell boundary: it is
    binned a thousandth of a cell beyond the hit along its beam, so that it lands in the cell
    the beam entered (the obstacle's), not by rounding in the free cell in front of it."""
    nx, ny = state.shape
    new = np.empty((cosines.shape[0], 2), dtype=np.int64)
    beyond = HIT_BIN_DEPTH * res + offset
    k = 0
    for j in range(cosines.shape[0]):
        r = ranges[j]
        if not valid[j] or not np.isfinite(r):
            continue
        r += beyond
        ix = int(math.floor((origin[0] + r * cosines[j] - grid_origin[0]) / res))
        iy = int(math.floor((origin[1] + r * sines[j] - grid_origin[1]) / res))
        if 0 <= ix < nx and 0 <= iy < ny:
            misses[ix, iy] = 0
            last_hit[ix, iy] = stamp
            if state[ix, iy] != 1:
                state[ix, iy] = 1
                new[k, 0] = ix
                new[k, 1] = iy
                k += 1
    return new[:k].copy()


@numba.njit(cache=True)
def _pass_through(
    state: np.ndarray,
    misses: np.ndarray,
    counted: np.ndarray,
    scan_index: int,
    origin: np.ndarray,
    cosines: np.ndarray,
    sines: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    grid_origin: np.ndarray,
    res: float,
    inner: float,
) -> None:
    """Count one miss in each occupied cell whose inner part (within ``inner`` cells of its
    centre each way; 0.5: all of it) a valid beam crosses short of its hit, at most once per
    scan."""
    nx, ny = state.shape
    step = 0.25 * res
    for j in range(cosines.shape[0]):
        if not valid[j]:
            continue
        r = ranges[j] if np.isfinite(ranges[j]) else max_range
        # A cell short of the hit: the hit's own cell (and a grazed neighbour) is not passed.
        r = min(r, max_range) - res
        if r <= 0.0:
            continue
        c, s = cosines[j], sines[j]
        n_samples = int(r / step)
        entered = False
        for i in range(n_samples):
            t = i * step
            fx = (origin[0] + t * c - grid_origin[0]) / res
            fy = (origin[1] + t * s - grid_origin[1]) / res
            ix, iy = int(math.floor(fx)), int(math.floor(fy))
            if not (0 <= ix < nx and 0 <= iy < ny):
                # fx and fy are monotone along the beam, so the grid's box is one interval
                # of the samples: once left, it is not entered again.
                if entered:
                    break
                continue
            entered = True
            if state[ix, iy] != 1:
                continue
            if abs(fx - ix - 0.5) > inner or abs(fy - iy - 0.5) > inner:
                continue
            if counted[ix, iy] != scan_index:
                counted[ix, iy] = scan_index
                misses[ix, iy] += 1
