"""Known obstacle worlds in the constrained output plane: circles and (non-convex) polygons.

This is the ground truth: sensors measure it, the audit checks clearance against it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
import shapely
from scipy.spatial import cKDTree

from safetrack.errors import InvalidParameterError
from safetrack.raycast import cast_grid, cast_shapes


class _ClearanceQueries:
    """Clearance and collision from a ``signed_distance`` (shared by every world type)."""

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
        signed = _signed_distance_kernel(
            flat,
            self.circle_centers,
            self.circle_radii,
            self.edges,
            self._edge_owner,
            len(self.polygons),
        )
        return signed.reshape(pts.shape[:-1])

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
    obstacle set is the union of the occupied squares. Distances are exact outside (nearest
    occupied cells from a KD-tree of cell centres, then the exact point-to-square distance).
    """

    occupied: np.ndarray
    origin: tuple[float, float] = (0.0, 0.0)
    resolution: float = 1.0

    def __post_init__(self) -> None:
        occ = np.ascontiguousarray(np.asarray(self.occupied, dtype=bool))
        if occ.ndim != 2 or occ.size == 0:
            raise InvalidParameterError("map", "must be a non-empty 2-D raster", occ.shape, "")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise InvalidParameterError("map.resolution", "must be > 0", self.resolution, "")
        object.__setattr__(self, "occupied", occ)
        centers = (np.argwhere(occ) + 0.5) * self.resolution + np.asarray(self.origin)
        object.__setattr__(self, "_centers", centers)
        object.__setattr__(self, "_tree", cKDTree(centers) if len(centers) else None)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        x0, y0 = self.origin
        nx, ny = self.occupied.shape
        return (x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution)

    @property
    def is_empty(self) -> bool:
        return self._tree is None

    def _cell_of(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        idx = np.floor((flat - np.asarray(self.origin)) / self.resolution).astype(np.int64)
        nx, ny = self.occupied.shape
        inside = (idx[:, 0] >= 0) & (idx[:, 0] < nx) & (idx[:, 1] >= 0) & (idx[:, 1] < ny)
        occ = np.zeros(len(flat), dtype=bool)
        occ[inside] = self.occupied[idx[inside, 0], idx[inside, 1]]
        return idx, occ

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Exact distance to the occupied squares outside them; inside, minus the distance to
        the cell's own boundary (a lower bound on the depth)."""
        pts = np.asarray(points, dtype=float)
        flat = pts.reshape(-1, 2)
        if self._tree is None:
            return np.full(pts.shape[:-1], np.inf)
        half = 0.5 * self.resolution
        nearest, _ = self._tree.query(flat)
        out = np.empty(len(flat))
        for i, p in enumerate(flat):
            # Any square whose centre is within nearest + half-diagonal may be the closest one.
            cand = self._tree.query_ball_point(p, nearest[i] + half * math.sqrt(2.0) + 1e-12)
            c = self._centers[cand]
            dx = np.maximum(np.abs(p[0] - c[:, 0]) - half, 0.0)
            dy = np.maximum(np.abs(p[1] - c[:, 1]) - half, 0.0)
            out[i] = np.sqrt(dx * dx + dy * dy).min()
        idx, occ = self._cell_of(flat)
        if np.any(occ):
            lo = idx[occ] * self.resolution + np.asarray(self.origin)
            rel = flat[occ] - lo
            depth = np.minimum(rel, self.resolution - rel).min(axis=1)
            out[occ] = -depth
        return out.reshape(pts.shape[:-1])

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
            self.occupied,
            float(self.origin[0]),
            float(self.origin[1]),
            float(self.resolution),
        )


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
