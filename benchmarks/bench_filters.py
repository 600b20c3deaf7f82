"""Side-by-side step cost of the safety layers on the same recorded scans.

Governor step: distance from the scan (visibility polygon) + V + PBF + local projected goal +
guard. CBF-QP step: one HOCBF row per beam + a warm-started OSQP solve. Both consume the same
scans, recorded along the default fig4 run, at 36, 90, 360 and 1080 beams; medians over all
scans of 5 repetitions, and the ratio. Run: python benchmarks/bench_filters.py
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np

from safetrack.barrier import lyapunov_value
from safetrack.baselines.cbf_qp import CbfQpFilter, CbfQpRun
from safetrack.governor import governor_decision, path_arc_lengths
from safetrack.regulator import output_regulator_input
from safetrack.scenario import build, load_builtin
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams
from safetrack.simulator import simulate


def governor_steps(scans, states, sensor, loop, path, arc) -> list[float]:
    """Seconds per governor step, one per recorded scan."""
    design, params = loop.design, loop.governor
    out = []
    for scan, (x, g) in zip(scans, states, strict=True):
        t0 = time.perf_counter()
        d = sensor.distance(scan, g[:2])
        V = float(lyapunov_value(x, g, design.X, design.P))
        governor_decision(
            path, g, d, V, design.lipschitz, design.x_gain, params, loop.config.dt, arc
        )
        out.append(time.perf_counter() - t0)
    return out


def qp_steps(scans, states, qp, loop) -> list[float]:
    """Seconds per CBF-QP filter step (constraints + warm-started solve), one per scan."""
    out = []
    for scan, (x, g) in zip(scans, states, strict=True):
        u_nom = output_regulator_input(x, g, loop.design)
        t0 = time.perf_counter()
        qp.filter(u_nom, x[[0, 2]], x[[1, 3]], scan)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    loop, x0 = build(load_builtin("fig4"))
    result = simulate(loop, x0)
    tr = result.trajectory
    samples = np.arange(0, result.steps - 1, 25)  # 1 scan every 0.25 s along the run
    path = result.arrays["plan_points"][: result.arrays["plan_starts"][1]]
    arc = path_arc_lengths(path)
    params = loop.governor
    print(f"{len(samples)} recorded scans along fig4; median µs per step over 5 repetitions")
    print(f"{'beams':>6} {'governor':>10} {'CBF-QP':>10} {'ratio':>7}")
    for n in (36, 90, 360, 1080):
        sensor = LidarDistanceSensor(
            loop.world,
            LidarParams(n_beams=n, max_range=params.sensing_range),
            gap_margin=True,
            trusted_range=8.0,
        )
        scans = [sensor.sense(tr["y"][k, :2], int(k)) for k in samples]
        states = [(tr["x"][k], tr["g"][k]) for k in samples]
        qp = CbfQpRun(CbfQpFilter(), dataclasses.replace(loop, sensor=sensor))

        gov_args = (scans, states, sensor, loop, path, arc)
        governor_steps(*gov_args), qp_steps(scans, states, qp, loop)  # warm up: compile, setup
        gov = statistics.median(t for _ in range(5) for t in governor_steps(*gov_args))
        cbf = statistics.median(t for _ in range(5) for t in qp_steps(scans, states, qp, loop))
        print(f"{n:>6} {gov * 1e6:>10.1f} {cbf * 1e6:>10.1f} {cbf / gov:>6.0f}x")


if __name__ == "__main__":
    main()
