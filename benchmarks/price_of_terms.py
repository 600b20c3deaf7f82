"""The price of each real-robot term (issue 16): the moving governor on the shared BARN worlds
with each term of the real-robot profile alone (the paper's regulator), the profile's stiffer
regulator alone, and the whole profile — the challenge's score, time, success and collisions,
and whether every run was certified. Prints a Markdown table (README, "The price of each term").

Run: python benchmarks/price_of_terms.py --worlds ../shared/data/barn --jobs 2
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

from safetrack.campaigns.audit import run_barn
from safetrack.campaigns.barn import barn_worlds
from safetrack.config.realistic import TERMS as PROFILE_TERMS
from safetrack.config.realistic import realistic_overrides

TERMS = {
    "ideal (360°, 100 Hz, exact model and pose)": (),
    **PROFILE_TERMS,
    "all together (--realistic)": realistic_overrides("omni"),
    # Not in the profile (the profile has none): priced on its own.
    "actuator lag τ = 30 ms (not in --realistic)": (("robot.actuator_time_constant", 0.03),),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", default="../shared/data/barn")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--limit", type=int, default=0, help="first N worlds only (0: all)")
    ap.add_argument(
        "--only",
        default="",
        help="rows whose name contains one of these comma-separated texts only",
    )
    args = ap.parse_args()
    worlds = barn_worlds(args.worlds)
    if args.limit:
        worlds = worlds[: args.limit]
    print(f"moving governor, omni robot, {len(worlds)} BARN worlds, {args.jobs} jobs")
    print()
    print("| term | BARN score | avg time [s] | success | collisions | certified runs | wall [s] |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, overrides) in enumerate(TERMS.items()):
            if args.only and not any(part in name for part in args.only.split(",")):
                continue
            start = time.perf_counter()
            out = Path(tmp) / f"{i:02d}"
            agg = run_barn(worlds, ["moving-governor"], out, args.jobs, 0.2, overrides)
            a = agg["moving-governor"]
            with (out / "runs.csv").open(newline="") as fh:
                rows = list(csv.DictReader(fh))
            certified = sum(r["certified"] == "True" for r in rows)
            print(
                f"| {name} | {a['avg_metric']:.3f} | {a['avg_time']:.2f} | "
                f"{a['avg_success']:.2f} | {a['avg_collision']:.2f} | {certified}/{len(rows)} | "
                f"{time.perf_counter() - start:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
