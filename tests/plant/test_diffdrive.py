"""The differential drive: its look-ahead linearisation, wheel limits, body discs, and the
moving governor certifying its whole body (docs/diffdrive.md)."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import InvalidParameterError
from safetrack.governor.moving import body_chains
from safetrack.plant.diffdrive import (
    HEADING,
    DiffDriveParams,
    DiffDrivePlant,
    diffdrive_dynamics,
    wheel_accelerations,
    wheel_speeds,
)
from safetrack.simulator import simulate

PLANT = DiffDrivePlant()
ELL = PLANT.body.lookahead
B = PLANT.params.wheel_base


def test_defaults_are_the_jackal_body_and_three_discs():
    body = PLANT.body
    assert pytest.approx(0.255 - 0.085) == ELL
    assert body.offsets == pytest.approx((0.0, 0.17, 0.34))
    assert body.radius == pytest.approx(math.hypot(0.085, 0.215))
    assert body.covering_radius == pytest.approx(0.34 + math.hypot(0.085, 0.215))


def test_look_ahead_point_is_a_double_integrator_inside_the_limits():
    rng = np.random.default_rng(0)
    big = DiffDrivePlant(DiffDriveParams(max_wheel_speed=1e6, max_wheel_acceleration=1e6))
    for _ in range(50):
        z = np.concatenate([rng.normal(size=4), rng.uniform(-np.pi, np.pi, 1)])
        u = rng.normal(size=2)
        dz = big.derivative(z, u)
        np.testing.assert_allclose(dz[[0, 2]], z[[1, 3]])
        np.testing.assert_allclose(dz[[1, 3]], u, atol=1e-12)
        # θ̇ = n(θ)·ṗ/ℓ, the internal dynamics.
        n = np.array([-math.sin(z[4]), math.cos(z[4])])
        assert dz[4] == pytest.approx(n @ z[[1, 3]] / ELL)


def test_wheel_speeds_and_accelerations_by_hand():
    # Straight ahead at 1 m/s: both wheels at 1 m/s.
    assert wheel_speeds(0.0, 1.0, 0.0, ELL, B) == pytest.approx((1.0, 1.0))
    # The look-ahead point moving sideways at 0.17 m/s: the robot turns at 1 rad/s in place.
    assert wheel_speeds(0.0, 0.0, ELL, ELL, B) == pytest.approx((B / 2, -B / 2))
    # From rest, p̈ = (0, 1) needs α = 1/ℓ: the wheels at ±(b/2)/ℓ.
    a_r, a_l = wheel_accelerations(0.0, 0.0, 0.0, 0.0, 1.0, ELL, B)
    assert (a_r, a_l) == pytest.approx((B / 2 / ELL, -B / 2 / ELL))


def test_motors_saturate_the_wheels_not_the_model():
    z = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    dz = diffdrive_dynamics(z, np.array([10.0, 0.0]), PLANT._params())
    assert dz[1] == pytest.approx(4.0)  # both wheels at their 4 m/s² limit
    at_top = np.array([0.0, 2.0, 0.0, 0.0, 0.0])
    assert diffdrive_dynamics(at_top, np.array([1.0, 0.0]), PLANT._params())[1] == 0.0


def test_body_discs_cover_the_rectangle():
    rng = np.random.default_rng(1)
    theta = 0.7
    p = np.array([1.0, -2.0])
    h = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-h[1], h[0]])
    axle = p - ELL * h
    centres = PLANT.body.centres(p[None, :], np.array([theta]))
    for s, w in rng.uniform([-0.255, -0.215], [0.255, 0.215], (2000, 2)):
        point = axle + s * h + w * n
        assert np.min(np.linalg.norm(centres - point, axis=1)) <= PLANT.body.radius + 1e-12


def test_rear_chains_bound_the_motion_between_their_nodes():
    rear = PLANT.body.rear_offsets
    points, lengths, times, speed_margin, accel_margin, dtheta, forward = body_chains(
        0.4,
        np.zeros(2),
        np.array([1.0, 0.3]),
        np.array([0.5, -1.0]),
        np.array([0.5, -1.0]),
        0.01,
        1.9,
        ELL,
        rear,
        B,
        2.0,
        4.0,
        0.05,
        4,
        0.0,
        0.0,
    )
    assert points.shape[0] == 2 and dtheta == 0.0 and speed_margin > 0 and accel_margin > 0
    assert forward >= 0.0  # ahead of the heading, down to rest
    # Each piece bound is at least the distance between its ends (a path of that length joins
    # them) and at most about the spacing.
    steps = np.linalg.norm(np.diff(points, axis=1), axis=2)
    assert np.all(lengths >= steps - 1e-12)
    assert np.all(lengths <= 0.05 + 0.02)
    assert times[0] == 0.0 and np.all(np.diff(times) >= 0)
    # Backing up (the output point moving behind the heading) is a negative forward speed.
    args = (0.0, np.zeros(2), np.array([-1.0, 0.0]), np.zeros(2), np.zeros(2), 0.01, 1.9)
    forward = body_chains(*args, ELL, rear, B, 2.0, 4.0, 0.05, 4, 0.0, 0.0)[-1]
    assert forward == pytest.approx(-1.0)


def _scenario(world: dict, start, goal, **extra) -> dict:
    return {
        "name": "dd",
        "robot": {"model": "diffdrive"},
        "safety": {"method": "moving-governor"},
        "sensing": {
            "type": "lidar",
            "sensing_range": 10.0,
            "n_beams": 360,
            "gap_margin": True,
            "trusted_range": 4.0,
        },
        "mapping": {"resolution": 0.1, "inflation": 0.3},
        "planner": {"type": "astar", "replan_period": 0.5},
        "world": world,
        "start": start,
        "goal": goal,
        "simulation": {"dt": 0.01, "t_max": 25.0},
        **extra,
    }


def _every_invariant_holds(result) -> None:
    s = result.summary()
    assert s["invariant_violations"] == 0
    assert s["min_invariant"] >= 0
    assert s["min_true_clearance"] > 0 and s["collisions"] == 0


def test_diffdrive_reaches_the_goal_with_every_invariant():
    world = {
        "circles": [{"center": [3.0, 0.6], "radius": 0.6}, {"center": [5.5, -0.6], "radius": 0.5}],
        "bounds": [-2.0, -4.0, 10.0, 4.0],
    }
    loop, x0 = build(parse_scenario(_scenario(world, [0.0, 0.0, 1.2], [8.0, 0.0])))
    assert loop.config.footprint_radius == pytest.approx(PLANT.body.radius)
    result = simulate(loop, x0)
    assert result.reached_goal
    _every_invariant_holds(result)
    # The motors never cut a wheel's acceleration (checked at every RK4 evaluation).
    assert result.summary()["wheel_clipping_max"] == 0.0


def test_rear_disc_certificate_keeps_the_swinging_tail_clear(monkeypatch):
    # The goal is behind on the left: turning left swings the tail right, over a post there.
    world = {"circles": [{"center": [-0.1, -0.45], "radius": 0.1}], "bounds": [-5, -5, 5, 5]}
    data = _scenario(world, [0.0, 0.0, 0.0], [-2.0, 2.0], simulation={"t_max": 12.0})
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    # Safe (it waits with the tail clear: a forward-only robot cannot turn there, a liveness
    # limit of the look-ahead point, docs/diffdrive.md).
    _every_invariant_holds(result)
    # The same governor certifying only the output point's disc swings the tail into the post.
    monkeypatch.setattr(DiffDrivePlant, "diffdrive_params", property(lambda self: None))
    blind, x0 = build(parse_scenario(data))
    assert blind.layer_context().diffdrive is None
    result = simulate(blind, x0)
    assert result.outcome == "collision"
    assert result.summary()["min_true_clearance"] < 0
    # Blind to the wheels too, it asks them for more than they give.
    assert result.summary()["wheel_clipping_max"] > 0


def test_a_goal_behind_is_reached_turning_not_backing_up():
    """Facing away from the goal, the robot turns toward it and drives there; it never backs
    up (docs/diffdrive.md: the layer turns a wanted velocity behind the heading to the side and
    refuses a motion whose predicted forward speed h(θ̂)·ġ goes below −10⁻⁹ v̄). The measured
    forward speed h(θ)·ṗ may differ from the predicted one by rounding and by how the plant and
    the prediction integrate the heading: 10⁻⁶ v̄ (2 µm/s) covers that, not a backing up."""
    world = {"circles": [{"center": [1.2, 0.0], "radius": 0.3}], "bounds": [-8, -4, 4, 4]}
    loop, x0 = build(parse_scenario(_scenario(world, [0.0, 0.0, 0.0], [-5.0, 0.0])))
    result = simulate(loop, x0)
    x = result.trajectory["x"]
    forward = np.cos(x[:, HEADING]) * x[:, 1] + np.sin(x[:, HEADING]) * x[:, 3]
    assert forward.min() >= -1e-6 * PLANT.params.max_wheel_speed
    assert forward.max() > 1.5  # it drove there, forward
    assert result.reached_goal and result.time_to_goal < 6.0
    _every_invariant_holds(result)
    assert result.summary()["wheel_clipping_max"] == 0.0


def test_diffdrive_scenario_errors_name_the_field():
    data = _scenario({"bounds": [-1, -1, 5, 5]}, [0.0, 0.0], [3.0, 0.0])
    with pytest.raises(Exception, match=r"start: must be the robot's pose \[x, y, θ\]"):
        build(parse_scenario(data))
    with pytest.raises(
        InvalidParameterError, match="robot.body_discs: must be a whole number >= 2"
    ):
        DiffDriveParams(body_discs=1)
    with pytest.raises(InvalidParameterError, match="robot.wheel_base: must be a positive"):
        DiffDriveParams(wheel_base=-0.1)


def test_audit_runs_the_diffdrive(tmp_path):
    from safetrack.campaigns.audit import AuditSettings, run_audit

    rows, _ = run_audit(AuditSettings(runs=3, seed=0, robot="diffdrive"), tmp_path, jobs=1)
    assert len(rows) == 3
    for row in rows:
        assert row["outcome"] in ("reached", "timeout", "map-blocked"), row
        assert row["collisions"] == 0 and row["invariant_violations"] == 0
    assert sum(r["outcome"] == "reached" for r in rows) >= 2


def test_a_goal_behind_under_the_realistic_profile_turns_with_a_deskewed_sweep():
    """The same turn toward a goal behind with --realistic's diffdrive share: a 270° lidar at
    40 Hz whose beams sweep over its period while the body turns in place fast, de-skewed
    beam by beam (a turn between sub-steps once put them out of order and ended runs with an
    error), and the 20 ms delay. It gets there, certified, with every invariant."""
    from safetrack.config.realistic import with_realistic

    # The profile states 1 m known free round the start (the unseen sector is not free).
    world = {"circles": [{"center": [2.5, 0.0], "radius": 0.3}], "bounds": [-8, -4, 4, 4]}
    data = with_realistic(_scenario(world, [0.0, 0.0, 0.0], [-5.0, 0.0]), keep_given=False)
    result = simulate(*build(parse_scenario(data)))
    assert result.reached_goal and result.summary()["certified"] is True
    _every_invariant_holds(result)
    assert result.summary()["wheel_clipping_max"] == 0.0


def test_the_chains_trig_reuse_is_the_same_arithmetic():
    """body_chains takes cos θ̂ and sin θ̂ from the heading's RK4 instead of evaluating them
    again: the cosines and sines are those of the headings, and the wheels from them the plain
    functions' numbers, bit for bit (random headings, velocities and accelerations)."""
    from safetrack.governor.moving import stopping_headings
    from safetrack.plant.diffdrive import (
        wheel_accelerations,
        wheel_accelerations_cs,
        wheel_speeds,
        wheel_speeds_cs,
    )

    rng = np.random.default_rng(7)
    for _ in range(50):
        theta0 = float(rng.uniform(-math.pi, math.pi))
        w, a = rng.uniform(-2.0, 2.0, 2), rng.uniform(-4.0, 4.0, 2)
        args = (theta0, w, a, 0.01, 4.0, 0.3, 16, 60)
        thetas, cosines, sines = stopping_headings(*args)[:3]
        assert np.array_equal(cosines, [math.cos(t) for t in thetas])
        assert np.array_equal(sines, [math.sin(t) for t in thetas])
        vx, vy, ux, uy = rng.uniform(-2.0, 2.0, 4)
        c, s = math.cos(theta0), math.sin(theta0)
        assert wheel_speeds_cs(c, s, vx, vy, 0.3, 0.43) == wheel_speeds(theta0, vx, vy, 0.3, 0.43)
        assert wheel_accelerations_cs(c, s, vx, vy, ux, uy, 0.3, 0.43) == wheel_accelerations(
            theta0, vx, vy, ux, uy, 0.3, 0.43
        )
