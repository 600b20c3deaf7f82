import math
from pathlib import Path

import numpy as np
from scipy import ndimage

from safetrack.world import RasterWorld, World
from safetrack.world.raycast import NO_TRIG, beam_trig, cast_grid, cast_shapes, raster_jump_tiles


def test_a_full_circles_kept_directions_are_the_casts_own_bit_for_bit():
    n, angle_min = 360, -math.pi
    step = 2.0 * math.pi / n
    cosines, sines = beam_trig(angle_min, step, n)
    assert not cosines.flags.writeable and not sines.flags.writeable
    for j in range(n):
        a = angle_min + j * step
        assert cosines[j] == math.cos(a) and sines[j] == math.sin(a)
    assert beam_trig(angle_min, step, n)[0] is cosines  # kept, not recomputed


def test_a_partial_field_of_view_keeps_no_directions():
    # Its first beam turns with the robot, so its angles differ every scan.
    cosines, sines = beam_trig(0.3, math.radians(270) / 270, 270)
    assert cosines is NO_TRIG and sines is NO_TRIG


def test_a_beam_to_a_circle_and_an_edge_by_hand():
    world = World.from_shapes(
        circles=[((3.0, 0.0), 1.0)], polygons=[[(-1, 4), (1, 4), (1, 5), (-1, 5)]]
    )
    n = 4  # beams along +x, +y, −x, −y
    ranges = world.raycast(np.zeros(2), 0.0, 2.0 * math.pi / n, n, 10.0)
    assert ranges[0] == 2.0
    assert abs(ranges[1] - 4.0) < 1e-12
    assert ranges[2] == math.inf and ranges[3] == math.inf


def test_kept_directions_give_the_same_ranges_as_computed_ones():
    rng = np.random.default_rng(4)
    n = 360
    step = 2.0 * math.pi / n
    cosines, sines = beam_trig(0.0, step, n)
    for _ in range(20):
        centers = rng.uniform(-8, 8, (6, 2))
        radii = rng.uniform(0.2, 1.0, 6)
        a = rng.uniform(-8, 8, (10, 2))
        edges = np.ascontiguousarray(np.hstack([a, a + rng.uniform(-2, 2, (10, 2))]))
        ox, oy = rng.uniform(-1, 1, 2)
        computed = cast_shapes(ox, oy, 0.0, step, n, 9.0, centers, radii, edges, NO_TRIG, NO_TRIG)
        kept = cast_shapes(ox, oy, 0.0, step, n, 9.0, centers, radii, edges, cosines, sines)
        assert np.isfinite(computed).sum() > 0
        assert np.array_equal(computed, kept)
        raster = RasterWorld(rng.random((60, 60)) < 0.05, origin=(-3.0, -3.0), resolution=0.1)
        grid_args = (raster._jump_tiles, 60, 60, -3.0, -3.0, 0.1)
        computed = cast_grid(ox, oy, 0.0, step, n, 9.0, *grid_args, NO_TRIG, NO_TRIG)
        kept = cast_grid(ox, oy, 0.0, step, n, 9.0, *grid_args, cosines, sines)
        assert np.array_equal(computed, kept)


_DATA = Path(__file__).resolve().parents[1] / "data"

# A raster, a lidar on a cell corner and 4 beams along the axes (cos(3π/2) = −1.8e-16): a case
# a randomized comparison of casts found, where the traversal never ended until session 15.
_EDGE_CAST = f"""
import numpy as np
from safetrack.world import RasterWorld
d = np.load({str(_DATA / "raster_edge_cast.npz")!r})
world = RasterWorld(d["occ"], (float(d["x0"]), float(d["y0"])), float(d["res"]))
ranges = world.raycast(d["o"], float(d["amin"]), float(d["step"]), int(d["n"]), float(d["mr"]))
print(" ".join(repr(float(r)) for r in ranges))
"""


def test_a_beam_along_a_cell_edge_from_a_corner_ends_at_the_true_range():
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", _EDGE_CAST], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    ranges = [float(v) for v in done.stdout.split()]
    d = np.load(_DATA / "raster_edge_cast.npz")
    world = RasterWorld(d["occ"], (float(d["x0"]), float(d["y0"])), float(d["res"]))
    # Each finite range ends on an occupied square (the truth, not the traversal), and the
    # point a little short of it is free.
    assert any(math.isfinite(r) for r in ranges)
    for j, r in enumerate(ranges):
        if not math.isfinite(r):
            continue
        a = float(d["amin"]) + j * float(d["step"])
        direction = np.array([math.cos(a), math.sin(a)])
        assert world.signed_distance(d["o"] + (r + 1e-9) * direction) <= 1e-9
        assert world.signed_distance(d["o"] + (r - 1e-6) * direction) > 0.0


def _true_ranges(occ, x0, y0, res, o, angles, max_range):
    """Each beam's entry into the nearest occupied square, by the slab test against every
    square (the geometry itself, no traversal)."""
    ix, iy = np.nonzero(occ)
    lo = np.stack([x0 + ix * res, y0 + iy * res], axis=1)
    hi = lo + res
    out = np.full(len(angles), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for j, a in enumerate(angles):
            d = np.array([math.cos(a), math.sin(a)])
            t1, t2 = (lo - o) / d, (hi - o) / d
            # A beam parallel to an axis: inside that slab for all t, or never.
            inside = (lo <= o) & (o <= hi)
            t_near = np.where(d == 0.0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
            t_far = np.where(d == 0.0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
            enter = np.maximum(t_near.max(axis=1), 0.0)
            hit = (t_far.min(axis=1) >= enter) & (enter <= max_range)
            if hit.any():
                out[j] = enter[hit].min()
    return out


def _hits_as_true(world, occ, origin, res, o, n, max_range):
    """Cast n beams round ``o`` and check them against the slab test on every square: the same
    beams hit, at the true range. Returns how many hit."""
    step = 2.0 * math.pi / n
    ranges = world.raycast(o, 0.0, step, n, max_range)
    truth = _true_ranges(occ, origin[0], origin[1], res, o, step * np.arange(n), max_range)
    assert np.array_equal(np.isfinite(ranges), np.isfinite(truth))
    finite = np.isfinite(truth)
    assert np.allclose(ranges[finite], truth[finite], rtol=0.0, atol=1e-9)
    return int(finite.sum())


def test_raster_ranges_are_the_true_entry_into_the_nearest_occupied_square():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(12):
        nx, ny = rng.integers(20, 70, 2)
        occ = rng.random((nx, ny)) < rng.choice([0.005, 0.03, 0.15])
        res, x0, y0 = float(rng.choice([0.05, 0.1])), -1.0, -2.0
        world = RasterWorld(occ, (x0, y0), res)
        for _ in range(3):
            o = np.array([x0, y0]) + rng.uniform(0.0, 1.0, 2) * np.array([nx, ny]) * res
            checked += _hits_as_true(world, occ, (x0, y0), res, o, 180, 6.0)
    assert checked > 1000


def test_long_jumps_and_beams_from_outside_a_thin_raster_end_at_the_true_range():
    # 601 × 9 cells (neither side a whole number of tiles), nearly empty: the middle cells'
    # jumps reach the 254-cell cap, and beams start outside the raster, some along it.
    occ = np.zeros((601, 9), dtype=bool)
    occ[[3, 596, 597], [4, 0, 8]] = True
    res, x0, y0 = 0.05, 0.0, 0.0
    world = RasterWorld(occ, (x0, y0), res)
    assert int(world._jump_tiles.max()) == 255  # 1 + the cap
    checked = 0
    for o in ([-0.7, 0.2], [30.4, 0.3], [15.0, -0.4], [15.0, 0.23]):
        checked += _hits_as_true(world, occ, (x0, y0), res, np.array(o), 720, 40.0)
    assert checked > 20
    empty = RasterWorld(np.zeros((20, 30), dtype=bool), (x0, y0), res)
    ranges = empty.raycast(np.array([0.5, 0.5]), 0.0, 2.0 * math.pi / 720, 720, 20.0)
    assert np.all(np.isinf(ranges))


def test_a_raster_cells_jump_never_reaches_an_occupied_square():
    rng = np.random.default_rng(5)
    nx, ny = 43, 50  # neither a whole number of 8-cell tiles
    occ = rng.random((nx, ny)) < 0.02
    occ[0, 0] = True
    tiles = raster_jump_tiles(occ, ndimage.distance_transform_edt(~occ))
    tiles_y = -(-ny // 8)
    ox, oy = np.nonzero(occ)
    for ix in range(nx):
        for iy in range(ny):
            cell = int(tiles[((ix // 8) * tiles_y + iy // 8) * 64 + (ix % 8) * 8 + iy % 8])
            if occ[ix, iy]:
                assert cell == 0
                continue
            # The nearest occupied square to any point of this cell, per axis the gap between
            # the two squares (in cells): a jump (the cast takes those of 2 cells or more)
            # must be shorter than it.
            gap = np.hypot(np.maximum(np.abs(ox - ix) - 1, 0), np.maximum(np.abs(oy - iy) - 1, 0))
            assert cell >= 1
            assert cell - 1 < gap.min() or cell - 1 == 0, (ix, iy)
            d = math.sqrt(((ox - ix) ** 2 + (oy - iy) ** 2).min())
            assert cell - 1 == max(math.floor(d - 1.5), 0)  # the bound, not a looser one
