"""Actuator lag (issue 16, item 4): the robot gets a first-order lag a of its command u,
τȧ = u − a. The moving governor certifies the lead state x̃ = x + τẋ, which obeys the model
exactly, with the true position trailing it by τ‖v‖. A layer that ignores the lag hits the wall."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.plant.diffdrive import DiffDrivePlant
from safetrack.plant.omni import OmniRobotPlant
from safetrack.regulator.design import zero_order_hold
from safetrack.simulator import simulate


def _wall(safety: dict | None = None, **robot) -> dict:
    return {
        "robot": {"footprint_radius": 0.2, "max_speed": 2.0, "max_acceleration": 4.0, **robot},
        "safety": {"method": "moving-governor", **(safety or {})},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 8.0},
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]],
        "simulation": {"t_max": 6.0},
    }


def test_the_lagged_plant_follows_the_first_order_response():
    """From rest under a held u = 1 m/s² along x (heading 0, no limits): a = 1 − e^{−t/τ},
    v = t − τ(1 − e^{−t/τ}), p = t²/2 − τt + τ²(1 − e^{−t/τ}) (hand-integrated)."""
    tau = 0.05
    plant = OmniRobotPlant(actuator_time_constant=tau)
    state = plant.initial_state(np.zeros(6))
    assert state.shape == (9,)
    u = np.array([1.0, 0.0, 0.0])
    h, t = 1e-3, 0.0
    for _ in range(200):
        k1 = plant.derivative(state, u)
        k2 = plant.derivative(state + 0.5 * h * k1, u)
        k3 = plant.derivative(state + 0.5 * h * k2, u)
        k4 = plant.derivative(state + h * k3, u)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    decay = 1.0 - math.exp(-t / tau)
    assert state[6] == pytest.approx(decay, rel=1e-9)
    assert state[1] == pytest.approx(t - tau * decay, rel=1e-9)
    assert state[0] == pytest.approx(0.5 * t * t - tau * t + tau * tau * decay, rel=1e-9)
    assert plant.model_state(state).shape == (6,)


def _rk4(plant, state: np.ndarray, u: np.ndarray, length: float, steps: int) -> np.ndarray:
    h = length / steps
    for _ in range(steps):
        k1 = plant.derivative(state, u)
        k2 = plant.derivative(state + 0.5 * h * k1, u)
        k3 = plant.derivative(state + 0.5 * h * k2, u)
        k4 = plant.derivative(state + h * k3, u)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return state


@pytest.mark.parametrize("model", ["omni", "diffdrive"])
def test_the_compiled_period_is_the_lagged_plant(model: str):
    """Under a held input the simulator's compiled period puts the lag in closed form
    (a = u + (a₀ − u)e^{−t/τ}, exact) and the body converges to a fine RK4 of the derivative."""
    tau, dt = 0.03, 0.01
    if model == "omni":
        plant, x0, u = OmniRobotPlant(actuator_time_constant=tau), np.zeros(6), [0.8, -0.5, 0.2]
    else:
        plant = DiffDrivePlant(actuator_time_constant=tau)
        x0, u = plant.state_from_pose(0.0, 0.0, 0.3), [0.8, -0.5]
    u = np.array(u)
    m, n = u.shape[0], plant.model.n_states
    period, params = plant.compiled_period()
    state = plant.initial_state(x0)
    state[-m:] = 0.3  # a command already under way
    x_end, _, _ = period(
        params,
        state,
        np.zeros(m),
        np.zeros(m),
        np.zeros((m, n)),
        np.zeros((m, m)),
        np.eye(m, n),
        dt / 40,
        40,
        np.ones(81),
        True,
        u,
    )
    assert np.allclose(x_end[-m:], u + (0.3 - u) * math.exp(-dt / tau), rtol=1e-14, atol=0)
    fine = _rk4(plant, state, u, dt, 400)
    assert np.allclose(x_end, fine, rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize(("tau", "delay"), [(0.02, 0.0), (0.05, 0.0), (0.15, 0.0), (0.05, 0.025)])
def test_a_lagged_robot_stops_short_of_the_wall(tau: float, delay: float):
    data = _wall(actuator_time_constant=tau, control_delay=delay)
    summary = simulate(*build(parse_scenario(data))).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    # It drove up to the wall: the run is not safe by standing still.
    assert summary["min_true_clearance"] < 1.0


def test_with_a_disturbance_and_gain_error_too():
    data = _wall(actuator_time_constant=0.05, disturbance=0.2, input_gain=[0.83, 1.25])
    data["robot"]["mismatch"] = {"mass": 0.2}
    data["simulation"]["disturbance_mode"] = "worst"
    summary = simulate(*build(parse_scenario(data))).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    assert summary["min_true_clearance"] < 1.0


def test_the_lead_state_obeys_the_model_exactly():
    """x̃ = x + τ(Ax + Ba) from the true state and the plant's own lagged command obeys
    x̃_{k+1} = Φx̃_k + Γu_k (no mismatch: to rounding), though x does not; the lead position
    the layer records is that of the true state (its model of a is exact)."""
    tau = 0.08
    loop, x0 = build(parse_scenario(_wall(actuator_time_constant=tau)))
    run = loop.begin(x0)
    run.reset()
    for _ in range(150):
        run.step()
    inputs = run.layer._sent
    tr = run.result().trajectory
    system = loop.design.system
    Phi, Gamma = zero_order_hold(system, loop.config.dt)
    x, a = tr["x"][:, :6], tr["x"][:, 6:9]
    lead = x + tau * (x @ system.A.T + a @ system.B.T)
    worst = max(
        float(np.max(np.abs(lead[k + 1] - (Phi @ lead[k] + Gamma @ inputs[k]))))
        for k in range(len(inputs) - 1)
    )
    naive = max(
        float(np.max(np.abs(x[k + 1] - (Phi @ x[k] + Gamma @ inputs[k]))))
        for k in range(len(inputs) - 1)
    )
    assert worst < 1e-9
    assert naive > 1e-4
    recorded = np.column_stack([tr["layer_lead_position_x"], tr["layer_lead_position_y"]])
    assert np.allclose(recorded[:150], lead[:150][:, [0, 2]], rtol=0, atol=1e-9)


def test_a_layer_that_ignores_the_lag_hits_the_wall():
    loop, x0 = build(parse_scenario(_wall(actuator_time_constant=0.15)))
    run = loop.begin(x0)
    run.reset()
    layer = run.layer
    layer._lag = layer._lag_speed = layer._lag_margin = 0.0  # as if the robot got u at once
    while not run.done:
        run.step()
    summary = run.result().summary()
    assert summary["min_true_clearance"] < 0


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (_wall(actuator_time_constant=-0.01), r"robot\.actuator_time_constant: must be a finite"),
        (
            _wall({"method": "pbf"}, actuator_time_constant=0.02),
            r"robot\.actuator_time_constant: the pbf layer's argument assumes the robot gets",
        ),
    ],
)
def test_bad_lags_are_refused_by_name(data: dict, message: str):
    with pytest.raises(ScenarioError, match=message):
        build(parse_scenario(data))


def test_the_diffdrive_certificate_refuses_a_lag_unless_opted_out():
    data = _wall(actuator_time_constant=0.02)
    data["robot"] = {"model": "diffdrive", "actuator_time_constant": 0.02}
    data["path"] = [[0.17, 0.0], [12.0, 0.0]]  # from the look-ahead point
    with pytest.raises(ScenarioError, match=r"robot\.actuator_time_constant: the differential"):
        build(parse_scenario(data))
    data["safety"]["certified"] = False
    summary = simulate(*build(parse_scenario(data))).summary()
    assert summary["certified"] is False


@pytest.mark.parametrize("delay", [0.0, 0.025, 0.137])
def test_the_layers_model_of_the_lagged_command_is_the_plants(delay: float):
    """The layer's â (its filter of the inputs it sent, shifted by the delay as the simulator
    applies them, 2.5 and 13.7 periods here) is the plant's own lag state at every sample."""
    loop, x0 = build(parse_scenario(_wall(actuator_time_constant=0.05, control_delay=delay)))
    run = loop.begin(x0)
    run.reset()
    believed = []
    for _ in range(120):
        run.step()
        believed.append(run.layer._lagged.copy())
    truth = run.result().trajectory["x"][:120, 6:9]
    assert np.max(np.abs(truth)) > 0.5  # the robot did accelerate
    assert np.allclose(np.array(believed), truth, rtol=0, atol=1e-9)


def test_a_lag_under_the_worst_pose_error_and_push_stops_short_of_the_wall():
    """The lag's terms beside the others at their worst: the estimate biased away from the
    wall by 5 cm / 1°, a 0.2 m/s² push toward it, a robot 20 % heavier; true clearance >= 0."""
    data = _wall(
        actuator_time_constant=0.05, disturbance=0.2, input_gain=[0.83, 1.25], control_delay=0.02
    )
    data["robot"]["mismatch"] = {"mass": 0.2}
    data["localization"] = {"position_error": 0.05, "heading_error": 0.01745, "mode": "worst"}
    data["simulation"]["disturbance_mode"] = "worst"
    summary = simulate(*build(parse_scenario(data))).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    assert summary["min_true_clearance"] < 1.5  # it drove up to the wall
