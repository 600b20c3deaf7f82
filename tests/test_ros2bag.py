"""The ROS 2 bag: written with rosbags, read back with a different reader (mcap-ros2-support's
decoder, which knows only the definitions the bag carries)."""

import json
import math

import numpy as np
import pytest

from safetrack.cli import main
from safetrack.config import build, load_builtin
from safetrack.simulator import simulate

pytest.importorskip("rosbags", reason="the ros2 extra (rosbags) is not installed")
ros2_reader = pytest.importorskip(
    "mcap_ros2.reader", reason="mcap-ros2-support (a second reader) is not installed"
)

from safetrack.io.ros2bag import write_rosbag2  # noqa: E402


def _read(folder) -> dict[str, list]:
    (mcap_file,) = folder.glob("*.mcap")
    out: dict[str, list] = {}
    for m in ros2_reader.read_ros2_messages(str(mcap_file)):
        out.setdefault(m.channel.topic, []).append(m)
    return out


def _short(name: str, t_max: float = 2.0, **robot):
    scenario = load_builtin(name)
    simulation = scenario.simulation.model_copy(update={"t_max": t_max})
    return build(scenario.model_copy(update={"simulation": simulation}))


def test_a_run_as_a_ros2_bag_read_back_by_another_reader(tmp_path):
    loop, x0 = _short("fig4")
    result = simulate(loop, x0)
    counts = write_rosbag2(tmp_path / "run.mcap", result)
    folder = tmp_path / "run"
    assert (folder / "metadata.yaml").exists()
    msgs = _read(folder)
    assert {k: len(v) for k, v in msgs.items()} == counts
    steps = result.steps
    assert len(msgs["/tf"]) == len(msgs["/odom"]) == len(msgs["/safety"]) == steps
    assert len(msgs["/cmd_accel"]) == steps - 1 and len(msgs["/tf_static"]) == 1
    assert len(msgs["/scan"]) == len(result.arrays["scan_step"])
    types = {topic: ms[0].schema.name for topic, ms in msgs.items()}
    assert types["/scan"] == "sensor_msgs/msg/LaserScan"
    assert types["/odom"] == "nav_msgs/msg/Odometry"
    assert types["/tf"] == types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert types["/map"] == "nav_msgs/msg/OccupancyGrid"
    assert types["/plan"] == "nav_msgs/msg/Path"
    assert types["/safety"] == "safetrack_msgs/msg/Safety"
    tr = result.trajectory
    # odom -> base_link is the robot's pose; stamps are simulated time.
    k = steps // 2
    tf = msgs["/tf"][k].ros_msg.transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "base_link")
    assert tf.transform.translation.x == pytest.approx(tr["y"][k, 0])
    assert tf.transform.translation.y == pytest.approx(tr["y"][k, 1])
    assert 2 * math.atan2(tf.transform.rotation.z, tf.transform.rotation.w) == pytest.approx(
        tr["y"][k, 2]
    )
    assert msgs["/tf"][k].log_time_ns == round(tr["t"][k] * 1e9)
    # The safety series sample for sample.
    delta = [m.ros_msg.delta_e for m in msgs["/safety"]]
    np.testing.assert_allclose(delta, tr["delta_e"])
    # A scan: its ranges, and angles in the laser frame (the world angle less the yaw).
    scan = msgs["/scan"][3].ros_msg
    arrays = result.arrays
    n = int(arrays["scan_n_beams"][3])
    np.testing.assert_allclose(scan.ranges, arrays["scan_ranges"][3][:n].astype(np.float32))
    yaw = tr["y"][int(arrays["scan_step"][3]), 2]
    assert scan.angle_min == pytest.approx(float(arrays["scan_angle_min"][3]) - yaw, abs=1e-6)
    assert scan.header.frame_id == "laser"
    # The map: occupied cells 100, unknown -1, in ROS's row-major order.
    grid = msgs["/map"][0].ros_msg
    state = arrays["map_state"]
    assert (grid.info.width, grid.info.height) == state.shape
    data = np.asarray(grid.data).reshape(grid.info.height, grid.info.width)
    assert np.array_equal(data == 100, (state == 1).T)


def test_the_diffdrive_bag_has_cmd_vel_at_the_axle(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "run",
            "--robot",
            "diffdrive",
            "--out",
            str(out),
            "--no-figure",
            "--record",
            str(tmp_path / "dd"),
            "--record-format",
            "ros2",
        ]
    )
    assert code == 0
    assert "ROS 2 bag" in capsys.readouterr().out
    msgs = _read(tmp_path / "dd")
    saved = np.load(out / "trajectory.npz")
    x, y = saved["x"], saved["y"]
    k = len(x) // 2
    theta = x[k, 4]
    tf = msgs["/tf"][k].ros_msg.transforms[0].transform.translation
    ell = math.hypot(y[k, 0] - tf.x, y[k, 1] - tf.y)
    assert ell > 0.05  # base_link at the axle, behind the output point
    assert tf.x == pytest.approx(y[k, 0] - ell * math.cos(theta))
    twist = msgs["/cmd_vel"][k].ros_msg
    forward = x[k + 1, 1] * math.cos(x[k + 1, 4]) + x[k + 1, 3] * math.sin(x[k + 1, 4])
    assert twist.linear.x == pytest.approx(forward)


def test_a_folder_that_is_not_a_bag_is_refused_before_the_run(tmp_path, capsys):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("keep")
    code = main(
        [
            "run",
            "--out",
            str(tmp_path / "o"),
            "--record",
            str(tmp_path / "busy"),
            "--record-format",
            "ros2",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a ROS 2 bag" in err[0]
    assert not (tmp_path / "o" / "summary.json").exists()


def _wall_run(tmp_path, method: str, storage: str = "mcap"):
    """A path straight into a wall 6 m ahead, recorded as a ROS 2 bag with every scan."""
    from safetrack.config import parse_scenario

    data = {
        "robot": {"footprint_radius": 0.2, "max_speed": 2.0, "max_acceleration": 4.0},
        "safety": {"method": method},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 8.0},
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]],
        "simulation": {"t_max": 5.0, "scan_record_period": 0.01},
    }
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    from safetrack.io.replay import limits_of_loop

    write_rosbag2(tmp_path / method, result, limits=limits_of_loop(loop), storage=storage)
    return result


def test_replay_certifies_the_moving_governor_and_stops_the_unguarded(tmp_path, capsys):
    safe = _wall_run(tmp_path, "moving-governor")
    assert safe.summary()["collisions"] == 0
    assert main(["replay", str(tmp_path / "moving-governor"), "--out", str(tmp_path / "r1")]) == 0
    report = json.loads((tmp_path / "r1" / "replay.json").read_text())
    assert report["uncertified_moments"] == [] and report["checked"] == safe.steps
    assert report["limits"]["deceleration"] == 3.0  # kept in the bag by the run
    assert (tmp_path / "r1" / "replay.png").exists()
    unsafe = _wall_run(tmp_path, "unguarded")
    hit = unsafe.trajectory["t"][np.argmax(unsafe.trajectory["true_clearance"] < 0)]
    assert unsafe.summary()["collisions"] > 0
    assert main(["replay", str(tmp_path / "unguarded"), "--out", str(tmp_path / "r2")]) == 0
    moments = json.loads((tmp_path / "r2" / "replay.json").read_text())["uncertified_moments"]
    assert moments and moments[0]["least_slack"] < 0
    # Where a moving governor would have started braking: before the wall, at speed, at
    # least the braking distance v²/(2·3 m/s²) before the contact, which at v takes v/6 s.
    first, speed = moments[0]["start"], moments[0]["speed"]
    assert speed > 1.0 and first <= hit - speed / 6.0
    assert "uncertified moment(s)" in capsys.readouterr().out


def test_replay_refuses_a_bag_without_its_topics(tmp_path, capsys):
    loop, x0 = _short("fig4", t_max=0.5)
    write_rosbag2(tmp_path / "b", simulate(loop, x0))
    assert (
        main(
            ["replay", str(tmp_path / "b"), "--scan-topic", "/laser", "--out", str(tmp_path / "r")]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no topic /laser" in err[0]
    assert main(["replay", str(tmp_path / "nothing"), "--out", str(tmp_path / "r")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_replay_and_record_format_refuse_bad_input_in_one_line(tmp_path, capsys):
    loop, x0 = _short("fig4", t_max=0.3)
    write_rosbag2(tmp_path / "b", simulate(loop, x0))
    (tmp_path / "lim.yaml").write_text("robot: {max_sped: 2}\n")
    cases = [
        (["replay", str(tmp_path / "b"), "--max-speed", "-1"], "--max-speed: must be > 0"),
        (
            ["replay", str(tmp_path / "b"), "--limits", str(tmp_path / "lim.yaml")],
            "--limits: robot.max_sped is not a replay setting",
        ),
        (["run", "--record-format", "ros2"], "--record-format: ros2 needs --record FILE"),
    ]
    for argv, message in cases:
        assert main([*argv, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err


def test_replay_reads_a_sqlite3_bag_too(tmp_path):
    safe = _wall_run(tmp_path, "moving-governor", storage="sqlite3")
    assert list((tmp_path / "moving-governor").glob("*.db3"))
    assert (
        main(
            [
                "replay",
                str(tmp_path / "moving-governor"),
                "--out",
                str(tmp_path / "r"),
                "--no-figure",
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "r" / "replay.json").read_text())
    assert report["uncertified_moments"] == [] and report["checked"] == safe.steps
