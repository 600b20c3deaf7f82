"""Sampled-data safety, nothing lost on interrupt, reproducibility (issue: trust)."""

import json

import numpy as np
import pytest

import safetrack.cli as cli
from safetrack.campaigns.audit import AuditSettings, run_audit
from safetrack.config import build, parse_scenario
from safetrack.io.output import load_trajectory
from safetrack.simulator import simulate

CORNER = {
    # The path runs at a wall and turns 0.3 m before it: a fast governor sampled coarsely
    # drags the robot into the wall unless each step is limited.
    "world": {"polygons": [[[5.3, -3], [6.3, -3], [6.3, 8], [5.3, 8]]]},
    "start": [0, 0, 0],
    "path": [[0, 0, 0], [5, 0, 0], [5, 6, 0]],
    "simulation": {"t_max": 30.0},
}


@pytest.mark.parametrize(("k_g", "dt"), [(10.0, 0.4), (30.0, 0.2), (30.0, 0.6)])
def test_coarse_period_collides_without_the_guard_and_not_with_it(k_g, dt):
    runs = {}
    for guard in (False, True):
        data = {
            **CORNER,
            "safety": {"k_g": k_g, "sampled_data_guard": guard},
            "simulation": {"dt": dt, "t_max": 30.0},
        }
        runs[guard] = simulate(*build(parse_scenario(data))).trajectory
    assert np.min(runs[False]["true_clearance"]) < 0  # a real collision
    assert np.min(runs[False]["delta_e"]) < 0
    assert np.all(runs[True]["true_clearance"] >= 0)
    assert np.all(runs[True]["delta_e"] >= 0)


def test_ctrl_c_mid_run_keeps_trajectory_and_marks_summary(tmp_path, monkeypatch):
    def interrupting_progress(total):
        def on_step(k, t):
            if k == 120:
                raise KeyboardInterrupt

        return None, on_step

    monkeypatch.setattr(cli, "_progress", interrupting_progress)
    code = cli.main(["run", "--scenario", "fig3", "--out", str(tmp_path), "--no-figure"])
    assert code == 130
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["complete"] is False
    assert summary["outcome"] == "interrupted"
    assert "interrupted by the user at step 120" in summary["incomplete_reason"]
    tr = load_trajectory(tmp_path / "trajectory.npz")
    assert tr["t"].shape == (121,)
    assert tr["t"][-1] == pytest.approx(1.2)


def test_exception_mid_run_keeps_trajectory(tmp_path, monkeypatch):
    def failing_progress(total):
        def on_step(k, t):
            if k == 30:
                raise RuntimeError("disk on fire")

        return None, on_step

    monkeypatch.setattr(cli, "_progress", failing_progress)
    code = cli.main(["run", "--scenario", "fig3", "--out", str(tmp_path), "--no-figure"])
    assert code == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "error"
    assert "RuntimeError at step 30: disk on fire" in summary["incomplete_reason"]
    assert load_trajectory(tmp_path / "trajectory.npz")["t"].shape == (31,)


NOISY = {
    "sensing": {
        "type": "lidar",
        "n_beams": 180,
        "noise_std": 0.02,
        "dropout": 0.05,
        "seed": 4,
        "gap_margin": True,
        "trusted_range": 6.0,
        "noise_k": 5.0,
    },
    "planner": {"type": "astar"},
    "world": {"polygons": [[[4, -2], [5, -2], [5, 1.5], [4, 1.5]]]},
    "start": [0, 0, 0],
    "goal": [9, 0, 0],
    "simulation": {"t_max": 6.0},
}


def test_same_scenario_and_seed_give_identical_trajectory_files(tmp_path):
    import yaml

    path = tmp_path / "noisy.yaml"
    path.write_text(yaml.safe_dump(NOISY))
    for name in ("a", "b"):
        assert cli.main(["run", str(path), "--out", str(tmp_path / name), "--no-figure"]) == 0
    a = load_trajectory(tmp_path / "a/trajectory.npz")
    b = load_trajectory(tmp_path / "b/trajectory.npz")
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    # A different lidar seed changes the run: the equality above is not vacuous.
    other = parse_scenario({**NOISY, "sensing": {**NOISY["sensing"], "seed": 5}})
    c = simulate(*build(other)).trajectory
    assert not np.array_equal(c["distance"][: len(a["distance"])], a["distance"][: len(c["t"])])


def test_audit_csv_does_not_depend_on_jobs_and_resumes(tmp_path):
    settings = AuditSettings(runs=4, seed=11, overrides=(("simulation.t_max", 8.0),))
    run_audit(settings, tmp_path / "one", jobs=1)
    run_audit(settings, tmp_path / "two", jobs=2)
    csv_one = (tmp_path / "one/runs.csv").read_text()
    assert csv_one == (tmp_path / "two/runs.csv").read_text()
    assert len(csv_one.strip().splitlines()) == 5

    # Interrupt after two rows, then resume: the same CSV, and only the missing runs ran.
    seen = []

    def stop_after_two(row):
        seen.append(row["index"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_audit(settings, tmp_path / "resume", jobs=1, on_row=stop_after_two)
    partial = (tmp_path / "resume/runs.partial.csv").read_text().strip().splitlines()
    assert len(partial) == 3  # header + the two finished rows
    again = []
    run_audit(settings, tmp_path / "resume", jobs=1, on_row=lambda r: again.append(r["index"]))
    assert sorted(again) == [2, 3]
    assert (tmp_path / "resume/runs.csv").read_text() == csv_one


def test_audit_refuses_a_folder_with_other_settings(tmp_path):
    from safetrack.errors import ScenarioError

    run_audit(AuditSettings(runs=1, seed=1, overrides=(("simulation.t_max", 2.0),)), tmp_path)
    with pytest.raises(ScenarioError, match="holds an audit with other settings"):
        run_audit(AuditSettings(runs=1, seed=2, overrides=(("simulation.t_max", 2.0),)), tmp_path)
