import numpy as np
import shapely

from safetrack.mapping.occupancy import GridParams
from safetrack.planner.grid_planner import GridPlanner, GridPlannerParams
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
