"""Random worlds for audits and benchmarks: circles, non-convex polygons, and cellular-automaton
mazes like BARN's. Each is a pure function of a numpy Generator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from safetrack.mapping.occupancy import disk
from safetrack.world import Obstacles, RasterWorld, World
from safetrack.world.three_d import World3D, rotation_from_euler

#: Arena of every generated world, and its start and goal positions.
ARENA = (0.0, 0.0, 24.0, 16.0)
START = (2.0, 8.0)
GOAL = (22.0, 8.0)
KEEP_CLEAR = 1.5  # no obstacle within this distance of the start and the goal
KINDS = ("circles", "polygons", "maze")
#: Kinds an audit runs only when asked (``--kinds dynamic``): worlds with movers.
KINDS_DYNAMIC = ("dynamic",)


@dataclass(frozen=True)
class GeneratedWorld:
    kind: str
    world: Obstacles
    description: str


def _clear_of_endpoints(center: np.ndarray, radius: float) -> bool:
    return all(math.dist(center, p) > radius + KEEP_CLEAR for p in (START, GOAL))


def _circles(rng: np.random.Generator, n: int, r_max: float) -> World:
    """n circles of radius 0.3 m to ``r_max`` in the arena, away from start and goal."""
    centers, radii = [], []
    while len(radii) < n:
        c = rng.uniform(ARENA[:2], ARENA[2:])
        r = float(rng.uniform(0.3, r_max))
        if _clear_of_endpoints(c, r):
            centers.append(c)
            radii.append(r)
    return World(np.array(centers), np.array(radii), bounds=ARENA)


def random_circles(rng: np.random.Generator) -> GeneratedWorld:
    """12-28 circles of radius 0.3-1.5 m away from start and goal."""
    n = int(rng.integers(12, 29))
    return GeneratedWorld("circles", _circles(rng, n, 1.5), f"{n} circles")


def star_polygon(rng: np.random.Generator, center: np.ndarray, radius: float) -> np.ndarray:
    """A random star-shaped, generally non-convex polygon: k angles spread round the circle
    (jittered within their sectors, so no gap exceeds π), radii in [0.35R, R]."""
    k = int(rng.integers(6, 11))
    angles = (np.arange(k) + rng.uniform(0.1, 0.9, k)) * (2 * math.pi / k)
    radii = rng.uniform(0.35 * radius, radius, k)
    return center + np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])


#: Every generated polygon meets this world assumption of the lidar estimate (corners of at
#: least 45°, width at least 0.3 m; docs/lidar_estimate.md): sharper stars are drawn again.
POLYGON_MIN_CORNER_DEG = 45.0
POLYGON_MIN_WIDTH = 0.3


def random_polygons(rng: np.random.Generator) -> GeneratedWorld:
    """8-14 random star-shaped non-convex polygons of radius 1-3 m away from start and goal,
    each with corners >= 45° and 0.3 m wide (:data:`POLYGON_MIN_CORNER_DEG`)."""
    from safetrack.world.assumption import polygon_violation

    n = int(rng.integers(8, 15))
    polys = []
    corner = math.radians(POLYGON_MIN_CORNER_DEG)
    while len(polys) < n:
        c = rng.uniform(ARENA[:2], ARENA[2:])
        r = float(rng.uniform(1.0, 3.0))
        if _clear_of_endpoints(c, r):
            star = star_polygon(rng, c, r)
            if polygon_violation(shapely.Polygon(star), corner, POLYGON_MIN_WIDTH) is None:
                polys.append(star)
    world = World.from_shapes(polygons=polys, bounds=ARENA)
    return GeneratedWorld("polygons", world, f"{n} star polygons")


def cellular_automaton_maze(
    rng: np.random.Generator, resolution: float = 0.5, max_tries: int = 50
) -> GeneratedWorld:
    """A BARN-like cave: random fill 0.15-0.30, then 2-4 smoothing passes of the automaton B4/S2
    (a free cell fills with >= 4 of its 8 neighbours filled, a filled one stays with >= 2),
    start and goal cleared, resampled until a robot-sized corridor connects them."""
    nx = int((ARENA[2] - ARENA[0]) / resolution)
    ny = int((ARENA[3] - ARENA[1]) / resolution)
    ii, jj = np.mgrid[0:nx, 0:ny]
    centers = (np.stack([ii, jj], axis=-1) + 0.5) * resolution
    near = np.zeros((nx, ny), dtype=bool)
    for p in (START, GOAL):
        near |= np.linalg.norm(centers - np.array(p), axis=-1) <= KEEP_CLEAR
    kernel = np.ones((3, 3), dtype=int)
    kernel[1, 1] = 0
    for _ in range(max_tries):
        fill = float(rng.uniform(0.15, 0.30))
        passes = int(rng.integers(2, 5))
        occ = rng.random((nx, ny)) < fill
        for _ in range(passes):
            count = ndimage.convolve(occ.astype(int), kernel, mode="constant", cval=0)
            occ = np.where(occ, count >= 2, count >= 4)
        occ[near] = False
        free = ~ndimage.binary_dilation(occ, structure=disk(1.0))  # 0.5 m of room
        labels, _ = ndimage.label(free)
        s = labels[int(START[0] / resolution), int(START[1] / resolution)]
        g = labels[int(GOAL[0] / resolution), int(GOAL[1] / resolution)]
        if s != 0 and s == g:
            world = RasterWorld(occ, (ARENA[0], ARENA[1]), resolution)
            return GeneratedWorld("maze", world, f"fill {fill:.2f}, {passes} passes")
    raise RuntimeError("no connected maze found; raise max_tries")


#: The 3-D kind's start and goal (forest3d's): 20 m apart at 1.5 m height.
START_3D = (0.0, 0.0, 1.5)
GOAL_3D = (20.0, 0.0, 1.5)


def random_forest_3d(rng: np.random.Generator) -> GeneratedWorld:
    """A forest3d-like world: 10-24 trees (vertical cylinders of radius 0.3-0.45 m, 5 m tall)
    and 3-6 floating boxes (0.7-1.3 m, turned about z) between start and goal, on the ground;
    every trunk and box is thicker than the forest3d sensor's gap margin (0.35 m)."""
    n_trees = int(rng.integers(10, 25))
    trees: list[tuple[float, float, float]] = []
    while len(trees) < n_trees:
        x, y, r = rng.uniform(2.5, 17.5), rng.uniform(-3.5, 3.5), rng.uniform(0.3, 0.45)
        if all(math.dist((x, y), p[:2]) > r + KEEP_CLEAR for p in (START_3D, GOAL_3D)):
            trees.append((x, y, r))
    n_boxes = int(rng.integers(3, 7))
    centres, halves, rotations = [], [], []
    for _ in range(n_boxes):
        centres.append((rng.uniform(4.0, 16.0), rng.uniform(-3.0, 3.0), rng.uniform(1.8, 3.5)))
        halves.append(tuple(0.5 * rng.uniform(0.7, 1.3, 3)))
        rotations.append(rotation_from_euler(0.0, 0.0, rng.uniform(0.0, math.pi / 2)))
    centres.append((10.0, 0.0, -0.5))  # the ground
    halves.append((15.0, 6.0, 0.5))
    rotations.append(np.eye(3))
    t = np.asarray(trees)
    world = World3D(
        box_centers=np.asarray(centres),
        box_half_extents=np.asarray(halves),
        box_rotations=np.asarray(rotations),
        cylinder_axes=t[:, :2],
        cylinder_radii=t[:, 2],
        cylinder_z=np.tile([0.0, 5.0], (len(t), 1)),
        bounds=(-2.0, -5.0, 0.0, 22.0, 5.0, 5.0),
    )
    return GeneratedWorld("forest3d", world, f"{n_trees} trees, {n_boxes} boxes")


#: The speed bound of the movers of a "dynamic" world [m/s] (DynaBARN's medium movers).
DYNAMIC_MAX_SPEED = 1.5


def random_dynamic(rng: np.random.Generator) -> GeneratedWorld:
    """A world with movers: 6-14 static circles (as :func:`random_circles`, fewer) and 3-8
    discs of radius 0.25-0.5 m; the speed bound v̄_o is drawn in [0.5, 1]·
    :data:`DYNAMIC_MAX_SPEED` (the bound the certificate is told). Half the movers (rounded
    up) cross the start-goal line back and forth at v̄_o exactly (a closed loop: no jump), the
    others take seeded bounded random walks; none starts within 2 m of the start."""
    from safetrack.world.movers import KeyframeTrajectory, Mover, MovingWorld, random_walk

    n = int(rng.integers(6, 15))
    static = _circles(rng, n, 1.2)
    bound = float(rng.uniform(0.5, 1.0)) * DYNAMIC_MAX_SPEED
    movers = []
    k = int(rng.integers(3, 9))
    while len(movers) < k:
        name = f"mover_{len(movers)}"
        r = float(rng.uniform(0.25, 0.5))
        if len(movers) < (k + 1) // 2:
            # A crosser: up and down the arena at x, starting at a random phase.
            x = float(rng.uniform(6.0, ARENA[2] - 4.0))
            low, high = ARENA[1] + 1.0, ARENA[3] - 1.0
            span = (high - low) / bound
            phase = float(rng.uniform(0.0, 2.0 * span))
            keys = np.array([[0.0, x, low], [span, x, high], [2.0 * span, x, low]])
            trajectory = KeyframeTrajectory(
                keys[:, 0], keys[:, 1:], 2.0 * span, True, "linear", name
            )
            start = trajectory.positions(np.array([phase]))[0]
            keys = np.vstack([[0.0, *start], keys[keys[:, 0] > phase] - [phase, 0, 0]])
            if keys[-1, 0] < 2.0 * span - 1e-9:
                keys = np.vstack([keys, [2.0 * span, *start]])
            trajectory = KeyframeTrajectory(
                keys[:, 0], keys[:, 1:], 2.0 * span, True, "linear", name
            )
        else:
            start = rng.uniform((6.0, 1.0), (ARENA[2] - 1.0, ARENA[3] - 1.0))
            trajectory = random_walk(
                start, bound, ARENA, int(rng.integers(2**31)), 200.0, 1.0, name
            )
        if math.dist(trajectory.positions(np.array([0.0]))[0], START) < 2.0 + r:
            continue
        movers.append(Mover(r, trajectory, name))
    world = MovingWorld(static, tuple(movers), bound, ARENA, "dynamic")
    return GeneratedWorld("dynamic", world, f"{n} circles, {k} movers at up to {bound:.2f} m/s")


GENERATORS = {
    "circles": random_circles,
    "polygons": random_polygons,
    "maze": cellular_automaton_maze,
    "dynamic": random_dynamic,
    "forest3d": random_forest_3d,
}
#: World kinds in 3-D (their runs use the forest3d scenario, not the planar template).
KINDS_3D = ("forest3d",)


def generate(kind: str, rng: np.random.Generator) -> GeneratedWorld:
    return GENERATORS[kind](rng)
