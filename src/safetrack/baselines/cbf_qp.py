"""CBF-QP safety filter on the lidar hits (Ames et al. 2017; high-order CBF, Xiao & Belta 2019).

For the double-integrator position dynamics p̈ = u of the omni robot (eq. 24), each beam's hit
pᵢ defines h_i = ‖p - pᵢ‖² - r², relative degree 2. The exponential / high-order CBF condition
ḧ + (α₁ + α₂)ḣ + α₁α₂h >= 0 is linear in u:

    2(p - pᵢ)·u >= -2‖v‖² - 2(α₁ + α₂)(p - pᵢ)·v - α₁α₂ h_i.

The filter solves min ‖u - u_nom‖² subject to one such row per beam (rows of beams without a
hit are inactive, so the sparsity pattern never changes and OSQP warm-starts from the last
solution) and |uⱼ| <= u_max when set. u_nom is the same regulator (5) chasing the same carrot as
the unguarded baseline. The input is held over the control period (a sampled controller).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from safetrack.baselines.base import MethodCommand, carrot_point
from safetrack.regulator import output_regulator_input
from safetrack.sensor.lidar import Scan


@dataclass(frozen=True)
class CbfQpFilter:
    """Parameters: α₁ = α₂ = 2 s⁻¹ (faster than the regulator's poles at |s| ≈ 1.6 s⁻¹, so the
    filter does not slow free motion; smaller is more cautious), safety radius r = footprint +
    ``extra_radius``, carrot look-ahead 1 m, input bound from the robot's max_acceleration."""

    alpha1: float = 2.0
    alpha2: float = 2.0
    extra_radius: float = 0.05
    lookahead: float = 1.0
    name: str = "cbf-qp"

    def begin(self, loop: Any) -> CbfQpRun:
        return CbfQpRun(self, loop)


def _osqp() -> Any:
    try:
        import osqp
    except ImportError as exc:  # pragma: no cover - osqp is a declared dependency
        raise RuntimeError("the CBF-QP baseline needs osqp: pip install osqp") from exc
    return osqp


class CbfQpRun:
    """One run's QP (set up on the first scan, then updated and warm-started)."""

    def __init__(self, cfg: CbfQpFilter, loop: Any) -> None:
        self.cfg = cfg
        self.design = loop.design
        self.C = loop.design.system.C
        self.m1 = loop.config.n_constrained
        self.radius = loop.config.footprint_radius + cfg.extra_radius
        limit = getattr(loop.plant, "max_acceleration", getattr(loop.plant, "max_input", math.inf))
        self.u_max = float(limit)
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

    @staticmethod
    def _data_order(A: sp.csc_matrix, n_beams: int) -> np.ndarray:
        """Index into A.data of each beam's (x, y) coefficient, for Ax updates."""
        order = np.empty((n_beams, 2), dtype=np.int64)
        for col in (0, 1):
            start, end = A.indptr[col], A.indptr[col + 1]
            rows = A.indices[start:end]
            keep = rows < n_beams
            order[rows[keep], col] = np.arange(start, end)[keep]
        return order

    def step(self, t: float, x: np.ndarray, path: np.ndarray, observation: Any) -> MethodCommand:
        y = self.C @ x
        g_ref = carrot_point(path, y, self.cfg.lookahead, self.m1)
        u_nom = output_regulator_input(x, g_ref, self.design)
        if not isinstance(observation, Scan):
            return MethodCommand(g_ref, np.clip(u_nom, -self.u_max, self.u_max))
        started = time.perf_counter()
        u = self.filter(u_nom, y[: self.m1], x[1::2][: self.m1], observation)
        self.solve_times.append(time.perf_counter() - started)
        return MethodCommand(g_ref, u)

    def filter(self, u_nom: np.ndarray, p: np.ndarray, v: np.ndarray, scan: Scan) -> np.ndarray:
        """The QP: the input nearest u_nom that satisfies every beam's HOCBF row."""
        n = scan.ranges.shape[0]
        if self.solver is None or n != self.n_beams:
            self._setup(n, u_nom.shape[0])
        a1, a2 = self.cfg.alpha1, self.cfg.alpha2
        hit = scan.hit_mask
        dirs = np.column_stack([np.cos(scan.angles), np.sin(scan.angles)])
        points = scan.origin + np.where(hit, scan.ranges, 0.0)[:, None] * dirs
        rel = p - points
        h = np.einsum("ij,ij->i", rel, rel) - self.radius**2
        lower = -2.0 * (v @ v) - 2.0 * (a1 + a2) * (rel @ v) - a1 * a2 * h
        lower = np.where(hit, lower, -np.inf)
        coeff = np.where(hit[:, None], 2.0 * rel, 0.0)
        data = self._A_data
        data[self._perm[:, 0]] = coeff[:, 0]
        data[self._perm[:, 1]] = coeff[:, 1]
        bound = self.u_max if math.isfinite(self.u_max) else np.inf
        n_u = u_nom.shape[0]
        lo = np.concatenate([lower, np.full(n_u, -bound)])
        hi = np.concatenate([np.full(n, np.inf), np.full(n_u, bound)])
        self.solver.update(q=-u_nom, l=lo, u=hi, Ax=data)
        res = self.solver.solve(raise_error=False)
        if res.info.status_val not in (1, 2) or res.x is None or not np.all(np.isfinite(res.x)):
            # Infeasible (a deadlock or an input bound): brake as hard as allowed.
            self.infeasible += 1
            brake = np.zeros(n_u)
            brake[: self.m1] = -a1 * v
            return np.clip(brake, -bound, bound)
        return np.asarray(res.x, dtype=float)

    def report(self) -> dict[str, Any]:
        return {"qp_infeasible": self.infeasible}
