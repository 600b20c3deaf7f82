"""Side-by-side step cost of the safety layers on the same recorded scans.

Each layer's ``step(observation)`` through the safety-layer protocol, from Python, on the same
observations (scans recorded along the default fig4 run at 36, 90, 360 and 1080 beams):
``pbf`` — distance from the scan (visibility polygon), V, PBF, local projected goal and guard in
one compiled call; ``cbf-qp`` — carrot, one HOCBF row per beam and a warm-started OSQP solve.
Medians over all scans of 5 repetitions, and the ratio. Then each layer in its own fig4 run (360
beams; the moving governor's step depends on its own state, which only its own run gives):
the median of the run's layer steps (``step_time_median_us``), median of 3 runs.
Run: python benchmarks/bench_filters.py
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np

from safetrack.config import build, load_builtin
from safetrack.regulator import output_regulator_input
from safetrack.safety import CbfQpFilter, Observation, PbfGovernor
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams
from safetrack.simulator import simulate


def layer_steps(run, observations) -> list[float]:
    """Seconds per ``step`` of a layer's run, one per observation."""
    out = []
    for obs in observations:
        t0 = time.perf_counter()
        run.step(obs)
        out.append(time.perf_counter() - t0)
    return out


def qp_filter_steps(run, observations, design) -> list[float]:
    """Seconds per QP alone (rows + warm-started solve), the nominal input driving to the
    recorded governor point g — what the earlier benchmark timed."""
    out = []
    for obs in observations:
        u_nom = output_regulator_input(obs.x, obs.g, design)
        t0 = time.perf_counter()
        run.filter(u_nom, obs.x, obs.scan)
        out.append(time.perf_counter() - t0)
    return out


def median_us(times) -> float:
    return statistics.median(times) * 1e6


def main() -> None:
    # The observations come from the paper's governor driving fig4 (the default layer would
    # record the moving governor's states, which the pbf step then starts from).
    base, x0 = build(load_builtin("fig4"), method="pbf")
    result = simulate(base, x0)
    tr = result.trajectory
    samples = np.arange(0, result.steps - 1, 25)  # 1 scan every 0.25 s along the run
    path = result.arrays["plan_points"][: result.arrays["plan_starts"][1]]
    goal = path[-1]
    print(f"{len(samples)} recorded scans along fig4; median µs per step over 5 repetitions")
    print("pbf: the governor's layer step; qp: the CBF-QP filter alone (as before);")
    print("cbf-qp: the CBF-QP layer step (carrot, rows, warm-started OSQP)")
    print(f"{'beams':>6} {'pbf':>8} {'qp':>9} {'cbf-qp':>9} {'qp/pbf':>8} {'cbf-qp/pbf':>11}")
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
        context = loop.layer_context()
        pbf = PbfGovernor().begin(context)
        qp_alone = CbfQpFilter().begin(context)
        qp_layer = CbfQpFilter().begin(context)
        # Warm up: compile, set up the QPs.
        layer_steps(pbf, observations), layer_steps(qp_layer, observations)
        qp_filter_steps(qp_alone, observations, loop.design)
        gov = median_us([t for _ in range(5) for t in layer_steps(pbf, observations)])
        qp = median_us(
            [t for _ in range(5) for t in qp_filter_steps(qp_alone, observations, loop.design)]
        )
        cbf = median_us([t for _ in range(5) for t in layer_steps(qp_layer, observations)])
        print(f"{n:>6} {gov:>8.1f} {qp:>9.1f} {cbf:>9.1f} {qp / gov:>7.0f}x {cbf / gov:>10.0f}x")
    own_runs()


def own_runs() -> None:
    steps = {}
    for method in ("moving-governor", "pbf", "cbf-qp"):
        loop, x0 = build(load_builtin("fig4"), method=method)
        # (stepped one period at a time: each layer step timed alone)
        simulate(loop, x0, compiled_periods=False)  # compile and warm up
        steps[method] = statistics.median(
            simulate(loop, x0, compiled_periods=False).extras["step_time_median_us"]
            for _ in range(3)
        )
    mg, cbf = steps["moving-governor"], steps["cbf-qp"]
    print(
        "each layer in its own fig4 run, median layer step: "
        + ", ".join(f"{k} {v:.1f} µs" for k, v in steps.items())
        + f"; cbf-qp / moving-governor {cbf / mg:.0f}x"
    )


if __name__ == "__main__":
    main()
