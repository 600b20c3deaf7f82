"""Design of the output regulator: Theorem 1, Assumption 1, eq. (4), (5), (8) and Lemma 1."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numba
import numpy as np
import scipy.linalg as sla

from safetrack.errors import AssumptionViolatedError, DesignError
from safetrack.regulator.system import LTISystem, as_matrix

_TOL = 1e-9


def is_stabilizable(A: np.ndarray, B: np.ndarray, tol: float = _TOL) -> bool:
    """PBH test: rank [A - λI, B] = n for every eigenvalue λ of A with Re λ >= 0."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if lam.real >= -tol:
            M = np.hstack([A - lam * np.eye(n), B])
            if np.linalg.matrix_rank(M, tol=tol * max(1.0, np.abs(M).max())) < n:
                return False
    return True


def check_assumption_1(system: LTISystem) -> None:
    """Raise :class:`AssumptionViolatedError` unless (A, B) is stabilizable and rank (7) holds."""
    A, B, C = system.A, system.B, system.C
    n, m = system.n_states, system.n_outputs
    if not is_stabilizable(A, B):
        raise AssumptionViolatedError(
            "system",
            "Assumption 1 fails: (A, B) is not stabilizable (PBH test)",
            None,
            "every unstable mode of A must be reachable from B",
        )
    M = np.block([[A, B], [C, np.zeros((m, system.n_inputs))]])
    rank = np.linalg.matrix_rank(M)
    if rank != n + m:
        raise AssumptionViolatedError(
            "system",
            f"Assumption 1 fails: rank [[A, B], [C, 0]] = {rank}, eq. (7) needs n + m = {n + m}",
            None,
            "the outputs must be independently steerable to constant set points",
        )


def solve_regulator_equations(system: LTISystem) -> tuple[np.ndarray, np.ndarray]:
    """Solve eq. (4), 0 = AX + BU and 0 = CX - I, for X (n×m) and U (p×m)."""
    check_assumption_1(system)
    A, B, C = system.A, system.B, system.C
    n, p, m = system.n_states, system.n_inputs, system.n_outputs
    M = np.block([[A, B], [C, np.zeros((m, p))]])
    rhs = np.vstack([np.zeros((n, m)), np.eye(m)])
    sol, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    X, U = sol[:n], sol[n:]
    X[np.abs(X) < 1e-14] = 0.0
    U[np.abs(U) < 1e-14] = 0.0
    return X, U


def lqr_gain(system: LTISystem, state_weight: np.ndarray, input_weight: np.ndarray) -> np.ndarray:
    """LQR gain K with u = Kx (so A + BK is Hurwitz), from the continuous Riccati equation."""
    Qw = as_matrix(state_weight, "lqr.state_weight", (system.n_states, system.n_states))
    Rw = as_matrix(input_weight, "lqr.input_weight", (system.n_inputs, system.n_inputs))
    _require_spd(Rw, "lqr.input_weight")
    try:
        S = sla.solve_continuous_are(system.A, system.B, Qw, Rw)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(
            "lqr",
            f"the Riccati equation has no stabilizing solution ({exc})",
            None,
            "make the state weight positive semi-definite with (A, sqrt(Q)) detectable",
        ) from exc
    return -np.linalg.solve(Rw, system.B.T @ S)


def lyapunov_matrix(closed_loop: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """P solving (A + BK)ᵀP + P(A + BK) = -Q (the Lyapunov equation under eq. (8))."""
    P = sla.solve_continuous_lyapunov(closed_loop.T, -Q)
    return 0.5 * (P + P.T)


def lipschitz_constant(P: np.ndarray, C: np.ndarray) -> float:
    """Lemma 1: L = λmax^{1/2}(L⁻¹CᵀCL⁻ᵀ) with P = LLᵀ, so ‖C(x1 - x2)‖ <= L‖x1 - x2‖_P (9)."""
    P = np.asarray(P, dtype=float)
    C = np.asarray(C, dtype=float)
    chol = np.linalg.cholesky(P)
    Linv_Ct = sla.solve_triangular(chol, C.T, lower=True)
    return float(np.sqrt(np.max(np.linalg.eigvalsh(Linv_Ct.T @ Linv_Ct))))


def induced_p_norm(P: np.ndarray, X: np.ndarray) -> float:
    """sup ‖Xv‖_P / ‖v‖ = λmax^{1/2}(XᵀPX): how far a unit move of g moves x_g = Xg in P-norm."""
    return float(np.sqrt(max(np.max(np.linalg.eigvalsh(X.T @ P @ X)), 0.0)))


def _require_spd(M: np.ndarray, field: str) -> None:
    if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12):
        raise DesignError(field, "must be symmetric", M.tolist(), "use (M + Mᵀ)/2")
    if np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) <= 0:
        raise DesignError(field, "must be positive definite", M.tolist(), "all eigenvalues > 0")


@dataclass(frozen=True, eq=False)
class RegulatorDesign:
    """Everything the governor needs: K, X, U of (5), P and Q of (8), L of (9).

    ``x_gain`` is ‖X‖ measured from the output metric into the P-norm (used by the sampled-data
    guard of :mod:`safetrack.governor`).
    """

    system: LTISystem
    K: np.ndarray
    X: np.ndarray
    U: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    lipschitz: float
    x_gain: float

    @cached_property
    def closed_loop(self) -> np.ndarray:
        return self.system.A + self.system.B @ self.K

    @cached_property
    def feedforward(self) -> np.ndarray:
        """U - KX, the governor feed-forward gain of eq. (5)."""
        return self.U - self.K @ self.X

    def as_dict(self) -> dict[str, object]:
        return {
            "K": self.K.tolist(),
            "P": self.P.tolist(),
            "Q": self.Q.tolist(),
            "X": self.X.tolist(),
            "U": self.U.tolist(),
            "L": self.lipschitz,
        }


def design_output_regulator(
    system: LTISystem,
    K: np.ndarray | None = None,
    P: np.ndarray | None = None,
    Q: np.ndarray | None = None,
    lqr_state_weight: np.ndarray | None = None,
    lqr_input_weight: np.ndarray | None = None,
) -> RegulatorDesign:
    """Design the regulator of Theorem 1 and the Lyapunov function (8).

    K is used as given (checked Hurwitz) or designed by LQR from the weights (identity weights
    when neither is given). P is used as given (checked symmetric positive definite with
    (A+BK)ᵀP + P(A+BK) negative definite) or solved from Q (identity by default).
    """
    n, p = system.n_states, system.n_inputs
    X, U = solve_regulator_equations(system)
    if K is None:
        Qw = np.eye(n) if lqr_state_weight is None else lqr_state_weight
        Rw = np.eye(p) if lqr_input_weight is None else lqr_input_weight
        K = lqr_gain(system, Qw, Rw)
    else:
        K = np.array(as_matrix(K, "K", (p, n)))
    A_cl = system.A + system.B @ K
    max_real = float(np.max(np.linalg.eigvals(A_cl).real))
    if max_real >= 0:
        raise DesignError(
            "K",
            f"A + BK is not Hurwitz (largest eigenvalue real part {max_real:.4g})",
            None,
            "choose K so that A + BK is stable, or omit K to design it by LQR",
        )
    if P is None:
        Qm = np.eye(n) if Q is None else np.array(as_matrix(Q, "Q", (n, n)))
        _require_spd(Qm, "Q")
        P = lyapunov_matrix(A_cl, Qm)
    else:
        P = np.array(as_matrix(P, "P", (n, n)))
        _require_spd(P, "P")
        Qm = -(A_cl.T @ P + P @ A_cl)
        Qm = 0.5 * (Qm + Qm.T)
        if np.min(np.linalg.eigvalsh(Qm)) <= 0:
            raise DesignError(
                "P",
                "does not satisfy the Lyapunov inequality (A+BK)ᵀP + P(A+BK) < 0",
                None,
                "solve P from the Lyapunov equation for a positive definite Q",
            )
    for arr in (K, X, U, P, Qm):
        arr.setflags(write=False)
    return RegulatorDesign(
        system=system,
        K=K,
        X=X,
        U=U,
        P=P,
        Q=Qm,
        lipschitz=lipschitz_constant(P, system.C),
        x_gain=induced_p_norm(P, X),
    )


def saturation_distance_cap(
    design: RegulatorDesign,
    max_input: float,
    acceleration_map: np.ndarray | None = None,
    acceleration_limit: float = math.inf,
    velocity_map: np.ndarray | None = None,
    speed_limit: float = math.inf,
) -> float:
    """A distance cap that keeps the regulator inside the robot's limits: L·√V_max.

    On {V <= V_max} each |uᵢ| = |Kᵢx̄| <= √(V_max·KᵢP⁻¹Kᵢᵀ) (when U = 0, so u = Kx̄ and the
    equilibrium Xg is at rest); likewise the position's acceleration M_a x̄ (``acceleration_map``
    = Aₐ + BₐK of :class:`~safetrack.plant.base.OutputMaps`) and its velocity Pᵥx̄
    (``velocity_map``) are at most √V_max times the largest singular value of MP^{-1/2}.
    With the measured distance capped at L√V_max, ΔE >= 0 implies L²V <= d² <= L²V_max, so none
    of the limits is reached and the linear closed loop, hence the guarantee, stays valid.
    """
    if not np.allclose(design.U, 0.0):
        raise DesignError(
            "governor.saturation_aware",
            "needs U = 0 (u = Kx̄ at every set point)",
            None,
            "use it with plants whose regulator equations give U = 0",
        )
    Pinv = np.linalg.inv(design.P)
    v_max = math.inf
    if math.isfinite(max_input):
        gains = np.einsum("ij,jk,ik->i", design.K, Pinv, design.K)
        v_max = float(np.min(max_input**2 / gains))
    for M, limit in ((acceleration_map, acceleration_limit), (velocity_map, speed_limit)):
        if M is not None and math.isfinite(limit):
            worst = float(np.max(np.linalg.eigvalsh(M @ Pinv @ M.T)))
            v_max = min(v_max, limit**2 / worst)
    return design.lipschitz * math.sqrt(v_max)


@dataclass(frozen=True, eq=False)
class MovingEquilibrium:
    """The moving equilibrium of a governor with its own velocity (beyond the paper).

    For outputs that are double integrators (C B = 0, C A B of full row rank, U = 0), the state
    x_r = X g + X_v ġ with input F_a g̈ satisfies ẋ_r = A x_r + B F_a g̈ and y = C x_r = g: so
    u = K(x - X g - X_v ġ) + F_a g̈ gives ė = (A + BK)e for e = x - x_r, whatever g does, and a
    robot moving with the governor has e = 0 (steady motion costs nothing in V).
    """

    X_velocity: np.ndarray
    F_acceleration: np.ndarray


def velocity_equilibrium(system: LTISystem, X: np.ndarray) -> np.ndarray:
    """X_v (least squares) with A X_v = X and C X_v = 0: the state of a robot moving at unit
    output velocity with no error, for outputs that are double integrators (the callers check
    the residual when they need it to vanish)."""
    m = system.n_outputs
    stacked = np.vstack([system.A, system.C])
    rhs = np.vstack([X, np.zeros((m, m))])
    return np.linalg.lstsq(stacked, rhs, rcond=None)[0]


def moving_equilibrium(design: RegulatorDesign) -> MovingEquilibrium:
    """X_v with A X_v = X and C X_v = 0, and F_a with B F_a = X_v; raises
    :class:`DesignError` when the outputs are not double integrators (no such X_v, F_a)."""
    sys = design.system
    A, B, C = sys.A, sys.B, sys.C
    m = sys.n_outputs
    if not np.allclose(design.U, 0.0):
        raise DesignError(
            "safety.method",
            "the moving governor needs U = 0 (equilibria that need no input)",
            None,
            "use it with position outputs of a mechanical system",
        )
    Xv = velocity_equilibrium(sys, design.X)
    Fa, *_ = np.linalg.lstsq(B, Xv, rcond=None)
    scale = max(1.0, float(np.abs(design.X).max()))
    if not (
        np.allclose(A @ Xv, design.X, atol=1e-9 * scale)
        and np.allclose(C @ Xv, np.zeros((m, m)), atol=1e-9 * scale)
        and np.allclose(B @ Fa, Xv, atol=1e-9)
    ):
        raise DesignError(
            "safety.method",
            "the moving governor needs outputs that are double integrators (A X_v = X, C X_v = 0, "
            "B F_a = X_v solvable)",
            None,
            "use pbf for this system",
        )
    Xv[np.abs(Xv) < 1e-14] = 0.0
    Fa[np.abs(Fa) < 1e-14] = 0.0
    for arr in (Xv, Fa):
        arr.setflags(write=False)
    return MovingEquilibrium(Xv, Fa)


@dataclass(frozen=True, eq=False)
class SampledErrorBounds:
    """Bounds for the regulator (5) sampled with a zero-order hold of period dt.

    The error e = x - x_r obeys e(t_k + τ) = M(τ) e_k with M(τ) = e^{Aτ} + ∫₀^τ e^{As}ds·B·K (the
    governor's g̈ is fed forward, so it cancels). ``P`` solves Mᵀ P M - P = -Q·dt (M = M(dt)),
    so V_k = e_kᵀ P e_k never increases. For τ in [0, dt] and every later period:
    ‖P₁C e‖ <= ``position``·√V_k, ‖P₁CA e‖ <= ``velocity``·√V_k, and the held input's error
    part ‖(K e_k)_j‖ <= ``input``[j]·√V_k; ``planar_input`` bounds the norm of its first m₁ rows.
    """

    P: np.ndarray
    position: float
    velocity: float
    input: np.ndarray
    planar_input: float
    contraction: float


def zero_order_hold(system: LTISystem, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{Aτ}, ∫₀^τ e^{As} ds·B): the exact maps of the state and of an input held over τ."""
    n, p = system.n_states, system.n_inputs
    aug = np.zeros((n + p, n + p))
    aug[:n, :n] = system.A
    aug[:n, n:] = system.B
    E = sla.expm(aug * tau)
    return E[:n, :n], E[:n, n:]


def error_hold_map(design: RegulatorDesign, tau: float) -> np.ndarray:
    """M(τ) = e^{Aτ} + ∫₀^τ e^{As} ds·B·K: the moving governor's error τ after a sample, under
    the input held from it."""
    Phi, Gamma = zero_order_hold(design.system, tau)
    return Phi + Gamma @ design.K


def sampled_error_bounds(
    design: RegulatorDesign, position_map: np.ndarray, velocity_map: np.ndarray, dt: float
) -> SampledErrorBounds:
    """:class:`SampledErrorBounds` for the design under a zero-order hold of period ``dt``.

    The suprema over τ are taken on a grid of 200 points and widened by 1 % (M(τ) is smooth and
    changes by far less than 1 % between grid points for dt well below the closed-loop time
    constants; the check is that M(dt) contracts in the P-norm)."""
    K = design.K

    def hold_map(tau: float) -> np.ndarray:
        return error_hold_map(design, tau)

    M = hold_map(dt)
    radius = float(np.max(np.abs(np.linalg.eigvals(M))))
    contraction = math.inf
    if radius < 1.0:
        P = sla.solve_discrete_lyapunov(M.T, design.Q * dt)
        P = 0.5 * (P + P.T)
        chol = np.linalg.cholesky(P)
        inv_sqrt = np.linalg.inv(chol).T  # ‖Z e‖ <= ‖Z inv_sqrt‖·√(eᵀPe)
        contraction = float(np.linalg.norm(chol.T @ M @ inv_sqrt, 2))
    if not contraction <= 1.0 + 1e-12:
        raise DesignError(
            "simulation.dt",
            f"the regulator sampled with a hold of {dt:g} s is not stable (spectral radius "
            f"{radius:.4g})",
            dt,
            "lower dt",
        )
    pos = vel = 0.0
    for tau in np.linspace(0.0, dt, 200):
        Mt = hold_map(float(tau)) @ inv_sqrt
        pos = max(pos, float(np.linalg.norm(position_map @ Mt, 2)))
        vel = max(vel, float(np.linalg.norm(velocity_map @ Mt, 2)))
    KM = K @ inv_sqrt
    m1 = position_map.shape[0]
    P.setflags(write=False)
    return SampledErrorBounds(
        P=P,
        position=1.01 * pos,
        velocity=1.01 * vel,
        input=np.linalg.norm(KM, axis=1),
        planar_input=float(np.linalg.norm(KM[:m1], 2)),
        contraction=contraction,
    )


@dataclass(frozen=True)
class DisturbanceTube:
    """What a bounded planar acceleration error ‖f(t)‖ <= D (a disturbance, or the input-gain
    error (γ − 1)·u) can add to the moving governor's error e = x − x_r at any later time, per
    unit D (docs/moving_governor.md, "robust tube"): the error's position part by at most
    ``position``·D, its velocity part by ``velocity``·D, and the held input's error part
    ‖K₁e_j‖ by ``input``·D — sums of the sampled loop's impulse responses, so the forced
    response of every future disturbance together, beside the free response from e_k."""

    position: float
    velocity: float
    input: float
    #: The free response of a unit planar position offset (a pose estimate's error in the
    #: error the regulator sees): sup over later times of its position, velocity and input parts.
    offset_position: float = 0.0
    offset_velocity: float = 0.0
    offset_input: float = 0.0


@dataclass(frozen=True)
class FreeResponse:
    """The exact free response of the sampled error loop, for bounds on a given e_k:
    ``stack`` holds Z·M(τ)·M^j for j < J and 9 τ in [0, dt] (rows: position, velocity of the
    constrained outputs, then K₁ at τ = 0 only) and ``tail`` (c_p, c_v, κ)·ρ^J, so that
    sup over later times of ‖Z e‖ <= max over the stack's blocks of ‖block·e_k‖ + tail·√V_k."""

    stack: np.ndarray  # (J·9, 2·m₁, n) position and velocity rows, then (J, m₁, n) input rows
    inputs: np.ndarray
    m1: int
    tail: np.ndarray
    #: The largest spectral norm of the blocks from each one on (the blocks decay as M^j):
    #: once it times ‖e‖ is below what is found, no later block can be larger.
    stack_rest: np.ndarray = field(default_factory=lambda: np.zeros(0))
    inputs_rest: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def bounds(self, e: np.ndarray, root_v: float) -> tuple[float, float, float]:
        """(sup position error, sup velocity error, sup ‖K₁e_j‖) over every later time."""
        pos, vel, inp = _largest_rows(
            self.stack,
            self.inputs,
            np.asarray(e, dtype=float),
            self.m1,
            self.stack_rest,
            self.inputs_rest,
        )
        return (
            pos * 1.0 + float(self.tail[0]) * root_v,
            vel + float(self.tail[1]) * root_v,
            inp + float(self.tail[2]) * root_v,
        )


@numba.njit(cache=True)
def _largest_rows(
    stack: np.ndarray,
    inputs: np.ndarray,
    e: np.ndarray,
    m1: int,
    stack_rest: np.ndarray,
    inputs_rest: np.ndarray,
) -> tuple[float, float, float]:
    """max over blocks of ‖block[:m₁]·e‖, ‖block[m₁:]·e‖ and of ‖input block·e‖, in one pass
    (per step, the free response's 9000 blocks; no temporaries), stopping where the rest's
    norm bound (``*_rest``, empty: none) cannot reach the largest found (so the same maxima)."""
    pos = vel = inp = 0.0
    n = e.shape[0]
    e2 = 0.0
    for c in range(n):
        e2 += e[c] * e[c]
    # Squared bounds widened by 10⁻⁹ so that rounding in a skipped block cannot matter.
    scale = e2 * (1.0 + 1e-9)
    for b in range(stack.shape[0]):
        if stack_rest.shape[0] > 0 and stack_rest[b] * stack_rest[b] * scale < min(pos, vel):
            break
        p = v = 0.0
        for r in range(stack.shape[1]):
            x = 0.0
            for c in range(n):
                x += stack[b, r, c] * e[c]
            if r < m1:
                p += x * x
            else:
                v += x * x
        pos, vel = max(pos, p), max(vel, v)
    for b in range(inputs.shape[0]):
        if inputs_rest.shape[0] > 0 and inputs_rest[b] * inputs_rest[b] * scale < inp:
            break
        u = 0.0
        for r in range(inputs.shape[1]):
            x = 0.0
            for c in range(n):
                x += inputs[b, r, c] * e[c]
            u += x * x
        inp = max(inp, u)
    return math.sqrt(pos), math.sqrt(vel), math.sqrt(inp)


def free_response(
    design: RegulatorDesign,
    bounds: SampledErrorBounds,
    position_map: np.ndarray,
    velocity_map: np.ndarray,
    dt: float,
    horizon: int = 1000,
) -> FreeResponse:
    """:class:`FreeResponse` over ``horizon`` periods (its tail by the P-norm contraction).
    Suprema over τ on 9 points, widened by 1 % as :func:`sampled_error_bounds`."""
    sys = design.system
    n = sys.n_states
    K = design.K
    m1 = position_map.shape[0]

    def hold_map(tau: float) -> np.ndarray:
        return error_hold_map(design, tau)

    M = hold_map(dt)
    Z = np.vstack([position_map, velocity_map])
    ZM = np.stack([Z @ hold_map(float(t)) for t in np.linspace(0.0, dt, 9)])  # (9, 2m1, n)
    blocks, inputs = [], []
    power = np.eye(n)
    for _ in range(horizon):
        blocks.append(ZM @ power)
        inputs.append(K[:m1] @ power)
        power = M @ power
    stack = 1.01 * np.concatenate(blocks)
    input_stack = 1.01 * np.stack(inputs)
    rho = bounds.contraction
    tail = np.array([bounds.position, bounds.velocity, bounds.planar_input]) * rho**horizon
    return FreeResponse(stack, input_stack, m1, tail, _rest_norms(stack), _rest_norms(input_stack))


def _rest_norms(blocks: np.ndarray) -> np.ndarray:
    """For each block, the largest spectral norm of it and every later one (widened by 10⁻⁹)."""
    norms = np.linalg.norm(blocks, ord=2, axis=(1, 2)) * (1.0 + 1e-9)
    return np.maximum.accumulate(norms[::-1])[::-1].copy()


def disturbance_tube(
    design: RegulatorDesign,
    bounds: SampledErrorBounds,
    position_map: np.ndarray,
    velocity_map: np.ndarray,
    channel: np.ndarray,
    dt: float,
    delay: float = 0.0,
) -> DisturbanceTube:
    """:class:`DisturbanceTube` for a disturbance entering as ẋ += ``channel``·f(t), the
    regulator acting on a state predicted over a control ``delay`` [s] from the inputs in
    flight (so a push acts open-loop for up to dt + delay before the regulator answers it).

    A disturbance over period j reaches the next sample as Δ_j = ∫ e^{A(dt−s)}·channel·f(s) ds
    and then evolves by M = M(dt); between samples by M(τ). So the position part at any time is
    bounded by ∫₀^dt ‖P₁C e^{At}·channel‖ dt (the current period) plus
    Σ_i ∫ sup_τ ‖P₁C M(τ) M^i e^{At}·channel‖ dt, likewise the velocity, and the input by
    Σ_i ∫ ‖K₁ M^i e^{At}·channel‖ dt. Integrals by the trapezoid rule on 41 points, suprema on
    9 τ and widened by 2 %; the sum runs until its tail, bounded by the P-norm contraction, is
    below 10⁻³ of it, and the tail is added."""
    sys = design.system
    A, K = sys.A, design.K
    m1 = position_map.shape[0]

    def hold_map(tau: float) -> np.ndarray:
        return error_hold_map(design, tau)

    def trapezoid(start: float, stop: float, count: int) -> tuple[np.ndarray, np.ndarray]:
        nodes = np.linspace(start, stop, count)
        w = np.full(nodes.shape, (stop - start) / (count - 1))
        w[[0, -1]] *= 0.5
        return nodes, w

    # Until the regulator answers (dt + delay at most): open loop.
    open_times, open_weights = trapezoid(0.0, dt + delay, 41 + int(40 * delay / dt))
    open_kernels = np.stack([sla.expm(A * float(t)) @ channel for t in open_times])
    # What reaches the sample at which the answer is applied, pushed s before it: e^{As}.
    times, weights = trapezoid(delay, delay + dt, 41)
    kernels = np.stack([sla.expm(A * float(t)) @ channel for t in times])  # (q, n, c)
    taus = [hold_map(float(t)) for t in np.linspace(0.0, dt, 9)]
    M = hold_map(dt)

    taus_stack = np.stack(taus)  # (t, n, n)

    def norms(Z: np.ndarray, X: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.einsum("rn,qnc->qrc", Z, X), ord=2, axis=(1, 2))

    def worst(Z: np.ndarray, X: np.ndarray) -> float:
        """∫ sup_τ ‖Z M(τ) X(t)‖ dt."""
        ZM = np.einsum("rn,tnm->trm", Z, taus_stack)
        values = np.linalg.norm(np.einsum("trm,qmc->tqrc", ZM, X), ord=2, axis=(2, 3))
        return float(weights @ values.max(axis=0))

    def worst_at(Z: np.ndarray, X: np.ndarray) -> float:
        """sup_τ ‖Z M(τ) X‖ for one matrix X (shaped (1, n, c))."""
        ZM = np.einsum("rn,tnm->trm", Z, taus_stack)
        return float(np.linalg.norm(np.einsum("trm,qmc->tqrc", ZM, X), ord=2, axis=(2, 3)).max())

    position = float(open_weights @ norms(position_map, open_kernels))
    velocity = float(open_weights @ norms(velocity_map, open_kernels))
    chol = np.linalg.cholesky(bounds.P)
    growth = float(weights @ norms(chol.T, kernels))
    K1 = K[:m1]
    sums = np.zeros(3)
    X = kernels
    rho = bounds.contraction
    scale = np.array([bounds.position, bounds.velocity, bounds.planar_input])
    tail = math.inf
    for i in range(1, 200_001):
        inputs = float(weights @ norms(K1, X))
        sums += [worst(position_map, X), worst(velocity_map, X), inputs]
        X = np.einsum("nm,qmc->qnc", M, X)
        # What the sum leaves out: ‖Z M^j Δ‖ <= c_Z·ρ^j·‖Δ‖_P for j >= i, a geometric tail.
        tail = growth * rho**i / (1.0 - rho) if rho < 1.0 else math.inf
        if np.all(scale * tail <= 1e-3 * sums):
            break
    # A unit position offset δ (columns of P₁ᵀ): sup_j of Z M(τ) M^j δ, j to where the P-norm
    # bound of the rest, c_Z·ρ^j·‖δ‖_P, is below what is found.
    offset = position_map.T[None, :, :]
    offset_norm = float(np.linalg.norm(chol.T @ position_map.T, 2))
    sups = np.zeros(3)
    for j in range(200_001):
        sups = np.maximum(
            sups, [worst_at(position_map, offset), worst_at(velocity_map, offset), 0.0]
        )
        sups[2] = max(sups[2], float(np.linalg.norm(K1 @ offset[0], 2)))
        offset = np.einsum("nm,qmc->qnc", M, offset)
        rest = scale * offset_norm * rho ** (j + 1)
        if np.all(rest <= sups):
            break
    return DisturbanceTube(
        position=1.02 * (position + sums[0] + bounds.position * tail),
        velocity=1.02 * (velocity + sums[1] + bounds.velocity * tail),
        input=1.02 * (sums[2] + bounds.planar_input * tail),
        offset_position=1.02 * float(sups[0]),
        offset_velocity=1.02 * float(sups[1]),
        offset_input=1.02 * float(sups[2]),
    )


def speed_cost_design(
    system: LTISystem,
    n_constrained: int,
    decay_rate: float = 0.5,
    input_limit: float = math.inf,
    distance: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """K and P chosen by a small SDP (cvxpy + Clarabel) so that steady motion costs as little
    as possible in the PBF (10): minimise the speed cost max_{‖v‖=1} L²·V(x̄ = X_v v) — how much
    of the certified distance a robot moving at unit speed with no position error uses up.

    With Q = P⁻¹ and Y = KQ (the usual change of variables): L <= 1 by C Q Cᵀ ≼ I (Lemma 1),
    X_vᵀ Q⁻¹ X_v ≼ t·I by a Schur complement, a decay rate α of V by
    AQ + QAᵀ + BY + YᵀBᵀ + 2αQ ≼ 0, and, with an input limit ū, |uⱼ| = |Kⱼx̄| <= ū on
    {V <= ``distance``²} by [[ū²/distance², Yⱼ], [Yⱼᵀ, Q]] ⪰ 0 (that is {L√V <= distance} when,
    as at the optimum, L = 1). Needs the ``sdp`` extra.
    """
    try:
        import cvxpy as cp
    except ImportError as exc:
        raise DesignError(
            "controller.K",
            "'sdp' needs cvxpy",
            None,
            "pip install 'safetrack[sdp]'",
        ) from exc
    A, B, C = system.A, system.B, system.C
    n, p = system.n_states, system.n_inputs
    X, _ = solve_regulator_equations(system)
    Xv = velocity_equilibrium(system, X)[:, :n_constrained]
    Q = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((p, n))
    t = cp.Variable()
    m = C.shape[0]
    lyap = A @ Q + Q @ A.T + B @ Y + Y.T @ B.T + 2.0 * decay_rate * Q
    cons = [
        Q >> 1e-6 * np.eye(n),
        C @ Q @ C.T << np.eye(m),
        0.5 * (lyap + lyap.T) << 0,
        cp.bmat([[t * np.eye(n_constrained), Xv.T], [Xv, Q]]) >> 0,
    ]
    if math.isfinite(input_limit):
        bound = (input_limit / distance) ** 2
        for j in range(p):
            cons.append(
                cp.bmat([[np.array([[bound]]), Y[j : j + 1, :]], [Y[j : j + 1, :].T, Q]]) >> 0
            )
    problem = cp.Problem(cp.Minimize(t), cons)
    problem.solve(solver=cp.CLARABEL)
    if problem.status not in ("optimal", "optimal_inaccurate") or Q.value is None:
        raise DesignError(
            "controller.K",
            f"the speed-cost SDP has no solution ({problem.status})",
            None,
            "lower the decay rate or raise the input limit",
        )
    Qv = 0.5 * (Q.value + Q.value.T)
    P = np.linalg.inv(Qv)
    K = Y.value @ P
    return K, 0.5 * (P + P.T)
