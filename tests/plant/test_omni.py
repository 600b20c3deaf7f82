import numpy as np
import pytest

from safetrack.errors import InvalidParameterError
from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV, OmniRobotParams, OmniRobotPlant
from safetrack.plant.base import LinearPlant, lag_nodes, planar_limits
from safetrack.plant.integrators import (
    exact_linear_period_integrator,
    period_integrator,
    rk4_period_integrator,
)
from safetrack.plant.omni import linearizing_input, omni_accelerations, omni_lti_system
from safetrack.regulator.design import design_output_regulator


def test_linearizing_input_makes_accelerations_equal_u():
    rng = np.random.default_rng(1)
    params = OmniRobotParams()
    for _ in range(50):
        state = rng.normal(size=6) * 3
        u = rng.normal(size=3)
        acc = omni_accelerations(state, linearizing_input(state, u, params), params)
        np.testing.assert_allclose(acc, u, atol=1e-12)


def test_lti_model_eq24():
    sys = omni_lti_system()
    assert sys.A.shape == (6, 6) and sys.B.shape == (6, 3) and sys.C.shape == (3, 6)
    np.testing.assert_array_equal(sys.A[0], [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(sys.B[:, 1], [0, 0, 0, 1, 0, 0])
    np.testing.assert_array_equal(sys.C[2], [0, 0, 0, 0, 1, 0])


@pytest.fixture(scope="module")
def design():
    return design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)


def test_nonlinear_simulation_matches_lti_model(design):
    """The compiled RK4 of (20)+(23) tracks the exact LTI flow of (16) to integration error."""
    plant = OmniRobotPlant()
    nonlinear = period_integrator(plant, design, 1.0, 0.01, 4)
    generic = rk4_period_integrator(plant, design, 1.0, 0.01, 4)
    exact = exact_linear_period_integrator(design, 1.0, 0.01, 4)
    x_nl = x_gen = x_ex = np.array([0.0, 0.5, 0.0, -0.2, 0.3, 0.1])
    g = g_ex = np.array([0.0, 0.0, 0.3])
    g_bar = np.array([3.0, -2.0, 0.0])
    for _ in range(500):
        x_nl, g, out_nl = nonlinear(x_nl, g, g_bar, None)
        x_gen, _, _ = generic(x_gen, g_ex, g_bar, None)
        x_ex, g_ex, out_ex = exact(x_ex, g_ex, g_bar, None)
    np.testing.assert_allclose(x_nl, x_ex, atol=1e-9)
    np.testing.assert_allclose(x_gen, x_ex, atol=1e-9)
    np.testing.assert_allclose(out_nl, out_ex, atol=1e-9)
    np.testing.assert_allclose(g, g_ex, atol=1e-12)
    # The state moved: the comparison is not between two resting robots.
    assert np.linalg.norm(x_ex[[0, 2]] - [0.0, 0.0]) > 2.0


def test_model_mismatch_changes_the_motion(design):
    wrong = OmniRobotPlant(OmniRobotParams(mass=12.0), model_params=OmniRobotParams(mass=10.0))
    right = OmniRobotPlant(OmniRobotParams(mass=12.0))
    x = np.zeros(6)
    g, gb = np.zeros(3), np.array([1.0, 0.0, 0.0])
    xw, _, _ = period_integrator(wrong, design, 1.0, 0.01, 4)(x, g, gb, None)
    xr, _, _ = period_integrator(right, design, 1.0, 0.01, 4)(x, g, gb, None)
    assert abs(xw[1] - xr[1]) > 1e-6
    # Mass believed 10 kg, really 12 kg: the acceleration is 10/12 of the one asked for.
    state = np.array([0.0, 0.0, 0.0, 0.0, 0.7, 0.0])
    u = np.array([1.0, -2.0, 0.0])
    mu = linearizing_input(state, u, OmniRobotParams(mass=10.0))
    acc = omni_accelerations(state, mu, OmniRobotParams(mass=12.0))
    np.testing.assert_allclose(acc, u * 10 / 12, atol=1e-12)


def test_linear_plant_uses_exact_flow(design):
    plant = LinearPlant(omni_lti_system())
    step = period_integrator(plant, design, 1.0, 0.01, 2)
    _, g1, outs = step(np.zeros(6), np.zeros(3), np.ones(3), None)
    assert outs.shape == (2, 3)
    np.testing.assert_allclose(g1, 1 - np.exp(-0.01))


def test_params_validated():
    with pytest.raises(InvalidParameterError, match="robot.mass: must be a positive"):
        OmniRobotParams(mass=0.0)


def test_output_maps_from_the_model():
    """Position, velocity and acceleration of (x, y) from (A, B, C): no state indices."""
    maps = OmniRobotPlant().maps
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(maps.position @ x, [1.0, 3.0])
    np.testing.assert_array_equal(maps.velocity @ x, [2.0, 4.0])
    np.testing.assert_array_equal(maps.acceleration_state, np.zeros((2, 6)))
    np.testing.assert_array_equal(maps.acceleration_input, [[1, 0, 0], [0, 1, 0]])


def test_input_limit_saturates_the_plant():
    plant = OmniRobotPlant(input_limit=0.5)
    state = np.zeros(6)
    np.testing.assert_allclose(
        plant.derivative(state, np.array([3.0, -3.0, 0.1]))[[1, 3, 5]], [0.5, -0.5, 0.1], atol=1e-12
    )
    with pytest.raises(InvalidParameterError, match="robot.input_limit: must be > 0"):
        OmniRobotPlant(input_limit=0.0)


def test_planar_limits_scale_the_acceleration_and_stop_speeding_up():
    from safetrack.plant.omni import planar_limits

    # ‖(3, 4)‖ = 5 > 4: scaled to (2.4, 3.2).
    np.testing.assert_allclose(
        planar_limits(np.zeros(2), np.array([3.0, 4.0]), 2.0, 4.0), [2.4, 3.2]
    )
    # At the top speed along +x: the +x part goes, the sideways part stays.
    np.testing.assert_allclose(
        planar_limits(np.array([2.0, 0.0]), np.array([1.0, 1.0]), 2.0, 4.0), [0.0, 1.0]
    )
    # Braking at the top speed is allowed.
    np.testing.assert_allclose(
        planar_limits(np.array([2.0, 0.0]), np.array([-1.0, 0.0]), 2.0, 4.0), [-1.0, 0.0]
    )


def test_the_robot_never_exceeds_its_speed_and_acceleration_limits(design):
    """Asked for far more (a set point 50 m away), the robot accelerates at 4 m/s² to 2 m/s."""
    plant = OmniRobotPlant(speed_limit=2.0, acceleration_limit=4.0)
    step = period_integrator(plant, design, 1.0, 0.01, 4)
    x = np.zeros(6)
    g = np.array([50.0, 20.0, 0.0])
    speeds = []
    for _ in range(300):
        x_prev = x
        x, _, _ = step(x, g, g, None)
        speeds.append(np.hypot(x[1], x[3]))
        acc = np.hypot(x[1] - x_prev[1], x[3] - x_prev[3]) / 0.01
        assert acc <= 4.0 + 1e-9
    # The switch at the top speed is seen at RK4 nodes: overshoot < a_max·h (h = 0.0025 s).
    assert max(speeds) <= 2.0 + 4.0 * 0.0025
    # It does reach the top speed: the limit binds, it is not a robot that never moves.
    assert max(speeds) > 1.99
    unlimited = period_integrator(OmniRobotPlant(), design, 1.0, 0.01, 4)
    x_free, _, _ = unlimited(np.zeros(6), g, g, None)
    assert np.hypot(x_free[1], x_free[3]) / 0.01 > 4.0


def test_motion_limits_must_be_positive():
    with pytest.raises(InvalidParameterError, match="robot.max_speed"):
        OmniRobotPlant(speed_limit=0.0)
    with pytest.raises(InvalidParameterError, match="robot.max_acceleration"):
        OmniRobotPlant(acceleration_limit=float("nan"))


def _numpy_dynamics(x, u, params):
    """(20) under (23) as ``omni_dynamics`` computed it before it wrote into work arrays:
    numpy arrays at every node (the reference the compiled period must equal bit for bit)."""
    W = params[:9].reshape(3, 3)
    u = np.clip(u, -params[9], params[9])
    if params[10] < np.inf or params[11] < np.inf:
        u[:2] = planar_limits(np.array([x[1], x[3]]), u[:2].copy(), params[10], params[11])
    c, s = np.cos(x[4]), np.sin(x[4])
    wb = W @ np.array([c * u[0] + s * u[1], -s * u[0] + c * u[1], u[2]])
    out = np.array([x[1], c * wb[0] - s * wb[1], x[3], s * wb[0] + c * wb[1], x[5], wb[2]])
    if params.shape[0] > 13:
        out[1] += params[13]
        out[3] += params[14]
    return out


def _numpy_period(params, x, g, g_bar, K, F, C, h, substeps, decay, held, u_held):
    offset = g - g_bar
    outputs = np.empty((substeps, C.shape[0]))
    tau, sat = params[12], params[9]
    exact = held and tau > 0.0
    start = x.copy()
    a0 = am = a1 = np.zeros(x.shape[0] - 6)

    def f(x, g, lagged):
        if tau > 0.0:
            u = u_held.copy() if held else K @ x[:6].copy() + F @ g
            out = np.empty(9)
            out[:6] = _numpy_dynamics(x[:6].copy(), lagged.copy(), params)
            out[6:] = (np.clip(u, -sat, sat) - lagged) / tau
            return out
        u = u_held.copy() if held else K @ x + F @ g
        return _numpy_dynamics(x, u, params)

    for i in range(substeps):
        g0, gm = g_bar + offset * decay[2 * i], g_bar + offset * decay[2 * i + 1]
        g1 = g_bar + offset * decay[2 * i + 2]
        if exact:
            a0, am, a1 = lag_nodes(start, 6, u_held, sat, tau, i * h, h)
        k1 = f(x, g0, a0 if exact else x[6:])
        x2 = x + 0.5 * h * k1
        k2 = f(x2, gm, am if exact else x2[6:])
        x3 = x + 0.5 * h * k2
        k3 = f(x3, gm, am if exact else x3[6:])
        x4 = x + h * k3
        k4 = f(x4, g1, a1 if exact else x4[6:])
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if exact:
            x[6:] = a1
        outputs[i] = C @ x[:6].copy()
    return x, g_bar + offset * decay[2 * substeps], outputs


@pytest.mark.parametrize("held", [True, False])
@pytest.mark.parametrize(("push", "lag"), [(False, 0.0), (True, 0.0), (False, 0.03)])
def test_compiled_period_equals_the_allocating_period_bit_for_bit(
    design, held: bool, push: bool, lag: float
):
    """The compiled RK4 period writes every node into work arrays; its states and outputs are
    those of the same arithmetic on fresh numpy arrays, bit for bit (at the speed and
    acceleration limits too), held input or the law (5) at the nodes, with an actuator lag
    (its closed form at the nodes under a held input) too."""
    plant = OmniRobotPlant(speed_limit=1.0, acceleration_limit=2.0, actuator_time_constant=lag)
    period, params = plant.compiled_period()
    if push:
        params = np.concatenate([params, [0.3, -0.2]])
    K, F = np.ascontiguousarray(design.K), np.ascontiguousarray(design.feedforward)
    C = np.ascontiguousarray(design.system.C)
    h, substeps = 0.0025, 4
    decay = np.exp(-1.0 * h * 0.5 * np.arange(2 * substeps + 1))
    rng = np.random.default_rng(7)
    limited = 0
    for _ in range(300):
        x = rng.normal(size=6) * np.array([5.0, 1.0, 5.0, 1.0, 3.0, 1.0])
        if lag > 0.0:
            x = np.concatenate([x, rng.normal(size=3)])  # a command already under way
        g, g_bar = rng.normal(size=3) * 3, rng.normal(size=3) * 3
        u = rng.normal(size=3) * 3
        args = (params, x, g, g_bar, K, F, C, h, substeps, decay, held, u)
        got, want = period(*args), _numpy_period(*args)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
        limited += np.hypot(x[1], x[3]) >= 1.0
    assert limited > 50  # the speed limit's branch was taken
