"""Ray casting against obstacle geometry, compiled with numba: exact against circles and polygon
edges, grid traversal (Amanatides & Woo) against rasters.

Beams are uniform in angle: beam j points at ``angle_min + j·step``; a full circle has
``step = 2π/n``. Casting visits only the beams inside each obstacle's angular shadow, so the
cost grows with the beams that hit, not with beams × obstacles.
"""

from __future__ import annotations

import math

import numba
import numpy as np

TWO_PI = 2.0 * math.pi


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
) -> np.ndarray:
    """Ranges of n beams from (ox, oy) to the nearest circle or polygon edge; inf if none within
    max_range. ``edges`` is (E, 4) rows (ax, ay, bx, by)."""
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
                a = angle_min + jj * step
                dx, dy = math.cos(a), math.sin(a)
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
                a = angle_min + jj * step
                dx, dy = math.cos(a), math.sin(a)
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


@numba.njit(cache=True)
def cast_grid(
    ox: float,
    oy: float,
    angle_min: float,
    step: float,
    n: int,
    max_range: float,
    occupied: np.ndarray,
    x0: float,
    y0: float,
    resolution: float,
) -> np.ndarray:
    """Ranges of n beams through a raster (occupied[ix, iy], cell (ix, iy) spans
    [x0 + ix·res, x0 + (ix+1)·res) × …); inf if nothing occupied within max_range. Cells outside
    the raster are free."""
    nx, ny = occupied.shape
    ranges = np.full(n, np.inf)
    gx = (ox - x0) / resolution
    gy = (oy - y0) / resolution
    for j in range(n):
        a = angle_min + j * step
        dx, dy = math.cos(a), math.sin(a)
        ix = int(math.floor(gx))
        iy = int(math.floor(gy))
        step_x = 1 if dx > 0 else -1
        step_y = 1 if dy > 0 else -1
        t_delta_x = abs(resolution / dx) if dx != 0.0 else np.inf
        t_delta_y = abs(resolution / dy) if dy != 0.0 else np.inf
        if dx > 0:
            t_max_x = (ix + 1 - gx) * resolution / dx
        elif dx < 0:
            t_max_x = (gx - ix) * resolution / -dx
        else:
            t_max_x = np.inf
        if dy > 0:
            t_max_y = (iy + 1 - gy) * resolution / dy
        elif dy < 0:
            t_max_y = (gy - iy) * resolution / -dy
        else:
            t_max_y = np.inf
        t = 0.0
        while t <= max_range:
            if 0 <= ix < nx and 0 <= iy < ny and occupied[ix, iy]:
                ranges[j] = t
                break
            if t_max_x < t_max_y:
                t = t_max_x
                t_max_x += t_delta_x
                ix += step_x
            else:
                t = t_max_y
                t_max_y += t_delta_y
                iy += step_y
    return ranges
