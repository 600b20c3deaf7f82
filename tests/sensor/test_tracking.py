"""Tracks of moving obstacles from scans, and the evasion's sampled velocity obstacle: against
hand-computed geometry and the true motion."""

import math

import numpy as np
import pytest

from safetrack.sensor.lidar import LidarParams, scan
from safetrack.sensor.tracking import (
    MoverTracker,
    TrackerParams,
    closest_approach,
    evasive_velocity,
    mover_danger,
    scan_clusters,
)
from safetrack.world import World
from safetrack.world.movers import Mover, MovingWorld, constant_velocity


def test_a_disc_is_a_cluster_and_a_wall_is_not():
    world = World.from_shapes(
        circles=[((4.0, 1.0), 0.5)],
        polygons=[[(-3.0, -4.0), (3.0, -4.0), (3.0, -3.5), (-3.0, -3.5)]],
        bounds=(-10.0, -10.0, 10.0, 10.0),
    )
    got = scan(world, np.zeros(2), LidarParams(n_beams=720, max_range=9.0))
    centres, radii = scan_clusters(got, max_extent=1.4)
    assert centres.shape == (1, 2)
    # The chord seen from 4.1 m is a little short of the diameter, so the centre a little near.
    assert np.linalg.norm(centres[0] - [4.0, 1.0]) < 0.1
    assert radii[0] == pytest.approx(0.5, abs=0.08)


def test_a_cluster_across_the_first_and_last_beam_is_one():
    # Beam 0 points along +x: the disc straddles it.
    world = World.from_shapes(circles=[((3.0, 0.0), 0.4)], bounds=(-10.0, -10.0, 10.0, 10.0))
    got = scan(world, np.zeros(2), LidarParams(n_beams=360, max_range=9.0))
    centres, _ = scan_clusters(got, max_extent=1.4)
    assert centres.shape == (1, 2)
    assert np.linalg.norm(centres[0] - [3.0, 0.0]) < 0.1


def test_a_tracked_movers_velocity_is_its_own():
    velocity = np.array([-1.5, 0.5])
    cart = Mover(0.5, constant_velocity((5.0, -1.0), velocity, 10.0, "cart"))
    world = MovingWorld(None, (cart,), None, (-10.0, -10.0, 10.0, 10.0))
    tracker = MoverTracker(TrackerParams(max_speed=2.0))
    params = LidarParams(n_beams=360, max_range=12.0)
    for k in range(60):
        t = 0.01 * k
        tracker.update(scan(world.at(t), np.zeros(2), params, step=k, stamp=t))
    centres, velocities, radii = tracker.movers(0.59, min_speed=0.3)
    assert radii[0] == pytest.approx(0.5, abs=0.1)
    assert centres.shape == (1, 2)
    # (the chord caught by the beams, and so the centre, jitters by a few cm)
    np.testing.assert_allclose(velocities[0], velocity, atol=0.15)
    assert np.linalg.norm(centres[0] - world.positions(0.59)[0]) < 0.1
    # A static disc is not a mover.
    still = MoverTracker(TrackerParams())
    fixed = World.from_shapes(circles=[((3.0, 2.0), 0.3)], bounds=(-10.0, -10.0, 10.0, 10.0))
    for k in range(30):
        still.update(scan(fixed, np.zeros(2), params, step=k, stamp=0.01 * k))
    assert still.movers(0.3, min_speed=0.3)[0].shape == (0, 2)


def test_the_scan_that_stands_between_a_slow_lidars_scans_is_taken_once():
    # A 20 Hz lidar under a 100 Hz loop: the layer sees each scan five times.
    cart = Mover(0.5, constant_velocity((5.0, -1.0), (-1.5, 0.5), 10.0, "cart"))
    world = MovingWorld(None, (cart,), None, (-10.0, -10.0, 10.0, 10.0))
    params = LidarParams(n_beams=360, max_range=12.0)
    once, repeated = MoverTracker(TrackerParams()), MoverTracker(TrackerParams())
    for k in range(12):
        t = 0.05 * k
        seen = scan(world.at(t), np.zeros(2), params, step=k, stamp=t)
        assert once.update(seen)
        assert [repeated.update(seen) for _ in range(5)] == [True, False, False, False, False]
    for got, want in zip(repeated.movers(0.6, 0.3), once.movers(0.6, 0.3), strict=True):
        assert np.array_equal(got, want)
    assert once.movers(0.6, 0.3)[0].shape == (1, 2)


def test_closest_approach_by_hand():
    # From (3, 4) at (−1, 0): the nearest point is at t = 3, 4 m away; cut off at t = 1 it is
    # (2, 4); standing still it stays 5 m away.
    assert closest_approach(3.0, 4.0, -1.0, 0.0, 0.0, 10.0) == pytest.approx(4.0)
    assert closest_approach(3.0, 4.0, -1.0, 0.0, 0.0, 1.0) == pytest.approx(math.sqrt(20.0))
    assert closest_approach(3.0, 4.0, 0.0, 0.0, 0.0, 1.0) == pytest.approx(5.0)


def test_a_mover_crossing_the_start_endangers_the_robot_that_stays():
    centres, moving, reach = np.array([[3.0, 0.0]]), np.array([[-1.0, 0.0]]), np.array([1.0])
    velocities = np.array([[0.0, 0.0], [0.0, 2.0], [2.0, 0.0]])
    danger = mover_danger(np.zeros(2), velocities, 0.75, 3.0, centres, moving, reach)
    # Staying: the mover runs through the robot (1 m inside). Stepping 1.5 m aside: clear.
    # Running at it: inside at once; the approach is 3 m at 3 m/s closing.
    np.testing.assert_allclose(danger, [1.0, 0.0, 1.0])


def test_the_evasion_steps_aside_and_ends_when_the_way_is_clear():
    position, wanted = np.zeros(2), np.array([2.0, 0.0])
    centres, radii = np.array([[4.0, 0.0]]), np.array([1.0])
    head_on = evasive_velocity(position, wanted, centres, np.array([[-1.9, 0.0]]), radii, 1.5, 2.0)
    assert head_on is not None
    assert abs(head_on[1]) > 1.0  # aside, not back along the line the mover comes down
    away = evasive_velocity(position, wanted, centres, np.array([[1.9, 0.0]]), radii, 1.5, 2.0)
    assert away is None
    assert (
        evasive_velocity(position, wanted, np.zeros((0, 2)), np.zeros((0, 2)), radii, 1.5, 2.0)
        is None
    )
