"""The MCAP record: read back with the mcap reader, topics, message counts and time stamps."""

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml

from safetrack.cli import main
from safetrack.config import build, load_builtin
from safetrack.simulator import simulate

pytest.importorskip("foxglove", reason="the record extra (foxglove-sdk) is not installed")
mcap_reader = pytest.importorskip("mcap.reader", reason="the record extra (mcap) is not installed")

from safetrack.io.record import write_mcap  # noqa: E402

PER_SAMPLE = ("/tf", "/robot/pose", "/governor/pose", "/governor/local_goal", "/safety")


def _short_fig4(t_max: float = 3.0):
    scenario = load_builtin("fig4")
    simulation = scenario.simulation.model_copy(update={"t_max": t_max})
    return build(scenario.model_copy(update={"simulation": simulation}))


def _read(path: Path) -> dict[str, list]:
    messages: dict[str, list] = {}
    with path.open("rb") as fh:
        reader = mcap_reader.make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            messages.setdefault(channel.topic, []).append((schema, channel, message))
    return messages


def test_record_topics_counts_and_time_stamps(tmp_path):
    loop, x0 = _short_fig4()
    result = simulate(loop, x0)
    counts = write_mcap(tmp_path / "run.mcap", result, loop.world)
    messages = _read(tmp_path / "run.mcap")
    steps = result.steps
    expected = {topic: steps for topic in PER_SAMPLE}
    expected["/scan"] = len(result.arrays["scan_step"])
    expected["/plan"] = len(result.arrays["plan_times"])
    expected["/map"] = 1
    expected["/world"] = 1
    assert {topic: len(rows) for topic, rows in messages.items()} == expected == counts
    # 301 samples over 3 s: a scan kept every 0.1 s (31), a plan every 1 s (and more when the
    # path runs into new obstacles).
    assert steps == 301 and expected["/scan"] == 31 and expected["/plan"] >= 3
    # Well-known schemas, so Foxglove needs no plug-in.
    names = {topic: rows[0][0].name for topic, rows in messages.items()}
    assert names["/scan"] == "foxglove.LaserScan"
    assert names["/map"] == "foxglove.Grid"
    assert names["/tf"] == "foxglove.FrameTransform"
    assert names["/robot/pose"] == names["/governor/pose"] == "foxglove.PoseInFrame"
    assert names["/plan"] == "foxglove.PosesInFrame"
    assert names["/world"] == "foxglove.SceneUpdate"
    # Time stamps are simulated time in nanoseconds: sample k at k·dt.
    stamps = [m.log_time for _, _, m in messages["/robot/pose"]]
    np.testing.assert_array_equal(stamps, np.round(result.trajectory["t"] * 1e9).astype(int))
    scan_times = [m.log_time for _, _, m in messages["/scan"]]
    np.testing.assert_array_equal(scan_times, np.round(result.arrays["scan_stamp"] * 1e9))
    # The ΔE series is the trajectory's, sample for sample.
    rows = [json.loads(m.data) for _, _, m in messages["/safety"]]
    np.testing.assert_array_equal([r["delta_e"] for r in rows], result.trajectory["delta_e"])
    assert [r["status"] for r in rows] == result.trajectory["status"].tolist()


def test_record_is_bit_for_bit_repeatable(tmp_path):
    loop, x0 = _short_fig4(1.0)
    result = simulate(loop, x0)
    write_mcap(tmp_path / "a.mcap", result, loop.world)
    write_mcap(tmp_path / "b.mcap", result, loop.world)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_cli_record(tmp_path, capsys):
    scenario = load_builtin("fig4").model_dump(mode="json", exclude_none=True)
    scenario["simulation"]["t_max"] = 1.0
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scenario))
    out = tmp_path / "out"
    code = main(
        ["run", str(path), "--out", str(out), "--no-figure", "--record", str(out / "r.mcap")]
    )
    assert code == 0
    assert len(_read(out / "r.mcap")["/robot/pose"]) == 101
    assert "r.mcap (" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("run.txt", "--record: {p} does not end in .mcap; name the file e.g. run.mcap"),
        ("folder.mcap", "--record: {p} is a folder; give a file name, e.g. run.mcap"),
    ],
)
def test_cli_record_refused_before_the_run(tmp_path, capsys, name, message):
    target = tmp_path / name
    if name == "folder.mcap":
        target.mkdir()
    assert main(["run", "--out", str(tmp_path / "o"), "--record", str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"safetrack: error: {message.format(p=target)}"]
    assert not (tmp_path / "o").exists()


def test_record_of_a_3d_run_and_of_the_diffdrive(tmp_path):
    scenario = load_builtin("forest3d")
    short = scenario.model_copy(
        update={"simulation": scenario.simulation.model_copy(update={"t_max": 2.0})}
    )
    loop, x0 = build(short)
    result = simulate(loop, x0)
    counts = write_mcap(tmp_path / "f.mcap", result, loop.world)
    messages = _read(tmp_path / "f.mcap")
    assert counts["/robot/pose"] == result.steps and "/scan" not in counts
    assert messages["/map"][0][0].name == "foxglove.PointCloud"
    assert messages["/world"][0][0].name == "foxglove.SceneUpdate"
    assert counts["/world"] == 1 and counts["/plan"] >= 2


def test_record_of_a_moving_world_has_its_movers(tmp_path):
    from foxglove.messages import SceneUpdate

    from safetrack.config import parse_scenario

    data = {
        "name": "cart",
        "robot": {"model": "omni", "max_speed": 2.0, "max_acceleration": 4.0},
        "safety": {"method": "moving-governor"},
        "sensing": {
            "type": "lidar",
            "n_beams": 360,
            "gap_margin": True,
            "trusted_range": 4.0,
            "min_corner_deg": 90.0,
            "min_obstacle_width": 0.3,
        },
        "world": {
            "bounds": [-6, -5, 8, 5],
            "movers": [{"radius": 0.5, "velocity": [0.0, 1.0], "start": [2.0, -3.0]}],
        },
        "path": [[-3.0, 0.0, 0.0], [5.0, 0.0, 0.0]],
        "start": [-3.0, 0.0, 0.0],
        "simulation": {"t_max": 1.0},
    }
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    write_mcap(tmp_path / "run.mcap", result, loop.world)
    rows = _read(tmp_path / "run.mcap")["/movers"]
    assert len(rows) == 21  # 101 samples, one message every 0.05 s
    assert rows[0][0].name == SceneUpdate.get_schema().name
    # Protobuf stores the position's doubles little-endian: the cart at (2, -3) at t = 0, and
    # 1 m further along +y at t = 1 s.
    first, last = rows[0][2].data, rows[-1][2].data
    assert struct.pack("<d", 2.0) in first and struct.pack("<d", -3.0) in first
    assert struct.pack("<d", -2.0) in last and struct.pack("<d", -3.0) not in last
