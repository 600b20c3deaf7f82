"""MuJoCo's real-time factor beside safetrack's own integrator, one core: fig4 (omni robot)
and BARN world 0 (omni and the diff-drive multibody), median wall of 3 runs each.

Run: python benchmarks/bench_mujoco.py
"""

from __future__ import annotations

import statistics

from safetrack.campaigns.barn import barn_scenario
from safetrack.config import build, load_builtin
from safetrack.simulator import simulate

WORLD = "../shared/data/barn/world_0.world"


def cases():
    yield "fig4, omni", load_builtin("fig4")
    yield "BARN world 0, omni", barn_scenario(WORLD)
    yield "BARN world 0, diffdrive", barn_scenario(WORLD, robot="diffdrive")


def main() -> None:
    for name, scenario in cases():
        line = []
        for physics in ("safetrack", "mujoco"):
            loop, x0 = build(scenario.model_copy(update={"physics": physics}))
            simulate(loop, x0)  # compile and warm up
            runs = [simulate(loop, x0) for _ in range(3)]
            wall = statistics.median(r.wall_time_s for r in runs)
            sim = float(runs[0].trajectory["t"][-1])
            line.append(f"{physics} {sim:.2f} s in {wall:.2f} s = {sim / wall:.0f}x")
        print(f"{name}: " + "; ".join(line), flush=True)


if __name__ == "__main__":
    main()
