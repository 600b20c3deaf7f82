"""NMPC baseline (``nmpc``) with CasADi + IPOPT (optional extra ``mpc``): a short-horizon optimal
control problem on the double-integrator position model p̈ = a (the constrained position and
velocity from the plant's output maps; a = Bₐu, so u = Bₐ⁺a), obstacles from the current lidar
hits. Inputs that do not move the position (the omni robot's θ) follow the regulator (5).

Each solve (every ``period`` seconds, the input held in between) minimises
Σ‖p_k - carrot‖²·w_p + ‖u_k‖²·w_u + terminal ‖v_N‖²·w_v over N steps of length period, subject to
the dynamics, |uⱼ| <= u_max, and ‖p_k - hᵢ‖² >= r² for the ``n_obstacles`` hits nearest the robot
(padded with far-away points). The problem is built once with parameters and warm-started from
the previous solution. Parameters: N = 10, period 0.1 s (a 1 s horizon, about the regulator's
time constant), r = footprint + 0.3 m (so that the discs of neighbouring hits overlap into a
wall: 1° beams are 0.17 m apart at 10 m; smaller discs let the optimiser slip between hits),
the 24 nearest hits, |a| <= 3 m/s² and the plant's input limit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from safetrack.errors import InvalidParameterError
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
class NmpcController(SetsSetpoint):
    horizon: int = 10
    period: float = 0.1
    n_obstacles: int = 24
    extra_radius: float = 0.3
    lookahead: float = 1.5
    max_input: float = 3.0
    position_weight: float = 1.0
    input_weight: float = 0.05
    name: ClassVar[str] = "nmpc"

    def __post_init__(self) -> None:
        for key in ("horizon", "n_obstacles"):
            if getattr(self, key) < 1:
                raise InvalidParameterError(key, "must be >= 1", getattr(self, key), "")
        check_finite(self, ("period", "max_input", "position_weight"), strictly_positive=True)
        check_finite(self, ("input_weight", "extra_radius", "lookahead"), strictly_positive=False)

    def begin(self, context: LayerContext) -> NmpcRun:
        return NmpcRun(self, context)


class NmpcRun:
    def __init__(self, cfg: NmpcController, context: LayerContext) -> None:
        try:
            import casadi as ca
        except ImportError as exc:
            raise RuntimeError(
                "the NMPC baseline needs CasADi: pip install 'safetrack[mpc]'"
            ) from exc
        self.cfg = cfg
        self.design = context.design
        self.maps = context.maps
        self.m1 = context.maps.n_constrained
        if self.m1 != 2:
            raise InvalidParameterError(
                "safety.method", "nmpc needs a planar position (2 constrained outputs)", None, ""
            )
        self.dt = context.dt
        self.hold_steps = max(1, round(cfg.period / self.dt))
        self.u_max = min(cfg.max_input, float(context.input_limit))
        self._input_of_accel = np.linalg.pinv(self.maps.acceleration_input)
        self._free_inputs = ~np.any(self.maps.acceleration_input != 0.0, axis=0)
        self.radius = context.footprint_radius + cfg.extra_radius
        self.counter = 0
        self.u_last = np.zeros(self.design.system.n_inputs)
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

    def step(self, observation: Observation) -> SafetyCommand:
        x = observation.x
        g_ref = carrot_point(observation.path, observation.y, self.cfg.lookahead, self.m1)
        if self.counter % self.hold_steps == 0 and observation.scan is not None:
            started = time.perf_counter()
            self.u_last = self._solve(x, g_ref, observation.scan)
            self.solve_times.append(time.perf_counter() - started)
        self.counter += 1
        return SafetyCommand(g_ref, setpoint=g_ref, u_held=self.u_last.copy())

    def _solve(self, x: np.ndarray, g_ref: np.ndarray, scan: LaserScan) -> np.ndarray:
        p, v = self.maps.position @ x, self.maps.velocity @ x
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
        try:
            sol = self.opti.solve()
            u2 = np.asarray(sol.value(self.U[:, 0])).reshape(-1)
            self.opti.set_initial(self.X, sol.value(self.X))
            self.opti.set_initial(self.U, sol.value(self.U))
        except RuntimeError:
            # IPOPT failed (infeasible start or iteration limit): brake.
            self.failures += 1
            u2 = np.clip(-2.0 * v, -self.u_max, self.u_max)
        u = self._input_of_accel @ u2
        # Inputs that do not move the position (θ) follow the regulator to the carrot.
        u[self._free_inputs] = output_regulator_input(x, g_ref, self.design)[self._free_inputs]
        return u

    def report(self) -> dict[str, Any]:
        solves = np.array(self.solve_times) * 1e6 if self.solve_times else np.zeros(1)
        return {"nmpc_failures": self.failures, "nmpc_solve_median_us": float(np.median(solves))}
