"""The MuJoCo backend: its rays and distances against the analytic geometry, the moving
governor certified on MuJoCo's robot, contact with a wall, and what it refuses."""

import math

import numpy as np
import pytest
from conftest import SHARED

pytest.importorskip("mujoco", reason="the mujoco extra is not installed")

from safetrack.cli import main
from safetrack.config import build, load_builtin, parse_scenario
from safetrack.mapping.formats import load_barn_world
from safetrack.plant.mujoco_omni import (
    MujocoParams,
    MujocoWorld,
    build_scene,
    identified_disturbance,
)
from safetrack.simulator import simulate


def _scene_of(world):
    loop, _ = build(load_builtin("fig4"))
    return MujocoWorld(build_scene(world, loop.plant, 0.2, MujocoParams(), 0.0025))


@pytest.mark.parametrize("kind", ["fig4", "barn"])
def test_mujoco_rays_and_distances_match_the_analytic_geometry(kind):
    if kind == "barn":
        if not (SHARED / "data/barn").is_dir():
            pytest.skip("../shared/data/barn is not beside this checkout")
        world = load_barn_world(SHARED / "data/barn/world_0.world")
        origins = np.array([[-2.25, 3.0], [-1.0, 8.0]])
    else:
        world = build(load_builtin("fig4"))[0].world
        # Off the grid of the polygons' vertices: a ray through a vertex exactly grazes it,
        # which the two casts may count differently (measure zero).
        origins = np.array([[2.03, 1.97], [18.01, 4.02], [24.04, 19.99]])
    engine = _scene_of(world)
    step = 2 * math.pi / 360
    for o in origins:
        ours = world.raycast(o, 0.0, step, 360, 25.0)
        theirs = engine.raycast(o, 0.0, step, 360, 25.0)
        assert np.array_equal(np.isfinite(ours), np.isfinite(theirs))
        both = np.isfinite(ours)
        np.testing.assert_allclose(theirs[both], ours[both], atol=1e-5)
    rng = np.random.default_rng(0)
    lo, hi = np.array(world.bounds[:2]), np.array(world.bounds[2:])
    points = rng.uniform(lo, hi, (40, 2))
    outside = world.signed_distance(points) > 0
    np.testing.assert_allclose(
        engine.signed_distance(points[outside]), world.signed_distance(points[outside]), atol=1e-6
    )
    # Inside it says so (the depth in one convex piece, a lower bound on the true depth).
    assert np.all(engine.signed_distance(points[~outside]) < 0)


def test_mujoco_distances_skip_only_geoms_that_cannot_be_nearest():
    """The nearest-box-first search equals asking every obstacle geom (a turned box and the
    convex meshes of fig4 included), bit for bit, inside the obstacles and out."""
    import mujoco

    from safetrack.plant.mujoco_omni import LIDAR_HEIGHT, PROBE_RADIUS

    world = build(load_builtin("fig4"))[0].world
    scene = _scene_of(world).scene
    rng = np.random.default_rng(1)
    lo, hi = np.array(world.bounds[:2]), np.array(world.bounds[2:])
    points = np.column_stack([rng.uniform(lo, hi, (300, 2)), np.full(300, LIDAR_HEIGHT)])
    data, probe = scene.queries, scene.probe_geom
    brute = []
    for p in points:
        data.geom_xpos[probe] = p
        brute.append(
            min(
                mujoco.mj_geomDistance(scene.model, data, probe, int(j), 50.0, None)
                for j in scene.obstacle_geoms
            )
            + PROBE_RADIUS
        )
    found = scene.distances(points)
    assert np.any(found < 0) and np.any(found > 1.0)
    np.testing.assert_array_equal(found, np.array(brute))


def test_mujoco_distances_find_the_deepest_of_overlapping_geoms():
    """Inside two overlapping obstacles the distance is the deeper one's, though the other's
    box is the nearer (a box bounds its geom's signed distance from below inside it too)."""
    from safetrack.world import World

    world = World(circle_centers=np.array([[0.0, 0.0], [1.0, 0.0]]), circle_radii=[1.0, 0.2])
    engine = _scene_of(world)
    # At (0.95, 0): 0.05 deep in the big circle, 0.15 in the small one.
    assert engine.signed_distance(np.array([[0.95, 0.0]]))[0] == pytest.approx(-0.15, abs=1e-6)
    points = np.array([[0.9 + 0.01 * k, 0.02 * (k % 3)] for k in range(10)])
    np.testing.assert_allclose(
        engine.signed_distance(points), world.signed_distance(points), atol=1e-6
    )


def test_the_moving_governor_is_certified_on_mujocos_robot():
    scenario = load_builtin("fig4").model_copy(update={"physics": "mujoco"})
    loop, x0 = build(scenario)
    # The joints' friction is what the certificate is told to absorb.
    assert loop.plant.disturbance == pytest.approx(
        identified_disturbance(loop.plant.plant, MujocoParams())
    )
    result = simulate(loop, x0)
    s = result.summary()
    assert s["outcome"] == "reached" and s["collisions"] == 0
    assert s["invariant_violations"] == 0 and s["certified"]
    assert s["min_true_clearance"] > 0 and s["mujoco_contacts"] == 0


def test_mujoco_stops_a_robot_at_a_wall_and_the_contact_counts():
    data = {
        "robot": {"footprint_radius": 0.2, "max_speed": 2.0, "max_acceleration": 4.0},
        "safety": {"method": "unguarded"},
        "sensing": {"type": "lidar", "n_beams": 360},
        "world": {"polygons": [[[3.0, -3.0], [3.5, -3.0], [3.5, 3.0], [3.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [8.0, 0.0, 0.0]],
        "simulation": {"t_max": 4.0},
        "physics": "mujoco",
    }
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    assert result.summary()["collisions"] > 0
    assert result.summary()["mujoco_contacts"] > 0  # MuJoCo's own contact list agrees
    # The wall's contact force holds the body: it never gets through.
    assert result.trajectory["y"][:, 0].max() < 3.5


def test_mujoco_refuses_what_it_does_not_build(tmp_path, capsys):
    world = SHARED / "data/dynabarn/world_0.world"
    if not world.is_file():
        pytest.skip("../shared/data/dynabarn is not beside this checkout")
    code = main(["run", "--world", str(world), "--physics", "mujoco", "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mujoco builds static worlds only" in err[0]
    code = main(["run", "--physics", "mujoco", "--method", "pbf", "--out", str(tmp_path)])
    assert code == 2
    assert "robot.disturbance" in capsys.readouterr().err


def test_polygons_become_few_convex_pieces_that_cover_them_exactly():
    import shapely

    from safetrack.plant.mujoco_omni import _prisms, _rectangle

    comb = shapely.Polygon(load_builtin("fig4").world.polygons[3])  # rectilinear, 12 corners
    ring = shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], [[(2, 2), (8, 2), (8, 8), (2, 8)]])
    zigzag = shapely.Polygon(load_builtin("fig4").world.polygons[2])
    for polygon, count, rectangles in ((comb, 5, 5), (ring, 4, 4), (zigzag, 3, 0)):
        pieces = [shapely.Polygon(p) for p in _prisms(polygon)]
        assert len(pieces) == count
        assert sum(_rectangle(np.asarray(p.exterior.coords)[:-1]) is not None for p in pieces) == (
            rectangles
        )
        # They cover the polygon and do not overlap (their areas add up to its area).
        assert shapely.union_all(pieces).symmetric_difference(polygon).area < 1e-12
        assert sum(p.area for p in pieces) == pytest.approx(polygon.area, rel=1e-12)
        for p in pieces:
            assert p.exterior.is_ccw and p.convex_hull.area == pytest.approx(p.area, rel=1e-12)


def test_vertices_at_nearly_the_same_x_still_build_in_mujoco():
    """A polygon whose vertices are 1e-12 m apart in x would be cut into a sliver whose hull
    MuJoCo cannot build; it is triangulated instead, and its rays still match shapely's."""
    import shapely

    from safetrack.plant.mujoco_omni import _prisms
    from safetrack.world import World

    nearly = [(0.0, 0.0), (1.0, 0.0), (1.0 + 1e-12, 1.0), (2.0, 1.0), (2.0, 2.0), (0.0, 2.0)]
    polygon = shapely.Polygon(nearly)
    pieces = [shapely.Polygon(p) for p in _prisms(polygon)]
    assert shapely.union_all(pieces).symmetric_difference(polygon).area < 1e-12
    world = World(polygons=(polygon,), bounds=(-2.0, -2.0, 4.0, 4.0))
    engine = _scene_of(world)  # compiles
    origin = np.array([-1.03, 0.97])
    step = 2 * math.pi / 360
    ours = world.raycast(origin, 0.0, step, 360, 25.0)
    theirs = engine.raycast(origin, 0.0, step, 360, 25.0)
    assert np.array_equal(np.isfinite(ours), np.isfinite(theirs))
    np.testing.assert_allclose(theirs[np.isfinite(ours)], ours[np.isfinite(ours)], atol=1e-5)


def test_a_turned_rectangle_is_a_box_whose_rays_and_distances_match_the_geometry():
    """A rectangle at 30° becomes one MJCF box with a yaw quaternion: MuJoCo's rays and
    distances against it match the analytic polygon's (a wrong quaternion axis or sign would
    put the box at −30° or on its side)."""
    import shapely
    from shapely import affinity

    from safetrack.world import World

    turned = affinity.rotate(shapely.box(-1.5, -0.4, 1.5, 0.4), 30.0, origin=(0.0, 0.0))
    world = World(polygons=(turned,), bounds=(-5.0, -5.0, 5.0, 5.0))
    engine = _scene_of(world)
    assert list(engine.scene.model.geom_type).count(6) == 1  # mjGEOM_BOX
    step = 2 * math.pi / 360
    for origin in (np.array([-3.01, 0.02]), np.array([0.03, 2.97])):
        ours = world.raycast(origin, 0.0, step, 360, 25.0)
        theirs = engine.raycast(origin, 0.0, step, 360, 25.0)
        assert np.array_equal(np.isfinite(ours), np.isfinite(theirs))
        assert np.isfinite(ours).sum() > 20
        np.testing.assert_allclose(theirs[np.isfinite(ours)], ours[np.isfinite(ours)], atol=1e-6)
    points = np.random.default_rng(1).uniform(-4.0, 4.0, (60, 2))
    outside = world.signed_distance(points) > 0
    np.testing.assert_allclose(
        engine.signed_distance(points[outside]), world.signed_distance(points[outside]), atol=1e-6
    )


def test_mujoco_integrator_is_checked_and_used():
    """The backend's integrator is MuJoCo's implicitfast unless told otherwise (RK4 cost four
    model evaluations a step for no change the certificate can see: docs/ros2_mujoco.md); an
    unknown name is refused naming the key; and the choice reaches the model — RK4 and
    implicitfast part by millimetres over a 2 s manoeuvre at the robot's limits."""
    import mujoco

    from safetrack.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError) as caught:
        MujocoParams(integrator="rk4")
    assert str(caught.value) == (
        "mujoco.integrator: is not one of MuJoCo's integrators (got 'rk4'); "
        "use one of implicitfast, Euler, implicit, RK4"
    )
    loop, _ = build(load_builtin("fig4"))
    ends = {}
    for name in ("implicitfast", "RK4"):
        params = MujocoParams() if name == "implicitfast" else MujocoParams(integrator=name)
        scene = build_scene(loop.world, loop.plant, 0.2, params, 0.0025)
        expected = getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}")
        assert scene.model.opt.integrator == expected
        m, d = scene.model, scene.dynamics
        d.qpos[:] = (2.0, 2.0, 0.0)
        for k in range(800):
            force = 2.0 * loop.plant.params.mass * (1.0 if k < 400 else -1.0)
            d.ctrl[:] = (force, 0.5 * force, 0.1)
            mujoco.mj_step(m, d)
        ends[name] = np.array(d.qpos[:2])
    gap = float(np.max(np.abs(ends["implicitfast"] - ends["RK4"])))
    assert 0.0 < gap < 5e-3


@pytest.mark.parametrize("integrator", ["implicitfast", "RK4"])
def test_the_disturbance_the_certificate_is_told_covers_mujoco_at_every_physics_step(integrator):
    """What `physics: mujoco` tells the certificate (identified_disturbance) bounds ‖p̈ − u‖ at
    every physics step, not only on average over a period, through the manoeuvres that push
    the joints' damping and friction hardest: full acceleration from rest to top speed, then
    full reversal through zero speed, in 8 directions — on either integrator."""
    import mujoco

    loop, _ = build(load_builtin("fig4"))
    plant = loop.plant
    params = MujocoParams(integrator=integrator)
    told = identified_disturbance(plant, params)
    scene = build_scene(loop.world, plant, 0.2, params, 0.0025)
    m, d = scene.model, scene.dynamics
    h, mass = m.opt.timestep, plant.params.mass
    accel, speed = plant.acceleration_limit, plant.speed_limit
    worst = 0.0
    for k in range(8):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = (2.0, 2.0, 0.0)
        direction = np.array([math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)])
        for phase in (1.0, -1.0):
            for _ in range(int(1.2 * speed / accel / h)):
                v = np.array(d.qvel[:2])
                u = phase * accel * direction
                if phase > 0 and v @ v >= speed * speed:
                    u = np.zeros(2)  # at top speed, as every layer keeps it
                d.ctrl[:] = (mass * u[0], mass * u[1], 0.0)
                mujoco.mj_step(m, d)
                worst = max(worst, float(np.linalg.norm((d.qvel[:2] - v) / h - u)))
    assert 0.0 < worst <= told
