"""Control delay (issue 16, item 4): the input computed at a sample acts robot.control_delay
seconds later (any value, not only whole periods); the moving governor decides for the state
predicted from the inputs in flight. A layer that ignores the delay hits the wall."""

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.simulator import simulate


def _wall(**robot) -> dict:
    return {
        "robot": {"footprint_radius": 0.2, "max_speed": 2.0, "max_acceleration": 4.0, **robot},
        "safety": {"method": "moving-governor"},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 8.0},
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]],
        "simulation": {"t_max": 6.0},
    }


@pytest.mark.parametrize("delay", [0.02, 0.025, 0.137])
def test_a_delayed_robot_stops_short_of_the_wall(delay: float):
    summary = simulate(*build(parse_scenario(_wall(control_delay=delay)))).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0


def test_the_input_acts_after_the_delay_and_the_prediction_matches_it():
    """0.025 s = 2.5 periods: the robot does not move before the first input arrives, and the
    layer's predicted state is the one the robot then has (no model error: exact to rounding)."""
    loop, x0 = build(parse_scenario(_wall(control_delay=0.025)))
    run = loop.begin(x0)
    observation = run.reset()
    predicted = []
    for _ in range(60):
        sent = list(run.layer._sent)
        predicted.append(run.layer._predictor.predict(observation.x, sent))
        observation = run.step().observation
    states = run.result().trajectory["x"]
    assert np.all(states[:3, 1] == 0.0)  # at rest until t = 0.025 s
    assert states[3, 1] > 0.0
    # The prediction made at sample k is the state at t_k + 0.025 s, between samples k+2, k+3.
    assert np.allclose(predicted[10][[0, 2]], 0.5 * (states[12] + states[13])[[0, 2]], atol=2e-3)


def test_a_layer_that_ignores_the_delay_hits_the_wall():
    loop, x0 = build(parse_scenario(_wall(control_delay=0.137)))
    run = loop.begin(x0)
    run.reset()
    run.layer._predictor = None  # decide as if the input acted at once
    while not run.done:
        run.step()
    summary = run.result().summary()
    assert summary["min_true_clearance"] < 0 and summary["invariant_violations"] > 0


@pytest.mark.parametrize(
    ("robot", "safety", "message"),
    [
        ({"control_delay": -0.01}, {}, r"robot\.control_delay: must be a finite number >= 0"),
        ({"control_delay": 0.02}, {"method": "pbf"}, r"robot\.control_delay: needs a layer"),
    ],
)
def test_bad_delays_are_refused_by_name(robot: dict, safety: dict, message: str):
    data = _wall(**robot)
    data["safety"].update(safety)
    with pytest.raises(ScenarioError, match=message):
        build(parse_scenario(data))
