"""Side-by-side step cost of the safety layers on the same recorded scans.

Each layer's ``step(observation)`` through the safety-layer protocol, from Python, on the same
observations (scans recorded along the default fig4 run at 36, 90, 360 and 1080 beams):
``pbf`` — distance from the scan (visibility polygon), V, PBF, local projected goal and guard in
one compiled call; ``cbf-qp`` — carrot, one HOCBF row per beam and a warm-started OSQP solve.
Medians over all scans of 5 repetitions, and the ratio. Run: python benchmarks/bench_filters.py
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np

from safetrack.config import build, load_builtin
from safetrack.safety import CbfQpFilter, Observation, PbfGovernor
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams
from safetrack.simulator import simulate


def layer_steps(layer, loop, observations) -> list[float]:
    """Seconds per ``step`` of a fresh run of ``layer``, one per observation."""
    run = layer.begin(loop.layer_context())
    out = []
    for obs in observations:
        t0 = time.perf_counter()
        run.step(obs)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    base, x0 = build(load_builtin("fig4"))
    result = simulate(base, x0)
    tr = result.trajectory
    samples = np.arange(0, result.steps - 1, 25)  # 1 scan every 0.25 s along the run
    path = result.arrays["plan_points"][: result.arrays["plan_starts"][1]]
    goal = path[-1]
    print(f"{len(samples)} recorded scans along fig4; median µs per step over 5 repetitions")
    print(f"{'beams':>6} {'pbf':>10} {'cbf-qp':>10} {'ratio':>7}")
    for n in (36, 90, 360, 1080):
        sensor = LidarDistanceSensor(
            base.world,
            LidarParams(n_beams=n, max_range=base.sensor.sensing_range),
            gap_margin=True,
            trusted_range=8.0,
        )
        loop = dataclasses.replace(base, sensor=sensor)
        observations = [
            Observation(
                float(tr["t"][k]),
                int(k),
                tr["x"][k],
                tr["y"][k],
                tr["g"][k],
                path,
                goal,
                sensor.sense(tr["y"][k, :2], int(k)),
            )
            for k in samples
        ]
        pbf, qp = PbfGovernor(), CbfQpFilter()
        layer_steps(pbf, loop, observations), layer_steps(qp, loop, observations)  # warm up
        gov = statistics.median(t for _ in range(5) for t in layer_steps(pbf, loop, observations))
        cbf = statistics.median(t for _ in range(5) for t in layer_steps(qp, loop, observations))
        print(f"{n:>6} {gov * 1e6:>10.1f} {cbf * 1e6:>10.1f} {cbf / gov:>6.0f}x")


if __name__ == "__main__":
    main()
