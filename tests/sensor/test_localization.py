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
