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


@dataclass(frozen=True, eq=False)
class World:
    """Obstacles O₁ ⊂ R²: circles (centres (k, 2), radii (k,)) and polygons (shapely).

    Distances are exact: circles analytically, polygons with shapely 2's vectorised distance to
    the polygon boundary. ``bounds`` is the region of interest (xmin, ymin, xmax, ymax) used by
    maps and plots.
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
        object.__setattr__(self, "edges", _polygon_edges(self.polygons))
        if self.bounds is None:
            object.__setattr__(self, "bounds", self._default_bounds())

    @classmethod
    def from_shapes(
        cls,
        circles: Sequence[tuple[Sequence[float], float]] = (),
        polygons: Sequence[Sequence[Sequence[float]]] = (),
        bounds: tuple[float, float, float, float] | None = None,
    ) -> World:
        """Build from ``[((cx, cy), r), ...]`` and ``[[(x, y), ...], ...]``."""
        centers = np.array([c for c, _ in circles], dtype=float).reshape(-1, 2)
        radii = np.array([r for _, r in circles], dtype=float)
        polys = tuple(shapely.Polygon(np.asarray(p, dtype=float)) for p in polygons)
        return cls(centers, radii, polys, bounds)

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
        signed = _circle_signed_distance(flat, self.circle_centers, self.circle_radii)
        if self._union is not None:
            d_b = shapely.distance(shapely.points(flat), self._boundary)
            inside = shapely.contains_xy(self._union, flat[:, 0], flat[:, 1])
            signed = _combine_signed(signed, np.where(inside, -d_b, d_b))
        return signed.reshape(pts.shape[:-1])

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

    def clearance(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        """Signed distance minus a footprint radius: < 0 means a robot of that radius collides."""
        return self.signed_distance(points) - footprint_radius

    def collides(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        """True where a disc robot of ``footprint_radius`` centred at the point touches O₁'s
        interior."""
        return self.clearance(points, footprint_radius) < 0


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


def _combine_signed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed distance to the union of two obstacle sets (inside wins; depth as documented)."""
    both_out = (a >= 0) & (b >= 0)
    return np.where(both_out, np.minimum(a, b), np.minimum(np.minimum(a, 0), np.minimum(b, 0)))


def _polygon_edges(polygons: tuple[shapely.Polygon, ...]) -> np.ndarray:
    """All boundary edges (exterior and holes) as (E, 4) rows (ax, ay, bx, by)."""
    rows = []
    for poly in polygons:
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords, dtype=float)
            rows.append(np.hstack([xy[:-1], xy[1:]]))
    return np.ascontiguousarray(np.vstack(rows)) if rows else np.zeros((0, 4))


@dataclass(frozen=True, eq=False)
class RasterWorld:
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

    def clearance(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        return self.signed_distance(points) - footprint_radius

    def collides(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        return self.clearance(points, footprint_radius) < 0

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
