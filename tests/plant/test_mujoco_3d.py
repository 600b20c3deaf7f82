"""The 3-D MuJoCo backend: its rays and distances against the analytic primitives, forest3d
flown certified on MuJoCo's robot, and what it refuses (meshes)."""

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the mujoco extra is not installed")
pytest.importorskip("trimesh", reason="the 3d extra (trimesh) is not installed")

from safetrack.config import build, load_builtin, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.plant.mujoco_3d import (
    MujocoFlyerParams,
    MujocoWorld3D,
    build_flyer_scene,
    identified_drag,
)
from safetrack.simulator import simulate


def _forest():
    loop, _ = build(load_builtin("forest3d"))
    return loop


def test_mujoco_rays_and_distances_match_the_analytic_primitives():
    loop = _forest()
    world = loop.world
    scene = build_flyer_scene(world, loop.plant, 0.2, MujocoFlyerParams(), 0.0025)
    mj = MujocoWorld3D(scene)
    rng = np.random.default_rng(0)
    origin = np.array([0.3, 0.1, 1.5])
    dirs = rng.normal(size=(400, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ours, theirs = world.raycast(origin, dirs, 12.0), mj.raycast(origin, dirs, 12.0)
    assert np.array_equal(np.isinf(ours), np.isinf(theirs))
    hit = np.isfinite(ours)
    assert hit.sum() > 100 and np.allclose(ours[hit], theirs[hit], atol=1e-5)
    points = rng.uniform([0, -4, 0.5], [20, 4, 4.5], (200, 3))
    outside = world.signed_distance(points) > 0.05
    assert np.allclose(
        mj.signed_distance(points[outside]), world.signed_distance(points[outside]), atol=1e-4
    )


def test_forest3d_on_mujoco_is_certified():
    data = load_builtin("forest3d").model_dump(mode="json", exclude={"base_dir", "source"})
    data["physics"] = "mujoco"
    loop, x0 = build(parse_scenario(data))
    assert loop.plant.disturbance == pytest.approx(identified_drag(loop.plant, MujocoFlyerParams()))
    result = simulate(loop, x0)
    s = result.summary()
    assert result.reached_goal and s["collisions"] == 0 and s["certified"] is True
    assert s["invariant_violations"] == 0 and s["min_true_clearance"] > 0
    # The drag slows it: not the safetrack plant's trajectory, but close to it.
    assert 11.0 < result.time_to_goal < 14.0


def test_mujoco_refuses_a_mesh_world(tmp_path):
    import trimesh

    trimesh.creation.icosphere(subdivisions=2, radius=1.0).export(tmp_path / "rock.stl")
    data = load_builtin("forest3d").model_dump(mode="json", exclude={"base_dir", "source"})
    data["physics"] = "mujoco"
    data["world"] = {
        "file": str(tmp_path / "rock.stl"),
        "offset": [8.0, 0.0, 1.5],
        "bounds": [-2, -5, 0, 22, 5, 5],
    }
    with pytest.raises(ScenarioError, match="convex hull"):
        build(parse_scenario(data))


def test_a_held_push_cannot_take_the_flyer_past_its_speed_limit():
    """The flyer's motors cut the push along its velocity once it is at its top speed, at every
    physics step of a held input (set once a period, a held push overshot: 2.033 m/s)."""
    loop, _ = build(load_builtin("forest3d").model_copy(update={"physics": "mujoco"}))
    plant, config = loop.plant, loop.config
    step = plant.period_integrator(
        loop.design, loop.safety.governor_gain, config.dt, config.substeps
    )
    x = np.array([5.0, 1.9, 5.0, 0.0, 3.0, 0.0])  # just below the limit, along x
    g = np.array([5.0, 5.0, 3.0])
    speeds = []
    for _ in range(100):
        x, _, _ = step(x, g, g, u_held=np.array([4.0, 0.0, 0.0]))
        speeds.append(float(np.linalg.norm(x[[1, 3, 5]])))
    limit = plant.plant.speed_limit
    # One physics step's acceleration past the limit at most (the motors see the speed once a
    # step).
    assert max(speeds) <= limit + plant.plant.acceleration_limit * config.dt / config.substeps
