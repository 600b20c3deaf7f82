"""Ablation of the speed levers of issue 9: each lever's effect on the BARN score (the shared
worlds, 0.2 m footprint, lidar, unknown map, robot limits 2 m/s and 4 m/s²) and on the time to
goal in the generated audit worlds (the bench's worlds, same limits).

    python benchmarks/ablation.py [--barn ../shared/data/barn] [--runs 30] [--jobs 2] [--out DIR]

Prints one markdown row per variant: BARN mean score (Avg Metric), success, collisions, average
run time, the least invariant over all runs (the layer's own: ΔE for pbf, the chain slack and
margins for the moving governor), and the median time to goal over the generated worlds.
Campaigns are resumable (each variant is an audit folder under --out).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

from safetrack.campaigns.audit import AuditSettings, run_audit, run_barn
from safetrack.campaigns.barn import barn_worlds

SDP = (("controller.K", "sdp"), ("controller.P", "sdp"))

#: (name, method, scenario overrides) — the levers, one at a time, then combined.
VARIANTS: list[tuple[str, str, tuple[tuple[str, Any], ...]]] = [
    ("pbf (paper K, P; k_g = 1)", "pbf", ()),
    ("pbf, k_g = 5", "pbf", (("safety.k_g", 5.0),)),
    ("pbf, SDP K and P", "pbf", SDP),
    ("pbf, SDP K and P, k_g = 5", "pbf", (*SDP, ("safety.k_g", 5.0))),
    ("pbf, clearance-cost A*", "pbf", (("planner.clearance_cost", 5.0),)),
    ("pbf, 1440 beams", "pbf", (("sensing.n_beams", 1440),)),
    ("pbf, trusted range 1.5 m", "pbf", (("sensing.trusted_range", 1.5),)),
    ("moving governor", "moving-governor", ()),
    ("moving governor, clearance-cost A*", "moving-governor", (("planner.clearance_cost", 5.0),)),
    ("moving governor, 1440 beams", "moving-governor", (("sensing.n_beams", 1440),)),
    ("moving governor, replanning every 2 s", "moving-governor", (("planner.replan_period", 2.0),)),
    (
        "moving governor, no liveness rules",
        "moving-governor",
        (("safety.repulsion_gain", 0.0), ("safety.keep_margin", 0.0)),
    ),
    (
        "moving governor, no stopping argument (unsafe)",
        "moving-governor",
        (("safety.stopping", False),),
    ),
    ("unguarded carrot (no guarantee)", "unguarded", ()),
]


def _num(row: dict[str, Any], key: str) -> float | None:
    value = row.get(key)
    return None if value in (None, "") else float(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--barn", default="../shared/data/barn")
    parser.add_argument("--runs", type=int, default=30, help="generated worlds per variant")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="ablation")
    parser.add_argument("--only", help="run only variants whose name contains this")
    args = parser.parse_args()
    worlds = barn_worlds(args.barn)
    out = Path(args.out)
    print(
        "| variant | BARN score | BARN success | BARN collisions | BARN avg time [s] "
        "| min invariant | audit worlds: median time to goal [s] | audit collisions |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for i, (name, method, overrides) in enumerate(VARIANTS):
        if args.only and args.only not in name:
            continue
        started = time.perf_counter()
        folder = out / f"v{i:02d}"
        table = run_barn(worlds, [method], folder / "barn", args.jobs, 0.2, overrides)[method]
        barn_rows = _rows(folder / "barn" / method / "runs.csv")
        settings = AuditSettings(runs=args.runs, method=method, overrides=overrides)
        rows, summary = run_audit(settings, folder / "audit", args.jobs)
        invariants = [v for r in barn_rows + rows if (v := _num(r, "min_invariant")) is not None]
        times = [v for r in rows if (v := _num(r, "time_to_goal")) is not None]
        print(
            f"| {name} | {table['avg_metric']:.3f} | {table['avg_success']:.0%} "
            f"| {table['avg_collision']:.0%} | {table['avg_time']:.1f} "
            f"| {format(min(invariants), '.2g') if invariants else '—'} "
            f"| {statistics.median(times) if times else float('nan'):.1f} "
            f"| {summary['runs_with_collision']}/{summary['runs']} |",
            flush=True,
        )
        print(f"<!-- {name}: {time.perf_counter() - started:.0f} s -->", flush=True)


def _rows(path: Path) -> list[dict[str, Any]]:
    import csv

    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


if __name__ == "__main__":
    main()
