import math

import numpy as np
import pytest

from safetrack.errors import InvalidParameterError
from safetrack.world import RasterWorld, World


def test_circle_distances_exact():
    w = World.from_shapes(circles=[((0.0, 0.0), 1.0), ((5.0, 0.0), 2.0)])
    d = w.signed_distance(np.array([[2.0, 0.0], [0.0, 0.5], [5.0, 3.0], [10.0, 0.0]]))
    np.testing.assert_allclose(d, [1.0, -0.5, 1.0, 3.0])


def test_non_convex_polygon_notch():
    # A U shape: the notch (1..2 × 1..3) is free space.
    u = [(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)]
    w = World.from_shapes(polygons=[u])
    d = w.signed_distance(np.array([[1.5, 2.0], [1.5, 0.5], [4.0, 1.0], [1.5, 4.0]]))
    np.testing.assert_allclose(d, [0.5, -0.5, 1.0, np.sqrt(1.25)])


def test_collision_with_footprint():
    w = World.from_shapes(circles=[((0.0, 0.0), 1.0)])
    assert not w.collides(np.array([1.3, 0.0]), 0.2)
    assert w.collides(np.array([1.1, 0.0]), 0.2)
    assert w.clearance(np.array([3.0, 0.0]), 0.5) == pytest.approx(1.5)


def test_invalid_polygon_named():
    with pytest.raises(InvalidParameterError, match=r"world.polygons\[0\]: is not a valid polygon"):
        World.from_shapes(polygons=[[(0, 0), (1, 1), (1, 0), (0, 1)]])


def _squares_distance(occupied, origin, res, p):
    """Distance from p to the union of occupied squares, by measuring every square."""
    lo = np.argwhere(occupied) * res + np.asarray(origin)
    dx = np.maximum(np.maximum(lo[:, 0] - p[0], p[0] - (lo[:, 0] + res)), 0.0)
    dy = np.maximum(np.maximum(lo[:, 1] - p[1], p[1] - (lo[:, 1] + res)), 0.0)
    return np.hypot(dx, dy).min()


def test_raster_distance_exact_against_every_square():
    rng = np.random.default_rng(3)
    for density in (0.002, 0.05, 0.4):
        occupied = rng.random((60, 45)) < density
        occupied[0, 0] = True
        world = RasterWorld(occupied, origin=(-1.3, 2.0), resolution=0.1)
        # Points inside, on cell edges and corners, and outside the raster.
        pts = np.vstack(
            [
                rng.uniform((-2.5, 0.5), (6.0, 7.5), (400, 2)),
                np.array(world.origin) + 0.1 * rng.integers(-5, 60, (100, 2)),
            ]
        )
        d = world.signed_distance(pts)
        for p, dp in zip(pts, d, strict=True):
            ix, iy = np.floor((p - world.origin) / 0.1).astype(int)
            inside = 0 <= ix < 60 and 0 <= iy < 45 and occupied[ix, iy]
            if not inside:
                assert dp == pytest.approx(
                    _squares_distance(occupied, world.origin, 0.1, p), abs=1e-12
                )
            else:
                assert -0.05 - 1e-12 <= dp <= 0.0


def test_raster_without_obstacles_is_infinitely_far():
    world = RasterWorld(np.zeros((4, 4), dtype=bool), resolution=0.5)
    assert world.is_empty
    assert np.all(np.isinf(world.signed_distance(np.array([[0.2, 0.3], [9.0, -4.0]]))))


def test_a_raster_world_keeps_its_own_read_only_copy():
    given = np.zeros((6, 7), dtype=bool)
    given[2, 3] = True
    world = RasterWorld(given, resolution=0.5)
    given[0, 0] = True  # the caller's array stays theirs, and the world does not see it
    assert given.flags.writeable and not world.occupied[0, 0]
    with pytest.raises(ValueError, match="read-only"):
        world.occupied[1, 1] = True
    assert world.raycast(np.array([0.25, 1.75]), 0.0, math.pi / 2, 4, 10.0)[0] == 1.0 - 0.25
