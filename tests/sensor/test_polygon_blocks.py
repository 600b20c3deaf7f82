"""The blocked visible distance equals the loop over every edge, bit for bit, and is a true
inscribed-disc radius: checked against shapely on the polygon itself."""

import math

import numpy as np
import pytest
import shapely

from safetrack.sensor.lidar import (
    LidarParams,
    _polygon_visible_distance,
    _scan_polygon,
    scan,
    scan_kernel_args,
)
from safetrack.sensor.polygon_blocks import BLOCK, blocked_visible_distance, polygon_blocks
from safetrack.world import World


def _world(seed: int) -> World:
    rng = np.random.default_rng(seed)
    circles = [
        ((float(x), float(y)), float(r))
        for x, y, r in zip(
            rng.uniform(-6, 6, 40), rng.uniform(-6, 6, 40), rng.uniform(0.1, 0.5, 40), strict=True
        )
    ]
    wall = [[-7.0, -7.0], [7.0, -7.0], [7.0, -6.8], [-7.0, -6.8]]
    return World.from_shapes(circles=circles, polygons=[wall])


@pytest.mark.parametrize(("fov_deg", "n_beams"), [(270, 1081), (360, 360), (360, 36), (180, 91)])
def test_blocks_give_the_loop_over_every_edge(fov_deg: int, n_beams: int) -> None:
    rng = np.random.default_rng(fov_deg + n_beams)
    world = _world(n_beams)
    fov = math.radians(fov_deg)
    params = LidarParams(n_beams=n_beams, fov=fov, angle_min=-fov / 2, max_range=6.0)
    for _ in range(4):
        s = scan(world, rng.uniform(-1, 1, 2), params, heading=float(rng.uniform(-3, 3)))
        xs, ys, k, _ = _scan_polygon(*scan_kernel_args(s), 0.2 if fov_deg < 360 else 0.0)
        boxes = polygon_blocks(xs, ys, k)
        assert boxes.shape == (-(-k // BLOCK), 4)
        vertices = np.column_stack([xs[:k], ys[:k]])
        points = np.vstack(
            [
                rng.uniform(-8, 8, (300, 2)),  # inside, outside, beyond the range
                rng.uniform(-1.5, 1.5, (300, 2)),  # where the governor's chains are
                vertices[::7] + rng.normal(0.0, 1e-9, (len(vertices[::7]), 2)),  # on corners
            ]
        )
        for qx, qy in points:
            loop = _polygon_visible_distance(xs, ys, k, qx, qy, 6.0)
            assert blocked_visible_distance(xs, ys, k, boxes, qx, qy, 6.0) == loop


def test_blocked_distance_is_the_inscribed_radius() -> None:
    """Against the true geometry: inside the polygon the distance is shapely's distance to its
    boundary (capped at β − ‖q‖), outside it 0."""
    rng = np.random.default_rng(4)
    params = LidarParams(n_beams=1081, fov=math.radians(270), angle_min=math.radians(-135))
    s = scan(_world(4), np.zeros(2), params, heading=0.3)
    xs, ys, k, _ = _scan_polygon(*scan_kernel_args(s), 0.2)
    boxes = polygon_blocks(xs, ys, k)
    polygon = shapely.Polygon(np.column_stack([xs[:k], ys[:k]]))
    beta = params.max_range
    checked = 0
    for qx, qy in rng.uniform(-3, 3, (400, 2)):
        d = blocked_visible_distance(xs, ys, k, boxes, qx, qy, beta)
        point = shapely.Point(qx, qy)
        if polygon.contains(point):
            want = min(beta - math.hypot(qx, qy), polygon.exterior.distance(point))
            assert d == pytest.approx(want, abs=1e-12)
            checked += 1
        elif not polygon.exterior.distance(point) < 1e-9:
            assert d == 0.0
    assert checked > 50


def test_degenerate_polygons() -> None:
    xs, ys = np.array([0.0, 1.0]), np.array([0.0, 0.0])
    assert blocked_visible_distance(xs, ys, 1, polygon_blocks(xs, ys, 1), 0.1, 0.0, 5.0) == 0.0
    assert polygon_blocks(xs, ys, 0).shape == (0, 4)
