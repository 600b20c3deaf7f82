import copy
import itertools

import numpy as np
import shapely

from safetrack.mapping.occupancy import GridParams
from safetrack.planner.astar import _segment_max_cost
from safetrack.planner.grid_planner import (
    GridPlanner,
    GridPlannerParams,
    _cell_costs,
    escape_start,
)
from safetrack.sensor.lidar import LidarParams, scan
from safetrack.world import World

WALL = World.from_shapes(polygons=[[(4, -3), (5, -3), (5, 3), (4, 3)]])


def _planner(**kw):
    return GridPlanner(
        goal=np.array([9.0, 0.0, 0.0]),
        bounds=(-2, -6, 12, 6),
        grid=GridParams(0.5, 0.5),
        params=GridPlannerParams(**kw),
    ).begin()


def test_path_starts_at_governor_and_ends_at_goal():
    run = _planner()
    g = np.array([0.2, 0.1, 0.0])
    path = run.update(0.0, g, None)
    np.testing.assert_array_equal(path[0], g)
    np.testing.assert_array_equal(path[-1], [9.0, 0.0, 0.0])
    assert len(path) == 2  # nothing known yet: a straight line, collinear cells merged


def test_replans_at_once_when_path_crosses_new_obstacle_and_periodically():
    run = _planner(replan_period=1.0)
    g = np.array([0.0, 0.0, 0.0])
    run.update(0.0, g, None)
    assert run.replans == 1
    run.update(0.01, g, None)
    assert run.replans == 1
    path = run.update(0.02, g, scan(WALL, g[:2], LidarParams(n_beams=360)))
    assert run.replans == 2  # the straight path ran into the newly seen wall
    assert np.max(np.abs(path[:, 1])) > 3.0  # it now goes around
    run.update(0.5, g, None)
    assert run.replans == 2
    run.update(1.02, g, None)
    assert run.replans == 3


def test_unreachable_goal_holds():
    # A closed room around the goal: a polygon with a hole.
    room = shapely.Polygon(
        [(7, -2), (11, -2), (11, 2), (7, 2)], [[(7.4, -1.6), (10.6, -1.6), (10.6, 1.6), (7.4, 1.6)]]
    )
    box = World(polygons=(room,))
    run = _planner()
    g = np.array([0.0, 0.0, 0.0])
    obs = scan(box, np.array([9.0, 0.0]), LidarParams(n_beams=720))
    path = run.update(0.0, g, obs)
    assert run.status == "blocked"
    np.testing.assert_array_equal(path, [g])


ROOM = World(
    polygons=(
        shapely.Polygon(
            [(7, -2), (11, -2), (11, 2), (7, 2)],
            [[(7.4, -1.6), (10.6, -1.6), (10.6, 1.6), (7.4, 1.6)]],
        ),
    )
)


def test_a_goal_walled_in_on_a_map_that_only_grows_is_lost_for_good():
    run = _planner()
    g = np.array([0.0, 0.0, 0.0])
    run.update(0.0, g, scan(ROOM, np.array([9.0, 0.0]), LidarParams(n_beams=720)))
    assert run.status == "blocked"
    assert run.goal_lost() == 0.0
    run.update(1.0, g, None)  # still blocked from the same cell: lost since the first time
    assert run.goal_lost() == 0.0
    moved = np.array([-1.0, 0.0, 0.0])  # from another cell the verdict does not hold ...
    assert run.goal_lost(g) == 0.0 and run.goal_lost(moved) is None
    run.update(2.0, moved, None)  # ... until a plan from there gives its own
    assert run.goal_lost(moved) == 2.0 and run.goal_lost(g) is None


def test_a_goal_blocked_only_by_marks_that_expire_or_a_forgetting_map_is_not_lost():
    g = np.array([0.0, 0.0, 0.0])
    obs = scan(ROOM, np.array([9.0, 0.0]), LidarParams(n_beams=720))
    forgetting = GridPlanner(
        goal=np.array([9.0, 0.0, 0.0]),
        bounds=(-2, -6, 12, 6),
        grid=GridParams(0.5, 0.5, forget_after=3),
        params=GridPlannerParams(),
    ).begin()
    forgetting.update(0.0, g, obs)
    assert forgetting.status == "blocked" and forgetting.goal_lost() is None
    marked = _planner()
    marked._stuck_cells = np.array([[20, 12]])  # a stuck mark anywhere: it will expire
    marked._stuck_until = np.array([99.0])
    marked.plan(0.0, g)
    marked.grid.integrate(obs)
    marked.plan(0.5, g)
    assert marked.status == "blocked" and marked.goal_lost() is None
    kept_going = _planner(end_when_unreachable=False)
    kept_going.update(0.0, g, obs)
    assert kept_going.status == "blocked" and kept_going.goal_lost() is None


def test_a_failed_search_is_final_only_if_it_fails_with_the_start_zone_opened_too():
    """The escape opens the lethal zone round a start that comes to lie in it later: a failure
    is final only if the search fails with that zone opened now."""
    # Opened zone: (0.5 + 1) / 1 = 1.5 cells round the start.
    run = GridPlanner(
        goal=np.array([12.0, 5.0, 0.0]),
        bounds=(0, 0, 20, 11),
        grid=GridParams(1.0, 0.0, 0.5),
        params=GridPlannerParams(),
    ).begin()
    start, goal = (5, 5), (12, 5)
    thin = np.ones((20, 11))
    thin[4:7, 4:7] = np.inf
    thin[5, 5] = 1.0  # a passable start in a ring one cell thick: opening it finds a way
    cells, _ = run._plan_cells(thin, start, goal, 3.0)
    assert len(cells) == 0 and run.goal_lost() is None
    thick = np.ones((20, 11))
    thick[2:9, 2:9] = np.inf
    thick[5, 5] = 1.0  # a ring three cells thick: the opened zone does not reach through
    cells, _ = run._plan_cells(thick, start, goal, 3.0)
    assert len(cells) == 0 and run.goal_lost() == 3.0
    cells, _ = run._plan_cells(np.ones((20, 11)), start, goal, 4.0)
    assert len(cells) and run.goal_lost() is None  # a way found clears it


def test_clearance_costs_fall_linearly_from_the_obstacles():
    from safetrack.planner.grid_planner import clearance_costs

    occupied = np.zeros((7, 7), dtype=bool)
    occupied[3, 3] = True
    costs = clearance_costs(occupied, 0.5, 2.0)
    assert costs[3, 3] == 1.0
    assert costs[3, 4] == 0.75  # 0.5 m away: 1 - 0.5/2
    assert costs[3, 6] == 0.25
    assert np.all(clearance_costs(np.zeros((3, 3), dtype=bool), 0.5, 2.0) == 0)


def test_clearance_costs_move_the_path_to_the_middle_of_a_gap():
    """A 3 m gap between two walls, the goal straight across but off-centre: with clearance
    costs the path crosses the gap nearer its middle."""
    walls = World.from_shapes(
        polygons=[[(4, -6), (5, -6), (5, -1.5), (4, -1.5)], [(4, 1.5), (5, 1.5), (5, 6), (4, 6)]]
    )
    g = np.array([0.0, 1.0, 0.0])
    crossing = {}
    for cost in (0.0, 20.0):
        run = GridPlanner(
            goal=np.array([9.0, 1.0, 0.0]),
            bounds=(-2, -6, 12, 6),
            grid=GridParams(0.25, 0.25),
            params=GridPlannerParams(clearance_cost=cost, clearance_distance=1.5),
        ).begin()
        path = run.update(0.0, g, scan(walls, g[:2], LidarParams(n_beams=720)))
        line = shapely.LineString(path[:, :2])
        gap = shapely.LineString([(4.5, -6), (4.5, 6)])
        crossing[cost] = shapely.intersection(line, gap).y
    assert abs(crossing[20.0]) < abs(crossing[0.0]) - 0.2


def test_a_governor_resting_in_a_lethal_cell_is_planned_out():
    """Start cell and its side neighbours impassable, the one free diagonal blocked by the
    no-corner-cutting rule: the plain search fails; the planner leads out through the lethal
    cells nearest the start instead of reporting the map blocked."""
    from safetrack.planner.grid_planner import escape_start

    run = _planner()
    grid = run.grid
    start = tuple(int(v) for v in grid.cells_of(np.array([[0.0, 0.0]]))[0])
    i, j = start
    # (zones written by hand, not by a scan, through the map's own arrays: it is told where,
    # as its stamps tell it, so the planner's kept costs are made again there)
    grid._lethal[i - 1 : i + 2, j - 1 : j + 2] = True
    grid._lethal[i + 1, j + 1] = False  # the diagonal: reachable only by cutting corners
    grid._zones_change((0, 0), grid.shape)
    cost = run._cost()
    assert len(run._search(cost, start, (i + 10, j))) == 0  # the deadlock of issue 10
    opened = escape_start(cost, start, 1.5, 100.0)
    assert np.isinf(cost[i, j])  # a copy: the map's costs are untouched
    assert np.isfinite(opened[i, j]) and opened[i, j] == 100.0
    assert np.isinf(opened[i + 3, j]) == np.isinf(cost[i + 3, j])  # only near the start
    assert escape_start(cost, (i + 5, j + 5), 1.5, 100.0) is None  # a passable start
    # A wall beyond, open at one end: the way out leads round it, not through it (the smoothing
    # runs on the opened costs; on the map's own, the start's infinite cost let it cut through).
    wall = int(grid.cells_of(np.array([[4.0, 0.0]]))[0][0])
    grid._lethal[wall : wall + 2, 3:] = True
    grid._zones_change((0, 0), grid.shape)
    path = run.update(0.0, np.array([0.0, 0.0, 0.0]), None)
    assert run.status == "tracking" and len(path) >= 3
    x0, y0 = grid.origin
    cost = run._cost()
    assert np.all(np.isinf(cost[wall : wall + 2, 3:]))  # the planner saw the wall
    beyond = [
        _segment_max_cost(*path[a, :2], *path[a + 1, :2], cost, x0, y0, grid.resolution)
        for a in range(1, len(path) - 1)
    ]
    assert np.isfinite(max(beyond))


def test_the_maps_zones_are_read_only_outside_it():
    """The planner keeps costs made from the map's zones and redoes them where the map says
    they changed: a zone written from outside would go unseen, so it cannot be written."""
    import pytest

    grid = _planner().grid
    for zone in (grid.lethal, grid.inflated):
        with pytest.raises(ValueError, match="read-only"):
            zone[0, 0] = True
    twin = copy.deepcopy(grid)  # (a copy's zones are its own, and still the ones it writes)
    grid.integrate(scan(WALL, np.array([0.0, 0.0]), LidarParams(n_beams=360)))
    assert grid.lethal.any() and grid.inflated.any()  # the map's own stamps show through
    assert not twin.lethal.any()
    twin.integrate(scan(WALL, np.array([0.0, 0.0]), LidarParams(n_beams=360)))
    np.testing.assert_array_equal(twin.lethal, grid.lethal)


def test_a_keep_out_zone_marked_on_the_map_turns_the_next_plan():
    """A zone marked occupied between two plans (OccupancyGrid.mark_occupied) reaches the
    planner's kept costs: the next plan goes round it."""
    run = _planner()
    g = np.array([0.0, 0.0, 0.0])
    straight = run.plan(0.0, g)
    assert np.allclose(straight[:, 1], 0.0)  # nothing mapped: straight to the goal
    xs, ys = np.meshgrid(np.arange(4.0, 5.0, 0.25), np.arange(-1.0, 1.0, 0.25))
    run.grid.mark_occupied(np.column_stack([xs.ravel(), ys.ravel()]))
    path = run.plan(0.1, g)
    np.testing.assert_array_equal(
        run._cost(), _cell_costs(run.grid.inflated, run.grid.lethal, 10.0, None)
    )
    assert not run.grid.any_lethal(run._path_cells)
    assert np.max(np.abs(path[:, 1])) > 1.0  # round the zone


def test_a_governor_stuck_on_a_passable_path_gets_another_way():
    """Standing still 3 s in front of a gap the map calls passable (the certificate does not):
    the path's next metre is marked impassable and the new plan goes another way; the mark
    expires, and nothing happens near the goal or while moving."""
    run = _planner(replan_period=100.0, stuck_time=3.0, stuck_memory=10.0)
    g = np.array([0.0, 0.0, 0.0])
    first = run.update(0.0, g, None)
    assert np.max(np.abs(first[:, 1])) < 1e-9  # straight at the goal
    for k in range(1, 30):
        run.update(0.1 * k, g, None)  # 2.9 s: not yet
    assert run.stuck_events == 0 and run.replans == 1
    detour = run.update(3.0, g, None)
    assert run.stuck_events == 1 and run.replans == 2
    assert np.max(np.abs(detour[:, 1])) > 0.2  # around the marked cells
    assert run.report()["stuck_events"] == 1
    # A moving governor is never stuck.
    moving = _planner(replan_period=100.0, stuck_time=3.0)
    for k in range(60):
        moving.update(0.1 * k, np.array([0.05 * k, 0.0, 0.0]), None)
    assert moving.stuck_events == 0
    # Standing at the goal is arriving, not being stuck.
    arrived = _planner(replan_period=100.0, stuck_time=3.0)
    for k in range(60):
        arrived.update(0.1 * k, np.array([8.9, 0.0, 0.0]), None)
    assert arrived.stuck_events == 0
    # Off (stuck_time 0): never.
    off = _planner(replan_period=100.0, stuck_time=0.0)
    for k in range(60):
        off.update(0.1 * k, g, None)
    assert off.stuck_events == 0


def _governor_in_a_walls_lethal_zone():
    """A planner that has mapped a wall from three poses, and a governor 0.25 m below it: in
    its lethal zone (lethal radius 0.35 m)."""
    wall = World.from_shapes(polygons=[[(-1.0, 2.0), (2.6, 2.0), (2.6, 2.1), (-1.0, 2.1)]])
    run = GridPlanner(
        goal=np.array([2.0, 3.0, 0.0]),
        bounds=(-2, -1, 5, 5),
        grid=GridParams(resolution=0.1, inflation=0.5, lethal_radius=0.35),
        params=GridPlannerParams(),
    ).begin()
    for x in (0.0, 1.0, 2.0):
        run.grid.integrate(scan(wall, np.array([x, 1.75]), LidarParams(n_beams=720)))
    return run, np.array([2.0, 1.75, 0.0])


def test_a_path_from_inside_the_lethal_zone_goes_round_the_wall_not_through_it():
    """A governor may rest in a wall's lethal zone (its cell impassable). The smoothed path from
    it may cross that zone — how near it goes is the certificate's to decide — but never the
    wall's own cells. (Before session 14 the start cell's infinite cost let every cut from it
    pass: the path ran straight through the wall to a goal behind it.)"""
    from safetrack.mapping.occupancy import OCCUPIED

    run, g = _governor_in_a_walls_lethal_zone()
    assert not np.isfinite(run._cost()[run._cell_of(g)])
    path = run.plan(0.0, g)
    assert run.status == "tracking"
    for a, b in itertools.pairwise(path):
        for s in np.linspace(0.0, 1.0, 400):
            cell = tuple(run.grid.cells_of((a[:2] + s * (b[:2] - a[:2]))[None, :])[0])
            assert run.grid.state[cell] != OCCUPIED
    assert np.max(path[:, 0]) > 2.6  # round the wall's end
    # The first cut runs across the lethal zone (cells beyond the start's that A* may not
    # enter), not first out of it.
    cost, start = run._cost(), run._cell_of(g)
    crossed = {
        tuple(run.grid.cells_of((path[0, :2] + s * (path[1, :2] - path[0, :2]))[None, :])[0])
        for s in np.linspace(0.0, 1.0, 400)
    }
    assert any(c != start and not np.isfinite(cost[c]) for c in crossed)


def test_the_smoothing_opens_the_start_zone_in_the_kept_cost_and_shuts_it_again(monkeypatch):
    """From a start in the lethal zone the path is smoothed on the cost with that zone opened
    (escape_start's copy at cost 0, the wall's cells shut), opened in the planner's kept cost
    itself; after the plan the kept cost is as it was, cell for cell."""
    import safetrack.planner.grid_planner as gp
    from safetrack.mapping.occupancy import OCCUPIED

    run, g = _governor_in_a_walls_lethal_zone()
    before = run._cost().copy()
    start = run._cell_of(g)
    seen = []
    shortcut = gp.shortcut_path
    monkeypatch.setattr(
        gp, "shortcut_path", lambda xy, cost, *a: seen.append(cost.copy()) or shortcut(xy, cost, *a)
    )
    run.plan(0.0, g)
    radius = (0.35 + 0.1) / 0.1
    expected = escape_start(before, start, radius, 0.0, obstacles=run.grid.state == OCCUPIED)
    assert len(seen) == 1 and np.any(expected != before)
    np.testing.assert_array_equal(seen[0], expected)
    assert run._cost() is run._zone_costs
    np.testing.assert_array_equal(run._cost(), before)


def test_an_escape_from_the_lethal_zone_never_plans_through_a_wall():
    """A governor hemmed in by its lethal zone, a wall one cell thick right ahead: the escape
    opens the zone round it, but the wall's own cells stay impassable, so the way out leads
    round the wall's end (before session 15 the wall's cells were opened too, and the cheapest
    way out ran straight through it)."""
    from safetrack.mapping.occupancy import OCCUPIED

    run = GridPlanner(
        goal=np.array([15.0, 10.0, 0.0]),
        bounds=(0, 0, 20, 21),
        grid=GridParams(1.0, 0.0, 0.5),  # the escape opens 1.5 cells round the start
        params=GridPlannerParams(),
    ).begin()
    start, goal = (10, 10), (15, 10)
    cost = np.ones(run.grid.shape)
    cost[9:12, 9:12] = np.inf  # the lethal ring: the plain search fails
    cost[start] = np.inf
    run.grid.state[11, 9:12] = OCCUPIED  # the wall, the ring's +x side
    assert len(run._search(cost, start, goal)) == 0
    cells, opened = run._plan_cells(cost, start, goal, 0.0)
    assert len(cells) and run.goal_lost() is None
    crossed = [tuple(c) for c in cells[1:] if run.grid.state[tuple(c)] == OCCUPIED]
    assert crossed == []
    assert np.all(np.isinf(opened[11, 9:12]))  # the wall, as the smoothing sees it
    assert opened[10, 11] == opened[9, 10] > 1.0  # the rest of the ring: open, dear


def test_a_governor_off_the_map_is_planned_back_from_the_nearest_cell():
    """Evading a mover, the governor may leave the mapped area (the map covers the world and a
    margin). A plan then starts at g and runs back to the map's nearest cell, instead of no
    plan at all: before session 15 every one of the 18 map-blocked runs of the 1000-run dynamic
    audit was a robot that had left the map and stood there, 'blocked', to the time limit."""
    for g in ([0.0, 8.0, 0.0], [-5.0, -9.0, 0.0], [15.0, 0.5, 0.0]):
        run = _planner()
        g = np.array(g)
        path = run.update(0.0, g, None)
        assert run.status == "tracking" and run.blocked_plans == 0
        assert np.array_equal(path[0], g) and np.allclose(path[-1], run.goal)
        back = path[1, :2]  # the first waypoint: on the map
        x0, y0 = run.grid.origin
        nx, ny = run.grid.shape
        res = run.grid.resolution
        assert x0 <= back[0] <= x0 + nx * res and y0 <= back[1] <= y0 + ny * res
    # The lost-for-good verdict compares the same clamped cell.
    assert run.goal_lost(g) is None


def test_kept_zone_costs_equal_fresh_ones_as_the_map_grows_and_forgets():
    """The planner keeps its zones' costs and redoes them where the map changed: after every
    scan they equal costs made afresh from the whole map, while obstacles come and go (the
    map forgets the gone ones) and while stuck marks come and expire."""
    run = GridPlanner(
        goal=np.array([9.0, 0.0, 0.0]),
        bounds=(-2, -6, 12, 6),
        grid=GridParams(0.1, 0.3, 0.1, forget_after=3),
        params=GridPlannerParams(inflation_cost=2.0),
    ).begin()
    rng = np.random.default_rng(3)
    lidar = LidarParams(n_beams=180, max_range=8.0)
    for k in range(40):
        circles = [((float(x), float(y)), 0.3) for x, y in rng.uniform((-1, -5), (11, 5), (4, 2))]
        if k % 10 < 5:
            circles.append(((4.0, 0.0), 0.5))  # a box that stands, then goes, then comes back
        position = rng.uniform((-1, -2), (3, 2))
        run.grid.integrate(scan(World.from_shapes(circles=circles), position, lidar))
        if k == 20:
            run._stuck_cells = np.array([[30, 40], [31, 40]], dtype=np.int64)
        if k == 25:
            run._stuck_cells = np.zeros((0, 2), dtype=np.int64)
        fresh = _cell_costs(run.grid.inflated, run.grid.lethal, 2.0, None)
        fresh[run._stuck_cells[:, 0], run._stuck_cells[:, 1]] = np.inf
        assert np.array_equal(run._cost(), fresh), k
    assert run.grid.forgotten > 0
    assert np.isfinite(run._cost()[30, 40]) == np.isfinite(fresh[30, 40])  # the mark is gone
