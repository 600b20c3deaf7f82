"""A* on an 8-connected grid with Euclidean step costs and the octile heuristic (admissible and
consistent), compiled with numba. pyastar2d is the alternative the benchmark measures: its
diagonal steps cost the same as straight ones, so its paths are shortest in the wrong metric.
"""

from __future__ import annotations

import math

import numba
import numpy as np

SQRT2 = math.sqrt(2.0)


@numba.njit(cache=True)
def _heap_push(keys: np.ndarray, vals: np.ndarray, size: int, key: float, val: int) -> int:
    i = size
    keys[i] = key
    vals[i] = val
    while i > 0:
        parent = (i - 1) >> 1
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        vals[parent], vals[i] = vals[i], vals[parent]
        i = parent
    return size + 1


@numba.njit(cache=True)
def _heap_pop(keys: np.ndarray, vals: np.ndarray, size: int) -> tuple[float, int, int]:
    key, val = keys[0], vals[0]
    size -= 1
    keys[0] = keys[size]
    vals[0] = vals[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and keys[left + 1] < keys[left]:
            child = left + 1
        if keys[i] <= keys[child]:
            break
        keys[child], keys[i] = keys[i], keys[child]
        vals[child], vals[i] = vals[i], vals[child]
        i = child
    return key, val, size


@numba.njit(cache=True)
def astar_grid(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    """Cells (k, 2) of a least-cost 8-connected path from start to goal; empty if none.

    ``cost[ix, iy]`` >= 1 is the price per metre of entering a cell, inf for impassable. A step
    costs its length (1 or √2 cells) times the cost of the cell entered; a diagonal step may not
    cut between two impassable cells; the start cell may be impassable (the search only leaves
    it)."""
    nx, ny = cost.shape
    n = nx * ny
    sx, sy = start
    gx, gy = goal
    if not (0 <= gx < nx and 0 <= gy < ny) or not np.isfinite(cost[gx, gy]):
        return np.zeros((0, 2), dtype=np.int64)
    if not (0 <= sx < nx and 0 <= sy < ny):
        return np.zeros((0, 2), dtype=np.int64)
    g_cost = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    cap = 8 * n + 8
    keys = np.empty(cap)
    vals = np.empty(cap, dtype=np.int64)
    s = sx * ny + sy
    goal_idx = gx * ny + gy
    g_cost[s] = 0.0
    size = _heap_push(keys, vals, 0, 0.0, s)
    dxs = np.array([1, -1, 0, 0, 1, 1, -1, -1])
    dys = np.array([0, 0, 1, -1, 1, -1, 1, -1])
    found = False
    while size > 0:
        _, cur, size = _heap_pop(keys, vals, size)
        if closed[cur]:
            continue
        if cur == goal_idx:
            found = True
            break
        closed[cur] = True
        cx, cy = cur // ny, cur % ny
        for k in range(8):
            x, y = cx + dxs[k], cy + dys[k]
            if x < 0 or x >= nx or y < 0 or y >= ny:
                continue
            c = cost[x, y]
            if not np.isfinite(c):
                continue
            # No corner cutting: a diagonal step needs both cells it squeezes between.
            if k >= 4 and not (np.isfinite(cost[x, cy]) and np.isfinite(cost[cx, y])):
                continue
            nb = x * ny + y
            if closed[nb]:
                continue
            step = 1.0 if k < 4 else SQRT2
            new_g = g_cost[cur] + step * c
            if new_g < g_cost[nb]:
                g_cost[nb] = new_g
                parent[nb] = cur
                ddx, ddy = abs(x - gx), abs(y - gy)
                h = max(ddx, ddy) + (SQRT2 - 1.0) * min(ddx, ddy)
                size = _heap_push(keys, vals, size, new_g + h, nb)
    if not found:
        return np.zeros((0, 2), dtype=np.int64)
    length = 0
    cur = goal_idx
    while cur != -1:
        length += 1
        cur = parent[cur]
    out = np.empty((length, 2), dtype=np.int64)
    cur = goal_idx
    for i in range(length - 1, -1, -1):
        out[i, 0] = cur // ny
        out[i, 1] = cur % ny
        cur = parent[cur]
    return out


def astar_pyastar2d(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    """The same search with pyastar2d (8-connected; diagonal steps cost like straight ones)."""
    import pyastar2d

    weights = np.where(np.isfinite(cost), cost, np.inf).astype(np.float32)
    weights[start] = max(float(weights[start]), 1.0) if np.isfinite(weights[start]) else 1.0
    path = pyastar2d.astar_path(weights, start, goal, allow_diagonal=True)
    return np.zeros((0, 2), dtype=np.int64) if path is None else path.astype(np.int64)


def merge_collinear(points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Drop interior waypoints that lie on the straight line through their neighbours."""
    if len(points) <= 2:
        return points
    keep = [0]
    for i in range(1, len(points) - 1):
        a, b, c = points[keep[-1]], points[i], points[i + 1]
        u, v = b - a, c - b
        cross = u[0] * v[1] - u[1] * v[0]
        if abs(cross) > tol * max(1.0, np.linalg.norm(u) * np.linalg.norm(v)) or u @ v < 0:
            keep.append(i)
    keep.append(len(points) - 1)
    return points[keep]


def path_length(points: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


@numba.njit(cache=True)
def _segment_max_cost(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    cost: np.ndarray,
    x0: float,
    y0: float,
    res: float,
) -> float:
    """Largest cell cost met on the segment a→b, sampled at a quarter cell."""
    nx, ny = cost.shape
    length = math.hypot(bx - ax, by - ay)
    n = max(int(length / (0.25 * res)), 1)
    worst = 0.0
    for i in range(n + 1):
        t = i / n
        ix = int(math.floor((ax + t * (bx - ax) - x0) / res))
        iy = int(math.floor((ay + t * (by - ay) - y0) / res))
        if 0 <= ix < nx and 0 <= iy < ny:
            c = cost[ix, iy]
            if c > worst:
                worst = c
    return worst


@numba.njit(cache=True)
def shortcut_path(xy: np.ndarray, cost: np.ndarray, x0: float, y0: float, res: float) -> np.ndarray:
    """Greedy line-of-sight smoothing of a grid path: from each kept waypoint, jump to the
    furthest later one whose straight segment meets no costlier cell than the grid path it
    replaces (the first segment leaving the start is exempt from the start cell's own cost)."""
    n = xy.shape[0]
    if n <= 2:
        return xy.copy()
    seg_cost = np.empty(n - 1)
    for i in range(n - 1):
        seg_cost[i] = _segment_max_cost(
            xy[i, 0], xy[i, 1], xy[i + 1, 0], xy[i + 1, 1], cost, x0, y0, res
        )
    keep = [0]
    i = 0
    while i < n - 1:
        best = i + 1
        allowed = seg_cost[i]
        for j in range(i + 2, n):
            if seg_cost[j - 1] > allowed:
                allowed = seg_cost[j - 1]
            if _segment_max_cost(xy[i, 0], xy[i, 1], xy[j, 0], xy[j, 1], cost, x0, y0, res) <= (
                allowed
            ):
                best = j
        keep.append(best)
        i = best
    out = np.empty((len(keep), 2))
    for k in range(len(keep)):
        out[k] = xy[keep[k]]
    return out
