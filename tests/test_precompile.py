"""The first run's parallel compile: the layer's warm-up compiles the very signature a run
calls and changes nothing of the run; the helper runs the loop without the layer; the
command line stops the helper on an error; cache saves are locked while it runs."""

from __future__ import annotations

import json
import subprocess
import sys

import numba
import numpy as np
import pytest

import safetrack.safety.moving as moving_layer
from safetrack import precompile
from safetrack.cli import main
from safetrack.config import build, load_builtin, parse_scenario
from safetrack.config.variants import robot_variant
from safetrack.simulator import simulate


def _recording(calls: list[tuple], original):
    def record(*args):
        calls.append(tuple(numba.typeof(a) for a in args))
        return original(*args)

    return record


def test_the_layer_warm_up_compiles_the_types_of_a_real_step(monkeypatch):
    """The warm-up calls the moving governor's compiled step with the argument types of every
    step of the run (so the run finds it compiled), and the run after it is the run without it,
    every recorded column bit for bit."""
    calls: list[tuple] = []
    monkeypatch.setattr(
        moving_layer, "compiled_step", _recording(calls, moving_layer.compiled_step)
    )
    loop, x0 = build(load_builtin("fig4"))
    assert precompile.compile_layer(loop, x0)
    assert len(calls) == 1
    warm_up = calls[0]
    # (stepped one period at a time, as a first run is: its compiled loop is not cached yet)
    run = loop.begin(x0)
    run.compiled_periods = False
    after = run.run()
    assert len(calls) == 1 + after.steps and all(types == warm_up for types in calls[1:])
    fresh, x0 = build(load_builtin("fig4"))
    before = simulate(fresh, x0)
    assert after.outcome == before.outcome and after.time_to_goal == before.time_to_goal
    assert after.trajectory.keys() == before.trajectory.keys()
    for key, column in before.trajectory.items():
        assert np.array_equal(after.trajectory[key], column, equal_nan=True), key


def _diffdrive_fig4():
    data = load_builtin("fig4").plain_data()
    return parse_scenario(robot_variant(data, "diffdrive"), "fig4, diffdrive")


@pytest.mark.parametrize("name", ["fig3", "fig4", "fig4 pbf", "forest3d", "fig4 diffdrive"])
def test_the_warm_up_step_runs_for_each_kind_of_loop(name):
    """Its observation suits the layers and sensors there are: exact distances, the lidar, the
    3-D range sensor, the differential drive (a step that raised would leave the compile to
    the run, silently)."""
    if name == "fig4 diffdrive":
        loop, x0 = build(_diffdrive_fig4())
    else:
        scenario, _, method = name.partition(" ")
        loop, x0 = build(load_builtin(scenario), method=method or None)
    assert precompile.compile_layer(loop, x0)


def test_the_helper_holds_an_input_once_and_none_once():
    """The helper's two periods go through sensing, map, planner and plant with the input held
    (the moving governor's way) and without (the paper's governor's), for the plant's kernels
    of either."""
    held = precompile.run_helper(load_builtin("fig4"))
    assert len(held) == 2
    assert isinstance(held[0], np.ndarray) and held[0].dtype == float and held[1] is None


def test_the_helper_is_started_only_for_a_cold_cache(monkeypatch):
    scenario = load_builtin("fig4")
    monkeypatch.setenv(precompile.SWITCH, "0")
    assert precompile.start_helper(scenario) is None
    monkeypatch.setenv(precompile.SWITCH, "1")
    monkeypatch.setattr(precompile, "kernels_cached", lambda: True)
    monkeypatch.setattr(precompile, "loop_kernel_cached", lambda: True)
    assert precompile.start_helper(scenario) is None
    # Only the compiled loop missing: a helper for it alone, which nothing waits for.
    monkeypatch.setattr(precompile, "loop_kernel_cached", lambda: False)
    assert precompile.start_helper(scenario, "pbf") is None  # (its runs have no such loop)
    helper = precompile.start_helper(scenario)
    assert helper is not None and helper.safetrack_mode == "loop"
    precompile.finish_helper(helper)
    assert helper.wait(timeout=300) == 0
    monkeypatch.setattr(precompile, "kernels_cached", lambda: False)
    monkeypatch.setattr(numba.config, "DISABLE_JIT", True)
    assert precompile.start_helper(scenario) is None  # pure Python: nothing to compile
    monkeypatch.setattr(numba.config, "DISABLE_JIT", False)
    helper = precompile.start_helper(scenario)
    assert helper is not None and helper.safetrack_mode == "all"
    precompile.finish_helper(helper)  # (after its first phase: the run's kernels)
    assert helper.wait(timeout=300) == 0  # then the compiled loop, in the background


def test_bad_input_stops_the_helper_at_once(monkeypatch, tmp_path, capsys):
    """A run that fails in its build (an unknown --method) exits 2 with its one line and does
    not wait for the helper's compile: the helper is stopped."""
    started = []
    original = precompile.start_helper

    def start(scenario, method=None):
        helper = original(scenario, method)
        started.append(helper)
        return helper

    monkeypatch.setenv(precompile.SWITCH, "1")
    monkeypatch.setattr(precompile, "kernels_cached", lambda: False)
    monkeypatch.setattr(precompile, "start_helper", start)
    code = main(["run", "--method", "no-such-layer", "--out", str(tmp_path), "--no-figure"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--method" in err[0] and "no-such-layer" in err[0]
    assert len(started) == 1 and started[0] is not None
    assert started[0].poll() is not None  # stopped, not left compiling
    assert started[0].returncode != 0


def test_build_hands_the_loop_over_before_the_start_checks_that_need_kernels():
    """The first run compiles its layer in build's ``before_checks``, ahead of the start checks
    (whose kernels the helper compiles meanwhile): the hook gets the loop that is returned, and
    a start in collision is still refused, after the hook."""
    from safetrack.errors import ScenarioError

    seen = []
    world = {"circles": [{"center": [4.0, 1.0], "radius": 0.6}]}
    good = parse_scenario(
        {"world": world, "start": [0.0, 0.0, 0.0], "path": [[0, 0, 0], [6, 0, 0]]}
    )
    loop, x0 = build(good, before_checks=lambda lp, x: seen.append((lp, x.copy())))
    assert len(seen) == 1 and seen[0][0] is loop and np.array_equal(seen[0][1], x0)
    bad = parse_scenario(
        {"world": world, "start": [4.0, 1.2, 0.0], "path": [[4, 1.2, 0], [6, 0, 0]]}
    )
    with pytest.raises(ScenarioError, match="start: is in collision"):
        build(bad, before_checks=lambda lp, x: seen.append((lp, x.copy())))
    assert len(seen) == 2  # the hook ran before the check that refused it


@numba.njit(cache=True)
def _twice(x: float) -> float:
    return 2.0 * x


def test_cache_saves_hold_the_lock_inside_and_numba_s_own_outside():
    from numba.core import caching

    own = caching.IndexDataCacheFile.save
    with precompile.locked_cache_saves():
        assert caching.IndexDataCacheFile.save is not own
        assert _twice(1.5) == 3.0  # compiled and saved under the lock
    assert caching.IndexDataCacheFile.save is own
    assert precompile.LOCK_FILE.exists()
    assert precompile._index_path(_twice).exists()


def test_kernels_cached_reads_numba_s_index():
    """After a run (the kernels compiled and cached), the cache counts as warm."""
    loop, x0 = build(load_builtin("fig4"))
    run = loop.begin(x0)
    run.reset()
    run.step()
    run.step()
    assert precompile.kernels_cached()
    assert precompile._index_path(object()) is None


@pytest.mark.parametrize("scenario", ["fig4", "forest3d"])
def test_the_helper_process_ends_cleanly(scenario):
    data = load_builtin(scenario).plain_data()
    request = json.dumps({"scenario": data, "base_dir": "."})
    done = subprocess.run(
        [sys.executable, "-m", "safetrack.precompile"],
        input=request.encode(),
        capture_output=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr.decode()[-2000:]


def test_the_helper_compiles_the_loop_its_later_runs_use():
    from safetrack.compiled_loop import periods_to_target

    assert precompile.compile_loop(load_builtin("fig4"))  # the moving governor's, planned
    assert periods_to_target.signatures and precompile.loop_kernel_cached()
    assert not precompile.compile_loop(load_builtin("fig3"))  # pbf: no compiled loop


def test_the_loop_counts_as_cached_only_by_numba_s_own_reading_of_its_index(monkeypatch):
    import types

    import safetrack.compiled_loop as compiled_loop

    def kernel(index):
        cache_file = types.SimpleNamespace(_load_index=index)
        return types.SimpleNamespace(
            signatures=[], _cache=types.SimpleNamespace(_cache_file=cache_file)
        )

    monkeypatch.setattr(compiled_loop, "periods_to_target", kernel(lambda: {"a signature": 0}))
    assert precompile.loop_kernel_cached()
    # Missing, of another numba version or stale (a source changed): numba reads it as empty.
    monkeypatch.setattr(compiled_loop, "periods_to_target", kernel(lambda: {}))
    assert not precompile.loop_kernel_cached()

    def unreadable():
        raise EOFError("truncated index")

    monkeypatch.setattr(compiled_loop, "periods_to_target", kernel(unreadable))
    assert not precompile.loop_kernel_cached()
