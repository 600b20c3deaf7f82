"""Property-based tests of the geometry kernels against slow, obviously correct references."""

import math

import numpy as np
import shapely
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from safetrack.errors import PathOutsideSafeZoneError
from safetrack.governor import local_projected_goal, path_arc_lengths
from safetrack.sensor.lidar import LidarParams, scan, visible_distance
from safetrack.world import World

coord = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)
SETTINGS = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,  # the same examples in every run (CI included)
)


def _dense_samples(path: np.ndarray, n: int = 4001) -> tuple[np.ndarray, np.ndarray]:
    """Densely sampled path points and their normalised arc-length parameters σ."""
    arc = path_arc_lengths(path)
    t = np.linspace(0.0, 1.0, n)
    pts, sig = [], []
    for i in range(len(path) - 1):
        pts.append(path[i] + t[:, None] * (path[i + 1] - path[i]))
        sig.append((arc[i] + t * (arc[i + 1] - arc[i])) / arc[-1])
    return np.vstack(pts), np.concatenate(sig)


def _point_at(path: np.ndarray, sigma: float) -> np.ndarray:
    arc = path_arc_lengths(path)
    s = sigma * arc[-1]
    i = min(int(np.searchsorted(arc, s, side="right")) - 1, len(path) - 2)
    seg = arc[i + 1] - arc[i]
    return path[i] + (0.0 if seg == 0 else (s - arc[i]) / seg) * (path[i + 1] - path[i])


@SETTINGS
@given(st.lists(point, min_size=2, max_size=7), point, st.floats(0.0, 12.0))
def test_local_projected_goal_matches_dense_sampling(waypoints, center, radius):
    path = np.array(waypoints, dtype=float)
    assume(path_arc_lengths(path)[-1] > 1e-3)
    c = np.array(center)
    pts, sig = _dense_samples(path)
    inside = np.linalg.norm(pts - c, axis=1) <= radius
    try:
        found, sigma = local_projected_goal(path, c, radius)
    except PathOutsideSafeZoneError:
        assert not inside.any()
        return
    # The answer is r(σ), inside the ball ...
    np.testing.assert_allclose(found, _point_at(path, sigma), atol=1e-9)
    assert np.linalg.norm(found - c) <= radius + 1e-9
    # ... no sampled point inside the ball lies further along ...
    step = np.max(np.linalg.norm(np.diff(path, axis=0), axis=1)) / 4000 / path_arc_lengths(path)[-1]
    assert not np.any(inside & (sig > sigma + 1e-12))
    # ... and σ is within one sample spacing of the last sample inside, unless the sampling
    # missed a sliver shorter than the spacing, which can only lie at the sphere (a graze).
    last_inside = sig[inside].max() if inside.any() else -1.0
    if sigma > last_inside + step + 1e-12:
        assert abs(np.linalg.norm(found - c) - radius) < 1e-6


@st.composite
def star_polygons(draw):
    cx, cy = draw(point)
    k = draw(st.integers(3, 9))
    radii = draw(st.lists(st.floats(0.3, 3.0), min_size=k, max_size=k))
    jitter = draw(st.lists(st.floats(0.1, 0.9), min_size=k, max_size=k))
    angles = (np.arange(k) + np.array(jitter)) * 2 * math.pi / k
    return [
        (cx + r * math.cos(a), cy + r * math.sin(a)) for r, a in zip(radii, angles, strict=True)
    ]


@SETTINGS
@given(st.lists(star_polygons(), min_size=1, max_size=3), st.lists(point, min_size=1, max_size=20))
def test_polygon_signed_distance_matches_shapely(polys, pts):
    world = World.from_shapes(polygons=polys)
    p = np.array(pts)
    ours = world.signed_distance(p)
    ref = world.signed_distance_shapely(p)
    outside = ref > 1e-9
    np.testing.assert_allclose(ours[outside], ref[outside], atol=1e-9)
    # Inside the union the sign agrees; depth is per polygon (a documented lower bound).
    assert np.all(ours[ref < -1e-9] < 0)


@SETTINGS
@given(
    st.lists(st.tuples(point, st.floats(0.2, 2.0)), min_size=1, max_size=5),
    point,
    st.floats(0, 2 * math.pi),
)
@example(circles=[((0.0, 0.0), 0.5), ((0.25, 1.0), 0.25)], origin=(0.0, 2.0), angle_min=0.0)
def test_circle_distance_and_lidar_match_references(circles, origin, angle_min):
    world = World.from_shapes(circles=circles)
    o = np.array(origin)
    ref = min(math.dist(o, c) - r for c, r in circles)
    ours = float(world.signed_distance(o))
    if ref >= 0:
        assert abs(ours - ref) < 1e-12
    else:
        assert abs(ours + max(r - math.dist(o, c) for c, r in circles)) < 1e-12
    assume(ref > 0.05)
    params = LidarParams(n_beams=24, angle_min=angle_min, max_range=30.0)
    s = scan(world, o, params)
    discs = shapely.union_all([shapely.Point(c).buffer(r, 2048) for c, r in circles])
    for a, r in zip(params.angles, s.ranges, strict=True):
        d = np.array([math.cos(a), math.sin(a)])
        ray = shapely.LineString([o, o + 30.0 * d])
        hit = ray.intersection(discs)
        # A beam that grazes a disc (tangent within the polygonised discs' error) may hit it in
        # the exact world and miss its polygon, or the other way round.
        grazes = (
            min(abs(d[0] * (c[1] - o[1]) - d[1] * (c[0] - o[0])) - rad for c, rad in circles) < 1e-3
        )
        if hit.is_empty:
            assert np.isinf(r) or grazes
        else:
            true_r = shapely.Point(o).distance(hit)
            assert abs(r - true_r) < 2e-3 or (grazes and r < true_r)
    # With the beam-gap margin, over a range where no circle fits between two beams, the
    # governor's distance never exceeds the true distance.
    from safetrack.sensor.lidar import LidarDistanceSensor

    min_width = 2 * min(r for _, r in circles)
    trusted = min(30.0, 0.999 * min_width / (2 * math.sin(params.angle_step / 2)))
    sensor = LidarDistanceSensor(world, params, gap_margin=True, trusted_range=trusted)
    for step in (0.0, 0.5, 2.0):
        g = o + step * np.array([math.cos(angle_min + 0.1), math.sin(angle_min + 0.1)])
        assert sensor.distance(s, g) <= max(float(world.signed_distance(g)), 0.0) + 1e-9
    assert visible_distance(s, o) > 0
