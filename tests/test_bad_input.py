"""Every bad input ends in a specific library exception and, from the CLI, exit code 2 with one
line naming the field and the problem — never a traceback."""

import copy
import dataclasses

import pytest
import yaml
from conftest import SHARED

from safetrack.cli import main
from safetrack.config import build, load_scenario, parse_scenario
from safetrack.errors import (
    AssumptionViolatedError,
    DesignError,
    MapFormatError,
    ScenarioError,
)

OMNI = {
    "world": {"circles": [{"center": [4.0, 1.0], "radius": 0.6}]},
    "start": [0.0, 0.0, 0.0],
    "path": [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]],
}
LTI = {
    "robot": {
        "model": "lti",
        "A": [[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]],
        "B": [[0, 0], [1, 0], [0, 0], [0, 1]],
        "C": [[1, 0, 0, 0], [0, 0, 1, 0]],
    },
    "controller": {"K": "lqr", "P": "lyapunov"},
    "world": {"circles": [{"center": [4.0, 1.0], "radius": 0.6}]},
    "start": [0.0, 0.0],
    "path": [[0.0, 0.0], [6.0, 0.0]],
}


def _merge(base, patch):
    out = copy.deepcopy(base)
    for key, value in patch.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


#: OMNI planning its own path on the occupancy grid (the mapping section is used).
ASTAR = _merge(OMNI, {"planner": {"type": "astar"}, "path": None, "goal": [6.0, 0.0, 0.0]})
BOUNDS_FIX = "[xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax"


def _lti_matrix(name, value):
    return {"robot": {name: value}}


CASES = [
    # (id, base, patch or raw text, exception class, message fragment)
    ("malformed-yaml", None, "start: [0, 0\n", ScenarioError, "malformed YAML at line"),
    ("unknown-key", OMNI, {"speed": 3}, ScenarioError, "speed: unknown key"),
    (
        "wrong-type",
        OMNI,
        {"safety": {"l": "big"}},
        ScenarioError,
        "safety.l: Input should be a valid number",
    ),
    (
        "nan-in-A",
        LTI,
        _lti_matrix("A", [[0, 1, 0, 0], [0, ".nan", 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]]),
        ScenarioError,
        "robot.A: has NaN or infinite entries",
    ),
    (
        "inf-in-B",
        LTI,
        _lti_matrix("B", [[0, 0], [".inf", 0], [0, 0], [0, 1]]),
        ScenarioError,
        "robot.B: has NaN or infinite entries",
    ),
    (
        "nan-in-C",
        LTI,
        _lti_matrix("C", [[".nan", 0, 0, 0], [0, 0, 1, 0]]),
        ScenarioError,
        "robot.C: has NaN or infinite entries",
    ),
    (
        "nan-in-K",
        LTI,
        {"controller": {"K": [[".nan", 0, 0, 0], [0, 0, -1, -1]]}},
        ScenarioError,
        "controller.K: has NaN or infinite entries",
    ),
    (
        "inf-in-P",
        OMNI,
        {"controller": {"P": [[".inf"] * 6] * 6}},
        ScenarioError,
        "controller.P: has NaN or infinite entries",
    ),
    (
        "mismatched-shapes",
        LTI,
        _lti_matrix("B", [[0, 0], [1, 0], [0, 1]]),
        ScenarioError,
        "robot.B: has shape (3, 2), expected (4, *)",
    ),
    (
        "assumption-1",
        LTI,
        _lti_matrix("C", [[0, 1, 0, 0], [0, 0, 0, 1]]),
        AssumptionViolatedError,
        "Assumption 1 fails: rank",
    ),
    (
        "k-not-stabilising",
        OMNI,
        {"controller": {"K": [[1, 1, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0], [0, 0, 0, 0, 1, 1]]}},
        DesignError,
        "controller.K: A + BK is not Hurwitz",
    ),
    (
        "p-not-pd",
        OMNI,
        {"controller": {"P": [[-1 if i == j else 0 for j in range(6)] for i in range(6)]}},
        DesignError,
        "controller.P: must be positive definite",
    ),
    ("l-le-1", OMNI, {"safety": {"l": 1.0}}, ScenarioError, "safety.l: must be > 1"),
    (
        "inf-start",
        OMNI,
        {"start": [float("inf"), 0.0, 0.0], "path": [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]]},
        ScenarioError,
        "start.0: Input should be a finite number (got inf)",
    ),
    (
        "nan-goal-tolerance",
        OMNI,
        {"simulation": {"goal_tolerance": float("nan")}},
        ScenarioError,
        "simulation.goal_tolerance: Input should be a finite number",
    ),
    (
        "nan-path-point",
        OMNI,
        {"path": [[0.0, 0.0, 0.0], [float("nan"), 0.0, 0.0]]},
        ScenarioError,
        "path.1.0: Input should be a finite number",
    ),
    (
        "inf-inflation",
        OMNI,
        {"mapping": {"inflation": float("inf")}},
        ScenarioError,
        "mapping.inflation: Input should be a finite number",
    ),
    (
        "bool-n-beams",
        OMNI,
        {"sensing": {"type": "lidar", "n_beams": True}},
        ScenarioError,
        "sensing.n_beams: a boolean where a number is meant; write the number (got True)",
    ),
    (
        "bool-layer-parameter",
        OMNI,
        {"safety": {"k_g": True}},
        ScenarioError,
        "safety.k_g: a boolean where a number is meant",
    ),
    (
        "negative-seed",
        OMNI,
        {"sensing": {"type": "lidar", "seed": -1}},
        ScenarioError,
        "sensing.seed: Input should be greater than or equal to 0 (got -1)",
    ),
    (
        "internal-key",
        OMNI,
        {"base_dir": "/etc"},
        ScenarioError,
        "base_dir: unknown key; it is set by safetrack; remove it",
    ),
    (
        "path-ignored-by-astar",
        OMNI,
        {"planner": {"type": "astar"}, "goal": [6.0, 0.0, 0.0]},
        ScenarioError,
        "path: is ignored by planner type 'astar', which plans its own",
    ),
    (
        "sdp-half",
        OMNI,
        {"controller": {"K": "sdp", "P": "paper"}},
        ScenarioError,
        "controller.P: 'sdp' designs K and P together",
    ),
    (
        "moving-no-limits",
        OMNI,
        {"safety": {"method": "moving-governor"}},
        ScenarioError,
        "safety.max_speed: the moving governor needs a finite top speed",
    ),
    (
        "robot-speed-limit",
        OMNI,
        {"robot": {"max_speed": -1.0}},
        ScenarioError,
        "robot.max_speed: must be > 0",
    ),
    ("kg-le-0", OMNI, {"safety": {"k_g": -2.0}}, ScenarioError, "safety.k_g: must be > 0"),
    (
        "unknown-layer",
        OMNI,
        {"safety": {"method": "magic"}},
        ScenarioError,
        "safety.method: unknown safety layer 'magic'; choose from pbf, moving-governor, "
        "unguarded, cbf-qp, nmpc",
    ),
    (
        "unknown-layer-parameter",
        OMNI,
        {"safety": {"method": "cbf-qp", "l": 1.5}},
        ScenarioError,
        "safety.l: unknown key for safety layer 'cbf-qp'",
    ),
    (
        "old-governor-section",
        OMNI,
        {"governor": {"l": 1.001}},
        ScenarioError,
        "governor: unknown key; the governor's parameters are under safety:",
    ),
    (
        "beta-le-0",
        OMNI,
        {"sensing": {"sensing_range": 0.0}},
        ScenarioError,
        "sensing.sensing_range: must be > 0",
    ),
    (
        "start-in-collision",
        OMNI,
        {"start": [4.0, 1.2, 0.0], "path": [[4.0, 1.2, 0], [6, 0, 0]]},
        ScenarioError,
        "start: is in collision",
    ),
    (
        "goal-in-obstacle",
        OMNI,
        {"planner": {"type": "astar"}, "path": None, "goal": [4.0, 1.0, 0.0]},
        ScenarioError,
        "goal: is inside an obstacle",
    ),
    ("empty-path", OMNI, {"path": []}, ScenarioError, "path: must be a list of waypoints"),
    (
        "one-point-path",
        OMNI,
        {"path": [[0.0, 0.0, 0.0]]},
        ScenarioError,
        "path: needs at least 2 waypoints",
    ),
    (
        "map-missing",
        OMNI,
        {"world": {"file": "nowhere.world", "circles": []}},
        MapFormatError,
        "map file not found",
    ),
    (
        "map-unreadable",
        OMNI,
        {"world": {"file": "binary.world", "circles": []}},
        MapFormatError,
        "map file is not UTF-8 text (byte 0xff at offset 0); save it as UTF-8 text",
    ),
    (
        "map-corrupt",
        OMNI,
        {"world": {"file": "corrupt.world", "circles": []}},
        MapFormatError,
        "corrupt SDF/XML",
    ),
    (
        "zero-beams",
        OMNI,
        {"sensing": {"type": "lidar", "n_beams": 0}},
        ScenarioError,
        "sensing.n_beams: must be a whole number >= 1",
    ),
    (
        "dt-le-0",
        OMNI,
        {"simulation": {"dt": -0.01}},
        ScenarioError,
        "simulation.dt: control period must be > 0",
    ),
    (
        "resolution-0",
        ASTAR,
        {"mapping": {"resolution": 0}},
        ScenarioError,
        "mapping.resolution: must be a finite number > 0 (got 0.0); give the cell size in "
        "metres, e.g. 0.5",
    ),
    (
        "inflation-negative",
        ASTAR,
        {"mapping": {"inflation": -0.1}},
        ScenarioError,
        "mapping.inflation: must be a finite number >= 0 (got -0.1); give the radius in metres, "
        "e.g. 0.5 (0 for none)",
    ),
    (
        "mapping-bounds-inverted",
        ASTAR,
        {"mapping": {"bounds": [10.0, -5.0, 0.0, 5.0]}},
        ScenarioError,
        f"mapping.bounds: xmax must be > xmin (got [10.0, -5.0, 0.0, 5.0]); {BOUNDS_FIX}",
    ),
    (
        "mapping-bounds-zero-size",
        ASTAR,
        {"mapping": {"bounds": [-1.0, 2.0, 8.0, 2.0]}},
        ScenarioError,
        f"mapping.bounds: ymax must be > ymin (got [-1.0, 2.0, 8.0, 2.0]); {BOUNDS_FIX}",
    ),
    (
        "world-bounds-inverted",
        OMNI,
        {"world": {"bounds": [-1.0, 5.0, 8.0, -5.0]}},
        ScenarioError,
        f"world.bounds: ymax must be > ymin (got [-1.0, 5.0, 8.0, -5.0]); {BOUNDS_FIX}",
    ),
]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"start: [0, 0, 0]\nname: caf\xe9\n", "is not UTF-8 text (byte 0xe9 at offset 26)"),
        (b"\x00\x01\xff binary", "is not UTF-8 text (byte 0xff"),
        (
            b"a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
            + b"".join(
                f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 10)}]\n".encode()
                for i in range(8)
            ),
            "YAML expands to over 1,000,000 values (aliases)",
        ),
        (b"[" * 3000 + b"]" * 3000, "YAML nested more than 64 levels deep"),
        (b"start: " + b"[" * 100 + b"0" + b"]" * 100, "YAML nested more than 64 levels deep"),
        (b"a: &a [*a]\n", "YAML refers to itself"),
    ],
    ids=["latin-1", "binary", "alias-bomb", "deep-nesting", "nesting", "recursive-alias"],
)
def test_hostile_files_are_refused_in_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "s.yaml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError, match=None) as info:
        load_scenario(path)
    assert message in str(info.value)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def _scenario_file(tmp_path, base, patch):
    (tmp_path / "corrupt.world").write_text("<sdf><model name='unit_cylinder_0'><pose>1 2")
    (tmp_path / "binary.world").write_bytes(b"\xff\xfe\x00\x9c not text")
    path = tmp_path / "s.yaml"
    if base is None:
        path.write_text(patch)
    else:
        text = yaml.safe_dump(_merge(base, patch))
        path.write_text(text.replace("'.nan'", ".nan").replace("'.inf'", ".inf"))
    return path


@pytest.mark.parametrize(
    ("base", "patch", "exc", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_library_raises_specific_exception(tmp_path, base, patch, exc, message):
    path = _scenario_file(tmp_path, base, patch)
    with pytest.raises(exc, match=None) as info:
        build(load_scenario(path))
    assert type(info.value) is exc
    assert message in str(info.value)


@pytest.mark.parametrize(
    ("base", "patch", "exc", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_cli_exits_2_with_one_line(tmp_path, capsys, base, patch, exc, message):
    path = _scenario_file(tmp_path, base, patch)
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--no-figure"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("safetrack: error: ")
    assert message in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing ran, nothing half-written


def test_cli_usage_errors_are_one_line(capsys):
    assert main(["audit", "--runs", "0"]) == 2
    assert "--runs: must be >= 1" in capsys.readouterr().err
    assert main(["audit", "--kinds", "lava"]) == 2
    assert "--kinds: unknown kind(s) ['lava']" in capsys.readouterr().err
    assert main(["run", "--scenario", "fig3", "--world", "x.world"]) == 2
    assert "give one of" in capsys.readouterr().err


def test_unknown_method_is_refused_before_anything_runs(tmp_path, capsys):
    for argv in (
        ["run", "--scenario", "fig3", "--method", "nope", "--out", str(tmp_path / "r")],
        ["audit", "--runs", "1", "--method", "nope", "--out", str(tmp_path / "a")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("safetrack: error: --method: unknown safety layer 'nope'")
        assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists() and not (tmp_path / "a").exists()


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"sensing": {"type": "lidar", "n_beams": 10**9}}, "sensing.n_beams: is over the limit"),
        ({"simulation": {"substeps": 10**7}}, "simulation.substeps: 1.2e+11 integrator steps"),
        ({"simulation": {"dt": 1e-9}}, "simulation.dt: a run of 1.2e+11 control periods"),
        ({"mapping": {"resolution": 1e-4}}, "mapping.resolution: mapping would need 2.3 TB"),
        ({"goal": [1e6, 0.0, 0.0]}, "mapping.resolution: mapping would need"),
        ({"mapping": {"inflation": 1e4}}, "mapping.inflation: an inflation disc of"),
        ({"mapping": {"resolution": 1e-320}}, "mapping.resolution: mapping would need"),
        ({"mapping": {"resolution": 1e-160}}, "mapping.resolution: mapping would need"),
        ({"mapping": {"inflation": 1e200}}, "mapping.inflation: an inflation disc of"),
    ],
    ids=[
        "beams",
        "substeps",
        "dt",
        "resolution",
        "far-goal",
        "inflation",
        "subnormal-resolution",
        "tiny-resolution",
        "huge-inflation",
    ],
)
def test_sizes_that_cannot_fit_are_refused_from_an_estimate(patch, message):
    """Refused before anything is allocated, with the estimate and the limit."""
    data = _merge(
        {
            "start": [0.0, 0.0, 0.0],
            "goal": [10.0, 0.0, 0.0],
            "planner": {"type": "astar"},
            "sensing": {"type": "lidar"},
        },
        patch,
    )
    with pytest.raises(ScenarioError) as info:
        build(parse_scenario(data, "s.yaml"))
    assert message in str(info.value)
    assert "limit" in str(info.value)


BOUNDS_FIX_3D = "[xmin, ymin, zmin, xmax, ymax, zmax] with xmin < xmax, ymin < ymax and zmin < zmax"


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        (
            {"mapping": {"bounds": [-2.0, -5.0, 5.0, 22.0, 5.0, 0.0]}},
            "mapping.bounds: zmax must be > zmin (got [-2.0, -5.0, 5.0, 22.0, 5.0, 0.0])",
        ),
        (
            {"world": {"bounds": [22.0, -5.0, 0.0, -2.0, 5.0, 5.0]}},
            "world.bounds: xmax must be > xmin (got [22.0, -5.0, 0.0, -2.0, 5.0, 5.0])",
        ),
    ],
    ids=["mapping", "world"],
)
def test_empty_3d_bounds_are_refused_at_build_time(patch, message):
    from safetrack.config import load_builtin

    data = load_builtin("forest3d").plain_data()
    with pytest.raises(ScenarioError) as info:
        build(parse_scenario(_merge(data, patch), "s.yaml"))
    assert type(info.value) is ScenarioError
    assert str(info.value) == f"s.yaml: {message}; {BOUNDS_FIX_3D}"


@pytest.mark.parametrize(
    ("command", "setting", "message"),
    [
        ("audit", "mapping.resolution=1e-9", "--set: mapping.resolution: mapping would need"),
        ("audit", "mapping.resolution=0", "--set: mapping.resolution: must be a finite number > 0"),
        ("audit", "mapping.bounds=[30, 0, 0, 16]", "--set: mapping.bounds: xmax must be > xmin"),
        ("audit", "sensing.n_beams=0", "--set: sensing.n_beams: must be a whole number >= 1"),
        ("bench", "mapping.resolution=1e-9", "--set: mapping.resolution: mapping would need"),
    ],
    ids=["audit-resolution", "audit-zero-resolution", "audit-bounds", "audit-beams", "bench"],
)
def test_campaign_refuses_a_bad_setting_before_any_run(tmp_path, capsys, command, setting, message):
    """A --set that makes the scenario invalid on every world is bad input: exit 2 and one
    line naming the key, not a campaign of "invalid start" rows."""
    out = tmp_path / "out"
    argv = [command, "--runs", "2", "--jobs", "1", "--set", setting, "--out", str(out)]
    if command == "bench":
        argv += ["--methods", "pbf,cbf-qp"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"safetrack: error: {message}")
    assert "Traceback" not in err
    assert not out.exists()  # nothing ran


def test_barn_refuses_a_bad_setting_before_any_run(tmp_path, capsys):
    (tmp_path / "world_0.world").write_text(
        "<sdf><model name='unit_cylinder_0'><pose>0 8 0 0 0 0</pose></model></sdf>"
    )
    out = tmp_path / "out"
    argv = ["barn", str(tmp_path), "--jobs", "1", "--set", "mapping.inflation=-1", "--out"]
    assert main([*argv, str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(
        "safetrack: error: --set: mapping.inflation: must be a finite number >= 0"
    )
    assert not out.exists()


def test_campaign_still_counts_a_world_that_fails(tmp_path):
    """Only what fails on every world is refused up front: a world that cannot be built is
    still one "invalid start" row of the campaign."""
    from safetrack.campaigns.audit import AuditSettings, run_audit

    broken = tmp_path / "world_9.world"
    broken.write_text("<sdf><model name='unit_cylinder_0'><pose>1 2")
    settings = AuditSettings(runs=1, kinds=("barn",), barn_worlds=(str(broken),))
    rows, table = run_audit(settings, tmp_path / "out", jobs=1)
    assert table["invalid_start"] == 1
    assert "corrupt SDF/XML" in rows[0]["error"]


def test_a_mover_on_the_diff_drives_body_at_the_start_is_named_by_its_world_file(tmp_path):
    """The diff-drive's body is checked as its covering discs (as the simulator checks it): on
    DynaBARN world 4 the nearest mover, at (10, −0.13), clears them (it was refused against the
    body's one bounding disc: 7 of the 15 shared worlds could not start). Moved onto the body,
    the campaign row's error names the world file and the mover (it read "--set: world_4.world:
    …", though no --set was given)."""
    import json
    import shutil

    from safetrack.campaigns.audit import AuditSettings, audit_run

    source = SHARED / "data/dynabarn"
    if not (source / "world_4.world").is_file():
        pytest.skip("../shared/data/dynabarn is not beside this checkout")
    settings = AuditSettings(
        runs=1, kinds=("barn",), barn_worlds=(str(source / "world_4.world"),), robot="diffdrive"
    )
    assert audit_run(0, settings)["outcome"] == "reached"
    shutil.copy(source / "world_4.world", tmp_path)
    data = json.loads((source / "trajectories.json").read_text())
    data["trajectories"]["easylibobs_64.so"]["waypoints"][0][1:] = [10.5, 0.0]
    (tmp_path / "trajectories.json").write_text(json.dumps(data))
    moved = dataclasses.replace(settings, barn_worlds=(str(tmp_path / "world_4.world"),))
    row = audit_run(0, moved)
    assert row["outcome"] == "invalid-start"
    assert row["error"].startswith("world_4.world: easylibobs_64: starts inside the robot at t = 0")
