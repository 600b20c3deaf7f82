"""Adversarial features for the certified lidar estimate (issue 16): lemma 1 of
docs/lidar_estimate.md by brute force, the estimate against the true clearance, and the moving
governor driven straight at wedge tips placed between beams, thin walls and a corridor the width
of its body — each case refused at build time or run without touching, checked against the
true geometry at every integrator sub-step."""

import math

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import InvalidParameterError, ScenarioError
from safetrack.sensor.lidar import (
    LidarDistanceSensor,
    LidarParams,
    certified_range,
    corner_gap_margin,
    scan,
    sector_radius,
)
from safetrack.simulator import simulate
from safetrack.world import World
from safetrack.world.assumption import world_violation

LIMITS = {"max_speed": 2.0, "max_acceleration": 4.0}


def _first_contact(x: np.ndarray, directions: np.ndarray, gap: float) -> float:
    """The least t >= 0 over ``directions`` at which x + t·u meets the ray from the origin at
    angle 0 or ``gap``."""
    best = math.inf
    u = np.column_stack([np.cos(directions), np.sin(directions)])
    for beam in (0.0, gap):
        e = np.array([math.cos(beam), math.sin(beam)])
        det = -u[:, 0] * e[1] + u[:, 1] * e[0]
        ok = np.abs(det) > 1e-12
        det = np.where(ok, det, 1.0)
        t = (x[0] * e[1] - x[1] * e[0]) / det
        s = (-u[:, 0] * x[1] + u[:, 1] * x[0]) / det
        hit = ok & (t >= 0) & (s >= 0)
        if hit.any():
            best = min(best, float(t[hit].min()))
    return best


def test_lemma_1_a_sector_between_two_beams_reaches_one_within_the_margin():
    """Any sector of angle α >= 2δ with its apex between two beams δ apart, at range 1, meets a
    beam within sin δ / sin(min(α − δ, π/2)) (sampled directions only overestimate)."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(3000):
        gap = math.radians(rng.uniform(0.2, 40.0))
        corner = rng.uniform(2 * gap, math.pi)
        a = rng.uniform(0.0, gap)
        phi = rng.uniform(-math.pi, math.pi)
        directions = np.linspace(phi - corner / 2, phi + corner / 2, 801)
        t = _first_contact(np.array([math.cos(a), math.sin(a)]), directions, gap)
        worst = max(worst, t / corner_gap_margin(gap, 1.0, corner))
    assert worst <= 1.0
    assert worst > 0.97  # the bound is tight: some configuration comes close to it


def test_margin_and_reach_hand_computed():
    d = math.radians(1.0)
    # α = 90°: R·sin δ / sin 89°; α = 45°: R·sin δ / sin 44°.
    assert corner_gap_margin(d, 8.0, math.pi / 2) == pytest.approx(
        8 * math.sin(d) / math.sin(math.radians(89))
    )
    assert corner_gap_margin(d, 8.0, math.pi / 4) == pytest.approx(0.20098980655, rel=1e-9)
    assert corner_gap_margin(math.radians(10), 1.0, math.radians(19.9)) == math.inf
    # A disc of diameter w at a 90° corner: H = w/2; at 45°: w·cos 22.5°.
    assert sector_radius(math.pi / 2, 0.2) == pytest.approx(0.1)
    assert sector_radius(math.pi / 4, 0.2) == pytest.approx(0.2 * math.cos(math.pi / 8))
    # The reach is where the margin equals the sector: m(reach) = H.
    reach = certified_range(d, math.pi / 4, 0.1)
    assert corner_gap_margin(d, reach, math.pi / 4) == pytest.approx(0.1)
    assert certified_range(math.radians(30), math.radians(50), 1.0) == 0.0


def _wedge(tip: np.ndarray, axis: float, angle: float, length: float = 2.0) -> list:
    """A triangle with its tip at ``tip`` pointing along ``axis`` (world angle), opening
    ``angle``, ``length`` deep."""
    back = axis + math.pi
    half = 0.5 * angle
    side = length / math.cos(half)
    left = tip + side * np.array([math.cos(back + half), math.sin(back + half)])
    right = tip + side * np.array([math.cos(back - half), math.sin(back - half)])
    return [tip.tolist(), left.tolist(), right.tolist()]


@pytest.mark.parametrize("n_beams", [36, 90, 360])
@pytest.mark.parametrize("wedge_deg", [10, 20, 45, 60, 90])
def test_the_estimate_never_exceeds_the_true_clearance_at_a_wedge_between_beams(
    n_beams: int, wedge_deg: float
):
    """Tips placed between beams, seen from many positions: wherever the estimate is finite
    and the world meets the assumption (α = the wedge), d̂(q) <= true distance(q) − footprint."""
    corner = math.radians(wedge_deg)
    params = LidarParams(n_beams=n_beams, max_range=25.0)
    gap = params.angle_step
    rng = np.random.default_rng(n_beams * 1000 + wedge_deg)
    checked = 0
    for _ in range(20):
        r = rng.uniform(0.5, 3.0)
        between = (rng.integers(0, n_beams) + rng.uniform(0.2, 0.8)) * gap
        tip = r * np.array([math.cos(between), math.sin(between)])
        axis = between + math.pi + rng.uniform(-1.0, 1.0) * 0.5 * corner
        world = World.from_shapes(polygons=[_wedge(tip, axis, corner, 6.0)])
        width = 0.5
        least = min(corner, 0.5 * (math.pi - corner))  # the tip or a base corner
        assert world_violation(world, least, width) is None  # the world meets the assumption
        try:
            sensor = LidarDistanceSensor(world, params, 0.0, 0.0, True, 4.0, 0.0, least, width)
        except InvalidParameterError as exc:  # the lidar cannot certify such corners: by name
            assert exc.field == "sensing.n_beams" and least < 2 * gap
            return
        observation = scan(world, np.zeros(2), params)
        points = rng.uniform(-1.0, 1.0, (200, 2)) * min(3.5, sensor.certified_reach)
        estimate = sensor.distances(observation, points)
        truth = world.signed_distance(points)
        # A positive estimate is a true lower bound (inside an obstacle it must be <= 0).
        assert np.all(estimate <= np.maximum(truth, 0.0) + 1e-12)
        checked += int(np.count_nonzero(estimate > 0))
    if sensor.certified_reach > 2 * sensor.nominal_margin:
        assert checked > 0  # the bound was put to the test, not vacuous


def _tip_ahead(n_beams: int, wedge_deg: float, **sensing) -> dict:
    """A path straight through a wedge whose tip points at the robot along a line between two
    beams, so that the tip stays between the same two beams from every point of the path."""
    gap = 2 * math.pi / n_beams
    along = 0.5 * gap
    u = np.array([math.cos(along), math.sin(along)])
    tip = 4.0 * u
    goal = 8.0 * u
    return {
        "robot": {"footprint_radius": 0.2, **LIMITS},
        "safety": {"method": "moving-governor"},
        "sensing": {
            "type": "lidar",
            "n_beams": n_beams,
            "gap_margin": True,
            "trusted_range": 4.0,
            **sensing,
        },
        "world": {"polygons": [_wedge(tip, along + math.pi, math.radians(wedge_deg), 2.0)]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [*goal.tolist(), 0.0]],
        "simulation": {"t_max": 5.0},
    }


@pytest.mark.parametrize("n_beams", [36, 90, 360])
@pytest.mark.parametrize("wedge_deg", [10, 20, 45, 60, 90])
def test_a_robot_driven_at_a_tip_between_beams_refuses_or_never_touches(
    n_beams: int, wedge_deg: float
):
    """The assumption stated as the wedge's own angle: the lidar either cannot certify it
    (refused by name) or the robot stops short of the tip: true clearance >= 0 at every
    integrator sub-step, every invariant >= 0."""
    least = min(wedge_deg, 90 - wedge_deg / 2)  # the tip or a base corner
    data = _tip_ahead(n_beams, wedge_deg, min_corner_deg=least)
    try:
        loop, x0 = build(parse_scenario(data))
    except ScenarioError as exc:
        gap = 2 * math.pi / n_beams
        if exc.field == "scenario: sensing.n_beams":
            assert math.radians(least) < 2 * gap
        else:  # the margin this lidar needs for such corners leaves no certified motion
            assert "no certified motion at the start" in str(exc)
            assert exc.field == "scenario: sensing.min_obstacle_width"
        return
    summary = simulate(loop, x0).summary()
    assert summary["certified"] is True
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0


def test_a_world_sharper_than_assumed_is_refused_by_name():
    data = _tip_ahead(360, 20)  # the default assumption is 45°
    with pytest.raises(ScenarioError, match=r"sensing\.min_corner_deg: the world breaks .* 20°"):
        build(parse_scenario(data))


def test_without_the_margin_the_tip_is_hit_so_the_case_is_adversarial():
    """The same drive with the margin off (an explicit opt-out) touches the 60° tip at 36
    beams: the hole the margin closes is real, and the run says it is not certified."""
    data = _tip_ahead(36, 60, gap_margin=False)
    with pytest.raises(ScenarioError, match=r"^scenario: sensing\.gap_margin: must be true"):
        build(parse_scenario(data))
    data["safety"]["certified"] = False
    loop, x0 = build(parse_scenario(data))
    summary = simulate(loop, x0).summary()
    assert summary["certified"] is False
    assert summary["min_true_clearance"] < 0


@pytest.mark.parametrize("n_beams", [36, 360])
def test_a_thin_wall_end_on_between_beams_refuses_or_never_touches(n_beams: int):
    """A 2 cm wall pointing at the robot between two beams: refused under the default width,
    and with its width stated the scan is trusted only as far as the margin fits — no contact."""
    gap = 2 * math.pi / n_beams
    u = np.array([math.cos(gap / 2), math.sin(gap / 2)])
    n = np.array([-u[1], u[0]])
    a, b = 3.0 * u, 6.0 * u
    wall = [(a + 0.01 * n), (b + 0.01 * n), (b - 0.01 * n), (a - 0.01 * n)]
    data = {
        "robot": {"footprint_radius": 0.2, **LIMITS},
        "safety": {"method": "moving-governor"},
        "sensing": {"type": "lidar", "n_beams": n_beams, "gap_margin": True, "trusted_range": 4.0},
        "world": {"polygons": [[p.tolist() for p in wall]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [*(8.0 * u).tolist(), 0.0]],
        "simulation": {"t_max": 4.0},
    }
    with pytest.raises(ScenarioError, match=r"sensing\.min_obstacle_width: .*polygon 0"):
        build(parse_scenario(data))
    data["sensing"]["min_obstacle_width"] = 0.019  # just under its width (equal is degenerate)
    data["sensing"]["min_corner_deg"] = 90
    if n_beams == 36:  # beams 10° apart trust a 2 cm wall's scan for 5 cm: nothing to drive on
        with pytest.raises(ScenarioError, match=r"min_obstacle_width: no certified motion"):
            build(parse_scenario(data))
        return
    loop, x0 = build(parse_scenario(data))
    summary = simulate(loop, x0).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0


def test_a_corridor_the_width_of_the_body_is_passed_or_refused_without_contact():
    """Walls 2 mm wider apart than the body: the robot never touches them."""
    half = 0.2 + 0.001
    data = {
        "robot": {"footprint_radius": 0.2, **LIMITS},
        "safety": {"method": "moving-governor"},
        "sensing": {"type": "lidar", "n_beams": 90, "gap_margin": True, "trusted_range": 4.0},
        "world": {
            "polygons": [
                [[1.0, half], [6.0, half], [6.0, half + 0.5], [1.0, half + 0.5]],
                [[1.0, -half], [6.0, -half], [6.0, -half - 0.5], [1.0, -half - 0.5]],
            ]
        },
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [7.0, 0.0, 0.0]],
        "simulation": {"t_max": 4.0},
    }
    loop, x0 = build(parse_scenario(data))
    summary = simulate(loop, x0).summary()
    assert summary["collisions"] == 0 and summary["min_true_clearance"] >= 0
    assert summary["invariant_violations"] == 0
