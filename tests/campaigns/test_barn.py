"""The BARN challenge protocol: its world files, reference paths and score."""

import numpy as np
import pytest
from conftest import SHARED, requires_shared

from safetrack.campaigns.barn import BARN_GOAL, BARN_START, barn_reference_path, barn_score
from safetrack.mapping.formats import load_barn_world
from safetrack.world import World


@requires_shared
def test_barn_world_and_reference_path():
    path = SHARED / "data/barn/world_0.world"
    w = load_barn_world(path)
    assert isinstance(w, World)
    assert len(w.circle_radii) == 209
    np.testing.assert_allclose(w.circle_radii, 0.075)
    assert w.signed_distance(np.array(BARN_START)) > 0
    ref = barn_reference_path(path)
    assert ref.shape[1] == 2
    assert ref[0, 1] == pytest.approx(5.075)


def test_barn_score_formula():
    ref = np.array([[-2.25, 5.0], [-2.25, 10.0]])
    s = barn_score(True, 30.0, ref)
    assert s["path_length"] == pytest.approx(10.0)
    assert s["optimal_time"] == pytest.approx(5.0)
    assert s["score"] == pytest.approx(5.0 / 30.0)
    assert barn_score(True, 1.0, ref)["score"] == pytest.approx(0.5)
    assert barn_score(False, 30.0, ref)["score"] == 0.0
    straight = barn_score(True, 40.0, None)
    assert straight["reference_path"] == "straight-line"
    assert straight["path_length"] == pytest.approx(BARN_GOAL[1] - BARN_START[1])
    assert straight["score"] == pytest.approx(5.0 / 40.0)


def test_barn_aggregates_as_the_challenge_reports_them():
    from safetrack.campaigns.barn import barn_aggregates, format_barn_aggregates

    rows = [
        {"outcome": "reached", "run_time": 10.0, "barn_score": 0.5},
        {"outcome": "collision", "run_time": 4.0, "barn_score": 0.0, "at_fault_collisions": 3},
        {"outcome": "timeout", "run_time": 100.0, "barn_score": 0.0},
        {"outcome": "invalid-start", "run_time": 0.0, "barn_score": ""},
    ]
    agg = barn_aggregates(rows)
    assert agg["avg_time"] == pytest.approx(28.5)
    assert agg["avg_metric"] == pytest.approx(0.125)
    assert agg["avg_success"] == 0.25 and agg["avg_collision"] == 0.25
    assert agg["avg_timeout"] == 0.5  # everything that neither succeeded nor collided
    line = format_barn_aggregates("m", agg)
    assert line == (
        "m: Avg Time: 28.5000, Avg Metric: 0.1250, Avg Success: 0.2500, "
        "Avg Collision: 0.2500, Avg Timeout: 0.5000 (4 worlds, 1 with an at-fault collision)"
    )
    # A run that failed with an error counts as a timeout in the challenge's means, and the
    # line says it failed.
    rows[2] = {"outcome": "error", "run_time": "", "barn_score": ""}
    agg = barn_aggregates(rows)
    assert agg["errors"] == 1 and agg["avg_timeout"] == 0.5
    assert format_barn_aggregates("m", agg).endswith(
        "(4 worlds, 1 with an at-fault collision); 1 runs FAILED with an error (see runs.csv)"
    )


@requires_shared
def test_barn_campaign_command(tmp_path, capsys):
    import csv
    import shutil

    from safetrack.cli import main

    worlds = tmp_path / "worlds"
    (worlds / "path_files").mkdir(parents=True)
    for n in (0, 3):
        shutil.copy(SHARED / f"data/barn/world_{n}.world", worlds)
        shutil.copy(SHARED / f"data/barn/path_files/path_{n}.npy", worlds / "path_files")
    out = tmp_path / "out"
    code = main(["barn", str(worlds), "--methods", "moving-governor", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert printed.startswith("moving-governor: Avg Time: ")
    assert (
        "Avg Collision: 0.0000" in printed and "(2 worlds, 0 with an at-fault collision)" in printed
    )
    with (out / "runs.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["world"] for r in rows] == ["world_0.world", "world_3.world"]
    for r in rows:
        assert r["outcome"] == "reached" and float(r["barn_score"]) > 0.125
        assert int(r["invariant_violations"]) == 0 and float(r["min_invariant"]) >= 0


def test_barn_command_refuses_a_folder_without_worlds(tmp_path, capsys):
    from safetrack.cli import main

    assert main(["barn", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no world_N.world file" in err[0]
