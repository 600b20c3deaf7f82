"""The differential drive as a MuJoCo multibody: its state against the look-ahead model, its
acceleration error inside the bound the certificate is told, the turning sense, and the moving
governor certified on it on a BARN world."""

import math

import numpy as np
import pytest
from conftest import SHARED

pytest.importorskip("mujoco", reason="the mujoco extra is not installed")

from safetrack.campaigns.barn import barn_scenario
from safetrack.config import build, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.plant.mujoco_diffdrive import (
    MujocoDiffDrivePlant,
    identified_diffdrive_disturbance,
)
from safetrack.simulator import simulate

WORLD = SHARED / "data/barn/world_0.world"


def _open_ground() -> tuple:
    """The Jackal-like robot on MuJoCo in open ground (one far obstacle), at (0, 0) heading 0."""
    if not WORLD.is_file():
        pytest.skip("../shared/data/barn is not beside this checkout")
    data = barn_scenario(WORLD, robot="diffdrive").plain_data()
    data["physics"] = "mujoco"
    data["world"] = {"circles": [{"center": [30.0, 30.0], "radius": 0.5}]}
    loop, _ = build(parse_scenario(data, "t"))
    plant = loop.plant
    # One physics step per call: the error at every step, not a period's mean.
    h = loop.config.dt / loop.config.substeps
    step = plant.period_integrator(loop.design, 0.0, h, 1)
    return loop, plant, plant.state_from_pose(0.0, 0.0, 0.0), step


def test_the_state_is_the_look_ahead_model_at_rest():
    _, plant, x, _ = _open_ground()
    assert isinstance(plant, MujocoDiffDrivePlant) and x.shape == (17,)
    z = plant.model_state(plant.state_from_pose(1.0, 2.0, 0.5))
    ell = plant.body.lookahead
    assert np.allclose(z, [1.0 + ell * math.cos(0.5), 0.0, 2.0 + ell * math.sin(0.5), 0.0])
    assert plant.heading(plant.state_from_pose(1.0, 2.0, 0.5)) == pytest.approx(0.5)
    assert np.allclose(plant.poses(plant.state_from_pose(1.0, 2.0, 0.5)), [[1.0, 2.0, 0.5]])
    # A pose estimate's error moves and turns the chassis; odometry's ṗ stays exact, also
    # while the robot drives and turns (the look-ahead point's velocity depends on θ).
    moving = plant.state_from_pose(1.0, 2.0, 0.5)
    moving[9:11] = (0.8, 0.3)  # the axle's world velocity
    moving[14] = 1.5  # yaw rate about the chassis' vertical axis
    seen = plant.estimated_state(moving, np.array([0.1, 0.0, 0.2]))
    assert np.allclose(plant.poses(seen), [[1.1, 2.0, 0.7]])
    true_v, seen_v = plant.model_state(moving)[[1, 3]], plant.model_state(seen)[[1, 3]]
    assert np.allclose(seen_v, true_v, rtol=0, atol=1e-12) and np.linalg.norm(true_v) > 0.5


def test_the_multibody_follows_the_model_within_its_told_bound():
    """Accelerating, cruising, an arc and braking: ‖p̈ − u‖ per period at most the bound the
    certificate is told (rolling resistance + the contacts' allowance), and not zero (MuJoCo
    is not the model)."""
    loop, plant, x, step = _open_ground()
    h = loop.config.dt / loop.config.substeps
    worst = 0.0
    turned = 0.0

    def drive(command, periods):
        nonlocal x, worst, turned
        for _ in range(periods):
            u = np.asarray(command(plant.model_state(x), plant.heading(x)), dtype=float)
            for _ in range(loop.config.substeps):  # held over the period, checked every step
                z = plant.model_state(x)
                x_next, _, out = step(x, z[[0, 2]], z[[0, 2]], u)
                assert np.max(out[:, -1]) == 0.0  # inside the wheel limits: nothing cut
                z_next = plant.model_state(x_next)
                worst = max(worst, float(np.hypot(*((z_next[[1, 3]] - z[[1, 3]]) / h - u))))
                turned = plant.heading(x_next)
                x = x_next

    def along(theta, a):
        return a * np.array([math.cos(theta), math.sin(theta)])

    drive(lambda z, t: along(t, 2.7), 55)
    drive(lambda z, t: np.zeros(2), 30)
    drive(lambda z, t: 0.4 * np.array([-math.sin(t), math.cos(t)]), 80)  # to the left
    drive(lambda z, t: along(t, -2.7), 50)
    told = identified_diffdrive_disturbance(plant, plant.physics)
    assert 1e-3 < worst <= told
    assert turned > 0.05  # a leftward push turned the robot counter-clockwise


def test_the_moving_governor_is_certified_on_the_multibody_in_a_barn_world():
    if not WORLD.is_file():
        pytest.skip("../shared/data/barn is not beside this checkout")
    scenario = barn_scenario(WORLD, robot="diffdrive").model_copy(update={"physics": "mujoco"})
    loop, x0 = build(scenario)
    assert loop.plant.disturbance == pytest.approx(
        identified_diffdrive_disturbance(loop.plant, loop.plant.physics)
    )
    result = simulate(loop, x0)
    summary = result.summary()
    assert result.reached_goal and summary["collisions"] == 0
    assert summary["invariant_violations"] == 0 and summary["certified"] is True
    assert summary["wheel_clipping_max"] == 0.0
    assert result.trajectory["x"].shape[1] == 17  # MuJoCo's own state is recorded


def test_a_lag_is_refused_on_the_multibody():
    if not WORLD.is_file():
        pytest.skip("../shared/data/barn is not beside this checkout")
    data = barn_scenario(WORLD, robot="diffdrive").plain_data()
    data["physics"] = "mujoco"
    data["robot"]["actuator_time_constant"] = 0.02
    with pytest.raises(ScenarioError, match=r"robot\.actuator_time_constant: is not modelled"):
        build(parse_scenario(data))
