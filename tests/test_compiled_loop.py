"""Periods toward a held target in one compiled call (safetrack.compiled_loop): the record of
LoopRun.step_toward is the record of LoopRun.step, bit for bit, in every way a call can end."""

import dataclasses

import numpy as np
import pytest

from safetrack.config import build, parse_scenario
from safetrack.errors import InvalidParameterError
from safetrack.gym import NavigationEnv
from safetrack.simulator import LoopRun, Outcome

SMALL = {
    "robot": {"model": "omni", "max_speed": 2.0, "max_acceleration": 4.0},
    "safety": {"method": "moving-governor"},
    "sensing": {"type": "lidar", "n_beams": 90, "gap_margin": True, "trusted_range": 5.0},
    "world": {
        "circles": [{"center": [4.0, 0.8], "radius": 0.6}],
        "polygons": [[[2.0, -1.6], [3.0, -1.6], [3.0, -0.9], [2.0, -0.9]]],
    },
    "start": [0.0, 0.0, 0.0],
    "path": [[0.0, 0.0, 0.0], [7.0, 0.0, 0.0]],
    "simulation": {"t_max": 12.0},
}


def _runs(scenario: dict, config_change: dict | None = None) -> tuple[LoopRun, LoopRun]:
    """Two fresh runs of ``scenario``: compiled periods, and one step at a time."""
    loop, x0 = build(parse_scenario(scenario))
    if config_change:
        loop = dataclasses.replace(loop, config=dataclasses.replace(loop.config, **config_change))
    compiled, stepped = loop.begin(x0), loop.begin(x0)
    stepped.compiled_periods = False
    compiled.reset()
    stepped.reset()
    return compiled, stepped


def _targets(run: LoopRun, i: int) -> np.ndarray:
    """A target that wanders round the goal's direction, the same for both runs."""
    obs = run.observation
    toward = obs.goal[:2] - obs.y[:2]
    wobble = np.array([np.cos(0.7 * i), np.sin(1.3 * i)])
    return obs.y[:2] + 1.5 * toward / max(np.linalg.norm(toward), 1e-9) + wobble


def _same_arrays(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for key, value in a.items():
        assert np.array_equal(value, b[key], equal_nan=value.dtype.kind == "f"), key


def _same_result(a: LoopRun, b: LoopRun) -> None:
    ra, rb = a.result(), b.result()
    assert ra.outcome == rb.outcome and ra.steps == rb.steps
    _same_arrays(ra.trajectory, rb.trajectory)  # every period's record
    _same_arrays(ra.arrays, rb.arrays)  # the map, the plans, the scans
    sa, sb = ra.summary(), rb.summary()
    for key, value in sa.items():
        if "time" in key or key.endswith("_us") or "real_time" in key:
            continue  # (wall clock)
        assert str(value) == str(sb[key]), key
    assert a.layer.fallbacks == b.layer.fallbacks
    assert a.invariant_violations == b.invariant_violations


def _drive(a: LoopRun, b: LoopRun, periods: int) -> int:
    """Both runs to the end, the same targets; every call's result compared. Returns calls."""
    calls = 0
    while not a.done:
        target = _targets(a, calls)
        out_a, out_b = a.step_toward(target, periods), b.step_toward(target, periods)
        calls += 1
        assert out_a.periods == out_b.periods and out_a.status == out_b.status
        assert np.array_equal(out_a.g_bar, out_b.g_bar)
        assert str(out_a.min_delta_e) == str(out_b.min_delta_e)
        assert out_a.min_true_clearance == out_b.min_true_clearance
        for field in ("t", "step", "x", "y", "g", "goal", "plant_state"):
            assert np.array_equal(
                getattr(out_a.observation, field), getattr(out_b.observation, field)
            )
        assert np.array_equal(out_a.observation.scan.ranges, out_b.observation.scan.ranges)
        assert np.array_equal(out_a.observation.scan.pose, out_b.observation.scan.pose)
        assert a.done == b.done and a.k == b.k
    assert b.done
    return calls


@pytest.mark.parametrize("periods", [1, 7, 10])
def test_periods_toward_a_target_are_its_steps_bit_for_bit(periods):
    a, b = _runs(SMALL)
    assert a._toward_plan() is not None  # the compiled loop is what runs
    calls = _drive(a, b, periods)
    assert a.stop == Outcome.REACHED  # the goal reached inside a call
    assert calls >= a.k // periods
    _same_result(a, b)
    # The scans kept every 0.1 s, also those cast inside the compiled loop.
    steps = a.result().arrays["scan_step"]
    np.testing.assert_array_equal(steps[:3], [0, 10, 20])


def test_the_time_limit_ends_both_alike():
    scenario = {**SMALL, "simulation": {"t_max": 1.23}}
    a, b = _runs(scenario)
    _drive(a, b, 10)
    assert a.stop == Outcome.TIMEOUT and a.k == 123
    _same_result(a, b)


def test_a_collision_stops_both_alike():
    # The true footprint larger than the layer's: a contact the certificate knows nothing of.
    a, b = _runs(SMALL, {"footprint_radius": 1.1, "stop_on_collision": True})
    _drive(a, b, 10)
    assert a.stop == Outcome.COLLISION
    result = a.result()
    assert result.trajectory["true_clearance"][-1] < 0
    assert result.summary()["collisions"] >= 1
    _same_result(a, b)


def test_a_run_not_its_case_steps_one_at_a_time():
    # A noisy lidar: the compiled loop has no noise, so the run is stepped.
    scenario = {**SMALL, "sensing": {**SMALL["sensing"], "noise_std": 0.01, "noise_k": 3.0}}
    a, b = _runs(scenario)
    assert a._toward_plan() is None
    _drive(a, b, 10)
    _same_result(a, b)


@pytest.mark.parametrize("kind", ["polygons", "maze"])
def test_the_shields_episodes_are_the_same_either_way(kind):
    """The Gymnasium env's observations, rewards, flags and infos, among shapes and in a
    raster maze."""

    def episode(compiled: bool) -> list:
        env = NavigationEnv(kind=kind, action_repeat=10, t_max=8.0, compiled_periods=compiled)
        obs, _ = env.reset(seed=3)
        assert env._run.compiled_periods == compiled
        assert env._run._toward_plan() is not None
        rng, steps, done = np.random.default_rng(1), [], False
        while not done:
            action = np.clip(obs["goal"] / 3.0 + rng.normal(0.0, 0.4, 2), -1.0, 1.0)
            obs, reward, terminated, truncated, info = env.step(action)
            steps.append((obs, reward, terminated, truncated, info))
            done = terminated or truncated
        return steps, env._run.result().trajectory

    (a, trajectory_a), (b, trajectory_b) = episode(True), episode(False)
    _same_arrays(trajectory_a, trajectory_b)
    assert len(a) == len(b) and len(a) > 10
    for (oa, *rest_a, ia), (ob, *rest_b, ib) in zip(a, b, strict=True):
        assert all(np.array_equal(oa[k], ob[k]) for k in oa)
        assert rest_a == rest_b
        assert ia.keys() == ib.keys()
        for key, value in ia.items():
            assert np.array_equal(np.asarray(value), np.asarray(ib[key])), key


def test_bad_periods_are_refused():
    a, _ = _runs(SMALL)
    with pytest.raises(InvalidParameterError, match="periods"):
        a.step_toward(np.array([1.0, 0.0]), 0)
    with pytest.raises(InvalidParameterError, match="target"):
        a.step_toward(np.array([1.0, 0.0, 0.0, 0.0]), 3)


def test_a_planned_run_through_the_loop_is_its_steps_bit_for_bit():
    """fig4 on an unknown map: the loop marks the hits and keeps the stuck anchor, and hands
    the planner its samples (new cells, a plan due); the record and the planner's are the
    stepped run's."""
    from safetrack.config import load_builtin
    from safetrack.simulator import simulate

    scenario = load_builtin("fig4")
    sim = scenario.simulation.model_copy(update={"t_max": 8.0})
    loop, x0 = build(scenario.model_copy(update={"simulation": sim}))
    compiled = loop.begin(x0)
    compiled.reset()
    assert compiled._compiled_periods_now(require_ready=False) is not None
    compiled._periods_compiled(compiled._compiled_periods_now(require_ready=False), None, 1)
    a = loop.begin(x0)  # (the loop compiled now: run() takes it)
    whole = a.run()
    b = simulate(loop, x0, compiled_periods=False)
    assert np.isnan(a.step_times).sum() > 0.9 * whole.steps  # most periods in the loop
    assert not np.isnan(b.extras["step_time_median_us"])
    assert whole.summary()["replans"] == b.summary()["replans"] >= 8
    _same_arrays(whole.trajectory, b.trajectory)
    _same_arrays(whole.arrays, b.arrays)
    assert a.reference.stuck_events == 0 and a.reference._anchor is not None
    # Against the true geometry, not the stepped run: each period's clearance is at most the
    # world's distance at its sample (the period's other points can only lower it), and > 0.
    y, clearance = whole.trajectory["y"][:, :2], whole.trajectory["true_clearance"]
    at_samples = loop.world.signed_distance(y) - loop.config.footprint_radius
    assert np.all(clearance <= at_samples) and clearance.min() > 0.0


def test_a_stuck_governor_is_handed_to_the_planner_alike():
    """A stuck test that fires (a short clock, a large progress): the loop hands over at the
    clock's end, and the stuck marks and the runs afterwards are the stepped run's."""
    from safetrack.config import load_builtin

    data = load_builtin("fig4").plain_data()
    data["planner"] = {**data["planner"], "stuck_time": 0.3, "stuck_progress": 0.5}
    data["simulation"] = {**data.get("simulation", {}), "t_max": 10.0}
    loop, x0 = build(parse_scenario(data))
    a, b = loop.begin(x0), loop.begin(x0)
    b.compiled_periods = False
    a.reset()
    a._periods_compiled(a._compiled_periods_now(require_ready=False), None, 1)  # (compile)
    a = loop.begin(x0)
    ra, rb = a.run(), b.run()
    assert a.reference.stuck_events == b.reference.stuck_events > 0
    assert np.isnan(a.step_times).sum() > 0  # (the loop ran between the marks)
    _same_arrays(ra.trajectory, rb.trajectory)
    _same_arrays(ra.arrays, rb.arrays)


def test_pure_python_steps_every_period(monkeypatch):
    import numba

    from safetrack import precompile

    monkeypatch.setattr(numba.config, "DISABLE_JIT", True)
    a, _ = _runs(SMALL)
    assert a._toward_plan() is None and not precompile.loop_kernel_cached()


def test_an_interrupt_waits_for_the_calls_bookkeeping(monkeypatch):
    """Ctrl-C while a compiled call's rows are being kept: the run ends interrupted with its
    record and its sample count agreeing (no row past the sample it stands at)."""
    import os
    import signal

    a, _ = _runs(SMALL)
    a._periods_compiled(a._compiled_periods_now(require_ready=False), None, 1)  # (compiled)
    run = a.loop.begin(a.x0)
    original, added = type(run.recorder).add, []

    def add(recorder, row, record):
        added.append(row)
        if len(added) == 40:  # inside a call's rows
            os.kill(os.getpid(), signal.SIGINT)
        original(recorder, row, record)

    monkeypatch.setattr(type(run.recorder), "add", add)
    result = run.run()
    assert result.outcome == Outcome.INTERRUPTED
    assert len(result.trajectory["t"]) == run.k > 40
    assert np.array_equal(result.trajectory["t"], np.arange(run.k) * run.loop.config.dt)
