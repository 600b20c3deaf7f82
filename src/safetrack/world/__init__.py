"""Known obstacle worlds in the constrained output plane: circles and (non-convex) polygons.

This is the ground truth: sensors measure it, the audit checks clearance against it. The
package also holds the 3-D worlds (:mod:`~safetrack.world.three_d`), moving obstacles
(:mod:`~safetrack.world.movers`), ray casting (:mod:`~safetrack.world.raycast`), the world
assumption the lidar estimate needs (:mod:`~safetrack.world.assumption`) and the audit's world
generators (:mod:`~safetrack.world.generate`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numba
import numpy as np
import shapely

from safetrack.errors import InvalidParameterError
from safetrack.world.raycast import beam_trig, cast_grid, cast_shapes, raster_jump_tiles

SQRT2 = math.sqrt(2.0)


class _ClearanceQueries:
    """Clearance and collision from a ``signed_distance`` (shared by every world type)."""

    #: The dimension of the space the obstacles live in (3 for a World3D).
    dimension: ClassVar[int] = 2

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def clearance(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        """Signed distance minus a footprint radius: < 0 means a robot of that radius collides."""
        return self.signed_distance(points) - footprint_radius

    def collides(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        """True where a disc robot of ``footprint_radius`` centred at the point touches O₁'s
        interior."""
        return self.clearance(points, footprint_radius) < 0


@dataclass(frozen=True, eq=False)
class World(_ClearanceQueries):
    """Obstacles O₁ ⊂ R²: circles (centres (k, 2), radii (k,)) and polygons (shapely).

    Distances are exact: circles analytically, polygons by point-to-edge distances in compiled
    code (shapely 2 builds and validates the polygons; :meth:`signed_distance_shapely` is the
    shapely reference, slower per call on the few points a control step asks about, see
    benchmarks/bench_sensing.py). ``bounds`` is the region of interest (xmin, ymin, xmax, ymax)
    used by maps and plots.
    """

    circle_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    circle_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    polygons: tuple[shapely.Polygon, ...] = ()
    bounds: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        centers = np.asarray(self.circle_centers, dtype=float).reshape(-1, 2)
        radii = np.asarray(self.circle_radii, dtype=float).reshape(-1)
        if centers.shape[0] != radii.shape[0]:
            raise InvalidParameterError(
                "world.circles", "need one radius per centre", (centers.shape, radii.shape), ""
            )
        if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(radii))):
            raise InvalidParameterError("world.circles", "has NaN or infinite entries", None, "")
        if np.any(radii <= 0):
            raise InvalidParameterError(
                "world.circles.radius", "must be > 0", radii[radii <= 0].tolist(), ""
            )
        for i, poly in enumerate(self.polygons):
            if not poly.is_valid or poly.is_empty:
                raise InvalidParameterError(
                    f"world.polygons[{i}]",
                    f"is not a valid polygon ({shapely.is_valid_reason(poly)})",
                    None,
                    "list the vertices in order without self-intersections",
                )
        union = shapely.union_all(list(self.polygons)) if self.polygons else None
        boundary = None if union is None else union.boundary
        if union is not None:
            shapely.prepare(union)
        object.__setattr__(self, "circle_centers", centers)
        object.__setattr__(self, "circle_radii", radii)
        object.__setattr__(self, "polygons", tuple(self.polygons))
        object.__setattr__(self, "_union", union)
        object.__setattr__(self, "_boundary", boundary)
        edges, owner = _polygon_edges(self.polygons)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "_edge_owner", owner)
        if self.bounds is None:
            object.__setattr__(self, "bounds", self._default_bounds())

    @classmethod
    def from_shapes(
        cls,
        circles: Sequence[tuple[Sequence[float], float]] = (),
        polygons: Sequence[Sequence[Sequence[float]]] = (),
        bounds: tuple[float, float, float, float] | None = None,
    ) -> World:
        """Build from ``[((cx, cy), r), ...]`` and ``[[(x, y), ...], ...]``; raises
        :class:`InvalidParameterError` naming ``circles.i`` or ``polygons.i`` for a shape that is
        not one (a radius <= 0, fewer than 3 vertices, non-finite coordinates)."""
        centers = np.array([c for c, _ in circles], dtype=float).reshape(-1, 2)
        radii = np.array([r for _, r in circles], dtype=float)
        for i, (c, r) in enumerate(zip(centers, radii, strict=True)):
            if not (np.all(np.isfinite(c)) and math.isfinite(r) and r > 0):
                raise InvalidParameterError(
                    f"circles.{i}", "needs a finite centre and a radius > 0", (c.tolist(), r), ""
                )
        polys = []
        for i, p in enumerate(polygons):
            vertices = np.asarray(p, dtype=float)
            if vertices.ndim != 2 or vertices.shape[1] != 2 or len(vertices) < 3:
                raise InvalidParameterError(
                    f"polygons.{i}",
                    "needs at least 3 vertices (x, y)",
                    np.shape(vertices),
                    "a polygon of two points is a line; give its corners",
                )
            if not np.all(np.isfinite(vertices)):
                raise InvalidParameterError(f"polygons.{i}", "has non-finite vertices", None, "")
            polys.append(shapely.Polygon(vertices))
        return cls(centers, radii, tuple(polys), bounds)

    def _default_bounds(self) -> tuple[float, float, float, float]:
        lo, hi = [np.inf, np.inf], [-np.inf, -np.inf]
        if len(self.circle_radii):
            lo = np.minimum(lo, (self.circle_centers - self.circle_radii[:, None]).min(axis=0))
            hi = np.maximum(hi, (self.circle_centers + self.circle_radii[:, None]).max(axis=0))
        if self._union is not None:
            b = self._union.bounds
            lo = np.minimum(lo, b[:2])
            hi = np.maximum(hi, b[2:])
        if not np.all(np.isfinite(lo)):
            return (-10.0, -10.0, 10.0, 10.0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    @property
    def is_empty(self) -> bool:
        return len(self.circle_radii) == 0 and self._union is None

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance from points (..., 2) to ∂O₁: positive outside, negative inside.

        Outside all obstacles the value is exact. Inside, its magnitude is the depth in the
        deepest single obstacle, a lower bound on the depth in their union.
        """
        pts = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(pts.reshape(-1, 2))
        signed = _signed_distance_kernel(flat, *self.kernel_arrays)
        return signed.reshape(pts.shape[:-1])

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """What :func:`_signed_distance_kernel` takes after the points: circle centres, radii,
        edges, each edge's polygon, the polygon count (a compiled loop takes them too)."""
        return (
            self.circle_centers,
            self.circle_radii,
            self.edges,
            self._edge_owner,
            len(self.polygons),
        )

    def signed_distance_shapely(self, points: np.ndarray) -> np.ndarray:
        """The same signed distance to the polygons computed with shapely (reference)."""
        flat = np.asarray(points, dtype=float).reshape(-1, 2)
        d_b = shapely.distance(shapely.points(flat), self._boundary)
        inside = shapely.contains_xy(self._union, flat[:, 0], flat[:, 1])
        return np.where(inside, -d_b, d_b)

    def raycast(
        self, origin: np.ndarray, angle_min: float, step: float, n: int, max_range: float
    ) -> np.ndarray:
        """Exact ranges of n beams (angles angle_min + j·step) to the obstacles; inf: no hit."""
        return cast_shapes(
            float(origin[0]),
            float(origin[1]),
            angle_min,
            step,
            n,
            max_range,
            self.circle_centers,
            self.circle_radii,
            self.edges,
            *beam_trig(angle_min, step, n),
        )


@numba.njit(cache=True)
def _circle_signed_distance(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """Per point: distance to the nearest circle, or minus the depth in the deepest one."""
    n = points.shape[0]
    out = np.full(n, np.inf)
    for i in range(n):
        nearest = np.inf
        depth = 0.0
        for k in range(radii.shape[0]):
            dx = points[i, 0] - centers[k, 0]
            dy = points[i, 1] - centers[k, 1]
            d = np.sqrt(dx * dx + dy * dy) - radii[k]
            nearest = min(nearest, d)
            depth = max(depth, -d)
        out[i] = -depth if depth > 0.0 else nearest
    return out


def _polygon_edges(polygons: tuple[shapely.Polygon, ...]) -> tuple[np.ndarray, np.ndarray]:
    """All boundary edges (exterior and holes) as (E, 4) rows (ax, ay, bx, by), and the index
    of the polygon each belongs to."""
    rows, owner = [], []
    for i, poly in enumerate(polygons):
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords, dtype=float)
            rows.append(np.hstack([xy[:-1], xy[1:]]))
            owner.append(np.full(len(xy) - 1, i, dtype=np.int64))
    if not rows:
        return np.zeros((0, 4)), np.zeros(0, dtype=np.int64)
    return np.ascontiguousarray(np.vstack(rows)), np.concatenate(owner)


@numba.njit(cache=True)
def _polygon_signed_distance(
    points: np.ndarray, edges: np.ndarray, owner: np.ndarray, n_polygons: int
) -> np.ndarray:
    """Per point: exact distance to the nearest polygon edge, negative (the depth in the
    deepest containing polygon) inside; containment by the even-odd rule per polygon."""
    n = points.shape[0]
    out = np.empty(n)
    crossings = np.zeros(n_polygons, dtype=np.int64)
    own_dist = np.empty(n_polygons)
    for i in range(n):
        px, py = points[i, 0], points[i, 1]
        crossings[:] = 0
        own_dist[:] = np.inf
        best = np.inf
        for e in range(edges.shape[0]):
            ax, ay, bx, by = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
            ex, ey = bx - ax, by - ay
            len2 = ex * ex + ey * ey
            u = 0.0 if len2 == 0.0 else ((px - ax) * ex + (py - ay) * ey) / len2
            u = min(max(u, 0.0), 1.0)
            dx, dy = px - ax - u * ex, py - ay - u * ey
            d = np.sqrt(dx * dx + dy * dy)
            k = owner[e]
            if d < own_dist[k]:
                own_dist[k] = d
            if d < best:
                best = d
            if (ay > py) != (by > py) and px < ax + (py - ay) * ex / ey:
                crossings[k] += 1
        depth = 0.0
        for k in range(n_polygons):
            if crossings[k] % 2 == 1 and own_dist[k] > depth:
                depth = own_dist[k]
        out[i] = -depth if depth > 0.0 else best
    return out


@dataclass(frozen=True, eq=False)
class RasterWorld(_ClearanceQueries):
    """Obstacles given as occupied cells of a raster (ROS maps, MovingAI grids).

    ``occupied[ix, iy]`` is cell [x0 + ix·res, x0 + (ix+1)·res) × [y0 + iy·res, …); the true
    obstacle set is the union of the occupied squares. Distances are exact outside: the
    squares that can be nearest are found from a distance transform of the cell centres
    (computed once), then measured exactly (see ``_raster_signed_distance``). The world keeps
    a read-only copy of the raster: change a map by building a new world.
    """

    occupied: np.ndarray
    origin: tuple[float, float] = (0.0, 0.0)
    resolution: float = 1.0

    def __post_init__(self) -> None:
        # The world's own read-only copy: the distance transform and the cast's tiles are
        # derived from it once, so a raster changed in place would leave them stale.
        occ = np.array(self.occupied, dtype=bool, order="C", copy=True)
        occ.setflags(write=False)
        if occ.ndim != 2 or occ.size == 0:
            raise InvalidParameterError("map", "must be a non-empty 2-D raster", occ.shape, "")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise InvalidParameterError("map.resolution", "must be > 0", self.resolution, "")
        object.__setattr__(self, "occupied", occ)
        # Distance from each cell centre to the nearest occupied cell's centre [m].
        if occ.any():
            from scipy import ndimage  # (imported where used: 60 ms a process of shapes)

            center_cells = ndimage.distance_transform_edt(~occ)
        else:
            center_cells = np.full(occ.shape, np.inf)
        object.__setattr__(self, "_center_distance", center_cells * self.resolution)
        # The ray cast's compact copy: a byte a cell, in cache-line tiles (measured: the
        # 1000 × 1700 warehouse's scans read 15 MB of bool and float64 cells before).
        object.__setattr__(self, "_jump_tiles", raster_jump_tiles(occ, center_cells))
        object.__setattr__(self, "_empty", not occ.any())

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        x0, y0 = self.origin
        nx, ny = self.occupied.shape
        return (x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution)

    @property
    def is_empty(self) -> bool:
        return self._empty

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Exact distance to the occupied squares outside them; inside, minus the distance to
        the cell's own boundary (a lower bound on the depth)."""
        pts = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(pts.reshape(-1, 2))
        occupied, center_distance, _, x0, y0, res = self.kernel_arrays
        out = _raster_signed_distance(flat, occupied, center_distance, x0, y0, res)
        return out.reshape(pts.shape[:-1])

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
        """The raster as its kernels take it: the occupied cells, their centres' distance to
        the nearest occupied centre, the cast's tiles (:func:`raster_jump_tiles`), x₀, y₀ and
        the resolution (a compiled loop takes them too)."""
        return (
            self.occupied,
            self._center_distance,
            self._jump_tiles,
            float(self.origin[0]),
            float(self.origin[1]),
            float(self.resolution),
        )

    def raycast(
        self, origin: np.ndarray, angle_min: float, step: float, n: int, max_range: float
    ) -> np.ndarray:
        """Ranges of n beams by grid traversal; inf where nothing is hit within max_range."""
        return cast_grid(
            float(origin[0]),
            float(origin[1]),
            angle_min,
            step,
            n,
            max_range,
            self._jump_tiles,
            *self.occupied.shape,
            float(self.origin[0]),
            float(self.origin[1]),
            float(self.resolution),
            *beam_trig(angle_min, step, n),
        )


@numba.njit(cache=True)
def _raster_signed_distance(
    points: np.ndarray,
    occupied: np.ndarray,
    center_distance: np.ndarray,
    x0: float,
    y0: float,
    res: float,
) -> np.ndarray:
    """Signed distance of each point to the union of occupied squares (RasterWorld).

    Let c be the centre of the raster cell nearest to p and D the distance from c to the nearest
    occupied centre. Every occupied centre is then at least D − |p − c| from p (triangle
    inequality), and the nearest square is no further than the square of the nearest centre,
    whose centre is at most D + |p − c| away; a square is at most half a diagonal nearer than
    its centre. So only squares whose centres lie in the annulus
    [D − |p − c|, D + |p − c| + res/√2] around p can be nearest: those are measured exactly."""
    nx, ny = occupied.shape
    half = 0.5 * res
    out = np.empty(points.shape[0])
    for n in range(points.shape[0]):
        px, py = points[n, 0], points[n, 1]
        ix = int(math.floor((px - x0) / res))
        iy = int(math.floor((py - y0) / res))
        if 0 <= ix < nx and 0 <= iy < ny and occupied[ix, iy]:
            rx = px - (ix * res + x0)
            ry = py - (iy * res + y0)
            out[n] = -min(min(rx, res - rx), min(ry, res - ry))
            continue
        cx = min(max(ix, 0), nx - 1)
        cy = min(max(iy, 0), ny - 1)
        d_c = center_distance[cx, cy]
        if not math.isfinite(d_c):
            out[n] = math.inf
            continue
        off = math.hypot(px - ((cx + 0.5) * res + x0), py - ((cy + 0.5) * res + y0))
        slack = 1e-9 * (1.0 + d_c + off)
        r_out = d_c + off + half * SQRT2 + slack
        r_in = max(d_c - off - slack, 0.0)
        best = math.inf
        j_lo = max(int(math.floor((py - r_out - y0) / res - 0.5)) - 1, 0)
        j_hi = min(int(math.ceil((py + r_out - y0) / res - 0.5)) + 1, ny - 1)
        for j in range(j_lo, j_hi + 1):
            cyj = (j + 0.5) * res + y0
            dyc = cyj - py
            if dyc * dyc > r_out * r_out:
                continue
            x_out = math.sqrt(r_out * r_out - dyc * dyc)
            x_in = math.sqrt(max(r_in * r_in - dyc * dyc, 0.0))
            dy = max(abs(dyc) - half, 0.0)
            # The left and the right run of the annulus in this row (one run when x_in = 0).
            for side in range(2):
                if side == 0:
                    a, b = px - x_out, px - x_in
                else:
                    a, b = px + x_in, px + x_out
                i_lo = max(int(math.floor((a - x0) / res - 0.5)) - 1, 0)
                i_hi = min(int(math.ceil((b - x0) / res - 0.5)) + 1, nx - 1)
                for i in range(i_lo, i_hi + 1):
                    if occupied[i, j]:
                        dx = max(abs(px - ((i + 0.5) * res + x0)) - half, 0.0)
                        d = math.sqrt(dx * dx + dy * dy)
                        if d < best:
                            best = d
        out[n] = best
    return out


#: Anything the simulator can use as ground truth.
Obstacles = World | RasterWorld


@numba.njit(cache=True)
def _signed_distance_kernel(
    points: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    edges: np.ndarray,
    owner: np.ndarray,
    n_polygons: int,
) -> np.ndarray:
    """Signed distance to circles ∪ polygons: the minimum outside, the deepest depth inside."""
    circ = _circle_signed_distance(points, centers, radii)
    if n_polygons == 0:
        return circ
    poly = _polygon_signed_distance(points, edges, owner, n_polygons)
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        a, b = circ[i], poly[i]
        out[i] = min(a, b) if (a >= 0.0 and b >= 0.0) else min(min(a, 0.0), min(b, 0.0))
    return out
