import itertools
import math

import numpy as np
import pytest
from scipy.sparse import lil_matrix
from scipy.sparse.csgraph import dijkstra

from safetrack.planner.astar import (
    HEURISTIC_WEIGHT,
    astar_grid,
    astar_pyastar2d,
    merge_collinear,
    path_length,
)


def _path_cost(cost, cells):
    total = 0.0
    for a, b in itertools.pairwise(cells):
        total += math.dist(a, b) * cost[tuple(b)]
    return total


def _dijkstra_cost(cost, start, goal):
    nx, ny = cost.shape
    graph = lil_matrix((nx * ny, nx * ny))
    for x in range(nx):
        for y in range(ny):
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    u, v = x + dx, y + dy
                    inside = (dx, dy) != (0, 0) and 0 <= u < nx and 0 <= v < ny
                    corner_ok = inside and (
                        dx == 0 or dy == 0 or (np.isfinite(cost[u, y]) and np.isfinite(cost[x, v]))
                    )
                    if corner_ok and np.isfinite(cost[u, v]):
                        graph[x * ny + y, u * ny + v] = math.hypot(dx, dy) * cost[u, v]
    dist = dijkstra(graph.tocsr(), indices=start[0] * ny + start[1])
    return dist[goal[0] * ny + goal[1]]


def test_wall_detour_is_optimal():
    cost = np.ones((10, 10))
    cost[5, :8] = np.inf
    cells = astar_grid(cost, (0, 0), (9, 0))
    assert tuple(cells[0]) == (0, 0) and tuple(cells[-1]) == (9, 0)
    # Around the wall end without cutting its corner: (0,0)→(4,8) is 4√2 + 4, then (5,8) and
    # (6,8) straight (the diagonals would cut the corner of (5,7)), then (9,0) is 3√2 + 5.
    assert _path_cost(cost, cells) == pytest.approx(7 * math.sqrt(2) + 11)


def test_matches_dijkstra_on_random_weighted_grids():
    rng = np.random.default_rng(1)
    for _ in range(5):
        cost = rng.choice([1.0, 1.0, 1.0, 5.0, np.inf], size=(14, 12))
        cost[0, 0] = cost[13, 11] = 1.0
        cells = astar_grid(cost, (0, 0), (13, 11))
        ref = _dijkstra_cost(cost, (0, 0), (13, 11))
        if np.isinf(ref):
            assert len(cells) == 0
        else:
            # Weighted A*: never cheaper than the least cost, at most HEURISTIC_WEIGHT above it.
            assert ref * (1 - 1e-12) <= _path_cost(cost, cells) <= ref * HEURISTIC_WEIGHT


def test_open_grid_path_is_least_cost_within_the_weight():
    # Many optimal paths tie here; the weighted heuristic must still give one of least cost.
    cost = np.ones((300, 300))
    cells = astar_grid(cost, (0, 0), (299, 100))
    least = 100 * math.sqrt(2) + 199
    assert least * (1 - 1e-12) <= _path_cost(cost, cells) <= least * HEURISTIC_WEIGHT
    assert np.all(np.abs(np.diff(cells, axis=0)).max(axis=1) == 1)


def test_unreachable_and_blocked_goal():
    cost = np.ones((5, 5))
    cost[2, :] = np.inf
    assert len(astar_grid(cost, (0, 0), (4, 4))) == 0
    cost = np.ones((5, 5))
    cost[4, 4] = np.inf
    assert len(astar_grid(cost, (0, 0), (4, 4))) == 0


def test_no_corner_cutting():
    cost = np.ones((3, 3))
    cost[1, 0] = cost[0, 1] = np.inf  # (0,0) and (1,1) touch only at a corner
    cells = astar_grid(cost, (0, 0), (2, 2))
    assert len(cells) == 0


def test_start_inside_impassable_cell_may_leave():
    cost = np.ones((5, 5))
    cost[0, 0] = np.inf
    cells = astar_grid(cost, (0, 0), (3, 0))
    assert len(cells) == 4


def test_pyastar2d_is_not_shorter_in_euclidean_metric():
    pytest.importorskip("pyastar2d")
    cost = np.ones((20, 20))
    ours = astar_grid(cost, (0, 0), (19, 5)).astype(float)
    theirs = astar_pyastar2d(cost, (0, 0), (19, 5)).astype(float)
    assert path_length(ours) == pytest.approx(5 * math.sqrt(2) + 14)
    assert path_length(theirs) >= path_length(ours) - 1e-9


def test_merge_collinear():
    pts = np.array([[0, 0], [1, 1], [2, 2], [3, 2], [4, 2], [4, 3.0]])
    np.testing.assert_array_equal(merge_collinear(pts), [[0, 0], [2, 2], [4, 2], [4, 3]])


def _centres(cells, res):
    return (np.asarray(cells, dtype=float) + 0.5) * res


@pytest.mark.parametrize("dims", [2, 3])
def test_smoothing_from_an_impassable_start_cuts_no_wall(dims):
    """A governor may rest in the lethal zone, whose cell is impassable: the smoothed path from
    it still meets no impassable cell beyond its own. (Before, the start's own infinite cost
    let every shortcut from it pass — on BARN world 13 a straight line through the wall the
    diff-drive then sat against for 90 s.)"""
    from safetrack.planner.astar import (
        _segment_max_cost,
        astar_voxels,
        segment_max_cost_3d,
        shortcut_path,
        shortcut_path_3d,
    )

    res, n = 0.1, 12
    shape = (n, n) if dims == 2 else (n, n, 3)
    cost = np.ones(shape)
    cost[6, :9] = np.inf  # a wall, open beyond y = 9
    start = (5, 1) if dims == 2 else (5, 1, 1)
    goal = (8, 1) if dims == 2 else (8, 1, 1)
    cost[start] = np.inf  # the governor's cell, in the wall's lethal zone
    if dims == 2:
        cells = astar_grid(cost, start, goal)
        xy = _centres(cells, res)
        path = shortcut_path(np.ascontiguousarray(xy), cost, 0.0, 0.0, res)
        met = [
            _segment_max_cost(*a, *b, cost, 0.0, 0.0, res, k == 0)
            for k, (a, b) in enumerate(itertools.pairwise(path))
        ]
        # The start's cell alone is skipped; the whole straight cut meets the wall.
        assert _segment_max_cost(*xy[0], *xy[-1], cost, 0.0, 0.0, res, True) == np.inf
        assert _segment_max_cost(*xy[0], *xy[1], cost, 0.0, 0.0, res, True) == 1.0
        assert _segment_max_cost(*xy[0], *xy[1], cost, 0.0, 0.0, res) == np.inf
    else:
        cells = astar_voxels(cost, start, goal)
        xyz = _centres(cells, res)
        origin = np.zeros(3)
        path = shortcut_path_3d(np.ascontiguousarray(xyz), cost, origin, res)
        met = [
            segment_max_cost_3d(a, b, cost, origin, res, k == 0)
            for k, (a, b) in enumerate(itertools.pairwise(path))
        ]
    assert len(cells) > 2 and len(path) >= 3  # round the wall's end, not through it
    assert all(np.isfinite(met))
    np.testing.assert_array_equal(path[0], _centres([start], res)[0])
    np.testing.assert_array_equal(path[-1], _centres([goal], res)[0])
