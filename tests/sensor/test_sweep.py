"""A lidar that sweeps while the robot moves (issue 16, item 2): each beam is cast from the
robot's pose at its own time; the estimate takes the sweep's motion as a displacement of the
scan (docs/lidar_estimate.md, "sweep"). Checked against the true geometry, and a layer blind
to the sweep is shown to touch the wall the sweep hides."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import InvalidParameterError, ScenarioError
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams, scan
from safetrack.sensor.scan import LaserScan, sweep_motion
from safetrack.simulator import simulate
from safetrack.world import World


def test_sweep_motion_hand_computed():
    poses = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.02], [0.3, 0.0, 0.05]])
    s, turn, step, step_turn = sweep_motion(poses, poses[-1])
    assert (s, step) == pytest.approx((0.3, 0.2))
    assert (turn, step_turn) == pytest.approx((0.05, 0.03))
    # A lidar whose beams keep their world directions does not turn with the robot.
    assert sweep_motion(poses, poses[-1], turns=False)[1::2] == (0.0, 0.0)
    with pytest.raises(InvalidParameterError, match="beam_poses"):
        sweep_motion(np.zeros((3, 2)), poses[-1])
    with pytest.raises(InvalidParameterError, match=r"scan\.sweep_motion"):
        LaserScan(np.ones(4), 0.0, 0.1, 0.0, 5.0, sweep_motion=(0.1, -1.0, 0.0, 0.0))


def test_beams_from_one_pose_are_the_instant_scan():
    world = World.from_shapes(polygons=[[[3.0, -1.0], [4.0, -1.0], [4.0, 1.0], [3.0, 1.0]]])
    params = LidarParams(n_beams=90, fov=math.radians(270), angle_min=math.radians(-135))
    position = np.array([0.5, 0.2])
    still = np.tile([0.5, 0.2, 0.3], (90, 1))
    swept = scan(world, position, params, heading=0.3, beam_poses=still)
    instant = scan(world, position, params, heading=0.3)
    assert np.array_equal(swept.ranges, instant.ranges)
    assert swept.sweep_motion == (0.0, 0.0, 0.0, 0.0)
    sensor = LidarDistanceSensor(world, params, gap_margin=True, trusted_range=5.0)
    assert sensor.scan_constants(swept) is sensor.estimator_constants


def test_each_beam_is_cast_from_its_own_pose():
    """Walls at x = ±5; the robot moves along x during the sweep: beam 0 (angle 0) and beam 180
    (angle π) read the walls from where the robot was when each was cast."""
    walls = [
        np.array([[5.0, -9.0], [6.0, -9.0], [6.0, 9.0], [5.0, 9.0]]),
        np.array([[-6.0, -9.0], [-5.0, -9.0], [-5.0, 9.0], [-6.0, 9.0]]),
    ]
    world = World.from_shapes(polygons=walls)
    params = LidarParams(n_beams=360)
    xs = np.linspace(0.0, 0.2, 360)
    poses = np.column_stack([xs, np.zeros(360), np.zeros(360)])
    swept = scan(world, np.array([0.2, 0.0]), params, beam_poses=poses)
    assert swept.ranges[0] == pytest.approx(5.0 - xs[0], abs=1e-9)
    assert swept.ranges[180] == pytest.approx(5.0 + xs[180], abs=1e-9)
    assert swept.sweep_motion[0] == pytest.approx(0.2)
    assert swept.sweep_motion[2] == pytest.approx(0.2 / 359)


def test_a_deskewed_turn_in_place_costs_nothing():
    """A robot turning in place at 3 rad/s during a 50 ms sweep: the de-skewed beams point where
    they were cast, so the hits are the true surface points and the scan is as good as one cast
    at once (no turn left in its bound); without the de-skew the turn is bounded instead."""
    world = World.from_shapes(circles=[((2.0, 0.5), 0.4)], polygons=[[[-1, 2], [1, 2], [0, 3]]])
    params = LidarParams(n_beams=541, fov=math.radians(270), angle_min=math.radians(-135))
    yaw = 0.3 - 3.0 * 0.05 * (1.0 - np.arange(541) / 540)
    poses = np.column_stack([np.zeros(541), np.zeros(541), yaw])
    swept = scan(world, np.zeros(2), params, heading=0.3, beam_poses=poses)
    assert swept.sweep_motion == (0.0, 0.0, 0.0, 0.0)
    assert np.allclose(world.signed_distance(swept.hits), 0.0, atol=1e-9)
    sensor = LidarDistanceSensor(world, params, gap_margin=True, trusted_range=5.0)
    assert sensor.scan_constants(swept) is sensor.estimator_constants
    raw = LidarParams(
        n_beams=541, fov=math.radians(270), angle_min=math.radians(-135), deskew=False
    )
    skewed = scan(world, np.zeros(2), raw, heading=0.3, beam_poses=poses)
    assert skewed.beam_yaw is None and skewed.sweep_motion[1] == pytest.approx(0.15)


def _random_world(rng: np.random.Generator) -> World:
    """A wedge of 50–120° pointing at the origin's side and a circle, 1.5–4 m out."""
    tip_range, tip_angle = rng.uniform(1.5, 4.0), rng.uniform(-math.pi, math.pi)
    tip = tip_range * np.array([math.cos(tip_angle), math.sin(tip_angle)])
    half = 0.5 * math.radians(rng.uniform(50.0, 120.0))
    back = tip_angle + rng.normal(0.0, 0.3)
    wedge = np.array(
        [
            tip,
            tip + 2.0 * np.array([math.cos(back + half), math.sin(back + half)]),
            tip + 2.0 * np.array([math.cos(back - half), math.sin(back - half)]),
        ]
    )
    (ax, ay), (bx, by) = wedge[1] - wedge[0], wedge[2] - wedge[0]
    if ax * by - ay * bx < 0:
        wedge = wedge[::-1]
    centre_angle = rng.uniform(-math.pi, math.pi)
    centre = rng.uniform(2.0, 4.0) * np.array([math.cos(centre_angle), math.sin(centre_angle)])
    return World.from_shapes(circles=[(centre, 0.4)], polygons=[wedge])


def test_the_estimate_of_a_swept_scan_is_a_lower_bound_of_the_true_clearance():
    """Random worlds, a 270° lidar sweeping for 50 ms while the robot moves at 2 m/s and turns
    at up to 3 rad/s: the estimate never exceeds the true clearance at points round the robot.
    The same scans read as if cast at once overestimate it somewhere."""
    rng = np.random.default_rng(3)
    worst_certified, worst_blind = -math.inf, -math.inf
    for i in range(150):
        # Half the scans de-skewed (the turn undone), half with the turn bounded.
        params = LidarParams(
            n_beams=541, fov=math.radians(270), angle_min=math.radians(-135), deskew=i % 2 == 0
        )
        world = _random_world(rng)
        heading = rng.uniform(-math.pi, math.pi)
        velocity = 2.0 * np.array([math.cos(heading), math.sin(heading)])
        rate = rng.uniform(-3.0, 3.0)
        ages = 0.05 * (1.0 - np.arange(541) / 540)
        poses = np.column_stack([-ages * velocity[0], -ages * velocity[1], heading - rate * ages])
        if np.min(world.signed_distance(poses[:, :2])) <= 0.05:
            continue
        swept = scan(world, np.zeros(2), params, heading=heading, beam_poses=poses)
        sensor = LidarDistanceSensor(
            world, params, gap_margin=True, trusted_range=5.0, min_width=0.5
        )
        points = rng.uniform(-2.5, 2.5, (60, 2))
        truth = np.maximum(world.signed_distance(points), 0.0)
        blind = LaserScan(
            swept.ranges,
            swept.angle_min,
            swept.angle_increment,
            0.0,
            swept.range_max,
            swept.pose,
        )
        worst_certified = max(
            worst_certified, float(np.max(sensor.distances(swept, points) - truth))
        )
        worst_blind = max(worst_blind, float(np.max(sensor.distances(blind, points) - truth)))
    assert worst_certified <= 0.0
    assert worst_blind > 0.05


def _wall(sweep: float, rate: float = 10.0) -> dict:
    """Straight at a wall 6 m ahead at 2 m/s with a 270° lidar at ``rate`` Hz sweeping for
    ``sweep`` s (a slow lidar, so the sweep's motion is large: 0.2 m at full speed)."""
    return {
        "robot": {"footprint_radius": 0.2, "max_speed": 2.0, "max_acceleration": 4.0},
        "safety": {"method": "moving-governor", "deceleration": 3.0},
        "sensing": {
            "type": "lidar",
            "n_beams": 541,
            "fov_deg": 270,
            "gap_margin": True,
            "trusted_range": 8.0,
            "start_clearance": 1.0,
            "scan_rate": rate,
            "sweep_time": sweep,
        },
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]],
        "simulation": {"t_max": 6.0},
    }


def test_a_robot_that_knows_its_sweep_stops_short_of_the_wall():
    result = simulate(*build(parse_scenario(_wall(0.1))))
    summary = result.summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    # It drove up to the wall: the sweep cost some clearance, not the approach.
    assert summary["min_true_clearance"] < 0.5


def test_a_layer_blind_to_the_sweep_touches_the_wall(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(
        LidarDistanceSensor, "scan_constants", lambda self, scan: self.estimator_constants
    )
    summary = simulate(*build(parse_scenario(_wall(0.1)))).summary()
    assert summary["min_true_clearance"] < 0


def test_bad_sweeps_are_refused_by_name():
    with pytest.raises(ScenarioError, match=r"sensing\.sweep_time: must be a finite number >= 0"):
        build(parse_scenario(_wall(-0.01)))
    with pytest.raises(ScenarioError, match=r"sensing\.sweep_time: is longer than the scan period"):
        build(parse_scenario(_wall(0.2, rate=10.0)))


def test_a_turn_faster_than_the_beams_is_bounded_not_deskewed():
    """Beams 0.5° apart and a turn of 1° a beam against their order: de-skewed they would go
    out of order, so the turn stays in the bound instead."""
    world = World.from_shapes(circles=[((2.0, 0.5), 0.4)])
    params = LidarParams(n_beams=91, fov=math.radians(45), angle_min=math.radians(-22.5))
    poses = np.column_stack([np.zeros(91), np.zeros(91), -np.radians(np.arange(91.0))])
    swept = scan(world, np.zeros(2), params, heading=float(poses[-1, 2]), beam_poses=poses)
    assert swept.beam_yaw is None
    assert swept.sweep_motion[1] == pytest.approx(math.radians(90.0))


def test_the_simulated_beams_turn_smoothly_between_sub_steps():
    """A body turning at 10 rad/s over the sweep: each beam's heading is interpolated between
    the recorded sub-steps, so neighbouring beams differ by the turn over one beam's time (not
    by a sub-step's jump, which de-skewed would put 0.25° beams out of order)."""
    loop, x0 = build(parse_scenario(_wall(0.025, rate=40.0)))
    run = loop.begin(x0)
    run.reset()
    times = np.arange(0.0, 0.0251, 0.0025)
    rows = np.column_stack([times, np.zeros_like(times), np.zeros_like(times), 10.0 * times])
    run._pose_history = np.vstack([[-math.inf, 0.0, 0.0, 0.0], rows])
    poses = run._beam_poses(0.025)
    n = loop.sensor.lidar.n_beams
    steps = np.diff(poses[:, 2])
    assert np.allclose(steps, 10.0 * 0.025 / (n - 1), rtol=1e-6)
    swept = loop.sensor.sense(poses[-1, :2], 0, None, 0.025, float(poses[-1, 2]), beam_poses=poses)
    assert swept.beam_yaw is not None and swept.sweep_motion[1] == 0.0
