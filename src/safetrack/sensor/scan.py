"""The scan type every block consumes: shaped like ROS ``sensor_msgs/LaserScan``.

A real robot's scan is fed in unchanged: copy ``ranges``, ``angle_min``, ``angle_increment``,
``range_min`` and ``range_max`` from the message and give the pose of the sensor frame in the
world (x, y, yaw) from your localisation. Range conventions follow REP 117: +inf is "no return
within range_max", NaN is an invalid reading (a dropout); readings below ``range_min`` are
invalid too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numpy as np

from safetrack.errors import InvalidParameterError


@dataclass(frozen=True, eq=False)
class LaserScan:
    """One planar scan: beam i points at ``angle_min + i·angle_increment`` in the sensor frame,
    whose pose in the world is ``pose`` = (x, y, yaw); ``stamp`` is the sample time [s].

    ``sweep_motion`` bounds how far the beams were cast from ``pose`` when the lidar moved
    during its sweep (each beam at its own time): (the largest distance of a beam's origin from
    the pose's [m], the largest turn from its yaw [rad], the same two between neighbouring
    beams), from the robot's odometry (:func:`sweep_motion`); zeros for beams cast at once.
    The estimate takes it as a displacement of the scan (docs/lidar_estimate.md, "sweep").
    ``beam_yaw``: a de-skewed scan's per-beam turn [rad], from odometry: beam i points at
    ``angle_min + i·angle_increment + beam_yaw[i]`` (the robot had turned that much from the
    stamp's yaw when it was cast); None: no correction."""

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stamp: float = 0.0
    sweep_motion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    beam_yaw: np.ndarray | None = None

    def __post_init__(self) -> None:
        ranges = np.asarray(self.ranges, dtype=float)
        if ranges.ndim != 1 or ranges.shape[0] < 1:
            raise InvalidParameterError(
                "scan.ranges", "must be a 1-D array of beam ranges", ranges.shape, ""
            )
        pose = np.asarray(self.pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise InvalidParameterError(
                "scan.pose", "must be a finite (x, y, yaw)", self.pose, "give the sensor pose"
            )
        if not (math.isfinite(self.range_max) and self.range_max > 0):
            raise InvalidParameterError("scan.range_max", "must be > 0", self.range_max, "")
        if not (math.isfinite(self.range_min) and 0 <= self.range_min < self.range_max):
            raise InvalidParameterError(
                "scan.range_min", "must be in [0, range_max)", self.range_min, ""
            )
        if not (math.isfinite(self.angle_increment) and self.angle_increment > 0):
            raise InvalidParameterError(
                "scan.angle_increment",
                "must be > 0 (beams in counter-clockwise order)",
                self.angle_increment,
                "reverse a clockwise scan's ranges and negate its angles",
            )
        motion = tuple(float(v) for v in self.sweep_motion)
        if len(motion) != 4 or not all(math.isfinite(v) and v >= 0 for v in motion):
            raise InvalidParameterError(
                "scan.sweep_motion",
                "must be four finite numbers >= 0",
                self.sweep_motion,
                "bound the lidar's motion over its sweep with sweep_motion(), or give zeros",
            )
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "sweep_motion", motion)
        if self.beam_yaw is not None:
            yaw = np.asarray(self.beam_yaw, dtype=float)
            steps = np.diff(yaw) + self.angle_increment
            if yaw.shape != ranges.shape or not np.all(np.isfinite(yaw)) or np.any(steps <= 0):
                raise InvalidParameterError(
                    "scan.beam_yaw",
                    "must be one finite turn per beam that keeps the beams in order",
                    yaw.shape,
                    "give the robot's turn at each beam's time from odometry, or None",
                )
            object.__setattr__(self, "beam_yaw", yaw)

    #: What the scan computes from its pose (the cached properties below that use it).
    POSE_DEPENDENT: ClassVar[tuple[str, ...]] = ("angles", "directions")

    def moved_to(self, pose: np.ndarray) -> LaserScan:
        """The same readings from another (finite) pose: the checked fields and what the scan
        has computed that does not depend on the pose are kept, not checked or computed again."""
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise InvalidParameterError(
                "scan.pose", "must be a finite (x, y, yaw)", pose, "give the sensor pose"
            )
        moved = object.__new__(LaserScan)
        kept = {k: v for k, v in self.__dict__.items() if k not in self.POSE_DEPENDENT}
        moved.__dict__.update(kept)
        object.__setattr__(moved, "pose", pose)
        return moved

    @property
    def n_beams(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def origin(self) -> np.ndarray:
        """The sensor position in the world (the scan's rays start here)."""
        return self.pose[:2]

    @cached_property
    def full_circle(self) -> bool:
        """The beams cover the whole circle at even spacing."""
        return covers_full_circle(self.n_beams, self.angle_increment)

    @cached_property
    def angles(self) -> np.ndarray:
        """World-frame beam angles (yaw + angle_min + i·angle_increment)."""
        start = self.pose[2] + self.angle_min
        angles = start + self.angle_increment * np.arange(self.n_beams)
        return angles if self.beam_yaw is None else angles + self.beam_yaw

    @cached_property
    def directions(self) -> np.ndarray:
        """World-frame unit vectors of the beams, (n, 2)."""
        return np.ascontiguousarray(np.column_stack([np.cos(self.angles), np.sin(self.angles)]))

    @cached_property
    def valid(self) -> np.ndarray:
        """Readings that count: not NaN and not below range_min."""
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return ~np.isnan(r) & (r >= self.range_min)

    @cached_property
    def hit_mask(self) -> np.ndarray:
        """Valid finite returns within range_max."""
        with np.errstate(invalid="ignore"):
            return self.valid & (self.ranges <= self.range_max)

    @property
    def hits(self) -> np.ndarray:
        """Hit points P(t) on the obstacle surfaces in the world, (k, 2)."""
        m = self.hit_mask
        return self.origin + self.ranges[m][:, None] * self.directions[m]


def covers_full_circle(n_beams: int, angle_increment: float) -> bool:
    """Whether n beams ``angle_increment`` apart go all the way round."""
    return n_beams * angle_increment >= 2.0 * math.pi - 1e-9


def simulated_scan(
    ranges: np.ndarray,
    angle_min: float,
    angle_increment: float,
    range_max: float,
    pose: np.ndarray,
    stamp: float,
    angles: np.ndarray,
    directions: np.ndarray | None,
    valid: np.ndarray | None,
    sweep: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    beam_yaw: np.ndarray | None = None,
) -> LaserScan:
    """A scan from the simulated sensor, which guarantees the checks of
    :meth:`LaserScan.__post_init__` and passes the world angles, directions and (when nothing
    is dropped) the valid mask it already has — equal to what the scan would compute — so a run
    pays for them once, not once per scan (and fills in ``full_circle`` at once). ``directions``
    None: computed from ``angles`` if asked."""
    scan = object.__new__(LaserScan)
    # (the frozen dataclass's fields and cached properties straight into its __dict__, as
    # object.__setattr__ would put them, in one call)
    fields = scan.__dict__
    fields.update(
        ranges=ranges,
        angle_min=angle_min,
        angle_increment=angle_increment,
        range_min=0.0,
        range_max=range_max,
        pose=pose,
        stamp=stamp,
        sweep_motion=sweep,
        beam_yaw=beam_yaw,
        angles=angles,
        full_circle=covers_full_circle(len(ranges), angle_increment),
    )
    if directions is not None:
        fields["directions"] = directions
    if valid is not None:
        fields["valid"] = valid
    return scan


def sweep_motion(
    beam_poses: np.ndarray, pose: np.ndarray, turns: bool = True
) -> tuple[float, float, float, float]:
    """The bound :attr:`LaserScan.sweep_motion` from the poses (n, 3) = (x, y, yaw) the beams
    were cast from, in beam order, and the scan's ``pose``: the largest offset and turn of a
    beam from the pose and between neighbouring beams. ``turns``: False for a lidar whose
    beams keep their world directions whatever the robot's yaw (the simulated full circle)."""
    beam_poses = np.asarray(beam_poses, dtype=float)
    if beam_poses.ndim != 2 or beam_poses.shape[1] != 3 or not np.all(np.isfinite(beam_poses)):
        raise InvalidParameterError(
            "beam_poses", "must be finite (n, 3) rows (x, y, yaw)", np.shape(beam_poses), ""
        )
    offsets = np.hypot(*(beam_poses[:, :2] - np.asarray(pose, dtype=float)[:2]).T)
    steps = np.hypot(*np.diff(beam_poses[:, :2], axis=0).T) if len(beam_poses) > 1 else [0.0]
    if not turns:
        return float(np.max(offsets)), 0.0, float(np.max(steps)), 0.0
    turn = np.abs(np.remainder(beam_poses[:, 2] - float(pose[2]) + math.pi, 2 * math.pi) - math.pi)
    dturn = np.abs(np.diff(np.unwrap(beam_poses[:, 2]))) if len(beam_poses) > 1 else [0.0]
    return float(np.max(offsets)), float(np.max(turn)), float(np.max(steps)), float(np.max(dturn))
