"""Model mismatch and disturbance (issue 16, item 5): the moving governor's robust tube against
the worst-case push toward the wall and seeded random ones, on a robot whose mass is 20 % off;
the tube's terms against a hand-computed case; bad bounds refused by name."""

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV
from safetrack.plant.base import output_maps
from safetrack.plant.omni import omni_lti_system
from safetrack.regulator.design import (
    design_output_regulator,
    disturbance_tube,
    sampled_error_bounds,
)
from safetrack.simulator import simulate


def _wall(**robot) -> dict:
    """A path straight into a wall 6 m ahead: only the certificate keeps the robot off it."""
    return {
        "robot": {"footprint_radius": 0.2, "max_speed": 2.0, "max_acceleration": 4.0, **robot},
        "safety": {"method": "moving-governor", "deceleration": 2.0},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 8.0},
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]],
        "simulation": {"t_max": 6.0},
    }


ROBUST = {"disturbance": 0.2, "input_gain": [0.83, 1.25]}


def test_the_tube_of_a_double_integrator_bounds_its_forced_response():
    """A constant unit push on the sampled paper loop settles at a position error of 1/k_p
    (0.392 m, after an overshoot) and an input error of 1 m/s² (the regulator cancels it): the
    tube, a bound on every push, is at least that and within a few times of it."""
    dt = 0.01
    system = omni_lti_system()
    design = design_output_regulator(system, K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    maps = output_maps(system, 2)
    bounds = sampled_error_bounds(design, maps.position, maps.velocity, dt)
    tube = disturbance_tube(
        design, bounds, maps.position, maps.velocity, system.B @ maps.acceleration_input.T, dt
    )
    assert 1 / 2.553 <= tube.position <= 3 / 2.553
    assert 1.0 <= tube.input <= 3.0
    # Simulate the worst sign pattern's special case, a constant push: inside the tube.
    e, worst, u_worst = np.zeros(6), 0.0, 0.0
    A, B, K = system.A, system.B, design.K
    for _ in range(3000):
        u = K @ e
        for _ in range(20):  # the period at 20 Euler sub-steps, the push along x
            e = e + (dt / 20) * (A @ e + B @ (u + np.array([1.0, 0.0, 0.0])))
        worst = max(worst, float(np.linalg.norm(maps.position @ e)))
        u_worst = max(u_worst, float(np.linalg.norm((K @ e)[:2])))
    assert float(np.linalg.norm(maps.position @ e)) == pytest.approx(1 / 2.553, rel=0.01)
    assert worst > 1 / 2.553  # it overshoots (ζ = 0.61) before it settles
    assert worst <= tube.position and u_worst <= tube.input


@pytest.mark.parametrize("mass", [0.2, -0.2])
@pytest.mark.parametrize("mode", ["worst", "random"])
def test_a_pushed_robot_of_the_wrong_mass_stops_short_of_the_wall(mass: float, mode: str):
    data = _wall(**ROBUST, mismatch={"mass": mass})
    data["simulation"]["disturbance_mode"] = mode
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    summary = result.summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
    assert result.trajectory["y"][-1, 0] > 4.0  # it still drove most of the way


def test_a_layer_blind_to_the_push_breaks_its_own_certificate():
    """The same push toward the wall and the same 20 % heavier robot, but a layer told the
    model is exact (robot.applied_disturbance; an explicit opt-out): the error leaves what its
    certificate assumed (invariant violations)."""
    data = _wall(mismatch={"mass": 0.2}, applied_disturbance=0.2)
    with pytest.raises(ScenarioError, match=r"robot\.input_gain"):
        build(parse_scenario(data))
    data["safety"]["certified"] = False
    summary = simulate(*build(parse_scenario(data))).summary()
    assert summary["certified"] is False and summary["invariant_violations"] > 0


def test_random_disturbances_are_seeded():
    data = _wall(**ROBUST)
    data["simulation"].update(disturbance_mode="random", disturbance_seed=3, t_max=2.0)
    runs = [simulate(*build(parse_scenario(data))).trajectory["x"] for _ in range(2)]
    assert np.array_equal(runs[0], runs[1])
    data["simulation"]["disturbance_seed"] = 4
    assert not np.array_equal(runs[0], simulate(*build(parse_scenario(data))).trajectory["x"])


@pytest.mark.parametrize(
    ("robot", "safety", "message"),
    [
        ({"input_gain": [1.2, 0.9]}, {}, r"robot\.input_gain: must be \[γ_min, γ_max\]"),
        ({"disturbance": -0.1}, {}, r"robot\.disturbance: must be a finite number >= 0"),
        (
            {"disturbance": 1.5},
            {},
            r"robot\.disturbance: the tube must absorb 1\.5 m/s² of acceleration error "
            r"\(robot\.disturbance 1\.5\): .* of the 4 m/s² the robot has \(got 1\.5\)",
        ),
        (
            {"mismatch": {"mass": 0.3}, "input_gain": [0.83, 1.25]},
            {},
            r"robot\.input_gain: the simulated robot's true input gain 0\.7692",
        ),
        (ROBUST, {"method": "pbf"}, r"robot\.disturbance: the pbf layer's argument assumes"),
    ],
)
def test_bad_mismatch_bounds_are_refused_by_name(robot: dict, safety: dict, message: str):
    data = _wall(**robot)
    data["safety"].update(safety)
    if safety.get("method") == "pbf":
        data["safety"].pop("deceleration")
    with pytest.raises(ScenarioError, match=message):
        build(parse_scenario(data))


def test_without_mismatch_the_layer_is_unchanged():
    """An exact model gives no tube: bit for bit the run of a scenario that does not say so."""
    plain = simulate(*build(parse_scenario(_wall()))).trajectory["x"]
    stated = simulate(
        *build(parse_scenario(_wall(disturbance=0.0, input_gain=[1.0, 1.0])))
    ).trajectory["x"]
    assert np.array_equal(plain, stated)


def test_the_layer_divides_out_the_gain_ranges_centre():
    """γ ∈ [0.83, 1.25]: the layer sends u/1.04, so the tube takes |γ/c − 1| <= 0.42/2.08
    = 0.2019 of ā = 4 m/s² (0.808, not 0.25·4 = 1.0), and the heading error turns the true,
    scaled input: 2·sin(0.5°)·4·1.25/1.04 (hand-computed)."""
    import math

    from safetrack.safety.moving import tube_error_terms

    data = _wall(**ROBUST, control_delay=0.02)  # (a delay: the layer keeps what it computed)
    data["robot"]["mismatch"] = {"mass": 0.2}
    data["localization"] = {"position_error": 0.0, "heading_error": math.radians(1.0)}
    loop, x0 = build(parse_scenario(data))
    terms = dict(tube_error_terms(loop.layer_context(), 4.0))
    assert terms["robot.input_gain"] == pytest.approx(0.42 / 2.08 * 4.0, rel=1e-12)
    turn = 2.0 * math.sin(math.radians(0.5))
    assert terms["localization.heading_error"] == pytest.approx(turn * 4.0 * 1.25 / 1.04)
    run = loop.begin(x0)
    observation = run.reset()
    for _ in range(5):
        command = run.layer.step(observation)
    computed = run.layer._sent[-1]
    assert np.linalg.norm(computed[:2]) > 0.1
    assert np.array_equal(command.u_held[:2], computed[:2] * (1.0 / 1.04))
    assert np.array_equal(command.u_held[2:], computed[2:])  # the heading row is not a mass
