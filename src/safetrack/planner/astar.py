"""A* on an 8-connected grid with Euclidean step costs and the octile heuristic (admissible and
consistent), compiled with numba. pyastar2d is the alternative the benchmark measures: its
diagonal steps cost the same as straight ones, so its paths are shortest in the wrong metric.
"""

from __future__ import annotations

import math

import numba
import numpy as np

SQRT2 = math.sqrt(2.0)


#: The octile heuristic is inflated by this factor: near-ties in f (sums of 1s and √2s differ
#: only by rounding) then go to the node nearer the goal, so an open grid is crossed expanding a
#: line of cells instead of the whole parallelogram of optimal paths. Weighted A* without
#: re-expansion returns a path whose cost is at most this factor times the least cost.
HEURISTIC_WEIGHT = 1.0 + 1e-6

_UNSEEN, _OPEN, _CLOSED = 0, 1, 2


@numba.njit(cache=True)
def astar_grid(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    """Cells (k, 2) of a least-cost 8-connected path from start to goal (within a factor
    ``HEURISTIC_WEIGHT``); empty if none.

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
    # g_cost and parent are read only where state says a cell was reached, so they need no
    # initialising pass over the grid (on 1000² that pass cost a fifth of the search).
    state = np.zeros(n, dtype=np.uint8)
    g_cost = np.empty(n)
    parent = np.empty(n, dtype=np.int32)
    # A binary heap of (f, cell) with lazy deletion: at most 8 pushes per expanded cell.
    cap = 8 * n + 8
    keys = np.empty(cap)
    vals = np.empty(cap, dtype=np.int32)
    s = sx * ny + sy
    goal_idx = gx * ny + gy
    g_cost[s] = 0.0
    parent[s] = -1
    state[s] = _OPEN
    keys[0] = 0.0
    vals[0] = s
    size = 1
    dxs = np.array([1, -1, 0, 0, 1, 1, -1, -1])
    dys = np.array([0, 0, 1, -1, 1, -1, 1, -1])
    found = False
    while size > 0:
        cur = np.int64(vals[0])
        size -= 1
        _sift_down(keys, vals, size)
        if state[cur] == _CLOSED:
            continue
        if cur == goal_idx:
            found = True
            break
        state[cur] = _CLOSED
        cx = cur // ny
        cy = cur - cx * ny
        g_cur = g_cost[cur]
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
            seen = state[nb]
            if seen == _CLOSED:
                continue
            new_g = g_cur + (1.0 if k < 4 else SQRT2) * c
            if seen == _UNSEEN or new_g < g_cost[nb]:
                state[nb] = _OPEN
                g_cost[nb] = new_g
                parent[nb] = cur
                ddx, ddy = abs(x - gx), abs(y - gy)
                h = (max(ddx, ddy) + (SQRT2 - 1.0) * min(ddx, ddy)) * HEURISTIC_WEIGHT
                _sift_up(keys, vals, size, new_g + h, nb)
                size += 1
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


@numba.njit(cache=True, inline="always")
def _sift_up(keys: np.ndarray, vals: np.ndarray, size: int, key: float, val: int) -> None:
    """Insert (key, val) into the heap of ``size`` entries, moving parents down into the hole
    (compiled for each dtype of ``vals``: the grid's int32 cells, the voxels' int64)."""
    j = size
    while j > 0:
        p = (j - 1) >> 1
        if keys[p] <= key:
            break
        keys[j] = keys[p]
        vals[j] = vals[p]
        j = p
    keys[j] = key
    vals[j] = val


@numba.njit(cache=True, inline="always")
def _sift_down(keys: np.ndarray, vals: np.ndarray, size: int) -> None:
    """Refill the root after a pop: entry ``size`` (the old last) sinks from the root."""
    last_key, last_val = keys[size], vals[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and keys[left + 1] < keys[left]:
            child = left + 1
        if last_key <= keys[child]:
            break
        keys[i] = keys[child]
        vals[i] = vals[child]
        i = child
    keys[i] = last_key
    vals[i] = last_val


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
    return points[_collinear_keep(np.ascontiguousarray(points, dtype=float), tol)]


@numba.njit(cache=True)
def _collinear_keep(points: np.ndarray, tol: float) -> np.ndarray:
    n = points.shape[0]
    keep = np.empty(n, dtype=np.int64)
    keep[0] = 0
    m = 1
    for i in range(1, n - 1):
        a = keep[m - 1]
        ux, uy = points[i, 0] - points[a, 0], points[i, 1] - points[a, 1]
        vx, vy = points[i + 1, 0] - points[i, 0], points[i + 1, 1] - points[i, 1]
        cross = ux * vy - uy * vx
        scale = max(1.0, math.sqrt(ux * ux + uy * uy) * math.sqrt(vx * vx + vy * vy))
        if abs(cross) > tol * scale or ux * vx + uy * vy < 0:
            keep[m] = i
            m += 1
    keep[m] = n - 1
    return keep[: m + 1].copy()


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
    skip_start: bool = False,
) -> float:
    """Largest cell cost met on the segment a→b, sampled at a quarter cell (``skip_start``:
    not counting a's own cell)."""
    nx, ny = cost.shape
    length = math.hypot(bx - ax, by - ay)
    n = max(int(length / (0.25 * res)), 1)
    sx, sy = int(math.floor((ax - x0) / res)), int(math.floor((ay - y0) / res))
    worst = 0.0
    for i in range(n + 1):
        t = i / n
        ix = int(math.floor((ax + t * (bx - ax) - x0) / res))
        iy = int(math.floor((ay + t * (by - ay) - y0) / res))
        if skip_start and ix == sx and iy == sy:
            continue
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
            xy[i, 0], xy[i, 1], xy[i + 1, 0], xy[i + 1, 1], cost, x0, y0, res, i == 0
        )
    keep = [0]
    i = 0
    while i < n - 1:
        best = i + 1
        allowed = seg_cost[i]
        for j in range(i + 2, n):
            if seg_cost[j - 1] > allowed:
                allowed = seg_cost[j - 1]
            # (a start inside the lethal zone, whose cell is impassable, must not make every
            # shortcut from it pass)
            met = _segment_max_cost(
                xy[i, 0], xy[i, 1], xy[j, 0], xy[j, 1], cost, x0, y0, res, i == 0
            )
            if met <= allowed:
                best = j
        keep.append(best)
        i = best
    out = np.empty((len(keep), 2))
    for k in range(len(keep)):
        out[k] = xy[keep[k]]
    return out


def _voxel_moves() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 26 moves, their lengths, and for each the face and edge neighbours it squeezes past
    (indices into the moves; -1 pads): a move may not cut a corner of an impassable voxel."""
    moves = [
        (dx, dy, dz)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dz in (-1, 0, 1)
        if (dx, dy, dz) != (0, 0, 0)
    ]
    # Straight moves first, then edge diagonals, then corner diagonals.
    moves.sort(key=lambda m: sum(abs(c) for c in m))
    index = {m: i for i, m in enumerate(moves)}
    past = np.full((26, 6), -1, dtype=np.int64)
    for i, m in enumerate(moves):
        subs = set()
        nonzero = [a for a in range(3) if m[a] != 0]
        for mask in range(1, 2 ** len(nonzero) - 1):
            sub = list(m)
            for b, a in enumerate(nonzero):
                if mask >> b & 1:
                    sub[a] = 0
            subs.add(tuple(sub))
        for k, sub in enumerate(sorted(subs)):
            past[i, k] = index[sub]
    arr = np.asarray(moves, dtype=np.int64)
    return arr, np.sqrt((arr * arr).sum(axis=1)).astype(float), past


_MOVES, _MOVE_LENGTHS, _MOVE_PAST = _voxel_moves()
SQRT3 = math.sqrt(3.0)


def astar_voxels(cost: np.ndarray, start: tuple[int, ...], goal: tuple[int, ...]) -> np.ndarray:
    """Voxels (k, 3) of a least-cost 26-connected path (within ``HEURISTIC_WEIGHT``); empty if
    none. A step costs its length (1, √2 or √3 voxels) times the cost of the voxel entered; a
    diagonal step needs every face and edge neighbour it squeezes past passable; the start
    voxel may be impassable (the search only leaves it). The 3-D form of :func:`astar_grid`."""
    return _astar_voxels(
        np.ascontiguousarray(cost, dtype=float),
        np.asarray(start, dtype=np.int64),
        np.asarray(goal, dtype=np.int64),
        _MOVES,
        _MOVE_LENGTHS,
        _MOVE_PAST,
    )


@numba.njit(cache=True)
def _astar_voxels(
    cost: np.ndarray,
    start: np.ndarray,
    goal: np.ndarray,
    moves: np.ndarray,
    lengths: np.ndarray,
    past: np.ndarray,
) -> np.ndarray:
    nx, ny, nz = cost.shape
    n = nx * ny * nz
    sx, sy, sz = start[0], start[1], start[2]
    gx, gy, gz = goal[0], goal[1], goal[2]
    empty = np.zeros((0, 3), dtype=np.int64)
    if not (0 <= gx < nx and 0 <= gy < ny and 0 <= gz < nz) or not np.isfinite(cost[gx, gy, gz]):
        return empty
    if not (0 <= sx < nx and 0 <= sy < ny and 0 <= sz < nz):
        return empty
    state = np.zeros(n, dtype=np.uint8)
    g_cost = np.empty(n)
    parent = np.empty(n, dtype=np.int64)
    cap = 26 * n + 26
    keys = np.empty(cap)
    vals = np.empty(cap, dtype=np.int64)
    plane = ny * nz
    s = sx * plane + sy * nz + sz
    goal_idx = gx * plane + gy * nz + gz
    g_cost[s] = 0.0
    parent[s] = -1
    state[s] = _OPEN
    keys[0] = 0.0
    vals[0] = s
    size = 1
    found = False
    ok = np.empty(26, dtype=np.bool_)
    while size > 0:
        cur = vals[0]
        size -= 1
        _sift_down(keys, vals, size)
        if state[cur] == _CLOSED:
            continue
        if cur == goal_idx:
            found = True
            break
        state[cur] = _CLOSED
        cx = cur // plane
        cy = (cur - cx * plane) // nz
        cz = cur - cx * plane - cy * nz
        g_cur = g_cost[cur]
        for k in range(26):
            x, y, z = cx + moves[k, 0], cy + moves[k, 1], cz + moves[k, 2]
            ok[k] = 0 <= x < nx and 0 <= y < ny and 0 <= z < nz and np.isfinite(cost[x, y, z])
        for k in range(26):
            if not ok[k]:
                continue
            blocked = False
            for p in range(6):
                q = past[k, p]
                if q >= 0 and not ok[q]:
                    blocked = True
                    break
            if blocked:
                continue
            x, y, z = cx + moves[k, 0], cy + moves[k, 1], cz + moves[k, 2]
            nb = x * plane + y * nz + z
            seen = state[nb]
            if seen == _CLOSED:
                continue
            new_g = g_cur + lengths[k] * cost[x, y, z]
            if seen == _UNSEEN or new_g < g_cost[nb]:
                state[nb] = _OPEN
                g_cost[nb] = new_g
                parent[nb] = cur
                d0, d1, d2 = abs(x - gx), abs(y - gy), abs(z - gz)
                lo = min(d0, min(d1, d2))
                hi = max(d0, max(d1, d2))
                mid = d0 + d1 + d2 - lo - hi
                h = (SQRT3 * lo + SQRT2 * (mid - lo) + (hi - mid)) * HEURISTIC_WEIGHT
                _sift_up(keys, vals, size, new_g + h, nb)
                size += 1
    if not found:
        return empty
    length = 0
    cur = goal_idx
    while cur != -1:
        length += 1
        cur = parent[cur]
    out = np.empty((length, 3), dtype=np.int64)
    cur = goal_idx
    for i in range(length - 1, -1, -1):
        x = cur // plane
        y = (cur - x * plane) // nz
        out[i, 0], out[i, 1], out[i, 2] = x, y, cur - x * plane - y * nz
        cur = parent[cur]
    return out


@numba.njit(cache=True)
def segment_max_cost_3d(
    a: np.ndarray,
    b: np.ndarray,
    cost: np.ndarray,
    origin: np.ndarray,
    res: float,
    skip_start: bool = False,
) -> float:
    """Largest voxel cost met on the segment a→b, sampled at a quarter voxel (``skip_start``:
    not counting a's own voxel)."""
    nx, ny, nz = cost.shape
    length = math.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2 + (b[2] - a[2]) ** 2)
    n = max(int(length / (0.25 * res)), 1)
    sx = int(math.floor((a[0] - origin[0]) / res))
    sy = int(math.floor((a[1] - origin[1]) / res))
    sz = int(math.floor((a[2] - origin[2]) / res))
    worst = 0.0
    for i in range(n + 1):
        t = i / n
        ix = int(math.floor((a[0] + t * (b[0] - a[0]) - origin[0]) / res))
        iy = int(math.floor((a[1] + t * (b[1] - a[1]) - origin[1]) / res))
        iz = int(math.floor((a[2] + t * (b[2] - a[2]) - origin[2]) / res))
        if skip_start and ix == sx and iy == sy and iz == sz:
            continue
        if 0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz:
            worst = max(worst, cost[ix, iy, iz])
    return worst


@numba.njit(cache=True)
def shortcut_path_3d(
    xyz: np.ndarray, cost: np.ndarray, origin: np.ndarray, res: float
) -> np.ndarray:
    """:func:`shortcut_path` in 3-D: jump to the furthest later waypoint whose straight segment
    meets no costlier voxel than the voxel path it replaces (the start's own voxel exempt)."""
    n = xyz.shape[0]
    if n <= 2:
        return xyz.copy()
    seg_cost = np.empty(n - 1)
    for i in range(n - 1):
        seg_cost[i] = segment_max_cost_3d(xyz[i], xyz[i + 1], cost, origin, res, i == 0)
    keep = [0]
    i = 0
    while i < n - 1:
        best = i + 1
        allowed = seg_cost[i]
        for j in range(i + 2, n):
            allowed = max(allowed, seg_cost[j - 1])
            if segment_max_cost_3d(xyz[i], xyz[j], cost, origin, res, i == 0) <= allowed:
                best = j
        keep.append(best)
        i = best
    out = np.empty((len(keep), 3))
    for k in range(len(keep)):
        out[k] = xyz[keep[k]]
    return out
