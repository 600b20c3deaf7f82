"""The omni robot and its world in MuJoCo (``physics: mujoco``; extra ``mujoco``).

A physics engine no one on this team wrote stands in for the plant (20): the world's obstacles
are MJCF geoms (circles and BARN cylinders as cylinders, polygons as convex prisms — cut into
slabs at their vertices and merged into convex pieces, rectangles as boxes — raster cells as
boxes merged along rows), the robot is a
rigid body on a planar joint set (slide x, slide y, hinge z) driven by force- and
torque-limited motors, with viscous damping and Coulomb friction on each joint for the floor.
The lidar is MuJoCo's ray casting (``mj_multiRay`` from the robot's lidar site), and the true
clearance is MuJoCo's geometry (``mj_geomDistance`` from a probe to every obstacle geom); the
robot's collision cylinder (the footprint) takes contact forces from the obstacles.

Why a planar-joint base and not three omni wheels: a real omni wheel is a ring of passive
rollers, and MuJoCo can only model it as that ring of bodies, whose contact chatter is a
property of the wheel model, not of the robot. What the certificate must absorb from the real
robot — a mass it does not know exactly, floor friction, motor limits and contact — the base
with its motors and joint friction has; the rollers would add noise, not a term.

The motors take the regulator's planar acceleration u as forces M̂·u (M̂ the believed mass and
inertia, ``model_params``), saturated at their force range; the joint damping c and friction
loss f make an acceleration error of at most (c·v̄ + f)/m, which :func:`identified_disturbance`
bounds and the scenario's ``robot.disturbance`` must cover (``physics: mujoco`` sets it to this
bound unless given; ``benchmarks/mujoco_sysid.py`` measures it).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import shapely

from safetrack.errors import InvalidParameterError
from safetrack.plant.omni import OmniRobotPlant
from safetrack.regulator import clipped_law_on_decay, output_regulator_input
from safetrack.world import RasterWorld, World

#: Obstacle geoms are in this group, the robot's in ROBOT_GROUP (rays see only obstacles).
OBSTACLE_GROUP = 1
ROBOT_GROUP = 2
#: The lidar's height above the floor and the obstacles' height [m].
LIDAR_HEIGHT = 0.25
OBSTACLE_HEIGHT = 1.0
#: The distance probe's radius [m] (MuJoCo's distances are between geoms).
PROBE_RADIUS = 1e-4
#: How much farther than the least distance found a geom's bounding box may lie and the geom
#: still be asked [m]: above MuJoCo's convex-solver tolerance (``ccd_tolerance``, 1e-6).
BOUND_SLACK = 1e-3
#: The probe: a sphere that collides with nothing, on a mocap body so that no physics moves
#: it; its geom is placed at each point a distance is asked at (:meth:`MujocoScene.distances`).
PROBE_MJCF = f"""<body name="probe" mocap="true" pos="0 0 0">
      <geom name="probe" type="sphere" size="{PROBE_RADIUS!r}" contype="0" conaffinity="0"
            group="3"/>
    </body>"""


def require_mujoco() -> Any:
    try:
        import mujoco
    except ImportError:
        raise InvalidParameterError(
            "physics",
            "mujoco needs the optional extra 'mujoco'",
            "mujoco",
            "pip install 'safetrack[mujoco]', or use physics: safetrack",
        ) from None
    return mujoco


#: MuJoCo's integrators by their MJCF names.
INTEGRATORS = ("implicitfast", "Euler", "implicit", "RK4")


@dataclass(frozen=True)
class MujocoParams:
    """The MuJoCo robot: floor friction as joint damping [N·s/m, N·m·s] and friction loss
    [N, N·m], and the motors' force and torque limits [N, N·m] (None: 1.5 × what the robot's
    limits need). The physics step is the control period / simulation.substeps."""

    damping: float = 0.5
    friction_loss: float = 0.5
    force_limit: float | None = None
    torque_limit: float | None = None
    integrator: str = "implicitfast"

    def __post_init__(self) -> None:
        for key in ("damping", "friction_loss"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise InvalidParameterError(
                    f"mujoco.{key}", "must be a finite number >= 0", value, "e.g. 0.5"
                )
        if self.integrator not in INTEGRATORS:
            raise InvalidParameterError(
                "mujoco.integrator",
                "is not one of MuJoCo's integrators",
                self.integrator,
                "use one of " + ", ".join(INTEGRATORS),
            )


def _f(value: float) -> str:
    """A number as MJCF text, exactly (repr of the float)."""
    return repr(float(value))


#: Merging pieces pairwise is cubic in their number: more pieces than this are left as cut.
_MERGE_LIMIT = 64


def _prisms(polygon: shapely.Polygon) -> list[np.ndarray]:
    """Convex pieces of a polygon that cover it exactly, each (k, 2) counter-clockwise: the
    polygon itself when convex; else cut into vertical slabs at its vertices' x (each slab's
    parts are trapezoids, so a rectilinear polygon gives rectangles: boxes, whose rays MuJoCo
    solves analytically), then merged across shared edges (Hertel–Mehlhorn) — into rectangles
    first, then the rest while the union stays convex. Fewer pieces make fewer geoms for every
    ray and distance. Vertices at nearly the same x cut slivers whose hull MuJoCo cannot build:
    then the polygon's constrained Delaunay triangles instead."""
    if not polygon.interiors and _is_convex(polygon):
        return [_ccw(shapely.convex_hull(polygon))]
    rings = [polygon.exterior, *polygon.interiors]
    xs = np.unique(np.concatenate([np.asarray(ring.coords)[:, 0] for ring in rings]))
    _, miny, _, maxy = polygon.bounds
    pieces = []
    for x0, x1 in itertools.pairwise(xs):
        slab = shapely.intersection(polygon, shapely.box(x0, miny - 1.0, x1, maxy + 1.0))
        for part in shapely.get_parts(slab):
            if part.geom_type == "Polygon" and part.area > 0.0 and _is_convex(part):
                pieces.append(_ccw(shapely.convex_hull(part)))
            elif part.geom_type == "Polygon" and part.area > 0.0:
                return _triangles(polygon)  # (not convex after all, by rounding)
    if len(pieces) <= _MERGE_LIMIT:
        pieces = _merged(pieces, lambda union: _rectangle(union) is not None)
        pieces = _merged(
            pieces, lambda union: True, keep=lambda piece: _rectangle(piece) is not None
        )
    if any(_sliver(piece) for piece in pieces):
        return _triangles(polygon)
    return pieces


def _triangles(polygon: shapely.Polygon) -> list[np.ndarray]:
    """The polygon's constrained Delaunay triangles, counter-clockwise."""
    return [_ccw(t) for t in shapely.get_parts(shapely.constrained_delaunay_triangles(polygon))]


def _is_convex(polygon: shapely.Polygon) -> bool:
    hull = shapely.convex_hull(polygon)
    return hull.area - polygon.area <= 1e-12 * hull.area


def _sliver(piece: np.ndarray) -> bool:
    """Whether a piece is so thin (area against its perimeter squared) that its vertices are
    nearly collinear."""
    outline = shapely.Polygon(piece)
    return outline.area < 1e-6 * outline.length**2


def _ccw(piece: shapely.Polygon) -> np.ndarray:
    """A convex piece's vertices (k, 2), counter-clockwise."""
    return np.asarray(shapely.orient_polygons(piece).exterior.coords)[:-1]


def _merged(
    pieces: list[np.ndarray],
    accept: Callable[[np.ndarray], bool],
    keep: Callable[[np.ndarray], bool] = lambda piece: False,
) -> list[np.ndarray]:
    """Pieces merged pairwise across shared edges while their union is convex and accepted;
    pieces ``keep`` says to keep are left alone."""
    pieces = list(pieces)
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                if keep(pieces[i]) or keep(pieces[j]):
                    continue
                union = _convex_union(pieces[i], pieces[j])
                if union is not None and accept(union):
                    pieces[i] = union
                    del pieces[j]
                    merged = True
                    break
            if merged:
                break
    return pieces


def _convex_union(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """The union (k, 2) of two convex pieces that share an edge, counter-clockwise and without
    collinear vertices, if it is convex; else None."""
    pa, pb = shapely.Polygon(a), shapely.Polygon(b)
    if shapely.intersection(pa.boundary, pb.boundary).length <= 0.0:
        return None
    union = shapely.union(pa, pb)
    if union.geom_type != "Polygon" or not _is_convex(union):
        return None
    return _ccw(shapely.convex_hull(union))


def _rectangle(piece: np.ndarray) -> tuple[float, float, float, float, float] | None:
    """A piece that is a rectangle as (cx, cy, half length, half width, yaw), else None."""
    if piece.shape[0] != 4:
        return None
    edges = np.roll(piece, -1, axis=0) - piece
    lengths = np.linalg.norm(edges, axis=1)
    cosines = np.sum(edges * np.roll(edges, -1, axis=0), axis=1) / (lengths * np.roll(lengths, -1))
    if np.max(np.abs(cosines)) > 1e-12:
        return None
    centre = piece.mean(axis=0)
    yaw = math.atan2(edges[0, 1], edges[0, 0])
    return float(centre[0]), float(centre[1]), 0.5 * lengths[0], 0.5 * lengths[1], yaw


def _raster_boxes(world: RasterWorld) -> list[tuple[float, float, float, float]]:
    """Occupied cells merged into boxes along rows: (cx, cy, half-width x, half-width y)."""
    occ = np.asarray(world.occupied, dtype=bool)
    res = world.resolution
    x0, y0 = world.bounds[0], world.bounds[1]
    boxes = []
    for j in range(occ.shape[1]):
        row = occ[:, j]
        i = 0
        while i < row.shape[0]:
            if not row[i]:
                i += 1
                continue
            k = i
            while k + 1 < row.shape[0] and row[k + 1]:
                k += 1
            cx = x0 + (i + k + 1) * 0.5 * res
            cy = y0 + (j + 0.5) * res
            boxes.append((cx, cy, 0.5 * (k - i + 1) * res, 0.5 * res))
            i = k + 1
    return boxes


def world_mjcf(world: World | RasterWorld) -> tuple[str, str]:
    """(assets, worldbody geoms) of the obstacles as MJCF text."""
    assets, geoms = [], []
    half = 0.5 * OBSTACLE_HEIGHT
    group = f'group="{OBSTACLE_GROUP}" contype="1" conaffinity="1"'
    if isinstance(world, RasterWorld):
        for n, (cx, cy, hx, hy) in enumerate(_raster_boxes(world)):
            geoms.append(
                f'<geom name="cell{n}" type="box" pos="{_f(cx)} {_f(cy)} {half}" '
                f'size="{_f(hx)} {_f(hy)} {half}" {group}/>'
            )
        return "", "\n".join(geoms)
    for n, (c, r) in enumerate(zip(world.circle_centers, world.circle_radii, strict=True)):
        geoms.append(
            f'<geom name="circle{n}" type="cylinder" pos="{_f(c[0])} {_f(c[1])} {half}" '
            f'size="{_f(r)} {half}" {group}/>'
        )
    for n, polygon in enumerate(world.polygons):
        for k, piece in enumerate(_prisms(polygon)):
            box = _rectangle(piece)
            if box is not None:
                # A rectangle is a box: MuJoCo's rays and distances are analytic for it.
                cx, cy, hx, hy, yaw = box
                geoms.append(
                    f'<geom name="poly{n}_{k}" type="box" pos="{_f(cx)} {_f(cy)} {half}" '
                    f'size="{_f(hx)} {_f(hy)} {half}" '
                    f'quat="{_f(math.cos(0.5 * yaw))} 0 0 {_f(math.sin(0.5 * yaw))}" {group}/>'
                )
                continue
            vertices = " ".join(
                f"{_f(x)} {_f(y)} {z}" for z in (0.0, OBSTACLE_HEIGHT) for x, y in piece
            )
            assets.append(f'<mesh name="poly{n}_{k}" vertex="{vertices}"/>')
            geoms.append(f'<geom name="poly{n}_{k}" type="mesh" mesh="poly{n}_{k}" {group}/>')
    return "\n".join(assets), "\n".join(geoms)


def scene_mjcf(
    world: World | RasterWorld,
    plant: OmniRobotPlant,
    footprint: float,
    params: MujocoParams,
    timestep: float,
) -> str:
    """The whole MJCF model: floor, obstacles, the robot on its planar joints with motors, the
    lidar site and a probe (a mocap sphere that collides with nothing) for distances."""
    true = plant.params
    radius = max(footprint, 0.05)
    height = 0.3
    # The body's mass and inertia are the robot's true ones (an explicit inertial; the
    # collision cylinder carries no mass of its own).
    accel = plant.acceleration_limit if math.isfinite(plant.acceleration_limit) else 10.0
    force = params.force_limit or 1.5 * true.mass * accel * 1.25
    torque = params.torque_limit or 1.5 * true.inertia * 20.0
    assets, geoms = world_mjcf(world)
    joint = f'damping="{_f(params.damping)}" frictionloss="{_f(params.friction_loss)}"'
    inertia = _f(true.inertia)
    return f"""<mujoco model="safetrack-omni">
  <option timestep="{_f(timestep)}" integrator="{params.integrator}" gravity="0 0 -9.81"/>
  <asset>{assets}</asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="0" conaffinity="0" group="0"/>
    {geoms}
    {PROBE_MJCF}
    <body name="robot" pos="0 0 {0.5 * height}">
      <joint name="x" type="slide" axis="1 0 0" {joint}/>
      <joint name="y" type="slide" axis="0 1 0" {joint}/>
      <joint name="yaw" type="hinge" axis="0 0 1" {joint}/>
      <inertial pos="0 0 0" mass="{_f(true.mass)}" diaginertia="{inertia} {inertia} {inertia}"/>
      <geom name="body" type="cylinder" size="{_f(radius)} {0.5 * height}" group="{ROBOT_GROUP}"
            contype="1" conaffinity="1" mass="0"/>
      <site name="lidar" pos="0 0 {LIDAR_HEIGHT - 0.5 * height}"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" ctrllimited="true" ctrlrange="{_f(-force)} {_f(force)}"/>
    <motor name="fy" joint="y" ctrllimited="true" ctrlrange="{_f(-force)} {_f(force)}"/>
    <motor name="tz" joint="yaw" ctrllimited="true" ctrlrange="{_f(-torque)} {_f(torque)}"/>
  </actuator>
</mujoco>"""


@dataclass(eq=False)
class MujocoScene:
    """The compiled model, a data for the dynamics and one for queries (rays, distances),
    and the ids the plant and the world need."""

    model: Any
    world: World | RasterWorld
    dynamics: Any = None
    queries: Any = None
    obstacle_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))

    def __post_init__(self) -> None:
        mujoco = require_mujoco()
        m = self.model
        self.dynamics = mujoco.MjData(m)
        self.queries = mujoco.MjData(m)
        mujoco.mj_forward(m, self.queries)
        self.obstacle_geoms = np.flatnonzero(m.geom_group == OBSTACLE_GROUP).astype(np.int32)
        self._obstacle_list = self.obstacle_geoms.tolist()  # (Python ints for the hot loop)
        #: Each obstacle geom's axis-aligned box in the world (centres (g, 3), half sizes
        #: (g, 3)) from MuJoCo's local ``geom_aabb``: the obstacles do not move.
        self._world_boxes = _world_aabbs(
            m.geom_aabb[self.obstacle_geoms],
            self.queries.geom_xpos[self.obstacle_geoms],
            self.queries.geom_xmat[self.obstacle_geoms].reshape(-1, 3, 3),
        )
        self.probe_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe")
        self.robot_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "body")
        self.geomgroup = np.zeros(6, dtype=np.uint8)
        self.geomgroup[OBSTACLE_GROUP] = 1
        self._is_obstacle = m.geom_group == OBSTACLE_GROUP
        self._is_robot = m.geom_group == ROBOT_GROUP
        self._directions: tuple[tuple[float, float, int] | None, np.ndarray] = (
            None,
            np.zeros((0, 3)),
        )
        #: Physics steps at which MuJoCo's contact list holds a robot–obstacle contact.
        self.contact_steps = 0
        self._mujoco = mujoco  # (the module, for the hot paths: no import per call)

    def check_step(self, dt: float, substeps: int) -> float:
        """The physics step dt/substeps, which must be the model's time step."""
        h = dt / substeps
        if abs(self.model.opt.timestep - h) > 1e-12 * h:
            raise InvalidParameterError(
                "simulation.substeps", "must match the MuJoCo time step", substeps, ""
            )
        return h

    def count_contact(self, data: Any) -> None:
        """Count this physics step if MuJoCo's contact list pairs a robot geom with an obstacle
        (the backend's own collision report, beside the simulator's clearance check)."""
        n = data.ncon
        if n == 0:
            return
        g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
        pair = (self._is_obstacle[g1] & self._is_robot[g2]) | (
            self._is_obstacle[g2] & self._is_robot[g1]
        )
        if np.any(pair & (data.contact.dist[:n] < 0.0)):
            self.contact_steps += 1

    @classmethod
    def compile(cls, xml: str, world: Any) -> MujocoScene:
        """The scene of an MJCF text (a clear error, naming ``physics``, if MuJoCo refuses it)."""
        mujoco = require_mujoco()
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise InvalidParameterError(
                "physics", f"MuJoCo refused the model ({exc})", None, ""
            ) from None
        return cls(model, world)

    def cast(self, origin: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        """``mj_multiRay`` from the 3-D ``origin`` along unit ``directions`` (n, 3) at the
        obstacle geoms only: the range of each, inf for none within ``max_range``."""
        dirs = np.ascontiguousarray(directions, dtype=float).reshape(-1)
        n = dirs.shape[0] // 3
        dist = np.empty(n)
        ids = np.empty(n, dtype=np.int32)
        pnt = np.array(origin, dtype=float).reshape(3)
        self._mujoco.mj_multiRay(
            self.model,
            self.queries,
            pnt,
            dirs,
            self.geomgroup,
            1,
            -1,
            ids,
            dist,
            None,
            n,
            max_range,
        )
        return _ranges(ids, dist, max_range)

    def planar_directions(self, angle_min: float, step: float, n: int) -> np.ndarray:
        """The unit directions (n, 3) in the floor's plane at angle_min + j·step (the last set
        asked is kept: a world-fixed lidar asks the same one every scan)."""
        key = (angle_min, step, n)
        if self._directions[0] != key:
            angles = angle_min + step * np.arange(n)
            vec = np.zeros((n, 3))
            vec[:, 0], vec[:, 1] = np.cos(angles), np.sin(angles)
            self._directions = (key, vec)
        return self._directions[1]

    def distances(self, points: np.ndarray) -> np.ndarray:
        """The distance from each 3-D point (n, 3) to the nearest obstacle geom: a probe moved
        there, ``mj_geomDistance`` to the geoms that can be nearest, plus the probe's own
        radius (inf: none)."""
        mujoco = self._mujoco
        flat = np.asarray(points, dtype=float).reshape(-1, 3)
        if self.obstacle_geoms.size == 0:
            return np.full(flat.shape[0], np.inf)
        # Each geom lies within its box, so its signed distance from p is at least the box's:
        # the geom of the nearest box is asked first, then every geom whose box lies no farther
        # than the distance found (plus more than MuJoCo's convex-solver tolerance), so the
        # least distance is the one over every geom.
        lower, first = _nearest_boxes(flat, *self._world_boxes, PROBE_RADIUS)
        probe = self.queries.geom_xpos[self.probe_geom]
        geoms = self._obstacle_list
        model, data, probe_geom = self.model, self.queries, self.probe_geom
        best = np.empty(flat.shape[0])
        for i, j in enumerate(first.tolist()):
            # mj_geomDistance reads the geoms' placement in the data: the probe (a sphere,
            # whose orientation does not matter) is placed there directly, no kinematics.
            probe[:] = flat[i]
            best[i] = mujoco.mj_geomDistance(model, data, probe_geom, geoms[j], 50.0, None)
        rows, cols = _box_candidates(lower, best, first, BOUND_SLACK)
        current = -1
        for i, j in zip(rows.tolist(), cols.tolist(), strict=True):
            if i != current:
                probe[:] = flat[i]
                current = i
            distance = mujoco.mj_geomDistance(model, data, probe_geom, geoms[j], 50.0, None)
            best[i] = min(best[i], distance)
        return best + PROBE_RADIUS


@numba.njit(cache=True)
def _box_distances(points: np.ndarray, centres: np.ndarray, halves: np.ndarray) -> np.ndarray:
    """The signed distance from each point (p, 3) to each axis-aligned box (centres, half
    sizes (g, 3)): (p, g), minus the depth inside. A convex geom inside its box has a signed
    distance at least the box's (outside it is farther, inside it is shallower)."""
    out = np.empty((points.shape[0], centres.shape[0]))
    for i in range(points.shape[0]):
        for j in range(centres.shape[0]):
            total = 0.0
            deepest = -math.inf
            for c in range(3):
                gap = abs(points[i, c] - centres[j, c]) - halves[j, c]
                deepest = max(deepest, gap)
                if gap > 0.0:
                    total += gap * gap
            out[i, j] = math.sqrt(total) if deepest > 0.0 else deepest
    return out


@numba.njit(cache=True)
def _ranges(ids: np.ndarray, dist: np.ndarray, max_range: float) -> np.ndarray:
    """``dist`` in place where a ray hit an obstacle within ``max_range``, inf elsewhere."""
    for k in range(dist.shape[0]):
        if not (ids[k] >= 0 and dist[k] >= 0.0 and dist[k] <= max_range):
            dist[k] = math.inf
    return dist


@numba.njit(cache=True)
def _nearest_boxes(
    points: np.ndarray, centres: np.ndarray, halves: np.ndarray, probe_radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """The probe's lower bounds (p, g) on each geom's distance (its box's, minus the probe's
    radius) and each point's nearest box (the first of equals)."""
    lower = _box_distances(points, centres, halves) - probe_radius
    first = np.empty(points.shape[0], dtype=np.int64)
    for i in range(points.shape[0]):
        k = 0
        for j in range(1, lower.shape[1]):
            if lower[i, j] < lower[i, k]:
                k = j
        first[i] = k
    return lower, first


@numba.njit(cache=True)
def _box_candidates(
    lower: np.ndarray, best: np.ndarray, first: np.ndarray, slack: float
) -> tuple[np.ndarray, np.ndarray]:
    """The (point, geom) pairs, row by row, whose bound is within ``slack`` of the point's
    distance found so far: the geoms that can still be nearer (its first one left out)."""
    rows = np.empty(lower.size, dtype=np.int64)
    cols = np.empty(lower.size, dtype=np.int64)
    n = 0
    for i in range(lower.shape[0]):
        reach = best[i] + slack
        for j in range(lower.shape[1]):
            if j != first[i] and lower[i, j] <= reach:
                rows[n], cols[n] = i, j
                n += 1
    return rows[:n], cols[:n]


def _world_aabbs(
    local: np.ndarray, positions: np.ndarray, rotations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned boxes (centres, half sizes) of geoms from their local boxes
    ``geom_aabb`` (g, 6: centre, half size), positions (g, 3) and rotations (g, 3, 3)."""
    centres = positions + np.einsum("gij,gj->gi", rotations, local[:, :3])
    halves = np.einsum("gij,gj->gi", np.abs(rotations), local[:, 3:])
    return centres, halves


def build_scene(
    world: World | RasterWorld,
    plant: OmniRobotPlant,
    footprint: float,
    params: MujocoParams,
    timestep: float,
) -> MujocoScene:
    """Compile the MJCF of :func:`scene_mjcf`."""
    return MujocoScene.compile(scene_mjcf(world, plant, footprint, params, timestep), world)


@dataclass(frozen=True, eq=False)
class SceneWorld:
    """What every true world as MuJoCo sees it shares: ``bounds`` and ``is_empty`` are the
    source world's, and the clearance is the signed distance less the footprint."""

    scene: MujocoScene

    @property
    def bounds(self) -> tuple[float, ...]:
        return self.scene.world.bounds

    @property
    def is_empty(self) -> bool:
        return self.scene.world.is_empty

    @property
    def source(self) -> Any:
        """The world the scene was built from (what a figure draws)."""
        return self.scene.world

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def clearance(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        return self.signed_distance(points) - footprint_radius


@dataclass(frozen=True, eq=False)
class MujocoWorld(SceneWorld):
    """The true planar world as MuJoCo sees it: rays by ``mj_multiRay``, signed distances by
    ``mj_geomDistance`` from a probe point to every obstacle geom (in the plane of the lidar;
    the obstacles are vertical prisms, so that is the planar distance)."""

    scene: MujocoScene
    dimension = 2

    def raycast(
        self, origin: np.ndarray, angle_min: float, step: float, n: int, max_range: float
    ) -> np.ndarray:
        return self.scene.cast(
            (float(origin[0]), float(origin[1]), LIDAR_HEIGHT),
            self.scene.planar_directions(angle_min, step, n),
            max_range,
        )

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=float)
        flat = pts.reshape(-1, 2)
        at_lidar = np.empty((flat.shape[0], 3))
        at_lidar[:, :2] = flat
        at_lidar[:, 2] = LIDAR_HEIGHT
        return self.scene.distances(at_lidar).reshape(pts.shape[:-1])


@dataclass(frozen=True, eq=False)
class MujocoOmniPlant:
    """The omni robot simulated by MuJoCo (module doc). Everything the layers and checks ask
    of a plant — the LTI model, limits, the certificate's disturbance — is the wrapped
    :class:`OmniRobotPlant`'s; only the motion comes from MuJoCo. The state x = [x, ẋ, y, ẏ,
    θ, θ̇] is the joints' (positions and velocities), set into MuJoCo at each period's start,
    so a period is a pure function of x and the input."""

    plant: OmniRobotPlant
    scene: MujocoScene

    def __getattr__(self, name: str) -> Any:
        # Delegate everything not defined here to the design plant (frozen dataclass: no
        # recursion, ``plant`` is a field).
        return getattr(object.__getattribute__(self, "plant"), name)

    def compiled_period(self) -> None:
        return None

    def period_integrator(self, design: Any, k_g: float, dt: float, substeps: int) -> Any:
        """One control period of ``substeps`` MuJoCo steps; the regulator's input at each
        step (or the held one), as forces through the believed mass."""
        believed = self.plant.model_params or self.plant.params
        masses = np.array([believed.mass, believed.mass, believed.inertia])
        body = self.scene.model.nbody - 1
        mass = self.plant.params.mass

        def actuate(data: Any, state: np.ndarray, u: np.ndarray, push: Any) -> None:
            data.ctrl[:] = masses * u[:3]
            if push is not None:
                data.xfrc_applied[body, :2] = mass * np.asarray(push)[:2]

        return slide_period(self.scene, design, k_g, dt, substeps, self.plant.input_limit, actuate)


def slide_period(
    scene: MujocoScene,
    design: Any,
    k_g: float,
    dt: float,
    substeps: int,
    limit: float,
    actuate: Callable[[Any, np.ndarray, np.ndarray, Any], None],
) -> Any:
    """The period integrator of a robot on three slide/hinge joints: ``substeps`` MuJoCo steps,
    at each the regulator's (or the held) input clipped to ``limit`` and turned into controls
    by ``actuate(data, state, u, push)``; MuJoCo's contacts counted, the outputs C·x kept."""
    mujoco = require_mujoco()
    from safetrack.governor import governor_flow

    m, d = scene.model, scene.dynamics
    C, K, feedforward = design.system.C, design.K, design.feedforward
    h = scene.check_step(dt, substeps)
    limit = float(limit)
    # The set point (12) at each physics step is ḡ + (g − ḡ)·decay[i] (governor_flow's law).
    decay = [math.exp(-k_g * (i * h)) for i in range(substeps)]

    def step(
        x: np.ndarray,
        g: np.ndarray,
        g_bar: np.ndarray,
        u_held: np.ndarray | None = None,
        push: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        set_slide_state(d, x)
        d.xfrc_applied[:] = 0.0
        outputs = np.empty((substeps, C.shape[0]))
        state = np.array(x, dtype=float)
        held = None if u_held is None else np.clip(np.asarray(u_held, dtype=float), -limit, limit)
        g_bar = np.asarray(g_bar, dtype=float)
        offset = np.asarray(g, dtype=float) - g_bar
        for i in range(substeps):
            # (the controls are set at every physics step even for a held input: a robot's
            # actuation may depend on its state, e.g. the flyer's speed limit)
            if held is None:
                u = clipped_law_on_decay(K, feedforward, state, g_bar, offset, decay[i], limit)
            else:
                u = held
            actuate(d, state, u, push)
            mujoco.mj_step(m, d)
            scene.count_contact(d)
            state = slide_state(d)
            outputs[i] = C @ state
        return state, governor_flow(g, g_bar, k_g, dt), outputs

    return step


def input_at(
    model_state: np.ndarray,
    u_held: np.ndarray | None,
    design: Any,
    g: np.ndarray,
    g_bar: np.ndarray,
    k_g: float,
    tau: float,
) -> np.ndarray:
    """The input at time τ into a period: the held one, or the regulator's law (5) on the set
    point (12) at τ (a physics step calls it at each of its steps)."""
    if u_held is not None:
        return np.asarray(u_held, dtype=float)
    from safetrack.governor import governor_flow

    return output_regulator_input(model_state, governor_flow(g, g_bar, k_g, tau), design)


def set_slide_state(data: Any, x: np.ndarray) -> None:
    """Three slide/hinge joints from the model state [q₁, q̇₁, q₂, q̇₂, q₃, q̇₃]."""
    data.qpos[:] = (x[0], x[2], x[4])
    data.qvel[:] = (x[1], x[3], x[5])
    data.qacc_warmstart[:] = 0.0


def slide_state(data: Any) -> np.ndarray:
    """The model state [q₁, q̇₁, q₂, q̇₂, q₃, q̇₃] of three slide/hinge joints."""
    state = np.empty(6)
    state[0::2] = data.qpos[:3]
    state[1::2] = data.qvel[:3]
    return state


def identified_disturbance(plant: OmniRobotPlant, params: MujocoParams) -> float:
    """The bound (c·v̄ + f)/m of the joints' damping and friction as a planar acceleration
    [m/s²]: what the certificate is told by default under MuJoCo (a slide joint each way:
    the planar vector's norm is at most √2 times one joint's)."""
    speed = plant.speed_limit if math.isfinite(plant.speed_limit) else 2.0
    per_joint = (params.damping * speed + params.friction_loss) / plant.params.mass
    return math.sqrt(2.0) * per_joint
