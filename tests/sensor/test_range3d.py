"""The 3-D range sensor and its visibility estimate: a lower bound on the true clearance,
1-Lipschitz, never above the nearest hit; the grid's gap margin."""

import math

import numpy as np
import pytest

from safetrack.sensor.range3d import RangeSensor3D, RangeSensor3DParams, grid_gap_margin
from safetrack.world.three_d import World3D, rotation_from_euler


def _world(rng):
    # Obstacles thicker than the gap margin everywhere (balls of >= 0.45 m radius, thick boxes).
    return World3D(
        sphere_centers=rng.uniform(-5, 5, (12, 3)),
        sphere_radii=rng.uniform(0.45, 1.0, 12),
        box_centers=rng.uniform(-5, 5, (4, 3)),
        box_half_extents=rng.uniform(0.45, 1.0, (4, 3)),
        box_rotations=[rotation_from_euler(*a) for a in rng.uniform(-1, 1, (4, 3))],
    )


def test_grid_covers_the_sphere_and_its_margin():
    params = RangeSensor3DParams(n_azimuth=64, n_elevation=16)
    assert params.n_beams == 64 * 16 + 2
    dirs = params.directions
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
    # Every direction is within the covering angle of a beam (checked on random directions).
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    nearest = np.arccos(np.clip((u @ dirs.T).max(axis=1), -1, 1))
    m = grid_gap_margin(params, 1.0)
    cover = math.asin(m / 2.0)
    assert nearest.max() <= cover
    # A finer grid has a smaller margin; 64 × 16 at 2 m is about 0.42 m.
    assert grid_gap_margin(RangeSensor3DParams(128, 32), 2.0) < grid_gap_margin(params, 2.0)
    assert grid_gap_margin(params, 2.0) == pytest.approx(0.4176, abs=1e-3)


@pytest.mark.parametrize("grid", [(16, 4), (8, 40), (200, 2), (3, 1)])
def test_covering_angle_holds_on_coarse_and_uneven_grids(grid):
    # The sphere bulges past the planar triangles: the angle must be the spherical one.
    params = RangeSensor3DParams(*grid)
    rng = np.random.default_rng(1)
    u = rng.normal(size=(100000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    nearest = np.arccos(np.clip((u @ params.directions.T).max(axis=1), -1, 1))
    assert nearest.max() <= math.asin(grid_gap_margin(params, 1.0) / 2.0)


def test_estimate_is_a_lower_bound_lipschitz_and_below_the_nearest_hit():
    rng = np.random.default_rng(1)
    for _ in range(4):
        world = _world(rng)
        origin = rng.uniform(-5, 5, 3)
        while world.signed_distance(origin[None])[0] < 1.0:
            origin = rng.uniform(-5, 5, 3)
        sensor = RangeSensor3D(
            world, RangeSensor3DParams(), footprint_radius=0.1, trusted_range=2.0
        )
        scan = sensor.sense(origin)
        q = origin + rng.uniform(-2.5, 2.5, (400, 3))
        d = sensor.distances(scan, q)
        true = world.signed_distance(q) - 0.1
        assert np.all(d <= true + 1e-9), "d̂ above the true clearance"
        nearest_hit = np.min(np.linalg.norm(q[:, None] - scan.hits[None], axis=2), axis=1)
        assert np.all(d <= nearest_hit - sensor.nominal_margin + 1e-9)
        a, b = q[:200], q[200:]
        assert np.all(np.abs(d[:200] - d[200:]) <= np.linalg.norm(a - b, axis=1) + 1e-9)
        assert sensor.distance(scan, origin) > 0  # the sensor sees free space around itself


def test_estimate_by_hand_inside_a_box_room():
    # A closed room 4 × 4 × 4 m around the sensor: at the centre, 2 m to each wall.
    walls = World3D(
        box_centers=[[3, 0, 0], [-3, 0, 0], [0, 3, 0], [0, -3, 0], [0, 0, 3], [0, 0, -3]],
        box_half_extents=[[1, 4, 4], [1, 4, 4], [4, 1, 4], [4, 1, 4], [4, 4, 1], [4, 4, 1]],
        box_rotations=[np.eye(3)] * 6,
    )
    sensor = RangeSensor3D(walls, RangeSensor3DParams(), trusted_range=10.0)
    scan = sensor.sense(np.zeros(3))
    assert np.all(np.isfinite(scan.ranges))
    d = sensor.distance(scan, np.zeros(3)) + sensor.nominal_margin
    # The boundary mesh's facets cut the room's corners a little: at most the 2 m to a wall.
    assert 1.9 < d <= 2.0 + 1e-9
    # Outside the room the estimate is negative.
    assert sensor.distance(scan, np.array([0.0, 0.0, 2.5])) < 0


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="sensing.n_azimuth: must be a whole number >= 3"):
        RangeSensor3DParams(n_azimuth=2)
    with pytest.raises(ValueError, match="sensing.scan_every: must be a whole number >= 1"):
        RangeSensor3D(None, scan_every=0)
