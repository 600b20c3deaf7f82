"""The moving governor: its stopping-trajectory math (hand-computed cases, the covering
property) and the safety layer (limits, invariants, the stopping argument's ablation)."""

import copy
import math

import numpy as np
import pytest

import safetrack.safety.moving as moving_layer
import safetrack.safety.moving_step as moving_step
from safetrack.config import build, parse_scenario
from safetrack.errors import DesignError, InvalidParameterError
from safetrack.governor.moving import (
    advance,
    braking_acceleration,
    braking_distance,
    chain_slack,
    path_carrot,
    stopping_trajectory,
)
from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV
from safetrack.plant.base import output_maps
from safetrack.plant.omni import omni_lti_system
from safetrack.regulator.design import (
    design_output_regulator,
    moving_equilibrium,
    sampled_error_bounds,
)
from safetrack.regulator.system import LTISystem
from safetrack.simulator import Outcome, simulate
from safetrack.world import World

LIMITS = {"max_speed": 2.0, "max_acceleration": 4.0}


def test_braking_distance_hand_computed():
    # 1 m/s at 2 m/s² in 0.1 s periods: 0.09 + 0.07 + 0.05 + 0.03 + 0.01 = 0.25 m (= v²/2a).
    assert braking_distance(1.0, 2.0, 0.1) == pytest.approx(0.25, abs=1e-12)
    # 0.5 m/s: 0.04 + 0.02, then the last 0.1 m/s is shed in one period: + 0.005.
    assert braking_distance(0.5, 2.0, 0.1) == pytest.approx(0.065, abs=1e-12)
    assert braking_distance(0.0, 2.0, 0.1) == 0.0


def test_braking_comes_to_rest_on_its_line_after_its_distance():
    g = np.array([1.0, -2.0])
    w = np.array([0.6, 0.8])  # 1 m/s
    start = g.copy()
    for _ in range(100):
        g, w = advance(g, w, braking_acceleration(w, 2.0, 0.1), 0.1)
    assert np.array_equal(w, np.zeros(2))
    np.testing.assert_allclose(g, start + 0.25 * np.array([0.6, 0.8]), atol=1e-12)


def test_chain_slack_hand_computed():
    dhat = np.array([0.3, 0.1])
    lengths = np.array([0.2])
    assert chain_slack(dhat, lengths, 0.0, 0) == pytest.approx(0.1)  # (0.3 + 0.1 - 0.2)/2
    assert chain_slack(dhat, lengths, 0.05, 0) == pytest.approx(0.05)
    # No piece left: the last point's own clearance.
    assert chain_slack(dhat, lengths, 0.05, 1) == pytest.approx(0.05)


def test_stopping_trajectory_ends_where_braking_ends():
    g, w, a = np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 2.0])
    points, lengths = stopping_trajectory(g, w, a, 0.1, 3.0, 2, 0.05, True)
    g1, w1 = advance(g, w, a, 0.1)
    # The chain starts at the governor and passes through its next state, bit for bit (the
    # layer reuses d̂ at g for every candidate's first point).
    assert np.array_equal(points[0], g)
    assert np.array_equal(points[2], g1)
    stop = braking_distance(float(np.linalg.norm(w1)), 3.0, 0.1)
    np.testing.assert_allclose(points[-1], g1 + stop * w1 / np.linalg.norm(w1), atol=1e-12)
    assert np.all(lengths[2:] <= 0.05 + 1e-12)
    # Without the stopping argument only the period is covered.
    short, _ = stopping_trajectory(g, w, a, 0.1, 3.0, 2, 0.05, False)
    assert short.shape[0] == 3


def test_a_certified_chain_keeps_the_whole_trajectory_clear():
    """The covering argument, made tight: r is set to the chain's slack at r = 0, so the chain
    is certified with no room to spare, and every densely sampled point of the period and of
    the braking must still keep at least r of clearance."""
    world = World.from_shapes(circles=[((2.0, 0.5), 0.6)])
    rng = np.random.default_rng(3)
    tight = 0
    for _ in range(300):
        g = rng.uniform(-1.0, 1.0, 2)
        w = rng.normal(0.0, 1.0, 2)
        a = rng.normal(0.0, 20.0, 2)
        points, lengths = stopping_trajectory(g, w, a, 0.1, 3.0, 2, 0.05, True)
        r = chain_slack(world.signed_distance(points), lengths, 0.0, 0)
        if r < 0:
            continue
        tight += 1
        assert chain_slack(world.signed_distance(points), lengths, r, 0) == pytest.approx(0.0)
        dense = [g + w * t + 0.5 * a * t * t for t in np.linspace(0, 0.1, 400)]
        g1, w1 = advance(g, w, a, 0.1)
        for _ in range(200):
            g1, w1 = advance(g1, w1, braking_acceleration(w1, 3.0, 0.1), 0.1)
            dense.append(g1)
        assert world.signed_distance(np.array(dense)).min() >= r - 1e-9
    assert tight > 50


def test_a_nan_distance_certifies_nothing():
    lengths = np.array([0.1, 0.1])
    assert math.isnan(chain_slack(np.array([1.0, math.nan, 1.0]), lengths, 0.0, 0))
    assert math.isnan(chain_slack(np.array([math.nan, 1.0, 1.0]), lengths, 0.0, 0))


def test_path_carrot_hand_computed():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    arc = np.array([0.0, 2.0, 4.0])
    carrot, remaining = path_carrot(path, arc, np.array([1.0, 0.3]), 1.5, 2)
    np.testing.assert_allclose(carrot, [2.0, 0.5])
    assert remaining == pytest.approx(3.0)
    carrot, remaining = path_carrot(path, arc, np.array([1.9, 1.9]), 1.0, 2)
    np.testing.assert_allclose(carrot, [2.0, 2.0])
    assert remaining == pytest.approx(0.1)


def test_moving_equilibrium_of_the_omni_robot_and_its_refusals():
    design = design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    eq = moving_equilibrium(design)
    A, B = design.system.A, design.system.B
    np.testing.assert_allclose(A @ eq.X_velocity, design.X)
    np.testing.assert_allclose(B @ eq.F_acceleration, eq.X_velocity)
    first_order = LTISystem(np.array([[-1.0]]), np.array([[1.0]]), np.array([[1.0]]))
    with pytest.raises(DesignError, match="U = 0"):
        moving_equilibrium(design_output_regulator(first_order))


def test_sampled_error_bounds_contract():
    design = design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    maps = output_maps(design.system, 2)
    bounds = sampled_error_bounds(design, maps.position, maps.velocity, 0.01)
    assert 0 < bounds.contraction < 1
    # ‖e_p‖ <= position·√V at the sample: the bound is at least the exact one there.
    rng = np.random.default_rng(0)
    for _ in range(100):
        e = rng.normal(size=6)
        V = float(e @ bounds.P @ e)
        assert np.linalg.norm(maps.position @ e) <= bounds.position * math.sqrt(V) + 1e-12
        assert np.linalg.norm(design.K[:2] @ e) <= bounds.planar_input * math.sqrt(V) + 1e-12
    with pytest.raises(DesignError, match="simulation.dt"):
        sampled_error_bounds(design, maps.position, maps.velocity, 2.0)


def _corridor(method: dict, **robot) -> dict:
    return {
        "robot": {"footprint_radius": 0.2, **robot},
        "safety": method,
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 5.0},
        "world": {
            "polygons": [
                [[-1.0, 1.0], [12.0, 1.0], [12.0, 1.5], [-1.0, 1.5]],
                [[-1.0, -1.0], [12.0, -1.0], [12.0, -1.5], [-1.0, -1.5]],
            ]
        },
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]],
        "simulation": {"t_max": 30.0},
    }


def test_the_moving_governor_runs_at_the_limits_and_keeps_every_invariant():
    loop, x0 = build(parse_scenario(_corridor({"method": "moving-governor"}, **LIMITS)))
    result = simulate(loop, x0)
    tr = result.trajectory
    summary = result.summary()
    assert result.outcome == Outcome.REACHED
    assert summary["invariant_violations"] == 0 and summary["min_invariant"] >= 0
    assert summary["collisions"] == 0
    speed = np.linalg.norm(tr["x"][:, [1, 3]], axis=1)
    acc = np.linalg.norm(np.diff(tr["x"][:, [1, 3]], axis=0), axis=1) / loop.config.dt
    assert speed.max() <= 2.0 and acc.max() <= 4.0 + 1e-9
    assert speed.max() > 1.9  # it uses the speed it is allowed
    # The robot moves with the governor: V stays 0, so motion costs nothing in the certificate.
    assert np.nanmax(tr["lyapunov"]) < 1e-20
    pbf, x0 = build(parse_scenario(_corridor({"method": "pbf"}, **LIMITS)))
    slow = simulate(pbf, x0)
    assert result.time_to_goal < 0.5 * slow.time_to_goal


def _wall_ahead(stopping: bool) -> dict:
    """A path straight into a wall: only the certificate keeps the robot off it."""
    return {
        "robot": {"footprint_radius": 0.2, **LIMITS},
        "safety": {"method": "moving-governor", "stopping": stopping},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True, "trusted_range": 8.0},
        "world": {"polygons": [[[6.0, -3.0], [6.5, -3.0], [6.5, 3.0], [6.0, 3.0]]]},
        "start": [0.0, 0.0, 0.0],
        "path": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]],
        "simulation": {"t_max": 8.0},
    }


def test_without_the_stopping_argument_the_invariant_fails():
    """With braking in the certificate the governor stops in front of the wall (every
    invariant >= 0); certifying only the next period, it cannot stop in time."""
    loop, x0 = build(parse_scenario(_wall_ahead(True)))
    safe = simulate(loop, x0)
    assert safe.summary()["invariant_violations"] == 0
    assert safe.summary()["collisions"] == 0
    y_end = safe.trajectory["y"][-1, 0]
    assert 5.0 < y_end < 6.0 - 0.2  # it went close, and stopped
    loop, x0 = build(parse_scenario(_wall_ahead(False)))
    unsafe = simulate(loop, x0)
    assert unsafe.summary()["invariants"]["delta_e"] < 0
    assert unsafe.summary()["invariant_violations"] > 0


def test_braking_along_the_committed_line_keeps_every_invariant():
    """With half of the beams dropped the certificate often fails and the governor brakes
    along its last certified trajectory (the fallback of the argument's step 4): the stored
    chain is checked again at every such sample, and nothing is violated."""
    scenario = _corridor({"method": "moving-governor"}, **LIMITS)
    scenario["sensing"]["dropout"] = 0.5
    loop, x0 = build(parse_scenario(scenario))
    result = simulate(loop, x0)
    summary = result.summary()
    assert summary["fallback_fraction"] * summary["steps"] >= 10  # it did brake on the line
    assert summary["invariant_violations"] == 0 and summary["collisions"] == 0


def _moved(scenario: dict, shift: tuple[float, float], angle: float) -> dict:
    """The scenario turned by ``angle`` about the origin, then shifted by ``shift`` [m]."""
    c, s = math.cos(angle), math.sin(angle)

    def at(x: float, y: float) -> list[float]:
        return [c * x - s * y + shift[0], s * x + c * y + shift[1]]

    moved = copy.deepcopy(scenario)
    moved["world"]["polygons"] = [[at(*q) for q in poly] for poly in scenario["world"]["polygons"]]
    x, y, theta = scenario["start"]
    moved["start"] = [*at(x, y), theta + angle]
    moved["path"] = [[*at(x, y), theta + angle] for x, y, theta in scenario["path"]]
    return moved


def test_the_on_line_tolerance_is_relative_to_the_coordinates():
    """A governor some ulps of its coordinates off its braking line is on it, with that
    deviation charged to the error radius; a millimetre off is not. At 5.3·10⁶ m (a UTM
    northing) 8 ulps are 7 nm, beyond the absolute 1 nm the layer had."""
    for origin in ((1.0, 2.0), (6.9e5, 5.3e6)):
        g, w = np.array(origin), np.array([1.2, 0.9])
        points, lengths = stopping_trajectory(g, w, np.zeros(2), 0.01, 3.0, 2, 0.05, True)
        middle = 0.5 * (points[5] + points[6])
        ulp = np.spacing(np.abs(middle))
        off = middle + 8.0 * ulp * np.array([0.6, -0.8])
        piece, deviation = moving_step.piece_index(points, lengths, 2, off, w)
        assert piece == 5
        assert 0.0 < deviation <= 16.0 * float(ulp.max())
        miss = middle + np.array([0.0, 1e-3])
        assert moving_step.piece_index(points, lengths, 2, miss, w) == (-1, math.inf)


def test_braking_keeps_its_certificate_at_map_coordinates(monkeypatch):
    """The run braking in front of a wall, turned (both coordinates round) and moved to map
    coordinates ((6.9e5, 5.3e6): UTM zone 32U): with half of the beams dropped it often brakes
    along its committed line. At every such step the governor is found on it and keeps the
    stored certificate (at 5.3·10⁶ m an absolute 1 nm lost it, and the fresh certificate from a
    sparse scan failed), and the run brakes as often as at the origin (at 10⁵ m a push up a
    clearance gradient that was rounding noise made it brake more)."""
    scenario = _wall_ahead(True)
    scenario["sensing"]["dropout"] = 0.5
    # (the Python step, whose piece_index can be counted; the compiled one is the same)
    scenario["safety"]["compiled"] = False
    on_line = moving_step.piece_index
    braking, lost = [], []

    def counting(points, lengths, start, position, velocity):
        found = on_line(points, lengths, start, position, velocity)
        braking.append(bool(np.any(velocity)))
        if found[0] < 0:
            lost.append(position.copy())
        return found

    monkeypatch.setattr(moving_step, "piece_index", counting)
    counts = []
    for shift in ((0.0, 0.0), (1e5, 1e5), (6.9e5, 5.3e6)):
        braking.clear()
        loop, x0 = build(parse_scenario(_moved(scenario, shift, 0.5)))
        summary = simulate(loop, x0).summary()
        assert lost == [], shift
        assert summary["invariant_violations"] == 0 and summary["collisions"] == 0, shift
        counts.append(sum(braking))
    assert counts[0] >= 50  # it braked along the line while moving
    # As often to within 2 %: the counts were equal on earlier sessions' machines; on session
    # 12's (numpy without AVX-512 kernels) the shifted runs brake 2 steps fewer of 277.
    assert all(abs(c - counts[0]) <= 0.02 * counts[0] for c in counts), counts


def test_it_refuses_a_system_whose_input_is_not_the_acceleration():
    scenario = {
        "robot": {
            "model": "lti",
            "A": [[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]],
            "B": [[0, 0], [0.5, 0], [0, 0], [0, 0.5]],
            "C": [[1, 0, 0, 0], [0, 0, 1, 0]],
            "input_limit": 1.0,
        },
        "safety": {"method": "moving-governor", "max_speed": 1.0, "deceleration": 0.5},
        "start": [0.0, 0.0],
        "path": [[0.0, 0.0], [5.0, 0.0]],
    }
    with pytest.raises(InvalidParameterError, match="the outputs' acceleration"):
        build(parse_scenario(scenario))


def test_it_needs_limits_it_can_certify():
    with pytest.raises(InvalidParameterError, match="safety.max_speed"):
        build(parse_scenario(_corridor({"method": "moving-governor"})))
    bad = _corridor({"method": "moving-governor", "deceleration": 4.0}, **LIMITS)
    with pytest.raises(InvalidParameterError, match="safety.deceleration"):
        build(parse_scenario(bad))


def test_a_control_delay_is_refused():
    scenario = _corridor({"method": "moving-governor"}, **LIMITS)
    scenario["simulation"]["control_delay_steps"] = 1
    with pytest.raises(InvalidParameterError, match="simulation.control_delay_steps"):
        build(parse_scenario(scenario))


def test_a_governor_that_stands_reports_holding_not_tracking():
    """In front of the wall it cannot pass, the governor creeps to a stand (a few cm/s,
    accepting and falling back in turn): from then on the status says holding at every sample
    (no 'tracking' at ~0 speed)."""
    loop, x0 = build(parse_scenario(_wall_ahead(True)))
    tr = simulate(loop, x0).trajectory
    late = tr["t"] > 4.5
    assert np.ptp(tr["g"][late, 0]) < 0.005  # it stands
    assert np.all(tr["status"][late] == 1)  # holding
    assert np.all(tr["status"][tr["t"] < 2.5] == 0)  # on its way it was tracking


def test_a_robot_without_an_acceleration_limit_is_refused_by_name():
    """An lti robot with only the layer's own speed and braking: no input budget to share
    (the tube's 0·∞ once made the message read "nan m/s²")."""
    from safetrack.errors import ScenarioError

    A = np.kron(np.eye(2), [[0, 1], [0, 0]]).tolist()
    B = np.kron(np.eye(2), [[0], [1]]).tolist()
    C = np.kron(np.eye(2), [[1, 0]]).tolist()
    data = {
        "robot": {"model": "lti", "A": A, "B": B, "C": C, "footprint_radius": 0.2},
        "controller": {"K": "lqr", "P": "lyapunov"},
        "safety": {"method": "moving-governor", "max_speed": 1.5, "deceleration": 2.0},
        "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True},
        "world": {"circles": [{"center": [6.0, 0.0], "radius": 0.5}]},
        "start": [0.0, 0.0],
        "path": [[0.0, 0.0], [12.0, 0.0]],
    }
    with pytest.raises(ScenarioError, match=r"robot\.max_acceleration: the moving governor needs"):
        build(parse_scenario(data))


def _stepped(loop, x0, mode: str, monkeypatch):
    """The run with the step as one compiled call ("one call"), with only the candidate search
    compiled ("search"), or all in Python ("loop"); each mode's compiled calls are counted."""
    from safetrack.simulator import LoopRun

    calls = {"one call": 0, "search": 0}
    for name, key in (
        ("compiled_step", "one call"),
        ("polygon_search", "search"),
    ):
        # (the layer's names for the kernels: the kernels' own globals stay compiled ones)
        kernel = getattr(moving_layer, name)

        def counted(*a, kernel=kernel, key=key):
            calls[key] += 1
            return kernel(*a)

        monkeypatch.setattr(moving_layer, name, counted)
    run = LoopRun(loop, x0)
    run.reset()
    layer = run.layer
    assert layer._compiled_search  # the omni robot, a lidar, a static world
    layer._compiled_search = mode != "loop"
    layer._one_call = layer._one_call and mode == "one call"
    while not run.done:
        run.step()
    # (the search alone is compiled only once a scan memory holds one)
    assert {k: v > 100 for k, v in calls.items()} == {
        "one call": mode == "one call" and layer._one_call,
        "search": layer._memory_size > 0
        and (mode == "search" or (mode == "one call" and not layer._one_call)),
    }
    return run.result(), layer._one_call


@pytest.mark.parametrize(
    ("realistic", "memory", "dropout"),
    [(False, 3, 0.0), (True, 3, 0.0), (False, 0, 0.0), (False, 0, 0.5)],
)
def test_the_compiled_step_is_the_python_loop_bit_for_bit(realistic, memory, dropout, monkeypatch):
    """Braking in front of a wall, refusals and holding, with a scan memory (and under the
    real-robot profile: a 270° lidar, pose error, delay): the same run with the whole step in
    one compiled call (only without the delay), with the candidate search compiled, and all
    in Python."""
    scenario = _wall_ahead(True)
    scenario["safety"] = {**scenario["safety"], "scan_memory": memory}
    # (half the beams dropped: the certificate often fails and the governor brakes along its
    # committed chain, the fallback)
    scenario["sensing"] = {**scenario["sensing"], "dropout": dropout}
    if realistic:
        scenario = {**scenario, "realistic": True}
        scenario["sensing"] = {"type": "lidar", "gap_margin": True, "trusted_range": 8.0}
    loop, x0 = build(parse_scenario(scenario))
    runs = {mode: _stepped(loop, x0, mode, monkeypatch) for mode in ("one call", "search", "loop")}
    assert runs["one call"][1] == (not realistic)
    looped = runs["loop"][0]
    for compiled, _ in (runs["one call"], runs["search"]):
        assert compiled.outcome == looped.outcome
        for key in sorted(looped.trajectory):
            np.testing.assert_array_equal(compiled.trajectory[key], looped.trajectory[key])
    assert np.nanmin(looped.trajectory["delta_e"]) >= 0
    assert np.any(looped.trajectory["status"] == 1)  # it held in front of the wall
    if dropout:
        assert runs["one call"][0].extras["fallback_fraction"] > 0.05
