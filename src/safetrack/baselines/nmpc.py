"""NMPC baseline with CasADi + IPOPT (optional extra ``mpc``): a short-horizon optimal control
problem on the double-integrator position model p̈ = u, obstacles from the current lidar hits.

Each solve (every ``period`` seconds, the input held in between) minimises
Σ‖p_k - carrot‖²·w_p + ‖u_k‖²·w_u + terminal ‖v_N‖²·w_v over N steps of length period, subject to
the dynamics, |uⱼ| <= u_max, and ‖p_k - hᵢ‖² >= r² for the ``n_obstacles`` hits nearest the robot
(padded with far-away points). The problem is built once with parameters and warm-started from
the previous solution. Parameters: N = 10, period 0.1 s (a 1 s horizon, about the regulator's
time constant), r = footprint + 0.3 m (so that the discs of neighbouring hits overlap into a
wall: 1° beams are 0.17 m apart at 10 m; smaller discs let the optimiser slip between hits),
the 24 nearest hits, u_max 3 m/s² unless the robot sets one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from safetrack.baselines.base import MethodCommand, carrot_point
from safetrack.sensor.lidar import Scan


@dataclass(frozen=True)
class NmpcController:
    horizon: int = 10
    period: float = 0.1
    n_obstacles: int = 24
    extra_radius: float = 0.3
    lookahead: float = 1.5
    max_input: float = 3.0
    position_weight: float = 1.0
    input_weight: float = 0.05
    name: str = "nmpc"

    def begin(self, loop: Any) -> NmpcRun:
        return NmpcRun(self, loop)


class NmpcRun:
    def __init__(self, cfg: NmpcController, loop: Any) -> None:
        try:
            import casadi as ca
        except ImportError as exc:
            raise RuntimeError(
                "the NMPC baseline needs CasADi: pip install 'safetrack[mpc]'"
            ) from exc
        self.cfg = cfg
        self.C = loop.design.system.C
        self.m1 = loop.config.n_constrained
        self.dt = loop.config.dt
        self.hold_steps = max(1, round(cfg.period / self.dt))
        limit = float(getattr(loop.plant, "max_acceleration", math.inf))
        self.u_max = min(cfg.max_input, limit)
        self.radius = loop.config.footprint_radius + cfg.extra_radius
        self.counter = 0
        self.u_last = np.zeros(self.C.shape[0])
        self.failures = 0
        self.solve_times: list[float] = []
        N, h = cfg.horizon, cfg.period
        opti = ca.Opti()
        X = opti.variable(4, N + 1)  # px, py, vx, vy
        U = opti.variable(2, N)
        x0 = opti.parameter(4)
        goal = opti.parameter(2)
        obstacles = opti.parameter(2, cfg.n_obstacles)
        cost = 0
        opti.subject_to(X[:, 0] == x0)
        for k in range(N):
            p, v, u = X[0:2, k], X[2:4, k], U[:, k]
            opti.subject_to(X[0:2, k + 1] == p + h * v + 0.5 * h * h * u)
            opti.subject_to(X[2:4, k + 1] == v + h * u)
            opti.subject_to(opti.bounded(-self.u_max, u, self.u_max))
            cost += cfg.position_weight * ca.sumsqr(X[0:2, k + 1] - goal)
            cost += cfg.input_weight * ca.sumsqr(u)
            for i in range(cfg.n_obstacles):
                opti.subject_to(ca.sumsqr(X[0:2, k + 1] - obstacles[:, i]) >= self.radius**2)
        cost += ca.sumsqr(X[2:4, N])
        opti.minimize(cost)
        opti.solver(
            "ipopt",
            {"print_time": False},
            {"print_level": 0, "max_iter": 100, "sb": "yes", "tol": 1e-4},
        )
        self.ca, self.opti = ca, opti
        self.X, self.U, self.x0, self.goal, self.obstacles = X, U, x0, goal, obstacles

    def step(self, t: float, x: np.ndarray, path: np.ndarray, observation: Any) -> MethodCommand:
        y = self.C @ x
        g_ref = carrot_point(path, y, self.cfg.lookahead, self.m1)
        if self.counter % self.hold_steps == 0 and isinstance(observation, Scan):
            started = time.perf_counter()
            self.u_last = self._solve(y, x, g_ref, observation)
            self.solve_times.append(time.perf_counter() - started)
        self.counter += 1
        return MethodCommand(g_ref, self.u_last.copy())

    def _solve(self, y: np.ndarray, x: np.ndarray, g_ref: np.ndarray, scan: Scan) -> np.ndarray:
        p, v = y[:2], x[[1, 3]]
        hits = scan.hits
        far = p + 1e3
        if len(hits):
            order = np.argsort(np.linalg.norm(hits - p, axis=1))[: self.cfg.n_obstacles]
            chosen = hits[order]
        else:
            chosen = np.zeros((0, 2))
        pad = np.repeat(far[None, :], self.cfg.n_obstacles - len(chosen), axis=0)
        obs = np.vstack([chosen, pad]).T
        self.opti.set_value(self.x0, np.concatenate([p, v]))
        self.opti.set_value(self.goal, g_ref[:2])
        self.opti.set_value(self.obstacles, obs)
        u = np.zeros(self.C.shape[0])
        try:
            sol = self.opti.solve()
            u2 = np.asarray(sol.value(self.U[:, 0])).reshape(-1)
            self.opti.set_initial(self.X, sol.value(self.X))
            self.opti.set_initial(self.U, sol.value(self.U))
        except RuntimeError:
            # IPOPT failed (infeasible start or iteration limit): brake.
            self.failures += 1
            u2 = np.clip(-2.0 * v, -self.u_max, self.u_max)
        u[:2] = u2
        # θ is unconstrained: regulate it to the reference directly.
        u[2] = -2.553 * (y[2] - g_ref[2]) - 1.9478 * x[5] if u.shape[0] > 2 else 0.0
        return u

    def report(self) -> dict[str, Any]:
        solves = np.array(self.solve_times) * 1e6 if self.solve_times else np.zeros(1)
        return {"nmpc_failures": self.failures, "nmpc_solve_median_us": float(np.median(solves))}
