"""The differential drive under a disturbance (issue 16, item 5): a planar push on its output
point (a slope, a wheel's friction) absorbed by the robust tube, the wheels' limits holding the
regulator's answer to it, and the heading's deviation bounded by the forward motion's
contraction (docs/diffdrive.md). Checked against the true geometry and the motors' own cuts; a
certificate told nothing of the push breaks its own invariant."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.governor.moving import (
    braking_acceleration,
    heading_deviation_bound,
    heading_rk4_step,
)
from safetrack.simulator import simulate

STIFF = {
    "K": [[-9.0, -5.0, 0, 0], [0, 0, -9.0, -5.0]],
    "P": "lyapunov",
    "Q": np.eye(4).tolist(),
}


def _wall(mode: str = "worst", **robot) -> dict:
    """Straight at a wall 6 m ahead: only the certificate keeps the body off it."""
    return {
        "robot": {"model": "diffdrive", **robot},
        "controller": STIFF,
        "safety": {"method": "moving-governor"},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 8.0},
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.17, 0.0], [12.0, 0.0]],
        "simulation": {"t_max": 7.0, "disturbance_mode": mode, "disturbance_seed": 3},
    }


def _deviation(theta0, w, a, dt, decel, ell, substeps, eps, rng, kind):
    """The largest |θ − θ̂| at the sub-step ends when ṗ = ġ + e(t), ‖e‖ <= eps (fine RK4)."""
    fine = 8
    h = dt / substeps / fine
    theta_true, theta_hat = theta0, theta0
    wp = w.copy()
    worst = []
    period = 0
    while True:
        acc = a.copy() if period == 0 else braking_acceleration(wp, decel, dt)
        for i in range(substeps * fine):
            v0 = wp + acc * (i * h)
            v1 = wp + acc * ((i + 1) * h)
            theta_hat = heading_rk4_step(theta_hat, v0[0], v0[1], v1[0], v1[1], h, ell)
            if kind == "left":
                e = eps * np.array([-math.sin(theta_true), math.cos(theta_true)])
            elif kind == "away":
                side = math.copysign(1.0, theta_true - theta_hat) if theta_true != theta_hat else 1
                e = side * eps * np.array([-math.sin(theta_true), math.cos(theta_true)])
            else:
                angle = rng.uniform(0, 2 * math.pi)
                e = eps * np.array([math.cos(angle), math.sin(angle)])
            q0, q1 = v0 + e, v1 + e
            theta_true = heading_rk4_step(theta_true, q0[0], q0[1], q1[0], q1[1], h, ell)
            if (i + 1) % fine == 0:
                worst.append(abs(theta_true - theta_hat))
        wp = wp + dt * acc
        period += 1
        if float(wp @ wp) == 0.0:
            return np.array(worst)


@pytest.mark.parametrize("speed", [0.3, 1.0, 2.0])
def test_the_heading_deviation_bound_holds_against_pushed_headings(speed: float):
    """The true heading driven by a velocity error at its bound (always to the left, always away
    from the prediction, random) stays within the bound at every sub-step, and the bound is
    not loose by orders of magnitude."""
    rng = np.random.default_rng(0)
    dt, decel, ell, substeps, eps = 0.01, 1.2, 0.17, 16, 0.06
    w, a = np.array([speed, 0.0]), np.array([0.0, 0.3])
    n_periods = 1 + math.ceil(speed / (decel * dt)) + 1
    bound = heading_deviation_bound(0.0, w, a, dt, decel, ell, substeps, eps, n_periods)
    tightest = math.inf
    for kind in ("left", "away", "random"):
        truth = _deviation(0.0, w, a, dt, decel, ell, substeps, eps, rng, kind)
        n = min(len(truth), len(bound))
        assert np.all(truth[:n] <= bound[:n] + 1e-12), kind
        tightest = min(tightest, float(bound.max() / truth.max()))
    assert tightest < 5.0


@pytest.mark.parametrize("mode", ["worst", "random"])
def test_a_pushed_diffdrive_stops_short_of_the_wall(mode: str):
    summary = simulate(*build(parse_scenario(_wall(mode, disturbance=0.2)))).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    assert summary["wheel_clipping_max"] == 0.0
    # It drove up to the wall.
    assert summary["min_true_clearance"] < 0.3


def test_a_certificate_told_nothing_of_the_push_breaks_its_own_invariant():
    """Pushed at 0.6 m/s² while told of none, the layer's error grows past what it bounded:
    the simulator and the audit see it (the run is not certified)."""
    data = _wall("worst", applied_disturbance=0.6)
    data["safety"]["certified"] = False
    summary = simulate(*build(parse_scenario(data))).summary()
    assert summary["invariant_violations"] > 0


def test_diffdrive_disturbance_refusals_name_the_key():
    with pytest.raises(ScenarioError, match=r"robot\.disturbance: must be a finite number >= 0"):
        build(parse_scenario(_wall(disturbance=-1.0)))
    with pytest.raises(ScenarioError, match=r"robot\.applied_disturbance: is more than"):
        build(parse_scenario(_wall(disturbance=0.1, applied_disturbance=0.3)))


@pytest.mark.parametrize("delay", [0.02, 0.035])
def test_a_delayed_pushed_diffdrive_stops_short_of_the_wall(delay: float):
    """A control delay of two and of three and a half periods, with the push: the layer predicts
    the state and the heading over the delay and still never touches, nor cuts a wheel."""
    summary = simulate(
        *build(parse_scenario(_wall(disturbance=0.2, control_delay=delay)))
    ).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0 and summary["wheel_clipping_max"] == 0.0
    assert summary["min_true_clearance"] < 0.3


def test_the_heading_predicted_over_the_delay_follows_the_inputs_in_flight():
    """Inputs in flight that turn the velocity: the predicted heading equals a fine
    integration of θ̇ = n(θ)·ṗ/ℓ; with no push its error bound is 0."""
    from safetrack.safety.moving import _delay_predictor

    data = _wall(control_delay=0.025)
    loop, _ = build(parse_scenario(data))
    predictor = _delay_predictor(loop.design, 0.01, 0.025)
    sent = [np.array([0.0, 2.0]), np.array([1.0, 1.0]), np.array([0.5, -1.0])]
    theta, error = predictor.heading(0.1, np.array([1.0, 0.0]), sent, 0.17, 0.0)
    assert error == 0.0
    reference, v = 0.1, np.array([1.0, 0.0])
    for length, u in predictor.holds(sent):
        h = length / 400
        for _ in range(400):
            end = v + h * u
            reference = heading_rk4_step(reference, v[0], v[1], end[0], end[1], h, 0.17)
            v = end
    assert theta == pytest.approx(reference, abs=1e-9)
    assert abs(theta - 0.1) > 0.01  # it did turn
    assert sum(length for length, _ in predictor.holds(sent)) == pytest.approx(0.025)


def test_a_diffdrive_layer_blind_to_its_delay_breaks_its_invariant(
    monkeypatch: pytest.MonkeyPatch,
):
    """A 0.1 s delay: the predicting layer holds every invariant; the same layer deciding for
    the measured state (no prediction) sees its error grow past its bound."""
    import safetrack.safety.moving as moving

    data = _wall(control_delay=0.1)
    told = simulate(*build(parse_scenario(data))).summary()
    assert told["invariant_violations"] == 0 and told["min_true_clearance"] >= 0
    monkeypatch.setattr(moving, "_delay_predictor", lambda *args: None)
    blind = simulate(*build(parse_scenario(data))).summary()
    assert blind["invariant_violations"] > 0


@pytest.mark.parametrize("mode", ["random", "worst"])
def test_a_diffdrive_that_knows_its_pose_error_drives_and_stops_short_of_the_wall(mode: str):
    """1 cm / 0.11° of pose error with the push: the scan is placed by the estimate, the layer
    sees the estimated look-ahead point and heading, the truth is checked; it drives at the
    wall (over 2 m) and never touches it."""
    data = _wall(mode, disturbance=0.2)
    data["localization"] = {"position_error": 0.01, "heading_error": 0.002, "seed": 1}
    data["localization"]["mode"] = mode
    result = simulate(*build(parse_scenario(data)))
    summary = result.summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0 and summary["wheel_clipping_max"] == 0.0
    assert summary["path_length"] > 2.0
    # The estimate is the axle's pose, within its bounds of the true one.
    from safetrack.plant.diffdrive import DiffDrivePlant

    truth = DiffDrivePlant().poses(result.trajectory["x"])
    error = result.trajectory["pose_estimate"] - truth
    assert np.linalg.norm(error[:, :2], axis=1).max() <= 0.01 + 1e-12
    assert np.abs(error[:, 2]).max() <= 0.002 + 1e-12


def test_a_pose_error_the_diffdrive_cannot_absorb_is_refused_naming_the_largest_term():
    """5 cm / 1° at 2 m/s: the look-ahead law's rates from a wrong heading alone are 1.2 m/s²
    of error, more than the wheels leave: refused at build time by the heading's key."""
    data = _wall(disturbance=0.2)
    data["localization"] = {"position_error": 0.05, "heading_error": math.radians(1.0)}
    with pytest.raises(ScenarioError, match=r"localization\.heading_error: the tube must absorb"):
        build(parse_scenario(data))
