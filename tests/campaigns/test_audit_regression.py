"""The paper's governor behind the safety-layer protocol gives the same audit rows, bit for
bit, as the hard-wired governor it replaced (rows stored from commit 84719e1, before the
step API), in the audit's settings of that time (the paper's governor, no speed or
acceleration limit).

Row 14 was stored again when the planner learnt to plan a governor out of a lethal start cell
(issue 10's deadlock): it was map-blocked (50 blocked plans), it now times out with none; the
governor's decisions are unchanged, the path it is given differs.

All rows were stored again (issue 10) when the mapper learnt to bin a hit beyond it along its
beam (every map, and so every plan, moved) and ``local_projected_goal`` to return the tangent
point of a tangent segment, and again when A* learnt to break near-ties toward the goal
(``HEURISTIC_WEIGHT``), and once more when raster beams learnt to jump through open space
(boundary times measured from the beam's origin; hits move by ~1e-15 m); the governor's rule is
otherwise the paper's.

Stored again (issue 16) when the lidar's gap margin became the corner-aware one of
docs/lidar_estimate.md (R·sin δ / sin(α − δ) under the audit's world assumption, 45° and 0.3 m;
the earlier 2R·sin(δ/2) did not cover sharp tips between beams) and the polygon generator
learnt to draw only stars that meet that assumption: every lidar distance and every polygon
world moved; and again when the margin became range-dependent (κ·r for a missed point at range
r, not κ·R; docs/lidar_estimate.md): near the governor it is a few millimetres, so most runs
are faster. Stored once more from a fresh compilation: numba's cache does not see that a
cached kernel's callee in another module changed (pbf's step kernel inlines the lidar estimate),
so the rows stored before had been computed with a stale estimate; a clean clone computes these.

Stored again (session 14) when path smoothing stopped letting a start in the lethal zone cut
straight through walls (the start cell's own infinite cost had made every shortcut from it
pass; the zone round it still counts nothing, an obstacle's own cells do): 18 of 24 runs reach
the goal sooner (by up to 2.7 s), 2 later (by up to 1 s), 3 as before, and row 20 (a maze) now
reaches it (59.5 s) where it timed out pinned 3 mm from a wall.

Bit for bit holds on one machine, not necessarily across CPUs: numpy and numba choose their
kernels by the CPU. On session 12's machine (numpy finds X86_V3, not X86_V4/AVX-512) the very
commit whose CI had passed gave these rows' real numbers ~1e-13 apart (relatively). Real
numbers are therefore compared to a relative 1e-9; counts, outcomes and flags exactly.
"""

import csv
import math
from pathlib import Path

from safetrack.campaigns.audit import AuditSettings, run_audit

#: The audit of 84719e1: the paper's governor on a robot without speed or acceleration limits.
PAPER_SETTINGS = (("robot.max_speed", None), ("robot.max_acceleration", None))

STORED = Path(__file__).parents[1] / "data" / "audit_pbf_seed0_24.csv"


def test_pbf_audit_rows_unchanged(tmp_path):
    run_audit(
        AuditSettings(runs=24, seed=0, method="pbf", overrides=PAPER_SETTINGS), tmp_path, jobs=2
    )
    with STORED.open(newline="") as fh:
        stored = list(csv.DictReader(fh))
    with (tmp_path / "runs.csv").open(newline="") as fh:
        now = list(csv.DictReader(fh))
    assert len(now) == len(stored) == 24
    for new, old in zip(now, stored, strict=True):
        # Columns added since (the layer's invariants) are not in the stored rows.
        for key, value in old.items():
            assert _same(new[key], value), f"row {old['index']} changed: {key}"


def _same(now: str, stored: str) -> bool:
    """Equal text, or (for real numbers, not counts) equal to a relative 1e-9."""
    if now == stored:
        return True
    try:
        int(stored)
        return False  # a count, a step number: exactly
    except ValueError:
        pass
    try:
        a, b = float(now), float(stored)
    except ValueError:
        return False
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
