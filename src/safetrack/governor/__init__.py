"""The reference governor: Def. 2 (eq. 12), the local projected goal (Def. 5, eq. 15) and the
sampled-data guard that keeps ΔE >= 0 between control samples. The barrier function itself
(eqs. 9–11) is :mod:`~safetrack.governor.barrier`; the moving governor's stopping trajectories
and chains are :mod:`~safetrack.governor.moving` (the safety layers that use them are in
:mod:`safetrack.safety`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numba
import numpy as np

from safetrack.errors import InvalidParameterError, PathOutsideSafeZoneError
from safetrack.governor.barrier import local_safe_zone_radius, parameterized_barrier


class Status(IntEnum):
    """What the governor did in a control period."""

    TRACKING = 0
    HOLDING = 1
    GOAL_REACHED = 2
    BLOCKED = 3  # holding because the planner finds no path to the goal on the map
    EVADING = 4  # moving out of a tracked mover's way, off the path (liveness)


@dataclass(frozen=True)
class GovernorParams:
    """Governor constants of §5/§6: l > 1 of (14) and k_g > 0 of (12).

    ``sampled_data_guard`` limits each governor step so that ΔE stays >= 0 for the whole control
    period, not only at the samples (see :func:`sampled_data_step_limit`). ``distance_cap``
    caps the measured distance (see :func:`safetrack.regulator.design.saturation_distance_cap`).
    ``carry_distance`` keeps the previous sample's distance certificate (see
    :func:`carried_distance`).
    """

    l: float = 1.001
    k_g: float = 1.0
    sampled_data_guard: bool = True
    distance_cap: float = math.inf
    carry_distance: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.l) and self.l > 1):
            raise InvalidParameterError("l", "must be > 1 (Remark 3)", self.l, "use e.g. 1.001")
        if not (math.isfinite(self.k_g) and self.k_g > 0):
            raise InvalidParameterError("k_g", "must be > 0 (Def. 2)", self.k_g, "use e.g. 1.0")
        if not self.distance_cap > 0:
            raise InvalidParameterError(
                "distance_cap", "must be > 0", self.distance_cap, "leave it out for no cap"
            )


def path_arc_lengths(path: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each waypoint of a polyline (N, m), starting at 0."""
    if path.shape[0] == 2 and 0 < path.shape[1] <= 7:
        # One segment (a shield's path to its target, anew every period): numpy's sum of
        # squares in its order (the first term, then each next: up to 7 terms; from 8 numpy
        # sums pairwise), without numpy's calls.
        d = [b - a for a, b in zip(path[0].tolist(), path[1].tolist(), strict=True)]
        squares = d[0] * d[0]
        for v in d[1:]:
            squares += v * v
        return np.array([0.0, math.sqrt(squares)])
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _path_and_point(path: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous float copies (views when already so) of a polyline (N, m) and a point in Rᵐ."""
    path = np.ascontiguousarray(path, dtype=float)
    point = np.ascontiguousarray(point, dtype=float)
    if path.ndim != 2 or path.shape[0] < 1 or path.shape[1] != point.shape[-1]:
        raise InvalidParameterError(
            "path", f"must be (N, {point.shape[-1]}) waypoints", path.shape, "give N >= 1 rows"
        )
    return path, point


def local_projected_goal(
    path: np.ndarray,
    center: np.ndarray,
    radius: float,
    arc_lengths: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """ḡ = r(σ̄) with σ̄ the LARGEST arc-length parameter whose point lies in the closed ball
    ‖q - center‖ <= radius, eq. (15); σ is normalised arc length in [0, 1].

    Works on polylines in Rᵐ. Each segment is intersected with the ball in closed form (the foot
    of the perpendicular from the centre plus the half-chord); the segments are scanned from the
    path's end in compiled code, so the first hit is the answer. Points within 1e-12 (relative)
    of the sphere count as inside, which makes radius 0 and tangent segments exact.
    ``arc_lengths`` (from :func:`path_arc_lengths`) may be passed to reuse them across calls on
    the same path. Raises :class:`PathOutsideSafeZoneError` when no path point lies in the ball.
    """
    path, center = _path_and_point(path, center)
    radius = float(radius)
    if not radius >= 0:
        raise InvalidParameterError("radius", "must be >= 0", radius, "")
    if arc_lengths is None:
        arc_lengths = path_arc_lengths(path)
    index, t, sigma = _projected_goal_kernel(path, center, radius, arc_lengths)
    if index < 0:
        raise PathOutsideSafeZoneError("no point of the path lies in the local safe zone")
    return _point_on_segment(path, index, t), sigma


@numba.njit(cache=True)
def _point_on_segment(path: np.ndarray, index: int, t: float) -> np.ndarray:
    """The path point at parameter t of segment ``index`` (its end point exactly when t = 1)."""
    if t >= 1.0:
        return path[min(index + 1, path.shape[0] - 1)].copy()
    return path[index] + t * (path[index + 1] - path[index])


@numba.njit(cache=True)
def _projected_goal_kernel(
    path: np.ndarray, center: np.ndarray, radius: float, arc: np.ndarray
) -> tuple[int, float, float]:
    """(segment index i, t ∈ [0, 1], σ̄) of the furthest path point in the ball; i = -1 if none.

    A one-point path is treated as the degenerate segment (p, p)."""
    n, m = path.shape
    scale = 1.0 + radius
    for j in range(m):
        scale = max(scale, abs(center[j]))
    tol = radius + 1e-12 * scale
    tol2 = tol * tol
    total = arc[n - 1]
    for i in range(max(n - 2, 0), -1, -1):
        a = path[i]
        b = path[i + 1] if n > 1 else path[i]
        len2 = 0.0
        dot = 0.0
        for j in range(m):
            d = b[j] - a[j]
            len2 += d * d
            dot += d * (a[j] - center[j])
        if len2 == 0.0:
            h2 = 0.0
            for j in range(m):
                h2 += (a[j] - center[j]) ** 2
            if h2 <= tol2:
                return i, 1.0, (arc[min(i + 1, n - 1)] / total) if total > 0 else 1.0
        else:
            t_foot = -dot / len2
            h2 = 0.0
            for j in range(m):
                f = a[j] - center[j] + t_foot * (b[j] - a[j])
                h2 += f * f
            if h2 <= tol2:
                # The tolerance decides whether the segment meets the ball; the chord itself is
                # the true one (a tangent segment gives the tangent point, not a point beyond).
                half = np.sqrt(max(radius * radius - h2, 0.0) / len2)
                t_hi = t_foot + half
                t_lo = t_foot - half
                # The same tolerance along the segment: a chord that ends within it of an end
                # point (a segment tangent at its end) still meets the ball there.
                slack = (tol - radius) / np.sqrt(len2)
                if t_lo <= 1.0 + slack and t_hi >= -slack:
                    t = min(max(t_hi, 0.0), 1.0)
                    sigma = (arc[i] + t * (arc[i + 1] - arc[i])) / total
                    return i, t, min(max(sigma, 0.0), 1.0)
    return -1, 0.0, 0.0


def carried_distance(measured: float, previous: float, moved: float) -> float:
    """The distance certificate carried from sample to sample: max(measured, previous - moved).

    Both are lower bounds of the true distance at the new governor position (the true distance is
    1-Lipschitz and the obstacles are static), so their maximum is one too. It makes
    d_s(g_{k+1}) >= d_s(g_k) - ‖g_{k+1} - g_k‖ hold even when a new scan sees the world
    differently, which the sampled-data guard needs for ΔE >= 0 at every sample.
    """
    return max(measured, previous - moved)


def governor_rate(g: np.ndarray, g_bar: np.ndarray, k_g: float) -> np.ndarray:
    """ġ = -k_g (g - ḡ), eq. (12)."""
    return -k_g * (np.asarray(g) - np.asarray(g_bar))


def governor_flow(g: np.ndarray, g_bar: np.ndarray, k_g: float, dt: float) -> np.ndarray:
    """Exact solution of eq. (12) after time dt with ḡ held: ḡ + (g - ḡ)e^{-k_g dt}."""
    return g_bar + (g - g_bar) * math.exp(-k_g * dt)


def sampled_data_step_limit(
    distance: float, lyapunov: float, lipschitz: float, x_gain: float
) -> float:
    """Largest governor displacement s over one period that keeps ΔE >= 0 throughout it.

    With ḡ held, g moves on the segment towards ḡ, so ∫‖ġ‖ = ‖g(t) - g_k‖ <= s. As ‖·‖_P is
    non-increasing under A + BK, ‖x̄(t)‖_P <= √V_k + σ_X s with σ_X = ‖X‖ into the P-norm, and
    d_s(g(t)) >= d_s(g_k) - s (Lemma 3). Hence ΔE(t) >= 0 on the whole period when
    L√V_k + (1 + Lσ_X) s <= d_s(g_k), giving s <= (d_s - L√V_k) / (1 + Lσ_X).
    """
    # A nanometre of slack keeps ΔE >= 0 through floating-point rounding near ΔE = 0.
    slack = distance - lipschitz * math.sqrt(max(lyapunov, 0.0)) - 1e-9 * (1.0 + abs(distance))
    return max(slack, 0.0) / (1.0 + lipschitz * x_gain)


@dataclass(frozen=True)
class GovernorDecision:
    """One governor update: the held input ḡ, where it lies on the path, and the PBF terms."""

    g_bar: np.ndarray
    sigma: float
    delta_e: float
    radius: float
    status: Status


def governor_decision(
    path: np.ndarray,
    g: np.ndarray,
    distance: float,
    lyapunov: float,
    lipschitz: float,
    x_gain: float,
    params: GovernorParams,
    dt: float,
    arc_lengths: np.ndarray | None = None,
) -> GovernorDecision:
    """PBF (10) → local safe zone (14) → local projected goal (15) → guarded ḡ for one period.

    If the safe zone holds no path point the governor holds (ḡ = g), which is safe: with g fixed,
    Proposition 1 applies. Runs as one compiled kernel (the same functions as above, compiled).
    """
    path, g = _path_and_point(path, g)
    if arc_lengths is None:
        arc_lengths = path_arc_lengths(path)
    g_bar, sigma, delta_e, radius, code = _decision_kernel(
        path,
        arc_lengths,
        g,
        float(distance),
        float(lyapunov),
        lipschitz,
        x_gain,
        params.l,
        params.k_g,
        dt,
        params.sampled_data_guard,
    )
    return GovernorDecision(g_bar, sigma, delta_e, radius, Status(code))


_barrier_jit = numba.njit(cache=True)(parameterized_barrier)
_radius_jit = numba.njit(cache=True)(local_safe_zone_radius)
_step_limit_jit = numba.njit(cache=True)(sampled_data_step_limit)


@numba.njit(cache=True)
def _decision_kernel(
    path: np.ndarray,
    arc: np.ndarray,
    g: np.ndarray,
    distance: float,
    lyapunov: float,
    lipschitz: float,
    x_gain: float,
    l: float,
    k_g: float,
    dt: float,
    guard: bool,
) -> tuple[np.ndarray, float, float, float, int]:
    delta_e = _barrier_jit(distance, lyapunov, lipschitz)
    radius = _radius_jit(delta_e, l)
    index, t, sigma = _projected_goal_kernel(path, g, radius, arc)
    if index < 0:
        return g.copy(), np.nan, delta_e, radius, 1
    g_bar = _point_on_segment(path, index, t)
    offset = g_bar - g
    length = np.sqrt(np.sum(offset * offset))
    if guard and length > 0.0:
        step = length * (1.0 - np.exp(-k_g * dt))
        limit = _step_limit_jit(distance, lyapunov, lipschitz, x_gain)
        if step > limit:
            g_bar = g + (limit / step) * offset
            length *= limit / step
    return g_bar, sigma, delta_e, radius, 0 if length > 0.0 else 1
