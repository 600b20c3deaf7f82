"""MuJoCo's real-time factor beside safetrack's own integrator, one core: fig4 (omni robot)
and BARN world 0 (omni and the diff-drive multibody), median wall of 3 runs each; the omni
robot over all 50 shared BARN worlds (simulated time over the loops' wall time, summed, one run
each after a warm-up); then the cost of MuJoCo's queries in the fig4 scene (a 360-ray cast, a
distance), median of 200.

Run: python benchmarks/bench_mujoco.py
     python benchmarks/bench_mujoco.py --quick [--integrator RK4]
     python benchmarks/bench_mujoco.py --multibody

``--quick``: MuJoCo only, the 50 BARN worlds (summed) and fig4 (median of 3) — what to run at
two commits in turn to compare them; it uses only what the library had before session 14, so
it runs on an older checkout too (``PYTHONPATH=<old>/src``). ``--integrator``: the omni robot's
MuJoCo integrator instead of the default (``MujocoParams.integrator``). ``--multibody``: the
diff-drive multibody on BARN world 0, its period and its layer's bulk (the body's chains) split
(``--integrator`` does not apply: the multibody keeps its own, implicitfast).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from safetrack.campaigns.barn import barn_scenario
from safetrack.config import build, load_builtin
from safetrack.simulator import simulate

BARN = Path("../shared/data/barn")
WORLD = str(BARN / "world_0.world")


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
            period = wall / runs[0].trajectory["t"].size * 1e6
            layer = statistics.median(r.extras["step_time_median_us"] for r in runs)
            line.append(
                f"{physics} {sim:.2f} s in {wall:.2f} s = {sim / wall:.0f}x "
                f"({period:.0f} us a period, layer {layer:.0f} us)"
            )
        print(f"{name}: " + "; ".join(line), flush=True)
    all_barn()
    queries()


def all_barn(physics_list: tuple[str, ...] = ("safetrack", "mujoco")) -> None:
    worlds = sorted(BARN.glob("world_*.world"), key=lambda p: int(p.stem.split("_")[1]))
    line = []
    for physics in physics_list:
        sim = wall = 0.0
        for world in worlds:
            loop, x0 = build(barn_scenario(str(world)).model_copy(update={"physics": physics}))
            if world == worlds[0]:
                simulate(loop, x0)  # compile and warm up
            result = simulate(loop, x0)
            sim += float(result.trajectory["t"][-1])
            wall += result.wall_time_s
        line.append(f"{physics} {sim:.1f} s in {wall:.2f} s = {sim / wall:.0f}x")
    print(f"BARN, {len(worlds)} worlds, omni: " + "; ".join(line), flush=True)


def queries() -> None:
    loop, _ = build(load_builtin("fig4").model_copy(update={"physics": "mujoco"}))
    scene = loop.plant.scene
    angles = np.linspace(0.0, 2.0 * np.pi, 360, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(360)])
    points = np.array([[2, 2, 0.3], [18, 10, 0.3], [25, 20, 0.3], [35, 15, 0.3], [42, 28, 0.3]])
    casts, distances = [], []
    for _ in range(200):
        t0 = time.perf_counter()
        for p in points:
            scene.cast(p, directions, 10.0)
        t1 = time.perf_counter()
        scene.distances(points)
        t2 = time.perf_counter()
        casts.append((t1 - t0) / len(points))
        distances.append((t2 - t1) / len(points))
    print(
        f"fig4 scene ({scene.model.ngeom} geoms): a 360-ray cast "
        f"{statistics.median(casts) * 1e6:.1f} us, a distance "
        f"{statistics.median(distances) * 1e6:.1f} us per point (5 a call)"
    )


def quick() -> None:
    all_barn(("mujoco",))
    loop, x0 = build(load_builtin("fig4").model_copy(update={"physics": "mujoco"}))
    simulate(loop, x0)
    runs = [simulate(loop, x0) for _ in range(3)]
    wall = statistics.median(r.wall_time_s for r in runs)
    sim = float(runs[0].trajectory["t"][-1])
    print(f"fig4, omni: mujoco {sim:.2f} s in {wall:.2f} s = {sim / wall:.0f}x", flush=True)


def multibody() -> None:
    """The diff-drive multibody on BARN world 0: its period, and the cost of the body's chains
    (the layer's bulk) split into the heading's RK4 and the deviation's bound, median of 3 over
    every call the run made."""
    import safetrack.safety.moving as layer_module
    from safetrack.governor import moving

    scenario = barn_scenario(WORLD, robot="diffdrive").model_copy(update={"physics": "mujoco"})
    calls: list[tuple[object, ...]] = []
    original = layer_module.body_chains

    def recording(*args: object) -> object:
        calls.append(args)
        return original(*args)

    loop, x0 = build(scenario)
    simulate(loop, x0)  # compile and warm up
    runs = [simulate(*build(scenario)) for _ in range(3)]
    layer_module.body_chains = recording
    try:
        simulate(*build(scenario))
    finally:
        layer_module.body_chains = original
    wall = statistics.median(r.wall_time_s for r in runs)
    sim = float(runs[0].trajectory["t"][-1])
    period = wall / runs[0].trajectory["t"].size * 1e6
    layer = statistics.median(r.extras["step_time_median_us"] for r in runs)
    print(
        f"BARN world 0, diffdrive multibody: {sim:.2f} s in {wall:.2f} s = {sim / wall:.1f}x, "
        f"{period:.0f} us a period, layer {layer:.0f} us (median step)"
    )

    def headings(c: tuple) -> tuple:
        theta0, _, w, a, _, dt, deceleration, lookahead = c[:8]
        speed_end = float(np.hypot(*(w + dt * a)))
        n_periods = 1 + int(np.ceil(speed_end / (deceleration * dt))) + 1
        return (
            moving.headings_with_trig(theta0, w, a, dt, deceleration, lookahead, c[13], n_periods),
            dt / c[13],
            lookahead,
            c[14],
            c[16],
        )

    def per_call(work) -> float:
        return statistics.median(_seconds(work) for _ in range(3)) / len(calls) * 1e6

    def _seconds(work) -> float:
        t0 = time.perf_counter()
        work()
        return time.perf_counter() - t0

    trajectories = [headings(c) for c in calls]
    whole = per_call(lambda: [moving.body_chains(*c) for c in calls])
    rk4 = per_call(lambda: [headings(c) for c in calls])
    bound = per_call(
        lambda: [moving.deviation_bound_trig(*t[1:], h, l, e, i) for t, h, l, e, i in trajectories]
    )
    steps = statistics.median(t[0][3].shape[0] for t in trajectories)
    print(
        f"  body_chains: {len(calls) / runs[0].trajectory['t'].size:.1f} calls a period, "
        f"{whole:.0f} us a call: the heading's RK4 {rk4:.0f} us ({steps:.0f} sub-steps), "
        f"the deviation's bound {bound:.0f} us"
    )


def use_integrator(name: str) -> None:
    """Build the omni robot's MuJoCo scenes with integrator ``name``."""
    import safetrack.plant.mujoco_omni as backend

    default = backend.MujocoParams

    def params(**kw: object) -> object:
        return dataclasses.replace(default(**kw), integrator=name)

    backend.MujocoParams = params  # type: ignore[assignment]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--multibody", action="store_true")
    parser.add_argument("--integrator", default=None)
    args = parser.parse_args()
    if args.integrator:
        use_integrator(args.integrator)
    if args.multibody:
        multibody()
    else:
        quick() if args.quick else main()
