import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from safetrack.cli import main

BASE = {
    "world": {"circles": [{"center": [4.0, 1.0], "radius": 0.6}]},
    "start": [0.0, 0.0, 0.0],
    "path": [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]],
    "simulation": {"t_max": 30.0},
}


def _write(tmp_path: Path, data, name="s.yaml") -> str:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return str(p)


def test_run_default_writes_three_outputs(tmp_path):
    assert main(["run", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["reached_goal"] is True
    assert summary["collisions"] == 0
    assert summary["min_delta_e"] >= 0
    for key in ("time_to_goal", "min_true_clearance", "steps", "wall_time_s"):
        assert key in summary
    assert round(summary["design"]["L"], 4) == 0.9403
    assert {"K", "P", "X", "U"} <= set(summary["design"])
    with np.load(tmp_path / "trajectory.npz") as tr:
        assert tr["t"].shape[0] == summary["steps"]
        assert np.all(tr["delta_e"] >= 0)
    assert (tmp_path / "figure.png").stat().st_size > 10_000


def test_scenarios_lists_builtins(capsys):
    assert main(["scenarios"]) == 0
    assert "fig3" in capsys.readouterr().out


def _one_line_error(capsys, argv) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    ("patch", "expected"),
    [
        ({"colour": 1}, "colour: unknown key"),
        ({"safety": {"k_g": "fast"}}, "s.yaml: safety.k_g: Input should be a valid number"),
        ({"safety": {"l": 1.0}}, "s.yaml: safety.l: must be > 1 (Remark 3)"),
        ({"safety": {"k_g": 0.0}}, "s.yaml: safety.k_g: must be > 0"),
        ({"sensing": {"sensing_range": -1.0}}, "s.yaml: sensing.sensing_range: must be > 0"),
        (
            {"start": [4.0, 1.0, 0.0], "path": [[4.0, 1.0, 0.0], [6, 0, 0]]},
            "start: is in collision",
        ),
        ({"path": [[1.0, 0.0, 0.0], [6.0, 0.0, 0.0]]}, "path: must start at the start"),
        ({"path": [[0.0, 0.0, 0.0]]}, "path: needs at least 2 waypoints"),
        (
            {
                "start": [3.0, 0.0, 0.0],
                "path": [[3, 0, 0], [6, 0, 0]],
                "initial_state": [3.0, 0.0, 0.0, 9.0, 0.0, 0.0],
            },
            "initial_state: ΔE(x0, g0) = ",
        ),
        ({"simulation": {"dt": 0.0}}, "s.yaml: simulation.dt: control period must be > 0"),
    ],
)
def test_bad_scenarios_exit_2_with_one_line(tmp_path, capsys, patch, expected):
    data = {**BASE, **patch}
    line = _one_line_error(capsys, ["run", _write(tmp_path, data), "--out", str(tmp_path / "o")])
    assert expected in line


def test_malformed_yaml_and_missing_file(tmp_path, capsys):
    line = _one_line_error(capsys, ["run", _write(tmp_path, "start: [0, 0\npath: x")])
    assert "malformed YAML at line" in line
    line = _one_line_error(capsys, ["run", str(tmp_path / "nope.yaml")])
    assert "nope.yaml: scenario file not found" in line


def test_console_script_has_no_traceback(tmp_path):
    p = _write(tmp_path, {**BASE, "safety": {"l": 0.5}})
    proc = subprocess.run(
        [sys.executable, "-m", "safetrack.cli", "run", p], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("safetrack: error: s.yaml: safety.l: must be > 1")
    assert "Traceback" not in proc.stderr


def test_audit_set_parameters_belong_to_the_chosen_method(tmp_path, capsys):
    """--set safety.… reaches the layer named by --method (here pbf's k_g), and a parameter
    that layer does not have is an error before any run, not silently ignored."""
    from safetrack.campaigns.audit import AuditSettings, audit_scenario

    settings = AuditSettings(runs=1, method="pbf", overrides=(("safety.k_g", 5.0),))
    assert audit_scenario(settings).safety.params == {"k_g": 5.0}
    assert audit_scenario(settings).safety.method == "pbf"
    code = main(
        [
            "audit",
            "--runs",
            "1",
            "--method",
            "unguarded",
            "--set",
            "safety.k_g=5",
            "--out",
            str(tmp_path / "a"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "safety.k_g: unknown key for safety layer 'unguarded'" in err[0]


def _strict_json(text):
    import json

    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_every_json_written_is_valid_json(tmp_path, monkeypatch):
    """Non-finite numbers are written as null (JSON has no Infinity or NaN)."""
    import numpy as np

    from safetrack.campaigns.audit import AuditSettings, run_audit
    from safetrack.io.output import write_summary

    write_summary(tmp_path / "s.json", {"a": float("inf"), "b": [np.nan, 1.0], "c": {"d": -np.inf}})
    assert _strict_json((tmp_path / "s.json").read_text()) == {
        "a": None,
        "b": [None, 1.0],
        "c": {"d": None},
    }
    # The audit's own files: a table holding ±inf (as an audit whose runs saw no obstacle
    # would) is written as valid JSON; json.dumps alone wrote "Infinity" there.
    import safetrack.campaigns.audit as audit

    real = audit.summarize

    def with_infinity(rows):
        table = real(rows)
        table["min_true_clearance"] = float("inf")
        return table

    monkeypatch.setattr(audit, "summarize", with_infinity)
    settings = AuditSettings(runs=1, kinds=("circles",), overrides=(("simulation.t_max", 1.0),))
    run_audit(settings, tmp_path / "a", jobs=1)
    assert _strict_json((tmp_path / "a" / "summary.json").read_text())["min_true_clearance"] is None
    for name in ("summary.json", "audit.json"):
        _strict_json((tmp_path / "a" / name).read_text())


@pytest.mark.parametrize("command", ["run", "audit", "bench", "barn"])
def test_out_naming_an_existing_file_is_refused_before_any_run(tmp_path, capsys, command):
    taken = tmp_path / "taken"
    taken.write_text("keep me")
    worlds = tmp_path / "worlds"
    worlds.mkdir()
    (worlds / "world_0.world").write_text(
        "<sdf><world><model name='unit_cylinder_0'><pose>-3 6 0 0 0 0</pose></model></world></sdf>"
    )
    args = {
        "run": ["run", "--out", str(taken)],
        "audit": ["audit", "--runs", "1", "--out", str(taken)],
        "bench": ["bench", "--runs", "1", "--out", str(taken)],
        "barn": ["barn", str(worlds), "--out", str(taken)],
    }[command]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is an existing file; give a folder" in err[0]
    assert taken.read_text() == "keep me"


def test_a_campaign_world_that_does_not_load_is_named_before_any_run(tmp_path, capsys):
    worlds = tmp_path / "worlds"
    worlds.mkdir()
    (worlds / "world_0.world").write_text("<sdf><world><model name='unit_cylinder_0'>")
    assert main(["barn", str(worlds), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "DIR: world_0.world does not load" in err[0]
    assert not (tmp_path / "o").exists()


def test_a_campaign_too_large_is_refused(tmp_path, capsys):
    assert main(["audit", "--runs", str(10**9), "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--runs: 1,000,000,000 runs are over the limit" in err[0]


def test_run_takes_set_overrides_and_refuses_bad_ones_as_audit_does(tmp_path, capsys):
    assert (
        main(
            [
                "run",
                "--set",
                "sensing.n_beams=90",
                "--set",
                "simulation.t_max=1.0",
                "--out",
                str(tmp_path / "a"),
                "--no-figure",
            ]
        )
        == 0
    )
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["steps"] == 101  # 1 s at 10 ms
    saved = np.load(tmp_path / "a" / "trajectory.npz")
    assert saved["scan_ranges"].shape[1] == 90
    capsys.readouterr()
    for bad, message in (
        ("sensing.n_beamz=90", "--set: sensing.n_beamz: unknown key"),
        ("sensing.n_beams=-3", "--set: sensing.n_beams: must be a whole number >= 1"),
        ("nonsense", "--set: must look like key.subkey=value"),
    ):
        assert main(["run", "--set", bad, "--out", str(tmp_path / "b")]) == 2
        run_err = capsys.readouterr().err.strip().splitlines()
        assert len(run_err) == 1 and message in run_err[0]
        assert main(["audit", "--set", bad, "--runs", "1", "--out", str(tmp_path / "c")]) == 2
        audit_err = capsys.readouterr().err.strip().splitlines()
        assert audit_err == run_err  # the same line from both
