"""The 3-D replanning reference: a governor that rests inside the lethal zone of its voxel map
is planned out of it and round what lies beyond, as on the 2-D grid (two of the 200 forest3d
audit runs ended map-blocked before: the governor had come to rest within the lethal radius of
a trunk)."""

import numpy as np

from safetrack.mapping.occupancy import GridParams
from safetrack.planner.astar import segment_max_cost_3d
from safetrack.planner.grid_planner import escape_start
from safetrack.planner.voxel_planner import VoxelPlanner


def _run():
    grid = GridParams(resolution=0.25, inflation=0.6, lethal_radius=0.4)
    return VoxelPlanner(np.array([4.0, 0.0, 1.5]), (-1.0, -2.0, 0.0, 5.0, 2.0, 3.0), grid).begin()


def test_escape_start_opens_only_the_lethal_ball_round_a_3d_start():
    cost = np.ones((9, 9, 9))
    cost[3:6, 3:6, 3:6] = np.inf
    cost[8, 8, 8] = np.inf
    opened = escape_start(cost, (4, 4, 4), 1.0, 50.0)
    assert np.isinf(cost[4, 4, 4])  # a copy
    assert opened[4, 4, 4] == 50.0 and opened[5, 4, 4] == 50.0  # within one cell
    assert np.isinf(opened[5, 5, 5])  # √3 cells away: left impassable
    assert np.isinf(opened[8, 8, 8])
    assert escape_start(cost, (0, 0, 0), 1.0, 50.0) is None  # a passable start


def test_a_governor_inside_the_lethal_zone_is_planned_out_of_it():
    run = _run()
    g = np.array([0.0, 0.0, 1.5])
    cells = run.grid.cells_of(g[None, :])
    i, j, k = (int(v) for v in cells[0])
    run.grid.lethal[i - 1 : i + 2, j - 1 : j + 2, k - 1 : k + 2] = True  # a trunk's lethal zone
    # A wall beyond it, open only at the low-y edge: the way out leads round it (the smoothing
    # runs on the opened costs, not on the start's infinite one, which let it cut through).
    wall = int(run.grid.cells_of(np.array([[2.0, 0.0, 1.5]]))[0][0])
    run.grid.lethal[wall : wall + 2, 2:, :] = True
    path = run.update(0.0, g, None)
    assert run.status == "tracking" and len(path) >= 3
    assert np.allclose(path[0], g) and np.allclose(path[-1], run.goal)
    cost = run._cost()
    beyond = [
        segment_max_cost_3d(path[a], path[a + 1], cost, run.grid.origin, run.grid.resolution)
        for a in range(1, len(path) - 1)
    ]
    assert np.isfinite(max(beyond))  # after leaving the start's zone, no impassable voxel
    # Walled in beyond the lethal ball as well: no way out, the map is blocked.
    run = _run()
    run.grid.lethal[i - 3 : i + 4, j - 3 : j + 4, :] = True
    run.update(0.0, g, None)
    assert run.status == "blocked"


def test_a_3d_escape_never_plans_through_an_occupied_voxel():
    """A governor hemmed in by its lethal ball, a wall one voxel thick right ahead: the escape
    opens the ball but not the wall's voxels, so the way out leads round the wall (the 3-D
    twin of the planar test)."""
    from safetrack.mapping.voxels import OCCUPIED

    run = VoxelPlanner(
        np.array([4.0, 2.0, 2.0]),
        (0.0, 0.0, 0.0, 5.0, 5.0, 5.0),
        GridParams(resolution=0.5, inflation=0.0, lethal_radius=0.25),  # opens 1.5 voxels
    ).begin()
    start, goal = (3, 4, 4), (8, 4, 4)
    cost = np.ones(run.grid.shape)
    cost[2:5, 3:6, 3:6] = np.inf  # the lethal ball (a cube round the start)
    run.grid.state[4, 3:6, 3:6] = OCCUPIED  # the wall, the cube's +x face
    assert len(run._search(cost, start, goal)) == 0
    cells, opened = run._plan_cells(cost, start, goal, 0.0)
    assert len(cells)
    crossed = [tuple(c) for c in cells[1:] if run.grid.state[tuple(c)] == OCCUPIED]
    assert crossed == []
    assert np.all(np.isinf(opened[4, 3:6, 3:6]))
