import numpy as np
import pytest

from safetrack.errors import InvalidParameterError
from safetrack.mapping.occupancy import GridParams, OccupancyGrid, inflate
from safetrack.sensor.lidar import LidarParams, scan
from safetrack.sensor.scan import LaserScan
from safetrack.world import RasterWorld, World


def test_hits_marked_and_reported_once():
    w = World.from_shapes(polygons=[[(3, -1), (4, -1), (4, 1), (3, 1)]])
    grid = OccupancyGrid(GridParams(resolution=0.5, inflation=0.0), (-5, -5, 5, 5))
    s = scan(w, np.zeros(2), LidarParams(n_beams=360))
    new = grid.integrate(s)
    assert len(new) > 0
    # The face x = 3 is the left edge of column (3 + 5)/0.5 = 16: every hit on it is binned in
    # the obstacle's column, never by rounding in column 15 in front of it.
    assert set(new[:, 0]) == {16}
    assert set(new[:, 1]) == set(range(8, 12))
    assert len(grid.integrate(s)) == 0


def test_hits_on_a_raster_mark_its_occupied_cells_only():
    # A raster world's surfaces are cell boundaries, where rounding the hit picks either side.
    occupied = np.zeros((40, 40), dtype=bool)
    occupied[25:30, 5:35] = True
    occupied[5:35, 30:33] = True
    occupied[8, 8:20] = True
    world = RasterWorld(occupied, origin=(-2.0, -2.0), resolution=0.25)
    grid = OccupancyGrid(GridParams(resolution=0.25, inflation=0.0), world.bounds)
    marked = 0
    for origin in ([1.5, 1.5], [2.3, 4.1], [0.7, 2.9]):
        marked += len(grid.integrate(scan(world, np.asarray(origin), LidarParams(n_beams=720))))
    hit = grid.state == 1
    assert marked > 40
    assert not np.any(hit & ~occupied), "a hit was binned in a free cell"


def test_incremental_inflation_equals_full_dilation():
    rng = np.random.default_rng(0)
    grid = OccupancyGrid(
        GridParams(resolution=0.5, inflation=1.0, lethal_radius=0.5), (0, 0, 20, 20)
    )
    w = World.from_shapes(circles=[(tuple(rng.uniform(2, 18, 2)), 0.5) for _ in range(12)])
    for origin in rng.uniform(1, 19, (6, 2)):
        grid.integrate(scan(w, origin, LidarParams(n_beams=180)))
    occupied = grid.state == 1
    np.testing.assert_array_equal(grid.inflated, inflate(occupied, 1.0, 0.5))
    np.testing.assert_array_equal(grid.lethal, inflate(occupied, 0.5, 0.5))


def test_incremental_inflation_clipped_at_the_grid_edge():
    # Obstacles on the grid's edge: their discs reach past it and must be clipped, as scipy's.
    w = World.from_shapes(polygons=[[(-1, -1), (11, -1), (11, 0.2), (-1, 0.2)]])
    grid = OccupancyGrid(
        GridParams(resolution=0.5, inflation=1.5, lethal_radius=1.0), (0, 0, 10, 6)
    )
    grid.integrate(scan(w, np.array([5.0, 3.0]), LidarParams(n_beams=720)))
    occupied = grid.state == 1
    assert occupied[:, 0].sum() > 10
    np.testing.assert_array_equal(grid.inflated, inflate(occupied, 1.5, 0.5))
    np.testing.assert_array_equal(grid.lethal, inflate(occupied, 1.0, 0.5))


def test_inflation_radius_against_brute_force():
    occ = np.zeros((21, 21), dtype=bool)
    occ[10, 10] = True
    infl = inflate(occ, 1.0, 0.25)  # 4 cells
    ii, jj = np.mgrid[0:21, 0:21]
    np.testing.assert_array_equal(infl, (ii - 10) ** 2 + (jj - 10) ** 2 <= 16)


def test_free_space_clearing_marks_unknown_only():
    w = World.from_shapes(circles=[((4.0, 0.0), 0.5)])
    grid = OccupancyGrid(GridParams(resolution=0.5, clear_free=True), (-5, -5, 5, 5))
    grid.integrate(scan(w, np.zeros(2), LidarParams(n_beams=90, max_range=4.0)))
    assert grid.state[10, 10] == 0  # the robot's own cell was seen free
    assert np.any(grid.state == 1)
    assert np.any(grid.state == -1)


def test_grid_params_validated():
    with pytest.raises(InvalidParameterError, match="mapping.resolution: must be > 0"):
        GridParams(resolution=0.0)


def test_noisy_hits_are_binned_where_the_surface_can_be_furthest():
    """Hits up to 3 cm short of a wall at x = 3.0 (bounded noise): binned 3 cm further, none
    lands in the free column in front of the wall (x in [2.9, 3.0) at 0.1 m cells); without the
    offset, some do."""
    w = World.from_shapes(polygons=[[(3, -1), (4, -1), (4, 1), (3, 1)]])
    params = LidarParams(n_beams=360, noise_std=0.01, noise_bound=0.03, seed=2)
    s = scan(w, np.zeros(2), params)
    columns = {}
    for offset in (0.0, 0.03):
        grid = OccupancyGrid(GridParams(0.1, 0.0, 0.0, False, offset), (-5, -5, 5, 5))
        columns[offset] = set(grid.integrate(s)[:, 0])
    assert 79 in columns[0.0]  # x in [2.9, 3.0): in front of the wall
    assert min(columns[0.03]) >= 80


def _beam_along_x(y: float, hit_at: float) -> LaserScan:
    return LaserScan(np.array([hit_at]), 0.0, 1.0, 0.0, 10.0, np.array([0.0, y, 0.0]))


def test_beams_through_the_free_part_of_an_edge_cell_do_not_forget_it():
    # 0.5 m cells; the cell [2, 2.5) x [0, 0.5) holds an obstacle's edge, hit at y = 0.25.
    grid = OccupancyGrid(GridParams(0.5, 0.0, forget_after=3), (-1.0, -1.0, 5.0, 1.0))
    grid.integrate(_beam_along_x(0.25, 2.2))
    cell = tuple(grid.cells_of(np.array([[2.2, 0.25]]))[0])
    assert grid.state[cell] == 1
    # Beams past the obstacle through the cell's outer part (y = 0.45: outside its inner
    # half [0.125, 0.375]) say nothing of the part the obstacle covers.
    for _ in range(5):
        grid.integrate(_beam_along_x(0.45, 4.0))
    assert grid.state[cell] == 1
    # Through its middle, three scans without a hit: the obstacle has gone.
    for k in range(3):
        assert grid.state[cell] == 1, k
        grid.integrate(_beam_along_x(0.25, 4.0))
    assert grid.state[cell] == 0 and grid.forgotten == 1


def test_kept_beam_trig_serves_the_same_angles_only():
    """The map keeps the beams' cos and sin while the scans share one read-only array of
    angles; a scan with other angles (a turned partial field of view) gets its own: every map
    equals one built from scans with fresh, writeable angles."""
    w = World.from_shapes(
        polygons=[[(3, -1), (4, -1), (4, 1), (3, 1)], [(-3, 2), (-2, 3), (-4, 3)]]
    )
    params = GridParams(resolution=0.25, inflation=0.0, clear_free=True, forget_after=3)
    kept = OccupancyGrid(params, (-5, -5, 5, 5))
    fresh = OccupancyGrid(params, (-5, -5, 5, 5))
    lidar = LidarParams(n_beams=360)
    turned = LidarParams(n_beams=90, fov=np.pi)
    scans = [
        scan(w, np.array([0.0, 0.0]), lidar),
        scan(w, np.array([0.5, -0.5]), turned, heading=0.7),
        scan(w, np.array([-1.0, 0.5]), lidar),
    ]
    assert scans[0].angles is scans[2].angles and not scans[0].angles.flags.writeable
    for s in scans:
        copy = LaserScan(
            ranges=s.ranges,
            angle_min=s.angle_min,
            angle_increment=s.angle_increment,
            range_min=0.0,
            range_max=s.range_max,
            pose=s.pose,
        )
        np.testing.assert_array_equal(copy.angles, s.angles)
        assert copy.angles is not s.angles
        np.testing.assert_array_equal(kept.integrate(s), fresh.integrate(copy))
        np.testing.assert_array_equal(kept.state, fresh.state)
    assert kept._kept_trig is not None and kept._kept_trig[0] is scans[2].angles
    assert (kept.state == 1).sum() > 10 and (kept.state == 0).sum() > 100


def test_a_keep_out_zone_is_marked_with_its_zones_and_never_forgotten():
    """mark_occupied: the cells of the given points become occupied with their lethal and
    inflated zones (scipy's dilation of the occupied cells), the map reports the change, and a
    forgetting map keeps them while beams pass through the empty space they mark."""
    grid = OccupancyGrid(
        GridParams(resolution=0.1, inflation=0.4, lethal_radius=0.2, forget_after=3),
        (-3, -3, 3, 3),
    )
    xs, ys = np.meshgrid(np.arange(1.0, 1.5, 0.05), np.arange(-0.3, 0.3, 0.05))
    new = grid.mark_occupied(np.column_stack([xs.ravel(), ys.ravel()]))
    assert len(new) == 5 * 6 and np.all(grid.state[new[:, 0], new[:, 1]] == 1)
    occupied = grid.state == 1
    np.testing.assert_array_equal(grid.lethal, inflate(occupied, 0.2, 0.1))
    np.testing.assert_array_equal(grid.inflated, inflate(occupied, 0.4, 0.1))
    lo, hi = grid.take_zones_changed()
    assert lo[0] <= new[:, 0].min() - 4 and hi[0] >= new[:, 0].max() + 5
    assert len(grid.mark_occupied(np.array([[1.2, 0.0], [9.0, 9.0]]))) == 0  # known; off the grid
    # Nothing is there: every scan's beams pass through the zone, which stays.
    empty = World.from_shapes(polygons=[[(2.8, -3), (3.0, -3), (3.0, 3), (2.8, 3)]])
    for k in range(10):
        grid.integrate(scan(empty, np.array([0.0, 0.0]), LidarParams(n_beams=360), stamp=0.1 * k))
    assert np.all(grid.state[occupied] == 1) and np.all(grid.lethal[inflate(occupied, 0.2, 0.1)])
    assert grid.misses[new[:, 0], new[:, 1]].max() >= 3  # (passed through: would be forgotten)


def test_mark_occupied_refuses_points_that_are_not_rows_of_two():
    grid = OccupancyGrid(GridParams(resolution=0.5), (-1, -1, 1, 1))
    with pytest.raises(InvalidParameterError) as err:
        grid.mark_occupied(np.array([0.2, 0.3]))
    assert str(err.value) == (
        "points: must be finite (k, 2) positions [m] (got (2,)); "
        "give one (x, y) row per point to mark"
    )
