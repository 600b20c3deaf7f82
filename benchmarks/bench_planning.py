"""A* time on 200 × 200 and 1000 × 1000 grids (compiled A* vs pyastar2d), and the real-time
factor of the default run with a 360-beam scan every control period.
Run: python benchmarks/bench_planning.py
"""

from __future__ import annotations

import statistics

import numpy as np
from _timing import median_seconds

from safetrack.config import build, load_builtin
from safetrack.planner.astar import astar_grid, astar_pyastar2d, path_length
from safetrack.simulator import simulate


def random_grid(n: int, rng: np.random.Generator) -> np.ndarray:
    cost = np.ones((n, n))
    block = max(n // 40, 2)
    for cx, cy in rng.integers(0, n - block, (n * n // (block * block) // 5, 2)):
        cost[cx : cx + block, cy : cy + block] = np.inf
    cost[:block, :block] = 1.0
    cost[-block:, -block:] = 1.0
    return cost


def main() -> None:
    rng = np.random.default_rng(0)
    print("A*, 8-connected, corner to corner, random blocks (~20 % blocked), median of 5:")
    for n in (200, 1000):
        cost = random_grid(n, rng)
        start, goal = (0, 0), (n - 1, n - 1)
        t_ours = median_seconds(lambda c=cost, s=start, g=goal: astar_grid(c, s, g), repeats=5)
        t_lib = median_seconds(lambda c=cost, s=start, g=goal: astar_pyastar2d(c, s, g), repeats=5)
        ours = astar_grid(cost, start, goal).astype(float)
        lib = astar_pyastar2d(cost, start, goal).astype(float)
        print(
            f"  {n} x {n}: safetrack (numba) {t_ours * 1e3:8.2f} ms, pyastar2d "
            f"{t_lib * 1e3:8.2f} ms (ratio {t_lib / t_ours:.2f}); Euclidean path length "
            f"{path_length(ours):.1f} vs {path_length(lib):.1f} cells"
        )
    # An open grid: every path in the parallelogram of optimal moves ties; the weighted
    # heuristic crosses it expanding a line of cells.
    open_grid = np.ones((1000, 1000))
    t_ours = median_seconds(lambda: astar_grid(open_grid, (0, 0), (999, 333)), repeats=5)
    t_lib = median_seconds(lambda: astar_pyastar2d(open_grid, (0, 0), (999, 333)), repeats=5)
    print(
        f"  open 1000 x 1000, (0, 0) -> (999, 333): safetrack {t_ours * 1e3:.2f} ms, "
        f"pyastar2d {t_lib * 1e3:.2f} ms"
    )
    for method in ("moving-governor", "pbf"):
        loop, x0 = build(load_builtin("fig4"), method=method)
        simulate(loop, x0)
        runs = [simulate(loop, x0) for _ in range(5)]
        wall = statistics.median(r.wall_time_s for r in runs)
        sim = float(runs[0].trajectory["t"][-1])
        timed = [r.extras["step_time_median_us"] for r in runs if "step_time_median_us" in r.extras]
        # (a run whose periods ran in one compiled call has no layer step timed alone)
        layer = f"safety layer {statistics.median(timed):.0f} µs" if timed else "compiled loop"
        print(
            f"default run 'fig4' with {method} (360-beam scan + map update every 0.01 s, A* "
            f"every 1 s): {sim:.2f} s simulated, median wall {wall:.3f} s over 5 runs -> "
            f"real-time factor {sim / wall:.0f}x, {wall / runs[0].steps * 1e6:.0f} µs/step "
            f"({layer})"
        )


if __name__ == "__main__":
    main()
