import math

import numpy as np
import pytest

from safetrack.errors import InvalidParameterError, PathOutsideSafeZoneError
from safetrack.governor import (
    GovernorParams,
    Status,
    governor_decision,
    governor_flow,
    governor_rate,
    local_projected_goal,
    sampled_data_step_limit,
)

STRAIGHT = np.array([[0.0, 0.0], [10.0, 0.0]])


def test_furthest_point_on_straight_path():
    point, sigma = local_projected_goal(STRAIGHT, np.array([3.0, 0.0]), 2.0)
    np.testing.assert_allclose(point, [5.0, 0.0])
    assert sigma == pytest.approx(0.5)


def test_offset_center_uses_half_chord():
    # centre 1 above the path, radius √2: chord on y = 0 ends at x = 3 ± 1.
    point, sigma = local_projected_goal(STRAIGHT, np.array([3.0, 1.0]), math.sqrt(2.0))
    np.testing.assert_allclose(point, [4.0, 0.0])
    assert sigma == pytest.approx(0.4)


def test_largest_sigma_not_first_exit():
    # The path leaves the ball and comes back: the answer is on the return leg.
    path = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [0.0, 1.0]])
    point, sigma = local_projected_goal(path, np.array([0.0, 0.0]), 1.5)
    np.testing.assert_allclose(point, [0.0, 1.0])
    assert sigma == pytest.approx(1.0)
    # Shorter return leg ending outside: the point is where the last leg enters the ball.
    path2 = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [1.0, 4.0], [1.0, -3.0]])
    point2, sigma2 = local_projected_goal(path2, np.array([0.0, 0.0]), 1.5)
    np.testing.assert_allclose(point2, [1.0, -math.sqrt(1.25)])
    total = 4 + 4 + 3 + 7
    assert sigma2 == pytest.approx((11 + 4 + math.sqrt(1.25)) / total)


def test_path_wholly_inside_returns_its_end():
    point, sigma = local_projected_goal(STRAIGHT, np.array([5.0, 0.0]), 100.0)
    np.testing.assert_array_equal(point, [10.0, 0.0])
    assert sigma == 1.0


def test_radius_zero_on_path_returns_centre():
    c = np.array([3.3, 0.0])
    point, sigma = local_projected_goal(STRAIGHT, c, 0.0)
    np.testing.assert_allclose(point, c, atol=1e-12)
    assert sigma == pytest.approx(0.33)
    # On a diagonal segment, where rounding puts the centre off the line by ~1e-16.
    diag = np.array([[0.0, 0.0], [1.0, 3.0]])
    c2 = np.array([0.1, 0.3])
    point2, _ = local_projected_goal(diag, c2, 0.0)
    np.testing.assert_allclose(point2, c2, atol=1e-12)


def test_radius_zero_off_path_and_empty_ball_raise():
    with pytest.raises(PathOutsideSafeZoneError, match="no point of the path"):
        local_projected_goal(STRAIGHT, np.array([3.0, 0.5]), 0.0)
    with pytest.raises(PathOutsideSafeZoneError):
        local_projected_goal(STRAIGHT, np.array([3.0, 5.0]), 2.0)


def test_tangent_segment_touches_ball():
    point, sigma = local_projected_goal(STRAIGHT, np.array([4.0, 1.0]), 1.0)
    np.testing.assert_allclose(point, [4.0, 0.0], atol=1e-5)
    assert sigma == pytest.approx(0.4, abs=1e-5)


def test_repeated_waypoints():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [6.0, 0.0], [6.0, 0.0]])
    point, sigma = local_projected_goal(path, np.array([1.0, 0.0]), 1.0)
    np.testing.assert_allclose(point, [2.0, 0.0])
    assert sigma == pytest.approx(1 / 3)
    point, sigma = local_projected_goal(path, np.array([5.0, 0.0]), 3.0)
    np.testing.assert_array_equal(point, [6.0, 0.0])
    assert sigma == 1.0
    single = np.array([[1.0, 1.0]])
    np.testing.assert_array_equal(
        local_projected_goal(single, np.array([1.0, 1.5]), 1.0)[0], [1, 1]
    )


def test_paths_in_three_dimensions():
    path = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 10.0]])
    point, sigma = local_projected_goal(path, np.array([0.0, 0.0, 1.0]), 2.0)
    np.testing.assert_allclose(point, [0.0, 0.0, 3.0])
    assert sigma == pytest.approx(0.3)


def test_bad_path_shape():
    with pytest.raises(InvalidParameterError, match="path: must be"):
        local_projected_goal(np.zeros((3, 3)), np.zeros(2), 1.0)


def test_governor_law_eq12_and_exact_flow():
    g, gb = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    np.testing.assert_allclose(governor_rate(g, gb, 1.5), [3.0, 0.0])
    np.testing.assert_allclose(governor_flow(g, gb, 1.0, math.log(2)), [1.0, 0.0])


def test_sampled_data_step_limit_hand_case():
    # d = 2, V = 1, L = 1, σ_X = 1: slack 1 spread over (1 + 1) → 0.5.
    assert sampled_data_step_limit(2.0, 1.0, 1.0, 1.0) == pytest.approx(0.5)
    assert sampled_data_step_limit(1.0, 4.0, 1.0, 1.0) == 0.0


def test_governor_decision_limits_step_near_boundary():
    params = GovernorParams()
    path = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    g = np.zeros(3)
    free = governor_decision(path, g, 5.0, 0.0, 1.0, 1.0, params, 0.01)
    assert free.status == Status.TRACKING
    np.testing.assert_allclose(free.g_bar, [5.0 / math.sqrt(1.001), 0, 0])
    # ΔE tiny: the guard shortens the step; ΔE = 0: the governor holds.
    tight = governor_decision(path, g, 1.0, 0.98, 1.0, 1.0, params, 0.5)
    step = np.linalg.norm(tight.g_bar - g) * (1 - math.exp(-0.5))
    assert step == pytest.approx(sampled_data_step_limit(1.0, 0.98, 1.0, 1.0))
    held = governor_decision(path, g, 1.0, 1.0, 1.0, 1.0, params, 0.01)
    assert held.status == Status.HOLDING
    np.testing.assert_array_equal(held.g_bar, g)


def test_governor_params_validation():
    with pytest.raises(InvalidParameterError, match="l: must be > 1"):
        GovernorParams(l=1.0)
    with pytest.raises(InvalidParameterError, match="k_g: must be > 0"):
        GovernorParams(k_g=0.0)
    with pytest.raises(InvalidParameterError, match="distance_cap: must be > 0"):
        GovernorParams(distance_cap=-1.0)


def test_a_tangent_segment_gives_the_tangent_point():
    """The segment y = 1 touches the unit ball at (0, 1): the furthest path point in the ball is
    that point, not one micrometres beyond it (the membership tolerance used to leak into the
    chord's half-length through the square root)."""
    path = np.array([[-2.0, 1.0], [2.0, 1.0]])
    for center in (np.array([0.0, 0.0]), np.array([1000.0, 0.0])):
        shifted = path + np.array([center[0], 0.0])
        point, _ = local_projected_goal(shifted, center, 1.0)
        np.testing.assert_allclose(point, center + np.array([0.0, 1.0]), atol=1e-12)
        assert np.linalg.norm(point - center) <= 1.0 + 1e-12


def test_segment_tangent_at_its_start_point_meets_the_ball_there():
    # Found by hypothesis: the path starts (to rounding) on the sphere, tangent to it.
    path = np.array([[1.0, 1.7866936393127602e-212], [0.0, 0.0]])
    found, sigma = local_projected_goal(path, np.array([1.0, 1.0]), 1.0)
    assert sigma == 0.0
    np.testing.assert_array_equal(found, path[0])
