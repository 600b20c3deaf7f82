"""Known obstacle worlds in the constrained output plane: circles and (non-convex) polygons.

This is the ground truth: sensors measure it, the audit checks clearance against it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
import shapely

from safetrack.errors import InvalidParameterError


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
