"""The first run's parallel compile: the layer's warm-up compiles the very signature a run
calls and changes nothing of the run; the helper runs the loop without the layer."""

from __future__ import annotations

import json
import subprocess
import sys

import numba
import numpy as np
import pytest

import safetrack.safety.moving as moving_layer
from safetrack import precompile
from safetrack.config import build, load_builtin


def _recording(calls: list[tuple], original):
    def record(*args):
        calls.append(tuple(numba.typeof(a) for a in args))
        return original(*args)

    return record


def _steps(loop, x0, n: int) -> list[np.ndarray]:
    run = loop.begin(x0)
    run.reset()
    for _ in range(n):
        run.step()
    return [run.x.copy(), run.g.copy()]


def test_the_layer_warm_up_compiles_the_types_of_a_real_step(monkeypatch):
    """The warm-up calls the moving governor's compiled step with the argument types of the
    run's own steps (so the run finds it compiled), and the run after it is bit for bit the
    run without it."""
    calls: list[tuple] = []
    monkeypatch.setattr(
        moving_layer, "compiled_step", _recording(calls, moving_layer.compiled_step)
    )
    loop, x0 = build(load_builtin("fig4"))
    precompile.compile_layer(loop, x0)
    assert len(calls) == 1
    warm_up = calls[0]
    after = _steps(loop, x0, 60)
    assert len(calls) == 61 and all(types == warm_up for types in calls[1:])
    fresh, x0 = build(load_builtin("fig4"))
    before = _steps(fresh, x0, 60)
    assert all(np.array_equal(a, b) for a, b in zip(after, before, strict=True))


def test_the_helper_runs_the_loop_but_never_the_layer(monkeypatch):
    """The helper's periods go through sensing, map, planner and plant (once holding an
    input, once not) without the safety layer's step."""

    def refused(*args):
        raise AssertionError("the helper called the layer's compiled step")

    monkeypatch.setattr(moving_layer, "compiled_step", refused)
    advanced: list[object] = []
    from safetrack.simulator import LoopRun

    original = LoopRun.step

    def step(self, target=None):
        advanced.append(self.observation.t)
        return original(self, target)

    monkeypatch.setattr(LoopRun, "step", step)
    precompile.run_helper(load_builtin("fig4"))
    assert advanced == [0.0, 0.01]


def test_the_helper_is_started_only_for_a_cold_cache(monkeypatch):
    scenario = load_builtin("fig4")
    monkeypatch.setenv(precompile.SWITCH, "0")
    assert precompile.start_helper(scenario) is None
    monkeypatch.setenv(precompile.SWITCH, "1")
    monkeypatch.setattr(precompile, "kernels_cached", lambda: True)
    assert precompile.start_helper(scenario) is None
    monkeypatch.setattr(precompile, "kernels_cached", lambda: False)
    helper = precompile.start_helper(scenario)
    assert helper is not None
    precompile.finish_helper(helper)
    assert helper.returncode == 0


def test_kernels_cached_reads_numba_s_index():
    """After a run (the kernels compiled and cached), the cache counts as warm."""
    loop, x0 = build(load_builtin("fig4"))
    _steps(loop, x0, 2)
    assert precompile.kernels_cached()
    assert precompile._index_path(object()) is None


@pytest.mark.parametrize("scenario", ["fig4", "fig3"])
def test_the_helper_process_ends_cleanly(scenario):
    data = load_builtin(scenario).model_dump(
        mode="json", exclude={"base_dir", "source"}, exclude_none=True
    )
    request = json.dumps({"scenario": data, "base_dir": "."})
    done = subprocess.run(
        [sys.executable, "-m", "safetrack.precompile"],
        input=request.encode(),
        capture_output=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr.decode()[-2000:]
