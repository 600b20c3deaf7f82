"""3-D: rays per second of a 64 × 16 scan (+ 2 poles) against a 10 000-triangle mesh (Embree
through embreex) and against forest3d's primitives (compiled), the visibility estimate per
query, and forest3d's real-time factor on one core (the moving governor beside pbf).
Run: python benchmarks/bench_3d.py
"""

from __future__ import annotations

import statistics

import numpy as np
import trimesh
from _timing import median_seconds

from safetrack.config import build, load_builtin, parse_scenario
from safetrack.sensor.range3d import RangeSensor3D, RangeSensor3DParams
from safetrack.simulator import simulate
from safetrack.world.three_d import World3D


def main() -> None:
    params = RangeSensor3DParams(64, 16)
    # An icosphere of 20 480 faces decimated to about 10 000: a closed rock around the sensor.
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=4.0)
    keep = mesh.faces[:10_000]
    world = World3D(triangles=np.asarray(mesh.vertices)[keep] * [1.0, 1.3, 0.8])
    sensor = RangeSensor3D(world, params)
    origin = np.array([0.3, -0.2, 0.1])
    t = median_seconds(lambda: sensor.sense(origin), repeats=9, number=20)
    scan = sensor.sense(origin)
    hit = np.isfinite(scan.ranges).mean()
    print(
        f"3-D scan of {params.n_beams} beams against a {len(keep)}-triangle mesh (Embree): "
        f"{t * 1e6:.0f} µs per scan, {params.n_beams / t / 1e6:.2f} M rays/s ({hit:.0%} hit)"
    )
    forest, _ = build(load_builtin("forest3d"))
    fsensor = RangeSensor3D(forest.world, params)
    at = np.array([6.0, 0.0, 1.5])
    t = median_seconds(lambda: fsensor.sense(at), repeats=9, number=20)
    print(
        f"3-D scan of {params.n_beams} beams against forest3d's {len(forest.world.cylinder_radii)} "
        f"cylinders and {len(forest.world.box_centers)} boxes (compiled): {t * 1e6:.0f} µs, "
        f"{params.n_beams / t / 1e6:.2f} M rays/s"
    )
    fscan = fsensor.sense(at)
    queries = at + np.random.default_rng(0).uniform(-1, 1, (100, 3))
    t = median_seconds(lambda: fsensor.distances(fscan, queries), repeats=9, number=5)
    print(f"visibility estimate d̂ from that scan: {t / len(queries) * 1e6:.1f} µs per point")
    # forest3d's default (the moving governor) and the paper's governor (k_g = 2, as
    # forest3d ran before), side by side in one run.
    data = load_builtin("forest3d").model_dump(mode="json", exclude={"base_dir", "source"})
    for label, safety in (
        ("moving governor", {"method": "moving-governor"}),
        ("pbf, k_g = 2", {"method": "pbf", "k_g": 2.0}),
    ):
        loop, x0 = build(parse_scenario({**data, "safety": safety}))
        simulate(loop, x0)
        runs = [simulate(loop, x0) for _ in range(5)]
        wall = statistics.median(r.wall_time_s for r in runs)
        sim = float(runs[0].trajectory["t"][-1])
        print(
            f"forest3d (96 × 24 + 2 beams every 0.05 s, voxel map, 3-D A* every 1 s, {label}): "
            f"{sim:.2f} s simulated to the goal, median wall {wall:.3f} s over 5 runs -> "
            f"real-time factor {sim / wall:.0f}x, reached={runs[0].reached_goal}"
        )


if __name__ == "__main__":
    main()
