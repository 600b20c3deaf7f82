"""Real-time factor on a large ROS map, and where its time goes.

No public map ships with safetrack, so the map is generated: a warehouse the size of Nav2's
(`nav2_bringup/maps/warehouse.yaml`: 0.03 m cells, trinary, free_thresh 0.1) — 30 m × 51 m,
1000 × 1700 pixels, outer walls, rows of racks with cross aisles, scattered pallets, unknown
space outside the walls. The robot crosses it corner to corner with the moving governor
(2 m/s, 4 m/s²), a 360-beam lidar and a 0.05 m occupancy grid (Nav2's costmap resolution).
Run: python benchmarks/bench_big_map.py [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import tempfile
from pathlib import Path

import numpy as np

from safetrack.config import build, parse_scenario
from safetrack.simulator import simulate

RESOLUTION = 0.03
WIDTH, HEIGHT = 1000, 1700  # pixels: 30 m × 51 m


def warehouse_pixels(rng: np.random.Generator) -> np.ndarray:
    """Image rows top to bottom: 0 occupied, 254 free, 205 unknown (map_saver's values)."""
    img = np.full((HEIGHT, WIDTH), 205, dtype=np.uint8)
    wall = int(0.15 / RESOLUTION)
    inner = slice(40, HEIGHT - 40), slice(40, WIDTH - 40)
    img[inner] = 0
    img[40 + wall : HEIGHT - 40 - wall, 40 + wall : WIDTH - 40 - wall] = 254

    def meters(v: float) -> int:
        return int(round(v / RESOLUTION))

    # Rack rows: 1 m deep, 8 m long, 2.6 m aisles, a cross aisle every other row.
    for col in range(4):
        x0 = meters(3.0 + col * 6.5)
        for row in range(14):
            y0 = meters(6.0 + row * 3.2)
            img[y0 : y0 + meters(1.0), x0 : x0 + meters(4.5)] = 0
    for cx, cy in rng.uniform((2.0, 2.0), (28.0, 49.0), (40, 2)):
        img[meters(cy) : meters(cy) + meters(0.6), meters(cx) : meters(cx) + meters(0.6)] = 0
    # Keep the start and goal corners clear.
    near, far = meters(1.5), meters(4.5)
    img[near:far, near:far] = 254
    img[HEIGHT - far : HEIGHT - near, WIDTH - far : WIDTH - near] = 254
    return img


def write_map(folder: Path) -> Path:
    img = warehouse_pixels(np.random.default_rng(0))
    header = f"P5\n{WIDTH} {HEIGHT}\n255\n".encode()
    (folder / "warehouse.pgm").write_bytes(header + img.tobytes())
    yaml_path = folder / "warehouse.yaml"
    yaml_path.write_text(
        "image: warehouse.pgm\nmode: trinary\nresolution: 0.03\norigin: [-15.1, -25, 0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.1\n",
        encoding="utf-8",
    )
    return yaml_path


def scenario(map_yaml: Path) -> dict:
    return {
        "name": "warehouse",
        "robot": {"model": "omni", "max_speed": 2.0, "max_acceleration": 4.0},
        "safety": {"method": "moving-governor"},
        "sensing": {
            "type": "lidar",
            "sensing_range": 12.0,
            "n_beams": 360,
            "gap_margin": True,
            "trusted_range": 8.0,
            # A raster map's thinnest obstacle may be one cell (the estimate's assumption,
            # checked when the world loads).
            "min_obstacle_width": RESOLUTION,
        },
        "mapping": {"resolution": 0.05, "inflation": 0.3},
        "planner": {"type": "astar", "replan_period": 1.0},
        "world": {"file": str(map_yaml)},
        "start": [-15.1 + 2.7, -25 + 51 - 2.7 - 0.3, 0.0],
        "goal": [-15.1 + 30 - 2.7, -25 + 2.7, 0.0],
        "simulation": {"dt": 0.01, "t_max": 200.0, "substeps": 4},
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--profile", action="store_true", help="print the top of a profile")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--methods", default="moving-governor,pbf")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        world_yaml = write_map(Path(tmp))
        for method in args.methods.split(","):
            loop, x0 = build(parse_scenario(scenario(world_yaml), "warehouse"), method=method)
            simulate(loop, x0)  # compile and warm the caches
            if args.profile:
                prof = cProfile.Profile()
                prof.enable()
                simulate(loop, x0)
                prof.disable()
                pstats.Stats(prof).sort_stats("tottime").print_stats(18)
            runs = [simulate(loop, x0) for _ in range(args.repeats)]
            wall = statistics.median(r.wall_time_s for r in runs)
            sim = float(runs[0].trajectory["t"][-1])
            print(
                f"warehouse-sized ROS map ({WIDTH} x {HEIGHT} px at {RESOLUTION} m), {method}, "
                f"360 beams, 0.05 m map: outcome {runs[0].outcome}, {sim:.2f} s simulated, "
                f"median wall {wall:.2f} s over {args.repeats} runs -> real-time factor "
                f"{sim / wall:.0f}x ({wall / runs[0].steps * 1e6:.0f} µs/step)"
            )


if __name__ == "__main__":
    main()
