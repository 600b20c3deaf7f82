"""``safetrack replay BAG``: the moving governor's certificate run offline along a recorded
drive (a ROS 2 bag, MCAP or sqlite3, read with ``rosbags``).

At every pose sample the robot's recorded position p (the lidar's point) and velocity v give
its stopping trajectory — coasting one period, then braking straight along v at the
deceleration a_b to rest (:func:`~safetrack.governor.moving.stopping_trajectory`) — and the
newest scan at or before that time certifies it or not
(:func:`~safetrack.governor.moving.chain_slack` ≥ 0 on the lidar estimate d̂ of
:class:`~safetrack.sensor.lidar.LidarDistanceSensor`, docs/moving_governor.md). The moments
where it is not are what a moving governor would have refused: the report lists them (start,
end, least slack and when, the scan then) and draws the slack over time.

The math is the layer's own pure functions; this module reads the bag and writes the report.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from safetrack.errors import SafetrackError, check_nonnegative
from safetrack.governor.moving import chain_slack, stopping_trajectory
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams
from safetrack.sensor.scan import LaserScan

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplayLimits:
    """The robot's limits and the estimate's settings the recorded motion is checked with:
    top speed [m/s] and acceleration [m/s²] (braking at ``deceleration``, default ¾ of it,
    the moving governor's), the footprint radius [m], and the lidar estimate's world
    assumption and margins (docs/lidar_estimate.md)."""

    max_speed: float = 2.0
    max_acceleration: float = 4.0
    deceleration: float | None = None
    footprint_radius: float = 0.2
    trusted_range: float | None = None
    min_corner_deg: float = 45.0
    min_obstacle_width: float = 0.1
    noise_std: float = 0.0
    noise_k: float = 0.0
    margin: float = 0.0
    #: The period the recorded motion is coasted for before braking [s], and the chain's
    #: spacing [m] (the layer's defaults).
    period: float = 0.01
    spacing: float = 0.05

    def __post_init__(self) -> None:
        for key in ("max_speed", "max_acceleration", "period", "spacing"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise SafetrackError(f"--{key.replace('_', '-')}: must be > 0 (got {value})")
        check_nonnegative("--footprint", self.footprint_radius, error=SafetrackError)
        if self.deceleration is not None and not (0 < self.deceleration <= self.max_acceleration):
            raise SafetrackError(
                f"--deceleration: must be in (0, max acceleration {self.max_acceleration}] "
                f"(got {self.deceleration})"
            )

    @property
    def braking(self) -> float:
        return 0.75 * self.max_acceleration if self.deceleration is None else self.deceleration


@dataclass
class Recording:
    """What a bag holds for the replay: pose samples (t, x, y, yaw) of the lidar's point with
    its world velocity (vx, vy), and the scans placed in the world."""

    times: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray
    scans: list[LaserScan] = field(default_factory=list)


def read_bag(
    path: str | Path,
    scan_topic: str = "/scan",
    pose_topic: str = "/odom",
    base_frame: str = "base_link",
) -> Recording:
    """The poses (``pose_topic``: nav_msgs/Odometry, or ``/tf`` for the transforms to
    ``base_frame``) and scans of a rosbag2 folder or file; the laser's offset from the base
    comes from ``/tf_static`` (base_frame → the scans' frame) when the bag has it."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise SafetrackError(
            "replay: needs the optional extra 'ros2' (pip install 'safetrack[ros2]')"
        ) from None
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise SafetrackError(f"BAG: {path} does not exist; give a rosbag2 folder or file")
    poses: list[tuple[float, float, float, float, float, float, float]] = []
    raw_scans: list[tuple[float, str, Any]] = []
    offsets: dict[str, tuple[float, float, float]] = {}
    try:
        with AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            topics = {c.topic for c in reader.connections}
            for needed in (scan_topic, pose_topic):
                if needed not in topics:
                    have = ", ".join(sorted(topics))
                    raise SafetrackError(
                        f"BAG: {p.name} has no topic {needed} (it has {have}); "
                        "name the topic with --scan-topic / --pose-topic"
                    )
            wanted = [
                c for c in reader.connections if c.topic in (scan_topic, pose_topic, "/tf_static")
            ]
            for connection, stamp, data in reader.messages(connections=wanted):
                msg = reader.deserialize(data, connection.msgtype)
                t = stamp * 1e-9
                if connection.topic == "/tf_static":
                    for tf in msg.transforms:
                        if tf.header.frame_id == base_frame:
                            q = tf.transform.rotation
                            offsets[tf.child_frame_id] = (
                                tf.transform.translation.x,
                                tf.transform.translation.y,
                                2.0 * math.atan2(q.z, q.w),
                            )
                elif connection.topic == scan_topic:
                    raw_scans.append((_stamp(msg.header, t), msg.header.frame_id, msg))
                elif connection.msgtype == "nav_msgs/msg/Odometry":
                    pose, twist = msg.pose.pose, msg.twist.twist
                    yaw = 2.0 * math.atan2(pose.orientation.z, pose.orientation.w)
                    poses.append(
                        (
                            _stamp(msg.header, t),
                            pose.position.x,
                            pose.position.y,
                            yaw,
                            twist.linear.x,
                            twist.linear.y,
                            twist.angular.z,
                        )
                    )
                elif connection.msgtype == "tf2_msgs/msg/TFMessage":
                    for tf in msg.transforms:
                        if tf.child_frame_id == base_frame:
                            q = tf.transform.rotation
                            yaw = 2.0 * math.atan2(q.z, q.w)
                            tr = tf.transform.translation
                            poses.append(
                                (_stamp(tf.header, t), tr.x, tr.y, yaw, math.nan, 0.0, 0.0)
                            )
    except SafetrackError:
        raise
    except Exception as exc:  # a corrupt or foreign file: say which and why
        raise SafetrackError(f"BAG: {p} cannot be read as a ROS 2 bag ({exc})") from None
    if len(poses) < 2 or not raw_scans:
        raise SafetrackError(
            f"BAG: {p.name} needs at least two poses on {pose_topic} and one scan on {scan_topic}"
        )
    rows = np.array(sorted(poses))
    times = rows[:, 0]
    frame = raw_scans[0][1]
    ox, oy, oyaw = offsets.get(frame, (0.0, 0.0, 0.0))
    yaw = rows[:, 3]
    c, s = np.cos(yaw), np.sin(yaw)
    base = rows[:, 1:3]
    lidar_xy = base + np.column_stack([c * ox - s * oy, s * ox + c * oy])
    if np.all(np.isnan(rows[:, 4])):
        # Poses from /tf: velocities by finite differences (backward; the first forward).
        v = np.gradient(lidar_xy, times, axis=0)
    else:
        # Odometry's twist is in the base frame; the lidar's point adds ω × its offset.
        vx, vy, w = rows[:, 4], rows[:, 5], rows[:, 6]
        wx, wy = c * vx - s * vy, s * vx + c * vy
        rx, ry = c * ox - s * oy, s * ox + c * oy
        v = np.column_stack([wx - w * ry, wy + w * rx])
    poses_out = np.column_stack([lidar_xy, yaw + oyaw])
    scans = []
    for stamp, _, msg in raw_scans:
        k = int(np.clip(np.searchsorted(times, stamp, side="right") - 1, 0, len(times) - 1))
        ranges = np.asarray(msg.ranges, dtype=float)
        scans.append(
            LaserScan(
                ranges,
                float(msg.angle_min),
                _increment(float(msg.angle_increment), len(ranges)),
                float(msg.range_min),
                float(msg.range_max),
                np.array([poses_out[k, 0], poses_out[k, 1], poses_out[k, 2]]),
                stamp,
            )
        )
    return Recording(times, poses_out, v, scans)


def _increment(increment: float, n: int) -> float:
    """The beam spacing, snapped to 2π/n when the message's float32 spacing is that to its
    rounding (a full circle: float32 loses the last beam's closure by ~1e-7 rad)."""
    full = 2.0 * math.pi / n
    return (
        full if abs(increment - full) <= 4.0 * float(np.finfo(np.float32).eps) * full else increment
    )


def _stamp(header: Any, fallback: float) -> float:
    t = header.stamp.sec + 1e-9 * header.stamp.nanosec
    return t if t > 0 or fallback == 0 else fallback


def estimator(scan: LaserScan, limits: ReplayLimits) -> LidarDistanceSensor:
    """The certified lidar estimate for scans shaped like ``scan``."""
    fov = scan.n_beams * scan.angle_increment
    params = LidarParams(
        n_beams=scan.n_beams,
        fov=min(fov, 2.0 * math.pi),
        angle_min=scan.angle_min,
        max_range=scan.range_max,
        noise_std=limits.noise_std,
    )
    return LidarDistanceSensor(
        None,
        params,
        limits.footprint_radius,
        limits.margin,
        True,
        limits.trusted_range,
        limits.noise_k,
        math.radians(limits.min_corner_deg),
        limits.min_obstacle_width,
    )


def certify_recording(recording: Recording, limits: ReplayLimits) -> dict[str, np.ndarray]:
    """The chain slack of the recorded motion's stopping trajectory at every pose sample from
    the first scan on (NaN before it), and the index of the scan that certified it."""
    sensor = estimator(recording.scans[0], limits)
    stamps = np.array([s.stamp for s in recording.scans])
    n = len(recording.times)
    slack = np.full(n, np.nan)
    used = np.full(n, -1, dtype=np.int64)
    speed = np.hypot(recording.velocities[:, 0], recording.velocities[:, 1])
    for i in range(n):
        j = int(np.searchsorted(stamps, recording.times[i] + 1e-9, side="right") - 1)
        if j < 0:
            continue
        p = np.ascontiguousarray(recording.poses[i, :2])
        v = np.ascontiguousarray(recording.velocities[i])
        points, lengths = stopping_trajectory(
            p, v, np.zeros(2), limits.period, limits.braking, 2, limits.spacing, True
        )
        dhat = sensor.distances(recording.scans[j], points)
        slack[i] = chain_slack(dhat, lengths, 0.0, 0)
        used[i] = j
    return {"t": recording.times, "slack": slack, "scan": used, "speed": speed}


def uncertified_moments(series: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """The runs of consecutive samples with slack < 0: start, end, least slack and when, and
    the scan in force then."""
    t, slack, scan = series["t"], series["slack"], series["scan"]
    bad = slack < 0
    moments: list[dict[str, Any]] = []
    i = 0
    while i < len(t):
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(t) and bad[j + 1]:
            j += 1
        k = i + int(np.argmin(slack[i : j + 1]))
        moments.append(
            {
                "start": float(t[i]),
                "end": float(t[j]),
                "least_slack": float(slack[k]),
                "at": float(t[k]),
                "scan_index": int(scan[k]),
                "speed": float(series["speed"][k]),
            }
        )
        i = j + 1
    return moments


def replay_figure(
    path: Path, recording: Recording, series: dict[str, np.ndarray], moments: list
) -> None:
    """Slack over time (uncertified moments shaded) and the drive with the worst moment's scan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5))
    xy = recording.poses[:, :2]
    ax0.plot(xy[:, 0], xy[:, 1], color="green", lw=1.2, label="recorded drive")
    if moments:
        worst = min(moments, key=lambda m: m["least_slack"])
        scan = recording.scans[worst["scan_index"]]
        hits = scan.hits
        ax0.plot(hits[:, 0], hits[:, 1], ".", color="red", ms=2, label="scan at the worst moment")
        k = int(np.argmin(np.abs(series["t"] - worst["at"])))
        ax0.plot(*xy[k], "x", color="black", ms=10, label=f"uncertified at t = {worst['at']:.2f} s")
        for m in moments:
            sel = (series["t"] >= m["start"]) & (series["t"] <= m["end"])
            ax0.plot(xy[sel, 0], xy[sel, 1], color="red", lw=2.5)
    ax0.set_aspect("equal")
    ax0.set_xlabel("x [m]")
    ax0.set_ylabel("y [m]")
    ax0.legend(fontsize=7, loc="best")
    ax0.set_title("the recorded drive")
    finite = np.where(np.isfinite(series["slack"]), series["slack"], np.nan)
    ax1.plot(
        series["t"], finite, color="tab:blue", lw=1, label="chain slack of the recorded motion [m]"
    )
    ax1.axhline(0.0, color="black", lw=0.8)
    for m in moments:
        ax1.axvspan(m["start"], m["end"] + 1e-3, color="red", alpha=0.25)
    ax1.set_xlabel("t [s]")
    ax1.set_ylabel("m")
    ax1.set_title(f"{len(moments)} uncertified moment(s)")
    ax1.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def replay(
    bag: str | Path,
    out: Path,
    limits: ReplayLimits,
    scan_topic: str = "/scan",
    pose_topic: str = "/odom",
    figure: bool = True,
) -> dict[str, Any]:
    """Read, certify, and write ``replay.json`` (and ``replay.png``) into ``out``."""
    from safetrack.io.output import write_summary

    recording = read_bag(bag, scan_topic, pose_topic)
    series = certify_recording(recording, limits)
    moments = uncertified_moments(series)
    checked = np.isfinite(series["slack"])
    report = {
        "bag": str(bag),
        "limits": {**limits.__dict__, "deceleration": limits.braking},
        "poses": len(recording.times),
        "scans": len(recording.scans),
        "checked": int(np.count_nonzero(checked)),
        "uncertified_samples": int(np.count_nonzero(series["slack"] < 0)),
        "uncertified_moments": moments,
        # Faster than the limit: the certificate's budgets assume the limit holds.
        "over_speed_samples": int(np.count_nonzero(series["speed"] > limits.max_speed * 1.001)),
        "least_slack": float(np.nanmin(series["slack"])) if np.any(checked) else None,
    }
    out.mkdir(parents=True, exist_ok=True)
    write_summary(out / "replay.json", report)
    np.savez_compressed(out / "replay.npz", **series)
    if figure:
        replay_figure(out / "replay.png", recording, series, moments)
    log.info("replayed %s: %d uncertified moment(s)", bag, len(moments))
    return report


def limits_from(
    config: dict[str, Any] | None, base: dict[str, Any] | None = None, **given: Any
) -> ReplayLimits:
    """Limits from a YAML mapping (``robot:`` max_speed, max_acceleration, footprint_radius;
    ``safety:`` deceleration; ``sensing:`` trusted_range, min_corner_deg, min_obstacle_width,
    noise_std, noise_k, margin) over ``base`` (what the bag keeps, :func:`bag_limits`), and
    command-line values over both."""
    values: dict[str, Any] = dict(base or {})
    sections = {
        "robot": ("max_speed", "max_acceleration", "footprint_radius"),
        "safety": ("deceleration",),
        "sensing": (
            "trusted_range",
            "min_corner_deg",
            "min_obstacle_width",
            "noise_std",
            "noise_k",
            "margin",
        ),
    }
    for section, keys in sections.items():
        block = (config or {}).get(section) or {}
        if not isinstance(block, dict):
            raise SafetrackError(f"--limits: {section} must be a mapping")
        for key, value in block.items():
            if key not in keys:
                raise SafetrackError(
                    f"--limits: {section}.{key} is not a replay setting; known: {', '.join(keys)}"
                )
            values[key] = value
    values.update({k: v for k, v in given.items() if v is not None})
    try:
        return ReplayLimits(**{k: float(v) if v is not None else None for k, v in values.items()})
    except (TypeError, ValueError) as exc:
        raise SafetrackError(f"--limits: {exc}") from None


def limits_of_loop(loop: Any) -> dict[str, Any]:
    """The replay settings a closed loop certifies with (what ``--record-format ros2`` keeps
    in the bag): its robot's limits, the moving governor's braking, period and spacing, and
    its lidar estimate's assumption and margins."""
    sensor = loop.sensor
    safety = loop.safety
    out: dict[str, Any] = {
        "max_speed": float(loop.plant.speed_limit),
        "max_acceleration": float(loop.plant.acceleration_limit),
        "footprint_radius": float(getattr(sensor, "footprint_radius", 0.0)),
        "period": float(loop.config.dt),
    }
    if hasattr(safety, "limits_in"):
        out["deceleration"] = float(safety.limits_in(loop.layer_context())[1])
        out["spacing"] = float(safety.spacing)
    if isinstance(sensor, LidarDistanceSensor):
        out.update(
            trusted_range=sensor.trusted_range,
            min_corner_deg=math.degrees(sensor.min_corner),
            min_obstacle_width=float(sensor.min_width),
            noise_std=float(sensor.lidar.noise_std),
            noise_k=float(sensor.noise_k),
            margin=float(sensor.margin),
        )
    return {k: v for k, v in out.items() if v is None or math.isfinite(v)}


def bag_limits(bag: str | Path) -> dict[str, Any] | None:
    """The limits a safetrack bag keeps in its metadata (None for another bag)."""
    import yaml

    from safetrack.io.ros2bag import LIMITS_KEY

    p = Path(bag)
    meta = (p if p.is_dir() else p.parent) / "metadata.yaml"
    if not meta.exists():
        return None
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        raw = (info.get("custom_data") or {}).get(LIMITS_KEY)
        return None if raw is None else json.loads(raw)
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        return None


def read_limits(path: str | None) -> dict[str, Any] | None:
    """The YAML mapping of ``--limits`` (None: none given)."""
    if path is None:
        return None
    from safetrack.io.safe_yaml import load_yaml, read_text

    text = read_text(Path(path), SafetrackError, "--limits file")
    data = load_yaml(text, path, SafetrackError)
    if not isinstance(data, dict):
        raise SafetrackError(f"--limits: {path} must hold a mapping (robot:, safety:, sensing:)")
    return data
