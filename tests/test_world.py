import numpy as np
import pytest

from safetrack.errors import InvalidParameterError
from safetrack.world import World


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
