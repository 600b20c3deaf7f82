"""Moving obstacles: trajectories, DynaBARN worlds, the lidar and the clearance against movers
where they are, the map that forgets, and the moving governor's passive safety, checked
against the true geometry."""

import dataclasses
import json
import math
import shutil

import numpy as np
import pytest
from conftest import SHARED

from safetrack.config import build, parse_scenario
from safetrack.errors import InvalidParameterError, MapFormatError, ScenarioError
from safetrack.governor import Status
from safetrack.governor.moving import braking_distance, chain_times, moved_obstacle_distances
from safetrack.mapping.formats import is_dynabarn_world, load_dynabarn_world
from safetrack.mapping.occupancy import GridParams, OccupancyGrid
from safetrack.sensor.lidar import LidarParams, scan
from safetrack.sensor.scan import LaserScan
from safetrack.simulator import simulate
from safetrack.world.movers import KeyframeTrajectory, Mover, MovingWorld, random_walk

DYNABARN = SHARED / "data/dynabarn"
requires_dynabarn = pytest.mark.skipif(
    not DYNABARN.is_dir(), reason="../shared/data/dynabarn is not beside this checkout"
)


def test_keyframes_are_passed_through_and_the_spline_is_gazebos():
    times = np.array([0.0, 1.0, 3.0])
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    spline = KeyframeTrajectory(times, points, duration=4.0)
    linear = KeyframeTrajectory(times, points, duration=4.0, interpolation="linear")
    for tr in (spline, linear):
        np.testing.assert_allclose(tr.positions(times), points, atol=1e-12)
    # Hand-computed Catmull-Rom (tension 0): tangents m0 = (p1 - p0)/2 = (0.5, 0),
    # m1 = (p2 - p0)/2 = (0.5, 1); at s = 1/2 the Hermite basis is (1/2, 1/8, 1/2, -1/8).
    expected = 0.5 * points[0] + 0.125 * np.array([0.5, 0.0]) + 0.5 * points[1]
    expected -= 0.125 * np.array([0.5, 1.0])
    np.testing.assert_allclose(spline.positions(np.array([0.5]))[0], expected, atol=1e-12)
    np.testing.assert_allclose(linear.positions(np.array([2.0]))[0], [1.0, 1.0])
    # Between the last keyframe and the loop's end it holds still, then starts over.
    np.testing.assert_allclose(spline.positions(np.array([3.5]))[0], points[2])
    np.testing.assert_allclose(
        spline.positions(np.array([4.5]))[0], spline.positions(np.array([0.5]))[0]
    )
    assert linear.top_speed == pytest.approx(1.0)
    assert spline.loop_jump == pytest.approx(math.hypot(1.0, 2.0))


@pytest.mark.parametrize(
    ("times", "points", "problem"),
    [
        ([0.0], [[0.0, 0.0]], "need at least two keyframes"),
        ([0.0, 1.0, 1.0], [[0, 0], [1, 0], [2, 0]], "need strictly increasing times"),
        ([0.0, 1.0], [[0, 0], [np.nan, 0]], "hold NaN or infinite values"),
    ],
)
def test_bad_keyframes_are_refused_by_name(times, points, problem):
    with pytest.raises(InvalidParameterError, match=problem) as err:
        KeyframeTrajectory(np.array(times), np.array(points, dtype=float), name="w.world: m1")
    assert err.value.field == "w.world: m1: keyframes"


def test_a_random_walk_keeps_its_speed_bound_and_its_region():
    region = (0.0, 0.0, 5.0, 4.0)
    walk = random_walk((1.0, 1.0), 1.5, region, seed=3, horizon=60.0)
    t = np.arange(0.0, 60.0, 0.01)
    p = walk.positions(t)
    speed = np.hypot(*np.diff(p, axis=0).T) / 0.01
    assert speed.max() <= 1.5 * (1 + 1e-9)
    assert walk.top_speed <= 1.5 * (1 + 1e-9)
    assert p[:, 0].min() >= 0 and p[:, 0].max() <= 5 and p[:, 1].min() >= 0 and p[:, 1].max() <= 4
    again = random_walk((1.0, 1.0), 1.5, region, seed=3, horizon=60.0)
    np.testing.assert_array_equal(again.positions(t), p)


@requires_dynabarn
def test_a_dynabarn_world_loads_as_gazebo_reads_it():
    path = DYNABARN / "world_0.world"
    assert is_dynabarn_world(path) and not is_dynabarn_world(SHARED / "data/barn/world_0.world")
    world = load_dynabarn_world(path)
    assert len(world.movers) == 11
    np.testing.assert_allclose(world.radii, 0.5)
    assert len(world.static.polygons) == 3  # back, top and bottom walls
    # The back wall is centred at (-10, 0), 0.5 m thick.
    assert world.static.signed_distance(np.array([[-9.5, 0.0]]))[0] == pytest.approx(0.25)
    table = json.loads((DYNABARN / "trajectories.json").read_text())["trajectories"]
    first = np.array(table["easylibobs_51.so"]["waypoints"])
    mover = next(m for m in world.movers if m.name == "easylibobs_51")
    np.testing.assert_allclose(mover.trajectory.positions(first[:-1, 0]), first[:-1, 1:])
    # Easy movers: up to 0.95 m/s between keyframes (the README's figure).
    assert world.top_speed <= 0.95


@requires_dynabarn
def test_a_dynabarn_world_without_its_keyframes_is_refused(tmp_path):
    shutil.copy(DYNABARN / "world_0.world", tmp_path / "world_0.world")
    with pytest.raises(MapFormatError, match="is missing: a DynaBARN world's movers"):
        load_dynabarn_world(tmp_path / "world_0.world")
    (tmp_path / "trajectories.json").write_text(json.dumps({"trajectories": {}}))
    with pytest.raises(MapFormatError, match="has no entry in trajectories.json") as err:
        load_dynabarn_world(tmp_path / "world_0.world")
    assert err.value.field.startswith("world_0.world: easylibobs_")


def _crossing_world(speed: float, told: float | None = None) -> MovingWorld:
    """One disc of radius 0.5 m on a straight line along y = 0 from x = 6 toward x = -4."""
    mover = Mover(
        0.5,
        KeyframeTrajectory(
            np.array([0.0, 10.0 / speed]),
            np.array([[6.0, 0.0], [-4.0, 0.0]]),
            loop=False,
            interpolation="linear",
        ),
        "cart",
    )
    return MovingWorld(None, (mover,), told, (-6.0, -5.0, 8.0, 5.0))


def test_the_lidar_sees_each_mover_where_it_is_at_each_beams_time():
    world = _crossing_world(2.0)
    params = LidarParams(n_beams=360, sweep_time=0.1)
    poses = np.zeros((360, 3))
    got = scan(world, np.zeros(2), params, stamp=1.0, beam_poses=poses)
    # Beam 0 points along +x and is cast first, at t = 0.9: the disc's centre is at 6 - 1.8.
    assert got.ranges[0] == pytest.approx(6.0 - 2.0 * 0.9 - 0.5)
    at_once = scan(world, np.zeros(2), LidarParams(n_beams=360), stamp=1.0)
    assert at_once.ranges[0] == pytest.approx(6.0 - 2.0 - 0.5)


def _mover_scenario(
    method: str, world_extra: dict, t_max: float = 8.0, evasion: bool = True
) -> dict:
    """A straight run among movers; without ``evasion`` the moving governor only brakes for
    them (passive safety alone)."""
    safety = {"method": method} if evasion else {"method": method, "evasion_horizon": 0.0}
    return {
        "name": "head-on",
        "robot": {
            "model": "omni",
            "footprint_radius": 0.2,
            "max_speed": 2.0,
            "max_acceleration": 4.0,
        },
        "safety": safety,
        "sensing": {
            "type": "lidar",
            "sensing_range": 10.0,
            "n_beams": 360,
            "gap_margin": True,
            "trusted_range": 4.0,
            "min_corner_deg": 90.0,
            "min_obstacle_width": 0.3,
        },
        "world": {"bounds": [-6.0, -5.0, 8.0, 5.0], **world_extra},
        "path": [[-3.0, 0.0, 0.0], [5.0, 0.0, 0.0]],
        "start": [-3.0, 0.0, 0.0],
        "planner": {"type": "fixed"},
        "simulation": {"t_max": t_max, "goal_tolerance": 0.2},
    }


def _head_on(speed: float, told: float | None = None) -> dict:
    """A cart at ``speed`` drives down the robot's path straight at it."""
    mover = {
        "name": "cart",
        "radius": 0.5,
        "keyframes": [[0.0, 6.0, 0.0], [10.0 / speed, -4.0, 0.0]],
        "loop": False,
    }
    extra = {"movers": [mover]}
    if told is not None:
        extra["max_obstacle_speed"] = told
    return extra


def _gaps(result) -> tuple[np.ndarray, np.ndarray]:
    """The true gap between the robot's disc and the cart's at every sample, and the robot's
    true speed."""
    tr = result.trajectory
    positions = result.arrays["obstacle_positions"]
    assert positions.shape == (len(tr["t"]), 1, 2)
    speed_robot = np.hypot(tr["x"][:, 1], tr["x"][:, 3])
    return np.hypot(*(tr["y"][:, :2] - positions[:, 0, :]).T) - 0.5 - 0.2, speed_robot


@pytest.mark.parametrize("speed", [1.0, 1.95])
def test_a_mover_at_its_speed_bound_never_meets_a_moving_robot(speed):
    scenario = _mover_scenario("moving-governor", _head_on(speed), evasion=False)
    loop, x0 = build(parse_scenario(scenario))
    result = simulate(loop, x0)
    s = result.summary()
    assert s["invariant_violations"] == 0
    assert s["moving_obstacles"]["speed_violations"] == 0
    # The cart runs into the robot (it does not stop), but only once the robot rests.
    assert s["at_fault_collisions"] == 0
    # Against the true geometry, at every sample where the robot moves (> 1 cm/s).
    gap, speed_robot = _gaps(result)
    assert np.all(gap[speed_robot > 0.01] >= 0)
    assert np.any(gap < 0)  # the cart did reach it


@pytest.mark.parametrize("speed", [1.0, 1.95])
def test_the_governor_steps_out_of_a_tracked_movers_way(speed):
    # The same cart at its bound, head-on down the path: tracked, it is evaded (status
    # evading), never touches the robot, and the robot still reaches its goal.
    result = simulate(*build(parse_scenario(_mover_scenario("moving-governor", _head_on(speed)))))
    s = result.summary()
    assert s["outcome"] == "reached"
    assert s["invariant_violations"] == 0 and s["collisions"] == 0
    gap, _ = _gaps(result)
    assert np.all(gap > 0.0)
    assert np.any(result.trajectory["status"] == int(Status.EVADING))


def test_the_diffdrive_body_is_never_met_while_it_moves():
    from safetrack.config.variants import robot_variant

    scenario = _mover_scenario("moving-governor", _head_on(1.5), evasion=False)
    data = robot_variant(scenario, "diffdrive")
    data["start"] = [-3.0, 0.0, 0.0]
    data["planner"] = {"type": "astar", "replan_period": 0.5}
    data["goal"] = [5.0, 0.0]
    data.pop("path")
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    s = result.summary()
    assert s["invariant_violations"] == 0 and s["at_fault_collisions"] == 0
    assert s["collisions"] > 0  # the cart drove into the resting robot


def test_a_certificate_told_the_wrong_bound_is_caught():
    # Told 0.5 m/s, the cart does 1.95: the simulator reports the broken assumption, and
    # the robot, still moving when the cart arrives, is hit at fault.
    told = _mover_scenario("moving-governor", _head_on(1.95, 0.5), evasion=False)
    loop, x0 = build(parse_scenario(told))
    s = simulate(loop, x0).summary()
    assert s["moving_obstacles"]["speed_violations"] > 0
    assert s["moving_obstacles"]["fastest_seen"] == pytest.approx(1.95, rel=1e-6)
    assert s["at_fault_collisions"] > 0


def test_a_layer_without_an_argument_for_movers_refuses_them():
    data = _mover_scenario("pbf", _head_on(1.0))
    with pytest.raises(ScenarioError) as err:
        build(parse_scenario(data))
    assert err.value.field.endswith("world.max_obstacle_speed")
    assert "the pbf layer's argument assumes a static world" in str(err.value)
    data["safety"]["certified"] = False
    loop, x0 = build(parse_scenario(data))
    s = simulate(loop, x0).summary()
    assert s["certified"] is False


def test_a_mover_inside_the_robot_at_the_start_is_refused():
    mover = {"name": "box", "radius": 0.5, "keyframes": [[0, -3.2, 0.0], [5, 4.0, 0.0]]}
    with pytest.raises(ScenarioError, match="starts inside the robot at t = 0") as err:
        build(parse_scenario(_mover_scenario("moving-governor", {"movers": [mover]})))
    assert err.value.field.endswith("world: box")


def test_exact_sensing_cannot_see_movers():
    data = _mover_scenario("moving-governor", _head_on(1.0))
    data["sensing"] = {"type": "exact"}
    with pytest.raises(ScenarioError, match="exact sensing knows a static world only"):
        build(parse_scenario(data))


def test_chain_times_bound_when_the_governor_gets_there():
    dt, decel, v = 0.1, 4.0, 1.0
    stop = braking_distance(v, decel, dt)
    n_brake = 5
    times = chain_times(v, decel, dt, 2, 2 + 1 + n_brake)
    np.testing.assert_allclose(times[:3], [0.0, 0.05, 0.1])
    # Braking 0.4 m/s per period from 1 m/s: 0.08, 0.04 and 0.01 m in its three periods.
    assert stop == pytest.approx(0.13, abs=1e-12)
    assert np.all(np.diff(times) >= 0)
    assert times[-1] == pytest.approx(dt + 3 * dt)
    # Each braking point is reached no later than its time: simulate the braking.
    speed, covered, t = v, 0.0, dt
    reached = []
    piece = stop / n_brake
    while speed > 0:
        dv = min(decel * dt, speed)
        covered += (speed - 0.5 * dv) * dt
        speed -= dv
        t += dt
        reached.append((t, covered))
    for j in range(1, n_brake + 1):
        first = next(tt for tt, c in reached if c >= j * piece - 1e-12)
        assert times[2 + j] >= first - 1e-12
    shrunk = moved_obstacle_distances(np.full(times.shape, 2.0), times, 0.05, 1.5)
    np.testing.assert_allclose(shrunk[0], 2.0 - 1.5 * (0.05 + times[1]))
    np.testing.assert_allclose(shrunk[-1], 2.0 - 1.5 * (0.05 + times[-1]))


def _beams_through(hit_at: float) -> LaserScan:
    """One beam along +x from (0, 0.05) (through the middle of a row of 0.1 m cells)."""
    return LaserScan(np.array([hit_at]), 0.0, 1.0, 0.0, 10.0, np.array([0.0, 0.05, 0.0]))


def test_the_map_forgets_a_mover_but_keeps_what_is_still_hit():
    grid = OccupancyGrid(GridParams(0.1, 0.3, 0.1, forget_after=3), (-1.0, -1.0, 5.0, 1.0))
    grid.integrate(_beams_through(2.0))  # a mover at x = 2
    cell = tuple(grid.cells_of(np.array([[2.001, 0.05]]))[0])
    assert grid.state[cell] == 1 and grid.lethal[cell]
    for k in range(3):
        assert grid.state[cell] == 1, k
        grid.integrate(_beams_through(4.0))  # it has gone: the beam reaches x = 4
    assert grid.state[cell] == 0 and not grid.lethal[cell] and not grid.inflated[cell]
    far = tuple(grid.cells_of(np.array([[4.001, 0.05]]))[0])
    assert grid.state[far] == 1 and grid.lethal[far]  # hit every time: kept
    assert grid.forgotten == 1
    # Far away no beam may cross a mover's trace: without a hit for forget_time it goes too.
    timed = OccupancyGrid(GridParams(0.1, 0.3, 0.1, forget_time=2.0), (-1.0, -1.0, 5.0, 1.0))
    timed.integrate(_beams_through(2.0))
    aside = LaserScan(np.array([1.0]), 1.5, 1.0, 0.0, 10.0, np.array([0.0, 0.05, 0.0]), 1.9)
    timed.integrate(aside)
    assert timed.state[cell] == 1
    timed.integrate(
        LaserScan(np.array([1.0]), 1.5, 1.0, 0.0, 10.0, np.array([0.0, 0.05, 0.0]), 2.0)
    )
    assert timed.state[cell] == 0 and not timed.lethal[cell]
    never = OccupancyGrid(GridParams(0.1, 0.3, 0.1), (-1.0, -1.0, 5.0, 1.0))
    never.integrate(_beams_through(2.0))
    for _ in range(5):
        never.integrate(_beams_through(4.0))
    assert never.state[cell] == 1


@requires_dynabarn
def test_cli_runs_a_dynabarn_world_under_its_protocol(tmp_path, capsys):
    from safetrack.cli import main

    code = main(
        ["run", "--world", str(DYNABARN / "world_0.world"), "--out", str(tmp_path), "--no-figure"]
    )
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["barn"]["optimal_time"] == pytest.approx(10.0)  # 20 m at 2 m/s
    assert summary["at_fault_collisions"] == 0
    saved = np.load(tmp_path / "trajectory.npz")
    assert saved["obstacle_positions"].shape == (summary["steps"], 11, 2)
    np.testing.assert_allclose(saved["x"][0, [0, 2]], [11.0, 0.0])
    # Without its keyframes: exit 2, one line naming the file and the fix.
    shutil.copy(DYNABARN / "world_0.world", tmp_path / "world_0.world")
    capsys.readouterr()
    assert (
        main(["run", "--world", str(tmp_path / "world_0.world"), "--out", str(tmp_path / "o")]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trajectories.json" in err[0] and "is missing" in err[0]


@pytest.mark.parametrize(
    ("mover", "extra", "expected"),
    [
        ({"keyframes": [[0, 1, 1]]}, {}, "world.movers.0: keyframes: need at least two keyframes"),
        ({"keyframes": [[0, 1, 1], [0, 2, 2]]}, {}, "need strictly increasing times"),
        (
            {"keyframes": [[0, 1, 1], [1, 2, float("nan")]]},
            {},
            "keyframes.1.2: Input should be a finite number",
        ),
        (
            {"velocity": [1, 0], "start": [3, 3]},
            {"max_obstacle_speed": -1.0},
            "world.max_obstacle_speed: must be a finite number >= 0",
        ),
        (
            {"keyframes": [[0, -3.1, 0], [1, 2, 2]], "name": "cart"},
            {},
            "cart: starts inside the robot",
        ),
    ],
)
def test_bad_movers_exit_2_with_one_line(tmp_path, capsys, mover, extra, expected):
    import yaml

    from safetrack.cli import main

    data = _mover_scenario("moving-governor", {"movers": [mover], **extra})
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_the_starts_free_disc_does_not_hide_a_mover():
    """A stated start clearance held at t = 0 only: a cart just outside it, driving in, is not
    hidden by it (it was, before the disc shrank by v̄_o·t: 219 at-fault samples)."""
    mover = {"name": "cart", "radius": 0.5, "velocity": [-0.5, 0.0], "start": [-1.29, 0.0]}
    data = _mover_scenario("moving-governor", {"movers": [mover]})
    data["sensing"]["start_clearance"] = 1.0
    loop, x0 = build(parse_scenario(data))
    s = simulate(loop, x0).summary()
    assert s["at_fault_collisions"] == 0 and s["invariant_violations"] == 0


def test_a_full_circle_sweep_insets_its_seam_by_the_whole_sweep():
    from safetrack.sensor.lidar import LidarDistanceSensor

    sensor = LidarDistanceSensor(
        None, LidarParams(n_beams=360, sweep_time=0.1), gap_margin=True, trusted_range=5.0
    )
    still = LaserScan(np.full(360, 3.0), 0.0, 2 * math.pi / 360, 0.0, 25.0)
    swept = LaserScan(
        np.full(360, 3.0),
        0.0,
        2 * math.pi / 360,
        0.0,
        25.0,
        sweep_motion=(0.2, 0.0, 0.2 / 359, 0.0),
    )
    inset = sensor.scan_constants(swept)[14]
    corner = sensor.world_assumption[0]
    # The seam (last beam to first) moved by the whole 0.2 m, not 0.2/359.
    assert inset == pytest.approx(0.2 * (1 + 1 / math.sin(corner / 2)))
    assert sensor.scan_constants(still)[14] == 0.0


@pytest.mark.parametrize("duration", [2.4, 2.6])
def test_a_loop_jump_onto_the_moving_robot_is_blamed_on_the_broken_bound(duration):
    # The mover leaves the path at its bound and, when its loop restarts, jumps back onto it
    # in front of the robot driving at 2 m/s: contact at speed, outside the claim. The jump
    # lands at a sample (2.6 s) or inside a period's sub-steps (2.4 s).
    mover = {
        "name": "jumper",
        "radius": 0.5,
        "keyframes": [[0.0, 1.5, 0.0], [2.0, 1.5, 4.0]],
        "duration": duration,
        "loop": True,
    }
    data = _mover_scenario("moving-governor", {"movers": [mover], "max_obstacle_speed": 2.0})
    data["simulation"]["stop_on_collision"] = True
    s = simulate(*build(parse_scenario(data))).summary()
    assert s["outcome"] == "collision" and s["at_fault_collisions"] == 1
    assert s["moving_obstacles"]["speed_violations"] >= 1
    assert s["moving_obstacles"]["at_fault_after_violation"] == 1


def test_all_movers_at_once_are_each_mover_on_its_own_bit_for_bit():
    movers = (
        Mover(0.5, KeyframeTrajectory([0.0, 1.5, 4.0], [[0, 0], [3, 1], [-2, 2]], 5.0)),
        Mover(0.3, KeyframeTrajectory([0.0, 2.0], [[1, 1], [4, -1]], None, loop=False)),
        Mover(0.4, random_walk((0.0, 0.0), 1.2, (-5.0, -5.0, 5.0, 5.0), 7, 60.0)),
    )
    linear = tuple(
        Mover(m.radius, dataclasses.replace(m.trajectory, interpolation="linear")) for m in movers
    )
    few, many = np.linspace(-1.0, 40.0, 4097)[::300], np.linspace(-1.0, 40.0, 4097)
    for world in (MovingWorld(None, linear, None), MovingWorld(None, movers, None)):
        for times in (few, many):  # a sample's sub-steps, a scan's beams
            one_by_one = np.stack([m.trajectory.positions(times) for m in world.movers], axis=1)
            assert np.array_equal(world.positions_at(times), one_by_one)
        assert np.array_equal(
            world.positions(12.345),
            np.stack([m.trajectory.positions(np.array([12.345]))[0] for m in world.movers]),
        )


def test_the_movers_clock_can_lead_the_robots():
    data = _mover_scenario("moving-governor", _head_on(1.0))
    data["world"]["mover_time_offset"] = 2.5
    loop, _ = build(parse_scenario(data))
    # The cart drives from x = 6 at 1 m/s: 2.5 s ahead it is at x = 3.5 when the robot starts.
    np.testing.assert_allclose(loop.world.positions(0.0), [[3.5, 0.0]])
    np.testing.assert_allclose(loop.world.positions_at(np.array([1.0]))[0], [[2.5, 0.0]])


@pytest.mark.parametrize(
    ("offset", "movers", "message"),
    [(-1.0, True, "must be a finite number >= 0"), (3.0, False, "needs movers")],
)
def test_a_bad_mover_time_offset_is_refused(offset, movers, message):
    data = _mover_scenario("moving-governor", _head_on(1.0) if movers else {})
    data["world"]["mover_time_offset"] = offset
    with pytest.raises((ScenarioError, InvalidParameterError), match=message) as err:
        build(parse_scenario(data))
    assert err.value.field.endswith("mover_time_offset")


@pytest.mark.parametrize("gap", [0.05, -1e-3])
def test_a_mover_beside_the_diff_drives_body_at_the_start_is_judged_by_the_true_discs(gap):
    """A still mover `gap` beyond the rear covering disc, at its side: inside the one disc
    that bounds the whole body (refused by the start check until session 12), outside the
    discs the simulator checks. It starts when clear of them (by more than the certificate's
    start margin), and the simulator's true clearance over the first period is that gap; it is
    refused, naming it, when it overlaps them by a millimetre."""
    from safetrack.config.variants import robot_variant

    def scenario(movers):
        data = robot_variant(_mover_scenario("moving-governor", {"movers": movers}), "diffdrive")
        data["path"] = [[-2.83, 0.0], [5.0, 0.0]]  # from the output point, ahead of the start
        data["simulation"]["t_max"] = 0.05
        return parse_scenario(data)

    body = build(scenario([]))[0].plant.body
    output, radius = np.array([-2.83, 0.0]), 0.3
    rear = output - max(body.offsets) * np.array([1.0, 0.0])
    beside = rear + np.array([0.0, radius + body.radius + gap])
    assert np.linalg.norm(beside - output) < radius + body.covering_radius  # in the bound
    mover = {"name": "post", "radius": radius, "velocity": [0.0, 0.0], "start": beside.tolist()}
    if gap < 0:
        with pytest.raises(ScenarioError, match="post: starts inside the robot at t = 0"):
            build(scenario([mover]))
        return
    result = simulate(*build(scenario([mover])))
    # (the least over the first period, in which the robot starts away from it)
    first = result.trajectory["true_clearance"][0]
    assert gap - 1e-4 < first <= gap + 1e-12
    assert result.summary()["collisions"] == 0
