"""A run as an MCAP file with Foxglove's well-known schemas, to play back in Foxglove (or any
MCAP tool) with no plug-in. At the file edge: it reads a finished (or interrupted) run's record.

Topics (frame ``world``; time stamps are simulated time, nanoseconds from t = 0):

* ``/tf`` — ``foxglove.FrameTransform`` world → robot at every sample;
* ``/robot/pose``, ``/governor/pose``, ``/governor/local_goal`` — ``foxglove.PoseInFrame``:
  the output y, the governor g and the held governor input ḡ at every sample;
* ``/plan`` — ``foxglove.PosesInFrame``: each path the planner gave, at its time;
* ``/scan`` — ``foxglove.LaserScan``: the recorded scans (``simulation.scan_record_period``);
* ``/map`` — ``foxglove.Grid``: the occupancy grid at the end of the run (-1 unknown, 0 free,
  100 occupied, as ``nav_msgs/OccupancyGrid``);
* ``/world`` — ``foxglove.SceneUpdate``: the true obstacles (circles, polygons) at t = 0 (a
  moving world's static part);
* ``/movers`` — ``foxglove.SceneUpdate``: a moving world's movers where they are, every
  :data:`MOVER_PERIOD` s (entity ``movers``, replaced at each message);
* ``/safety`` — JSON: ΔE (or the layer's slack), d_s, V, the safe-zone radius, the true
  clearance and the status at every sample (plottable in Foxglove's Plot panel).

Needs the optional extra ``record`` (``foxglove-sdk``).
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
from safetrack.world import Obstacles, World
from safetrack.world.movers import static_part
from safetrack.world.three_d import World3D

FRAME = "world"
ROBOT_FRAME = "robot"
#: How often ``/movers`` is written [s of simulated time].
MOVER_PERIOD = 0.05

SAFETY_SCHEMA_NAME = "safetrack.Safety"
#: The JSON schema of ``/safety`` messages.
SAFETY_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        key: {"type": "number"}
        for key in ("t", "delta_e", "distance", "lyapunov", "radius", "true_clearance", "status")
    },
}


def require_foxglove() -> Any:
    """The ``foxglove`` module, or a one-line error naming the extra to install."""
    try:
        import foxglove
    except ImportError as exc:
        raise SafetrackError(
            "--record: writing MCAP needs foxglove-sdk; pip install 'safetrack[record]'"
        ) from exc
    return foxglove


def _nanoseconds(t: float) -> int:
    return int(round(t * 1e9))


def write_mcap(
    path: str | Path,
    result: SimulationResult,
    world: Obstacles | World3D | None = None,
    heading: str = "auto",
) -> dict[str, int]:
    """Write ``result`` as MCAP at ``path`` (replaced atomically); returns the message count of
    each topic. ``heading`` says where the robot's yaw is: "output" (the omni robot's third
    output θ), "state" (the differential drive's heading, its place HEADING in the recorded state),
    "none" (a point in 3-D), or "auto" (from the world and the outputs)."""
    from safetrack.io.output import _atomic_write

    counts: dict[str, int] = {}

    if heading == "auto":
        m = result.trajectory["y"].shape[1] if result.trajectory["y"].ndim == 2 else 0
        heading = "none" if isinstance(world, World3D) else "output" if m == 3 else "none"

    def write(tmp: str) -> None:
        counts.update(_write(tmp, result, world, heading))

    _atomic_write(Path(path), write, ".mcap")
    return counts


def _write(
    path: str, result: SimulationResult, world: Obstacles | World3D | None, heading: str
) -> dict[str, int]:
    foxglove = require_foxglove()
    from foxglove import channels as ch
    from foxglove import messages as msg

    context = foxglove.Context()  # no global state: the channels live only for this file
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=context)
    counts: dict[str, int] = {}

    def log(channel: Any, message: Any, t: float) -> None:
        channel.log(message, log_time=_nanoseconds(t))
        topic = channel.topic()
        counts[topic] = counts.get(topic, 0) + 1

    def stamp(t: float) -> Any:
        ns = _nanoseconds(t)
        return msg.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    spatial = isinstance(world, World3D)

    def position(point: np.ndarray) -> Any:
        z = float(point[2]) if spatial else 0.0
        return msg.Vector3(x=float(point[0]), y=float(point[1]), z=z)

    def rotation(yaw: float) -> Any:
        return msg.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))

    def pose(point: np.ndarray, yaw: float = 0.0) -> Any:
        return msg.Pose(position=position(point), orientation=rotation(yaw))

    try:
        tr = result.trajectory
        arrays = result.arrays
        t_all, y_all, g_all, gbar_all = tr["t"], tr["y"], tr["g"], tr["g_bar"]
        tf = ch.FrameTransformChannel("/tf", context=context)
        robot = ch.PoseInFrameChannel("/robot/pose", context=context)
        governor = ch.PoseInFrameChannel("/governor/pose", context=context)
        local_goal = ch.PoseInFrameChannel("/governor/local_goal", context=context)
        safety = foxglove.Channel(
            "/safety",
            schema=foxglove.Schema(
                name=SAFETY_SCHEMA_NAME,
                encoding="jsonschema",
                data=json.dumps(SAFETY_SCHEMA).encode(),
            ),
            message_encoding="json",
            context=context,
        )
        if heading == "state":
            yaws = tr["x"][:, HEADING]
        elif heading == "output":
            yaws = y_all[:, 2]
        else:
            yaws = np.zeros(len(t_all))
        if world is not None:
            log(
                ch.SceneUpdateChannel("/world", context=context),
                _scene(msg, static_part(world), stamp(0.0)),
                0.0,
            )
        if "obstacle_positions" in arrays and len(t_all):
            movers = ch.SceneUpdateChannel("/movers", context=context)
            every = max(1, round(MOVER_PERIOD / max(float(np.diff(t_all[:2]).sum()), 1e-9)))
            for i in range(0, len(t_all), every):
                t = float(t_all[i])
                log(movers, _movers(msg, arrays, i, stamp(t)), t)
        for i in range(len(t_all)):
            t = float(t_all[i])
            y, g = y_all[i], g_all[i]
            yaw = float(yaws[i])
            p = pose(y, yaw)
            log(
                tf,
                msg.FrameTransform(
                    timestamp=stamp(t),
                    parent_frame_id=FRAME,
                    child_frame_id=ROBOT_FRAME,
                    translation=position(y),
                    rotation=rotation(yaw),
                ),
                t,
            )
            log(robot, msg.PoseInFrame(timestamp=stamp(t), frame_id=FRAME, pose=p), t)
            g_yaw = float(g[2]) if heading == "output" else 0.0
            log(
                governor,
                msg.PoseInFrame(timestamp=stamp(t), frame_id=FRAME, pose=pose(g, g_yaw)),
                t,
            )
            gb = gbar_all[i]
            gb_yaw = float(gb[2]) if heading == "output" else 0.0
            log(
                local_goal,
                msg.PoseInFrame(timestamp=stamp(t), frame_id=FRAME, pose=pose(gb, gb_yaw)),
                t,
            )
            row = {"t": t, "status": int(tr["status"][i])}
            for key in ("delta_e", "distance", "lyapunov", "radius", "true_clearance"):
                value = float(tr[key][i])
                row[key] = value if math.isfinite(value) else None
            log(safety, row, t)
        if "plan_times" in arrays and len(arrays["plan_times"]):
            plan = ch.PosesInFrameChannel("/plan", context=context)
            starts = [*arrays["plan_starts"], len(arrays["plan_points"])]
            for k, t in enumerate(arrays["plan_times"]):
                points = arrays["plan_points"][starts[k] : starts[k + 1]]
                poses = [pose(p) for p in points]
                log(
                    plan,
                    msg.PosesInFrame(timestamp=stamp(float(t)), frame_id=FRAME, poses=poses),
                    float(t),
                )
        if "scan_step" in arrays:
            scan = ch.LaserScanChannel("/scan", context=context)
            for k in range(len(arrays["scan_step"])):
                t = float(arrays["scan_stamp"][k])
                n = int(arrays["scan_n_beams"][k])
                x, yy, yaw = (float(v) for v in arrays["scan_pose"][k][:3])
                start = float(arrays["scan_angle_min"][k])
                end = start + (n - 1) * float(arrays["scan_angle_increment"][k])
                log(
                    scan,
                    msg.LaserScan(
                        timestamp=stamp(t),
                        frame_id=FRAME,
                        pose=pose(np.array([x, yy]), yaw),
                        start_angle=start,
                        end_angle=end,
                        ranges=[float(r) for r in arrays["scan_ranges"][k][:n]],
                    ),
                    t,
                )
        if "map_state" in arrays and len(t_all):
            t_end = float(t_all[-1])
            log(ch.GridChannel("/map", context=context), _grid(msg, arrays, stamp(t_end)), t_end)
        if "voxel_occupied" in arrays and len(t_all):
            t_end = float(t_all[-1])
            log(
                ch.PointCloudChannel("/map", context=context),
                _voxel_cloud(msg, arrays, stamp(t_end)),
                t_end,
            )
    finally:
        writer.close()
    return counts


def _grid(msg: Any, arrays: dict[str, np.ndarray], timestamp: Any) -> Any:
    state = np.asarray(arrays["map_state"])
    nx = state.shape[0]
    occupancy = np.where(state < 0, -1, np.where(state > 0, 100, 0)).astype(np.int8)
    x0, y0 = (float(v) for v in arrays["map_origin"])
    res = float(arrays["map_resolution"])
    return msg.Grid(
        timestamp=timestamp,
        frame_id=FRAME,
        pose=msg.Pose(
            position=msg.Vector3(x=x0, y=y0, z=0.0),
            orientation=msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        column_count=nx,
        cell_size=msg.Vector2(x=res, y=res),
        row_stride=nx,
        cell_stride=1,
        fields=[
            msg.PackedElementField(
                name="occupancy", offset=0, type=msg.PackedElementFieldNumericType.Int8
            )
        ],
        # Row-major in y: row iy holds the cells (0..nx-1, iy).
        data=np.ascontiguousarray(occupancy.T).tobytes(),
    )


def _voxel_cloud(msg: Any, arrays: dict[str, np.ndarray], timestamp: Any) -> Any:
    """The occupied voxels' centres as a ``foxglove.PointCloud`` (x, y, z float32)."""
    res = float(arrays["voxel_resolution"])
    centres = (arrays["voxel_occupied"] + 0.5) * res + arrays["voxel_origin"]
    f32 = msg.PackedElementFieldNumericType.Float32
    return msg.PointCloud(
        timestamp=timestamp,
        frame_id=FRAME,
        pose=msg.Pose(
            position=msg.Vector3(x=0.0, y=0.0, z=0.0),
            orientation=msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        point_stride=12,
        fields=[
            msg.PackedElementField(name=name, offset=4 * k, type=f32)
            for k, name in enumerate("xyz")
        ],
        data=np.ascontiguousarray(centres, dtype=np.float32).tobytes(),
    )


def _quaternion(msg: Any, rot: np.ndarray) -> Any:
    """A rotation matrix as a unit quaternion (Shepperd's method)."""
    trace = float(np.trace(rot))
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x = 0.25 * s, (rot[2, 1] - rot[1, 2]) / s
        y, z = (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s
    else:
        i = int(np.argmax(np.diag(rot)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + rot[i, i] - rot[j, j] - rot[k, k])
        q = [0.0, 0.0, 0.0]
        q[i] = 0.25 * s
        q[j] = (rot[j, i] + rot[i, j]) / s
        q[k] = (rot[k, i] + rot[i, k]) / s
        w = (rot[k, j] - rot[j, k]) / s
        x, y, z = q
    return msg.Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def _scene_3d(msg: Any, world: World3D, timestamp: Any) -> Any:
    grey = msg.Color(r=0.45, g=0.45, b=0.5, a=1.0)
    identity = msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)

    def vec(v: Any) -> Any:
        return msg.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    cylinders = [
        msg.CylinderPrimitive(
            pose=msg.Pose(position=vec((a[0], a[1], 0.5 * (z[0] + z[1]))), orientation=identity),
            size=vec((2 * r, 2 * r, z[1] - z[0])),
            bottom_scale=1.0,
            top_scale=1.0,
            color=grey,
        )
        for a, r, z in zip(world.cylinder_axes, world.cylinder_radii, world.cylinder_z, strict=True)
    ]
    cubes = [
        msg.CubePrimitive(
            pose=msg.Pose(position=vec(c), orientation=_quaternion(msg, rot)),
            size=vec(2 * h),
            color=grey,
        )
        for c, h, rot in zip(
            world.box_centers, world.box_half_extents, world.box_rotations, strict=True
        )
    ]
    spheres = [
        msg.SpherePrimitive(
            pose=msg.Pose(position=vec(c), orientation=identity), size=vec((2 * r,) * 3), color=grey
        )
        for c, r in zip(world.sphere_centers, world.sphere_radii, strict=True)
    ]
    triangles = []
    if len(world.triangles):
        triangles.append(
            msg.TriangleListPrimitive(
                pose=msg.Pose(position=vec((0, 0, 0)), orientation=identity),
                points=[
                    msg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                    for p in world.triangles.reshape(-1, 3)
                ],
                color=grey,
            )
        )
    entity = msg.SceneEntity(
        timestamp=timestamp,
        frame_id=FRAME,
        id="obstacles",
        cylinders=cylinders,
        cubes=cubes,
        spheres=spheres,
        triangles=triangles,
    )
    return msg.SceneUpdate(entities=[entity])


def _movers(msg: Any, arrays: dict[str, np.ndarray], i: int, timestamp: Any) -> Any:
    """The movers at sample i as one scene entity of cylinders."""
    red = msg.Color(r=0.85, g=0.3, b=0.25, a=0.8)
    identity = msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    cylinders = [
        msg.CylinderPrimitive(
            pose=msg.Pose(
                position=msg.Vector3(x=float(c[0]), y=float(c[1]), z=0.5), orientation=identity
            ),
            size=msg.Vector3(x=2 * float(r), y=2 * float(r), z=1.0),
            bottom_scale=1.0,
            top_scale=1.0,
            color=red,
        )
        for c, r in zip(arrays["obstacle_positions"][i], arrays["obstacle_radii"], strict=True)
    ]
    entity = msg.SceneEntity(timestamp=timestamp, frame_id=FRAME, id="movers", cylinders=cylinders)
    return msg.SceneUpdate(entities=[entity])


def _scene(msg: Any, world: Obstacles | World3D, timestamp: Any) -> Any:
    if isinstance(world, World3D):
        return _scene_3d(msg, world, timestamp)
    grey = msg.Color(r=0.45, g=0.45, b=0.5, a=1.0)
    identity = msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    cylinders, lines = [], []
    if isinstance(world, World):
        for (cx, cy), r in zip(world.circle_centers, world.circle_radii, strict=True):
            cylinders.append(
                msg.CylinderPrimitive(
                    pose=msg.Pose(
                        position=msg.Vector3(x=float(cx), y=float(cy), z=0.25), orientation=identity
                    ),
                    size=msg.Vector3(x=2 * float(r), y=2 * float(r), z=0.5),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=grey,
                )
            )
        for polygon in world.polygons:
            ring = np.asarray(polygon.exterior.coords)
            lines.append(
                msg.LinePrimitive(
                    type=msg.LinePrimitiveLineType.LineStrip,
                    pose=msg.Pose(position=msg.Vector3(x=0.0, y=0.0, z=0.0), orientation=identity),
                    thickness=0.05,
                    scale_invariant=False,
                    points=[msg.Point3(x=float(px), y=float(py), z=0.0) for px, py in ring],
                    color=grey,
                )
            )
    entity = msg.SceneEntity(
        timestamp=timestamp, frame_id=FRAME, id="obstacles", cylinders=cylinders, lines=lines
    )
    return msg.SceneUpdate(entities=[entity])
