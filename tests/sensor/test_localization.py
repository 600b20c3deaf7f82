"""Pose error (issue 16, item 3): the layer sees an estimated pose, the scan is placed by it,
the truth is checked against the true pose. The error process stays in its bounds; the moving
governor, told the bounds, never touches the wall under drift and jumps or the worst-case bias;
a layer blind to the error does (seeded)."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import InvalidParameterError, ScenarioError
from safetrack.sensor.localization import LocalizationParams, next_error
from safetrack.simulator import simulate

BOUNDS = {"position_error": 0.05, "heading_error": math.radians(1.0)}


def _wall(localization: dict) -> dict:
    return {
        "robot": {"footprint_radius": 0.2, "max_speed": 2.0, "max_acceleration": 4.0},
        "safety": {"method": "moving-governor", "deceleration": 2.0},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 8.0},
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "localization": localization,
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]],
        "simulation": {"t_max": 6.0},
    }


def test_the_error_process_drifts_jumps_and_stays_in_its_bounds():
    params = LocalizationParams(0.05, 0.02, "random", 7)
    e, errors = np.zeros(3), []
    for k in range(6000):
        e = next_error(params, e, k, 0.01, None)
        errors.append(e)
    errors = np.array(errors)
    assert np.linalg.norm(errors[:, :2], axis=1).max() <= 0.05 + 1e-12
    assert np.abs(errors[:, 2]).max() <= 0.02 + 1e-12
    steps = np.linalg.norm(np.diff(errors[:, :2], axis=0), axis=1)
    assert np.median(steps) < 0.005  # mostly a slow drift
    assert np.count_nonzero(steps > 0.02) >= 3  # and a few jumps in 60 s
    again = [next_error(params, np.zeros(3), 5, 0.01, None) for _ in range(2)]
    assert np.array_equal(again[0], again[1])
    worst = LocalizationParams(0.05, 0.02, "worst", 0)
    assert np.allclose(next_error(worst, e, 0, 0.01, np.array([2.0, 0.0])), [-0.05, 0.0, 0.02])


@pytest.mark.parametrize("mode", ["random", "worst"])
def test_a_robot_that_knows_its_pose_error_stops_short_of_the_wall(mode: str):
    result = simulate(*build(parse_scenario(_wall({**BOUNDS, "mode": mode}))))
    summary = result.summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    # The estimate is its own key, within the bounds of the true pose (x, y, θ).
    error = result.trajectory["pose_estimate"] - result.trajectory["x"][:, [0, 2, 4]]
    assert np.linalg.norm(error[:, :2], axis=1).max() <= 0.05 + 1e-12
    assert np.linalg.norm(error[:, :2], axis=1).max() > 0.01


def test_a_layer_blind_to_its_pose_error_touches_the_wall():
    """The same drift and jumps (seed 1) on a layer built for an exact pose."""
    loop, x0 = build(parse_scenario(_wall({})))
    run = loop.begin(x0)
    run.reset()
    run._localization = LocalizationParams(0.05, math.radians(1.0), "random", 1)
    run._pose_error = np.zeros(3)
    while not run.done:
        run.step()
    summary = run.result().summary()
    assert summary["min_true_clearance"] < 0 and summary["invariant_violations"] > 0


def test_bad_localization_is_refused_by_name():
    with pytest.raises(ScenarioError, match=r"localization\.position_error: must be a finite"):
        build(parse_scenario(_wall({"position_error": -0.1})))
    data = _wall(BOUNDS)
    data["safety"] = {"method": "pbf"}
    with pytest.raises(ScenarioError, match=r"localization\.position_error: the pbf layer's"):
        build(parse_scenario(data))
    with pytest.raises(InvalidParameterError, match=r"localization\.mode"):
        LocalizationParams(0.1, 0.0, "sometimes")


def test_a_placed_scan_is_the_scan_moved_to_the_estimate_and_nothing_else():
    import dataclasses
    import math

    from safetrack.sensor.lidar import LidarParams, scan
    from safetrack.sensor.localization import placed_scan
    from safetrack.world import World

    world = World.from_shapes(circles=[((2.0, 0.5), 0.4)])
    fov = math.radians(270)
    params = LidarParams(n_beams=91, fov=fov, angle_min=-fov / 2, noise_std=0.01, dropout=0.1)
    poses = np.column_stack([np.linspace(-0.05, 0, 91), np.zeros(91), np.linspace(0.3, 0.35, 91)])
    raw = scan(world, np.zeros(2), params, heading=0.35, beam_poses=poses, step=3)
    computed = (raw.directions, raw.valid, raw.hit_mask)  # before it is placed
    assert all(len(c) == 91 for c in computed)
    placed = placed_scan(raw, np.array([0.03, -0.02]), 0.01)
    fresh = dataclasses.replace(raw, pose=placed.pose)  # checked and computed from scratch
    for f in dataclasses.fields(raw):
        a, b = getattr(placed, f.name), getattr(fresh, f.name)
        assert np.array_equal(a, b, equal_nan=True) if isinstance(a, np.ndarray) else a == b, f.name
    # Every cached property (a new pose-dependent one must join LaserScan.POSE_DEPENDENT).
    from functools import cached_property

    from safetrack.sensor.scan import LaserScan

    cached = [n for n, v in vars(LaserScan).items() if isinstance(v, cached_property)]
    assert {"angles", "directions", "valid", "hit_mask", "full_circle"} <= set(cached)
    for name in (*cached, "hits"):
        getattr(raw, name)  # computed on the raw scan before it was placed, if not already
    placed = placed_scan(raw, np.array([0.03, -0.02]), 0.01)
    for name in (*cached, "hits"):
        assert np.array_equal(getattr(placed, name), getattr(fresh, name)), name
    assert not np.array_equal(placed.angles, raw.angles)  # turned by the heading error
    with pytest.raises(InvalidParameterError, match="scan.pose"):
        placed_scan(raw, np.array([np.nan, 0.0]), 0.0)


@pytest.mark.parametrize(("seed", "step"), [(0, 0), (7, 12345), (2**32 - 1, 2**32 - 1), (2**40, 3)])
def test_the_error_generator_is_default_rng_of_the_seed_and_step(seed, step):
    from safetrack.sensor.localization import _generator

    expected = np.random.default_rng((seed, step)).random(8)
    np.testing.assert_array_equal(_generator(seed, step).random(8), expected)
