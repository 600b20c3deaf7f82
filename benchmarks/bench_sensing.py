"""Lidar throughput (rays/s) on the default map and on a 1000 × 1000 raster, the cast with a
full circle's kept beam directions against computing them, and the cost of the per-step
distance queries (compiled kernel vs shapely). Run: python benchmarks/bench_sensing.py
"""

from __future__ import annotations

import math

import numpy as np
from _timing import median_seconds

from safetrack.config import build_world, load_builtin
from safetrack.sensor.lidar import LidarParams, scan, visible_distance
from safetrack.world import RasterWorld, World
from safetrack.world.raycast import NO_TRIG, beam_trig, cast_shapes


def rays_per_second(world, origins: np.ndarray, params: LidarParams) -> float:
    def run() -> None:
        for o in origins:
            scan(world, o, params)

    return len(origins) * params.n_beams / median_seconds(run, repeats=5)


def cast_microseconds(world: World, origins: np.ndarray, params: LidarParams, kept: bool) -> float:
    """Median µs of one exact cast from each origin, the beams' directions kept or computed."""
    step = 2.0 * math.pi / params.n_beams
    trig = beam_trig(0.0, step, params.n_beams) if kept else (NO_TRIG, NO_TRIG)
    shapes = (world.circle_centers, world.circle_radii, world.edges)

    def run() -> None:
        for o in origins:
            cast_shapes(o[0], o[1], 0.0, step, params.n_beams, params.max_range, *shapes, *trig)

    return median_seconds(run, repeats=5) / len(origins) * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    default = build_world(load_builtin("fig4").world)
    free = []
    while len(free) < 200:
        p = rng.uniform([0, 0], [44, 30])
        if default.signed_distance(p) > 0.3:
            free.append(p)
    origins = np.array(free)
    params = LidarParams(n_beams=360, max_range=25.0)
    print("lidar, 360 beams, range 25 m, median of 5 over 200 scans:")
    rate = rays_per_second(default, origins, params)
    print(
        f"  default map (fig4, {len(default.edges)} polygon edges, "
        f"{len(default.circle_radii)} circles): {rate:,.0f} rays/s"
    )
    computed = cast_microseconds(default, origins, params, kept=False)
    kept = cast_microseconds(default, origins, params, kept=True)
    print(
        f"  the cast alone, µs a scan: beam directions computed {computed:.2f}, kept "
        f"{kept:.2f} (ratio {computed / kept:.2f})"
    )
    # A 1000 × 1000 raster at 5 cm: 50 m × 50 m, random 0.5 m blocks.
    occ = np.zeros((1000, 1000), dtype=bool)
    for cx, cy in rng.integers(0, 990, (800, 2)):
        occ[cx : cx + 10, cy : cy + 10] = True
    raster = RasterWorld(occ, (0.0, 0.0), 0.05)
    r_origins = []
    while len(r_origins) < 200:
        p = rng.uniform(1, 49, 2)
        ix, iy = (p / 0.05).astype(int)
        if not occ[ix, iy]:
            r_origins.append(p)
    print(
        f"  1000 x 1000 raster (5 cm cells, {occ.mean():.1%} occupied): "
        f"{rays_per_second(raster, np.array(r_origins), params):,.0f} rays/s"
    )

    pts = origins[:5]
    s = scan(default, origins[0], params)
    t_kernel = median_seconds(lambda: default.signed_distance(pts), number=2000)
    t_shapely = median_seconds(lambda: default.signed_distance_shapely(pts), number=2000)
    t_visible = median_seconds(lambda: visible_distance(s, origins[0] + 0.5), number=2000)
    print("per-step distance queries (median of 7):")
    print(f"  true clearance of 5 points, compiled kernel: {t_kernel * 1e6:7.2f} µs")
    print(
        f"  the same with shapely 2 (distance + contains_xy): {t_shapely * 1e6:7.2f} µs "
        f"(ratio {t_shapely / t_kernel:.1f}x)"
    )
    print(
        f"  governor distance from one 360-beam scan (visibility polygon): "
        f"{t_visible * 1e6:7.2f} µs"
    )


if __name__ == "__main__":
    main()
