"""Whether a known world meets the certified lidar estimate's world assumption
(docs/lidar_estimate.md): every obstacle boundary point x sees a disc D of diameter w inside
the obstacle, with conv(x ∪ D) inside too, under an angle >= α.

Checked per convex-or-not piece (a circle, a polygon, a raster cell): a boundary point of a
union lies on the boundary of one of its pieces, and that piece's disc serves the union. The
check is exact up to 1e-4·w (shapely's polygonised circles; docs/lidar_estimate.md, "checking
a known world").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.ops
from shapely.geometry.polygon import orient

from safetrack.world import RasterWorld, World
from safetrack.world.movers import MovingWorld

#: Relative slack of the angle comparisons: rounding only (a world drawn at exactly the assumed
#: angle passes).
_REL = 1e-12
#: Segments per quarter circle of the polygonised discs.
_QUAD = 64
#: The check's resolution, relative to the width: shapely's arcs are chords, off the true
#: circles by w·(1 − cos(π/256))/2 < 1e-5·w; points that close to a covered one count as covered.
_TOL = 1e-4


@dataclass(frozen=True)
class AssumptionViolation:
    """The first obstacle that breaks the assumption: which key it contradicts and why."""

    key: str
    problem: str
    value: float


def corner_angles(polygon: shapely.Polygon) -> list[tuple[float, np.ndarray]]:
    """(interior angle [rad], vertex) at every convex vertex of every ring of ``polygon``
    (the obstacle's inside: exterior counter-clockwise, holes clockwise)."""
    out: list[tuple[float, np.ndarray]] = []
    oriented = orient(polygon, 1.0)
    for ring in (oriented.exterior, *oriented.interiors):
        pts = np.asarray(ring.coords)[:-1]
        n = len(pts)
        for i in range(n):
            prev, v, nxt = pts[i - 1], pts[i], pts[(i + 1) % n]
            a, b = v - prev, nxt - v
            turn = math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])
            # Obstacle on the left of travel: a left turn is a convex corner of angle π − turn.
            if turn > 0:
                out.append((math.pi - turn, v))
    return out


def _disc(center: np.ndarray, radius: float, outside: bool) -> shapely.Polygon:
    """A polygonised disc: inside the true disc, or (``outside``) containing it."""
    if outside:
        radius /= math.cos(math.pi / (4 * _QUAD))
    return shapely.Point(center).buffer(radius, quad_segs=_QUAD)


def polygon_violation(
    polygon: shapely.Polygon, min_corner: float, min_width: float
) -> tuple[str, str, float] | None:
    """(key, problem, value) when ``polygon`` breaks the assumption (α, w), else None. The
    width check runs for a width 3·10⁻⁴ larger than asked, so that what passes meets w itself
    despite the check's polygonised circles; corner angles are exact up to rounding."""
    asked = min_width
    min_width *= 1 + 3 * _TOL
    for angle, v in corner_angles(polygon):
        if angle < min_corner * (1 - _REL):
            return (
                "sensing.min_corner_deg",
                f"has a corner of {math.degrees(angle):.4g}° at ({v[0]:.4g}, {v[1]:.4g}), "
                f"below the assumed {math.degrees(min_corner):.4g}°",
                math.degrees(angle),
            )
    half = 0.5 * min_width
    scale = max(1.0, *(abs(c) for c in polygon.bounds))
    # Centres of the discs of radius w/2 inside.
    inner = polygon.buffer(-half, quad_segs=_QUAD)
    if inner.is_empty:
        return "sensing.min_obstacle_width", f"is thinner than {asked:.4g} m", asked
    covers = [inner.buffer(half, quad_segs=_QUAD)]
    reach = half / math.sin(0.5 * min_corner)
    fits = polygon.buffer(_TOL * min_width + 1e-9 * scale)
    for _, v in corner_angles(polygon):
        _, c = shapely.ops.nearest_points(shapely.Point(v), inner)
        centre = np.array(c.coords[0])
        if math.dist(v, centre) > reach * (1 + _REL):
            return (
                "sensing.min_obstacle_width",
                f"is thinner than {asked:.4g} m near its corner at ({v[0]:.4g}, {v[1]:.4g})",
                asked,
            )
        hull_out = shapely.MultiPoint([v]).union(_disc(centre, half, True)).convex_hull
        if not fits.contains(hull_out):
            return (
                "sensing.min_obstacle_width",
                f"is too thin near its corner at ({v[0]:.4g}, {v[1]:.4g}) for a disc of "
                f"{asked:.4g} m",
                asked,
            )
        covers.append(shapely.MultiPoint([v]).union(_disc(centre, half, False)).convex_hull)
    cover = shapely.union_all(covers).buffer(_TOL * min_width + 1e-9 * scale)
    left = polygon.boundary.difference(cover)
    if left.length > 1e-6 * scale:
        x, y = np.asarray(left.representative_point().coords[0])
        return (
            "sensing.min_obstacle_width",
            f"is thinner than {asked:.4g} m at ({x:.4g}, {y:.4g})",
            asked,
        )
    return None


def world_violation(
    world: object, min_corner: float, min_width: float
) -> AssumptionViolation | None:
    """The first obstacle of a known planar world that breaks (α, w), or None; worlds of
    other kinds (3-D) are not checked here."""
    deg = math.degrees(min_corner)
    scene = getattr(world, "scene", None)
    if scene is not None and hasattr(scene, "world"):
        # A physics engine's world: the shapes it was built from.
        return world_violation(scene.world, min_corner, min_width)
    if isinstance(world, MovingWorld):
        for m in world.movers:
            if 2.0 * m.radius < min_width:
                return AssumptionViolation(
                    "sensing.min_obstacle_width",
                    f"mover {m.name} (radius {m.radius:.4g} m) is narrower than the assumed "
                    f"{min_width:.4g} m",
                    min_width,
                )
        return (
            None if world.static is None else world_violation(world.static, min_corner, min_width)
        )
    if isinstance(world, RasterWorld):
        if not world.occupied.any():
            return None
        res = world.resolution
        if min_corner > 0.5 * math.pi * (1 + _REL):
            return AssumptionViolation(
                "sensing.min_corner_deg",
                f"the map's cells have corners of 90°, below the assumed {deg:.4g}°",
                deg,
            )
        if res < min_width:
            return AssumptionViolation(
                "sensing.min_obstacle_width",
                f"the map's cells ({res:.4g} m) are narrower than the assumed {min_width:.4g} m",
                min_width,
            )
        return None
    if not isinstance(world, World):
        return None
    for i, r in enumerate(world.circle_radii):
        if 2.0 * r < min_width:
            return AssumptionViolation(
                "sensing.min_obstacle_width",
                f"circle {i} (radius {r:.4g} m) is narrower than the assumed {min_width:.4g} m",
                min_width,
            )
    for i, polygon in enumerate(world.polygons):
        found = polygon_violation(polygon, min_corner, min_width)
        if found is not None:
            key, problem, value = found
            return AssumptionViolation(key, f"polygon {i} {problem}", value)
    return None
