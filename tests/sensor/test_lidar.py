import math

import numpy as np
import pytest
import shapely

from safetrack.errors import InvalidParameterError
from safetrack.sensor.lidar import (
    LidarDistanceSensor,
    LidarParams,
    nearest_hit_distance,
    scan,
    visible_distance,
)
from safetrack.world import RasterWorld, World

U_SHAPE = [(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)]


def test_beam_hits_circle_at_known_range():
    w = World.from_shapes(circles=[((5.0, 0.0), 1.0)])
    s = scan(w, np.zeros(2), LidarParams(n_beams=4))
    assert s.ranges[0] == pytest.approx(4.0)
    assert np.all(np.isinf(s.ranges[1:]))
    np.testing.assert_allclose(s.hits, [[4.0, 0.0]])
    # A beam at 10° meets x² - 10x cos + 24 = 0 → t = 5cos10° - √(25cos²10° - 24).
    s = scan(w, np.zeros(2), LidarParams(n_beams=36))
    c = math.cos(math.radians(10))
    assert s.ranges[1] == pytest.approx(5 * c - math.sqrt(25 * c * c - 24))


def test_beam_through_polygon_notch():
    w = World.from_shapes(polygons=[U_SHAPE])
    # From above the notch, looking straight down: through the opening to the notch floor y = 1.
    s = scan(w, np.array([1.5, 5.0]), LidarParams(n_beams=4, angle_min=-math.pi / 2))
    assert s.ranges[0] == pytest.approx(4.0)
    # Looking down from above an arm: hits its top at y = 3.
    s = scan(w, np.array([0.5, 5.0]), LidarParams(n_beams=4, angle_min=-math.pi / 2))
    assert s.ranges[0] == pytest.approx(2.0)


def _brute_force_ranges(world: World, origin, angles, max_range):
    geoms = [
        shapely.Point(c).buffer(r, 4096)
        for c, r in zip(world.circle_centers, world.circle_radii, strict=True)
    ]
    geoms += list(world.polygons)
    union = shapely.union_all(geoms)
    out = []
    for a in angles:
        ray = shapely.LineString(
            [origin, origin + max_range * np.array([math.cos(a), math.sin(a)])]
        )
        inter = ray.intersection(union.boundary)
        if inter.is_empty:
            out.append(np.inf)
        else:
            out.append(shapely.Point(origin).distance(inter))
    return np.array(out)


def test_scan_matches_brute_force_on_mixed_world():
    w = World.from_shapes(
        circles=[((6.0, 1.0), 1.5), ((-4.0, -3.0), 1.0)],
        polygons=[U_SHAPE, [(-6, 4), (-2, 4), (-2, 5), (-6, 5)]],
    )
    params = LidarParams(n_beams=90, max_range=12.0)
    # (Origins chosen so that no beam is exactly tangent to a circle.)
    for origin in (np.array([1.5, -2.3]), np.array([-1.0, 2.0]), np.array([4.0, 4.0])):
        s = scan(w, origin, params)
        ref = _brute_force_ranges(w, origin, params.angles, params.max_range)
        finite = np.isfinite(ref)
        np.testing.assert_array_equal(np.isfinite(s.ranges), finite)
        np.testing.assert_allclose(s.ranges[finite], ref[finite], atol=2e-4)


def test_partial_field_of_view():
    params = LidarParams(n_beams=5, fov=math.pi, angle_min=-math.pi / 2)
    np.testing.assert_allclose(params.angles, np.linspace(-math.pi / 2, math.pi / 2, 5))
    w = World.from_shapes(circles=[((-5.0, 0.0), 1.0), ((5.0, 0.0), 1.0)])
    s = scan(w, np.zeros(2), params)
    assert s.ranges[2] == pytest.approx(4.0)
    assert np.isinf(s.ranges).sum() == 4  # the circle behind is outside the field of view


def test_raster_traversal():
    occ = np.zeros((20, 20), dtype=bool)
    occ[15, :] = True  # a wall of cells at x ∈ [1.5, 1.6)
    w = RasterWorld(occ, (0.0, 0.0), 0.1)
    s = scan(w, np.array([0.55, 0.55]), LidarParams(n_beams=8, max_range=5.0))
    assert s.ranges[0] == pytest.approx(0.95)
    assert s.ranges[1] == pytest.approx(0.95 * math.sqrt(2))
    assert np.isinf(s.ranges[4])


def _first_square_hit(occupied, origin, res, o, angle, max_range):
    """Entry distance of the beam into the nearest occupied square (slab method, every square)."""
    lo = np.argwhere(occupied) * res + np.asarray(origin)
    d = np.array([math.cos(angle), math.sin(angle)])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (lo + res - o) / d
    # A beam parallel to an axis meets a square's slab never or along its whole length.
    in_slab = (lo <= o) & (o < lo + res)
    t1 = np.where(d == 0, np.where(in_slab, -np.inf, np.inf), t1)
    t2 = np.where(d == 0, np.inf, t2)
    enter = np.minimum(t1, t2).max(axis=1)
    leave = np.maximum(t1, t2).min(axis=1)
    hit = (enter <= leave) & (leave > 0)
    t = np.maximum(enter[hit], 0.0).min() if hit.any() else np.inf
    return t if t <= max_range else np.inf


def test_raster_ranges_match_every_square_with_and_without_jumps():
    # Sparse rasters make the traversal jump through open space on the distance transform.
    rng = np.random.default_rng(5)
    for density in (0.0005, 0.01, 0.2):
        occupied = rng.random((150, 120)) < density
        world = RasterWorld(occupied, (-2.0, -1.0), 0.05)
        for o in rng.uniform((-3.0, -2.0), (6.5, 6.0), (4, 2)):
            s = scan(world, o, LidarParams(n_beams=90, max_range=12.0))
            for a, r in zip(s.angles, s.ranges, strict=True):
                ref = _first_square_hit(occupied, world.origin, 0.05, o, a, 12.0)
                assert r == pytest.approx(ref, abs=1e-9) or (np.isinf(r) and np.isinf(ref))


def test_noise_and_dropout_are_seeded_per_step():
    w = World.from_shapes(circles=[((5.0, 0.0), 3.0)])
    p = LidarParams(n_beams=72, noise_std=0.05, dropout=0.2, seed=7)
    a, b, c = (scan(w, np.zeros(2), p, step) for step in (3, 3, 4))
    np.testing.assert_array_equal(a.ranges, b.ranges)
    np.testing.assert_array_equal(a.valid, b.valid)
    assert not np.array_equal(a.ranges[np.isfinite(a.ranges)], c.ranges[np.isfinite(c.ranges)])
    assert 0 < (~a.valid).sum() < 72


def test_eq22_matches_brute_force():
    w = World.from_shapes(polygons=[U_SHAPE], circles=[((6.0, 1.0), 1.5)])
    s = scan(w, np.array([1.5, -2.0]), LidarParams(n_beams=180))
    g = np.array([2.0, -1.0])
    brute = min(math.dist(g, h) for h in s.hits)
    assert nearest_hit_distance(s, g) == pytest.approx(brute)


def test_visible_distance_handles_occlusion_where_eq22_overstates():
    # A wall occludes an obstacle near the governor: eq. 22 sees only the wall.
    wall = [(7.0, 1.0), (7.2, 1.0), (7.2, 5.0), (7.0, 5.0)]
    hidden = [(8.8, 2.3), (9.2, 2.3), (9.2, 2.7), (8.8, 2.7)]
    w = World.from_shapes(polygons=[wall, hidden])
    s = scan(w, np.zeros(2), LidarParams(n_beams=720))
    g = np.array([10.0, 0.0])
    true = float(w.signed_distance(g))
    assert nearest_hit_distance(s, g) > true  # eq. 22 alone would be unsafe here
    assert visible_distance(s, g) <= true


def test_visible_distance_caps_at_sensed_disc_and_never_exceeds_eq22():
    rng = np.random.default_rng(3)
    w = World.from_shapes(polygons=[U_SHAPE, [(5, -5), (9, -5), (9, -4), (5, -4)]])
    params = LidarParams(n_beams=360, max_range=6.0)
    for _ in range(100):
        origin = rng.uniform(-4, 10, 2)
        if w.signed_distance(origin) <= 0:
            continue
        s = scan(w, origin, params)
        g = origin + rng.uniform(-3, 3, 2)
        v = visible_distance(s, g)
        assert v <= params.max_range - np.linalg.norm(g - origin) + 1e-12 or v == 0.0
        assert v <= nearest_hit_distance(s, g) + 1e-12
        # Straight-edged world, 1° beams: only corners between beams can be missed.
        assert v <= max(float(w.signed_distance(g)), 0.0) + 0.11


def test_empty_world_free_up_to_range():
    s = scan(World(), np.zeros(2), LidarParams(n_beams=360, max_range=5.0))
    # The chord polygon of 360 beams sits 5·(1 - cos(0.5°)) inside the circle.
    assert visible_distance(s, np.zeros(2)) == pytest.approx(5 * math.cos(math.radians(0.5)))
    assert visible_distance(s, np.array([4.0, 0.0])) == pytest.approx(1.0, abs=1e-3)
    assert visible_distance(s, np.array([6.0, 0.0])) == 0.0


def test_sensor_subtracts_footprint_and_margin():
    w = World.from_shapes(circles=[((5.0, 0.0), 1.0)])
    sensor = LidarDistanceSensor(w, LidarParams(n_beams=720), footprint_radius=0.2, margin=0.1)
    obs = sensor.sense(np.zeros(2))
    assert sensor.distance(obs, np.zeros(2)) == pytest.approx(4.0 - 0.3, abs=1e-3)


def test_zero_beams_rejected():
    with pytest.raises(InvalidParameterError, match="lidar.n_beams: must be a whole number >= 1"):
        LidarParams(n_beams=0)


def test_widest_gap_counts_dropouts_and_wrap():
    from safetrack.sensor.lidar import _visible_and_gap, max_beam_gap

    w = World.from_shapes(circles=[((5.0, 0.0), 3.0)])
    p = LidarParams(n_beams=36, dropout=0.3, seed=2)
    s = scan(w, np.zeros(2), p, 7)
    gap = max_beam_gap(s)
    assert gap >= p.angle_step * 2 - 1e-12  # at least one dropout widened a gap
    assert _visible_and_gap(s, np.zeros(2))[1] == pytest.approx(gap)
    full = scan(w, np.zeros(2), LidarParams(n_beams=36))
    assert max_beam_gap(full) == pytest.approx(2 * math.pi / 36)


@pytest.mark.parametrize(
    "options",
    [
        {"gap_margin": True, "trusted_range": 5.0},
        # the pose error's terms, a known free disc and a noise margin in the estimate
        {
            "gap_margin": True,
            "trusted_range": 5.0,
            "pose_error": (0.05, 0.0175),
            "known_free": (0.0, 0.0, 1.0),
            "noise_k": 3.0,
        },
        {"pose_error": (0.05, 0.0)},
        {"known_free": (0.5, 0.5, 2.5)},  # a disc that outweighs most scans' estimates
    ],
)
def test_scan_polygons_give_the_largest_estimate_of_their_scans(options):
    """The moving governor's memory in one call equals the maximum of the scans' estimates, bit
    for bit (partial and full views, a swept scan among them), though it stops each later scan's
    search once an edge shows that scan cannot beat the best so far."""
    from safetrack.sensor.lidar import scan_polygons

    world = World.from_shapes(
        circles=[((3.0, 1.0), 0.5)], polygons=[[[-2.0, -3.0], [2.0, -3.0], [2.0, -2.0]]]
    )
    params = LidarParams(n_beams=271, fov=math.radians(270), angle_min=math.radians(-135))
    sensor = LidarDistanceSensor(world, params, 0.2, **options)
    poses = np.column_stack([np.linspace(-0.1, 0.0, 271), np.zeros(271), np.linspace(0, 0.1, 271)])
    scans = [
        scan(world, np.array([0.0, 0.0]), params, heading=0.1, beam_poses=poses),
        scan(world, np.array([0.5, 0.5]), params, heading=1.0),
        scan(world, np.array([-0.5, 0.2]), params, heading=-2.0),
    ]
    rng = np.random.default_rng(2)
    # Round the scans, and beyond their range (where a scan's answer is 0, not its cap).
    points = np.vstack([rng.uniform(-3.0, 3.0, (200, 2)), rng.uniform(-40.0, 40.0, (100, 2))])
    # sensor.distance (one point) loops over every edge; the memory's blocks must agree.
    each = np.max([[sensor.distance(s, p) for p in points] for s in scans], axis=0)
    assert np.array_equal(scan_polygons(sensor, scans).distances(points), each)
    assert np.array_equal(
        sensor.distances(scans[0], points), [sensor.distance(scans[0], p) for p in points]
    )
    assert np.isfinite(each).all() and (each > 0).any()
    # A memory that grows and forgets, through the cache: the same as built afresh; a cached
    # polygon is not taken for another sensor.
    cache: dict = {}
    for memory in ([scans[0]], scans[:2], scans, scans[1:], [scans[2], scans[0]]):
        held = scan_polygons(sensor, memory, cache)
        assert np.array_equal(
            held.distances(points), scan_polygons(sensor, memory).distances(points)
        )
        assert set(cache) == {id(s) for s in memory}
    other = LidarDistanceSensor(world, params, 0.5, **options)
    assert np.array_equal(
        scan_polygons(other, scans, cache).distances(points),
        scan_polygons(other, scans).distances(points),
    )
