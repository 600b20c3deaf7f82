"""Where a control period's wall time goes, part by part, on the default run (fig4).

Perf counters round the simulator's parts of each period: the safety layer's step (the run's
own ``step_times``), the lidar (``_sense``), the map and planner (the reference's ``update``),
the plant's period (the integrator), the true clearance check, and the rest (the simulator's
own Python). Medians over 5 runs, per period, for each layer named.

``--world big-map`` splits the warehouse run of ``bench_big_map.py`` instead, and the lidar's
ray cast through the world (``world.raycast``) is shown on its own as a part of the lidar.
``--world gym`` splits the Gymnasium shield's episodes (``bench_gym.py``'s random policy, 90
beams, no map): "the env's own" is its work round the loop's periods (actions, observations,
rewards), spread over them.

The parts are the Python loop's (the periods stepped one at a time). ``--kernels`` splits a
period the other way, of the run as it runs (a compiled loop of periods is one kernel): the
time inside numba's compiled kernels, each call from Python timed, against the rest (Python,
with the timing's own cost). Each call is also timed on a kernel that does nothing with the
same arguments (numba's argument checks and unboxing), so "compiled work" = kernels −
argument passing is what one compiled call of the whole period, doing the same arithmetic,
would still cost (its results' boxing not subtracted: a floor from above). The real-time
factor such a period would reach is printed beside the run's own.

Run: python benchmarks/bench_period_split.py [--methods moving-governor,pbf] [--world big-map|gym]
     [--kernels]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba

from safetrack.config import build, load_builtin, parse_scenario
from safetrack.simulator import LoopRun, simulate
from safetrack.world.movers import static_part


def _timed(function: Callable[..., Any], key: str, spent: dict[str, float]) -> Callable[..., Any]:
    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        out = function(*args, **kwargs)
        spent[key] += time.perf_counter() - start
        return out

    return timed


def _instrument(run: LoopRun, spent: dict[str, float]) -> Callable[[], None]:
    """Perf counters round the run's parts; returns what undoes the patches on objects the
    run shares (its world, a frozen reference)."""
    loop = run.loop
    patched: list[Any] = []

    def patch(owner: Any, name: str, key: str) -> None:
        # (object.__setattr__: the world's static part and a fixed reference are frozen)
        object.__setattr__(owner, name, _timed(getattr(owner, name), key, spent))
        patched.append((owner, name))

    patch(run, "_sense", "lidar")
    # The lidar casts through the world's static part (a moving world's movers apart).
    cast_through = static_part(loop.world) if loop.world is not None else None
    if cast_through is not None and hasattr(cast_through, "raycast"):
        patch(cast_through, "raycast", "of it ray cast")
    patch(run, "_clearance", "clearance")
    patch(run, "_advance", "plant")
    patch(run.reference, "update", "map and planner")

    def undo() -> None:
        for owner, name in patched:
            if name in vars(owner):
                object.__delattr__(owner, name)

    return undo


@numba.njit
def _no_op(*args: Any) -> int:
    """A kernel that only takes its arguments (numba's checks and unboxing of them)."""
    return 0


def _instrument_kernels(spent: dict[str, float]) -> Callable[[], None]:
    """Perf counters round every call of a compiled kernel from Python (numba's dispatcher
    class called, whoever holds the kernel), and the same arguments passed to :func:`_no_op`;
    returns what undoes the patch. Calls between kernels are compiled code, not counted."""
    dispatcher = numba.core.registry.CPUDispatcher
    call_kernel = dispatcher.__call__

    def call(kernel: Any, *args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        out = call_kernel(kernel, *args, **kwargs)
        middle = time.perf_counter()
        call_kernel(_no_op, *args, *kwargs.values())
        spent["kernels"] += middle - start
        spent["of it argument passing"] += time.perf_counter() - middle
        return out

    dispatcher.__call__ = call

    def undo() -> None:
        del dispatcher.__call__

    return undo


def _per_period(run: LoopRun, wall: float, spent: dict[str, float]) -> dict[str, float]:
    periods = run.k
    row = {"period": wall, "layer": sum(run.step_times), **spent}
    row = {k: v / periods * 1e6 for k, v in row.items()}
    if "kernels" in row:
        # (the no-op calls are outside the period's own time)
        row["period"] -= row["of it argument passing"]
        row["Python"] = row["period"] - row["kernels"]
        row["compiled work"] = row["kernels"] - row["of it argument passing"]
        return row
    row["simulator"] = row["period"] - sum(
        v for k, v in row.items() if k not in ("period", "of it ray cast")
    )
    return row


def _gym_rows(method: str, repeats: int, kernels: bool) -> list[dict[str, float]]:
    """The Gymnasium shield's episodes (bench_gym's random policy), the env's own work per
    agent step spread over its periods."""
    import numpy as np

    from safetrack.gym import NavigationEnv

    env = NavigationEnv(method=method, compiled_periods=kernels)
    policy = np.random.default_rng(0)
    rows = []
    for seed in range(-1, repeats):
        env.reset(seed=max(seed, 0))
        run = env._run
        spent: dict[str, float] = defaultdict(float)
        if kernels:
            undo = _instrument_kernels(spent) if seed >= 0 else lambda: None
        else:
            undo = _instrument(run, spent)
            run.step = _timed(run.step, "loop", spent)
        start = time.perf_counter()
        try:
            done = False
            while not done:
                _, _, terminated, truncated, _ = env.step(policy.uniform(-1.0, 1.0, 2))
                done = terminated or truncated
        finally:
            undo()
        wall = time.perf_counter() - start
        if not kernels:
            spent["the env's own"] = wall - spent.pop("loop")
        if seed >= 0:  # (the first episode compiles and warms up)
            rows.append(_per_period(run, wall, spent))
    return rows


def split(
    method: str, world: str, folder: Path, repeats: int = 5, kernels: bool = False
) -> dict[str, float]:
    """Median µs per period of each part over ``repeats`` runs of ``world`` under ``method``
    (``kernels``: compiled kernels against Python)."""
    if world == "gym":
        rows = _gym_rows(method, repeats, kernels)
        return {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    if world == "big-map":
        sys.path.insert(0, str(Path(__file__).parent))
        import bench_big_map

        config = parse_scenario(bench_big_map.scenario(bench_big_map.write_map(folder)), world)
    else:
        config = load_builtin(world)
    loop, x0 = build(config, method=method)
    simulate(loop, x0, compiled_periods=kernels)  # compile and warm up
    rows = []
    for _ in range(repeats):
        spent: dict[str, float] = defaultdict(float)
        run = LoopRun(loop, x0)
        # (the Python loop's parts; with --kernels, the run as it runs)
        run.compiled_periods = kernels
        run.reset()
        undo = _instrument_kernels(spent) if kernels else _instrument(run, spent)
        start = time.perf_counter()
        try:
            run.run()
        finally:
            undo()
        rows.append(_per_period(run, time.perf_counter() - start, spent))
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="moving-governor,pbf")
    parser.add_argument("--world", default="fig4", help="a built-in scenario, big-map or gym")
    parser.add_argument(
        "--kernels", action="store_true", help="compiled kernels against Python (see above)"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods.split(","):
            parts = split(method, args.world, Path(tmp), kernels=args.kernels)
            line = ", ".join(f"{k} {v:.1f} µs" for k, v in parts.items())
            if args.kernels:
                # (a period is 0.01 s of simulated time in every run here)
                line += (
                    f"; real-time factor {1e4 / parts['period']:.0f}x, at the compiled work "
                    f"alone {1e4 / parts['compiled work']:.0f}x"
                )
            print(f"{args.world}, {method}: {line} (a period; median of 5 runs)", flush=True)


if __name__ == "__main__":
    main()
