"""The visible distance on a 1081-beam scan polygon (the realistic profile's lidar, in BARN
world 0): the loop over every edge against the blocked one (safetrack.sensor.polygon_blocks),
2000 queries where the moving governor's chains lie, median of 7 runs, side by side; and a
scan memory of five such scans (the realistic profile's 270° lidar keeps four besides the
newest) through ScanPolygons, which stops each later scan's search once an edge shows it cannot
beat the best so far, against the plain maximum of the five scans' estimates.

Run: python benchmarks/bench_polygon.py
"""

from __future__ import annotations

import math

import numba
import numpy as np
from _timing import median_seconds

from safetrack.campaigns.barn import barn_scenario
from safetrack.config import build
from safetrack.sensor.lidar import (
    LidarDistanceSensor,
    LidarParams,
    _estimate,
    _polygon_visible_distance,
    _scan_polygon,
    scan,
    scan_kernel_args,
    scan_polygons,
)
from safetrack.sensor.polygon_blocks import blocked_visible_distance, polygon_blocks

WORLD = "../shared/data/barn/world_0.world"


@numba.njit(cache=True)
def _every_edge(xs, ys, k, points):
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = _polygon_visible_distance(xs, ys, k, points[i, 0], points[i, 1], 25.0)
    return out


@numba.njit(cache=True)
def _blocked(xs, ys, k, boxes, points):
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = blocked_visible_distance(xs, ys, k, boxes, points[i, 0], points[i, 1], 25.0)
    return out


@numba.njit(cache=True)
def _plain_max(xs, ys, counts, gaps, origins, ranges, constants, boxes, boxes_at, points):
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        q = points[i]
        best = -math.inf
        for s in range(counts.shape[0]):
            o = origins[s]
            block = boxes[boxes_at[s] : boxes_at[s + 1]]
            d = blocked_visible_distance(
                xs[s], ys[s], counts[s], block, q[0] - o[0], q[1] - o[1], ranges[s]
            )
            best = max(best, _estimate(d, gaps[s], o, q, constants[s]))
        out[i] = best
    return out


def _memory(world, params: LidarParams, points: np.ndarray) -> str:
    sensor = LidarDistanceSensor(
        world, params, 0.2, gap_margin=True, noise_k=3.0, pose_error=(0.05, math.radians(1))
    )
    rng = np.random.default_rng(1)
    scans = [
        scan(world, np.array([-2.25, 3.0]) + rng.uniform(-0.5, 0.5, 2), params, heading=h)
        for h in (1.5, 1.2, 1.9, 0.8, 2.3)
    ]
    held = scan_polygons(sensor, scans)
    points = points + np.array([-2.25, 3.0])  # round the scans, where the chains lie
    fields = (held.xs, held.ys, held.counts, held.gaps, held.origins, held.max_ranges)
    rest = (held.constants, held.boxes, held.boxes_at)
    assert np.array_equal(held.distances(points), _plain_max(*fields, *rest, points))
    plain_s = median_seconds(lambda: _plain_max(*fields, *rest, points))
    memory_s = median_seconds(lambda: held.distances(points))
    n = len(points)
    return (
        f"memory of 5 scans: plain maximum {plain_s / n * 1e6:.2f} us/query, ScanPolygons "
        f"{memory_s / n * 1e6:.2f} us/query ({plain_s / memory_s:.2f}x), equal bit for bit"
    )


def main() -> None:
    loop, _ = build(barn_scenario(WORLD))
    fov = math.radians(270)
    params = LidarParams(n_beams=1081, fov=fov, angle_min=-fov / 2, max_range=25.0)
    s = scan(loop.sensor.world, np.array([-2.25, 3.0]), params, heading=1.5)
    xs, ys, k, _ = _scan_polygon(*scan_kernel_args(s), 0.2)
    boxes = polygon_blocks(xs, ys, k)
    points = np.random.default_rng(0).uniform(-1.5, 1.5, (2000, 2))
    assert np.array_equal(_every_edge(xs, ys, k, points), _blocked(xs, ys, k, boxes, points))
    loop_s = median_seconds(lambda: _every_edge(xs, ys, k, points))
    blocked_s = median_seconds(lambda: _blocked(xs, ys, k, boxes, points))
    build_s = median_seconds(lambda: polygon_blocks(xs, ys, k), number=100)
    n = len(points)
    print(
        f"{k} edges: every edge {loop_s / n * 1e6:.2f} us/query, blocked "
        f"{blocked_s / n * 1e6:.2f} us/query ({loop_s / blocked_s:.1f}x), "
        f"blocks built in {build_s * 1e6:.1f} us"
    )
    print(_memory(loop.sensor.world, params, points))


if __name__ == "__main__":
    main()
