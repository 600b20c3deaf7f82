"""The paper's governor behind the safety-layer protocol gives the same audit rows, bit for
bit, as the hard-wired governor it replaced (rows stored from commit 84719e1, before the
step API)."""

import csv
from pathlib import Path

from safetrack.audit import AuditSettings, run_audit

STORED = Path(__file__).parent / "data" / "audit_pbf_seed0_24.csv"


def test_pbf_audit_rows_unchanged(tmp_path):
    run_audit(AuditSettings(runs=24, seed=0), tmp_path, jobs=2)
    with STORED.open(newline="") as fh:
        stored = list(csv.DictReader(fh))
    with (tmp_path / "runs.csv").open(newline="") as fh:
        now = list(csv.DictReader(fh))
    assert len(now) == len(stored) == 24
    for new, old in zip(now, stored, strict=True):
        assert new == old, f"row {old['index']} changed"
