"""Blocks of a visibility polygon's edges with their bounding boxes, for many visible-distance
queries on one polygon (the moving governor's scan memory asks each scan polygon hundreds of
times per scan). The answers equal the loop over every edge, bit for bit: the same predicate
and the same distance formula run on every edge except those a block's bounding box proves
cannot matter (docs/lidar_estimate.md, "speed").

A block is ``BLOCK`` consecutive edges. The even-odd containment test skips blocks whose
y-range misses q's height or that lie wholly left of q (none of their edges can cross the ray
from q toward +x); the distance visits the block nearest q first, then skips every block whose
box is farther than the nearest edge found so far or than the cap.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Edges per block (a beam's polygon has one edge per beam: 1081 edges, 34 blocks).
BLOCK = 32


@numba.njit(cache=True)
def polygon_blocks(xs: np.ndarray, ys: np.ndarray, k: int) -> np.ndarray:
    """The bounding box (x_min, y_min, x_max, y_max) of each block of ``BLOCK`` edges of the
    polygon with vertices (xs[:k], ys[:k]); edge i runs from vertex i to vertex i + 1 (mod k)."""
    n_blocks = (k + BLOCK - 1) // BLOCK
    boxes = np.empty((n_blocks, 4))
    for b in range(n_blocks):
        xmin, ymin, xmax, ymax = math.inf, math.inf, -math.inf, -math.inf
        for i in range(b * BLOCK, min((b + 1) * BLOCK, k) + 1):
            j = i if i < k else 0
            xmin, xmax = min(xmin, xs[j]), max(xmax, xs[j])
            ymin, ymax = min(ymin, ys[j]), max(ymax, ys[j])
        boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3] = xmin, ymin, xmax, ymax
    return boxes


@numba.njit(cache=True)
def _box_distance2(box: np.ndarray, qx: float, qy: float) -> float:
    gx = max(box[0] - qx, qx - box[2], 0.0)
    gy = max(box[1] - qy, qy - box[3], 0.0)
    return gx * gx + gy * gy


@numba.njit(cache=True)
def blocked_visible_distance(
    xs: np.ndarray,
    ys: np.ndarray,
    k: int,
    boxes: np.ndarray,
    qx: float,
    qy: float,
    max_range: float,
    below: float = -math.inf,
) -> float:
    """The radius of the largest disc around q (relative to the origin) inside the polygon,
    capped at β − ‖q‖; 0 outside it: the loop over every edge's answer, through the blocks.

    ``below``: a caller that only needs answers of at least ``below`` gets NaN as soon as an
    edge nearer than that is found (or the cap is below it), before the containment test."""
    cap = max_range - math.sqrt(qx * qx + qy * qy)
    if max(cap, 0.0) < below:  # the answer is at most cap, or 0 beyond the range
        return math.nan
    if cap <= 0.0 or k < 2:
        return 0.0
    n_blocks = boxes.shape[0]
    nearest, nearest2 = 0, math.inf
    for b in range(n_blocks):
        d2 = _box_distance2(boxes[b], qx, qy)
        if d2 < nearest2:
            nearest, nearest2 = b, d2
    best2 = math.inf
    cap2 = cap * cap
    below2 = below * below if below > 0.0 else -1.0
    for turn in range(n_blocks + 1):
        # The nearest block first (a small best2 early lets the boxes skip the rest).
        b = nearest if turn == 0 else turn - 1
        if turn > 0 and b == nearest:
            continue
        # An edge at least ``cap`` away cannot change min(cap, distance).
        if _box_distance2(boxes[b], qx, qy) >= min(best2, cap2):
            continue
        for i in range(b * BLOCK, min((b + 1) * BLOCK, k)):
            best2 = edge_distance2(xs, ys, k, i, qx, qy, best2)
        if best2 < below2:
            return math.nan
    # Even-odd rule: an edge crosses the ray from q (toward +x) only if its y-range holds qy
    # and it reaches right of qx (its crossing lies between its ends: the margin covers the
    # rounding of the crossing's quotient).
    inside = False
    left = qx - 1e-9 * (1.0 + abs(qx))
    for b in range(n_blocks):
        if boxes[b, 1] > qy or boxes[b, 3] < qy or boxes[b, 2] < left:
            continue
        for i in range(b * BLOCK, min((b + 1) * BLOCK, k)):
            j = i + 1 if i + 1 < k else 0
            ax, ay, bx, by = xs[i], ys[i], xs[j], ys[j]
            if (ay > qy) != (by > qy):
                x_cross = ax + (qy - ay) * (bx - ax) / (by - ay)
                if qx < x_cross:
                    inside = not inside
    if not inside:
        return math.nan if below > 0.0 else 0.0
    return min(cap, math.sqrt(best2))


@numba.njit(cache=True)
def edge_distance2(
    xs: np.ndarray, ys: np.ndarray, k: int, i: int, qx: float, qy: float, best2: float
) -> float:
    """min(best2, the squared distance from q to edge i): the edge's bounding box first, which
    bounds its distance from below, so an edge that cannot be nearer than ``best2`` is skipped
    (one square root at the end: sqrt is monotone and correctly rounded). Rounding may put the
    edge's nearest point ax + u·ex a few ulps outside its box; only for q within a few ulps of
    a vertex can its computed distance then undercut the box's, and only there may the skips
    (here and by block) make the result depend on the order of the edges, by ~1e-16 m."""
    j = i + 1 if i + 1 < k else 0
    ax, ay = xs[i], ys[i]
    bx, by = xs[j], ys[j]
    gx = max(min(ax, bx) - qx, qx - max(ax, bx), 0.0)
    gy = max(min(ay, by) - qy, qy - max(ay, by), 0.0)
    if gx * gx + gy * gy < best2:
        ex, ey = bx - ax, by - ay
        len2 = ex * ex + ey * ey
        if len2 > 0.0:
            u = ((qx - ax) * ex + (qy - ay) * ey) / len2
            u = min(max(u, 0.0), 1.0)
        else:
            u = 0.0
        dx, dy = qx - (ax + u * ex), qy - (ay + u * ey)
        d2 = dx * dx + dy * dy
        if d2 < best2:
            return d2
    return best2
