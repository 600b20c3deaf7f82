"""Compiling a run's kernels on two cores the first time (numba's cache empty).

numba compiles each kernel the first time it is called, one after another, on one core: a
fresh install's first ``safetrack run`` spent ~40 s compiling, half of it the moving governor's
one compiled step. Here the run's own process compiles its safety layer first (one call of a
fresh layer on the start, with nothing in sight: the argument types of a real step; done as
soon as the loop is built, before the start checks that need the world's and the sensor's
kernels), while a second process compiles the rest into the same cache (those checks' kernels
first, as its own build checks the start, then sensing, map, planner, plant, clearance: a few
periods of the same scenario whose layer only says "go to g"). When the run then starts, its
kernels load from the cache. Nothing here changes a result: the warm-up's layer and run
are thrown away, and a kernel the helper did not reach compiles where it is first called, as
before. Set ``SAFETRACK_COMPILE_AHEAD=0`` to turn it off.

The cold check looks at planar kernels (a 3-D run after planar ones starts no helper).

numba saves a kernel to its cache by reading the kernel's index, adding an entry and writing
it back, without a lock. Two processes saving two signatures of one kernel at the same moment
could both name the same data file, and the index would then name one signature's code for
the other's. While a helper runs, both processes therefore take a lock round each save
(:func:`locked_cache_saves`; where ``fcntl`` is missing, no helper starts).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

#: The environment switch (``0`` turns the parallel compile off).
SWITCH = "SAFETRACK_COMPILE_AHEAD"
#: Periods the helper runs: the first plan, a held input and none.
HELPER_PERIODS = 2
#: The lock both processes take round a cache save (one for the machine: saves are short).
LOCK_FILE = Path(tempfile.gettempdir()) / "safetrack-numba-cache.lock"
#: The lock a helper holds while it compiles the compiled loop in the background: one at a
#: time (the runs started meanwhile start none of their own).
LOOP_LOCK_FILE = Path(tempfile.gettempdir()) / "safetrack-compiled-loop.lock"


def kernels_cached() -> bool:
    """Whether numba's cache holds an index for each of the kernels nearly every 2-D run
    calls (sensing, planner, plant, the moving governor's step): a warm install."""
    from safetrack.planner.astar import astar_grid
    from safetrack.plant.omni import omni_period
    from safetrack.safety.moving_step import compiled_step
    from safetrack.world.raycast import cast_shapes

    for kernel in (cast_shapes, astar_grid, omni_period, compiled_step):
        index = _index_path(kernel)
        if index is None or not index.exists():
            return False
    return True


def _index_path(kernel: Any) -> Path | None:
    """Where numba keeps a cached kernel's index (None when the kernel is not cached or numba
    no longer says)."""
    cache_file = getattr(getattr(kernel, "_cache", None), "_cache_file", None)
    index = getattr(cache_file, "_index_path", None)
    return None if index is None else Path(index)


def _can_help() -> bool:
    """Whether a second process can compile anything alongside: numba compiles (its JIT on),
    the environment allows it, and this process may run on two cores."""
    import numba

    if os.environ.get(SWITCH, "1") == "0" or numba.config.DISABLE_JIT:
        return False
    try:
        import fcntl  # noqa: F401  (the saves' lock)
    except ImportError:
        return False
    affinity = getattr(os, "sched_getaffinity", None)
    cores = len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)
    return cores >= 2


def loop_kernel_cached() -> bool:
    """Whether numba's cache holds the compiled loop of periods
    (:func:`safetrack.compiled_loop.periods_to_target`), or this process has it."""
    import numba

    from safetrack.compiled_loop import periods_to_target

    if numba.config.DISABLE_JIT:
        return False  # (pure Python: the stepped loop is the one to run)
    if periods_to_target.signatures:
        return True
    # (numba's own reading of its index: empty when missing, of another version or stale —
    # a source changed since — so that a run never stalls on a compile it was told was done)
    cache_file = getattr(getattr(periods_to_target, "_cache", None), "_cache_file", None)
    load = getattr(cache_file, "_load_index", None)
    try:
        return bool(load()) if load is not None else False
    except Exception:  # (an unreadable index: numba would compile)
        return False


def start_helper(scenario: Any, method: str | None = None) -> subprocess.Popen[bytes] | None:
    """When the cache is cold (and ``SAFETRACK_COMPILE_AHEAD`` is not 0, numba compiles and
    two cores are there), a second process that compiles the scenario's kernels other than its
    safety layer's, then (in the background: :func:`finish_helper` does not wait for it) the
    compiled loop of periods the runs after this one use; with only that loop missing, a
    helper for the loop alone. None otherwise."""
    if not _can_help():
        return None
    mode = "loop" if kernels_cached() else "all"
    if mode == "loop" and (
        not _may_use_the_loop(scenario, method) or loop_kernel_cached() or _loop_being_compiled()
    ):
        return None
    data = scenario.plain_data()
    request = {
        "scenario": data,
        "base_dir": str(scenario.base_dir or Path.cwd()),
        "mode": mode,
        "method": method,
    }
    try:
        helper = subprocess.Popen(
            [sys.executable, "-m", "safetrack.precompile"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        helper.safetrack_mode = mode  # type: ignore[attr-defined]
    except OSError as exc:
        log.debug("no compile helper: %s", exc)
        return None
    try:
        assert helper.stdin is not None
        helper.stdin.write(json.dumps(request).encode())
        helper.stdin.close()
    except BaseException as exc:
        stop_helper(helper)
        if isinstance(exc, OSError):
            log.debug("the compile helper could not be told its scenario: %s", exc)
            return None
        raise
    if mode == "all":
        log.info("numba's cache is cold: compiling on two cores")
    return helper


def _may_use_the_loop(scenario: Any, method: str | None) -> bool:
    """Whether a run of ``scenario`` (under ``method``, else its own) can be the compiled
    loop's case at all: the moving governor on the omni robot (the rest is decided when the
    loop is built)."""
    return (method or scenario.safety.method) == "moving-governor" and (
        scenario.robot.model == "omni"
    )


def _loop_being_compiled() -> bool:
    """Whether a helper holds :data:`LOOP_LOCK_FILE` (compiling the loop now)."""
    with _loop_lock() as held:
        return not held


@contextlib.contextmanager
def _loop_lock() -> Iterator[bool]:
    """Inside: whether this process got :data:`LOOP_LOCK_FILE` (not waiting for it)."""
    import fcntl

    try:
        handle = open(LOOP_LOCK_FILE, "a")  # noqa: SIM115  (closed below)
    except OSError:  # (another user's file, a read-only /tmp: as if someone held it)
        yield False
        return
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def finish_helper(helper: subprocess.Popen[bytes] | None) -> None:
    """After a run that ended well: wait for the helper to finish compiling the run's kernels
    (what it caches is the next run's), not for the compiled loop it goes on with (its own
    cache, for later runs); an interrupt while waiting stops it."""
    if helper is None:
        return
    try:
        if getattr(helper, "safetrack_mode", "all") == "all" and helper.stdout is not None:
            helper.stdout.readline()  # (its first phase's end, or its exit)
    except BaseException:
        stop_helper(helper)
        raise


def stop_helper(helper: subprocess.Popen[bytes] | None) -> None:
    """After an error or an interrupt: stop the helper at once (nothing waits for it)."""
    if helper is None or helper.poll() is not None:
        return
    helper.kill()
    helper.wait()


@contextlib.contextmanager
def locked_cache_saves() -> Iterator[None]:
    """Inside: every numba cache save of this process holds :data:`LOCK_FILE` (an exclusive
    ``flock``) from reading the kernel's index to writing its code, so that a helper's saves
    and the run's never interleave. numba's own save is restored on leaving."""
    import fcntl

    from numba.core import caching

    original = caching.IndexDataCacheFile.save

    def save(self: Any, key: Any, data: Any) -> None:
        with open(LOCK_FILE, "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                original(self, key, data)
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    caching.IndexDataCacheFile.save = save  # type: ignore[method-assign]
    try:
        yield
    finally:
        caching.IndexDataCacheFile.save = original  # type: ignore[method-assign]


def compile_layer(loop: Any, x0: np.ndarray) -> bool:
    """Compile the loop's safety layer for this run: one step of a fresh layer (thrown away)
    at the start, with the path straight to the goal and, for a lidar or a 3-D range sensor, a
    scan that sees nothing — the types of a real step's arguments. Whether the step ran; a
    failure only leaves the compile to the run (an interrupt is passed on)."""
    from safetrack.simulator import _caused_by_interrupt

    try:
        layer = loop.safety.begin(loop.layer_context())
        layer.step(start_observation(loop, x0))
    except Exception as exc:  # (the run itself will report a real problem)
        if _caused_by_interrupt(exc):
            raise KeyboardInterrupt from exc
        log.debug("the layer's warm-up step failed: %s", exc)
        return False
    return True


def start_observation(loop: Any, x0: np.ndarray) -> Any:
    """What a layer would see at the start of a run with nothing in sight."""
    from safetrack.safety.base import Observation

    initial = getattr(loop.plant, "initial_state", None)
    state = np.array(x0 if initial is None else initial(x0), dtype=float)
    x = loop.plant.model_state(state)
    y = loop.design.system.C @ x
    goal = np.asarray(loop.reference.goal, dtype=float)
    from safetrack.sensor.range3d import RangeSensor3D, scan3d

    scan = None
    position = y[: loop.n_constrained]
    lidar = getattr(loop.sensor, "lidar", None)
    if lidar is not None:
        from safetrack.sensor.lidar import scan as cast_scan

        scan = cast_scan(_NothingInSight(), position, lidar)
    elif isinstance(loop.sensor, RangeSensor3D):
        scan = scan3d(_NothingInSight(), position, loop.sensor.params)
    heading = getattr(loop.plant, "heading", None)
    theta = None if heading is None else float(heading(state))
    path = np.vstack([y, goal])
    return Observation(0.0, 0, x, y, y.copy(), path, goal, scan, state, theta)


class _NothingInSight:
    """A world every beam misses (cast without a kernel), planar or 3-D."""

    def raycast(self, origin: np.ndarray, *beams: Any) -> np.ndarray:
        # (planar: angle_min, step, n, max_range; 3-D: the directions (n, 3), max_range)
        n = beams[2] if len(beams) == 4 else len(beams[0])
        return np.full(n, np.inf)


def run_helper(scenario: Any, periods: int = HELPER_PERIODS) -> list[np.ndarray | None]:
    """A few periods of ``scenario`` with a layer that only says "go to g" — once holding the
    regulator's input, once not (the plant integrates either) — so that every kernel of the
    loop but the layer's compiles into the cache. Returns the inputs it held (None: none)."""
    from safetrack.config import build
    from safetrack.regulator import output_regulator_input
    from safetrack.safety.base import SafetyCommand

    loop, x0 = build(scenario, method="unguarded")
    run = loop.begin(x0)
    run.reset()
    held: list[np.ndarray | None] = []

    def holding(k: int) -> Callable[[Any], SafetyCommand]:
        def step(observation: Any) -> SafetyCommand:
            g = np.asarray(observation.g, dtype=float)
            u = output_regulator_input(observation.x, g, loop.design) if k % 2 == 0 else None
            held.append(u)
            return SafetyCommand(g, setpoint=g, u_held=u)

        return step

    for k in range(periods):
        if run.done:
            break
        run.layer.step = holding(k)  # type: ignore[method-assign]
        run.step()
    return held


def compile_loop(scenario: Any, method: str | None = None) -> bool:
    """Compile the compiled loop of periods (:mod:`safetrack.compiled_loop`) for the scenario
    (under ``method``, else its own), if its runs use one: one period of a fresh run through
    it (thrown away). Whether it ran."""
    from safetrack.config import build

    loop, x0 = build(scenario, method=method)
    run = loop.begin(x0)
    run.reset()
    plan = run._compiled_periods_now(require_ready=False)
    if plan is None:
        return False
    run._periods_compiled(plan, None, 1)
    return True


def main() -> int:
    """The helper process: the scenario (JSON on stdin) compiled as :func:`run_helper` does,
    a line on stdout, then its compiled loop (:func:`compile_loop`) for later runs."""
    from safetrack.config import parse_scenario

    request = json.loads(sys.stdin.read())
    scenario = parse_scenario(request["scenario"], "precompile", request["base_dir"])
    with locked_cache_saves():
        if request.get("mode", "all") == "all":
            run_helper(scenario)
        print("compiled", flush=True)
        with _loop_lock() as held:
            if held:  # (else another helper is compiling it)
                compile_loop(scenario, request.get("method"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
