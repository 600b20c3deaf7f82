"""Moving obstacles seen by the lidar: compact clusters of a scan's hits, followed from scan to
scan by nearest-neighbour association, their velocities fitted over a short window.

Liveness, not safety: the certificate never reads a track (it assumes only the speed bound
v̄_o, docs/moving_obstacles.md); the moving governor uses tracks to choose which way to go when
a mover is about to meet it (:func:`evasive_velocity`)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numba
import numpy as np

from safetrack.sensor.scan import LaserScan


@dataclass(frozen=True)
class TrackerParams:
    """``max_extent`` [m]: a cluster wider than this is a wall, not tracked; ``gate`` [m]: how
    far a track's predicted centre may be from the cluster it takes; ``window`` [s]: the
    velocity is the mean one over the centres seen this long (once they span half of it);
    ``lost_after`` [s]: a track not seen for this long is dropped; ``max_speed`` [m/s]: fitted
    speeds are clipped to it (the obstacles' bound; inf: none)."""

    max_extent: float = 1.4
    gate: float = 0.6
    window: float = 0.3
    lost_after: float = 0.3
    max_speed: float = math.inf


def scan_clusters(scan: LaserScan, max_extent: float) -> tuple[np.ndarray, np.ndarray]:
    """Compact clusters of the scan's hits: runs of neighbouring beams whose hit points are
    closer than 0.3 m or 2.5 beam spacings at their range, at most ``max_extent`` across.
    Returns each one's centre (k, 2) and radius (k,): a disc seen from the sensor, its radius
    half the cluster's width, its centre that far beyond the nearest hit."""
    mask = scan.hit_mask
    if not np.any(mask):
        return np.zeros((0, 2)), np.zeros(0)
    index = np.flatnonzero(mask)
    ranges = scan.ranges[index]
    points = scan.hits
    increment = abs(scan.angle_increment)
    # The run through the last beam may go on into the first one (decided here, with numpy's
    # norm, so that the kernel needs no BLAS).
    wraps = bool(
        scan.full_circle
        and index[0] == 0
        and index[-1] == scan.n_beams - 1
        and float(np.linalg.norm(points[0] - points[-1]))
        <= max(0.3, 2.5 * min(ranges[0], ranges[-1]) * increment)
    )
    origin = np.asarray(scan.origin, dtype=float)
    return _clusters(points, ranges, index, increment, wraps, origin, max_extent)


@numba.njit(cache=True)
def _clusters(
    points: np.ndarray,
    ranges: np.ndarray,
    index: np.ndarray,
    increment: float,
    wraps: bool,
    origin: np.ndarray,
    max_extent: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`scan_clusters` over the hits (n, 2), their ranges and beam indices."""
    n = index.shape[0]
    starts = np.empty(n, dtype=np.int64)
    runs = 1
    starts[0] = 0
    for i in range(n - 1):
        dx = points[i + 1, 0] - points[i, 0]
        dy = points[i + 1, 1] - points[i, 1]
        limit = max(0.3, 2.5 * min(ranges[i + 1], ranges[i]) * increment)
        # A new run starts at a jump in space or a gap in the beams (a missing return between).
        if np.sqrt(dx * dx + dy * dy) > limit or index[i + 1] - index[i] > 1:
            starts[runs] = i + 1
            runs += 1
    merged = wraps and runs > 1
    # Each run as (first, last, length) in the order they are reported: with a wrap-around the
    # run through the last beam (rolled to the front) joined to the first run, then the rest.
    count = runs - 1 if merged else runs
    first = np.empty(count, dtype=np.int64)
    last = np.empty(count, dtype=np.int64)
    length = np.empty(count, dtype=np.int64)
    if merged:
        end0 = starts[1] - 1 if runs > 1 else n - 1
        first[0], last[0], length[0] = starts[runs - 1], end0, n - starts[runs - 1] + end0 + 1
        for r in range(1, runs - 1):
            first[r], last[r] = starts[r], starts[r + 1] - 1
            length[r] = last[r] - first[r] + 1
    else:
        for r in range(runs):
            first[r] = starts[r]
            last[r] = starts[r + 1] - 1 if r + 1 < runs else n - 1
            length[r] = last[r] - first[r] + 1
    centres = np.empty((count, 2))
    radii = np.empty(count)
    kept = 0
    for r in range(count):
        dx = points[last[r], 0] - points[first[r], 0]
        dy = points[last[r], 1] - points[first[r], 1]
        width = np.sqrt(dx * dx + dy * dy)
        # The run's nearest hit, the first of equal ones.
        best = first[r]
        for m in range(1, length[r]):
            k = (first[r] + m) % n
            if ranges[k] < ranges[best]:
                best = k
        bx = points[best, 0] - origin[0]
        by = points[best, 1] - origin[1]
        norm = np.sqrt(bx * bx + by * by)
        if width <= max_extent and norm > 0.0:
            radius = 0.5 * width
            centres[kept, 0] = points[best, 0] + radius * bx / norm
            centres[kept, 1] = points[best, 1] + radius * by / norm
            radii[kept] = radius
            kept += 1
    return centres[:kept], radii[:kept]


@dataclass
class _Track:
    # Plain floats: a track's arithmetic is a few scalar operations, which numpy's small
    # arrays would make slower, not different.
    times: deque[float] = field(default_factory=deque)
    centres: deque[tuple[float, float]] = field(default_factory=deque)
    radius: float = 0.0
    velocity: tuple[float, float] = (0.0, 0.0)

    def predicted(self, t: float) -> tuple[float, float]:
        (cx, cy), (vx, vy), dt = self.centres[-1], self.velocity, t - self.times[-1]
        return cx + vx * dt, cy + vy * dt


class MoverTracker:
    """Follows the scan's compact clusters over time (see :func:`scan_clusters`)."""

    def __init__(self, params: TrackerParams) -> None:
        self.params = params
        self._tracks: list[_Track] = []
        self._last_stamp = -math.inf

    def update(self, scan: LaserScan | None) -> bool:
        """Take a new scan; whether it was new (None, or a scan no newer than the last taken —
        the one that stands between a slow lidar's scans — changes nothing)."""
        if scan is None or scan.stamp <= self._last_stamp:
            return False
        t = float(scan.stamp)
        self._last_stamp = t
        p = self.params
        centres, radii = scan_clusters(scan, p.max_extent)
        tracks = [k for k in self._tracks if t - k.times[-1] <= p.lost_after]
        taken = np.zeros(len(centres), dtype=bool)
        if tracks and len(centres):
            predicted = np.array([k.predicted(t) for k in tracks])
            gaps = np.linalg.norm(predicted[:, None, :] - centres[None, :, :], axis=2)
            # Greedy: the closest pairs first.
            for flat in np.argsort(gaps, axis=None):
                i, j = divmod(int(flat), len(centres))
                if gaps[i, j] > p.gate:
                    break
                if taken[j] or tracks[i].times[-1] == t:
                    continue
                taken[j] = True
                self._extend(tracks[i], t, centres[j], float(radii[j]))
        for j in np.flatnonzero(~taken):
            track = _Track(radius=float(radii[j]))
            track.times.append(t)
            track.centres.append((float(centres[j, 0]), float(centres[j, 1])))
            tracks.append(track)
        self._tracks = tracks
        return True

    def _extend(self, track: _Track, t: float, centre: np.ndarray, radius: float) -> None:
        p = self.params
        cx, cy = float(centre[0]), float(centre[1])
        track.times.append(t)
        track.centres.append((cx, cy))
        track.radius = max(track.radius, radius)
        while t - track.times[0] > p.window:
            track.times.popleft()
            track.centres.popleft()
        span = t - track.times[0]
        if span < 0.5 * p.window:
            return
        first = track.centres[0]
        vx, vy = (cx - first[0]) / span, (cy - first[1]) / span
        speed = math.sqrt(vx * vx + vy * vy)
        if speed > p.max_speed:
            scale = p.max_speed / speed
            vx, vy = vx * scale, vy * scale
        track.velocity = (vx, vy)

    def movers(self, t: float, min_speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tracks seen in the last ``lost_after`` and faster than ``min_speed``: their centres
        predicted to time t (k, 2), velocities (k, 2) and radii (k,)."""
        chosen = [
            k
            for k in self._tracks
            if k.velocity[0] * k.velocity[0] + k.velocity[1] * k.velocity[1] > min_speed * min_speed
        ]
        if not chosen:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
        return (
            np.array([k.predicted(t) for k in chosen]),
            np.array([k.velocity for k in chosen]),
            np.array([k.radius for k in chosen]),
        )


@numba.njit(cache=True)
def closest_approach(ox: float, oy: float, vx: float, vy: float, t0: float, t1: float) -> float:
    """min over t in [t0, t1] of ‖(ox, oy) + (vx, vy)·t‖: how near an offset comes under a
    relative velocity."""
    a = vx * vx + vy * vy
    t = -(ox * vx + oy * vy) / a if a > 0.0 else t0
    t = min(max(t, t0), t1)
    nx, ny = ox + vx * t, oy + vy * t
    return math.sqrt(nx * nx + ny * ny)


@numba.njit(cache=True)
def mover_danger(
    position: np.ndarray,
    velocities: np.ndarray,
    go_time: float,
    horizon: float,
    centres: np.ndarray,
    mover_velocities: np.ndarray,
    reach: np.ndarray,
) -> np.ndarray:
    """How far [m] the nearest tracked mover comes inside its ``reach`` (k,) of a robot that
    leaves ``position`` at each of ``velocities`` (n, 2), holds it for ``go_time`` and then
    stands until ``horizon`` (the certificate may stop it any time: a motion that outruns a
    mover is no escape), the movers at constant velocity: (n,), 0 where none does."""
    out = np.zeros(velocities.shape[0])
    for i in range(velocities.shape[0]):
        vx, vy = velocities[i, 0], velocities[i, 1]
        worst = 0.0
        for j in range(centres.shape[0]):
            ox, oy = centres[j, 0] - position[0], centres[j, 1] - position[1]
            mx, my = mover_velocities[j, 0], mover_velocities[j, 1]
            going = closest_approach(ox, oy, mx - vx, my - vy, 0.0, go_time)
            # Standing at position + v·go_time: the offset is c − p − v·go_time + v_m·t.
            standing = closest_approach(
                ox - go_time * vx, oy - go_time * vy, mx, my, go_time, horizon
            )
            worst = max(worst, max(reach[j] - min(going, standing), 0.0))
        out[i] = worst
    return out


def evasive_velocity(
    position: np.ndarray,
    wanted: np.ndarray,
    centres: np.ndarray,
    mover_velocities: np.ndarray,
    reach: np.ndarray,
    horizon: float,
    speed: float,
    previous: np.ndarray | None = None,
    directions: int = 24,
) -> np.ndarray | None:
    """A velocity that keeps the robot out of every tracked mover's way (a sampled velocity
    obstacle), or None to go on at ``wanted``. Candidates are ``wanted``, rest and
    ``directions`` headings at ¼…1 × ``speed``, each held for half the ``horizon`` and then
    stopped, checked until twice the horizon (:func:`mover_danger`). Of those within 5 cm of
    the least danger, the nearest to the ``previous`` evasive velocity wins (so that the choice
    does not flip from decision to decision), else the nearest to ``wanted``; None when
    ``wanted`` is among them (after an evasion: only when it meets no mover at all)."""
    # A mover farther than it and the robot can close in the checked time endangers no
    # candidate: leaving it out changes nothing.
    reach_out = (
        reach
        + 2.0 * horizon * np.linalg.norm(mover_velocities, axis=1)
        + 0.5 * horizon * max(speed, float(np.linalg.norm(wanted)))
    )
    near_enough = np.linalg.norm(centres - position, axis=1) <= reach_out * (1.0 + 1e-9)
    if not np.any(near_enough):
        return None
    centres, mover_velocities = centres[near_enough], mover_velocities[near_enough]
    reach = reach[near_enough]
    checked = (0.5 * horizon, 2.0 * horizon, centres, mover_velocities, reach)
    # Going on as wanted endangers nothing: no other candidate can do better.
    if float(mover_danger(position, wanted[None, :], *checked)[0]) <= 0.0:
        return None
    angles = 2.0 * np.pi * np.arange(directions) / directions
    unit = np.column_stack([np.cos(angles), np.sin(angles)])
    speeds = speed * np.array([0.25, 0.5, 0.75, 1.0])
    candidates = np.vstack(
        [wanted[None, :], np.zeros((1, 2)), (speeds[:, None, None] * unit[None]).reshape(-1, 2)]
    )
    danger = mover_danger(position, candidates, *checked)
    near = danger <= float(np.min(danger)) + 0.05
    target = wanted if previous is None else previous
    cost = np.where(near, np.linalg.norm(candidates - target, axis=1), np.inf)
    # (without a previous choice the wanted velocity, when near the least danger, costs 0)
    best = int(np.argmin(cost))
    return None if best == 0 else candidates[best]
