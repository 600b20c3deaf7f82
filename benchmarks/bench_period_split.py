"""Where a control period's wall time goes, part by part, on the default run (fig4).

Perf counters round the simulator's parts of each period: the safety layer's step (the run's
own ``step_times``), the lidar (``_sense``), the map and planner (the reference's ``update``),
the plant's period (the integrator), the true clearance check, and the rest (the simulator's
own Python). Medians over 5 runs, per period, for each layer named.

Run: python benchmarks/bench_period_split.py [--methods moving-governor,pbf]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from safetrack.config import build, load_builtin
from safetrack.simulator import LoopRun, simulate


def _timed(function: Callable[..., Any], key: str, spent: dict[str, float]) -> Callable[..., Any]:
    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        out = function(*args, **kwargs)
        spent[key] += time.perf_counter() - start
        return out

    return timed


def split(method: str, repeats: int = 5) -> dict[str, float]:
    """Median µs per period of each part over ``repeats`` runs of fig4 under ``method``."""
    loop, x0 = build(load_builtin("fig4"), method=method)
    simulate(loop, x0)  # compile and warm up
    rows = []
    for _ in range(repeats):
        spent: dict[str, float] = defaultdict(float)
        run = LoopRun(loop, x0)
        run.reset()
        run._sense = _timed(run._sense, "lidar", spent)
        run._clearance = _timed(run._clearance, "clearance", spent)
        run._advance = _timed(run._advance, "plant", spent)
        run.reference.update = _timed(run.reference.update, "map and planner", spent)
        start = time.perf_counter()
        run.run()
        wall = time.perf_counter() - start
        periods = run.k
        row = {"period": wall, "layer": sum(run.step_times), **spent}
        row = {k: v / periods * 1e6 for k, v in row.items()}
        row["simulator"] = row["period"] - sum(v for k, v in row.items() if k != "period")
        rows.append(row)
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="moving-governor,pbf")
    for method in parser.parse_args().methods.split(","):
        parts = split(method)
        print(
            f"fig4, {method}: "
            + ", ".join(f"{k} {v:.1f} µs" for k, v in parts.items())
            + " (a period; median of 5 runs)",
            flush=True,
        )


if __name__ == "__main__":
    main()
