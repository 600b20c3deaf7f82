"""The moving governor's step in compiled pieces (:mod:`safetrack.safety.moving`).

Every run calls :func:`step_terms` (the error, its bounds, the carrot and the budgets) and
:func:`step_finish` (the input, the governor's advance and the margins); the omni robot in a
static world with a lidar runs the whole step — search and fallback included — as one call,
:func:`compiled_step`. The arithmetic is the Python layer's of session 12, operation for
operation (numba's ``np.dot`` calls the BLAS bundled with scipy, numpy's ``@`` numpy's own; on
this machine's CPU they agree on every small product tried), so the trajectories are the same
bit for bit (tests/governor/test_moving_step.py against a numpy transcription of that code,
tests/governor/test_moving_governor.py across the layer's modes). The layer's constants travel
in one array indexed by the names below (:class:`~safetrack.safety.moving.MovingGovernorRun`
builds it).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from safetrack.governor.moving import (
    advance,
    braking_acceleration,
    chain_slack,
    path_carrot,
    stopping_trajectory,
    tracking_acceleration,
)
from safetrack.regulator.design import _largest_rows
from safetrack.sensor.lidar import _polygons_distances_kernel, one_scan_polygons

# Indices into the constants array.
DT = 0
LOOKAHEAD = 1
LOOKAHEAD_TIME = 2
FREE_GAIN = 3
INPUT_LIMIT = 4
ACCEL = 5
DECEL = 6
SPEED = 7
BOX = 8
LAG_SPEED = 9
LAG_MARGIN = 10
POSITION_BOUND = 11
VELOCITY_BOUND = 12
KICK_BOUND = 13
TUBE = 14
TUBE_OFFSET_POSITION = 15
TUBE_POSITION = 16
TUBE_OFFSET_VELOCITY = 17
TUBE_VELOCITY = 18
TUBE_OFFSET_INPUT = 19
TUBE_INPUT = 20
POINT_ERROR = 21
MISSED = 22
TAIL_POSITION = 23
TAIL_VELOCITY = 24
TAIL_INPUT = 25
FACE_TRAVEL = 26
M1 = 27
COMFORT = 28
REPULSION = 29
KEEP = 30
PERIOD_SAMPLES = 31
SPACING = 32
STOPPING = 33
V_END_CAP = 34
SEND_SCALE = 35
SENT_ACCEL = 36
SPEED_LIMIT = 37
CREEP_REACH = 38
P_NORM = 39
N_CONSTANTS = 40

#: The governor keeps this fraction below its speed and acceleration limits, so that rounding
#: never meets them.
LIMIT_MARGIN = 1e-9
EPS = float(np.finfo(float).eps)
#: Rounding allowance in ulps of the coordinates (ε·max(1 m, |coordinate|, line length)) for
#: "the braking governor lies on its committed straight line": each period rounds the
#: governor's coordinates about once per addition (g + w·dt + a·dt²/2), the line's points once
#: or twice, so after N braking periods they differ by ~√N ulps, N at worst (roundings lined
#: up); 256 covers the ~70 periods of a braking run at the defaults (2 m/s, 3 m/s², 10 ms)
#: even then. An absolute tolerance fails at map coordinates (at 5·10⁶ m an ulp is 1 nm).
#: The deviation found is charged to the error radius, so the constant decides only whether
#: the stored certificate is kept, not whether it is sound.
ON_LINE_ULPS = 256.0
#: Below this governor speed [m/s] the layer reports holding, not tracking.
MOVING_SPEED = 0.01
#: A governor slower than this [m/s] that also covered less than half of it on average over the
#: last half second creeps at the edge of its certificate: it reports holding.
CREEP_SPEED = 0.1
#: The step's status codes (:class:`~safetrack.governor.Status` in the layer).
TRACKING, HOLDING = 0, 1


@numba.njit(cache=True, inline="always")
def rounding(scale: float) -> float:
    """The rounding allowance [m] for coordinates of magnitude ``scale`` [m]."""
    return ON_LINE_ULPS * EPS * max(1.0, scale)


@numba.njit(cache=True, inline="always")
def ieee_remainder(x: float, y: float) -> float:
    """``math.remainder(x, y)`` for finite x and y ≠ 0, CPython's exact algorithm (numba has no
    ``math.remainder``): x − n·y with n the integer nearest x/y, ties to even."""
    absx, absy = abs(x), abs(y)
    m = np.fmod(absx, absy)
    c = absy - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:
        r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
    return math.copysign(1.0, x) * r


@numba.njit(cache=True, inline="always")
def faced_carrot(
    carrot: np.ndarray, g: np.ndarray, remaining: float, m1: int, face_travel: bool
) -> np.ndarray:
    """A lidar with a partial field of view turns with the robot: the heading (the first free
    output) aims along the way to the carrot until the last metre (liveness only)."""
    if not face_travel or remaining < 1.0:
        return carrot
    way = carrot[:m1] - g[:m1]
    if np.dot(way, way) < 1e-6:
        return carrot
    aim = math.atan2(way[1], way[0])
    # The same angle, unwrapped to within π of the current heading.
    aim = g[m1] + ieee_remainder(aim - g[m1], 2.0 * math.pi)
    out = carrot.copy()
    out[m1] = aim
    return out


@numba.njit(cache=True, inline="always")
def free_acceleration(
    carrot: np.ndarray,
    g: np.ndarray,
    w: np.ndarray,
    Ke: np.ndarray,
    m1: int,
    k: float,
    limit: float,
) -> np.ndarray:
    """Outputs the obstacles do not constrain (the heading) follow the carrot, critically
    damped at gain k, inside the input limit."""
    a = k * k * (carrot[m1:] - g[m1:]) - 2.0 * k * w[m1:]
    if math.isfinite(limit):
        for i in range(a.shape[0]):
            room = max(limit - abs(Ke[m1 + i]), 0.0)
            # np.clip's order: the lower bound first, then the upper.
            a[i] = min(max(a[i], -room), room)
    return a


@numba.njit(cache=True, inline="always")
def step_terms(
    consts: np.ndarray,
    X: np.ndarray,
    Xv: np.ndarray,
    P: np.ndarray,
    K: np.ndarray,
    input_rows: np.ndarray,
    position_map: np.ndarray,
    velocity_map: np.ndarray,
    free_stack: np.ndarray,
    free_inputs: np.ndarray,
    free_stack_rest: np.ndarray,
    free_inputs_rest: np.ndarray,
    reach: np.ndarray,
    g: np.ndarray,
    w: np.ndarray,
    x: np.ndarray,
    path: np.ndarray,
    arc: np.ndarray,
) -> tuple:
    """The step's terms before the search: the error e = x − x_r and V = eᵀPe, the error
    bounds (r, spread, kick; under a disturbance the robust tube's, kept least in ``reach``,
    and the tube's margin), Ke, the carrot and the arc left, the free outputs' acceleration,
    the acceleration budget, whether braking later fits every limit, the speed cap, the
    governor's and the robot's speeds. (V, r, spread, kick, tube margin, Ke, carrot,
    remaining, a_free, budget, brake_ok, speed cap, speed now, v_robot)."""
    m1 = int(consts[M1])
    e = x - np.dot(X, g) - np.dot(Xv, w)
    V = np.dot(np.dot(e, P), e)
    root_v = math.sqrt(max(V, 0.0))
    r = consts[POSITION_BOUND] * root_v
    spread = consts[VELOCITY_BOUND] * root_v
    kick = consts[KICK_BOUND] * root_v
    tube = consts[TUBE] > 0.0
    tube_margin = math.nan
    if tube:
        # Every earlier bound still holds (it covered all later times): keep the least. The
        # true error differs from the seen one by the estimate's error: its free response.
        pe = np.dot(position_map, e)
        position_error = math.sqrt(np.dot(pe, pe))
        tube_margin = reach[0] + consts[POINT_ERROR] + consts[MISSED] - position_error
        pos, vel, inp = _largest_rows(
            free_stack, free_inputs, e, m1, free_stack_rest, free_inputs_rest
        )
        free_r = pos * 1.0 + consts[TAIL_POSITION] * root_v
        free_v = vel + consts[TAIL_VELOCITY] * root_v
        free_u = inp + consts[TAIL_INPUT] * root_v
        r = min(reach[0], free_r + consts[TUBE_OFFSET_POSITION] + consts[TUBE_POSITION])
        spread = min(reach[1], free_v + consts[TUBE_OFFSET_VELOCITY] + consts[TUBE_VELOCITY])
        kick = min(reach[2], free_u + consts[TUBE_OFFSET_INPUT] + consts[TUBE_INPUT])
        reach[0], reach[1], reach[2] = r, spread, kick
    Ke = np.dot(K, e)
    wp = w[:m1].copy()
    speed_now = math.sqrt(np.dot(wp, wp))
    carrot, remaining = path_carrot(
        path, arc, g, consts[LOOKAHEAD] + consts[LOOKAHEAD_TIME] * speed_now, m1
    )
    a_free = free_acceleration(
        faced_carrot(carrot, g, remaining, m1, consts[FACE_TRAVEL] > 0.0),
        g,
        w,
        Ke,
        m1,
        consts[FREE_GAIN],
        consts[INPUT_LIMIT],
    )
    accel, decel, box = consts[ACCEL], consts[DECEL], consts[BOX]
    Kp = Ke[:m1].copy()
    budget = accel - math.sqrt(np.dot(Kp, Kp))
    if math.isfinite(box):
        budget = min(budget, box - np.max(np.abs(Kp)))
    budget *= 1.0 - LIMIT_MARGIN  # so that rounding never meets the limit either
    # Braking later must fit the budget of every later period (V never grows).
    brake_ok = kick + decel <= accel
    if math.isfinite(box):
        # Each row's error part, plus braking on the planar rows, inside the box limit.
        rows = input_rows * root_v
        if tube:
            rows = rows + consts[TUBE_INPUT] + consts[TUBE_OFFSET_INPUT]
        rows[:m1] += decel
        brake_ok = brake_ok and bool(np.all(rows <= box))
    speed_cap = (consts[SPEED] - spread - consts[LAG_SPEED]) * (1.0 - LIMIT_MARGIN)
    v_robot = np.dot(velocity_map, x)
    return (
        V,
        r,
        spread,
        kick,
        tube_margin,
        Ke,
        carrot,
        remaining,
        a_free,
        budget,
        brake_ok,
        speed_cap,
        speed_now,
        v_robot,
    )


@numba.njit(cache=True, inline="always")
def step_finish(
    consts: np.ndarray,
    Fa: np.ndarray,
    velocity_map: np.ndarray,
    g: np.ndarray,
    w: np.ndarray,
    a: np.ndarray,
    a_free: np.ndarray,
    Ke: np.ndarray,
    x_true: np.ndarray,
) -> tuple:
    """The step's end: u = Ke + F_a·a (the moving equilibrium's input), the governor advanced,
    the input as sent (planar rows over the gain centre), the input and speed margins, and
    max|g| (for the rounding floor of V's decrease). (u, sent, g next, w next, input margin,
    speed margin, max|g|)."""
    m1 = int(consts[M1])
    a_full = np.concatenate((a, a_free))
    u = Ke + np.dot(Fa, a_full)
    g_next, w_next = advance(g, w, a_full, consts[DT])
    # The gain range is the planar (mass) gain: only the planar rows are divided by c.
    sent = u.copy()
    sent[:m1] *= consts[SEND_SCALE]
    planar = sent[:m1].copy()
    sent_planar = math.sqrt(np.dot(planar, planar))
    input_margin = min(consts[SENT_ACCEL] - sent_planar, consts[INPUT_LIMIT] - np.max(np.abs(sent)))
    v_true = np.dot(velocity_map, x_true)
    speed_margin = consts[SPEED_LIMIT] - math.sqrt(np.dot(v_true, v_true))
    return u, sent, g_next, w_next, input_margin, speed_margin, np.max(np.abs(g))


@numba.njit(cache=True, inline="always")
def search_direction(
    carrot: np.ndarray, gp: np.ndarray, remaining: float, speed_cap: float, decel: float
) -> tuple[np.ndarray, float]:
    """The unit direction toward the carrot (zero where the carrot is the governor's position
    to rounding) and the wanted speed: a little below the cap (so that rounding in w + a·dt
    never crosses it) and no faster than braking can stop within the arc left."""
    m1 = gp.shape[0]
    heading = carrot[:m1] - gp
    distance = math.sqrt(np.dot(heading, heading))
    wanted = min(speed_cap * (1.0 - 1e-6), math.sqrt(2.0 * decel * max(remaining, 0.0)))
    scale = max(np.max(np.abs(gp)), np.max(np.abs(carrot[:m1])))
    if distance > max(1e-12, rounding(scale)):
        return heading / distance, wanted
    return np.zeros(m1), wanted


@numba.njit(cache=True, inline="always")
def gradient_probes(gp: np.ndarray, step: float) -> np.ndarray:
    """The 2·m₁ points of central differences round gp (± step along each axis)."""
    m1 = gp.shape[0]
    probes = np.empty((2 * m1, m1))
    for i in range(2 * m1):
        probes[i] = gp
    for i in range(m1):
        probes[2 * i, i] += step
        probes[2 * i + 1, i] -= step
    return probes


@numba.njit(cache=True, inline="always")
def unit_gradient(d: np.ndarray, gp: np.ndarray, step: float) -> np.ndarray:
    """The gradient from the central differences ``d`` at :func:`gradient_probes`, unit length
    (zero where it is flat below what rounding d̂ at these coordinates can make of it)."""
    m1 = gp.shape[0]
    grad = np.empty(m1)
    for i in range(m1):
        grad[i] = (d[2 * i] - d[2 * i + 1]) / (2.0 * step)
    norm = math.sqrt(np.dot(grad, grad))
    flat = max(1e-9, rounding(np.max(np.abs(gp))) / step)
    if norm > flat:
        return grad / norm
    return np.zeros(m1)


@numba.njit(cache=True, inline="always")
def layer_status(
    heading_on: bool,
    w_next: np.ndarray,
    speed_now: float,
    oldest: np.ndarray,
    gp: np.ndarray,
    creep_reach: float,
) -> int:
    """Tracking means moving along the way: a governor that stands (or crawls below 1 cm/s),
    or creeps at the certificate's edge — slower than CREEP_SPEED now and, against ``oldest``
    (its position half a second ago; empty before that), on average — holds."""
    moving = np.dot(w_next, w_next) > MOVING_SPEED * MOVING_SPEED
    creeping = False
    if speed_now < CREEP_SPEED and oldest.shape[0] > 0:
        moved = gp - oldest
        creeping = np.dot(moved, moved) < creep_reach * creep_reach
    return TRACKING if heading_on and moving and not creeping else HOLDING


@numba.njit(cache=True, inline="always")
def lyapunov_decrease(
    counters: np.ndarray, V: float, g_scale: float, p_norm: float, tube_margin: float, tube: bool
) -> float:
    """V_k <= V_{k-1} up to rounding (relative 1e-9, absolute 1e-15, or the V of an error of
    the coordinates' rounding allowance where that is more: x and g each round at their own
    ulps, 1 nm at 5·10⁶ m); at the first sample V is compared with itself. Under a disturbance
    V may grow: what must hold then is that the position error is inside the bound the last
    sample gave for all later times (``tube_margin``). ``counters[1]`` keeps the last V."""
    previous = V if math.isnan(counters[1]) else counters[1]
    counters[1] = V
    if tube:
        return tube_margin
    allowance = rounding(g_scale)
    floor = max(1e-15, p_norm * (allowance * allowance))
    return previous * (1.0 + 1e-9) + floor - V


@numba.njit(cache=True, inline="always")
def oldest_position(recent: np.ndarray, counters: np.ndarray) -> np.ndarray:
    """The governor's position :data:`CREEP_SPEED`'s window ago (``recent`` holds the last
    window's positions, a ring indexed by the step count ``counters[0]``); empty before a
    whole window has passed."""
    steps = int(counters[0])
    if steps < recent.shape[0]:
        return recent[0, :0]
    return recent[steps % recent.shape[0]]


@numba.njit(cache=True, inline="always")
def remember_position(recent: np.ndarray, counters: np.ndarray, gp: np.ndarray) -> None:
    """Put this step's position in the ring (over the window's oldest) and count the step."""
    recent[int(counters[0]) % recent.shape[0]] = gp
    counters[0] += 1.0


@numba.njit(cache=True, inline="always")
def piece_index(
    points: np.ndarray, lengths: np.ndarray, start: int, position: np.ndarray, velocity: np.ndarray
) -> tuple[int, float]:
    """The piece of the chain's braking part (from ``points[start]``, a straight line) that
    holds ``position`` to rounding, and how far off the line it is; (-1, inf) when the
    governor is not on it (a chain without a braking part holds only a governor at rest on its
    last point)."""
    n = points.shape[0]
    first, last = points[start], points[n - 1]
    rel = position - first
    direction = last - first
    total = math.sqrt(np.dot(direction, direction))
    scale = max(
        np.max(np.abs(first)),
        np.max(np.abs(last)),
        np.max(np.abs(position)),
        total,
    )
    tol = rounding(scale)
    if n - 1 <= start and np.any(velocity):
        return -1, math.inf
    if n - 1 <= start or total <= tol:
        # No line left, or one that rounding cannot tell from a point: the governor's remaining
        # travel is the line's length, so its path stays within distance + length of the line.
        distance = math.sqrt(np.dot(rel, rel))
        if distance <= tol:
            return start, distance + total
        return -1, math.inf
    unit = direction / total
    along = np.dot(rel, unit)
    off = rel - along * unit
    across = np.dot(off, off)
    if not (across <= tol * tol and -tol <= along <= total + tol):
        return -1, math.inf
    beyond = max(-along, along - total, 0.0)
    piece = start + min(max(int(along / lengths[start]), 0), n - 2 - start)
    return piece, math.sqrt(across + beyond * beyond)


@numba.njit(cache=True, inline="always")
def first_certified_candidate(
    factors: np.ndarray,
    unit: np.ndarray,
    wanted: float,
    push: np.ndarray,
    keep: float,
    wp: np.ndarray,
    gp: np.ndarray,
    v_robot: np.ndarray,
    Ke_planar: np.ndarray,
    dt: float,
    budget: float,
    speed_cap: float,
    v_end_cap: float,
    deceleration: float,
    period_samples: int,
    spacing: float,
    stopping: bool,
    d_here: float,
    r: float,
    polygons: tuple,
) -> tuple[int, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """The moving governor's candidate search (MovingGovernorRun._search) for the omni robot in
    a static world, d̂ from the scans' polygons (``ScanPolygons.arrays``): the index of the
    first speed factor whose stopping trajectory is certified with the slack it needs and that
    keeps the speed limits, its acceleration, slack and chain (points, piece bounds, d̂); index
    −1 when none is."""
    m1 = gp.shape[0]
    tried_velocity = np.full(m1, np.nan)
    tried_needed = math.nan
    for index in range(factors.shape[0]):
        factor = factors[index]
        velocity = np.empty(m1)
        for i in range(m1):
            velocity[i] = (factor * wanted) * unit[i] + (push[i] if factor > 0 else 0.0)
        needed = keep if factor > 0 else 0.0
        # The candidate just refused, asked again (a governor at rest on a blocked path asks
        # the same velocity of every factor), is refused again.
        if needed == tried_needed and np.array_equal(velocity, tried_velocity):
            continue
        tried_velocity, tried_needed = velocity, needed
        a = tracking_acceleration(wp, velocity, dt, budget)
        w_end = wp + dt * a
        if np.dot(w_end, w_end) > speed_cap * speed_cap:
            continue
        v_end = v_robot + dt * (Ke_planar + a)
        if np.dot(v_end, v_end) > v_end_cap * v_end_cap:
            continue
        points, lengths = stopping_trajectory(
            gp, wp, a, dt, deceleration, period_samples, spacing, stopping
        )
        dhat = np.empty(points.shape[0])
        dhat[0] = d_here
        dhat[1:] = _polygons_distances_kernel(*polygons, points[1:])
        slack = chain_slack(dhat, lengths, r, 0)
        if not slack >= needed:
            continue
        return index, a, slack, points, lengths, dhat
    empty = np.zeros((0, m1))
    return -1, np.zeros(m1), math.nan, empty, np.zeros(0), np.zeros(0)


@numba.njit(cache=True, inline="always")
def polygon_search(
    consts: np.ndarray,
    factors: np.ndarray,
    carrot: np.ndarray,
    gp: np.ndarray,
    wp: np.ndarray,
    remaining: float,
    v_robot: np.ndarray,
    Ke: np.ndarray,
    budget: float,
    speed_cap: float,
    r: float,
    polygons: tuple,
) -> tuple[int, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """MovingGovernorRun._search for the omni robot in a static world, d̂ from the scans'
    polygons (``ScanPolygons.arrays``): the wanted velocity, pushed up the clearance's gradient
    near obstacles, and :func:`first_certified_candidate` with the slack it must keep."""
    m1 = gp.shape[0]
    unit, wanted = search_direction(carrot, gp, remaining, speed_cap, consts[DECEL])
    # d̂ at g once: every candidate's chain starts there (its first point is g exactly).
    here_points = np.empty((1, m1))
    here_points[0] = gp
    d_here = _polygons_distances_kernel(*polygons, here_points)[0]
    here = d_here - r
    push = np.zeros(m1)
    comfort = consts[COMFORT]
    if here < comfort and consts[REPULSION] > 0:
        probes = gradient_probes(gp, 0.01)
        d = _polygons_distances_kernel(*polygons, probes)
        push = consts[REPULSION] * (comfort - here) * unit_gradient(d, gp, 0.01)
    # Never below 0: the certificate itself needs slack >= 0 whatever the liveness rule says.
    keep = max(0.0, min(consts[KEEP], 0.5 * here))
    return first_certified_candidate(
        factors,
        unit,
        wanted,
        push,
        keep,
        wp,
        gp,
        v_robot,
        Ke[:m1].copy(),
        consts[DT],
        budget,
        speed_cap,
        consts[V_END_CAP],
        consts[DECEL],
        int(consts[PERIOD_SAMPLES]),
        consts[SPACING],
        consts[STOPPING] > 0.0,
        d_here,
        r,
        polygons,
    )


@numba.njit(cache=True)
def compiled_step(
    consts: np.ndarray,
    factors: np.ndarray,
    X: np.ndarray,
    Xv: np.ndarray,
    P: np.ndarray,
    K: np.ndarray,
    Fa: np.ndarray,
    input_rows: np.ndarray,
    position_map: np.ndarray,
    velocity_map: np.ndarray,
    free_stack: np.ndarray,
    free_inputs: np.ndarray,
    free_stack_rest: np.ndarray,
    free_inputs_rest: np.ndarray,
    reach: np.ndarray,
    g: np.ndarray,
    w: np.ndarray,
    x: np.ndarray,
    path: np.ndarray,
    arc: np.ndarray,
    recent: np.ndarray,
    counters: np.ndarray,
    cert_points: np.ndarray,
    cert_lengths: np.ndarray,
    cert_dhat: np.ndarray,
    polygons: tuple,
    origin: np.ndarray,
    angles: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    max_range: float,
    full_circle: bool,
    scan_constants: np.ndarray,
) -> tuple:
    """One step of the moving governor for the omni robot in a static world with a lidar
    (MovingGovernorRun.step with ``_search`` and ``_fallback``), d̂ from the scans' polygons
    (``ScanPolygons.arrays``), or, given none (no polygon counted), from the scan's own
    (:func:`scan_kernel_args` and its constants; built here, in the same call). An empty
    ``cert_points`` means no committed trajectory yet; ``recent`` and ``counters`` are the
    layer's ring of recent positions and its step count and last V (updated here). Returns
    (status, fell back, slack, d̂ at g, V, radius, speed, sent, g next, w next,
    input margin, speed margin, V's decrease, the committed chain's points, piece bounds and
    d̂)."""
    m1 = int(consts[M1])
    dt, decel = consts[DT], consts[DECEL]
    period_samples = int(consts[PERIOD_SAMPLES])
    if polygons[2].shape[0] == 0:
        polygons = one_scan_polygons(
            origin, angles, dirs, ranges, valid, max_range, full_circle, scan_constants
        )
    (
        V,
        r,
        _spread,
        _kick,
        tube_margin,
        Ke,
        carrot,
        remaining,
        a_free,
        budget,
        brake_ok,
        speed_cap,
        speed_now,
        v_robot,
    ) = step_terms(
        consts,
        X,
        Xv,
        P,
        K,
        input_rows,
        position_map,
        velocity_map,
        free_stack,
        free_inputs,
        free_stack_rest,
        free_inputs_rest,
        reach,
        g,
        w,
        x,
        path,
        arc,
    )
    gp, wp = g[:m1].copy(), w[:m1].copy()
    r_clear = r + consts[LAG_MARGIN]
    found = -1
    a = np.zeros(m1)
    slack = math.nan
    dhat0 = math.nan
    if brake_ok and budget > 0.0 and speed_cap > 0.0:
        found, a_found, s_found, points, lengths, dhat = polygon_search(
            consts,
            factors,
            carrot,
            gp,
            wp,
            remaining,
            v_robot,
            Ke,
            budget,
            speed_cap,
            r_clear,
            polygons,
        )
        if found >= 0:
            a, slack, dhat0 = a_found, s_found, dhat[0]
            cert_points, cert_lengths, cert_dhat = points, lengths, dhat
    fell_back = found < 0
    if fell_back:
        status = HOLDING
        # Brake along the committed trajectory (MovingGovernorRun._fallback).
        a = braking_acceleration(wp, decel, dt)
        piece = -1
        if cert_points.shape[0] > 0:
            piece, off = piece_index(cert_points, cert_lengths, period_samples, gp, wp)
            if piece >= 0:
                slack = chain_slack(cert_dhat, cert_lengths, r_clear + off, piece)
        if piece < 0:
            cert_points, cert_lengths = stopping_trajectory(
                gp, wp, a, dt, decel, period_samples, consts[SPACING], True
            )
            cert_dhat = _polygons_distances_kernel(*polygons, cert_points)
            slack = chain_slack(cert_dhat, cert_lengths, r_clear, 0)
            dhat0 = cert_dhat[0]
    else:
        oldest = oldest_position(recent, counters)
        status = layer_status(
            factors[found] > 0, wp + dt * a, speed_now, oldest, gp, consts[CREEP_REACH]
        )
    remember_position(recent, counters, gp)
    _, sent, g_next, w_next, input_margin, speed_margin, g_scale = step_finish(
        consts, Fa, velocity_map, g, w, a, a_free, Ke, x
    )
    decrease = lyapunov_decrease(
        counters, V, g_scale, consts[P_NORM], tube_margin, consts[TUBE] > 0.0
    )
    return (
        status,
        fell_back,
        slack,
        dhat0,
        V,
        r_clear,
        speed_now,
        sent,
        g_next,
        w_next,
        input_margin,
        speed_margin,
        decrease,
        cert_points,
        cert_lengths,
        cert_dhat,
    )
