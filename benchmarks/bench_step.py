"""Cost of one governor step and of a whole default run.

One governor step = PBF (10) + local safe zone (14) + local projected goal (15) + the sampled-data
guard + the governor update (12), on paths of 10, 100 and 1000 waypoints. Prints medians of
repeated timings; run with `python benchmarks/bench_step.py`.
"""

from __future__ import annotations

import statistics

import numpy as np
from _timing import median_seconds

from safetrack.config import build, load_builtin
from safetrack.governor import (
    GovernorParams,
    governor_decision,
    governor_flow,
    path_arc_lengths,
)
from safetrack.governor.barrier import lyapunov_value
from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV, omni_lti_system
from safetrack.regulator.design import design_output_regulator
from safetrack.simulator import simulate


def main() -> None:
    design = design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    params = GovernorParams()
    rng = np.random.default_rng(0)
    x = np.array([1.0, 0.3, 0.5, -0.1, 0.0, 0.0])
    g = np.array([1.2, 0.4, 0.0])
    print("governor step (PBF + local projected goal + guard + update), median of 7:")
    for n in (10, 100, 1000):
        s = np.linspace(0.0, 1.0, n)
        path = np.column_stack([30 * s, 3 * np.sin(6 * s) + rng.normal(0, 0.01, n), 0 * s])
        path[0] = g

        arc = path_arc_lengths(path)  # computed once per (re)plan in the simulator

        def step(path=path, arc=arc) -> None:
            V = float(lyapunov_value(x, g, design.X, design.P))
            dec = governor_decision(
                path, g, 2.0, V, design.lipschitz, design.x_gain, params, 0.01, arc
            )
            governor_flow(g, dec.g_bar, params.k_g, 0.01)

        print(f"  {n:5d} waypoints: {median_seconds(step, number=2000) * 1e6:8.2f} µs")
    loop, x0 = build(load_builtin("fig3"))
    simulate(loop, x0)  # compile and warm caches
    walls, sim_times = [], []
    for _ in range(5):
        result = simulate(loop, x0)
        walls.append(result.wall_time_s)
        sim_times.append(float(result.trajectory["t"][-1]))
    wall = statistics.median(walls)
    print(
        f"default run 'fig3': {sim_times[0]:.2f} s simulated, median wall {wall:.3f} s "
        f"over 5 runs -> real-time factor {sim_times[0] / wall:.0f}x, "
        f"{wall / result.steps * 1e6:.0f} µs per control step"
    )


if __name__ == "__main__":
    main()
