"""The moving governor's compiled pieces (safetrack.safety.moving_step) against a numpy
transcription of the layer's Python step before it was compiled (session 12's moving.py),
on random inputs: equal bit for bit (NaN where NaN), with and without the robust tube."""

import math

import numpy as np
import pytest

from safetrack.config import build, load_builtin, parse_scenario
from safetrack.governor.moving import path_carrot
from safetrack.safety import moving_step as ms
from safetrack.simulator import LoopRun

EPS = float(np.finfo(float).eps)


def _rounding(scale):
    return 256.0 * EPS * max(1.0, scale)


def _layer(disturbance: float):
    data = load_builtin("fig4").plain_data()
    data["robot"]["disturbance"] = disturbance
    run = LoopRun(*build(parse_scenario(data)))
    run.reset()
    return run.layer


def _numpy_terms(layer, x, g, w, path, arc, reach):
    """Session 12's MovingGovernorRun.step from e to v_robot, in numpy."""
    ctx, m1, p, tube = layer.context, layer.m1, layer.params, layer.tube
    e = x - layer.X @ g - layer.Xv @ w
    V = float(e @ layer.bounds.P @ e)
    root_v = math.sqrt(max(V, 0.0))
    r = layer.bounds.position * root_v
    spread = layer.bounds.velocity * root_v
    kick = layer.bounds.planar_input * root_v
    tube_margin = math.nan
    if tube is not None:
        position_error = float(np.linalg.norm(ctx.maps.position @ e))
        c = layer._constants
        tube_margin = reach[0] + c[ms.POINT_ERROR] + c[ms.MISSED] - position_error
        free_r, free_v, free_u = layer._free.bounds(e, root_v)
        r = min(reach[0], free_r + tube.offset_position + tube.position)
        spread = min(reach[1], free_v + tube.offset_velocity + tube.velocity)
        kick = min(reach[2], free_u + tube.offset_input + tube.input)
        reach = (r, spread, kick)
    Ke = layer.K @ e
    wp = np.ascontiguousarray(w[:m1])
    speed_now = math.sqrt(float(wp @ wp))
    carrot, remaining = path_carrot(path, arc, g, p.lookahead + p.lookahead_time * speed_now, m1)
    faced = carrot
    if layer._face_travel and remaining >= 1.0:
        way = carrot[:m1] - g[:m1]
        if float(way @ way) >= 1e-6:
            aim = math.atan2(float(way[1]), float(way[0]))
            faced = carrot.copy()
            faced[m1] = g[m1] + math.remainder(aim - g[m1], 2.0 * math.pi)
    k = p.free_gain
    a_free = k * k * (faced[m1:] - g[m1:]) - 2.0 * k * w[m1:]
    limit = ctx.input_limit
    if math.isfinite(limit):
        room = np.maximum(limit - np.abs(Ke[m1:]), 0.0)
        a_free = np.clip(a_free, -room, room)
    budget = layer.accel - math.sqrt(float(Ke[:m1] @ Ke[:m1]))
    if math.isfinite(layer._box):
        budget = min(budget, layer._box - float(np.max(np.abs(Ke[:m1]))))
    budget *= 1.0 - 1e-9
    brake_ok = kick + layer.decel <= layer.accel
    if math.isfinite(layer._box):
        rows = layer.bounds.input * root_v
        if tube is not None:
            rows = rows + tube.input + tube.offset_input
        rows[:m1] += layer.decel
        brake_ok = brake_ok and bool(np.all(rows <= layer._box))
    speed_cap = (layer.speed - spread - layer._lag_speed) * (1.0 - 1e-9)
    v_robot = ctx.maps.velocity @ x
    values = (V, r, spread, kick, tube_margin, Ke, carrot, remaining, a_free, budget)
    return (*values, brake_ok, speed_cap, speed_now, v_robot), reach


def _random_inputs(rng, layer):
    n = layer.X.shape[0]
    g = rng.normal(0.0, 5.0, 3)
    w = rng.normal(0.0, 1.0, 3) * rng.choice([0.0, 1.0])
    x = layer.X @ g + layer.Xv @ w + rng.normal(0.0, 0.05, n) * rng.choice([0.0, 1.0, 10.0])
    path = np.cumsum(rng.normal(0.0, 1.0, (rng.integers(1, 6), 3)), axis=0) + g
    path = np.ascontiguousarray(path)
    arc = (
        np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path[:, :2], axis=0).T))])
        if len(path) > 1
        else np.zeros(1)
    )
    return x, g, w, path, arc


@pytest.mark.parametrize("disturbance", [0.0, 0.2])
def test_step_terms_are_the_numpy_step_bit_for_bit(disturbance):
    layer = _layer(disturbance)
    assert (layer.tube is not None) == (disturbance > 0)
    rng = np.random.default_rng(3)
    m = layer._matrices
    reach = (math.inf, math.inf, math.inf)
    for _ in range(300):
        x, g, w, path, arc = _random_inputs(rng, layer)
        expected, reach_expected = _numpy_terms(layer, x, g, w, path, arc, reach)
        reach_array = np.array(reach)
        got = ms.step_terms(
            layer._constants, *m[:4], *m[5:], *layer._free_arrays, reach_array, g, w, x, path, arc
        )
        for a, b in zip(got, expected, strict=True):
            np.testing.assert_array_equal(a, b)
        assert tuple(reach_array) == tuple(reach_expected)
        reach = reach_expected


def test_the_finish_and_the_headings_remainder_are_the_numpy_step_bit_for_bit():
    layer = _layer(0.0)
    rng = np.random.default_rng(4)
    c, m, m1 = layer._constants, layer._matrices, layer.m1
    for _ in range(300):
        x, g, w, _, _ = _random_inputs(rng, layer)
        a = rng.normal(0.0, 2.0, m1)
        a_free = rng.normal(0.0, 2.0, 1)
        Ke = rng.normal(0.0, 1.0, 3)
        u, sent, g_next, w_next, input_margin, speed_margin, g_scale = ms.step_finish(
            c, m[4], m[7], g, w, a, a_free, Ke, x
        )
        a_full = np.concatenate([a, a_free])
        u_old = Ke + layer.Fa @ a_full
        dt = layer.context.dt
        sent_old = u_old.copy()
        sent_old[:m1] *= layer._send_scale
        planar = math.sqrt(float(sent_old[:m1] @ sent_old[:m1]))
        margin_old = min(
            layer._sent_accel - planar, layer.context.input_limit - float(np.max(np.abs(sent_old)))
        )
        v = layer.context.maps.velocity @ x
        np.testing.assert_array_equal(u, u_old)
        np.testing.assert_array_equal(sent, sent_old)
        np.testing.assert_array_equal(g_next, g + dt * w + (0.5 * dt * dt) * a_full)
        np.testing.assert_array_equal(w_next, w + dt * a_full)
        assert input_margin == margin_old
        assert speed_margin == layer.context.speed_limit - math.sqrt(float(v @ v))
        assert g_scale == float(np.max(np.abs(g)))
        # The heading's remainder: CPython's, exactly.
        angle, turn = rng.normal(0.0, 50.0), 2.0 * math.pi
        assert ms.ieee_remainder(angle, turn) == math.remainder(angle, turn)


def test_the_search_helpers_are_the_numpy_step_bit_for_bit():
    rng = np.random.default_rng(5)
    for _ in range(500):
        scale = 10.0 ** rng.integers(0, 7)
        gp = rng.normal(0.0, scale, 2)
        carrot = np.concatenate(
            [gp + rng.normal(0.0, 1.0, 2) * rng.choice([0.0, 1e-14, 1.0]), [0.3]]
        )
        remaining, cap, decel = rng.uniform(0, 5), rng.uniform(0.1, 2), rng.uniform(1, 4)
        unit, wanted = ms.search_direction(carrot, gp, remaining, cap, decel)
        heading = carrot[:2] - gp
        distance = math.sqrt(float(heading @ heading))
        assert wanted == min(cap * (1.0 - 1e-6), math.sqrt(2.0 * decel * max(remaining, 0.0)))
        big = max(float(np.max(np.abs(gp))), float(np.max(np.abs(carrot[:2]))))
        old_unit = heading / distance if distance > max(1e-12, _rounding(big)) else np.zeros(2)
        np.testing.assert_array_equal(unit, old_unit)
        # The clearance's gradient from central differences.
        probes = np.repeat(gp[None, :], 4, axis=0)
        for i in range(2):
            probes[2 * i, i] += 0.01
            probes[2 * i + 1, i] -= 0.01
        np.testing.assert_array_equal(ms.gradient_probes(gp, 0.01), probes)
        d = rng.normal(1.0, 1e-3, 4) * rng.choice([0.0, 1.0])
        grad = (d[0::2] - d[1::2]) / 0.02
        norm = math.sqrt(float(grad @ grad))
        flat = max(1e-9, _rounding(float(np.max(np.abs(gp)))) / 0.01)
        np.testing.assert_array_equal(
            ms.unit_gradient(d, gp, 0.01), grad / norm if norm > flat else np.zeros(2)
        )
