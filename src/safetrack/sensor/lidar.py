"""A simulated 2-D lidar at the robot's position output, and the governor distance estimate
built from one scan (eq. 22, made safe against what the scan does not show).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol

import numba
import numpy as np

from safetrack.errors import InvalidParameterError, check_nonnegative
from safetrack.sensor.polygon_blocks import (
    blocked_visible_distance,
    edge_distance2,
    polygon_blocks,
)
from safetrack.sensor.scan import LaserScan, simulated_scan, sweep_motion
from safetrack.world.movers import MovingWorld
from safetrack.world.raycast import cast_discs_per_beam


class RayCastable(Protocol):
    def raycast(
        self, origin: np.ndarray, angle_min: float, step: float, n: int, max_range: float
    ) -> np.ndarray: ...


@dataclass(frozen=True)
class LidarParams:
    """Beams (count, field of view, first-beam angle in the world frame), range β, noise.

    ``noise_std`` is Gaussian range noise [m], truncated at ±``noise_bound`` (a lidar's
    specified worst-case error; the estimate's noise margin rests on it); ``dropout`` the
    probability that a beam returns nothing valid; both draw from a generator seeded by
    (seed, step), so a scan is a pure function of the position, the step index and the seed.
    ``sweep_time`` [s] is how long the beams of one scan take, first to last (0: all at once);
    a lidar that spins once per scan sweeps for its whole period. ``deskew``: a moving sweep's
    beams are turned back by the robot's own turn (odometry), as lidar drivers do, so only the
    sweep's translation is left for the estimate to bound.
    """

    n_beams: int = 360
    fov: float = 2.0 * math.pi
    angle_min: float = 0.0
    max_range: float = 25.0
    noise_std: float = 0.0
    dropout: float = 0.0
    seed: int = 0
    noise_bound: float = math.inf
    sweep_time: float = 0.0
    deskew: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.n_beams, int) and self.n_beams >= 1):
            raise InvalidParameterError(
                "lidar.n_beams", "must be a whole number >= 1", self.n_beams, "use e.g. 360"
            )
        if not (0 < self.fov <= 2.0 * math.pi + 1e-12):
            raise InvalidParameterError("lidar.fov", "must be in (0, 2π]", self.fov, "")
        if not (math.isfinite(self.max_range) and self.max_range > 0):
            raise InvalidParameterError("lidar.max_range", "must be > 0", self.max_range, "")
        if not self.noise_std >= 0:
            raise InvalidParameterError("lidar.noise_std", "must be >= 0", self.noise_std, "")
        if not self.noise_bound > 0:
            raise InvalidParameterError("lidar.noise_bound", "must be > 0", self.noise_bound, "")
        if not 0 <= self.dropout < 1:
            raise InvalidParameterError("lidar.dropout", "must be in [0, 1)", self.dropout, "")
        check_nonnegative(
            "lidar.sweep_time",
            self.sweep_time,
            "s",
            "e.g. 0.025 for a 40 Hz lidar, or 0 for beams cast at once",
        )

    # (kept: the lidar asks for them at every scan)
    @cached_property
    def full_circle(self) -> bool:
        return self.fov >= 2.0 * math.pi - 1e-12

    @cached_property
    def angle_step(self) -> float:
        if self.full_circle:
            return 2.0 * math.pi / self.n_beams
        return self.fov / max(self.n_beams - 1, 1)

    @cached_property
    def all_valid(self) -> np.ndarray:
        valid = np.ones(self.n_beams, dtype=bool)
        valid.setflags(write=False)
        return valid

    @cached_property
    def directions(self) -> np.ndarray:
        """Unit vectors of the beams, (n, 2)."""
        dirs = np.ascontiguousarray(np.column_stack([np.cos(self.angles), np.sin(self.angles)]))
        dirs.setflags(write=False)
        return dirs

    @cached_property
    def angles(self) -> np.ndarray:
        angles = self.angle_min + self.angle_step * np.arange(self.n_beams)
        angles.setflags(write=False)
        return angles


def scan(
    world: RayCastable,
    position: np.ndarray,
    params: LidarParams,
    step: int = 0,
    seed: int | None = None,
    stamp: float = 0.0,
    heading: float = 0.0,
    beam_poses: np.ndarray | None = None,
) -> LaserScan:
    """Cast the beams from ``position``; add the seeded noise and dropouts of ``params``.

    The scan is world-aligned (pose yaw 0; the beams' angles are world angles). A partial field
    of view turns with the robot: its first beam is at ``angle_min`` + ``heading``; a full
    circle stays world-aligned (its beams are the same set up to their phase). Noise and
    dropouts draw from a generator seeded by (``seed`` or ``params.seed``, ``step``); a dropped
    beam reads NaN (REP 117: invalid).

    ``beam_poses`` (n, 3) = (x, y, yaw): the true pose each beam is cast from, for a lidar
    that moves during its sweep; the scan is stamped at ``position`` and ``heading`` (the
    newest beam's pose) and carries the motion's bound (:func:`sweep_motion`).
    """
    origin = np.asarray(position, dtype=float)[:2].copy()
    angle_min, angles = params.angle_min, params.angles
    directions: np.ndarray | None = params.directions
    if not params.full_circle and heading != 0.0:
        angle_min += heading
        angles = angle_min + params.angle_step * np.arange(params.n_beams)
        directions = None  # the scan computes them if asked (a placed scan never is)
    sweep = (0.0, 0.0, 0.0, 0.0)
    beam_yaw = None
    moving = world if isinstance(world, MovingWorld) else None
    if moving is not None:
        world = _StaticOnly(moving.static)
    if beam_poses is None:
        ranges = world.raycast(
            origin, angle_min, params.angle_step, params.n_beams, params.max_range
        )
    else:
        ranges, sweep, beam_yaw = _swept_ranges(world, beam_poses, params, origin, heading)
    if moving is not None and moving.movers:
        ranges = np.minimum(
            ranges, _mover_ranges(moving, params, stamp, angles, origin, beam_poses)
        )
    if beam_yaw is not None:
        angles = angles + beam_yaw
        directions = None
    if params.noise_std > 0 or params.dropout > 0:
        rng = np.random.default_rng((params.seed if seed is None else seed, step))
        if params.noise_std > 0:
            hit = np.isfinite(ranges)
            noise = rng.normal(0.0, params.noise_std, params.n_beams)
            if math.isfinite(params.noise_bound):
                noise = np.clip(noise, -params.noise_bound, params.noise_bound)
            noisy = ranges + noise
            ranges = np.where(hit, np.clip(noisy, 0.0, params.max_range), ranges)
        if params.dropout > 0:
            ranges = np.where(rng.random(params.n_beams) >= params.dropout, ranges, np.nan)
    return scan_from_ranges(
        ranges, origin, params, stamp, angle_min, angles, directions, sweep, beam_yaw
    )


def scan_from_ranges(
    ranges: np.ndarray,
    origin: np.ndarray,
    params: LidarParams,
    stamp: float,
    angle_min: float,
    angles: np.ndarray,
    directions: np.ndarray | None,
    sweep: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    beam_yaw: np.ndarray | None = None,
) -> LaserScan:
    """The scan :func:`scan` makes of ``ranges`` cast from ``origin`` (its beams from
    ``angle_min`` at world ``angles``, their ``directions``), stamped ``stamp``: also what a
    compiled loop's own casts become (safetrack.compiled_loop)."""
    return simulated_scan(
        ranges,
        angle_min,
        params.angle_step,
        params.max_range,
        np.array([origin[0], origin[1], 0.0]),
        stamp,
        angles,
        directions,
        params.all_valid if params.dropout == 0 else None,
        sweep,
        beam_yaw,
    )


@dataclass(frozen=True)
class _StaticOnly:
    """A moving world's static part as a ray-castable (nothing when it has none)."""

    static: Any

    def raycast(
        self, origin: np.ndarray, angle_min: float, step: float, n: int, max_range: float
    ) -> np.ndarray:
        if self.static is None or self.static.is_empty:
            return np.full(n, np.inf)
        return self.static.raycast(origin, angle_min, step, n, max_range)


def _mover_ranges(
    world: MovingWorld,
    params: LidarParams,
    stamp: float,
    angles: np.ndarray,
    origin: np.ndarray,
    beam_poses: np.ndarray | None,
) -> np.ndarray:
    """Each beam's range to the movers where they are at that beam's time (the sweep ends at
    ``stamp`` with the newest beam), from its own pose over a moving sweep."""
    n = params.n_beams
    times = stamp - params.sweep_time * (1.0 - np.arange(n) / max(n - 1, 1))
    if beam_poses is None:
        origins = np.repeat(origin[None, :2], n, axis=0)
        world_angles = angles
    else:
        origins = np.ascontiguousarray(beam_poses[:, :2])
        world_angles = params.angle_min + params.angle_step * np.arange(n)
        if not params.full_circle:
            world_angles = world_angles + beam_poses[:, 2]
    if params.sweep_time == 0.0:
        # Every beam at the stamp: the movers' positions once.
        centres = np.repeat(world.positions_at(times[:1]), n, axis=0)
    else:
        centres = np.ascontiguousarray(world.positions_at(times))
    return cast_discs_per_beam(
        origins,
        np.ascontiguousarray(world_angles),
        centres,
        world.radii,
        params.max_range,
    )


def _swept_ranges(
    world: RayCastable,
    beam_poses: np.ndarray,
    params: LidarParams,
    origin: np.ndarray,
    heading: float,
) -> tuple[np.ndarray, tuple[float, float, float, float], np.ndarray | None]:
    """The ranges of beams each cast from its own pose (neighbours that share a pose in one
    call), the bound of the motion from the stamp's pose, and (``deskew``, for a lidar that
    turns with the robot) each beam's turn from the stamp's yaw: the de-skew that leaves only
    the translation in the bound."""
    beam_poses = np.asarray(beam_poses, dtype=float)
    n = params.n_beams
    if beam_poses.shape != (n, 3):
        raise InvalidParameterError(
            "beam_poses", f"must be ({n}, 3): one pose per beam", beam_poses.shape, ""
        )
    turns = not params.full_circle
    # Neighbours cast from one origin go in one call; their headings may turn linearly along
    # it (the beams' spacing then includes the turn).
    ranges = np.empty(n)
    for lo, hi in itertools.pairwise(_shared_origin_bounds(beam_poses).tolist()):
        step = params.angle_step
        yaw = 0.0
        if turns:
            yaw = float(beam_poses[lo, 2])
            if hi - lo > 1:
                step += (float(beam_poses[hi - 1, 2]) - yaw) / (hi - 1 - lo)
        start = params.angle_min + yaw + params.angle_step * lo
        ranges[lo:hi] = world.raycast(beam_poses[lo, :2], start, step, hi - lo, params.max_range)
    pose = np.array([origin[0], origin[1], heading])
    if turns and params.deskew:
        turn = np.remainder(beam_poses[:, 2] - heading + math.pi, 2.0 * math.pi) - math.pi
        if np.all(np.diff(turn) + params.angle_step > 0):
            return ranges, sweep_motion(beam_poses, pose, turns=False), turn
        # A turn faster than the beams sweep: not de-skewed, the turn bounded instead.
    return ranges, sweep_motion(beam_poses, pose, turns), None


@numba.njit(cache=True)
def _shared_origin_bounds(beam_poses: np.ndarray) -> np.ndarray:
    """0, the index of each beam cast from another origin than the one before it, and n."""
    n = beam_poses.shape[0]
    out = np.empty(n + 1, dtype=np.int64)
    out[0] = 0
    m = 1
    for j in range(1, n):
        if beam_poses[j, 0] != beam_poses[j - 1, 0] or beam_poses[j, 1] != beam_poses[j - 1, 1]:
            out[m] = j
            m += 1
    out[m] = n
    return out[: m + 1]


def nearest_hit_distance(scan: LaserScan, point: np.ndarray) -> float:
    """Eq. (22) as printed: min over the scan's hit points of ‖P₁g - p‖ (inf without hits).

    Not safe on its own: it ignores what the scan does not see (see :func:`visible_distance`).
    """
    hits = scan.hits
    if len(hits) == 0:
        return math.inf
    return float(np.min(np.linalg.norm(hits - np.asarray(point, dtype=float)[:2], axis=1)))


def visible_distance(scan: LaserScan, point: np.ndarray) -> float:
    """Radius of the largest disc around ``point`` that the scan shows to be free.

    The scan shows free space as its visibility polygon V: from the origin, along each valid
    beam, up to the hit (or to β without a hit), joined beam to beam. The estimate is the
    distance from the point to ∂V, capped by β - ‖point - origin‖ (beyond β the world is
    unknown), and 0 when the point is outside V. Every hit point is a vertex of ∂V, so this never
    exceeds eq. (22)'s min over hits; it also counts the shadow edges behind occluders, which
    eq. (22) misses. It is 1-Lipschitz in the point. What it cannot see is an obstacle that fits
    between two adjacent beams; the distance margin of the robustness study bounds that.
    """
    return _visible_and_gap(scan, point)[0]


def scan_kernel_args(scan: LaserScan, read_only: bool = False) -> tuple[Any, ...]:
    """A scan as the compiled kernels take it: origin, world angles, directions, ranges, valid
    mask, range_max, full circle; with ``read_only``, every array as a read-only view (a kernel
    then sees one signature, whichever arrays came cached read-only and which fresh)."""
    if read_only:
        ro = read_only_view
        return (
            ro(scan.origin),
            ro(scan.angles),
            ro(scan.directions),
            ro(scan.ranges),
            ro(scan.valid),
            scan.range_max,
            scan.full_circle,
        )
    return (
        scan.origin,
        scan.angles,
        scan.directions,
        scan.ranges,
        scan.valid,
        scan.range_max,
        scan.full_circle,
    )


def read_only_view(array: np.ndarray) -> np.ndarray:
    """A read-only view of ``array`` (itself when it is one)."""
    if not array.flags.writeable:
        return array
    view = array.view()
    view.setflags(write=False)
    return view


def _visible_and_gap(scan: LaserScan, point: np.ndarray) -> tuple[float, float]:
    """(visible distance at point, widest angle between consecutive valid beams)."""
    return _visible_distance_kernel(*scan_kernel_args(scan), np.asarray(point, dtype=float)[:2])


#: Chords of the body's arc round a partial field of view's unseen sector.
_ARC_VERTICES = 15


@numba.njit(cache=True)
def _scan_polygon(
    origin: np.ndarray,
    angles: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    full_circle: bool,
    body: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """The visibility polygon V of a scan (vertices relative to the origin: valid beam end
    points in angular order, and for a partial field of view the origin or, with ``body`` > 0,
    an arc of that radius round the unseen sector — the robot's own body, free of obstacles
    while it is not in collision; k vertices) and the widest angular gap between consecutive
    valid beams (dropouts widen it)."""
    n = angles.shape[0]
    gap = 0.0
    first, last = -1, -1
    for j in range(n):
        if valid[j]:
            if last >= 0:
                gap = max(gap, angles[j] - angles[last])
            else:
                first = j
            last = j
    if first < 0 or first == last:
        gap = 2.0 * math.pi
    elif full_circle:
        gap = max(gap, angles[first] + 2.0 * math.pi - angles[last])
    xs = np.empty(n + 2 + _ARC_VERTICES)
    ys = np.empty(n + 2 + _ARC_VERTICES)
    k = 0
    if not full_circle:
        if body > 0.0 and first >= 0:
            # The arc's vertices lie on the body's circle, so its chords are inside the body.
            start = angles[last]
            sweep = angles[first] + 2.0 * math.pi - start
            for i in range(_ARC_VERTICES + 1):
                a = start + sweep * i / _ARC_VERTICES
                xs[k], ys[k] = body * math.cos(a), body * math.sin(a)
                k += 1
        else:
            xs[k], ys[k] = 0.0, 0.0
            k += 1
    for j in range(n):
        if not valid[j]:
            continue
        r = ranges[j] if ranges[j] <= max_range else max_range
        xs[k] = r * dirs[j, 0]
        ys[k] = r * dirs[j, 1]
        k += 1
    return xs, ys, k, gap


@numba.njit(cache=True)
def _polygon_visible_distance(
    xs: np.ndarray, ys: np.ndarray, k: int, qx: float, qy: float, max_range: float
) -> float:
    """The radius of the largest disc around q (relative to the origin) inside V, capped at
    β − ‖q‖; 0 outside V."""
    cap = max_range - math.sqrt(qx * qx + qy * qy)
    if cap <= 0.0 or k < 2:
        return 0.0
    # The least squared distance, one square root at the end (sqrt is monotone and correctly
    # rounded), each edge's box first (edge_distance2).
    best2 = math.inf
    inside = False
    for i in range(k):
        best2 = edge_distance2(xs, ys, k, i, qx, qy, best2)
        # Even-odd rule for the polygon containment test.
        ax, ay = xs[i], ys[i]
        j = i + 1 if i + 1 < k else 0
        bx, by = xs[j], ys[j]
        if (ay > qy) != (by > qy):
            x_cross = ax + (qy - ay) * (bx - ax) / (by - ay)
            if qx < x_cross:
                inside = not inside
    return min(cap, math.sqrt(best2)) if inside else 0.0


@numba.njit(cache=True)
def _visible_distance_kernel(
    origin: np.ndarray,
    angles: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    full_circle: bool,
    point: np.ndarray,
    body: float = 0.0,
) -> tuple[float, float]:
    xs, ys, k, gap = _scan_polygon(
        origin, angles, dirs, ranges, valid, max_range, full_circle, body
    )
    d = _polygon_visible_distance(xs, ys, k, point[0] - origin[0], point[1] - origin[1], max_range)
    return d, gap


def max_beam_gap(scan: LaserScan) -> float:
    """The widest angle between two consecutive valid beams (dropouts widen it)."""
    a = scan.angles[scan.valid]
    if len(a) < 2:
        return 2.0 * math.pi
    gaps = np.diff(a)
    widest = float(gaps.max())
    if scan.full_circle:
        widest = max(widest, float(a[0] + 2.0 * math.pi - a[-1]))
    return widest


def beam_gap_margin(gap: float, trusted_range: float) -> float:
    """The earlier gap margin 2R·sin(δ/2) (thickness only; kept for comparison).

    Its lemma assumed every obstacle point lies in a disc of diameter m inside the obstacle,
    which no corner point does: a tip between two beams reaches past it (issue 16). The
    estimator now uses :func:`corner_gap_margin` under the world assumption of
    docs/lidar_estimate.md.
    """
    return 2.0 * trusted_range * math.sin(0.5 * min(gap, math.pi))


def corner_gap_margin(gap: float, trusted_range: float, min_corner: float) -> float:
    """Distance margin m = R·sin δ / sin(min(α − δ, π/2)) for beams δ apart trusted out to R,
    when every obstacle boundary point is the apex of a sector of angle α >= 2δ inside the
    obstacle (docs/lidar_estimate.md, lemma 1); inf when α < 2δ."""
    if not (min_corner >= 2.0 * gap and gap < 0.5 * math.pi):
        return math.inf
    if gap <= 0.0:
        return 0.0
    return trusted_range * math.sin(gap) / math.sin(min(min_corner - gap, 0.5 * math.pi))


def sector_radius(min_corner: float, min_width: float) -> float:
    """The radius H of the sector of angle α that fits at every boundary point of an obstacle
    whose boundary points each see a disc of diameter w inside it under an angle >= α
    (docs/lidar_estimate.md, lemma 2): H = (w/2)·cos(α/2)·min(2, 1/sin(α/2))."""
    half = 0.5 * min_corner
    return 0.5 * min_width * math.cos(half) * min(2.0, 1.0 / math.sin(half))


def certified_range(gap: float, min_corner: float, sector: float) -> float:
    """The largest trusted range R at which the margin of :func:`corner_gap_margin` stays
    within the sector radius H (so the sector reaches a beam): H·sin(min(α − δ, π/2))/sin δ;
    0 when α < 2δ."""
    if not (min_corner >= 2.0 * gap and gap < 0.5 * math.pi):
        return 0.0
    if gap <= 0.0:
        return math.inf
    return sector * math.sin(min(min_corner - gap, 0.5 * math.pi)) / math.sin(gap)


@dataclass(frozen=True, eq=False)
class LidarDistanceSensor:
    """The paper's sensing (§6): a lidar at y; d_s(g) from the current scan.

    ``distance`` = visible distance at g (see :func:`visible_distance`), capped by
    ``trusted_range`` - ‖g - y‖ (β by default), minus the footprint radius, a fixed ``margin``,
    ``noise_k``·σ for range noise (each polygon vertex moves by at most the noise), and, with
    ``gap_margin``, :func:`corner_gap_margin` for the widest gap of the scan; truncated at β.

    With ``gap_margin`` the estimate is a lower bound of the true clearance under the world
    assumption (``min_corner`` α [rad], ``min_width`` w [m]; docs/lidar_estimate.md): every
    obstacle boundary point sees a disc of diameter w inside the obstacle, with the convex hull
    of point and disc inside too, under an angle >= α. The scan is trusted out to the trusted
    range or :func:`certified_range`, whichever is shorter (a thin world or a scan with wide
    gaps, e.g. dropouts, is trusted less far).
    """

    world: RayCastable | None
    lidar: LidarParams = LidarParams()
    footprint_radius: float = 0.0
    margin: float = 0.0
    gap_margin: bool = False
    trusted_range: float | None = None
    noise_k: float = 0.0
    min_corner: float = math.radians(45.0)
    min_width: float = 0.1
    #: A disc (x, y, radius) known to hold no obstacle before any scan — the start and its
    #: stated clearance; radius 0: none.
    known_free: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Scans per second (None: one every control period) and the delay [s] from a scan's
    #: stamp to its first use; in a static world with an exact pose an older scan still bounds
    #: the clearance from below, so both cost liveness, not safety (docs/lidar_estimate.md).
    scan_rate: float | None = None
    latency: float = 0.0
    #: The pose estimate's error bounds (position [m], heading [rad]): the scan is placed in the
    #: world by the estimate, so each point of it may be off by ε_p + ε_θ·(its range) —
    #: subtracted out to the scan's reach (docs/moving_governor.md, "pose error").
    pose_error: tuple[float, float] = (0.0, 0.0)
    #: The obstacles' speed bound v̄_o [m/s]: over a sweep of T s a mover shifts by up to
    #: v̄_o·T against the newest beam, which the estimate takes like the lidar's own motion
    #: (docs/moving_obstacles.md); 0 in a static world.
    obstacle_speed: float = 0.0

    def __post_init__(self) -> None:
        check_nonnegative("world.max_obstacle_speed", self.obstacle_speed, "m/s", "e.g. 2")
        if self.trusted_range is not None and not 0 < self.trusted_range <= self.lidar.max_range:
            raise InvalidParameterError(
                "sensing.trusted_range", "must be in (0, β]", self.trusted_range, ""
            )
        if not self.margin >= 0 or not self.noise_k >= 0:
            raise InvalidParameterError("sensing.margin", "margins must be >= 0", None, "")
        if not 0 < self.min_corner <= math.pi:
            raise InvalidParameterError(
                "sensing.min_corner_deg",
                "must be in (0, 180]",
                round(math.degrees(self.min_corner), 6),
                "the least corner angle of any obstacle, e.g. 45",
            )
        if not (math.isfinite(self.min_width) and self.min_width > 0):
            raise InvalidParameterError(
                "sensing.min_obstacle_width",
                "must be > 0",
                self.min_width,
                "the least width of any obstacle [m], e.g. 0.1",
            )
        if self.scan_rate is not None and not (
            math.isfinite(self.scan_rate) and self.scan_rate > 0
        ):
            raise InvalidParameterError(
                "sensing.scan_rate", "must be a finite number > 0 [Hz]", self.scan_rate, "e.g. 40"
            )
        check_nonnegative("sensing.latency", self.latency, "s", "e.g. 0.025")
        step = self.lidar.angle_step
        if self.gap_margin and self.min_corner < 2.0 * step:
            raise InvalidParameterError(
                "sensing.n_beams",
                f"beams {math.degrees(step):.3g}° apart cannot certify corners of "
                f"{math.degrees(self.min_corner):.3g}° (sensing.min_corner_deg): "
                "a tip can hide between two beams",
                self.lidar.n_beams,
                f"use beams at most {math.degrees(self.min_corner) / 2:.3g}° apart, or a "
                "larger sensing.min_corner_deg if the world allows it",
            )

    @property
    def world_assumption(self) -> tuple[float, float]:
        """(α [rad], w [m]) the estimate assumes of every obstacle (docs/lidar_estimate.md)."""
        return self.min_corner, self.min_width

    @property
    def certified_reach(self) -> float:
        """How far the scan is trusted at the nominal beam spacing (:meth:`reach`)."""
        return self.reach(self.lidar.angle_step)

    def reach(self, gap: float) -> float:
        """How far a scan whose widest beam gap is ``gap`` is trusted: the trusted range, or
        less when the world assumption's sector is too short for it (:func:`certified_range`);
        the trusted range itself without the gap margin."""
        c = self.estimator_constants
        if not self.gap_margin:
            return float(c[2])
        return min(float(c[2]), certified_range(gap, float(c[5]), float(c[6])))

    @property
    def sensing_range(self) -> float:
        return self.lidar.max_range

    def sense(
        self,
        position: np.ndarray,
        step: int = 0,
        seed: int | None = None,
        stamp: float = 0.0,
        heading: float = 0.0,
        beam_poses: np.ndarray | None = None,
    ) -> LaserScan:
        """A scan from ``position``; a partial field of view is turned by ``heading``;
        ``beam_poses``: each beam's own pose over a moving sweep (:func:`scan`)."""
        if self.world is None:
            raise InvalidParameterError(
                "sensing.world",
                "this sensor has no world to scan",
                None,
                "feed real LaserScan messages to distance(), or give a world",
            )
        return scan(self.world, position, self.lidar, step, seed, stamp, heading, beam_poses)

    def subtracted(self, gap: float) -> float:
        """Everything taken off the visible distance when the widest beam gap is ``gap``."""
        c = self.estimator_constants
        if not self.gap_margin:
            return float(c[0])
        reach = self.reach(gap)
        return float(c[0] + (corner_gap_margin(gap, reach, float(c[5])) if reach > 0 else 0.0))

    @property
    def nominal_margin(self) -> float:
        """:meth:`subtracted` for the nominal beam spacing (no dropouts)."""
        return self.subtracted(self.lidar.angle_step)

    @cached_property
    def estimator_constants(self) -> np.ndarray:
        """[fixed margin, gap margin on (1/0), trusted range R, clip at R (1/0), β, α, sector
        radius H, body radius, known-free disc x, y, radius, pose error ε_p, ε_θ, noise margin,
        sweep inset] for :func:`scan_distance_kernel`; :meth:`scan_constants` adds a scan's
        sweep."""
        trusted = self.trusted_range or self.lidar.max_range
        clip = self.trusted_range is not None or self.gap_margin
        fixed = self.footprint_radius + self.margin + self.noise_k * self.lidar.noise_std
        corner, width = self.world_assumption
        sector = sector_radius(corner, width)
        noise = self.noise_k * self.lidar.noise_std
        gap_on, beta, body = float(self.gap_margin), self.lidar.max_range, self.footprint_radius
        kx, ky, kr = self.known_free
        pose_p, pose_h = self.pose_error
        row = [fixed, gap_on, trusted, float(clip), beta, corner, sector, body, kx, ky, kr]
        return np.array([*row, pose_p, pose_h, noise, 0.0])

    def scan_constants(self, scan: LaserScan) -> np.ndarray:
        """:attr:`estimator_constants` for one scan: a lidar that moved over its sweep
        (``scan.sweep_motion`` = (s, φ, s₁, φ₁)) cast each beam from a pose within (s, φ) of
        the scan's, so the scan is displaced as by a pose error (ε_p + s, ε_θ + φ); between
        neighbouring beams the motion (s₁, φ₁) moves a beam by at most η = s₁ + φ₁·R within the
        trusted range R, which lemma 1 takes on the obstacles' sector inset by η: the missed
        point lies η·(1 + 1/sin(α/2)) further and the sector is that much shorter
        (docs/lidar_estimate.md, "sweep")."""
        constants = self.estimator_constants
        s, turn, step, step_turn = scan.sweep_motion
        if self.obstacle_speed > 0.0 and self.lidar.sweep_time > 0.0:
            # The movers' shift over the sweep, against the newest beam: a translation.
            shift = self.obstacle_speed * self.lidar.sweep_time
            s, step = s + shift, step + shift / max(self.lidar.n_beams - 1, 1)
        if scan.full_circle:
            # A full circle closes between its last beam (the newest, at the scan's pose) and
            # its first (the oldest): that pair is as far apart as the whole sweep, (s, φ).
            step, step_turn = max(step, s), max(step_turn, turn)
        moving_free = self.obstacle_speed > 0.0 and float(constants[10]) > 0.0
        if s == 0.0 and turn == 0.0 and step == 0.0 and step_turn == 0.0 and not moving_free:
            return constants
        constants = constants.copy()
        if moving_free:
            # The start's free disc held at t = 0: by the scan's stamp a mover may have come
            # v̄_o·stamp into it (docs/moving_obstacles.md).
            constants[10] = max(float(constants[10]) - self.obstacle_speed * scan.stamp, 0.0)
        constants[11] += s
        constants[12] += turn
        if self.gap_margin:
            corner = float(constants[5])
            inset = (step + step_turn * float(constants[2])) * (1.0 + 1.0 / math.sin(0.5 * corner))
            constants[14] = inset
            constants[6] = max(float(constants[6]) - inset, 0.0)
        return constants

    def shortfall(self, observation: LaserScan, point: np.ndarray) -> tuple[str, str, str]:
        """Why the estimate at ``point`` is <= 0: (the key to change, the reason, the fix)."""
        visible, gap = _visible_distance_kernel(
            *scan_kernel_args(observation),
            np.asarray(point, dtype=float)[:2],
            _body(self.estimator_constants),
        )
        trusted = float(self.estimator_constants[2])
        reach = self.reach(gap)
        margin = self.subtracted(gap)
        taken = (
            f"the margins take {margin:.3g} m (footprint {self.footprint_radius:.3g}, gap "
            f"{margin - float(self.estimator_constants[0]):.3g}, noise and fixed "
            f"{float(self.estimator_constants[0]) - self.footprint_radius:.3g})"
        )
        offset = float(np.linalg.norm(np.asarray(point, dtype=float)[:2] - observation.origin))
        body = self.footprint_radius if self.gap_margin else 0.0
        if not self.lidar.full_circle and visible <= offset + body + 1e-12:
            return (
                "sensing.fov_deg",
                f"a {math.degrees(self.lidar.fov):.4g}° field of view puts the robot on the edge "
                "of what the scan shows free (the unseen sector is not free)",
                "state the free space round the start (sensing.start_clearance, e.g. 0.5), or "
                "use a 360° lidar",
            )
        if reach <= margin:
            key = "sensing.min_obstacle_width" if reach < trusted else "sensing.trusted_range"
            return (
                key,
                f"the scan is trusted out to {reach:.3g} m only and {taken}",
                "use more beams (sensing.n_beams), a larger sensing.min_obstacle_width or "
                "sensing.min_corner_deg if the world allows it, or a smaller footprint",
            )
        return (
            "start",
            f"the nearest obstacle the scan shows is {visible:.3g} m away and {taken}",
            "start further from obstacles",
        )

    def distance(self, observation: LaserScan, point: np.ndarray) -> float:
        return scan_distance_kernel(
            *scan_kernel_args(observation),
            np.asarray(point, dtype=float)[:2],
            self.scan_constants(observation),
        )

    def distances(self, observation: LaserScan, points: np.ndarray) -> np.ndarray:
        """:meth:`distance` at each row of ``points`` (n, >= 2), in one compiled call."""
        return scan_distances_kernel(
            *scan_kernel_args(observation),
            np.ascontiguousarray(points, dtype=float),
            self.scan_constants(observation),
        )


@dataclass(frozen=True, eq=False)
class ScanPolygons:
    """Several scans' visibility polygons, built once for many queries: the largest of their
    estimates at each point (:meth:`LidarDistanceSensor.distances` of each, then the maximum,
    bit for bit) in one compiled call. The moving governor keeps its scan memory so."""

    scans: tuple[LaserScan, ...]
    xs: np.ndarray  # (S, L) vertices relative to each scan's origin
    ys: np.ndarray
    counts: np.ndarray  # (S,) vertices in use
    gaps: np.ndarray  # (S,) widest beam gap
    origins: np.ndarray  # (S, 2)
    max_ranges: np.ndarray  # (S,)
    constants: np.ndarray  # (S, C) :meth:`LidarDistanceSensor.scan_constants`
    #: Each polygon's blocks of edges (safetrack.sensor.polygon_blocks): their bounding boxes,
    #: concatenated (B, 4), and each scan's first block (S + 1).
    boxes: np.ndarray
    boxes_at: np.ndarray

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays as the compiled kernels take them (before the query points)."""
        return (
            self.xs,
            self.ys,
            self.counts,
            self.gaps,
            self.origins,
            self.max_ranges,
            self.constants,
            self.boxes,
            self.boxes_at,
        )

    def distances(self, points: np.ndarray) -> np.ndarray:
        return _polygons_distances_kernel(*self.arrays, np.ascontiguousarray(points, dtype=float))


def scan_polygons(
    sensor: LidarDistanceSensor,
    scans: Sequence[LaserScan],
    cache: dict[int, tuple[LaserScan, Any, LidarDistanceSensor]] | None = None,
) -> ScanPolygons:
    """:class:`ScanPolygons` of ``scans`` (at least one) for ``sensor``'s estimate. ``cache``
    (by the scan's and the sensor's identity) keeps each scan's polygon for the next call: a
    scan memory that gains one scan builds one polygon; the caller's dict is left holding only
    ``scans``."""
    parts = []
    for scan_ in scans:
        held = None if cache is None else cache.get(id(scan_))
        if held is None or held[0] is not scan_ or held[2] is not sensor:
            c = sensor.scan_constants(scan_)
            polygon = _scan_polygon(*scan_kernel_args(scan_), _body(c))
            blocks = polygon_blocks(polygon[0], polygon[1], polygon[2])
            held = (scan_, (polygon, c, blocks), sensor)
        parts.append(held)
    if cache is not None:
        cache.clear()
        cache.update((id(held[0]), held) for held in parts)
    built = [held[1][0] for held in parts]
    constants = [held[1][1] for held in parts]
    boxes = [held[1][2] for held in parts]
    width = max(len(xs) for xs, _, _, _ in built)
    xs = np.zeros((len(built), width))
    ys = np.zeros((len(built), width))
    for i, (x, y, _, _) in enumerate(built):
        xs[i, : len(x)], ys[i, : len(y)] = x, y
    return ScanPolygons(
        tuple(scans),
        xs,
        ys,
        np.array([k for _, _, k, _ in built], dtype=np.int64),
        np.array([gap for _, _, _, gap in built]),
        np.array([s.origin for s in scans], dtype=float).reshape(-1, 2),
        np.array([s.range_max for s in scans], dtype=float),
        np.array(constants),
        np.concatenate(boxes),
        np.concatenate([[0], np.cumsum([len(b) for b in boxes])]).astype(np.int64),
    )


@numba.njit(cache=True)
def one_scan_polygons(
    origin: np.ndarray,
    angles: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    full_circle: bool,
    constants: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """:attr:`ScanPolygons.arrays` of one scan (its :func:`scan_kernel_args` and
    :meth:`LidarDistanceSensor.scan_constants`), built in one compiled call: what
    :func:`scan_polygons` gives for it, without the Python around."""
    xs, ys, k, gap = _scan_polygon(
        origin, angles, dirs, ranges, valid, max_range, full_circle, _body(constants)
    )
    boxes = polygon_blocks(xs, ys, k)
    table = np.empty((1, constants.shape[0]))
    table[0] = constants
    origins = np.empty((1, 2))
    origins[0, 0], origins[0, 1] = origin[0], origin[1]
    return (
        xs.copy().reshape(1, xs.shape[0]),
        ys.copy().reshape(1, ys.shape[0]),
        np.array([k], dtype=np.int64),
        np.array([gap]),
        origins,
        np.array([max_range]),
        table,
        boxes,
        np.array([0, boxes.shape[0]], dtype=np.int64),
    )


_corner_gap_margin_jit = numba.njit(cache=True)(corner_gap_margin)
_certified_range_jit = numba.njit(cache=True)(certified_range)


@numba.njit(cache=True)
def scan_distance_kernel(
    origin: np.ndarray,
    angles: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    full_circle: bool,
    point: np.ndarray,
    constants: np.ndarray,
) -> float:
    """:meth:`LidarDistanceSensor.distance` compiled: the visible distance at ``point``, capped at
    the trusted range, minus the margins, truncated at β (``constants`` from
    :attr:`LidarDistanceSensor.estimator_constants`)."""
    d, gap = _visible_distance_kernel(
        origin, angles, dirs, ranges, valid, max_range, full_circle, point, _body(constants)
    )
    return _estimate(d, gap, origin, point, constants)


@numba.njit(cache=True)
def _body(constants: np.ndarray) -> float:
    """The body radius the polygon may take as free: only with the gap margin's argument."""
    return constants[7] if constants[1] != 0.0 else 0.0


@numba.njit(cache=True)
def missed_point_bound(visible: float, offset: float, k: float, near: float, far: float) -> float:
    """The least distance from q to an obstacle point the scan missed: such a point at range r
    lies within k·r of ∂V (lemma 1) and r ∈ [near, far], so its distance is at least
    min_r max(D − k·r, |r − offset|) (D = ``visible``, ``offset`` = ‖q − o‖); inf when no range
    is left. Piecewise linear in r: the least value is at an end or a breakpoint."""
    if near > far:
        return math.inf
    best = math.inf
    ends = (near, far, offset, (visible + offset) / (1.0 + k))
    for r in ends:
        if near <= r <= far:
            best = min(best, max(visible - k * r, abs(r - offset)))
    if k < 1.0:  # where D − k·r meets offset − r (no such point when k >= 1)
        r = (offset - visible) / (1.0 - k)
        if near <= r <= far:
            best = min(best, max(visible - k * r, abs(r - offset)))
    return best


@numba.njit(cache=True)
def _estimate(
    d: float, gap: float, origin: np.ndarray, point: np.ndarray, constants: np.ndarray
) -> float:
    """The visible distance capped at the trusted range and bounded for what the beams may have
    missed (docs/lidar_estimate.md), less the fixed margins, truncated at β."""
    trusted, k = _gap_terms(gap, constants)
    return _estimate_with(d, trusted, k, origin, point[0], point[1], constants)


@numba.njit(cache=True)
def _gap_terms(gap: float, constants: np.ndarray) -> tuple[float, float]:
    """What of :func:`_estimate` depends on the scan alone: the range the scan is trusted to
    (lemma 1 holds out to where the margin still fits in the obstacles' sector) and lemma 1's
    factor k (the missed point lies within k·r of ∂V at range r)."""
    trusted = constants[2]
    k = math.nan
    if constants[1] != 0.0:
        corner, sector = constants[5], constants[6]
        trusted = min(trusted, _certified_range_jit(gap, corner, sector))
        if trusted > 0.0:
            k = _corner_gap_margin_jit(gap, 1.0, corner)
    return trusted, k


@numba.njit(cache=True)
def _estimate_with(
    d: float,
    trusted: float,
    k: float,
    origin: np.ndarray,
    qx: float,
    qy: float,
    constants: np.ndarray,
) -> float:
    """:func:`_estimate` at the point (qx, qy) given the scan's :func:`_gap_terms` (computed
    once for many points)."""
    fixed, gap_on, clip, beta = constants[0], constants[1], constants[3], constants[4]
    dx = qx - origin[0]
    dy = qy - origin[1]
    offset = math.sqrt(dx * dx + dy * dy)
    if gap_on != 0.0 and trusted > 0.0:
        # Beyond the trusted range the scan certifies nothing; no obstacle lies within the
        # robot's own body.
        d = min(d, missed_point_bound(d, offset, k, constants[7], trusted))
    if clip != 0.0:
        d = min(d, trusted - offset)
    d -= constants[14]  # a moving sweep's neighbouring beams (LidarDistanceSensor.scan_constants)
    pose_p, pose_h = constants[11], constants[12]
    if pose_p > 0.0 or pose_h > 0.0:
        # The scan was placed by an estimate off by (ε_p, ε_θ): an obstacle point at distance ρ
        # from the scan's origin is shown up to ε_p + ε_θ·ρ from where it is, and ρ is at most
        # its distance from q plus ‖q − o‖ + ε_p (docs/moving_governor.md, pose error).
        d = (d - constants[13] - pose_p - pose_h * (offset + pose_p)) / (1.0 + pose_h)
        fixed = fixed - constants[13]
    if constants[10] > 0.0:
        # A disc known free bounds the clearance too (static world): the start's, a statement
        # about the true world, so no estimate's error enters it.
        kx = qx - constants[8]
        ky = qy - constants[9]
        d = max(d, constants[10] - math.sqrt(kx * kx + ky * ky))
    return min(d - fixed, beta)


@numba.njit(cache=True)
def _polygons_distances_kernel(
    xs: np.ndarray,
    ys: np.ndarray,
    counts: np.ndarray,
    gaps: np.ndarray,
    origins: np.ndarray,
    max_ranges: np.ndarray,
    constants: np.ndarray,
    boxes: np.ndarray,
    boxes_at: np.ndarray,
    points: np.ndarray,
) -> np.ndarray:
    """The largest estimate over the scans at each point (:class:`ScanPolygons`), each scan's
    visible distance through its blocks of edges (equal to the loop over every edge)."""
    # Scan by scan (each point's maximum over the scans in the same order as point by point,
    # so the same pruning bounds and the same values): each scan's arrays taken once.
    out = np.full(points.shape[0], -math.inf)
    for s in range(counts.shape[0]):
        xs_s, ys_s, k, cap = xs[s], ys[s], counts[s], max_ranges[s]
        blocks = boxes[boxes_at[s] : boxes_at[s + 1]]
        o, c = origins[s], constants[s]
        ox, oy = o[0], o[1]
        trusted, factor = _gap_terms(gaps[s], c)
        for i in range(points.shape[0]):
            qx, qy = points[i, 0], points[i, 1]
            best = out[i]
            # Only a visible distance whose estimate could beat the best so far matters: the
            # search stops (NaN) at the first edge that proves it cannot.
            d = blocked_visible_distance(
                xs_s,
                ys_s,
                k,
                blocks,
                qx - ox,
                qy - oy,
                cap,
                _least_useful_distance(best, o, qx, qy, c),
            )
            if not math.isnan(d):
                out[i] = max(best, _estimate_with(d, trusted, factor, o, qx, qy, c))
    return out


@numba.njit(cache=True)
def _least_useful_distance(
    best: float, origin: np.ndarray, qx: float, qy: float, constants: np.ndarray
) -> float:
    """A visible distance below which :func:`_estimate` stays under ``best``, whatever the
    gap: the estimate is at most (d − c₁₄ − pose terms)/(1 + ε_θ) − fixed (every cap only
    lowers it), or the known free disc's bound; −inf when nothing can be ruled out. A margin
    of 10⁻⁹ relative keeps rounding on the safe side, so the maximum is the same bit for
    bit."""
    if not best > -math.inf:
        return -math.inf
    dx = qx - origin[0]
    dy = qy - origin[1]
    offset = math.sqrt(dx * dx + dy * dy)
    need = best - 1e-9 * (1.0 + abs(best) + offset)
    pose_p, pose_h = constants[11], constants[12]
    placed = pose_p > 0.0 or pose_h > 0.0
    need += constants[0] - constants[13] if placed else constants[0]
    if constants[10] > 0.0:
        kx = qx - constants[8]
        ky = qy - constants[9]
        if constants[10] - math.sqrt(kx * kx + ky * ky) >= need:
            return -math.inf
    if placed:
        need = need * (1.0 + pose_h) + constants[13] + pose_p + pose_h * (offset + pose_p)
    return need + constants[14]


@numba.njit(cache=True)
def scan_distances_kernel(
    origin: np.ndarray,
    angles: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    full_circle: bool,
    points: np.ndarray,
    constants: np.ndarray,
) -> np.ndarray:
    """:func:`scan_distance_kernel` at each row of ``points``, the polygon and its blocks
    built once."""
    xs, ys, k, gap = _scan_polygon(
        origin, angles, dirs, ranges, valid, max_range, full_circle, _body(constants)
    )
    boxes = polygon_blocks(xs, ys, k)
    trusted, factor = _gap_terms(gap, constants)
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        qx, qy = points[i, 0], points[i, 1]  # (scalars: a view per point costs a reference count)
        d = blocked_visible_distance(xs, ys, k, boxes, qx - origin[0], qy - origin[1], max_range)
        out[i] = _estimate_with(d, trusted, factor, origin, qx, qy, constants)
    return out
