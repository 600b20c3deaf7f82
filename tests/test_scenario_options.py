"""Every scenario option reaches the object it configures (no silently ignored settings)."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.sensor.lidar import sector_radius
from safetrack.simulator import simulate

BASE = {
    "world": {"circles": [{"center": [4.0, 1.5], "radius": 0.6}]},
    "start": [0.0, 0.0, 0.0],
    "path": [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]],
    "simulation": {"t_max": 20.0},
}


def _loop(**patch):
    data = {**BASE, **patch}
    return build(parse_scenario(data))


def test_model_mismatch_and_saturation_reach_the_plant():
    loop, _ = _loop(
        robot={"mismatch": {"mass": 0.2, "inertia": -0.2}, "input_limit": 1.5},
        safety={"certified": False},  # pbf's argument needs the exact model
    )
    assert loop.plant.params.mass == pytest.approx(12.0)
    assert loop.plant.params.inertia == pytest.approx(0.16)
    assert loop.plant.model_params.mass == pytest.approx(10.0)
    assert loop.plant.input_limit == 1.5


def test_saturation_aware_governor_caps_the_distance():
    loop, x0 = _loop(robot={"input_limit": 1.0}, safety={"saturation_aware": True})
    cap = loop.safety.distance_cap_in(loop.layer_context())
    assert cap == pytest.approx(0.43015, abs=1e-4)
    tr = simulate(loop, x0).trajectory
    assert np.max(tr["distance"]) <= cap + 1e-12
    # With ΔE >= 0 and the cap, V stays where |Kx̄| <= 1 m/s²: the input never saturates.
    u = (loop.design.K @ (tr["x"] - tr["g"] @ loop.design.X.T).T).T
    assert np.max(np.abs(u)) <= 1.0 + 1e-6


def test_control_delay_and_lidar_margins_reach_the_loop():
    loop, _ = _loop(
        simulation={"t_max": 5.0, "control_delay_steps": 1},
        sensing={
            "type": "lidar",
            "n_beams": 90,
            "gap_margin": True,
            "trusted_range": 5.0,
            "noise_std": 0.01,
            "noise_k": 3.0,
            "margin": 0.02,
        },
    )
    assert loop.config.control_delay_steps == 1
    s = loop.sensor
    assert (s.gap_margin, s.trusted_range, s.noise_k, s.margin) == (True, 5.0, 3.0, 0.02)
    assert s.lidar.n_beams == 90 and s.lidar.noise_std == 0.01


def test_planner_and_mapping_options_reach_the_planner():
    loop, _ = _loop(
        path=None,
        goal=[6.0, 0.0, 0.0],
        robot={"footprint_radius": 0.1},
        planner={"type": "astar", "replan_period": 0.5, "inflation_cost": 3.0, "smooth": False},
        mapping={"resolution": 0.25, "inflation": 0.4},
        sensing={"type": "lidar", "gap_margin": True},
    )
    planner = loop.reference
    assert planner.params.replan_period == 0.5
    assert planner.params.inflation_cost == 3.0
    assert planner.params.smooth is False
    assert planner.grid.resolution == 0.25
    # The default world assumption (45°, 0.1 m) limits the 25 m lidar's trust to where its gap
    # margin equals the sector radius (0.0924 m): footprint + that + half a cell diagonal.
    lethal = 0.1 + sector_radius(math.radians(45.0), 0.1) + 0.25 * math.sqrt(0.5)
    assert planner.grid.lethal_radius == pytest.approx(lethal)
    assert planner.grid.inflation == pytest.approx(lethal + 0.4)
