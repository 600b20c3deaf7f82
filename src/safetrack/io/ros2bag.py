"""A run as a ROS 2 bag (rosbag2: MCAP storage, CDR serialisation), with the message types ROS
users know; ``ros2 bag play`` plays it. At the file edge, like :mod:`safetrack.io.record` (the
Foxglove MCAP, still the default of ``--record``). Written with ``rosbags`` (extra ``ros2``).

Frames: ``map`` → ``odom`` (identity: the simulator's pose is exact, or the estimate's error
is in the recorded ``pose_estimate``) → ``base_link`` (the omni robot's centre, the
differential drive's axle centre) → ``laser`` (identity: the lidar sits at the output point,
which is the omni robot's centre; for the differential drive the scans are placed at their own
recorded origin, ``laser`` then being offset along the heading by the look-ahead ℓ).

Topics (time stamps: simulated time, nanoseconds from t = 0):

* ``/tf`` tf2_msgs/msg/TFMessage: odom → base_link at every sample; ``/tf_static``: map → odom
  and base_link → laser, once;
* ``/odom`` nav_msgs/msg/Odometry at every sample (twist in ``base_link``);
* ``/cmd_vel`` geometry_msgs/msg/Twist (differential drive): the forward speed and yaw rate the
  period's input drives the robot to; ``/cmd_accel`` geometry_msgs/msg/AccelStamped (omni
  robot): the period's mean planar acceleration, in ``odom``;
* ``/scan`` sensor_msgs/msg/LaserScan (frame ``laser``): the recorded scans
  (``simulation.scan_record_period``), no return +inf and invalid NaN (REP 117);
* ``/map`` nav_msgs/msg/OccupancyGrid at the end (-1 unknown, 0 free, 100 occupied);
* ``/plan`` nav_msgs/msg/Path: each path the planner gave, at its time;
* ``/safety`` safetrack_msgs/msg/Safety (definition :data:`SAFETY_MSG`, carried in the bag):
  the layer's slack ΔE / chain slack, the certified distance d̂, V, the error or safe-zone
  radius, the true clearance and the status, at every sample.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from safetrack.errors import SafetrackError
from safetrack.plant.diffdrive import HEADING
from safetrack.simulator import SimulationResult

#: The safety series' message definition (ROS 2 .msg syntax).
SAFETY_MSG = """\
# safetrack's safety series at one sample (docs/usage.md, "Outputs").
std_msgs/Header header
float64 delta_e          # the layer's slack: b(x; g) (pbf), the chain slack [m] (moving governor)
float64 distance         # the certified distance d_hat at the governor [m]
float64 lyapunov         # V of the error
float64 radius           # the local safe zone radius (pbf) or the error bound c_p sqrt(V) [m]
float64 true_clearance   # the least true clearance over the period [m]
uint8 status             # 0 tracking, 1 holding, 2 goal reached, 3 blocked, 4 evading
"""
SAFETY_TYPE = "safetrack_msgs/msg/Safety"
#: The bag metadata's custom_data key of the limits a run was certified with (JSON).
LIMITS_KEY = "safetrack.replay_limits"


def require_rosbags() -> Any:
    """The rosbags package, or a clear error naming the extra."""
    try:
        import rosbags.rosbag2
        import rosbags.typesys
    except ImportError:
        raise SafetrackError(
            "--record-format ros2: needs the optional extra 'ros2' (pip install 'safetrack[ros2]')"
        ) from None
    return rosbags


def typestore() -> Any:
    """ROS 2 Humble's message types and safetrack's Safety message."""
    require_rosbags()
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(SAFETY_MSG, SAFETY_TYPE))
    return store


def bag_folder(path: str | Path) -> Path:
    """A rosbag2 is a folder: ``run.mcap`` names the folder ``run`` (its file ``run.mcap``)."""
    p = Path(path)
    return p.with_suffix("") if p.suffix.lower() == ".mcap" else p


def write_rosbag2(
    path: str | Path,
    result: SimulationResult,
    robot: str = "omni",
    lookahead: float = 0.0,
    limits: dict[str, Any] | None = None,
    storage: str = "mcap",
) -> dict[str, int]:
    """Write ``result`` as a rosbag2 folder at :func:`bag_folder` (replaced if it exists);
    ``robot`` "omni" or "diffdrive" (then ``lookahead`` ℓ places base_link at the axle).
    ``limits``: the robot's limits and the estimate's settings the run was certified with,
    kept in the bag's metadata (``custom_data`` key :data:`LIMITS_KEY`, JSON) so that
    ``safetrack replay`` checks it as it ran. Returns the message count per topic. Written to
    a temporary folder first: a failure leaves no half bag. ``storage``: "mcap" (default) or
    "sqlite3" (rosbag2's older storage)."""
    import shutil
    import tempfile

    require_rosbags()
    folder = bag_folder(path)
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".bag-", dir=folder.parent))
    tmp = staging / folder.name
    try:
        counts = _write(tmp, result, robot, lookahead, limits, storage)
        if folder.exists():
            shutil.rmtree(folder)
        tmp.rename(folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return counts


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _write(
    folder: Path,
    result: SimulationResult,
    robot: str,
    lookahead: float,
    limits: dict[str, Any] | None,
    storage: str = "mcap",
) -> dict[str, int]:
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vector3, Quaternion = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Point, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Pose"]
    Transform, TransformStamped = (
        T["geometry_msgs/msg/Transform"],
        T["geometry_msgs/msg/TransformStamped"],
    )
    Twist = T["geometry_msgs/msg/Twist"]
    counts: dict[str, int] = {}
    covariance = np.zeros(36)

    def header(t: float, frame: str) -> Any:
        ns = _ns(t)
        return Header(
            stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame
        )

    def quaternion(yaw: float) -> Any:
        return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))

    def transform(t: float, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
        return TransformStamped(
            header=header(t, parent),
            child_frame_id=child,
            transform=Transform(translation=Vector3(x=x, y=y, z=0.0), rotation=quaternion(yaw)),
        )

    tr, arrays = result.trajectory, result.arrays
    t_all, x_all, y_all = tr["t"], tr["x"], tr["y"]
    n = len(t_all)
    base, yaws, forward, turn = _base_link(x_all, y_all, robot, lookahead)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(folder, version=8, storage_plugin=plugin) as writer:
        if limits is not None:
            writer.set_custom_data(LIMITS_KEY, json.dumps(limits))
        connections: dict[str, Any] = {}

        def log(topic: str, msgtype: str, message: Any, t: float) -> None:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], _ns(t), store.serialize_cdr(message, msgtype))
            counts[topic] = counts.get(topic, 0) + 1

        tf_type = "tf2_msgs/msg/TFMessage"
        laser_offset = lookahead if robot == "diffdrive" else 0.0
        log(
            "/tf_static",
            tf_type,
            T[tf_type](
                transforms=[
                    transform(0.0, "map", "odom", 0.0, 0.0, 0.0),
                    transform(0.0, "base_link", "laser", laser_offset, 0.0, 0.0),
                ]
            ),
            0.0,
        )
        dt = float(t_all[1] - t_all[0]) if n > 1 else 0.0
        for i in range(n):
            t = float(t_all[i])
            bx, by, yaw = float(base[i, 0]), float(base[i, 1]), float(yaws[i])
            log(
                "/tf",
                tf_type,
                T[tf_type](transforms=[transform(t, "odom", "base_link", bx, by, yaw)]),
                t,
            )
            pose = Pose(position=Point(x=bx, y=by, z=0.0), orientation=quaternion(yaw))
            vx, vy, w = _body_twist(x_all[i], robot, yaw, forward[i], turn[i])
            log(
                "/odom",
                "nav_msgs/msg/Odometry",
                T["nav_msgs/msg/Odometry"](
                    header=header(t, "odom"),
                    child_frame_id="base_link",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](
                        pose=pose, covariance=covariance
                    ),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=Twist(
                            linear=Vector3(x=vx, y=vy, z=0.0), angular=Vector3(x=0.0, y=0.0, z=w)
                        ),
                        covariance=covariance,
                    ),
                ),
                t,
            )
            if i + 1 < n and dt > 0:
                if robot == "diffdrive":
                    log(
                        "/cmd_vel",
                        "geometry_msgs/msg/Twist",
                        Twist(
                            linear=Vector3(x=float(forward[i + 1]), y=0.0, z=0.0),
                            angular=Vector3(x=0.0, y=0.0, z=float(turn[i + 1])),
                        ),
                        t,
                    )
                else:
                    ax = float(x_all[i + 1, 1] - x_all[i, 1]) / dt
                    ay = float(x_all[i + 1, 3] - x_all[i, 3]) / dt
                    log(
                        "/cmd_accel",
                        "geometry_msgs/msg/AccelStamped",
                        T["geometry_msgs/msg/AccelStamped"](
                            header=header(t, "odom"),
                            accel=T["geometry_msgs/msg/Accel"](
                                linear=Vector3(x=ax, y=ay, z=0.0),
                                angular=Vector3(x=0.0, y=0.0, z=0.0),
                            ),
                        ),
                        t,
                    )
            values = {}
            for key in ("delta_e", "distance", "lyapunov", "radius", "true_clearance"):
                v = float(tr[key][i])
                values[key] = v if math.isfinite(v) else math.nan
            log(
                "/safety",
                SAFETY_TYPE,
                T[SAFETY_TYPE](header=header(t, "map"), status=int(tr["status"][i]), **values),
                t,
            )
        if "scan_step" in arrays:
            for k in range(len(arrays["scan_step"])):
                t = float(arrays["scan_stamp"][k])
                beams = int(arrays["scan_n_beams"][k])
                step = int(arrays["scan_step"][k])
                # The scan's angles are world angles from its pose; in the laser frame they
                # start that much less the robot's yaw at the scan's sample.
                start = float(arrays["scan_angle_min"][k]) + float(arrays["scan_pose"][k][2])
                start -= float(yaws[min(step, n - 1)])
                inc = float(arrays["scan_angle_increment"][k])
                ranges = np.asarray(arrays["scan_ranges"][k][:beams], dtype=np.float32)
                log(
                    "/scan",
                    "sensor_msgs/msg/LaserScan",
                    T["sensor_msgs/msg/LaserScan"](
                        header=header(t, "laser"),
                        angle_min=start,
                        angle_max=start + (beams - 1) * inc,
                        angle_increment=inc,
                        time_increment=0.0,
                        scan_time=0.0,
                        range_min=float(arrays["scan_range_min"][k]),
                        range_max=float(arrays["scan_range_max"][k]),
                        ranges=ranges,
                        intensities=np.zeros(0, dtype=np.float32),
                    ),
                    t,
                )
        if "plan_times" in arrays and len(arrays["plan_times"]):
            starts = [*arrays["plan_starts"], len(arrays["plan_points"])]
            for k, t in enumerate(arrays["plan_times"]):
                points = arrays["plan_points"][starts[k] : starts[k + 1]]
                poses = [
                    T["geometry_msgs/msg/PoseStamped"](
                        header=header(float(t), "map"),
                        pose=Pose(
                            position=Point(x=float(p[0]), y=float(p[1]), z=0.0),
                            orientation=quaternion(0.0),
                        ),
                    )
                    for p in points
                ]
                log(
                    "/plan",
                    "nav_msgs/msg/Path",
                    T["nav_msgs/msg/Path"](header=header(float(t), "map"), poses=poses),
                    float(t),
                )
        if "map_state" in arrays and n:
            log(
                "/map",
                "nav_msgs/msg/OccupancyGrid",
                _grid(T, arrays, header(float(t_all[-1]), "map")),
                float(t_all[-1]),
            )
    return counts


def _base_link(
    x: np.ndarray, y: np.ndarray, robot: str, lookahead: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """base_link's position and yaw at every sample, and the differential drive's forward
    speed and yaw rate (zeros for the omni robot)."""
    n = len(x)
    if robot == "diffdrive":
        theta = x[:, HEADING]
        h = np.column_stack([np.cos(theta), np.sin(theta)])
        normal = np.column_stack([-h[:, 1], h[:, 0]])
        velocity = x[:, [1, 3]]
        forward = np.sum(velocity * h, axis=1)
        turn = np.sum(velocity * normal, axis=1) / lookahead
        return y[:, :2] - lookahead * h, theta, forward, turn
    yaw = y[:, 2] if y.shape[1] > 2 else np.zeros(n)
    return y[:, :2], yaw, np.zeros(n), np.zeros(n)


def _body_twist(
    x: np.ndarray, robot: str, yaw: float, forward: float, turn: float
) -> tuple[float, float, float]:
    """(vx, vy, ω) in base_link."""
    if robot == "diffdrive":
        return float(forward), 0.0, float(turn)
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = float(x[1]), float(x[3])
    w = float(x[5]) if x.shape[0] > 5 else 0.0
    return c * vx + s * vy, -s * vx + c * vy, w


def _grid(T: Any, arrays: dict[str, np.ndarray], head: Any) -> Any:
    """The occupancy grid as nav_msgs/OccupancyGrid (row-major from the origin, x fastest)."""
    state = np.asarray(arrays["map_state"])
    x0, y0 = (float(v) for v in arrays["map_origin"])
    res = float(arrays["map_resolution"])
    data = np.where(state == 1, 100, np.where(state == 0, 0, -1)).astype(np.int8)
    return T["nav_msgs/msg/OccupancyGrid"](
        header=head,
        info=T["nav_msgs/msg/MapMetaData"](
            map_load_time=head.stamp,
            resolution=res,
            width=int(state.shape[0]),
            height=int(state.shape[1]),
            origin=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x0, y=y0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        ),
        data=data.T.ravel(),
    )
