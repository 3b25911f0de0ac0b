"""Condensed tracking QPs and the exact fast solvers behind MPC and MPCMB.

**The problem.** A stage problem has ``S`` stages; stage ``i`` applies the input
``u_i`` through its own model ``x_{i+1} = A_i x_i + B_i u_i`` (MPCMB mixes a
fine and a coarse sampling period), the inputs are blocked moves ``u = T m``
(``T`` is ``S × n_m``; MPC has ``T = I``), and the cost is paper eq. (4) with
per-stage weights::

    J(m) = (x_0 - x̄_0)ᵀQ(x_0 - x̄_0)
         + Σ_{i=1}^{S} w_i (x_i - x̄_i)ᵀ Q (x_i - x̄_i) + Σ_{i=0}^{S-1} ρ_i u_iᵀ R u_i
    s.t. |u_i| ≤ u_max (i < S),   |x_i| ≤ x_max elementwise (1 ≤ i ≤ S).

``x̄_i`` is row ``sample_index[i]`` of the controller's window. The state at
``i = 0`` is given, so its term is a constant and it carries no constraint.

**Condensing** (offline): ``X = Φ x_0 + Γ m`` and ``J = mᵀHm + 2fᵀm + c`` with
``H = Σ_i w_i Γ_iᵀ Q Γ_i + Tᵀ diag(ρ R) T`` and
``f = Σ_i w_i Γ_iᵀ Q (Φ_i x_0 - x̄_i)``. With ``m* = -H⁻¹ f`` the unconstrained
optimum and ``δ = m - m*`` the QP is ``min ½ δᵀ H δ`` subject to the boxes
shifted by ``m*`` and ``X* = Φ x_0 + Γ m*``: only the bounds change per step,
so one daqp workspace set up offline serves every step.

**Exact fast path** (``BoxQpSolver``): (1) if ``m*`` and ``X*`` satisfy every
constraint, ``δ = 0`` is optimal; (2) otherwise solve the relaxation with only
the input boxes (simple bounds, cheap); if its plan satisfies the state boxes
it is optimal for the full problem (a relaxation's optimum that is feasible is
optimal); (3) otherwise solve the full QP with the state rows.

**Unconstrained optimum at N = 800** (``FiniteHorizonTracker``), without an
``O(N²)`` product: Anderson & Moore's tracking sweep with the *stationary*
DARE solution ``P``, ``K = G P A``, ``G = (BᵀPB + R)⁻¹Bᵀ``, ``A_K = A - BK``::

    u_i = -K x_i + G σ_{i+1},   σ_i = Q x̄_i + A_Kᵀ σ_{i+1}   (1 ≤ i < N),
    σ_N = (P - Q_N) x_N + Q_N x̄_N       (the terminal condition λ_N = Q_N(x_N - x̄_N)).

Split ``σ_i = σ⁰_i + (A_Kᵀ)^{N-i} σ_N`` with ``σ⁰_N = 0``; ``σ⁰`` and the
closed-loop rollout driven by it are linear time-invariant filters (run in C by
``scipy.signal.lfilter``, backwards and forwards, both stable), and the two
unknowns of ``σ_N`` follow from ``(I - (P - Q_N)Ψ_N) σ_N = (P - Q_N) x⁰_N + Q_N x̄_N``
where ``x_i = x⁰_i + Ψ_i σ_N``. This is exact (it is the KKT system of the QP,
solved by superposition), O(N) per step, and needs no Hessian, whose condition
number at N = 800 is about 1e5 (raw inputs) — benign for daqp at 1e-9.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import daqp
import numpy as np
import scipy.linalg
import scipy.signal
from numpy.typing import NDArray

from groundstation.control.controller import ControllerKind, ControlOutput, ControlStatus
from groundstation.errors import DesignError

logger = logging.getLogger(__name__)

DAQP_PRIMAL_TOL = 1e-9
"""daqp's primal feasibility tolerance. DESIGN.md §9: the default 1e-6 moved u_0 by 1e-2 when
the active set changed; 1e-9 did not."""

_DAQP_ACTIVE = 1  # daqp constraint-state bits (the ``sense`` array)
_DAQP_LOWER = 2

FEASIBILITY_TOL = 1e-9
"""Slack [same units as the constraint] with which a candidate plan is accepted as feasible
(the solver's own primal tolerance)."""


@dataclass(frozen=True)
class StageProblem:
    """The stage QP of this module's docstring (one axis, state ``[p, v]``, scalar input)."""

    A: NDArray[np.float64] = field(repr=False)  # (S, 2, 2) stage models
    B: NDArray[np.float64] = field(repr=False)  # (S, 2, 1)
    Q: NDArray[np.float64]  # (2, 2) state weight [1/m², s²/m²]
    R: float  # input weight [s⁴/m²]
    state_weight: NDArray[np.float64] = field(repr=False)  # (S,) w_i on x_1 … x_S (w_S terminal)
    input_weight: NDArray[np.float64] = field(repr=False)  # (S,) ρ_i on u_0 … u_{S-1}
    blocking: NDArray[np.float64] = field(repr=False)  # (S, n_m) u = T m, entries 0/1
    sample_index: NDArray[np.intp] = field(repr=False)  # (S+1,) window row of x̄_i
    stage_duration: NDArray[np.float64] = field(repr=False)  # (S,) [s] length of stage i
    x_max: NDArray[np.float64]  # (2,) [m, m/s] |x_i| ≤ x_max
    u_max: float  # [m/s²] |u_i| ≤ u_max

    @property
    def stages(self) -> int:
        """S."""
        return int(self.A.shape[0])

    @property
    def moves(self) -> int:
        """n_m, the number of decision variables."""
        return int(self.blocking.shape[1])

    @property
    def window_rows(self) -> int:
        """Rows of the reference window the problem reads (``max(sample_index) + 1``)."""
        return int(self.sample_index[-1]) + 1

    @property
    def times(self) -> NDArray[np.float64]:
        """(S+1,) [s] time of each predicted state from now."""
        return np.concatenate(([0.0], np.cumsum(self.stage_duration)))

    def references(self, window: NDArray[np.float64]) -> NDArray[np.float64]:
        """x̄_0 … x̄_S: (S+1, 2) rows of the window at the sample indices."""
        return window[self.sample_index]

    def rollout(self, x0: NDArray[np.float64], moves: NDArray[np.float64]) -> NDArray[np.float64]:
        """Predicted states x_0 … x_S (S+1, 2) by direct simulation (no condensing)."""
        u = self.blocking @ moves
        X = np.empty((self.stages + 1, 2))
        X[0] = x0
        for i in range(self.stages):
            X[i + 1] = self.A[i] @ X[i] + self.B[i, :, 0] * u[i]
        return X

    def cost(
        self, x0: NDArray[np.float64], window: NDArray[np.float64], moves: NDArray[np.float64]
    ) -> float:
        """J(m) of paper eq. (4) (x_0 term included), evaluated by simulation."""
        X = self.rollout(x0, moves)
        E = X - self.references(window)
        q = np.einsum("ij,jk,ik->i", E, self.Q, E)
        u = self.blocking @ moves
        return float(q[0] + self.state_weight @ q[1:] + self.R * (self.input_weight @ u**2))

    def violation(self, x0: NDArray[np.float64], moves: NDArray[np.float64]) -> float:
        """Largest constraint violation of a plan (≤ 0 when feasible) [m, m/s or m/s²]."""
        X = self.rollout(x0, moves)
        u = self.blocking @ moves
        return float(max(np.max(np.abs(u)) - self.u_max, np.max(np.abs(X[1:]) - self.x_max)))


@dataclass(frozen=True)
class Condensed:
    """``X = Φ x_0 + Γ m`` and ``J = mᵀHm + 2fᵀm + c``, ``f = F_x x_0 - F_r vec(x̄_0 … x̄_S)``."""

    Phi: NDArray[np.float64] = field(repr=False)  # (S+1, 2, 2)
    Gamma: NDArray[np.float64] = field(repr=False)  # (S+1, 2, n_m)
    H: NDArray[np.float64] = field(repr=False)  # (n_m, n_m) symmetric positive definite
    Fx: NDArray[np.float64] = field(repr=False)  # (n_m, 2)
    Fr: NDArray[np.float64] = field(repr=False)  # (n_m, 2(S+1))

    @property
    def state_rows(self) -> NDArray[np.float64]:
        """Γ rows of x_1 … x_S stacked as [p_1, v_1, p_2, …]: (2S, n_m)."""
        return self.Gamma[1:].reshape(-1, self.Gamma.shape[2])

    def condition_number(self) -> float:
        """cond₂(H)."""
        return float(np.linalg.cond(self.H))

    def optimum_rows(
        self, rows: NDArray[np.intp] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(K_x, K_r)`` with ``m*[rows] = K_x x_0 + K_r vec(x̄_0 … x̄_S)`` (all rows if None)."""
        n = self.H.shape[0]
        try:
            chol = scipy.linalg.cho_factor(self.H)
        except np.linalg.LinAlgError as exc:
            raise DesignError(f"the condensed MPC Hessian is not positive definite: {exc}") from exc
        if rows is None:
            return -scipy.linalg.cho_solve(chol, self.Fx), scipy.linalg.cho_solve(chol, self.Fr)
        E = np.zeros((n, len(rows)))
        E[rows, np.arange(len(rows))] = 1.0
        Z = scipy.linalg.cho_solve(chol, E)  # columns of H⁻¹ (H symmetric)
        return -Z.T @ self.Fx, Z.T @ self.Fr


def condense(problem: StageProblem) -> Condensed:
    """Condense a stage problem (offline; O(S n_m²))."""
    S, n = problem.stages, problem.moves
    Phi = np.empty((S + 1, 2, 2))
    Gamma = np.zeros((S + 1, 2, n))
    Phi[0] = np.eye(2)
    for i in range(S):
        Phi[i + 1] = problem.A[i] @ Phi[i]
        Gamma[i + 1] = problem.A[i] @ Gamma[i] + problem.B[i] @ problem.blocking[i : i + 1]
    Q = problem.Q
    w = problem.state_weight
    # Weighted rows for x_1..x_S: WΓ_i = w_i Q Γ_i (BLAS products: S n_m² is 5e8 at N = 800).
    G1 = Gamma[1:]  # (S, 2, n)
    WG = w[:, None, None] * np.matmul(Q, G1)
    T = problem.blocking
    H = G1.reshape(-1, n).T @ WG.reshape(-1, n) + problem.R * (T.T * problem.input_weight) @ T
    H = 0.5 * (H + H.T)
    # f = Σ_i Γ_iᵀ w_i Q (Φ_i x_0 - x̄_i): ∂f/∂x_0 = Fx, ∂f/∂x̄_i = -(w_i Q Γ_i)ᵀ (i ≥ 1).
    Fx = WG.reshape(-1, n).T @ Phi[1:].reshape(-1, 2)  # (n, 2)
    Fr = np.zeros((n, S + 1, 2))
    Fr[:, 1:, :] = np.transpose(WG, (2, 0, 1))
    return Condensed(Phi=Phi, Gamma=Gamma, H=H, Fx=Fx, Fr=Fr.reshape(n, -1))


@dataclass(frozen=True)
class FiniteHorizonTracker:
    """Exact unconstrained optimum of the N-step LTI tracking problem (module docstring).

    Cost ``Σ_{i=1}^{N-1} (x_i - x̄_i)ᵀQ(x_i - x̄_i) + (x_N - x̄_N)ᵀQ_N(x_N - x̄_N)
    + Σ_{i=0}^{N-1} uᵢᵀRuᵢ`` for ``x⁺ = A x + B u``; ``solve`` costs O(N).
    """

    N: int
    K: NDArray[np.float64] = field(repr=False)  # (2,) stationary gain, u = -K x + …
    Q: NDArray[np.float64] = field(repr=False)  # (2, 2)
    Q_N: NDArray[np.float64] = field(repr=False)  # (2, 2) terminal weight
    P_minus_QN: NDArray[np.float64] = field(repr=False)  # (2, 2)
    back_num: tuple[NDArray[np.float64], NDArray[np.float64]] = field(repr=False)
    back_den: NDArray[np.float64] = field(repr=False)  # (3,) det(zI - A_Kᵀ) in z⁻¹
    fwd_num: tuple[NDArray[np.float64], NDArray[np.float64]] = field(repr=False)
    fwd_den: NDArray[np.float64] = field(repr=False)  # (3,)
    powers: NDArray[np.float64] = field(repr=False)  # (2(N+1), 2) stacked A_K^i
    Psi: NDArray[np.float64] = field(repr=False)  # (2(N+1), 2) ∂x_i/∂σ_N stacked
    Upsilon: NDArray[np.float64] = field(repr=False)  # (N, 2) ∂u_i/∂σ_N
    terminal_inverse: NDArray[np.float64] = field(repr=False)  # (2, 2) (I - (P-Q_N)Ψ_N)⁻¹

    @classmethod
    def design(
        cls,
        *,
        A: NDArray[np.float64],
        B: NDArray[np.float64],
        Q: NDArray[np.float64],
        R: float,
        Q_N: NDArray[np.float64],
        N: int,
    ) -> FiniteHorizonTracker:
        Rm = np.array([[float(R)]])
        try:
            P = scipy.linalg.solve_discrete_are(A, B, Q, Rm)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"the DARE has no stabilising solution: {exc}") from exc
        G = np.linalg.solve(B.T @ P @ B + Rm, B.T)  # (1, 2)
        K = G @ P @ A  # (1, 2)
        AK = A - B @ K
        AKt = AK.T
        # Backward filter, reversed time: y_i = G σ⁰_{i+1} = Σ_{d≥0} G (A_Kᵀ)^d Q x̄_{i+1+d};
        # state s⁺ = A_Kᵀ s + e, output G s⁺ = G A_Kᵀ s + G e, input e = Q x̄. Fold Q in.
        nums = []
        den_b = None
        for j in range(2):
            num, den_b = scipy.signal.ss2tf(AKt, np.eye(2)[:, [j]], G @ AKt, G[:, [j]])
            nums.append(num[0])
        back = tuple(Q[j, 0] * nums[0] + Q[j, 1] * nums[1] for j in range(2))
        # Forward filter: zero-state response of x⁺ = A_K x + B k to the scalar feedforward.
        fnum, den_f = scipy.signal.ss2tf(AK, B, np.eye(2), np.zeros((2, 1)))
        powers = np.empty((N + 1, 2, 2))
        powers[0] = np.eye(2)
        for i in range(N):
            powers[i + 1] = AK @ powers[i]
        # σ_N enters k_i through G (A_Kᵀ)^{N-1-i}; its state response Ψ_i by the same loop.
        ups_k = np.empty((N, 2))
        m = G.reshape(-1)
        for i in range(N - 1, -1, -1):
            ups_k[i] = m
            m = m @ AKt
        Psi = np.zeros((N + 1, 2, 2))
        for i in range(N):
            Psi[i + 1] = AK @ Psi[i] + B @ ups_k[i : i + 1]
        Upsilon = ups_k - np.einsum("j,ijk->ik", K[0], Psi[:N])
        PmQ = P - Q_N
        M = np.eye(2) - PmQ @ Psi[N]
        if np.linalg.cond(M) > 1e10:
            raise DesignError("the terminal condition of the tracking sweep is singular")
        return cls(
            N=N,
            K=K.reshape(-1),
            Q=np.array(Q, dtype=float),
            Q_N=np.array(Q_N, dtype=float),
            P_minus_QN=PmQ,
            back_num=(np.asarray(back[0]), np.asarray(back[1])),
            back_den=np.asarray(den_b),
            fwd_num=(fnum[0], fnum[1]),
            fwd_den=np.asarray(den_f),
            powers=powers.reshape(-1, 2),
            Psi=Psi.reshape(-1, 2),
            Upsilon=Upsilon,
            terminal_inverse=np.linalg.inv(M),
        )

    def solve(
        self, x0: NDArray[np.float64], refs: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Unconstrained optimum: inputs (N,) and states (N+1, 2) for x̄_0 … x̄_N = refs (N+1, 2)."""
        N = self.N
        lf = scipy.signal.lfilter
        rev = refs[N - 1 : 0 : -1]  # x̄_{N-1} … x̄_1
        y = np.empty(N + 1)  # feedforward k⁰_0 … k⁰_{N-1}, then a 0 to reach x_N
        yr = y[N - 1 :: -1] if N > 1 else y[:1]
        yr[0] = 0.0
        yr[1:] = lf(self.back_num[0], self.back_den, rev[:, 0]) + lf(
            self.back_num[1], self.back_den, rev[:, 1]
        )
        y[N] = 0.0
        X = (self.powers @ x0).reshape(N + 1, 2)
        X[:, 0] += lf(self.fwd_num[0], self.fwd_den, y)
        X[:, 1] += lf(self.fwd_num[1], self.fwd_den, y)
        U = y[:N] - X[:N] @ self.K
        sigma_N = self.terminal_inverse @ (self.P_minus_QN @ X[N] + self.Q_N @ refs[N])
        X += (self.Psi @ sigma_N).reshape(N + 1, 2)
        U += self.Upsilon @ sigma_N
        return U, X


StateDelta = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""``δ ↦ Γ_x δ``: the change of the predicted states x_1 … x_S (stacked) caused by δ."""


class QpStage(int, Enum):
    """Which stage of ``BoxQpSolver`` produced the plan."""

    UNCONSTRAINED = 0
    """m* itself was feasible."""
    INPUT_BOXES = 1
    """The relaxation with only the input boxes was feasible for the state boxes too."""
    FULL = 2
    """The full QP with the state rows."""


class QpOutcome(str, Enum):
    """Result of one QP solve."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    FAILED = "failed"


@dataclass(frozen=True)
class QpResult:
    """``δ = m - m*`` of one step and how it was obtained."""

    delta: NDArray[np.float64]  # (n_m,)
    outcome: QpOutcome
    stage: QpStage
    iterations: int
    exitflag: int


class BoxQpSolver:
    """``min ½ δᵀHδ`` s.t. ``lo_u ≤ δ ≤ hi_u``, ``lo_x ≤ Γ_x δ ≤ hi_x``, by the three stages of
    the module docstring; two daqp workspaces set up once, warm-started by daqp itself (each
    keeps its last working set, which the receding horizon changes little).
    """

    def __init__(self, H: NDArray[np.float64], state_rows: NDArray[np.float64]) -> None:
        n = H.shape[0]
        self.n = n
        self.m_x = state_rows.shape[0]
        Hc = np.ascontiguousarray(H, dtype=float)
        ones_u = np.ones(n)
        self._bounds = daqp.Model()
        flag, _ = self._bounds.setup(Hc, np.zeros(n), np.zeros((0, n)), ones_u, -ones_u)
        if flag < 0:
            raise DesignError(f"daqp could not set up the input-box QP (exitflag {flag})")
        self._full = daqp.Model()
        ones = np.ones(n + self.m_x)
        flag, _ = self._full.setup(
            Hc, np.zeros(n), np.ascontiguousarray(state_rows, dtype=float), ones, -ones
        )
        if flag < 0:
            raise DesignError(f"daqp could not set up the MPC QP (exitflag {flag})")
        for model in (self._bounds, self._full):
            model.settings = {"primal_tol": DAQP_PRIMAL_TOL, "iter_limit": 5000}
        self._sense_u = np.zeros(n, dtype=np.int32)
        self._lo = np.empty(n + self.m_x)
        self._hi = np.empty(n + self.m_x)

    def reset(self) -> None:
        """Forget the working sets (next solves start cold)."""
        self._bounds.update(sense=np.zeros(self.n, dtype=np.int32))
        self._full.update(sense=np.zeros(self.n + self.m_x, dtype=np.int32))

    def solve(
        self,
        *,
        lo_u: NDArray[np.float64],
        hi_u: NDArray[np.float64],
        lo_x: NDArray[np.float64],
        hi_x: NDArray[np.float64],
        state_delta: StateDelta,
        guess_working_set: bool = False,
    ) -> QpResult:
        """Stages 2 and 3 (the caller has checked stage 1); ``state_delta(δ) = Γ_x δ``.

        ``guess_working_set``: start the input-box solve from the bounds that ``m*`` violates
        (the clipped unconstrained plan) instead of daqp's last working set; better when that
        set is stale (the previous steps needed no QP).
        """
        if guess_working_set:
            sense = self._sense_u
            sense[:] = 0
            sense[hi_u < 0.0] = _DAQP_ACTIVE
            sense[lo_u > 0.0] = _DAQP_ACTIVE | _DAQP_LOWER
            self._bounds.update(bupper=hi_u, blower=lo_u, sense=sense)
        else:
            self._bounds.update(bupper=hi_u, blower=lo_u)
        delta, _, flag, info = self._bounds.solve()
        iterations = int(info["iterations"])
        if flag >= 1:
            dx = state_delta(delta)
            if np.all(dx <= hi_x + FEASIBILITY_TOL) and np.all(dx >= lo_x - FEASIBILITY_TOL):
                return QpResult(delta, QpOutcome.OPTIMAL, QpStage.INPUT_BOXES, iterations, flag)
        lo, hi = self._lo, self._hi
        lo[: self.n] = lo_u
        hi[: self.n] = hi_u
        lo[self.n :] = lo_x
        hi[self.n :] = hi_x
        self._full.update(bupper=hi, blower=lo)
        delta, _, flag, info = self._full.solve()
        if flag < 0 and flag != -1:
            # A stale working set can be singular or cycle: one cold retry.
            self._full.update(sense=np.zeros(self.n + self.m_x, dtype=np.int32))
            delta, _, flag, info = self._full.solve()
        iterations += int(info["iterations"])
        if flag >= 1:
            outcome = QpOutcome.OPTIMAL
        else:
            outcome = QpOutcome.INFEASIBLE if flag == -1 else QpOutcome.FAILED
            # A working set that certified infeasibility is no warm start for the next step.
            self._full.update(sense=np.zeros(self.n + self.m_x, dtype=np.int32))
        return QpResult(np.asarray(delta), outcome, QpStage.FULL, iterations, int(flag))


class DenseStateDelta:
    """``Γ_x δ`` as a matrix product (small problems)."""

    def __init__(self, state_rows: NDArray[np.float64]) -> None:
        self.rows = state_rows

    def __call__(self, delta: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.rows @ delta


class LtiStateDelta:
    """``Γ_x δ`` for ``x⁺ = A x + B u``, ``u = δ``, ``x_0 = 0``, as two IIR filters (O(N))."""

    def __init__(self, A: NDArray[np.float64], B: NDArray[np.float64], N: int) -> None:
        num, den = scipy.signal.ss2tf(A, B, np.eye(2), np.zeros((2, 1)))
        self.num = (num[0], num[1])
        self.den = den
        self.N = N
        self._u = np.zeros(N + 1)
        self._out = np.empty((N + 1, 2))

    def __call__(self, delta: NDArray[np.float64]) -> NDArray[np.float64]:
        self._u[: self.N] = delta
        self._out[:, 0] = scipy.signal.lfilter(self.num[0], self.den, self._u)
        self._out[:, 1] = scipy.signal.lfilter(self.num[1], self.den, self._u)
        return self._out[1:].reshape(-1)


@dataclass(frozen=True)
class MpcPlan:
    """The optimiser of one MPC/MPCMB step: moves, stage inputs, predicted states and cost."""

    moves: NDArray[np.float64]  # (n_m,) [m/s²] decision variables m
    inputs: NDArray[np.float64]  # (S,) [m/s²] u_i = (T m)_i, held over stage i
    states: NDArray[np.float64]  # (S+1, 2) [m, m/s] predicted x_0 … x_S
    times: NDArray[np.float64]  # (S+1,) [s] time of each predicted state from now
    cost: float  # J of paper eq. (4), x_0 term included
    unconstrained_cost: float  # J(m*) of the unconstrained optimum (a lower bound)
    outcome: QpOutcome
    stage: QpStage
    iterations: int


Unconstrained = Callable[
    [NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]
]
"""``(x_0, x̄_0 … x̄_S) ↦ (m*, X*)``: the unconstrained optimum and its predicted states."""


class ExactBoxMpc:
    """An exact MPC step for a ``StageProblem``: unconstrained optimum, then ``BoxQpSolver``.

    ``u_0 = (T m)_0``, clipped to the input box (it is inside up to daqp's 1e-9 tolerance);
    on an infeasible or failed QP the unconstrained ``u_0`` saturated to the box.
    """

    def __init__(
        self,
        *,
        kind: ControllerKind,
        problem: StageProblem,
        unconstrained: Unconstrained,
        solver: BoxQpSolver,
        state_delta: StateDelta,
    ) -> None:
        if not np.all(problem.blocking[0, 1:] == 0) or problem.blocking[0, 0] != 1:
            raise DesignError("stage 0 must apply move 0 alone")
        self.kind = kind
        self.problem = problem
        self.horizon = problem.window_rows
        self._unconstrained = unconstrained
        self._solver = solver
        self._state_delta = state_delta
        S = problem.stages
        self._x_hi = np.tile(problem.x_max, S)  # (2S,)
        self._u_max = problem.u_max
        idx = problem.sample_index
        contiguous = bool(np.array_equal(idx, np.arange(idx.shape[0])))
        self._ref_slice = slice(0, idx.shape[0]) if contiguous else None
        self._qp_last_step = False  # did the previous step need the QP (daqp's set is fresh)?

    def reset(self) -> None:
        self._solver.reset()
        self._qp_last_step = False

    def _refs(self, window: NDArray[np.float64]) -> NDArray[np.float64]:
        if window.shape[0] < self.horizon:
            raise ValueError(
                f"{self.kind.value}: the reference window has {window.shape[0]} rows, the "
                f"controller needs {self.horizon} (x̄_k … x̄_(k+{self.horizon - 1})); sample the "
                f"reference buffer with horizon >= {self.horizon}"
            )
        if self._ref_slice is not None:
            return window[self._ref_slice]
        return window[self.problem.sample_index]

    def _solve(
        self, x: NDArray[np.float64], refs: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], QpResult | None]:
        m, X = self._unconstrained(x, refs)
        umax = self._u_max
        Xs = X[1:].reshape(-1)
        if np.max(np.abs(m)) <= umax and np.all(Xs <= self._x_hi) and np.all(Xs >= -self._x_hi):
            self._qp_last_step = False
            return m, X, None
        result = self._solver.solve(
            lo_u=-umax - m,
            hi_u=umax - m,
            lo_x=-self._x_hi - Xs,
            hi_x=self._x_hi - Xs,
            state_delta=self._state_delta,
            guess_working_set=not self._qp_last_step,
        )
        self._qp_last_step = True
        return m, X, result

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        m, _, result = self._solve(x, self._refs(window))
        umax = self._u_max
        if result is None:
            u0 = float(m[0])
            status, stage, iterations = ControlStatus.OK, QpStage.UNCONSTRAINED, 0
        else:
            stage, iterations = result.stage, result.iterations
            if result.outcome is QpOutcome.OPTIMAL:
                u0, status = float(m[0] + result.delta[0]), ControlStatus.OK
            else:
                u0 = float(m[0])
                status = (
                    ControlStatus.INFEASIBLE
                    if result.outcome is QpOutcome.INFEASIBLE
                    else ControlStatus.SOLVER_FAILURE
                )
        u0 = min(max(u0, -umax), umax)
        return ControlOutput(
            u=u0,
            status=status,
            solve_time_s=time.perf_counter() - t0,
            extra={"qp_stage": float(stage), "qp_iterations": float(iterations)},
        )

    def plan(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> MpcPlan:
        """The whole optimiser of this step (for tests, plots and logs; not on the fast path)."""
        x = np.asarray(x, dtype=float)
        m, _, result = self._solve(x, self._refs(window))
        p = self.problem
        moves = m.copy() if result is None else m + result.delta
        if result is not None and result.outcome is not QpOutcome.OPTIMAL:
            moves = m.copy()
        return MpcPlan(
            moves=moves,
            inputs=p.blocking @ moves,
            states=p.rollout(x, moves),
            times=p.times,
            cost=p.cost(x, window, moves),
            unconstrained_cost=p.cost(x, window, m),
            outcome=QpOutcome.OPTIMAL if result is None else result.outcome,
            stage=QpStage.UNCONSTRAINED if result is None else result.stage,
            iterations=0 if result is None else result.iterations,
        )
