"""A lidar with a partial field of view (issue 16, item 2): the unseen sector is not free, the
robot's own body is; the moving governor drives on what earlier scans saw, and a start without
stated free space round it is refused by name."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams, scan
from safetrack.simulator import Outcome, simulate
from safetrack.world import World

LIMITS = {"max_speed": 2.0, "max_acceleration": 4.0}


@pytest.mark.parametrize("fov_deg", [180.0, 270.0])
def test_the_estimate_is_a_lower_bound_with_obstacles_in_the_unseen_sector(fov_deg: float):
    """Circles just outside the body, behind the robot where no beam looks, and random points:
    the estimate never exceeds the true clearance less the footprint."""
    rng = np.random.default_rng(int(fov_deg))
    fov = math.radians(fov_deg)
    params = LidarParams(n_beams=int(fov_deg * 2) + 1, fov=fov, angle_min=-fov / 2)
    footprint = 0.2
    positive = 0
    for _ in range(20):
        behind = math.pi + rng.uniform(-0.5, 0.5) * (2 * math.pi - fov)
        r = rng.uniform(0.05, 0.3)
        centre = (footprint + r + rng.uniform(0.0, 0.2)) * np.array(
            [math.cos(behind), math.sin(behind)]
        )
        others = [(rng.uniform(-4, 4, 2).tolist(), float(rng.uniform(0.2, 0.6))) for _ in range(4)]
        others = [(c, rad) for c, rad in others if np.linalg.norm(c) > rad + footprint + 0.1]
        world = World.from_shapes(circles=[(centre.tolist(), r), *others])
        sensor = LidarDistanceSensor(world, params, footprint, 0.0, True, 4.0, 0.0)
        observation = scan(world, np.zeros(2), params)
        points = rng.uniform(-2.0, 2.0, (300, 2))
        estimate = sensor.distances(observation, points)
        truth = world.signed_distance(points) - footprint
        assert np.all(estimate <= np.maximum(truth, -footprint) + 1e-12)
        positive += int(np.count_nonzero(estimate > 0))
    assert positive > 0


def _straight(fov_deg: float, start_clearance: float, **world) -> dict:
    return {
        "robot": {"footprint_radius": 0.2, **LIMITS},
        "safety": {"method": "moving-governor"},
        "sensing": {
            "type": "lidar",
            "n_beams": int(fov_deg * 2) + 1,
            "fov_deg": fov_deg,
            "gap_margin": True,
            "trusted_range": 4.0,
            "start_clearance": start_clearance,
        },
        "world": world,
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]],
        "simulation": {"t_max": 8.0},
    }


def test_a_partial_field_of_view_without_stated_free_space_is_refused_by_name():
    with pytest.raises(
        ScenarioError,
        match=r"^scenario: sensing\.fov_deg: no certified motion at the start: .*270° field of "
        r"view .*sensing\.start_clearance",
    ):
        build(parse_scenario(_straight(270.0, 0.0)))


def test_stated_free_space_that_the_world_contradicts_is_refused():
    data = _straight(270.0, 0.5, circles=[{"center": [-0.8, 0.0], "radius": 0.2}])
    with pytest.raises(ScenarioError, match=r"sensing\.start_clearance: an obstacle is 0\.4 m"):
        build(parse_scenario(data))


@pytest.mark.parametrize("fov_deg", [180.0, 270.0])
def test_the_moving_governor_drives_with_a_partial_field_of_view(fov_deg: float):
    """Walls on both sides of a straight run: the goal is reached at speed, every invariant
    holds and the true clearance stays >= 0."""
    walls = [
        [[-1.0, 1.0], [8.0, 1.0], [8.0, 1.5], [-1.0, 1.5]],
        [[-1.0, -1.0], [8.0, -1.0], [8.0, -1.5], [-1.0, -1.5]],
    ]
    loop, x0 = build(parse_scenario(_straight(fov_deg, 0.3, polygons=walls)))
    result = simulate(loop, x0)
    summary = result.summary()
    assert result.outcome == Outcome.REACHED and result.time_to_goal < 5.0
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0


def test_it_never_backs_into_the_unseen_sector_beyond_what_it_knows():
    """A path straight back through a wall the 180° lidar cannot see: the robot moves at most
    within the stated free space round its start, and never touches the wall."""
    wall = [[-0.95, -2.0], [-0.8, -2.0], [-0.8, 2.0], [-0.95, 2.0]]
    data = _straight(180.0, 0.3, polygons=[wall])
    data["path"] = [[0.0, 0.0, 0.0], [-3.0, 0.0, 0.0]]
    data["simulation"]["t_max"] = 4.0
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    summary = result.summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    assert result.trajectory["y"][:, 0].min() >= -0.3 - 1e-9


def test_a_lidar_at_its_own_rate_and_latency_feeds_the_layer_old_scans_and_stays_safe():
    """10 Hz and 0.15 s latency at a 100 Hz control rate: after the first scan (the run starts
    with it in hand) the layer sees a scan taken every 0.1 s, 0.15-0.25 s old; the robot still
    reaches the goal with every invariant and the true clearance >= 0."""
    walls = [
        [[-1.0, 1.0], [8.0, 1.0], [8.0, 1.5], [-1.0, 1.5]],
        [[-1.0, -1.0], [8.0, -1.0], [8.0, -1.5], [-1.0, -1.5]],
    ]
    data = _straight(360.0, 0.0, polygons=walls)
    data["sensing"].update(n_beams=360, scan_rate=10.0, latency=0.15)
    loop, x0 = build(parse_scenario(data))
    run = loop.begin(x0)
    observation = run.reset()
    ages, stamps = [], set()
    while not run.done:
        if observation.t >= 0.15 + 1e-9:
            ages.append(observation.t - observation.scan.stamp)
            stamps.add(round(observation.scan.stamp, 9))
        observation = run.step().observation or observation
    assert min(ages) >= 0.15 - 1e-9 and max(ages) <= 0.25 + 1e-9
    assert all(abs(s * 10 - round(s * 10)) < 1e-6 for s in stamps)
    result = run.result()
    summary = result.summary()
    assert result.outcome == Outcome.REACHED
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("fov_deg", 0.0, r"sensing\.fov_deg: must be in \(0, 360\] degrees \(got 0\.0\)"),
        ("fov_deg", 400.0, r"sensing\.fov_deg: must be in \(0, 360\] degrees \(got 400\.0\)"),
        ("scan_rate", -5.0, r"sensing\.scan_rate: must be a finite number > 0 \[Hz\]"),
        ("latency", -0.01, r"sensing\.latency: must be a finite number >= 0 \[s\]"),
        ("start_clearance", -1.0, r"sensing\.start_clearance: must be a finite number >= 0"),
    ],
)
def test_bad_sensing_terms_are_refused_by_name(key: str, value: float, message: str):
    data = _straight(360.0, 0.0)
    data["sensing"]["n_beams"] = 360
    data["sensing"][key] = value
    with pytest.raises(ScenarioError, match=message):
        build(parse_scenario(data))
