"""The stage QP of MPC and MPCMB and its condensed form.

**The problem.** A stage problem has ``S`` stages; stage ``i`` applies the input
``u_i`` through its own model ``x_{i+1} = A_i x_i + B_i u_i`` (MPCMB mixes a
fine and a coarse sampling period), the inputs are blocked moves ``u = T m``
(``T`` is ``S × n_m``; MPC has ``T = I``), and the cost is paper eq. (4) with
per-stage weights::

    J(m) = (x_0 - x̄_0)ᵀQ(x_0 - x̄_0)
         + Σ_{i=1}^{S} w_i (x_i - x̄_i)ᵀ Q (x_i - x̄_i) + Σ_{i=0}^{S-1} ρ_i u_iᵀ R u_i
    s.t. u_lo ≤ u_i ≤ u_hi (i < S),   |x_i| ≤ x_max elementwise (1 ≤ i ≤ S)

(``u_hi = u_max``, ``u_lo = u_min``, by default ``-u_max``).

``x̄_i`` is row ``sample_index[i]`` of the controller's window. The state at
``i = 0`` is given, so its term is a constant and it carries no constraint.

**Condensing** (offline): ``X = Φ x_0 + Γ m`` and ``J = mᵀHm + 2fᵀm + c`` with
``H = Σ_i w_i Γ_iᵀ Q Γ_i + Tᵀ diag(ρ R) T`` and
``f = Σ_i w_i Γ_iᵀ Q (Φ_i x_0 - x̄_i)``. With ``m* = -H⁻¹ f`` the unconstrained
optimum and ``δ = m - m*`` the QP is ``min ½ δᵀ H δ`` subject to the boxes
shifted by ``m*`` and ``X* = Φ x_0 + Γ m*``: only the bounds change per step,
so one daqp workspace set up offline serves every step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.signal
from numpy.typing import NDArray

from groundstation.core.errors import DesignError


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
    u_max: float  # [m/s²] u_i ≤ u_max
    u_min: float | None = None  # [m/s²] u_i ≥ u_min; None: -u_max

    @property
    def u_lo(self) -> float:
        """[m/s²] the lower input bound."""
        return -self.u_max if self.u_min is None else float(self.u_min)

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
        return float(
            max(
                np.max(u) - self.u_max,
                self.u_lo - np.min(u),
                np.max(np.abs(X[1:]) - self.x_max),
            )
        )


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


def condense(problem: StageProblem, hessian: NDArray[np.float64] | None = None) -> Condensed:
    """Condense a stage problem (offline; O(S n_m²), the product that forms ``H``).

    ``hessian``: ``H`` of this very problem from the design cache (the product is skipped).
    """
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
    if hessian is None:
        T = problem.blocking
        H = G1.reshape(-1, n).T @ WG.reshape(-1, n) + problem.R * (T.T * problem.input_weight) @ T
        H = 0.5 * (H + H.T)
    elif hessian.shape == (n, n):
        H = hessian
    else:
        raise ValueError(f"the given Hessian is {hessian.shape}, the problem has {n} moves")
    # f = Σ_i Γ_iᵀ w_i Q (Φ_i x_0 - x̄_i): ∂f/∂x_0 = Fx, ∂f/∂x̄_i = -(w_i Q Γ_i)ᵀ (i ≥ 1).
    Fx = WG.reshape(-1, n).T @ Phi[1:].reshape(-1, 2)  # (n, 2)
    Fr = np.zeros((n, S + 1, 2))
    Fr[:, 1:, :] = np.transpose(WG, (2, 0, 1))
    return Condensed(Phi=Phi, Gamma=Gamma, H=H, Fx=Fx, Fr=Fr.reshape(n, -1))


def reach_bounds(problem: StageProblem) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(lo, hi)``: the interval row r of ``Γ_x m`` spans over all moves in the input box, for
    every state row r of x_1 … x_S (stacked as ``state_rows``): two (2S,) arrays.

    With ``Γ⁺ = max(Γ, 0)``, ``Γ⁻ = min(Γ, 0)`` and ``u_lo ≤ m_j ≤ u_hi``, row r spans exactly
    ``lo_r = u_lo Σ_j Γ⁺_rj + u_hi Σ_j Γ⁻_rj`` to ``hi_r = u_hi Σ_j Γ⁺_rj + u_lo Σ_j Γ⁻_rj``
    (each end attained by the bang-bang move ``m_j = u_hi`` or ``u_lo`` by the sign of
    ``Γ_rj``); ``±u_max ‖Γ_x,r‖₁`` for the symmetric box. The predicted state row with no
    input, ``Φ x_0``, plus this interval is everything the input box can reach (the state
    box ignored). O(S n_m) by the recursion of ``condense`` (no Hessian).
    """
    S, n = problem.stages, problem.moves
    pos = np.empty((S, 2))
    neg = np.empty((S, 2))
    G = np.zeros((2, n))
    for i in range(S):
        G = problem.A[i] @ G + problem.B[i] @ problem.blocking[i : i + 1]
        pos[i] = np.maximum(G, 0.0).sum(axis=1)
        neg[i] = np.minimum(G, 0.0).sum(axis=1)
    lo, hi = problem.u_lo, problem.u_max
    p, q = pos.reshape(-1), neg.reshape(-1)
    return lo * p + hi * q, hi * p + lo * q


StateDelta = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""``δ ↦ Γ_x δ``: the change of the predicted states x_1 … x_S (stacked) caused by δ."""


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
