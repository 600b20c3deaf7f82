"""CBF-QP safety filter on the lidar hits (``cbf-qp``; Ames et al. 2017; high-order CBF, Xiao &
Belta 2019).

The plant's output maps give the constrained position p, velocity v and acceleration
p̈ = Aₐx + Bₐu (for the omni robot, eq. 24: p̈ = (u₁, u₂)). Each beam's hit pᵢ defines
h_i = ‖p - pᵢ‖² - r², relative degree 2. The exponential / high-order CBF condition
ḧ + (α₁ + α₂)ḣ + α₁α₂h >= 0 is linear in u:

    2(p - pᵢ)·Bₐu >= -2‖v‖² - 2(p - pᵢ)·Aₐx - 2(α₁ + α₂)(p - pᵢ)·v - α₁α₂ h_i.

The filter solves min ‖u - u_nom‖² subject to one such row per beam (rows of beams without a
hit are inactive, so the sparsity pattern never changes and OSQP warm-starts from the last
solution) and |uⱼ| <= the plant's input limit. u_nom is the same regulator (5) chasing the same
carrot as the unguarded baseline. The input is held over the control period (a sampled controller).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from safetrack.regulator import output_regulator_input
from safetrack.safety.base import (
    LayerContext,
    Observation,
    SafetyCommand,
    SetsSetpoint,
    check_finite,
)
from safetrack.safety.registry import register_layer
from safetrack.safety.unguarded import carrot_point
from safetrack.sensor.scan import LaserScan


@register_layer
@dataclass(frozen=True)
class CbfQpFilter(SetsSetpoint):
    """Parameters: α₁ = α₂ = 2 s⁻¹ (faster than the regulator's poles at |s| ≈ 1.6 s⁻¹, so the
    filter does not slow free motion; smaller is more cautious), safety radius r = footprint +
    ``extra_radius``, carrot look-ahead 1 m; the input bound is the plant's input limit."""

    alpha1: float = 2.0
    alpha2: float = 2.0
    extra_radius: float = 0.05
    lookahead: float = 1.0
    name: ClassVar[str] = "cbf-qp"

    def __post_init__(self) -> None:
        check_finite(self, ("alpha1", "alpha2"), strictly_positive=True)
        check_finite(self, ("extra_radius", "lookahead"), strictly_positive=False)

    def begin(self, context: LayerContext) -> CbfQpRun:
        return CbfQpRun(self, context)


def _osqp() -> Any:
    try:
        import osqp
    except ImportError as exc:  # pragma: no cover - osqp is a declared dependency
        raise RuntimeError("the CBF-QP baseline needs osqp: pip install osqp") from exc
    return osqp


class CbfQpRun:
    """One run's QP (set up on the first scan, then updated and warm-started)."""

    def __init__(self, cfg: CbfQpFilter, context: LayerContext) -> None:
        self.cfg = cfg
        self.design = context.design
        self.maps = context.maps
        self.m1 = context.maps.n_constrained
        self.radius = context.footprint_radius + cfg.extra_radius
        self.u_max = float(context.input_limit)
        Ba = self.maps.acceleration_input
        #: The inputs that move the constrained position, and their gains in p̈ = Aₐx + Bₐu.
        self._cols = np.flatnonzero(np.any(Ba != 0.0, axis=0))
        self._gain = Ba[:, self._cols]
        self._drift = self.maps.acceleration_state
        self._has_drift = bool(np.any(self._drift != 0.0))
        self._brake_map = np.linalg.pinv(Ba)
        self.solver: Any = None
        self.n_beams = 0
        self.infeasible = 0
        self.solve_times: list[float] = []

    def _setup(self, n_beams: int, n_u: int) -> None:
        osqp = _osqp()
        self.n_beams = n_beams
        rows = np.repeat(np.arange(n_beams), 2)
        cols = np.tile([0, 1], n_beams)
        beam_part = sp.csc_matrix((np.ones(2 * n_beams), (rows, cols)), shape=(n_beams, n_u))
        A = sp.vstack([beam_part, sp.eye(n_u)], format="csc")
        self._perm = self._data_order(A, n_beams)
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.eye(n_u, format="csc"),
            np.zeros(n_u),
            A,
            np.full(n_beams + n_u, -np.inf),
            np.full(n_beams + n_u, np.inf),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-6,
            eps_rel=1e-6,
            max_iter=4000,
        )
        self._A_data = A.data.copy()

    def _data_order(self, A: sp.csc_matrix, n_beams: int) -> np.ndarray:
        """Index into A.data of each beam's coefficient per moving input, for Ax updates."""
        order = np.empty((n_beams, len(self._cols)), dtype=np.int64)
        for j, col in enumerate(self._cols):
            start, end = A.indptr[col], A.indptr[col + 1]
            rows = A.indices[start:end]
            keep = rows < n_beams
            order[rows[keep], j] = np.arange(start, end)[keep]
        return order

    def step(self, observation: Observation) -> SafetyCommand:
        x = observation.x
        g_ref = carrot_point(observation.path, observation.y, self.cfg.lookahead, self.m1)
        u_nom = output_regulator_input(x, g_ref, self.design)
        scan = observation.scan
        if scan is None:
            u = np.clip(u_nom, -self.u_max, self.u_max)
            return SafetyCommand(g_ref, setpoint=g_ref, u_held=u)
        started = time.perf_counter()
        u = self.filter(u_nom, x, scan)
        self.solve_times.append(time.perf_counter() - started)
        return SafetyCommand(g_ref, setpoint=g_ref, u_held=u)

    def filter(self, u_nom: np.ndarray, x: np.ndarray, scan: LaserScan) -> np.ndarray:
        """The QP: the input nearest u_nom that satisfies every beam's HOCBF row."""
        p = self.maps.position @ x
        v = self.maps.velocity @ x
        n = scan.ranges.shape[0]
        if self.solver is None or n != self.n_beams:
            self._setup(n, u_nom.shape[0])
        a1, a2 = self.cfg.alpha1, self.cfg.alpha2
        hit = scan.hit_mask
        points = scan.origin + np.where(hit, scan.ranges, 0.0)[:, None] * scan.directions
        rel = p - points
        h = np.einsum("ij,ij->i", rel, rel) - self.radius**2
        lower = -2.0 * (v @ v) - 2.0 * (a1 + a2) * (rel @ v) - a1 * a2 * h
        if self._has_drift:
            lower = lower - 2.0 * (rel @ (self._drift @ x))
        lower = np.where(hit, lower, -np.inf)
        coeff = np.where(hit[:, None], 2.0 * (rel @ self._gain), 0.0)
        data = self._A_data
        for j in range(len(self._cols)):
            data[self._perm[:, j]] = coeff[:, j]
        bound = self.u_max if math.isfinite(self.u_max) else np.inf
        n_u = u_nom.shape[0]
        lo = np.concatenate([lower, np.full(n_u, -bound)])
        hi = np.concatenate([np.full(n, np.inf), np.full(n_u, bound)])
        self.solver.update(q=-u_nom, l=lo, u=hi, Ax=data)
        res = self.solver.solve(raise_error=False)
        if res.info.status_val not in (1, 2) or res.x is None or not np.all(np.isfinite(res.x)):
            # Infeasible (a deadlock or an input bound): brake as hard as allowed.
            self.infeasible += 1
            brake = self._brake_map @ (-a1 * v - self._drift @ x)
            return np.clip(brake, -bound, bound)
        return np.asarray(res.x, dtype=float)

    def report(self) -> dict[str, Any]:
        return {"qp_infeasible": self.infeasible}
