"""The real-robot profile (issue 16, item 6): one documented set, applied by --realistic (the
scenario's keys replaced, --set after it) or realistic: true (the scenario's own keys kept)."""

import json
import math

import pytest

from safetrack.cli import main
from safetrack.config import build, load_builtin, parse_scenario
from safetrack.config.realistic import SENSING, realistic_overrides, with_realistic
from safetrack.simulator import simulate


def _fig4() -> dict:
    return load_builtin("fig4").plain_data()


def test_the_profile_sets_every_documented_term():
    data = with_realistic(_fig4(), keep_given=False)
    s, r, loc = data["sensing"], data["robot"], data["localization"]
    assert (s["fov_deg"], s["n_beams"], s["scan_rate"], s["latency"]) == (270.0, 1081, 40.0, 0.025)
    assert (s["noise_std"], s["noise_k"]) == (0.01, 3.0)
    assert (loc["position_error"], loc["heading_error"]) == (0.05, math.radians(1.0))
    assert (r["control_delay"], r["input_gain"], r["disturbance"]) == (0.02, [0.83, 1.25], 0.2)
    assert r["mismatch"]["mass"] == 0.2  # the simulated robot is 20 % heavier than believed
    # The differential drive gets the sensing terms and the delay (docs/realistic.md: why not
    # the rest).
    assert realistic_overrides("diffdrive") == (*SENSING, ("robot.control_delay", 0.02))


def test_a_scenarios_own_keys_win_over_the_profile():
    data = {
        "realistic": True,
        "sensing": {"type": "lidar", "gap_margin": True, "n_beams": 721},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]],
    }
    scenario = parse_scenario(data)
    assert scenario.realistic and scenario.sensing.n_beams == 721
    assert scenario.sensing.fov_deg == 270.0 and scenario.robot.disturbance == 0.2


def test_a_realistic_run_is_certified_and_keeps_clear(tmp_path):
    data = with_realistic(_fig4(), keep_given=False)
    data["simulation"]["t_max"] = 8.0
    summary = simulate(*build(parse_scenario(data))).summary()
    assert summary["certified"] is True
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    assert summary["path_length"] > 5.0  # it drives


@pytest.mark.parametrize("method", ["pbf"])
def test_the_cli_flag_applies_it_and_pbf_refuses_it_by_name(tmp_path, capsys, method):
    out = tmp_path / "out"
    code = main(["run", "--realistic", "--method", method, "--out", str(out), "--no-figure"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pbf layer's argument assumes the exact model" in err[0]


def test_the_cli_flag_runs_the_moving_governor(tmp_path):
    out = tmp_path / "out"
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        json.dumps({**_fig4(), "simulation": {**_fig4()["simulation"], "t_max": 3.0}})
    )
    assert main(["run", str(scenario), "--realistic", "--out", str(out), "--no-figure"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["certified"] is True and summary["collisions"] == 0


@pytest.mark.parametrize("realistic", [False, True])
def test_the_planner_can_take_the_certificates_margin(realistic):
    """planner.certificate_margin: the planner's impassable radius grows by exactly what the
    moving governor keeps beyond the sensor's margins (its settled tube reach): 0 for the ideal
    fig4, over 0.2 m under the profile (issue 19, item 3)."""
    base = with_realistic(_fig4(), keep_given=False) if realistic else _fig4()
    radii = []
    for on in (False, True):
        data = {**base, "planner": {**base["planner"], "certificate_margin": on}}
        loop, _ = build(parse_scenario(data))
        radii.append(loop.reference.grid.lethal_radius)
    margin = loop.safety.planning_margin(loop.layer_context())
    assert radii[1] - radii[0] == pytest.approx(margin, abs=1e-12)
    if realistic:
        assert margin > 0.2
    else:
        assert margin == 0.0
