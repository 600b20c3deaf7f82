"""The moving governor (beyond the paper): a governor with its own velocity, certified by a
stopping argument. Pure functions on arrays; the safety layer is :mod:`safetrack.safety.moving`
and the argument is written out in docs/moving_governor.md.

The governor (g, w) is a double integrator driven by a held acceleration a over each control
period. Each sample it commits to a *stopping trajectory*: the period under a, then braking
straight along w at ``deceleration`` (the last period at whatever stops it exactly) until rest.
The trajectory is sampled into a chain of points q₀…qₙ with piece lengths Sᵢ that bound the
distance travelled between neighbours. With d̂ a lower bound on the clearance (minus the
footprint) valid at every point, and r a bound on the robot's distance from the governor, the
whole trajectory keeps the robot clear when every piece has

    (d̂ᵢ - r) + (d̂ᵢ₊₁ - r) >= Sᵢ,

because each point of the piece lies within Sᵢ of both ends and so within d̂ - r of one of them
(:func:`chain_slack`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from safetrack.plant.diffdrive import wheel_accelerations_cs, wheel_speeds_cs


@numba.njit(cache=True)
def advance(
    g: np.ndarray, w: np.ndarray, a: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The governor after one period of held acceleration a: g + w·dt + a·dt²/2, w + a·dt."""
    return g + dt * w + (0.5 * dt * dt) * a, w + dt * a


@numba.njit(cache=True)
def braking_acceleration(w: np.ndarray, deceleration: float, dt: float) -> np.ndarray:
    """The held acceleration of one braking period: against w at ``deceleration``, or at
    ‖w‖/dt when that stops the governor within the period (it then rests exactly)."""
    speed = math.sqrt(np.dot(w, w))
    if speed == 0.0:
        return np.zeros_like(w)
    return w * (-min(deceleration, speed / dt) / speed)


@numba.njit(cache=True)
def braking_distance(speed: float, deceleration: float, dt: float) -> float:
    """How far :func:`braking_acceleration`, period after period, takes a governor moving at
    ``speed`` before it rests (a straight line along its velocity)."""
    distance = 0.0
    while speed > 0.0:
        dv = min(deceleration * dt, speed)
        distance += (speed - 0.5 * dv) * dt
        speed -= dv
    return distance


@numba.njit(cache=True)
def chain_times(
    speed_end: float, deceleration: float, dt: float, period_samples: int, n_points: int
) -> np.ndarray:
    """An upper bound on when the governor reaches each point of a :func:`stopping_trajectory`
    chain of ``n_points`` [s from its start]: the period's samples at their times, each braking
    point at the end of the braking period in which the governor gets there (the last: when
    it rests)."""
    times = np.empty(n_points)
    for i in range(min(period_samples + 1, n_points)):
        times[i] = dt * i / period_samples
    n_brake = n_points - period_samples - 1
    if n_brake <= 0:
        return times
    stop = braking_distance(speed_end, deceleration, dt)
    piece = stop / n_brake
    speed, covered, t = speed_end, 0.0, dt
    j = 1
    while j <= n_brake:
        if speed <= 0.0:
            times[period_samples + j] = t
            j += 1
            continue
        dv = min(deceleration * dt, speed)
        covered += (speed - 0.5 * dv) * dt
        speed -= dv
        t += dt
        # Rounding may leave the last point a hair beyond the sum: it is reached at rest.
        while j <= n_brake and (j * piece <= covered * (1.0 + 1e-12) or speed <= 0.0):
            times[period_samples + j] = t
            j += 1
    return times


@numba.njit(cache=True)
def moved_obstacle_distances(
    dhat: np.ndarray, times: np.ndarray, age: float, obstacle_speed: float
) -> np.ndarray:
    """d̂ along a chain less what movers at ``obstacle_speed`` v̄_o can close by the time the
    governor leaves each point's piece (docs/moving_obstacles.md): point i is used by the
    pieces before and after it, so it loses v̄_o·(age + t_{i+1}) (the last point: its own
    time, when the governor rests); ``age`` is the scan's age at the chain's start."""
    n = dhat.shape[0]
    out = np.empty(n)
    for i in range(n):
        later = times[min(i + 1, n - 1)]
        out[i] = dhat[i] - obstacle_speed * (age + later)
    return out


@numba.njit(cache=True)
def stopping_trajectory(
    g: np.ndarray,
    w: np.ndarray,
    a: np.ndarray,
    dt: float,
    deceleration: float,
    period_samples: int,
    spacing: float,
    stopping: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """The chain (points (n, m₁), piece bounds (n-1,)) of the governor's committed trajectory
    from (g, w): one period under a (``period_samples`` pieces, each bounded by the top speed
    over the period times its duration), then, when ``stopping``, the straight braking line in
    pieces of at most ``spacing``. Without ``stopping`` only the period is covered (the
    ablation that shows why the braking is needed)."""
    m1 = g.shape[0]
    w_end = w + dt * a
    top = max(math.sqrt(np.dot(w, w)), math.sqrt(np.dot(w_end, w_end)))
    speed_end = math.sqrt(np.dot(w_end, w_end))
    stop = braking_distance(speed_end, deceleration, dt) if stopping else 0.0
    n_brake = int(math.ceil(stop / spacing)) if stop > 0.0 else 0
    n = period_samples + 1 + n_brake
    points = np.empty((n, m1))
    lengths = np.empty(n - 1)
    h = dt / period_samples
    # (element by element, the arithmetic of g + τw + (τ²/2)a: no array made per point)
    for i in range(period_samples):
        tau = i * h
        half = 0.5 * tau * tau
        for c in range(m1):
            points[i, c] = g[c] + tau * w[c] + half * a[c]
        lengths[i] = top * h
    g_end, _ = advance(g, w, a, dt)
    points[period_samples] = g_end
    if n_brake > 0:
        direction = w_end / speed_end
        piece = stop / n_brake
        for j in range(1, n_brake + 1):
            along = j * piece
            for c in range(m1):
                points[period_samples + j, c] = g_end[c] + along * direction[c]
            lengths[period_samples + j - 1] = piece
    return points, lengths


@numba.njit(cache=True)
def chain_slack(dhat: np.ndarray, lengths: np.ndarray, r: float, start: int) -> float:
    """min over the pieces from ``start`` of ((d̂ᵢ - r) + (d̂ᵢ₊₁ - r) - Sᵢ)/2, or d̂ - r of the
    last point when no piece is left: >= 0 certifies the chain (module docstring). NaN when
    any term is NaN (which certifies nothing: NaN >= 0 is false)."""
    if start >= lengths.shape[0]:
        return dhat[dhat.shape[0] - 1] - r
    slack = math.inf
    for i in range(start, lengths.shape[0]):
        term = 0.5 * (dhat[i] + dhat[i + 1] - lengths[i]) - r
        if math.isnan(term):
            return math.nan
        slack = min(slack, term)
    return slack


@numba.njit(cache=True)
def tracking_acceleration(
    w: np.ndarray, velocity: np.ndarray, dt: float, budget: float
) -> np.ndarray:
    """The held acceleration that brings w to ``velocity`` in one period, scaled to norm
    <= ``budget``."""
    a = (velocity - w) / dt
    norm = math.sqrt(np.dot(a, a))
    if norm > budget:
        a = a * (budget / norm)
    return a


@numba.njit(cache=True)
def path_carrot(
    path: np.ndarray, arc: np.ndarray, point: np.ndarray, lookahead: float, m1: int
) -> tuple[np.ndarray, float]:
    """The path point ``lookahead`` of arc beyond the path point nearest ``point`` (nearest in
    the first m₁ coordinates), and the arc left from that nearest point to the path's end. A
    one-point path gives that point and 0."""
    n = path.shape[0]
    if n < 2:
        return path[0].copy(), 0.0
    best, best_i, best_t = math.inf, 0, 0.0
    for i in range(n - 1):
        len2 = 0.0
        dot = 0.0
        for c in range(m1):
            d = path[i + 1, c] - path[i, c]
            len2 += d * d
            dot += (point[c] - path[i, c]) * d
        t = min(max(dot / len2, 0.0), 1.0) if len2 > 0.0 else 0.0
        dist2 = 0.0
        for c in range(m1):
            e = point[c] - (path[i, c] + t * (path[i + 1, c] - path[i, c]))
            dist2 += e * e
        if dist2 < best:
            best, best_i, best_t = dist2, i, t
    here = arc[best_i] + best_t * (arc[best_i + 1] - arc[best_i])
    remaining = arc[n - 1] - here
    target = here + lookahead
    if target >= arc[n - 1]:
        return path[n - 1].copy(), remaining
    j = best_i
    while arc[j + 1] <= target:
        j += 1
    u = (target - arc[j]) / (arc[j + 1] - arc[j])
    return path[j] + u * (path[j + 1] - path[j]), remaining


@numba.njit(cache=True)
def heading_rk4_step(
    theta: float, v0x: float, v0y: float, vx: float, vy: float, h: float, lookahead: float
) -> float:
    """One RK4 step of θ̇ = n(θ)·ġ/ℓ = (−sin θ ġₓ + cos θ ġ_y)/ℓ, ġ affine over the step."""
    return heading_rk4_step_cs(
        theta, math.sin(theta), math.cos(theta), v0x, v0y, vx, vy, h, lookahead
    )


@numba.njit(cache=True)
def heading_rk4_step_cs(
    theta: float,
    s: float,
    c: float,
    v0x: float,
    v0y: float,
    vx: float,
    vy: float,
    h: float,
    lookahead: float,
) -> float:
    """:func:`heading_rk4_step` from a heading whose sine and cosine are (s, c)."""
    vmx, vmy = 0.5 * (v0x + vx), 0.5 * (v0y + vy)
    r1 = (-s * v0x + c * v0y) / lookahead
    th = theta + 0.5 * h * r1
    r2 = (-math.sin(th) * vmx + math.cos(th) * vmy) / lookahead
    th = theta + 0.5 * h * r2
    r3 = (-math.sin(th) * vmx + math.cos(th) * vmy) / lookahead
    th = theta + h * r3
    r4 = (-math.sin(th) * vx + math.cos(th) * vy) / lookahead
    return theta + (h / 6.0) * (r1 + 2.0 * r2 + 2.0 * r3 + r4)


@numba.njit(cache=True)
def heading_deviation_bound(
    theta0: float,
    w: np.ndarray,
    a: np.ndarray,
    dt: float,
    deceleration: float,
    lookahead: float,
    substeps: int,
    error_velocity: float,
    n_periods: int,
    initial: float = 0.0,
) -> np.ndarray:
    """Δθ(t) >= |θ − θ̂| at the end of each sub-step of the stopping trajectory (one period
    under ``a``, then braking) when the robot's point moves within ε_v = ``error_velocity`` of
    the governor's (docs/diffdrive.md, "the heading's deviation"). With δ = θ − θ̂ and v̂ = h(θ̂)·ġ the
    predicted forward speed, d|δ|/dt <= (ε_v − (v̂ − ‖ġ‖·|δ|)·|δ|)/ℓ: going forward the heading
    turns toward the velocity, so the deviation contracts. On each sub-step, for |δ| <= Z, that
    is the linear bound (ε_v − λ|δ|)/ℓ with λ = v_lo − G·Z (v_lo the least forward speed on the
    step, G the largest ‖ġ‖), solved exactly; Z is doubled until the solution stays below it
    (π at most). Monotone on each step, so the larger end bounds it in between. ``initial``:
    |δ| at the start (a heading predicted over a control delay)."""
    trajectory = stopping_headings(theta0, w, a, dt, deceleration, lookahead, substeps, n_periods)
    return deviation_bound(*trajectory[1:], dt / substeps, lookahead, error_velocity, initial)


@numba.njit(cache=True)
def stopping_headings(
    theta0: float,
    w: np.ndarray,
    a: np.ndarray,
    dt: float,
    deceleration: float,
    lookahead: float,
    substeps: int,
    n_periods: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Along the stopping trajectory (one period under ``a``, then braking until rest or
    ``n_periods`` + 2 periods), per sub-step: the heading θ̂ at the start and at each end (RK4
    on θ̇ = n(θ)·ġ/ℓ with ġ affine over the sub-step; n + 1 values), with cos θ̂ and sin θ̂
    there (the RK4 evaluates them anyway; the wheels' checks and the deviation's bound need
    them again), ġ at its start and its end (n, 2) and ‖g̈‖ (n,)."""
    h = dt / substeps
    cap = (n_periods + 2) * substeps
    thetas = np.empty(cap + 1)
    cosines = np.empty(cap + 1)
    sines = np.empty(cap + 1)
    starts = np.empty((cap, 2))
    ends = np.empty((cap, 2))
    accelerations = np.empty(cap)
    thetas[0] = theta0
    n = 0
    theta = theta0
    wp = w.copy()
    period = 0
    while True:
        acc = a.copy() if period == 0 else braking_acceleration(wp, deceleration, dt)
        acc_norm = math.sqrt(np.dot(acc, acc))
        for i in range(1, substeps + 1):
            v0x, v0y = wp[0] + acc[0] * ((i - 1) * h), wp[1] + acc[1] * ((i - 1) * h)
            vx, vy = wp[0] + acc[0] * (i * h), wp[1] + acc[1] * (i * h)
            s, c = math.sin(theta), math.cos(theta)
            cosines[n], sines[n] = c, s
            theta = heading_rk4_step_cs(theta, s, c, v0x, v0y, vx, vy, h, lookahead)
            starts[n, 0], starts[n, 1], ends[n, 0], ends[n, 1] = v0x, v0y, vx, vy
            accelerations[n] = acc_norm
            n += 1
            thetas[n] = theta
        wp = wp + dt * acc
        period += 1
        if np.dot(wp, wp) == 0.0 or period >= n_periods + 2 or n + substeps > cap:
            break
    cosines[n], sines[n] = math.cos(theta), math.sin(theta)
    return (
        thetas[: n + 1].copy(),
        cosines[: n + 1].copy(),
        sines[: n + 1].copy(),
        starts[:n].copy(),
        ends[:n].copy(),
        accelerations[:n].copy(),
    )


@numba.njit(cache=True)
def deviation_bound(
    cosines: np.ndarray,
    sines: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    accelerations: np.ndarray,
    h: float,
    lookahead: float,
    error_velocity: float,
    initial: float = 0.0,
) -> np.ndarray:
    """:func:`heading_deviation_bound` along :func:`stopping_headings`' trajectory (sub-steps
    of length h), from its headings' cosines and sines."""
    n = starts.shape[0]
    lows = np.empty(n)
    fast = np.empty(n)
    for j in range(n):
        v0x, v0y, vx, vy = starts[j, 0], starts[j, 1], ends[j, 0], ends[j, 1]
        f0 = cosines[j] * v0x + sines[j] * v0y
        f1 = cosines[j + 1] * vx + sines[j + 1] * vy
        top = max(math.hypot(v0x, v0y), math.hypot(vx, vy))
        # |d/dt h(θ̂)·ġ| <= ‖ġ‖²/ℓ + ‖g̈‖: the least value between the ends.
        lows[j] = 0.5 * (f0 + f1) - 0.5 * h * (top * top / lookahead + accelerations[j])
        fast[j] = top
    out = np.zeros(n)
    if error_velocity <= 0.0 and initial <= 0.0:
        return out
    bound = max(error_velocity * h / lookahead, 2.0 * initial, 1e-9)
    while bound < math.pi:
        z, largest = initial, initial
        for j in range(n):
            rate = (lows[j] - fast[j] * bound) / lookahead
            if abs(rate * h) < 1e-12:
                z += h * error_velocity / lookahead
            else:
                steady = error_velocity / (rate * lookahead)
                z = steady + (z - steady) * math.exp(-rate * h)
            out[j] = z
            largest = max(largest, z)
            if largest >= bound:
                break
        if largest < bound:
            return out
        bound *= 2.0
    out[:] = math.pi
    return out


@numba.njit(cache=True)
def body_chains(
    theta0: float,
    g: np.ndarray,
    w: np.ndarray,
    a: np.ndarray,
    u_first: np.ndarray,
    dt: float,
    deceleration: float,
    lookahead: float,
    rear: np.ndarray,
    wheel_base: float,
    wheel_speed: float,
    wheel_acceleration: float,
    spacing: float,
    substeps: int,
    error_velocity: float,
    error_input: float,
    initial_deviation: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float, float]:
    """The differential drive's rear discs along a stopping trajectory of g (docs/diffdrive.md).

    The trajectory is one period under ``a`` (the robot's input ``u_first`` = Ke + a), then
    :func:`braking_acceleration` period after period until rest. The heading follows
    θ̇ = n(θ)·ġ/ℓ from θ₀ (RK4, ``substeps`` per period); rear disc k is at g − oₖ·h(θ).

    Returns the rear chains' points (R, N, 2) and piece bounds (R, N−1) for the ``rear``
    offsets oₖ > 0 (a node is emitted whenever a piece bound reaches ``spacing``), the node
    times (N,), the least wheel speed margin and wheel acceleration margin over the nodes
    (against 98 % of the limits, error terms included), Δθ, the bound on the heading's
    deviation caused by a tracking error ``error_velocity`` (Grönwall), and the least forward
    speed h(θ)·ġ over the nodes (negative: the trajectory backs up)."""
    m1 = g.shape[0]
    n_rear = rear.shape[0]
    o_max = rear.max() if n_rear > 0 else 0.0
    # Horizon and distance, for the Grönwall bound on the heading error.
    w_end = w + dt * a
    top = max(math.sqrt(np.dot(w, w)), math.sqrt(np.dot(w_end, w_end)))
    speed_end = math.sqrt(np.dot(w_end, w_end))
    horizon = dt + speed_end / deceleration + dt
    travel = top * dt + braking_distance(speed_end, deceleration, dt)
    n_periods = 1 + int(math.ceil(speed_end / (deceleration * dt))) + 1
    dtheta = 0.0
    deviation = np.zeros(1)
    deviating = error_velocity > 0.0 or initial_deviation > 0.0
    # The predicted heading along the trajectory, once (the wheels' checks and the deviation's
    # bound both follow it).
    trajectory = stopping_headings(theta0, w, a, dt, deceleration, lookahead, substeps, n_periods)
    cosines, sines = trajectory[1], trajectory[2]
    if deviating:
        # Two bounds, both sound: Grönwall's over the whole horizon, and the forward motion's
        # contraction at each sub-step (small at speed, where the wheels' terms weigh most).
        growth = math.exp(travel / lookahead)
        gronwall = min((error_velocity * horizon / lookahead + initial_deviation) * growth, math.pi)
        deviation = np.minimum(
            deviation_bound(
                *trajectory[1:], dt / substeps, lookahead, error_velocity, initial_deviation
            ),
            gronwall,
        )
        dtheta = max(float(deviation.max()), initial_deviation)
    step_index = 0
    k1 = math.sqrt(1.0 + (0.5 * wheel_base / lookahead) ** 2)
    lateral = 1.0 + 0.5 * wheel_base / lookahead
    cap = (n_periods + 2) * substeps + 2
    points = np.empty((n_rear, cap, m1))
    lengths = np.zeros((n_rear, cap))
    times = np.empty(cap)
    h = dt / substeps
    # cos θ̂ and sin θ̂ at the node's heading (θ̂₀ first).
    ct, st = cosines[0], sines[0]
    gp = g.copy()
    wp = w.copy()
    acc = a.copy()
    t = 0.0
    accumulated = 0.0
    speed_margin = math.inf
    accel_margin = math.inf
    forward = math.inf
    for k in range(n_rear):
        points[k, 0, 0] = gp[0] - rear[k] * ct
        points[k, 0, 1] = gp[1] - rear[k] * st
    times[0] = 0.0
    n_nodes = 1
    period = 0
    while True:
        if period == 0:
            acc = a.copy()
            u = u_first
            u_error = 0.0
        else:
            acc = braking_acceleration(wp, deceleration, dt)
            u = acc
            u_error = error_input
        u_norm = math.sqrt(np.dot(u, u))
        for i in range(substeps + 1):
            # The wheels at this node, under this period's input (both sides of a boundary).
            vx, vy = wp[0] + acc[0] * (i * h), wp[1] + acc[1] * (i * h)
            speed = math.hypot(vx, vy)
            if i > 0:
                # θ̂ at the end of this sub-step (stopping_headings' RK4, with ġ affine over it).
                v0x, v0y = wp[0] + acc[0] * ((i - 1) * h), wp[1] + acc[1] * ((i - 1) * h)
                step_index += 1
                ct, st = cosines[step_index], sines[step_index]
                speed0 = math.hypot(v0x, v0y)
                accumulated += max(speed0, speed) * (1.0 + o_max / lookahead) * h
                t += h
            v_r, v_l = wheel_speeds_cs(ct, st, vx, vy, lookahead, wheel_base)
            forward = min(forward, 0.5 * (v_r + v_l))
            # The deviation at this node (the end of the sub-steps so far; 0 at the start, where
            # the heading is measured), and the larger of its neighbours' (grid checks).
            last = deviation.shape[0] - 1
            here = 0.0
            if deviating:
                j = min(max(step_index - 1, 0), last)
                here = max(deviation[j], deviation[min(j + 1, last)])
                if step_index == 0:
                    here = max(here, initial_deviation)
            speed_error = k1 * error_velocity + speed * here * lateral
            speed_margin = min(
                speed_margin, 0.98 * wheel_speed - max(abs(v_r), abs(v_l)) - speed_error
            )
            a_r, a_l = wheel_accelerations_cs(ct, st, vx, vy, u[0], u[1], lookahead, wheel_base)
            # The input's error part, the heading's, and the velocity error in the terms
            # quadratic in the velocity (ṗᵀMṗ/ℓ with ‖M‖ <= (1 + k)/2).
            accel_error = (
                k1 * u_error
                + (u_norm + 2.0 * speed * speed / lookahead) * here * lateral
                + (1.0 + k1) * (speed * error_velocity + 0.5 * error_velocity**2) / lookahead
            )
            accel_margin = min(
                accel_margin, 0.98 * wheel_acceleration - max(abs(a_r), abs(a_l)) - accel_error
            )
            if i > 0 and accumulated >= spacing:
                px = gp[0] + wp[0] * (i * h) + 0.5 * acc[0] * (i * h) ** 2
                py = gp[1] + wp[1] * (i * h) + 0.5 * acc[1] * (i * h) ** 2
                for k in range(n_rear):
                    points[k, n_nodes, 0] = px - rear[k] * ct
                    points[k, n_nodes, 1] = py - rear[k] * st
                    lengths[k, n_nodes - 1] = (
                        accumulated * (1.0 + rear[k] / lookahead) / (1.0 + o_max / lookahead)
                    )
                times[n_nodes] = t
                n_nodes += 1
                accumulated = 0.0
        gp, wp = advance(gp, wp, acc, dt)
        period += 1
        # At rest (braking_acceleration stops it exactly), or past the braking time (rounding).
        if np.dot(wp, wp) == 0.0 or period >= n_periods + 2:
            break
    # The final rest point closes every chain.
    for k in range(n_rear):
        points[k, n_nodes, 0] = gp[0] - rear[k] * ct
        points[k, n_nodes, 1] = gp[1] - rear[k] * st
        lengths[k, n_nodes - 1] = (
            accumulated * (1.0 + rear[k] / lookahead) / (1.0 + o_max / lookahead)
        )
    times[n_nodes] = t
    n_nodes += 1
    return (
        points[:, :n_nodes].copy(),
        lengths[:, : n_nodes - 1].copy(),
        times[:n_nodes].copy(),
        speed_margin,
        accel_margin,
        dtheta,
        forward,
    )
