"""Moving obstacles: discs that follow a trajectory, and a world that holds them beside its
static obstacles (docs/moving_obstacles.md).

A trajectory maps times to planar positions. Three kinds:

- :class:`KeyframeTrajectory`: keyframes (t, x, y) on an optional repeat loop, interpolated as
  Gazebo's ``common::PoseAnimation`` does (a cardinal spline of tension 0 — Catmull–Rom —
  through the keyframes, parameterised per segment by the time fraction; end tangents half the
  first and last chord, wrapped when the path is closed) or linearly;
- :func:`constant_velocity`: a straight line at a fixed velocity;
- :func:`random_walk`: a seeded bounded random walk (a new heading and speed each leg, speed at
  most the bound, reflected at a region's edge), stored as linear keyframes.

:class:`MovingWorld` answers the true-geometry queries of a static world at a given time
(:meth:`MovingWorld.at`), so sensors and the clearance check see the movers where they are.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.world import Obstacles, World
from safetrack.world.raycast import beam_trig, cast_shapes

#: Samples per keyframe segment when a spline's top speed is measured.
_SPEED_SAMPLES = 64


def _hermite(
    p0: np.ndarray, p1: np.ndarray, m0: np.ndarray, m1: np.ndarray, s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite segments from p0 to p1 with tangents m0, m1 (rows, or one segment for
    all rows) at parameters s ∈ [0, 1]: positions and their derivatives d/ds."""
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1
    pos = pos + (s3 - s2) * m1
    vel = (6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1
    vel = vel + (3 * s2 - 2 * s) * m1
    return pos, vel


@dataclass(frozen=True, eq=False)
class KeyframeTrajectory:
    """Keyframes ``times`` (k,) strictly increasing from 0 and ``points`` (k, 2); with ``loop``
    the motion repeats every ``duration`` s (>= the last keyframe's time), starting again from
    the first keyframe, as a Gazebo animation on a repeat loop does (a path that does not end
    where it starts then jumps back: :attr:`loop_jump`). Between the last keyframe and the
    loop's end, and after the last keyframe without a loop, the obstacle holds still."""

    times: np.ndarray
    points: np.ndarray
    duration: float | None = None
    loop: bool = True
    interpolation: Literal["spline", "linear"] = "spline"
    #: Who this is, for error messages (the world file and the model).
    name: str = "mover"

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float).reshape(-1)
        points = np.asarray(self.points, dtype=float)
        where = self.name
        if times.shape[0] < 2 or points.shape != (times.shape[0], 2):
            raise InvalidParameterError(
                f"{where}: keyframes",
                "need at least two keyframes [t, x, y]",
                list(np.shape(points)),
                "give the times and positions the obstacle passes through",
            )
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(points))):
            raise InvalidParameterError(
                f"{where}: keyframes", "hold NaN or infinite values", None, "give finite numbers"
            )
        if np.any(np.diff(times) <= 0):
            raise InvalidParameterError(
                f"{where}: keyframes",
                "need strictly increasing times",
                times.tolist()[:6],
                "sort the keyframes by time and drop repeated times",
            )
        duration = float(times[-1] - times[0]) if self.duration is None else float(self.duration)
        if not (math.isfinite(duration) and duration >= times[-1] - times[0] and duration > 0):
            raise InvalidParameterError(
                f"{where}: duration",
                "must be finite and at least the keyframes' time span",
                self.duration,
                f"e.g. {times[-1] - times[0]:g}",
            )
        if self.interpolation not in ("spline", "linear"):
            raise InvalidParameterError(
                f"{where}: interpolation", "must be spline or linear", self.interpolation, ""
            )
        object.__setattr__(self, "times", times - times[0])
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "_tangents", self._spline_tangents(points))

    @staticmethod
    def _spline_tangents(points: np.ndarray) -> np.ndarray:
        """Cardinal-spline tangents (tension 0) per unit segment parameter, as Gazebo's
        ``common::Spline::RecalcTangents``."""
        n = points.shape[0]
        tangents = np.empty_like(points)
        closed = n > 2 and np.array_equal(points[0], points[-1])
        for i in range(n):
            if 0 < i < n - 1:
                tangents[i] = 0.5 * (points[i + 1] - points[i - 1])
            elif closed:
                tangents[i] = 0.5 * (points[1] - points[n - 2])
            elif i == 0:
                tangents[i] = 0.5 * (points[1] - points[0])
            else:
                tangents[i] = 0.5 * (points[n - 1] - points[n - 2])
        return tangents

    def _local(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if self.loop:
            return np.mod(t, self.duration)
        return t

    def positions(self, t: np.ndarray) -> np.ndarray:
        """Positions (len(t), 2) at times ``t`` [s] (the run's clock; the motion starts at 0)."""
        local = np.atleast_1d(self._local(t))
        times, points = self.times, self.points
        seg = np.clip(np.searchsorted(times, local, side="right") - 1, 0, len(times) - 2)
        span = times[seg + 1] - times[seg]
        s = np.clip((local - times[seg]) / span, 0.0, 1.0)
        p0, p1 = points[seg], points[seg + 1]
        if self.interpolation == "linear":
            return p0 + s[:, None] * (p1 - p0)
        pos, _ = _hermite(p0, p1, self._tangents[seg], self._tangents[seg + 1], s)
        return pos

    @property
    def top_speed(self) -> float:
        """The largest speed along the keyframes' motion [m/s] (sampled densely for a spline;
        exact for linear), not counting a loop's jump back."""
        times, points = self.times, self.points
        best = 0.0
        for i in range(len(times) - 1):
            span = times[i + 1] - times[i]
            if self.interpolation == "linear":
                v = float(np.linalg.norm(points[i + 1] - points[i])) / span
            else:
                s = np.linspace(0.0, 1.0, _SPEED_SAMPLES + 1)
                _, d = _hermite(
                    points[i], points[i + 1], self._tangents[i], self._tangents[i + 1], s
                )
                v = float(np.max(np.linalg.norm(d, axis=1))) / span
            best = max(best, v)
        return best

    @property
    def loop_jump(self) -> float:
        """How far the obstacle jumps when the loop starts again [m] (0 for a closed path or no
        loop)."""
        if not self.loop:
            return 0.0
        return float(np.linalg.norm(self.points[-1] - self.points[0]))


def constant_velocity(
    start: Sequence[float], velocity: Sequence[float], horizon: float, name: str = "mover"
) -> KeyframeTrajectory:
    """A straight line from ``start`` at ``velocity`` [m/s] for ``horizon`` s, then at rest."""
    start_v, vel = np.asarray(start, dtype=float), np.asarray(velocity, dtype=float)
    end = start_v + horizon * vel
    return KeyframeTrajectory(
        np.array([0.0, horizon]),
        np.vstack([start_v, end]),
        loop=False,
        interpolation="linear",
        name=name,
    )


def random_walk(
    start: Sequence[float],
    speed: float,
    region: tuple[float, float, float, float],
    seed: int,
    horizon: float,
    leg_time: float = 1.0,
    name: str = "mover",
) -> KeyframeTrajectory:
    """A seeded bounded random walk from ``start``: legs of ``leg_time`` s, each with a heading
    drawn uniformly and a speed in [0.5, 1]·``speed``, reflected to stay in ``region`` (xmin,
    ymin, xmax, ymax); its top speed is at most ``speed``."""
    if not (math.isfinite(speed) and speed >= 0):
        raise InvalidParameterError(f"{name}: speed", "must be a finite number >= 0", speed, "")
    if not (math.isfinite(leg_time) and leg_time > 0):
        raise InvalidParameterError(f"{name}: leg_time", "must be > 0", leg_time, "e.g. 1")
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = region
    n = max(1, math.ceil(horizon / leg_time))
    points = [np.asarray(start, dtype=float)]
    for _ in range(n):
        angle = rng.uniform(0.0, 2.0 * math.pi)
        v = speed * rng.uniform(0.5, 1.0)
        step = leg_time * v * np.array([math.cos(angle), math.sin(angle)])
        nxt = points[-1] + step
        # Reflection shortens a leg, never lengthens it: the speed bound holds.
        for axis, (lo, hi) in enumerate(((xmin, xmax), (ymin, ymax))):
            if nxt[axis] < lo:
                nxt[axis] = min(2 * lo - nxt[axis], hi)
            elif nxt[axis] > hi:
                nxt[axis] = max(2 * hi - nxt[axis], lo)
        points.append(nxt)
    times = leg_time * np.arange(n + 1)
    return KeyframeTrajectory(
        times, np.vstack(points), loop=False, interpolation="linear", name=name
    )


@dataclass(frozen=True, eq=False)
class Mover:
    """A disc of ``radius`` [m] along ``trajectory``."""

    radius: float
    trajectory: KeyframeTrajectory
    name: str = "mover"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise InvalidParameterError(
                f"{self.name}: radius", "must be a finite number > 0", self.radius, "e.g. 0.5"
            )


@dataclass(frozen=True, eq=False)
class WorldAt:
    """A :class:`MovingWorld` frozen at one time: the queries of a static world."""

    world: MovingWorld
    t: float
    centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    dimension = 2

    @property
    def is_empty(self) -> bool:
        return False

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.world.bounds

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=float)
        flat = pts.reshape(-1, 2)
        out = _disc_distance(flat, self.centers, self.world.radii)
        static = self.world.static
        if static is not None and not static.is_empty:
            out = np.minimum(out, static.signed_distance(flat))
        return out.reshape(pts.shape[:-1])

    def clearance(self, points: np.ndarray, footprint_radius: float = 0.0) -> np.ndarray:
        return self.signed_distance(points) - footprint_radius

    def raycast(
        self, origin: np.ndarray, angle_min: float, step: float, n: int, max_range: float
    ) -> np.ndarray:
        ranges = cast_shapes(
            float(origin[0]),
            float(origin[1]),
            angle_min,
            step,
            n,
            max_range,
            np.ascontiguousarray(self.centers),
            self.world.radii,
            _NO_EDGES,
            *beam_trig(angle_min, step, n),
        )
        static = self.world.static
        if static is not None and not static.is_empty:
            ranges = np.minimum(ranges, static.raycast(origin, angle_min, step, n, max_range))
        return ranges


_NO_EDGES = np.zeros((0, 4))


@numba.njit(cache=True)
def _linear_positions(
    t: np.ndarray, times: np.ndarray, points: np.ndarray, counts: np.ndarray, durations: np.ndarray
) -> np.ndarray:
    """:meth:`KeyframeTrajectory.positions` of linear keyframes for all movers at once, with
    the same arithmetic (so the same numbers): (len(t), movers, 2). ``times`` (movers, width)
    are each mover's increasing keyframe times padded with +inf, ``durations`` NaN for no loop."""
    out = np.empty((t.shape[0], times.shape[0], 2))
    for j in range(times.shape[0]):
        count = counts[j]
        for i in range(t.shape[0]):
            local = t[i] if np.isnan(durations[j]) else np.mod(t[i], durations[j])
            # The last keyframe at or before local (searchsorted right, minus one), clipped.
            seg = -1
            while seg + 1 < count and times[j, seg + 1] <= local:
                seg += 1
            seg = min(max(seg, 0), count - 2)
            t0 = times[j, seg]
            s = (local - t0) / (times[j, seg + 1] - t0)
            s = min(max(s, 0.0), 1.0)
            for d in range(2):
                p0 = points[j, seg, d]
                out[i, j, d] = p0 + s * (points[j, seg + 1, d] - p0)
    return out


def _disc_distance(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Per point: the least signed distance to the discs (inf without discs)."""
    if centers.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    diff = points[:, None, :] - centers[None, :, :]
    return np.min(np.sqrt(np.einsum("pmi,pmi->pm", diff, diff)) - radii[None, :], axis=1)


@dataclass(frozen=True, eq=False)
class MovingWorld:
    """Static obstacles (a :class:`~safetrack.world.World` or raster, or None) and movers.

    ``max_obstacle_speed`` is the bound v̄_o the certificate is told (docs/moving_obstacles.md);
    None takes the movers' own top speed (:attr:`top_speed`). The simulator reports a mover
    that moves faster than the bound (a violated assumption), e.g. a loop's jump back.
    ``time_offset`` [s]: the movers' clock leads the robot's by this much (a DynaBARN world's
    animations start when Gazebo loads it, before the robot's clock).
    """

    static: Obstacles | None
    movers: tuple[Mover, ...]
    max_obstacle_speed: float | None = None
    bounds: tuple[float, float, float, float] | None = None
    name: str = "world"
    time_offset: float = 0.0

    dimension = 2

    def __post_init__(self) -> None:
        if self.max_obstacle_speed is not None and not (
            math.isfinite(self.max_obstacle_speed) and self.max_obstacle_speed >= 0
        ):
            raise InvalidParameterError(
                "world.max_obstacle_speed",
                "must be a finite number >= 0 [m/s]",
                self.max_obstacle_speed,
                "the fastest any obstacle moves, e.g. 2.0",
            )
        if not (math.isfinite(self.time_offset) and self.time_offset >= 0):
            raise InvalidParameterError(
                "world.mover_time_offset",
                "must be a finite number >= 0 [s]",
                self.time_offset,
                "how far the movers' clock leads the robot's, e.g. 5.0",
            )
        object.__setattr__(self, "movers", tuple(self.movers))
        object.__setattr__(
            self, "radii", np.array([m.radius for m in self.movers], dtype=float).reshape(-1)
        )
        if self.bounds is None:
            bounds = self.static.bounds if self.static is not None else (-10.0, -10.0, 10.0, 10.0)
            object.__setattr__(self, "bounds", tuple(float(b) for b in bounds))

    @property
    def is_empty(self) -> bool:
        return not self.movers and (self.static is None or self.static.is_empty)

    @property
    def top_speed(self) -> float:
        """The fastest any mover goes along its trajectory [m/s] (loop jumps not counted)."""
        return max((m.trajectory.top_speed for m in self.movers), default=0.0)

    @property
    def speed_bound(self) -> float:
        """v̄_o: the bound the certificate uses [m/s]."""
        if self.max_obstacle_speed is not None:
            return float(self.max_obstacle_speed)
        # A hair above the measured top speed: the dense sampling may miss the very peak.
        return self.top_speed * 1.01

    def positions(self, t: float) -> np.ndarray:
        """Every mover's centre (movers, 2) at time ``t``."""
        if not self.movers:
            return np.zeros((0, 2))
        return self.positions_at(np.array([t]))[0]

    def positions_at(self, times: np.ndarray) -> np.ndarray:
        """Centres (len(times), movers, 2)."""
        times = np.atleast_1d(np.asarray(times, dtype=float)) + self.time_offset
        packed = self._packed
        if packed is not None:
            return _linear_positions(times, *packed)
        out = np.empty((times.shape[0], len(self.movers), 2))
        for j, m in enumerate(self.movers):
            out[:, j, :] = m.trajectory.positions(times)
        return out

    @cached_property
    def _packed(self) -> tuple[np.ndarray, ...] | None:
        """Every mover's keyframes side by side when all interpolate linearly (padded with
        +inf times), for :func:`_linear_positions`; None otherwise."""
        trajectories = [m.trajectory for m in self.movers]
        if not trajectories or any(k.interpolation != "linear" for k in trajectories):
            return None
        width = max(k.times.shape[0] for k in trajectories)
        times = np.full((len(trajectories), width), np.inf)
        points = np.zeros((len(trajectories), width, 2))
        for j, k in enumerate(trajectories):
            times[j, : k.times.shape[0]] = k.times
            points[j, : k.times.shape[0]] = k.points
        counts = np.array([k.times.shape[0] for k in trajectories])
        durations = np.array([k.duration if k.loop else np.nan for k in trajectories])
        return times, points, counts, durations

    def at(self, t: float) -> WorldAt:
        """The world at time ``t``: what a beam cast then sees."""
        return WorldAt(self, float(t), self.positions(t))

    def signed_distance_at(self, points: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The signed distance of each point (k, 2) at its own time (k,)."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        centers = self.positions_at(times)
        if centers.shape[1]:
            diff = points[:, None, :] - centers
            out = np.min(np.sqrt(np.sum(diff * diff, axis=2)) - self.radii[None, :], axis=1)
        else:
            out = np.full(points.shape[0], np.inf)
        if self.static is not None and not self.static.is_empty:
            out = np.minimum(out, self.static.signed_distance(points))
        return out

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """The static obstacles' signed distance only: a query without a time cannot know where
        the movers are (use :meth:`at` or :meth:`signed_distance_at`)."""
        pts = np.asarray(points, dtype=float)
        if self.static is None or self.static.is_empty:
            return np.full(pts.shape[:-1], np.inf)
        return self.static.signed_distance(pts)

    def starts_clear_of(self, position: np.ndarray, radius: float) -> list[str]:
        """The movers that overlap a disc of ``radius`` at ``position`` at time 0 (their
        clearance computed as the simulator computes it: centre distance − mover radius −
        radius < 0)."""
        centres = self.positions(0.0)
        out = []
        for m, c in zip(self.movers, centres, strict=True):
            if float(np.linalg.norm(np.asarray(position[:2]) - c)) - m.radius - radius < 0.0:
                out.append(m.name)
        return out


def static_part(world: World | MovingWorld | Obstacles) -> Obstacles | None:
    """The static obstacles of a world (itself when it does not move)."""
    return world.static if isinstance(world, MovingWorld) else world
