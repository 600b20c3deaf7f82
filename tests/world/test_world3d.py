"""3-D worlds: exact signed distances of each primitive and of meshes, beams against them."""

import math

import numpy as np
import pytest

from safetrack.world.three_d import World3D, load_mesh_world, rotation_from_euler

trimesh = pytest.importorskip("trimesh", reason="the 3d extra (trimesh) is not installed")


def test_primitive_distances_by_hand():
    w = World3D(
        sphere_centers=[[0.0, 0.0, 0.0]],
        sphere_radii=[1.0],
        box_centers=[[10.0, 0.0, 0.0]],
        box_half_extents=[[1.0, 2.0, 3.0]],
        box_rotations=[np.eye(3)],
        cylinder_axes=[[0.0, 10.0]],
        cylinder_radii=[0.5],
        cylinder_z=[[0.0, 4.0]],
    )
    d = w.signed_distance(
        np.array(
            [
                [0.0, 0.0, 3.0],  # 2 above the sphere
                [0.0, 0.0, 0.25],  # inside the sphere, 0.75 deep
                [12.0, 0.0, 0.0],  # 1 from the box's +x face
                [12.0, 3.0, 4.0],  # off a corner: (1, 1, 1)
                [10.0, 0.0, 0.5],  # inside the box: 1 from the ±x faces
                [2.0, 10.0, 2.0],  # 1.5 from the cylinder's side
                [0.0, 10.0, 5.0],  # 1 above its top cap
                [1.5, 10.0, 6.0],  # off its top rim: (1, 2)
            ]
        )
    )
    np.testing.assert_allclose(d, [2.0, -0.75, 1.0, math.sqrt(3), -1.0, 1.5, 1.0, math.sqrt(5)])


def test_rotated_box_is_the_rotated_axis_aligned_box():
    rng = np.random.default_rng(0)
    rot = rotation_from_euler(0.3, -0.5, 1.1)
    c = np.array([1.0, -2.0, 0.5])
    h = np.array([0.4, 1.0, 0.2])
    rotated = World3D(box_centers=[c], box_half_extents=[h], box_rotations=[rot])
    aligned = World3D(box_centers=[[0, 0, 0]], box_half_extents=[h], box_rotations=[np.eye(3)])
    pts = rng.uniform(-3, 3, (200, 3))
    np.testing.assert_allclose(
        rotated.signed_distance(c + pts @ rot.T), aligned.signed_distance(pts), atol=1e-12
    )


def _random_world(rng):
    return World3D(
        sphere_centers=rng.uniform(-4, 4, (3, 3)),
        sphere_radii=rng.uniform(0.3, 1.0, 3),
        box_centers=rng.uniform(-4, 4, (3, 3)),
        box_half_extents=rng.uniform(0.2, 1.0, (3, 3)),
        box_rotations=[rotation_from_euler(*a) for a in rng.uniform(-1, 1, (3, 3))],
        cylinder_axes=rng.uniform(-4, 4, (3, 2)),
        cylinder_radii=rng.uniform(0.2, 0.6, 3),
        cylinder_z=np.sort(rng.uniform(-3, 3, (3, 2)), axis=1),
    )


def test_beams_stop_at_the_first_surface():
    rng = np.random.default_rng(1)
    for _ in range(5):
        w = _random_world(rng)
        origin = rng.uniform(-6, 6, 3)
        while w.signed_distance(origin[None])[0] <= 0.05:
            origin = rng.uniform(-6, 6, 3)
        dirs = rng.normal(size=(300, 3))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        ranges = w.raycast(origin, dirs, 20.0)
        hit = np.isfinite(ranges)
        assert hit.any() and (~hit).any()
        # A hit lies on a surface, and nothing lies on the beam before it.
        on = origin + ranges[hit, None] * dirs[hit]
        np.testing.assert_allclose(w.signed_distance(on), 0.0, atol=1e-9)
        for r, d in zip(ranges, dirs, strict=True):
            stop = min(r, 20.0)
            samples = origin + np.linspace(0, stop, 200, endpoint=False)[:, None] * d
            assert np.all(w.signed_distance(samples) > -1e-9)


def test_mesh_distances_and_beams_match_the_box_it_is(tmp_path):
    mesh = trimesh.creation.box(extents=[2.0, 1.0, 0.5])
    path = tmp_path / "crate.stl"
    mesh.export(path)
    w = load_mesh_world(path, scale=2.0, offset=(1.0, 0.0, -1.0))
    box = World3D(
        box_centers=[[1.0, 0.0, -1.0]],
        box_half_extents=[[2.0, 1.0, 0.5]],
        box_rotations=[np.eye(3)],
    )
    rng = np.random.default_rng(2)
    pts = rng.uniform(-4, 5, (300, 3))
    np.testing.assert_allclose(w.signed_distance(pts), box.signed_distance(pts), atol=1e-9)
    origin = np.array([-3.0, 0.2, -0.8])
    dirs = rng.normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    mesh_ranges, box_ranges = w.raycast(origin, dirs, 30.0), box.raycast(origin, dirs, 30.0)
    np.testing.assert_array_equal(np.isfinite(mesh_ranges), np.isfinite(box_ranges))
    hit = np.isfinite(box_ranges)
    # Embree works in single precision; the mesh's ranges are never beyond the true hit.
    assert np.all(mesh_ranges[hit] <= box_ranges[hit] + 1e-9)
    np.testing.assert_allclose(mesh_ranges[hit], box_ranges[hit], rtol=3e-5)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="world.spheres: need one radius > 0 per centre"):
        World3D(sphere_centers=[[0, 0, 0]], sphere_radii=[-1.0])
    with pytest.raises(ValueError, match="world.cylinders: z ranges must have top > bottom"):
        World3D(cylinder_axes=[[0, 0]], cylinder_radii=[1.0], cylinder_z=[[2.0, 1.0]])
    with pytest.raises(ValueError, match="world.boxes: a rotation must be orthonormal"):
        World3D(
            box_centers=[[0, 0, 0]], box_half_extents=[[1, 1, 1]], box_rotations=[2 * np.eye(3)]
        )
