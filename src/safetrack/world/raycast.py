"""Ray casting against obstacle geometry, compiled with numba: exact against circles and polygon
edges, grid traversal (Amanatides & Woo) against rasters.

Beams are uniform in angle: beam j points at ``angle_min + j·step``; a full circle has
``step = 2π/n``. Casting visits only the beams inside each obstacle's angular shadow, so the
cost grows with the beams that hit, not with beams × obstacles. A full circle's beam
directions are the same every scan: :func:`beam_trig` keeps them, computed as the casts would.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

TWO_PI = 2.0 * math.pi
#: No kept directions: the cast computes each beam's own (a partial field of view turns).
NO_TRIG = np.zeros(0)
NO_TRIG.setflags(write=False)


@numba.njit(cache=True)
def _beam_trig(angle_min: float, step: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    cosines, sines = np.empty(n), np.empty(n)
    for j in range(n):
        cosines[j], sines[j] = _beam_direction(NO_TRIG, NO_TRIG, angle_min, step, j)
    return cosines, sines


@functools.lru_cache(maxsize=16)
def _kept_trig(angle_min: float, step: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    cosines, sines = _beam_trig(angle_min, step, n)
    cosines.setflags(write=False)
    sines.setflags(write=False)
    return cosines, sines


def beam_trig(angle_min: float, step: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) of each beam's angle ``angle_min + j·step`` for a full circle, the casts'
    own arithmetic bit for bit and kept across scans (its angles never change); otherwise
    :data:`NO_TRIG` twice, and the cast computes the directions it visits."""
    if abs(step * n - TWO_PI) < 1e-9:
        return _kept_trig(angle_min, step, n)
    return NO_TRIG, NO_TRIG


@numba.njit(cache=True, inline="always")
def _beam_direction(
    cosines: np.ndarray, sines: np.ndarray, angle_min: float, step: float, j: int
) -> tuple[float, float]:
    """Beam j's unit vector: kept, or computed when none are."""
    if cosines.shape[0]:
        return cosines[j], sines[j]
    a = angle_min + j * step
    return math.cos(a), math.sin(a)


@numba.njit(cache=True)
def _wrap_0_2pi(a: float) -> float:
    a = a % TWO_PI
    return a + TWO_PI if a < 0.0 else a


@numba.njit(cache=True)
def _beam_range_indices(
    start: float, span: float, angle_min: float, step: float, n: int, full: bool
) -> tuple[int, int, int, int]:
    """Beam index ranges [j0, j1] and [k0, k1] (possibly empty) within [start, start + span]."""
    rel = _wrap_0_2pi(start - angle_min)
    j0 = int(math.ceil(rel / step - 1e-12))
    j1 = int(math.floor((rel + span) / step + 1e-12))
    if full:
        return j0, j1, 0, -1
    # Partial field of view: beams live in [0, n-1]; the shadow may wrap below angle_min.
    k0 = int(math.ceil((rel - TWO_PI) / step - 1e-12))
    k1 = int(math.floor((rel + span - TWO_PI) / step + 1e-12))
    return max(j0, 0), min(j1, n - 1), max(k0, 0), min(k1, n - 1)


@numba.njit(cache=True)
def cast_shapes(
    ox: float,
    oy: float,
    angle_min: float,
    step: float,
    n: int,
    max_range: float,
    centers: np.ndarray,
    radii: np.ndarray,
    edges: np.ndarray,
    cosines: np.ndarray,
    sines: np.ndarray,
) -> np.ndarray:
    """Ranges of n beams from (ox, oy) to the nearest circle or polygon edge; inf if none within
    max_range. ``edges`` is (E, 4) rows (ax, ay, bx, by); ``cosines``, ``sines``: the beams'
    directions from :func:`beam_trig` (or none)."""
    full = abs(step * n - TWO_PI) < 1e-9
    ranges = np.full(n, np.inf)
    for k in range(radii.shape[0]):
        cx = centers[k, 0] - ox
        cy = centers[k, 1] - oy
        dist2 = cx * cx + cy * cy
        r = radii[k]
        if dist2 <= r * r:
            ranges[:] = 0.0
            return ranges
        dist = math.sqrt(dist2)
        if dist - r > max_range:
            continue
        half = math.asin(r / dist)
        j0, j1, k0, k1 = _beam_range_indices(
            math.atan2(cy, cx) - half, 2.0 * half, angle_min, step, n, full
        )
        for lo, hi in ((j0, j1), (k0, k1)):
            for j in range(lo, hi + 1):
                jj = j % n
                dx, dy = _beam_direction(cosines, sines, angle_min, step, jj)
                b = dx * cx + dy * cy
                disc = b * b - (dist2 - r * r)
                if disc < 0.0 or b <= 0.0:
                    continue
                t = b - math.sqrt(disc)
                if t < ranges[jj]:
                    ranges[jj] = t
    for e in range(edges.shape[0]):
        ax = edges[e, 0] - ox
        ay = edges[e, 1] - oy
        bx = edges[e, 2] - ox
        by = edges[e, 3] - oy
        ex, ey = bx - ax, by - ay
        len2 = ex * ex + ey * ey
        if len2 == 0.0:
            continue
        # Cull edges wholly beyond range.
        u = min(max(-(ax * ex + ay * ey) / len2, 0.0), 1.0)
        px, py = ax + u * ex, ay + u * ey
        if px * px + py * py > max_range * max_range:
            continue
        aa = math.atan2(ay, ax)
        span = math.atan2(by, bx) - aa
        if span > math.pi:
            span -= TWO_PI
        elif span < -math.pi:
            span += TWO_PI
        start = aa if span >= 0.0 else aa + span
        j0, j1, k0, k1 = _beam_range_indices(start, abs(span), angle_min, step, n, full)
        for lo, hi in ((j0, j1), (k0, k1)):
            for j in range(lo, hi + 1):
                jj = j % n
                dx, dy = _beam_direction(cosines, sines, angle_min, step, jj)
                denom = dx * ey - dy * ex
                if denom == 0.0:
                    continue
                t = (ax * ey - ay * ex) / denom
                s = (ax * dy - ay * dx) / denom
                if t >= 0.0 and -1e-12 <= s <= 1.0 + 1e-12 and t < ranges[jj]:
                    ranges[jj] = t
    for j in range(n):
        if ranges[j] > max_range:
            ranges[j] = np.inf
    return ranges


#: Raster cells per side of a jump tile: 8 × 8 one-byte cells fill one 64-byte cache line.
TILE = 8
#: The longest jump a tile cell stores, in cells (its byte holds jump + 1; 0 is occupied).
MAX_JUMP_CELLS = 254


def raster_jump_tiles(occupied: np.ndarray, center_distance_cells: np.ndarray) -> np.ndarray:
    """The raster as :func:`cast_grid` reads it: one byte a cell, 0 where occupied, else
    1 + the whole cells a beam may jump from any point of the cell, floor(D − 1.5) for D the
    distance (in cells) from its centre to the nearest occupied centre, at most
    :data:`MAX_JUMP_CELLS`; stored in TILE × TILE tiles, row after row of tiles, so that a
    beam's neighbouring cells share a cache line. Cells past the raster's edge are free with
    no jump.

    No occupied square is nearer than D − √2 to a point of the cell (half a diagonal at each
    end), and floor(D − 1.5) ≤ D − 1.5 < D − √2, so a jump never reaches an occupied square
    and lands ≥ 0.08 cells clear of one. D is the square root of an integer, never a whole
    number plus ½, so the floor has no rounding tie."""
    nx, ny = occupied.shape
    jump = np.floor(np.minimum(center_distance_cells, MAX_JUMP_CELLS + 2.0) - 1.5)
    cell = np.where(occupied, 0, 1 + np.clip(jump, 0, MAX_JUMP_CELLS)).astype(np.uint8)
    tx, ty = -(-nx // TILE), -(-ny // TILE)
    padded = np.ones((tx * TILE, ty * TILE), dtype=np.uint8)
    padded[:nx, :ny] = cell
    tiles = padded.reshape(tx, TILE, ty, TILE).transpose(0, 2, 1, 3)
    return np.ascontiguousarray(tiles).reshape(-1)


@numba.njit(cache=True, inline="always")
def _tile_cell(tiles: np.ndarray, tiles_y: int, ix: int, iy: int) -> int:
    """The byte of cell (ix, iy) in :func:`raster_jump_tiles`' layout."""
    tile = (ix >> 3) * tiles_y + (iy >> 3)
    return tiles[(tile << 6) | ((ix & 7) << 3) | (iy & 7)]


@numba.njit(cache=True)
def cast_grid(
    ox: float,
    oy: float,
    angle_min: float,
    step: float,
    n: int,
    max_range: float,
    tiles: np.ndarray,
    nx: int,
    ny: int,
    x0: float,
    y0: float,
    resolution: float,
    cosines: np.ndarray,
    sines: np.ndarray,
) -> np.ndarray:
    """Ranges of n beams through an nx × ny raster given as :func:`raster_jump_tiles` (cell
    (ix, iy) spans [x0 + ix·res, x0 + (ix+1)·res) × …); inf if nothing occupied within
    max_range. Cells outside the raster are free.

    Cell by cell (Amanatides–Woo traversal, each boundary time measured from the beam's origin),
    but where a cell's byte allows a jump of two cells or more, the beam jumps. A jump never
    reaches an occupied square, so each range is the boundary time at which the beam enters the
    first occupied cell it crosses, whatever the jumps were."""
    tiles_y = -(-ny // TILE)
    ranges = np.full(n, np.inf)
    res = resolution
    for j in range(n):
        dx, dy = _beam_direction(cosines, sines, angle_min, step, j)
        step_x = 1 if dx > 0 else -1
        step_y = 1 if dy > 0 else -1
        ix = int(math.floor((ox - x0) / res))
        iy = int(math.floor((oy - y0) / res))
        t = 0.0
        t_max_x = _boundary_time(ox, x0, res, ix, dx)
        t_max_y = _boundary_time(oy, y0, res, iy, dy)
        while t <= max_range:
            if 0 <= ix < nx and 0 <= iy < ny:
                cell = _tile_cell(tiles, tiles_y, ix, iy)
                if cell == 0:
                    ranges[j] = t
                    break
                if cell > 2:
                    t += (cell - 1) * res
                    if t > max_range:
                        break
                    ix = int(math.floor((ox + t * dx - x0) / res))
                    iy = int(math.floor((oy + t * dy - y0) / res))
                    t_max_x = _boundary_time(ox, x0, res, ix, dx)
                    t_max_y = _boundary_time(oy, y0, res, iy, dy)
                    continue
            elif (
                (ix < 0 and dx <= 0.0)
                or (ix >= nx and dx >= 0.0)
                or (iy < 0 and dy <= 0.0)
                or (iy >= ny and dy >= 0.0)
            ):
                break  # outside the raster and moving away from it: nothing left to hit
            # (never back in time: after a jump, the cell of a point that rounding put on the
            # near side of a boundary the beam has crossed has that boundary behind it — a
            # beam along a cell edge, cos = −1.8e-16, from an origin on the edge stepped back
            # to t = 0 and jumped to the same point for ever)
            if t_max_x < t_max_y:
                t = max(t, t_max_x)
                ix += step_x
                t_max_x = _boundary_time(ox, x0, res, ix, dx)
            else:
                t = max(t, t_max_y)
                iy += step_y
                t_max_y = _boundary_time(oy, y0, res, iy, dy)
    return ranges


@numba.njit(cache=True, inline="always")
def _boundary_time(o: float, x0: float, res: float, i: int, d: float) -> float:
    """Beam parameter at which a beam from o along d leaves cell column/row i."""
    if d > 0.0:
        return (x0 + (i + 1) * res - o) / d
    if d < 0.0:
        return (x0 + i * res - o) / d
    return np.inf


@numba.njit(cache=True)
def cast_discs_per_beam(
    origins: np.ndarray,
    angles: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    max_range: float,
) -> np.ndarray:
    """Ranges of beams j (from ``origins[j]`` at world angle ``angles[j]``) to discs whose
    centres are ``centres[j]`` (n, m, 2) at that beam's own time; inf: no hit within range.
    A beam from inside a disc reads 0."""
    n = angles.shape[0]
    ranges = np.full(n, np.inf)
    for j in range(n):
        dx, dy = math.cos(angles[j]), math.sin(angles[j])
        for k in range(radii.shape[0]):
            cx = centres[j, k, 0] - origins[j, 0]
            cy = centres[j, k, 1] - origins[j, 1]
            r = radii[k]
            c = cx * cx + cy * cy - r * r
            if c <= 0.0:
                ranges[j] = 0.0
                break
            b = dx * cx + dy * cy
            disc = b * b - c
            if disc < 0.0 or b <= 0.0:
                continue
            t = b - math.sqrt(disc)
            if t < ranges[j]:
                ranges[j] = t
        if ranges[j] > max_range:
            ranges[j] = np.inf
    return ranges
