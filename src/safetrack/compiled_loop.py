"""Control periods in one compiled call: the simulator's loop for its common case.

A shield (the Gymnasium env, :meth:`safetrack.simulator.LoopRun.step_toward`) holds the agent's
target for several control periods, and a run (:meth:`~safetrack.simulator.LoopRun.run`)
follows its planner's path between plans. In the common case — the omni robot under the moving
governor's one-call step, a static world (shapes or a raster), a full-circle lidar without
noise scanning it every period, a fixed reference or the grid planner, nothing delayed,
lagged, pushed or mis-localised — each period is the same compiled kernels with Python in
between: the layer's step (:func:`~safetrack.safety.moving_step.compiled_step`), the plant's
RK4 period (:func:`~safetrack.plant.omni.omni_period`), the true distance of its sub-steps and
the next scan's ray cast (the world's own kernels), and the map's hits when a planner maps the
scans. :func:`periods_to_target` runs those periods in one call, with the same kernels on the
same inputs in the same order, and returns each period's record for the simulator to keep
(``LoopRun._periods_compiled``; the Python loop stays the reference, and tests check the two
against each other bit for bit). The simulator's bookkeeping that needs no Python (the goal
test, the status, the clearance's reuse of the last point checked, at-fault contacts, the
collision stop, the divergence test, the planner's stuck anchor) is written here beside them;
the invariants and the record are kept in Python from the values returned.

The only arithmetic written here rather than called is exact for the matrices it is given:
the output y = Cx and the velocity Pᵥx, both selections (each row one 1, the rest 0: a sum of
one entry and zeros), and the one-segment path's arc length, numpy's sum of squares in its order
(:func:`~safetrack.governor.path_arc_lengths`). The goal test sums |y − goal|² in index order.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from safetrack.mapping.occupancy import _mark_hits
from safetrack.planner.grid_planner import (
    STEADY_ANCHOR,
    STEADY_ANCHOR_TIME,
    STEADY_LAST_PLAN,
    STEADY_PROGRESS,
    STEADY_REPLAN_PERIOD,
    STEADY_TIME,
)
from safetrack.plant.omni import omni_period
from safetrack.safety.moving_step import TRACKING, compiled_step
from safetrack.world import _raster_signed_distance, _signed_distance_kernel
from safetrack.world.raycast import cast_grid, cast_shapes

#: How a call of :func:`periods_to_target` ended: the periods asked for were run, the goal was
#: reached or the last sample passed without it (the run is over either way), a collision
#: stopped the run, or the plant state diverged.
RAN, REACHED, TIMED_OUT, COLLIDED, DIVERGED = 0, 1, 2, 3, 4
#: The record's values a period (``MovingGovernorRun.record_of``'s, in its order).
N_VALUES = 8


@numba.njit(cache=True)
def _selected(matrix: np.ndarray, x: np.ndarray) -> np.ndarray:
    """matrix @ x for a selection matrix (each row one 1): exactly the selected entries."""
    out = np.zeros(matrix.shape[0])
    for i in range(matrix.shape[0]):
        total = 0.0
        for j in range(matrix.shape[1]):
            total += matrix[i, j] * x[j]
        out[i] = total
    return out


@numba.njit(cache=True)
def _squared_gap(a: np.ndarray, b: np.ndarray, n: int) -> float:
    """Σ (a_i − b_i)² over the first n entries, in index order."""
    total = 0.0
    for i in range(n):
        d = a[i] - b[i]
        total += d * d
    return total


@numba.njit(cache=True)
def _finite_square(x: np.ndarray) -> bool:
    """Whether Σ xᵢ² is finite (the simulator's divergence test)."""
    total = 0.0
    for v in x:
        total += v * v
    return math.isfinite(total)


@numba.njit(cache=True)
def _true_distance(points: np.ndarray, shapes: tuple, raster: tuple) -> np.ndarray:
    """The world's signed distance at ``points`` (C-contiguous (k, 2)): a raster's
    (``RasterWorld.signed_distance``) when ``raster`` has cells, else the shapes'
    (``World.signed_distance``)."""
    occupied, center_distance, _tiles, x0, y0, res = raster
    if occupied.shape[0] > 0:
        return _raster_signed_distance(points, occupied, center_distance, x0, y0, res)
    centers, radii, edges, owner, n_polygons = shapes
    return _signed_distance_kernel(points, centers, radii, edges, owner, n_polygons)


@numba.njit(cache=True)
def _cast(ox: float, oy: float, beams: tuple, shapes: tuple, raster: tuple) -> np.ndarray:
    """The world's ranges of the lidar's beams from (ox, oy) (``World.raycast`` or
    ``RasterWorld.raycast``, as for ``_true_distance``)."""
    angle_min, angle_step, n_beams, max_range, _full, cosines, sines = beams
    occupied, _center_distance, tiles, x0, y0, res = raster
    if occupied.shape[0] > 0:
        nx, ny = occupied.shape
        return cast_grid(
            ox,
            oy,
            angle_min,
            angle_step,
            n_beams,
            max_range,
            tiles,
            nx,
            ny,
            x0,
            y0,
            res,
            cosines,
            sines,
        )
    centers, radii, edges, _owner, _n = shapes
    return cast_shapes(
        ox, oy, angle_min, angle_step, n_beams, max_range, centers, radii, edges, cosines, sines
    )


@numba.njit(cache=True)
def periods_to_target(
    layer_arguments: tuple,
    layer_g: np.ndarray,
    layer_w: np.ndarray,
    recent: np.ndarray,
    counters: np.ndarray,
    cert_points: np.ndarray,
    cert_lengths: np.ndarray,
    cert_dhat: np.ndarray,
    polygons: tuple,
    angles: np.ndarray,
    directions: np.ndarray,
    valid: np.ndarray,
    scan_constants: np.ndarray,
    beams: tuple,
    shapes: tuple,
    raster: tuple,
    plant: tuple,
    output_map: np.ndarray,
    velocity_map: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    ranges: np.ndarray,
    k0: int,
    periods: int,
    run: np.ndarray,
    goal: np.ndarray,
    path: np.ndarray,
    arc: np.ndarray,
    follow_target: bool,
    target: np.ndarray,
    hits: tuple,
    steady: np.ndarray,
    known: np.ndarray,
    statuses: np.ndarray,
) -> tuple:
    """Up to ``periods`` control periods from sample ``k0`` (state ``x``, set point ``g``, the
    scan ``ranges`` taken there), the loop of ``LoopRun.step`` and ``_observe`` for the case of
    the module doc: toward ``target`` (``follow_target``: the layer sees the path from g to it,
    as ``step(target)``) or along ``path`` (its arc lengths ``arc``), and with a map, its hits
    marked at every scan (``hits`` = ((state, cos, sin), (origin, resolution, hit offset,
    misses, last hit)) of ``OccupancyGrid.hits_kernel_arguments``; empty arrays: no map).

    ``layer_arguments``: the layer's fixed arguments; ``layer_g`` … ``cert_dhat`` its state
    (``recent`` and ``counters`` updated in place); ``beams`` = (angle_min, angle step, count,
    range β, full circle, cos, sin); ``shapes`` = (circle centres, radii, edges, edge owners,
    polygon count) of a ``World``, or ``raster`` = (occupied cells, their centres' distance,
    the cast's tiles, x₀, y₀, resolution) of a ``RasterWorld`` (the other one empty);
    ``plant`` = (parameters, K, F, C, h, sub-steps, decay) of ``omni_period``; ``run`` = (dt,
    last sample, tolerance², footprint radius, stop on collision, at-fault speed, constrained
    outputs m₁); ``steady``: the planner's ``GridPlannerRun.steady_state`` (its anchor updated
    here; a sample whose scan marks new cells, whose plan is due or whose stuck clock has run
    out ends the call for the planner to go on in Python), or empty (no planner); ``known`` =
    (x, y, d, 1) the last point checked and its true distance (0 in the last entry: none),
    updated; ``statuses`` = (tracking, holding, goal reached, blocked).

    Returns (periods run, how it ended, t, x, y, g at the sample, the set point (ḡ), true
    clearance, status, the record's values (``MovingGovernorRun.record_of``'s), an at-fault
    contact per period, the scans cast after each period (rows), the next x and g,
    the layer's g, w, committed chain, fallbacks and last held input, and the cells the last
    scan occupied anew)."""
    dt, last_sample, tol2, footprint = run[0], int(run[1]), run[2], run[3]
    stop_on_collision, at_fault_speed, m1 = run[4] > 0.0, run[5], int(run[6])
    n_beams, max_range, full_circle = beams[2], beams[3], beams[4]
    params, K, F, C, h, substeps, decay = plant
    (state, map_cos, map_sin), (map_origin, map_res, hit_offset, misses, last_hit) = hits
    mapping = state.shape[0] > 0
    planning = steady.shape[0] > 0
    blocked = planning and steady[STEADY_ANCHOR + m1 + 1] > 0.0
    nx, m = x.shape[0], g.shape[0]
    times = np.empty(periods)
    xs, ys, g_at = np.empty((periods, nx)), np.empty((periods, m)), np.empty((periods, m))
    g_bars = np.empty((periods, m))
    clearances = np.empty(periods)
    status_codes = np.empty(periods, dtype=np.int8)
    values = np.empty((periods, N_VALUES))
    at_fault = np.zeros(periods, dtype=np.bool_)
    scans = np.empty((periods, n_beams))
    new_cells = np.zeros((0, 2), dtype=np.int64)
    fallbacks = 0
    ended = RAN
    done = 0
    sent = np.zeros(0)
    y = _selected(output_map, x)
    origin = y[:2].copy()
    for i in range(periods):
        k = k0 + i
        t = k * dt
        at_goal = _squared_gap(y, goal, m) <= tol2 and _squared_gap(g, goal, m) <= tol2
        if follow_target:
            path[0, :] = g
            path[1, :] = target
            arc[1] = math.sqrt(_squared_gap(path[1], path[0], m1))
        (
            code,
            fell_back,
            slack,
            dhat0,
            V,
            r_clear,
            speed_now,
            sent,
            g_next_layer,
            w_next,
            input_margin,
            speed_margin,
            decrease,
            cert_points,
            cert_lengths,
            cert_dhat,
        ) = compiled_step(
            *layer_arguments,
            layer_g,
            layer_w,
            x,
            path,
            arc,
            recent,
            counters,
            cert_points,
            cert_lengths,
            cert_dhat,
            polygons,
            origin,
            angles,
            directions,
            ranges,
            valid,
            max_range,
            full_circle,
            scan_constants,
        )
        setpoint = layer_g.copy()
        layer_g, layer_w = g_next_layer, w_next
        fallbacks += fell_back
        values[i, 0], values[i, 1], values[i, 2], values[i, 3] = slack, dhat0, V, r_clear
        values[i, 4], values[i, 5], values[i, 6], values[i, 7] = (
            speed_now,
            input_margin,
            speed_margin,
            decrease,
        )
        status = statuses[2] if at_goal else statuses[0] if code == TRACKING else statuses[1]
        if status == statuses[1] and blocked:
            status = statuses[3]
        last = at_goal or k == last_sample
        x_next, g_next = x, setpoint
        if last:
            point = y[:m1].copy().reshape(1, m1)
            d = _true_distance(point, shapes, raster)
            least = d[0]
            known[0], known[1], known[2], known[3] = point[0, 0], point[0, 1], d[0], 1.0
            moved = 0.0
        else:
            x_next, g_next, outputs = omni_period(
                params, x, setpoint, setpoint, K, F, C, h, substeps, decay, True, sent
            )
            subs = np.empty((outputs.shape[0] + 1, m1))
            subs[0, :] = y[:m1]
            subs[1:, :] = outputs[:, :m1]
            if known[3] > 0.0 and known[0] == subs[0, 0] and known[1] == subs[0, 1]:
                d = _true_distance(np.ascontiguousarray(subs[1:]), shapes, raster)
                least = d.min()
                if known[2] < least:  # (Python's min(least, known): the first unless less)
                    least = known[2]
            else:
                d = _true_distance(subs, shapes, raster)
                least = d.min()
            known[0], known[1], known[2], known[3] = subs[-1, 0], subs[-1, 1], d[-1], 1.0
            moved = 0.0
            if least - footprint < 0.0:
                rows = outputs.shape[0]
                previous = 0.0
                for j in range(rows):
                    now = dt * (j + 1) / rows
                    step = math.hypot(subs[j + 1, 0] - subs[j, 0], subs[j + 1, 1] - subs[j, 1])
                    speed = step / ((t + now) - (t + previous))
                    moved = speed if j == 0 or speed > moved else moved
                    previous = now
        clearance = least - footprint
        times[i] = t
        xs[i], ys[i], g_at[i], g_bars[i] = x, y, g, setpoint
        clearances[i], status_codes[i] = clearance, status
        if clearance < 0.0:
            v = _selected(velocity_map, x)
            true_speed = math.sqrt(v[0] * v[0] + v[1] * v[1])
            speed = true_speed if true_speed > moved else moved
            at_fault[i] = speed > at_fault_speed
        done = i + 1
        if last:
            ended = REACHED if at_goal else TIMED_OUT
            break
        x, g = x_next, g_next
        if stop_on_collision and clearance < 0.0:
            ended = COLLIDED
            break
        if not _finite_square(x):
            ended = DIVERGED
            break
        # The next sample's observation: its scan (and the map's hits).
        t_next = (k + 1) * dt
        y = _selected(output_map, x)
        origin = y[:2].copy()
        ranges = _cast(origin[0], origin[1], beams, shapes, raster)
        scans[i] = ranges
        if mapping:
            new_cells = _mark_hits(
                state,
                origin,
                map_cos,
                map_sin,
                ranges,
                valid,
                map_origin,
                map_res,
                hit_offset,
                misses,
                last_hit,
                t_next,
            )
        if i + 1 == periods or new_cells.shape[0] > 0:
            break  # (the rest of this sample's update is the planner's, in Python)
        if planning:
            # GridPlannerRun._stuck, up to where it would need Python.
            point = steady[STEADY_ANCHOR : STEADY_ANCHOR + m1]
            anchored = steady[STEADY_ANCHOR + m1] > 0.0
            gap = math.sqrt(_squared_gap(g, point, m1)) if anchored else 0.0
            stuck_time = steady[STEADY_TIME]
            if not anchored or gap > steady[STEADY_PROGRESS]:
                anchor_now = True
            elif stuck_time <= 0.0 or t_next - steady[STEADY_ANCHOR_TIME] < stuck_time:
                anchor_now = False
            else:
                break  # the stuck clock has run out
            if t_next - steady[STEADY_LAST_PLAN] >= steady[STEADY_REPLAN_PERIOD] - 1e-9:
                break  # a plan is due
            if anchor_now:
                steady[STEADY_ANCHOR_TIME] = t_next
                point[:] = g[:m1]
                steady[STEADY_ANCHOR + m1] = 1.0
    return (
        done,
        ended,
        times[:done],
        xs[:done],
        ys[:done],
        g_at[:done],
        g_bars[:done],
        clearances[:done],
        status_codes[:done],
        values[:done],
        at_fault[:done],
        scans[:done] if ended == RAN else scans[: max(done - 1, 0)],
        x,
        g,
        layer_g,
        layer_w,
        cert_points,
        cert_lengths,
        cert_dhat,
        fallbacks,
        sent,
        new_cells,
    )
