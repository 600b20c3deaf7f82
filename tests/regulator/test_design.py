import numpy as np
import pytest

from safetrack.errors import AssumptionViolatedError, DesignError, InvalidParameterError
from safetrack.plant import omni_lti_system
from safetrack.regulator.design import (
    check_assumption_1,
    design_output_regulator,
    lipschitz_constant,
    solve_regulator_equations,
)
from safetrack.regulator.system import LTISystem


def test_paper_constants_give_x_ct_u_zero_and_l(paper_design):
    C = omni_lti_system().C
    np.testing.assert_allclose(paper_design.X, C.T, atol=1e-12)
    np.testing.assert_allclose(paper_design.U, 0.0, atol=1e-12)
    assert round(paper_design.lipschitz, 4) == 0.9403


def test_lipschitz_constant_hand_case():
    # P = diag(4, 1), C = [1, 0]: ‖Δy‖ = |Δx1| <= ½ · 2|Δx1| <= ½ ‖Δx‖_P  →  L = 1/2.
    assert lipschitz_constant(np.diag([4.0, 1.0]), np.array([[1.0, 0.0]])) == pytest.approx(0.5)
    # C = [0, 1]: L = 1.
    assert lipschitz_constant(np.diag([4.0, 1.0]), np.array([[0.0, 1.0]])) == pytest.approx(1.0)


def test_lipschitz_bound_holds_on_random_pairs(paper_design):
    rng = np.random.default_rng(0)
    C, P, L = paper_design.system.C, paper_design.P, paper_design.lipschitz
    for _ in range(200):
        d = rng.normal(size=6)
        assert np.linalg.norm(C @ d) <= L * np.sqrt(d @ P @ d) + 1e-12


def test_regulator_equations_satisfied_for_a_generic_system():
    sys = LTISystem([[0, 1], [-2, -3]], [[0], [1]], [[1, 0]])
    X, U = solve_regulator_equations(sys)
    np.testing.assert_allclose(sys.A @ X + sys.B @ U, 0, atol=1e-12)
    np.testing.assert_allclose(sys.C @ X, np.eye(1), atol=1e-12)
    np.testing.assert_allclose(U, [[2.0]])  # x_g = [g, 0] needs u = 2g


def test_not_stabilizable_is_named():
    sys = LTISystem([[1.0, 0.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 1.0]])
    with pytest.raises(AssumptionViolatedError, match="not stabilizable"):
        check_assumption_1(sys)


def test_rank_condition_failure_is_named():
    # Velocity output of a double integrator: a zero at s = 0 makes (7) fail.
    sys = LTISystem([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[0.0, 1.0]])
    with pytest.raises(AssumptionViolatedError, match=r"rank .* = 2, eq. \(7\) needs n \+ m = 3"):
        check_assumption_1(sys)


def test_non_hurwitz_gain_rejected():
    with pytest.raises(DesignError, match="K: A \\+ BK is not Hurwitz"):
        design_output_regulator(omni_lti_system(), K=np.kron(np.eye(3), [[1.0, 1.0]]))


def test_p_not_positive_definite_rejected():
    from safetrack.plant import PAPER_GAIN

    with pytest.raises(DesignError, match="P: must be positive definite"):
        design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=-np.eye(6))


def test_p_failing_lyapunov_inequality_rejected():
    from safetrack.plant import PAPER_GAIN

    with pytest.raises(DesignError, match="Lyapunov inequality"):
        design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=np.diag([1.0, 100.0] * 3))


def test_lqr_and_lyapunov_design():
    sys = omni_lti_system()
    design = design_output_regulator(sys, Q=2 * np.eye(6))
    assert np.max(np.linalg.eigvals(design.closed_loop).real) < 0
    A_cl = design.closed_loop
    np.testing.assert_allclose(A_cl.T @ design.P + design.P @ A_cl, -2 * np.eye(6), atol=1e-9)
    # LQR with identity weights on a double integrator: K = -[1, √3].
    np.testing.assert_allclose(design.K[0, :2], [-1.0, -np.sqrt(3.0)], atol=1e-9)


def test_lti_system_validation_messages():
    with pytest.raises(InvalidParameterError, match="A: has NaN or infinite entries"):
        LTISystem([[np.nan]], [[1.0]], [[1.0]])
    with pytest.raises(InvalidParameterError, match=r"B: has shape \(3, 1\), expected \(2, \*\)"):
        LTISystem(np.eye(2), np.ones((3, 1)), np.ones((1, 2)))
    with pytest.raises(InvalidParameterError, match="A: must be square"):
        LTISystem(np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 3)))


def test_from_python_control_statespace():
    control = pytest.importorskip("control")
    ss = control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], [[0]])
    sys = LTISystem.from_statespace(ss)
    np.testing.assert_array_equal(sys.A, [[0, 1], [0, 0]])
    with pytest.raises(InvalidParameterError, match="sys.D: must be zero"):
        LTISystem.from_statespace(control.ss([[0]], [[1]], [[1]], [[1]]))


def test_speed_cost_sdp_makes_motion_cheaper_within_the_input_limit():
    pytest.importorskip("cvxpy", reason="the speed-cost SDP needs the 'sdp' extra (cvxpy)")
    from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV
    from safetrack.plant.omni import omni_lti_system
    from safetrack.regulator.design import speed_cost_design

    system = omni_lti_system()
    K, P = speed_cost_design(system, 2, decay_rate=0.5, input_limit=4.0, distance=1.0)
    design = design_output_regulator(system, K=K, P=P)  # checks the Lyapunov inequality
    paper = design_output_regulator(system, K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    v = np.zeros(6)
    v[1] = 1.0  # moving at 1 m/s along x, no position error

    def cost(d):
        return d.lipschitz**2 * float(v @ d.P @ v)

    assert cost(paper) == pytest.approx(0.861, abs=1e-3)  # L√V ≈ 0.93 v (issue 9)
    assert cost(design) < 0.5 * cost(paper)
    assert design.lipschitz <= 1.0 + 1e-6
    # |uⱼ| <= 4 wherever V <= 1: the worst case on that ellipsoid is √(KⱼP⁻¹Kⱼᵀ).
    worst = np.sqrt(np.einsum("ij,jk,ik->i", K, np.linalg.inv(P), K))
    assert np.all(worst <= 4.0 * (1 + 1e-5))
    # V decays at 0.5 /s at least: (A+BK)ᵀP + P(A+BK) + 2·0.5·P ≼ 0.
    A_cl = design.closed_loop
    assert np.max(np.linalg.eigvalsh(A_cl.T @ P + P @ A_cl + P)) <= 1e-6


def test_saturation_cap_keeps_the_robot_inside_its_speed_and_acceleration_limits():
    from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV
    from safetrack.plant.base import output_maps
    from safetrack.regulator.design import saturation_distance_cap

    design = design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    maps = output_maps(design.system, 2)
    acc = maps.acceleration_state + maps.acceleration_input @ design.K
    cap = saturation_distance_cap(design, np.inf, acc, 4.0, maps.velocity, 2.0)
    # Every state with L²V <= cap² (ΔE >= 0 under the cap) is inside both limits, and the cap is
    # tight: some state on the boundary reaches one of them.
    rng = np.random.default_rng(0)
    chol = np.linalg.cholesky(design.P)
    worst = 0.0
    for _ in range(2000):
        z = rng.normal(size=6)
        xbar = np.linalg.solve(chol.T, z / np.linalg.norm(z)) * cap / design.lipschitz
        a = np.linalg.norm(acc @ xbar) / 4.0
        v = np.linalg.norm(maps.velocity @ xbar) / 2.0
        assert a <= 1 + 1e-9 and v <= 1 + 1e-9
        worst = max(worst, a, v)
    assert worst > 0.95
