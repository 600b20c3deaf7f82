import math
from pathlib import Path

import numpy as np

from safetrack.world import RasterWorld, World
from safetrack.world.raycast import NO_TRIG, beam_trig, cast_grid, cast_shapes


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
        grid_args = (raster.occupied, -3.0, -3.0, 0.1, raster._center_distance)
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
