import numpy as np
import pytest

from safetrack.governor.barrier import (
    constrained_coordinates,
    local_safe_zone_radius,
    lyapunov_value,
    parameterized_barrier,
    truncated_signed_distance,
)


def test_lyapunov_value_hand_case():
    X = np.array([[1.0], [0.0]])
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    # x - Xg = [1, 2]: 2·1 + 2·0.5·1·2 + 1·4 = 8
    assert lyapunov_value(np.array([3.0, 2.0]), np.array([2.0]), X, P) == pytest.approx(8.0)


def test_lyapunov_value_broadcasts(paper_design):
    x = np.zeros((5, 6))
    g = np.ones((5, 3))
    v = lyapunov_value(x, g, paper_design.X, paper_design.P)
    assert v.shape == (5,)
    np.testing.assert_allclose(v, 3 * 1.7508)


def test_truncated_signed_distance_eq2():
    np.testing.assert_array_equal(
        truncated_signed_distance(np.array([-30.0, -2.0, 0.0, 3.0, 40.0]), 25.0),
        [-25.0, -2.0, 0.0, 3.0, 25.0],
    )


def test_pbf_eq10_and_safe_zone():
    L = 0.9403
    b = parameterized_barrier(2.0, 1.5, L)
    assert b == pytest.approx(4.0 - L**2 * 1.5)
    assert local_safe_zone_radius(b, 1.001) == pytest.approx(np.sqrt(b / 1.001))
    assert local_safe_zone_radius(-1.0, 1.001) == 0.0


def test_pbf_negative_when_governor_inside_obstacle():
    assert parameterized_barrier(-1.0, 0.0, 1.0) == -1.0


def test_remark_2_projection():
    np.testing.assert_array_equal(constrained_coordinates(np.array([1.0, 2.0, 3.0]), 2), [1, 2])
