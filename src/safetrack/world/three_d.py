"""Known obstacle worlds in R³ (beyond the paper's plane): spheres, boxes (axis-aligned or
rotated), vertical cylinders and triangle meshes.

The ground truth for 3-D runs: the range sensor casts its beams against it and the simulator
checks clearance against it. Distances are exact: primitives by their signed distance
functions, meshes by the exact point-to-triangle distance with the sign of the generalised
winding number (inside a closed mesh it is 1), all compiled with numba. Mesh beams are cast by
Embree (``embreex``, the optional extra ``3d``), primitives' beams analytically in compiled code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numba
import numpy as np

from safetrack.errors import InvalidParameterError, MapFormatError
from safetrack.world import _ClearanceQueries

#: Mesh hits come from Embree in single precision: a range is trusted to this relative error,
#: and to this one relative to the coordinates (origin, vertices; 16 float32 epsilons).
MESH_RANGE_TOLERANCE = 1e-5
MESH_COORD_TOLERANCE = 1e-6


def _array(value: Any, shape: tuple[int, ...], field_name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(field_name, "must be finite numbers", arr.tolist(), "")
    return arr


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll) [rad], the box's axes in world coordinates (columns)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


@dataclass(frozen=True, eq=False)
class World3D(_ClearanceQueries):
    """Obstacles O₁ ⊂ R³: spheres (centres (k, 3), radii (k,)), boxes (centres (k, 3), half
    extents (k, 3), rotations (k, 3, 3) whose columns are the box axes), vertical cylinders
    (axis points (k, 2), radii (k,), z ranges (k, 2)) and triangle meshes (triangles (t, 3, 3),
    closed for the inside test). ``bounds`` = (xmin, ymin, zmin, xmax, ymax, zmax) is the region
    of interest for maps and plots."""

    sphere_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sphere_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    box_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    box_half_extents: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    box_rotations: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    cylinder_axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cylinder_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cylinder_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    bounds: tuple[float, float, float, float, float, float] | None = None
    dimension: ClassVar[int] = 3

    def thinnest_primitive(self) -> tuple[str, int, float] | None:
        """The primitive of least thickness (kind, index, thickness [m]): a sphere's diameter, a
        box's least edge, a cylinder's diameter or height; None without primitives (meshes are
        not measured)."""
        found: list[tuple[float, str, int]] = []
        for kind, sizes in (
            ("spheres", 2.0 * self.sphere_radii),
            (
                "boxes",
                2.0 * self.box_half_extents.min(axis=1) if len(self.box_half_extents) else [],
            ),
            (
                "cylinders",
                np.minimum(
                    2.0 * self.cylinder_radii, self.cylinder_z[:, 1] - self.cylinder_z[:, 0]
                ),
            ),
        ):
            if len(sizes):
                i = int(np.argmin(sizes))
                found.append((float(sizes[i]), kind, i))
        if not found:
            return None
        thickness, kind, i = min(found)
        return kind, i, thickness

    def __post_init__(self) -> None:
        sc = _array(self.sphere_centers, (-1, 3), "world.spheres")
        sr = _array(self.sphere_radii, (-1,), "world.spheres")
        bc = _array(self.box_centers, (-1, 3), "world.boxes")
        bh = _array(self.box_half_extents, (-1, 3), "world.boxes")
        br = _array(self.box_rotations, (-1, 3, 3), "world.boxes")
        ca = _array(self.cylinder_axes, (-1, 2), "world.cylinders")
        cr = _array(self.cylinder_radii, (-1,), "world.cylinders")
        cz = _array(self.cylinder_z, (-1, 2), "world.cylinders")
        tri = _array(self.triangles, (-1, 3, 3), "world.file")
        if sc.shape[0] != sr.shape[0] or np.any(sr <= 0):
            raise InvalidParameterError(
                "world.spheres", "need one radius > 0 per centre", sr.tolist(), ""
            )
        if not (bc.shape[0] == bh.shape[0] == br.shape[0]) or np.any(bh <= 0):
            raise InvalidParameterError(
                "world.boxes", "need half extents > 0 and a rotation per box", bh.tolist(), ""
            )
        for rot in br:
            if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-9):
                raise InvalidParameterError(
                    "world.boxes", "a rotation must be orthonormal", rot.tolist(), ""
                )
        if not (ca.shape[0] == cr.shape[0] == cz.shape[0]) or np.any(cr <= 0):
            raise InvalidParameterError(
                "world.cylinders", "need one radius > 0 and a z range per axis", cr.tolist(), ""
            )
        if np.any(cz[:, 1] <= cz[:, 0]):
            raise InvalidParameterError(
                "world.cylinders", "z ranges must have top > bottom", cz.tolist(), ""
            )
        for name, arr in (
            ("sphere_centers", sc),
            ("sphere_radii", sr),
            ("box_centers", bc),
            ("box_half_extents", bh),
            ("box_rotations", np.ascontiguousarray(br)),
            ("cylinder_axes", ca),
            ("cylinder_radii", cr),
            ("cylinder_z", cz),
            ("triangles", np.ascontiguousarray(tri)),
        ):
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_embree", None)
        if self.bounds is None:
            object.__setattr__(self, "bounds", self._default_bounds())
        elif len(self.bounds) != 6 or not all(math.isfinite(b) for b in self.bounds):
            raise InvalidParameterError(
                "world.bounds", "must be 6 finite numbers", self.bounds, "[xmin, ymin, zmin, …]"
            )

    def _default_bounds(self) -> tuple[float, float, float, float, float, float]:
        lo, hi = [], []
        if len(self.sphere_radii):
            lo.append((self.sphere_centers - self.sphere_radii[:, None]).min(axis=0))
            hi.append((self.sphere_centers + self.sphere_radii[:, None]).max(axis=0))
        if len(self.box_centers):
            # |R|·h bounds a rotated box's extent along each axis.
            extent = np.einsum("kij,kj->ki", np.abs(self.box_rotations), self.box_half_extents)
            lo.append((self.box_centers - extent).min(axis=0))
            hi.append((self.box_centers + extent).max(axis=0))
        if len(self.cylinder_radii):
            r = self.cylinder_radii[:, None]
            lo.append(np.column_stack([self.cylinder_axes - r, self.cylinder_z[:, :1]]).min(axis=0))
            hi.append(np.column_stack([self.cylinder_axes + r, self.cylinder_z[:, 1:]]).max(axis=0))
        if len(self.triangles):
            lo.append(self.triangles.reshape(-1, 3).min(axis=0))
            hi.append(self.triangles.reshape(-1, 3).max(axis=0))
        if not lo:
            return (-1.0, -1.0, -1.0, 1.0, 1.0, 1.0)
        low, high = np.min(lo, axis=0), np.max(hi, axis=0)
        return (*low.tolist(), *high.tolist())

    @property
    def is_empty(self) -> bool:
        return not (
            len(self.sphere_radii)
            or len(self.box_centers)
            or len(self.cylinder_radii)
            or len(self.triangles)
        )

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Exact signed distance of each point (…, 3) to O₁ (negative inside)."""
        pts = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(pts.reshape(-1, 3))
        out = _primitives_signed_distance(
            flat,
            self.sphere_centers,
            self.sphere_radii,
            self.box_centers,
            self.box_half_extents,
            self.box_rotations,
            self.cylinder_axes,
            self.cylinder_radii,
            self.cylinder_z,
        )
        if len(self.triangles):
            out = np.minimum(out, _mesh_signed_distance(flat, self.triangles))
        return out.reshape(pts.shape[:-1])

    def raycast(self, origin: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        """Range along each unit direction (n, 3) from ``origin`` to O₁; inf beyond max_range."""
        o = np.asarray(origin, dtype=float).reshape(3)
        dirs = np.ascontiguousarray(directions, dtype=float)
        ranges = cast_primitives(
            o,
            dirs,
            max_range,
            self.sphere_centers,
            self.sphere_radii,
            self.box_centers,
            self.box_half_extents,
            self.box_rotations,
            self.cylinder_axes,
            self.cylinder_radii,
            self.cylinder_z,
        )
        if len(self.triangles):
            mesh = self._mesh_ranges(o, dirs)
            ranges = np.minimum(ranges, np.where(mesh <= max_range, mesh, np.inf))
        return ranges

    def _mesh_ranges(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        if self._embree is None:
            try:
                from embreex import mesh_construction, rtcore_scene
            except ImportError as exc:  # pragma: no cover - the extra is installed in CI
                raise InvalidParameterError(
                    "world.file",
                    "casting beams at a mesh needs embreex",
                    None,
                    "pip install 'safetrack[3d]'",
                ) from exc
            scene = rtcore_scene.EmbreeScene()
            mesh_construction.TriangleMesh(scene, self.triangles.astype(np.float32))
            object.__setattr__(self, "_embree", scene)
        n = dirs.shape[0]
        hits = self._embree.run(
            np.repeat(origin[None, :].astype(np.float32), n, axis=0),
            dirs.astype(np.float32),
            output=1,
        )
        ranges = hits["tfar"].astype(float)
        ranges[hits["geomID"] < 0] = np.inf
        # Single precision: report the hit no further than it can be — relative to the range,
        # and to the coordinates' own rounding (origin and vertices in float32).
        scale = 1.0 + float(np.max(np.abs(origin))) + float(np.max(np.abs(self.triangles)))
        return np.maximum(ranges * (1.0 - MESH_RANGE_TOLERANCE) - MESH_COORD_TOLERANCE * scale, 0.0)


def load_mesh_world(
    path: str | Path,
    scale: float = 1.0,
    offset: Sequence[float] = (0.0, 0.0, 0.0),
    bounds: tuple[float, ...] | None = None,
) -> World3D:
    """A triangle mesh file (STL, OBJ, PLY … whatever trimesh reads) as a world, scaled about
    the origin and then shifted by ``offset``."""
    try:
        import trimesh
    except ImportError as exc:  # pragma: no cover - the extra is installed in CI
        raise MapFormatError(
            str(path), "reading meshes needs trimesh", None, "pip install 'safetrack[3d]'"
        ) from exc
    p = Path(path)
    if not p.is_file():
        raise MapFormatError(str(p), "no such file", None, "check the path")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise InvalidParameterError("world.scale", "must be > 0", scale, "e.g. 1.0")
    try:
        loaded = trimesh.load(p, force="mesh")
    except Exception as exc:  # trimesh raises many kinds on a bad file
        raise MapFormatError(str(p), f"is not a mesh trimesh can read ({exc})", None, "") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MapFormatError(str(p), "holds no triangles", None, "export a triangle mesh")
    if not loaded.is_watertight:
        # Inside and outside (the winding number, and what a beam may start in) need a closed
        # surface.
        raise MapFormatError(
            str(p), "is not a closed (watertight) mesh", None, "close its holes, e.g. in Blender"
        )
    shift = _array(offset, (3,), "world.offset")
    triangles = np.asarray(loaded.vertices, dtype=float)[np.asarray(loaded.faces)] * scale + shift
    return World3D(triangles=triangles, bounds=tuple(bounds) if bounds is not None else None)


# -- compiled kernels ---------------------------------------------------------------------


@numba.njit(cache=True)
def _box_sdf(q0: float, q1: float, q2: float, h: np.ndarray) -> float:
    d0, d1, d2 = abs(q0) - h[0], abs(q1) - h[1], abs(q2) - h[2]
    outside = math.sqrt(max(d0, 0.0) ** 2 + max(d1, 0.0) ** 2 + max(d2, 0.0) ** 2)
    return outside + min(max(d0, max(d1, d2)), 0.0)


@numba.njit(cache=True)
def _primitives_signed_distance(
    points: np.ndarray,
    sphere_c: np.ndarray,
    sphere_r: np.ndarray,
    box_c: np.ndarray,
    box_h: np.ndarray,
    box_r: np.ndarray,
    cyl_a: np.ndarray,
    cyl_r: np.ndarray,
    cyl_z: np.ndarray,
) -> np.ndarray:
    out = np.full(points.shape[0], np.inf)
    for n in range(points.shape[0]):
        px, py, pz = points[n, 0], points[n, 1], points[n, 2]
        best = math.inf
        for k in range(sphere_r.shape[0]):
            d = math.sqrt(
                (px - sphere_c[k, 0]) ** 2 + (py - sphere_c[k, 1]) ** 2 + (pz - sphere_c[k, 2]) ** 2
            )
            best = min(best, d - sphere_r[k])
        for k in range(box_c.shape[0]):
            rx, ry, rz = px - box_c[k, 0], py - box_c[k, 1], pz - box_c[k, 2]
            # The box frame: q = Rᵀ(p − c).
            q0 = box_r[k, 0, 0] * rx + box_r[k, 1, 0] * ry + box_r[k, 2, 0] * rz
            q1 = box_r[k, 0, 1] * rx + box_r[k, 1, 1] * ry + box_r[k, 2, 1] * rz
            q2 = box_r[k, 0, 2] * rx + box_r[k, 1, 2] * ry + box_r[k, 2, 2] * rz
            best = min(best, _box_sdf(q0, q1, q2, box_h[k]))
        for k in range(cyl_r.shape[0]):
            dr = math.hypot(px - cyl_a[k, 0], py - cyl_a[k, 1]) - cyl_r[k]
            half = 0.5 * (cyl_z[k, 1] - cyl_z[k, 0])
            dz = abs(pz - 0.5 * (cyl_z[k, 0] + cyl_z[k, 1])) - half
            outside = math.sqrt(max(dr, 0.0) ** 2 + max(dz, 0.0) ** 2)
            best = min(best, outside + min(max(dr, dz), 0.0))
        out[n] = best
    return out


@numba.njit(cache=True)
def _point_triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Exact distance from p to triangle abc (closest point by Voronoi regions, Ericson 5.1.5),
    in scalars: array temporaries would be a heap allocation each."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return math.sqrt(apx * apx + apy * apy + apz * apz)
    bpx, bpy, bpz = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return math.sqrt(bpx * bpx + bpy * bpy + bpz * bpz)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        ex, ey, ez = apx - v * abx, apy - v * aby, apz - v * abz
        return math.sqrt(ex * ex + ey * ey + ez * ez)
    cpx, cpy, cpz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return math.sqrt(cpx * cpx + cpy * cpy + cpz * cpz)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        ex, ey, ez = apx - w * acx, apy - w * acy, apz - w * acz
        return math.sqrt(ex * ex + ey * ey + ez * ez)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        ex = bpx - w * (c[0] - b[0])
        ey = bpy - w * (c[1] - b[1])
        ez = bpz - w * (c[2] - b[2])
        return math.sqrt(ex * ex + ey * ey + ez * ez)
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    ex, ey, ez = apx - v * abx - w * acx, apy - v * aby - w * acy, apz - v * abz - w * acz
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@numba.njit(cache=True)
def _mesh_signed_distance(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Distance to the mesh surface, negative where the generalised winding number (the sum of
    the triangles' signed solid angles over 4π, Van Oosterom–Strackee) says inside."""
    out = np.empty(points.shape[0])
    for n in range(points.shape[0]):
        p = points[n]
        best = math.inf
        winding = 0.0
        for t in range(triangles.shape[0]):
            a, b, c = triangles[t, 0], triangles[t, 1], triangles[t, 2]
            best = min(best, _point_triangle_distance(p, a, b, c))
            ax, ay, az = a[0] - p[0], a[1] - p[1], a[2] - p[2]
            bx, by, bz = b[0] - p[0], b[1] - p[1], b[2] - p[2]
            cx, cy, cz = c[0] - p[0], c[1] - p[1], c[2] - p[2]
            la = math.sqrt(ax * ax + ay * ay + az * az)
            lb = math.sqrt(bx * bx + by * by + bz * bz)
            lc = math.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
            div = (
                la * lb * lc
                + (ax * bx + ay * by + az * bz) * lc
                + (ax * cx + ay * cy + az * cz) * lb
                + (bx * cx + by * cy + bz * cz) * la
            )
            winding += 2.0 * math.atan2(det, div)
        inside = abs(winding / (4.0 * math.pi)) > 0.5
        out[n] = -best if inside else best
    return out


@numba.njit(cache=True)
def _ray_box(o: np.ndarray, d: np.ndarray, c: np.ndarray, h: np.ndarray, rot: np.ndarray) -> float:
    """Entry distance of the ray into an oriented box (0 from inside; inf if missed)."""
    t_lo, t_hi = -math.inf, math.inf
    for i in range(3):
        # The ray in the box frame along axis i.
        oi = rot[0, i] * (o[0] - c[0]) + rot[1, i] * (o[1] - c[1]) + rot[2, i] * (o[2] - c[2])
        di = rot[0, i] * d[0] + rot[1, i] * d[1] + rot[2, i] * d[2]
        if di == 0.0:
            if abs(oi) > h[i]:
                return math.inf
            continue
        t1, t2 = (-h[i] - oi) / di, (h[i] - oi) / di
        if t1 > t2:
            t1, t2 = t2, t1
        t_lo, t_hi = max(t_lo, t1), min(t_hi, t2)
        if t_lo > t_hi:
            return math.inf
    if t_hi < 0.0:
        return math.inf
    return max(t_lo, 0.0)


@numba.njit(cache=True)
def _ray_cylinder(
    o: np.ndarray, d: np.ndarray, ax: float, ay: float, r: float, z0: float, z1: float
) -> float:
    """Entry distance into a vertical cylinder (0 from inside; inf if missed)."""
    ox, oy = o[0] - ax, o[1] - ay
    inside_r = ox * ox + oy * oy <= r * r
    if inside_r and z0 <= o[2] <= z1:
        return 0.0
    best = math.inf
    a = d[0] * d[0] + d[1] * d[1]
    if a > 0.0:
        b = ox * d[0] + oy * d[1]
        cc = ox * ox + oy * oy - r * r
        disc = b * b - a * cc
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) / a
            if t >= 0.0 and z0 <= o[2] + t * d[2] <= z1:
                best = t
    if d[2] != 0.0:
        for z in (z0, z1):
            t = (z - o[2]) / d[2]
            if 0.0 <= t < best:
                x, y = ox + t * d[0], oy + t * d[1]
                if x * x + y * y <= r * r:
                    best = t
    return best


@numba.njit(cache=True)
def cast_primitives(
    o: np.ndarray,
    dirs: np.ndarray,
    max_range: float,
    sphere_c: np.ndarray,
    sphere_r: np.ndarray,
    box_c: np.ndarray,
    box_h: np.ndarray,
    box_r: np.ndarray,
    cyl_a: np.ndarray,
    cyl_r: np.ndarray,
    cyl_z: np.ndarray,
) -> np.ndarray:
    """Ranges of the beams ``dirs`` (n, 3, unit) from ``o`` to the nearest primitive (inf beyond
    ``max_range``). Each primitive's bounding sphere first rejects the beams that pass it."""
    n = dirs.shape[0]
    ranges = np.full(n, np.inf)
    n_box, n_cyl = box_c.shape[0], cyl_r.shape[0]
    # Bounding spheres of boxes and cylinders.
    bound_c = np.empty((n_box + n_cyl, 3))
    bound_r = np.empty(n_box + n_cyl)
    for k in range(n_box):
        bound_c[k] = box_c[k]
        bound_r[k] = math.sqrt(np.dot(box_h[k], box_h[k]))
    for k in range(n_cyl):
        half = 0.5 * (cyl_z[k, 1] - cyl_z[k, 0])
        bound_c[n_box + k, 0] = cyl_a[k, 0]
        bound_c[n_box + k, 1] = cyl_a[k, 1]
        bound_c[n_box + k, 2] = 0.5 * (cyl_z[k, 0] + cyl_z[k, 1])
        bound_r[n_box + k] = math.hypot(cyl_r[k], half)
    for j in range(n):
        d = dirs[j]
        best = max_range
        hit = False
        for k in range(sphere_r.shape[0]):
            rx, ry, rz = sphere_c[k, 0] - o[0], sphere_c[k, 1] - o[1], sphere_c[k, 2] - o[2]
            along = rx * d[0] + ry * d[1] + rz * d[2]
            dist2 = rx * rx + ry * ry + rz * rz
            r2 = sphere_r[k] * sphere_r[k]
            if dist2 <= r2:
                best, hit = 0.0, True
                break
            perp2 = dist2 - along * along
            if along <= 0.0 or perp2 > r2:
                continue
            t = along - math.sqrt(r2 - perp2)
            if t <= best:
                best, hit = t, True
        for k in range(n_box + n_cyl):
            rx = bound_c[k, 0] - o[0]
            ry = bound_c[k, 1] - o[1]
            rz = bound_c[k, 2] - o[2]
            along = rx * d[0] + ry * d[1] + rz * d[2]
            dist2 = rx * rx + ry * ry + rz * rz
            r2 = bound_r[k] * bound_r[k]
            if dist2 > r2 and (along <= 0.0 or dist2 - along * along > r2):
                continue
            if dist2 > r2 and along - math.sqrt(max(r2 - (dist2 - along * along), 0.0)) > best:
                continue
            if k < n_box:
                t = _ray_box(o, d, box_c[k], box_h[k], box_r[k])
            else:
                i = k - n_box
                t = _ray_cylinder(
                    o, d, cyl_a[i, 0], cyl_a[i, 1], cyl_r[i], cyl_z[i, 0], cyl_z[i, 1]
                )
            if t <= best:
                best, hit = t, True
        if hit:
            ranges[j] = best
    return ranges
