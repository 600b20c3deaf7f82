"""A 3-D range sensor (beyond the paper): a grid of beams in azimuth and elevation that covers
the whole sphere, and the visibility-based distance estimate d̂ from one scan (docs/3d.md).

Beams: ``n_azimuth`` uniform azimuths on each of ``n_elevation`` rows strictly between the
poles (row j at elevation −90° + (j + 1)·180°/(n_elevation + 1)), plus one beam at each pole.
Their end points (the hit, or the maximum range) are the vertices of a closed triangle mesh —
quads between rows, fans at the poles — that bounds the star-shaped region V the scan saw free.

d̂(g) = min(dist(g, ∂V), R − ‖g − o‖) − m − footprint (negative outside V), with m the beam-gap
margin of the grid (:func:`grid_gap_margin`). Like the lidar's estimate it is 1-Lipschitz (a
signed distance to a set, capped by a 1-Lipschitz function) and never above the distance to the
nearest hit (every hit lies on ∂V). The beams must cover the sphere: with a limited vertical
field of view the unseen region would touch the sensor and d̂ would be 0 at the robot.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.world.three_d import _point_triangle_distance


class Scan3D(NamedTuple):
    """One 3-D scan: origin (3,), unit beam directions (n, 3), ranges (n,) (inf: no return
    within ``max_range``), the grid's shape and a time stamp."""

    origin: np.ndarray
    directions: np.ndarray
    ranges: np.ndarray
    max_range: float
    n_azimuth: int
    n_elevation: int
    stamp: float = 0.0
    #: The boundary mesh: end points, triangle centres and bounding radii
    #: (:func:`boundary_mesh`), computed once per scan by :func:`scan3d` (None: when needed).
    mesh: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def hits(self) -> np.ndarray:
        """The end points of beams that returned (k, 3)."""
        hit = np.isfinite(self.ranges)
        return self.origin + self.ranges[hit, None] * self.directions[hit]

    @property
    def end_points(self) -> np.ndarray:
        """Every beam's end point: its hit, or its maximum range."""
        r = np.minimum(self.ranges, self.max_range)
        return self.origin + r[:, None] * self.directions


@dataclass(frozen=True)
class RangeSensor3DParams:
    """The beam grid (default 64 × 16 + 2 poles = 1026 beams) and the maximum range [m]."""

    n_azimuth: int = 64
    n_elevation: int = 16
    max_range: float = 25.0

    def __post_init__(self) -> None:
        for name, low in (("n_azimuth", 3), ("n_elevation", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= low):
                raise InvalidParameterError(
                    f"sensing.{name}", f"must be a whole number >= {low}", value, "e.g. 64 × 16"
                )
        if not (math.isfinite(self.max_range) and self.max_range > 0):
            raise InvalidParameterError(
                "sensing.sensing_range", "must be > 0", self.max_range, "e.g. 25"
            )

    @property
    def n_beams(self) -> int:
        return self.n_azimuth * self.n_elevation + 2

    @property
    def directions(self) -> np.ndarray:
        return _grid(self.n_azimuth, self.n_elevation)[0]

    @property
    def triangles(self) -> np.ndarray:
        return _grid(self.n_azimuth, self.n_elevation)[1]


@functools.lru_cache(maxsize=8)
def _grid(n_az: int, n_el: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Beam directions (n, 3), the boundary mesh's triangles (T, 3) as beam indices, and the
    grid's covering angle (every direction within it of a beam)."""
    az = 2.0 * math.pi * np.arange(n_az) / n_az
    el = -0.5 * math.pi + math.pi * (np.arange(n_el) + 1) / (n_el + 1)
    ee, aa = np.meshgrid(el, az, indexing="ij")
    rows = np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], axis=-1)
    dirs = np.vstack([rows.reshape(-1, 3), [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]])
    south, north = n_az * n_el, n_az * n_el + 1
    tris = []
    for i in range(n_az):
        i1 = (i + 1) % n_az
        tris.append((south, i1, i))
        tris.append((north, (n_el - 1) * n_az + i, (n_el - 1) * n_az + i1))
        for j in range(n_el - 1):
            a, b = j * n_az + i, j * n_az + i1
            c, d = (j + 1) * n_az + i1, (j + 1) * n_az + i
            tris.append((a, b, c))
            tris.append((a, c, d))
    triangles = np.asarray(tris, dtype=np.int64)
    cover = 0.0
    for t in triangles:
        p = dirs[t]
        # The plane through three unit vectors cuts the sphere in their circumcircle, of planar
        # radius R = sin θ for the angular radius θ of the cap it bounds; every direction in the
        # triangle is within θ of a vertex (within the circumcentre's θ when it is inside, within
        # half the longest side otherwise, which is less).
        a_, b_, c_ = (
            np.linalg.norm(p[1] - p[2]),
            np.linalg.norm(p[0] - p[2]),
            np.linalg.norm(p[0] - p[1]),
        )
        area = 0.5 * np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))
        radius = a_ * b_ * c_ / (4.0 * area) if area > 0 else 1.0
        cover = max(cover, math.asin(min(radius, 1.0)))
    dirs.setflags(write=False)
    triangles.setflags(write=False)
    return dirs, triangles, cover


def grid_gap_margin(params: RangeSensor3DParams, trusted_range: float) -> float:
    """m = 2R·sin(θ) for a beam grid whose every direction is within θ of a beam.

    A ball of radius ρ at range r ≤ R whose centre direction is within θ of a beam meets that
    beam when ρ ≥ r·sin θ; a beam that met an obstacle before its end point would have returned
    it. So an obstacle that contains, around each of its points, a ball of diameter m cannot lie
    inside V unseen, and ‖g − x‖ ≥ dist(g, ∂V) − m for every obstacle point x (the 3-D form of
    the lidar's 2R·sin(δ/2)). Thinner obstacles (wires, leaves) are not covered."""
    cover = _grid(params.n_azimuth, params.n_elevation)[2]
    return 2.0 * trusted_range * math.sin(min(cover, 0.5 * math.pi))


def scan3d(
    world: object, position: np.ndarray, params: RangeSensor3DParams, stamp: float = 0.0
) -> Scan3D:
    """Cast every beam of the grid from ``position`` against ``world`` (a World3D)."""
    origin = np.asarray(position, dtype=float)[:3].copy()
    dirs = params.directions
    ranges = world.raycast(origin, dirs, params.max_range)
    scan = Scan3D(
        origin, dirs, ranges, params.max_range, params.n_azimuth, params.n_elevation, stamp
    )
    return scan._replace(mesh=boundary_mesh(scan))


@dataclass(frozen=True, eq=False)
class RangeSensor3D:
    """The 3-D range sensor at the constrained position y ∈ R³ and its estimate d̂ (module
    docstring): minus the footprint radius, a fixed ``margin`` and the grid's gap margin for
    ``trusted_range`` (default the maximum range), truncated at the maximum range. A new scan
    every ``scan_every`` control periods (a static world: an older scan still bounds the
    distance from below)."""

    world: object | None
    params: RangeSensor3DParams = RangeSensor3DParams()
    footprint_radius: float = 0.0
    margin: float = 0.0
    trusted_range: float | None = None
    scan_every: int = 1

    def __post_init__(self) -> None:
        if self.trusted_range is not None and not 0 < self.trusted_range <= self.params.max_range:
            raise InvalidParameterError(
                "sensing.trusted_range", "must be in (0, sensing_range]", self.trusted_range, ""
            )
        if not self.margin >= 0:
            raise InvalidParameterError("sensing.margin", "must be >= 0", self.margin, "")
        if isinstance(self.scan_every, bool) or not (
            isinstance(self.scan_every, int) and self.scan_every >= 1
        ):
            raise InvalidParameterError(
                "sensing.scan_every", "must be a whole number >= 1", self.scan_every, "e.g. 5"
            )

    @property
    def sensing_range(self) -> float:
        return self.params.max_range

    @property
    def trusted(self) -> float:
        return self.trusted_range or self.params.max_range

    @property
    def nominal_margin(self) -> float:
        """Everything subtracted from the distance to ∂V: footprint, margin and gap margin."""
        return self.footprint_radius + self.margin + grid_gap_margin(self.params, self.trusted)

    def sense(
        self, position: np.ndarray, step: int = 0, seed: int | None = None, stamp: float = 0.0
    ) -> Scan3D:
        if self.world is None:
            raise InvalidParameterError(
                "sensing.world", "this sensor has no world to scan", None, "give a world"
            )
        return scan3d(self.world, position, self.params, stamp)

    def distance(self, observation: Scan3D, point: np.ndarray) -> float:
        return float(self.distances(observation, np.asarray(point, dtype=float)[None, :])[0])

    def distances(self, observation: Scan3D, points: np.ndarray) -> np.ndarray:
        """d̂ at each row of ``points`` (n, >= 3), in one compiled call."""
        _, triangles, _ = _grid(observation.n_azimuth, observation.n_elevation)
        ends, centres, radii = observation.mesh or boundary_mesh(observation)
        return visible_distances_3d(
            observation.origin,
            ends,
            triangles,
            centres,
            radii,
            np.ascontiguousarray(np.asarray(points, dtype=float)[:, :3]),
            self.trusted,
            self.nominal_margin,
            self.params.max_range,
            observation.n_azimuth,
            observation.n_elevation,
        )


@numba.njit(cache=True)
def _in_cone(origin: np.ndarray, ends: np.ndarray, tri: np.ndarray, u: np.ndarray) -> float:
    """α + β + γ when u = α a + β b + γ c with α, β, γ >= 0 (u in the cone of the triangle's
    three beams; the triangle's plane is at α + β + γ = 1), −1 when u is outside the cone.
    Cramer's rule in scalars."""
    a, b, c = ends[tri[0]], ends[tri[1]], ends[tri[2]]
    ax, ay, az = a[0] - origin[0], a[1] - origin[1], a[2] - origin[2]
    bx, by, bz = b[0] - origin[0], b[1] - origin[1], b[2] - origin[2]
    cx, cy, cz = c[0] - origin[0], c[1] - origin[1], c[2] - origin[2]
    # b × c, c × a, a × b
    bcx, bcy, bcz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
    det = ax * bcx + ay * bcy + az * bcz
    if det == 0.0:
        return -1.0
    cax, cay, caz = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax
    abx, aby, abz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    alpha = (u[0] * bcx + u[1] * bcy + u[2] * bcz) / det
    beta = (u[0] * cax + u[1] * cay + u[2] * caz) / det
    gamma = (u[0] * abx + u[1] * aby + u[2] * abz) / det
    if alpha >= -1e-12 and beta >= -1e-12 and gamma >= -1e-12:
        return alpha + beta + gamma
    return -1.0


@numba.njit(cache=True)
def _inside(
    origin: np.ndarray, ends: np.ndarray, triangles: np.ndarray, q: np.ndarray, n_az: int, n_el: int
) -> bool:
    """Whether q lies inside the star-shaped V: the triangle whose cone holds q's direction
    (searched among the grid cells around its azimuth and elevation, then all) has q before
    its plane."""
    u = q - origin
    r = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    if r == 0.0:
        return True
    stride = 2 * n_el
    az = math.atan2(u[1], u[0]) % (2.0 * math.pi)
    i = int(az / (2.0 * math.pi) * n_az) % n_az
    el = math.asin(max(-1.0, min(1.0, u[2] / r)))
    j = int(math.floor((el + 0.5 * math.pi) / math.pi * (n_el + 1))) - 1
    for di in range(-1, 2):
        ii = (i + di) % n_az
        for k in range(stride):
            if k >= 2:
                row = (k - 2) // 2
                if row < j - 1 or row > j + 1:
                    continue
            s = _in_cone(origin, ends, triangles[ii * stride + k], u)
            if s >= 0.0:
                return s < 1.0
    for t in range(triangles.shape[0]):
        s = _in_cone(origin, ends, triangles[t], u)
        if s >= 0.0:
            return s < 1.0
    return False


def boundary_mesh(scan: Scan3D) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scan's end points and its boundary triangles' centres and bounding radii."""
    ends = np.ascontiguousarray(scan.end_points)
    triangles = _grid(scan.n_azimuth, scan.n_elevation)[1]
    return (ends, *boundary_bounds(ends, triangles))


@numba.njit(cache=True)
def boundary_bounds(ends: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each boundary triangle's centroid and the radius of the sphere around it that holds it."""
    n_t = triangles.shape[0]
    centres = np.empty((n_t, 3))
    radii = np.empty(n_t)
    for t in range(n_t):
        r2 = 0.0
        for axis in range(3):
            centres[t, axis] = (
                ends[triangles[t, 0], axis]
                + ends[triangles[t, 1], axis]
                + ends[triangles[t, 2], axis]
            ) / 3.0
        for k in range(3):
            v = triangles[t, k]
            dx = ends[v, 0] - centres[t, 0]
            dy = ends[v, 1] - centres[t, 1]
            dz = ends[v, 2] - centres[t, 2]
            r2 = max(r2, dx * dx + dy * dy + dz * dz)
        radii[t] = math.sqrt(r2)
    return centres, radii


@numba.njit(cache=True)
def visible_distances_3d(
    origin: np.ndarray,
    ends: np.ndarray,
    triangles: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    points: np.ndarray,
    trusted: float,
    margin: float,
    beta: float,
    n_az: int,
    n_el: int,
) -> np.ndarray:
    """d̂ at each point (module docstring): min(±dist(q, ∂V), R − ‖q − o‖) − ``margin``, + inside
    V and − outside, truncated at β. The nearest end point (on ∂V) bounds the distance first;
    triangles whose bounding sphere (``centres``, ``radii``) is beyond it are skipped."""
    n_t = triangles.shape[0]
    out = np.empty(points.shape[0])
    for n in range(points.shape[0]):
        q = points[n]
        rx, ry, rz = q[0] - origin[0], q[1] - origin[1], q[2] - origin[2]
        cap = trusted - math.sqrt(rx * rx + ry * ry + rz * rz)
        inside = _inside(origin, ends, triangles, q, n_az, n_el)
        if inside and cap <= 0.0:
            out[n] = cap - margin
            continue
        # Inside, only a boundary nearer than the cap changes the answer; the nearest end point
        # lies on the boundary.
        best = cap if inside else math.inf
        for k in range(ends.shape[0]):
            dx, dy, dz = q[0] - ends[k, 0], q[1] - ends[k, 1], q[2] - ends[k, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best * best:
                best = math.sqrt(d2)
        for t in range(n_t):
            dx, dy, dz = q[0] - centres[t, 0], q[1] - centres[t, 1], q[2] - centres[t, 2]
            # |q − centre| − radius >= best, without a square root.
            reach = best + radii[t]
            if dx * dx + dy * dy + dz * dz >= reach * reach:
                continue
            d = _point_triangle_distance(
                q, ends[triangles[t, 0]], ends[triangles[t, 1]], ends[triangles[t, 2]]
            )
            if d < best:
                best = d
        out[n] = min(best - margin, beta) if inside else -best - margin
    return out
