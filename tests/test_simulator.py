import dataclasses

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import InvalidParameterError
from safetrack.governor import Status
from safetrack.simulator import LoopRun, SimulationConfig, simulate


def test_fig3_reaches_goal_safely(fig3_run):
    """Theorem 2 on the built-in Fig. 3 scenario: goal reached, ΔE >= 0, true clearance >= 0."""
    loop, result = fig3_run
    tr = result.trajectory
    assert result.reached_goal
    assert np.all(tr["delta_e"] >= 0)
    assert np.all(tr["true_clearance"] >= 0)
    np.testing.assert_allclose(tr["y"][-1], loop.reference.goal, atol=0.1)
    assert tr["status"][-1] == Status.GOAL_REACHED
    # ΔE is eq. (10) of the recorded terms, and the safe-zone radius is eq. (14).
    L = loop.design.lipschitz
    np.testing.assert_allclose(tr["delta_e"], tr["distance"] ** 2 - L**2 * tr["lyapunov"])
    np.testing.assert_allclose(tr["radius"], np.sqrt(np.maximum(tr["delta_e"], 0) / 1.001))


def test_record_has_every_field(fig3_run):
    _, result = fig3_run
    tr = result.trajectory
    n = result.steps
    for key in ("t", "delta_e", "distance", "lyapunov", "radius", "true_clearance", "status"):
        assert tr[key].shape == (n,)
    assert tr["x"].shape == (n, 6)
    for key in ("y", "g", "g_bar"):
        assert tr[key].shape == (n, 3)


def test_same_scenario_same_result_bit_for_bit():
    data = {
        "world": {"circles": [{"center": [4.0, 0.8], "radius": 0.5}]},
        "start": [0, 0, 0],
        "path": [[0, 0, 0], [8, 0, 0]],
        "simulation": {"t_max": 5.0},
    }
    runs = [simulate(*build(parse_scenario(data))) for _ in range(2)]
    for key in runs[0].trajectory:
        np.testing.assert_array_equal(runs[0].trajectory[key], runs[1].trajectory[key])


TIGHT = {
    "world": {
        "circles": [
            {"center": [5.0, 1.0], "radius": 0.9},
            {"center": [10.0, -1.0], "radius": 0.9},
        ]
    },
    "start": [0, 0, 0],
    "path": [[0, 0, 0], [15, 0, 0]],
}


@pytest.mark.parametrize("dt", [0.3, 0.5])
def test_coarse_period_keeps_delta_e_nonnegative_with_guard(dt):
    scenario = parse_scenario(
        {**TIGHT, "safety": {"k_g": 10.0}, "simulation": {"dt": dt, "t_max": 60.0}}
    )
    result = simulate(*build(scenario))
    assert result.reached_goal
    assert np.all(result.trajectory["delta_e"] >= 0)
    assert np.all(result.trajectory["true_clearance"] >= 0)


def test_coarse_period_without_guard_breaks_delta_e():
    scenario = parse_scenario(
        {
            **TIGHT,
            "safety": {"k_g": 10.0, "sampled_data_guard": False},
            "simulation": {"dt": 0.3, "t_max": 60.0},
        }
    )
    result = simulate(*build(scenario))
    assert np.min(result.trajectory["delta_e"]) < 0


def test_general_lti_system_with_lqr_design():
    """A planar double integrator that is not the omni robot, K by LQR and P from Q."""
    A = np.kron(np.eye(2), [[0.0, 1.0], [0.0, -0.5]])
    B = np.kron(np.eye(2), [[0.0], [1.0]])
    C = np.kron(np.eye(2), [[1.0, 0.0]])
    data = {
        "robot": {"model": "lti", "A": A.tolist(), "B": B.tolist(), "C": C.tolist()},
        "controller": {"K": "lqr", "P": "lyapunov"},
        "world": {"circles": [{"center": [3.0, 1.0], "radius": 0.6}]},
        "start": [0, 0],
        "path": [[0, 0], [3, 0], [6, 2]],
        "simulation": {"t_max": 80.0},
    }
    result = simulate(*build(parse_scenario(data)))
    assert result.reached_goal
    assert np.all(result.trajectory["delta_e"] >= 0)
    assert np.all(result.trajectory["true_clearance"] >= 0)


def test_error_mid_run_keeps_record():
    loop, x0 = build(parse_scenario({**TIGHT, "simulation": {"t_max": 5.0}}))

    class Failing:
        goal = loop.reference.goal
        status = "test"
        calls = 0

        def begin(self):
            return self

        def update(self, t, g, obs):
            self.calls += 1
            if self.calls > 50:
                raise RuntimeError("planner crashed")
            return loop.reference.path

        def report(self):
            return {}

        def arrays(self):
            return {}

    result = simulate(dataclasses.replace(loop, reference=Failing()), x0)
    assert result.outcome == "error"
    assert result.steps == 50
    assert "planner crashed" in result.incomplete_reason
    assert result.summary()["complete"] is False


def test_config_validation():
    with pytest.raises(InvalidParameterError, match="simulation.dt: control period must be > 0"):
        SimulationConfig(dt=0.0)


def test_run_region_fits_the_run_not_the_whole_map():
    from safetrack.io.plotting import run_region
    from safetrack.world import RasterWorld

    world = RasterWorld(np.zeros((1000, 1000), dtype=bool), (0.0, 0.0), 0.1)  # 100 m × 100 m
    y = np.array([[2.0, 3.0], [6.0, 5.0]])
    x0, y0, x1, y1 = run_region(world, y, np.array([[8.0, 4.0]]))
    # The run spans 2..8 × 3..5 m; padded by max(15 % of 6 m, 1 m) = 1 m, clipped at the map.
    assert (x0, y0, x1, y1) == pytest.approx((1.0, 2.0, 9.0, 6.0))
    assert run_region(world) == world.bounds


def test_the_exact_integrator_holds_an_input_exactly():
    """Under a held input the exact LTI flow is the zero-order hold: a double integrator from
    rest under u = 1 covers t²/2 (hand-computed), at every sub-step."""
    from safetrack.plant.integrators import exact_linear_period_integrator
    from safetrack.regulator.design import design_output_regulator
    from safetrack.regulator.system import LTISystem

    system = LTISystem(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.eye(1, 2))
    design = design_output_regulator(
        system, K=np.array([[-1.0, -2.0]]), P=np.array([[1.5, 0.5], [0.5, 0.5]])
    )
    step = exact_linear_period_integrator(design, 1.0, 0.1, 4)
    x, _, outputs = step(np.zeros(2), np.zeros(1), np.zeros(1), np.array([1.0]))
    assert np.allclose(outputs[:, 0], 0.5 * (0.025 * np.arange(1, 5)) ** 2, rtol=1e-12)
    assert np.allclose(x, [0.005, 0.1], rtol=1e-12)


def test_the_unwrap_shortcut_is_numpys_unwrap_bit_for_bit():
    import math

    from safetrack.simulator import _unwrapped

    rng = np.random.default_rng(0)
    for trial in range(600):
        n = int(rng.integers(1, 40))
        a = np.cumsum(rng.normal(0.0, float(rng.choice([0.01, 1.0, 3.0])), n))
        if trial % 3 == 0:
            a = np.remainder(a + math.pi, 2 * math.pi) - math.pi  # wrapped, as MuJoCo reports
        if trial % 7 == 0:
            a[int(rng.integers(0, n))] = -0.0
        expected = np.unwrap(a)
        got = _unwrapped(a)
        assert np.array_equal(got, expected)
        assert np.array_equal(np.signbit(got), np.signbit(expected))


def _runs_with_and_without_reusing_the_start(monkeypatch, scenario, t_max):
    """(run reusing each period's first distance, run asking every point, points asked by
    each): the simulator's clearance check with its reuse and without."""
    import safetrack.simulator as simulator

    sim = scenario.simulation.model_copy(update={"t_max": t_max})
    loop, x0 = build(scenario.model_copy(update={"simulation": sim}))
    original_distance, original_clearance = simulator._signed_distance, LoopRun._clearance
    asked = [0]

    def counting(loop, points, times):
        asked[0] += points.shape[0]
        return original_distance(loop, points, times)

    def forgetting(self, points, times):
        self._end_distance = None
        return original_clearance(self, points, times)

    monkeypatch.setattr(simulator, "_signed_distance", counting)
    # (the Python loop's check: a compiled loop of periods reuses in its own kernel, and
    # tests/test_compiled_loop.py holds its record to this one's)
    monkeypatch.setattr(LoopRun, "_compiled_periods_now", lambda self: None)
    reused = simulate(loop, x0)
    points_reused, asked[0] = asked[0], 0
    monkeypatch.setattr(LoopRun, "_clearance", forgetting)
    every = simulate(loop, x0)
    return reused, every, points_reused, asked[0]


@pytest.mark.parametrize("kind", ["static", "moving"])
def test_reusing_a_periods_first_distance_changes_no_clearance(monkeypatch, kind):
    """The check asks each period's first point no more (it is where the last one ended),
    and every recorded value stays the same, bit for bit: a static world and one among
    movers (where the point must also be at the same time, bit for bit)."""
    from conftest import SHARED

    from safetrack.campaigns.barn import barn_scenario
    from safetrack.config import load_builtin

    if kind == "static":
        scenario, t_max = load_builtin("fig4"), 4.0
    else:
        world = SHARED / "data/dynabarn/world_0.world"
        if not world.is_file():
            pytest.skip("../shared/data/dynabarn is not beside this checkout")
        scenario, t_max = barn_scenario(str(world)), 4.0
    reused, every, n_reused, n_every = _runs_with_and_without_reusing_the_start(
        monkeypatch, scenario, t_max
    )
    for key in every.trajectory:
        np.testing.assert_array_equal(reused.trajectory[key], every.trajectory[key], err_msg=key)
    saved, periods = n_every - n_reused, every.steps - 1
    if kind == "static":
        assert saved == periods - 1  # every period after the first
    else:
        # Among movers only where the period's end time is the next sample's bit for bit.
        assert 0 < saved <= periods - 1
