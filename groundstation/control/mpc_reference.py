"""Reference formulation of MPC and MPCMB: CVXPY, built once with Parameters (DPP), Clarabel.

The same ``condensing.StageProblem`` as the fast path, written out in the states (not condensed)::

    min  Σ_{i=1}^{S} w_i ‖Lᵀ(x_i - x̄_i)‖² + Σ_{i=0}^{S-1} ρ_i R u_i²        (Q = L Lᵀ)
    s.t. x_0 = x_k,  x_{i+1} = A_i x_i + B_i u_i,  u = T m,  u_lo ≤ m ≤ u_hi,  |x_i| ≤ x_max (i ≥ 1)

``x_k`` and the sampled window ``x̄_0 … x̄_S`` are CVXPY Parameters, so the problem is
canonicalised once (seconds at N = 800) and each step only re-solves (tens of ms to about
a second at N = 800). It exists to check the fast path (agreement on ``u_0`` to 1e-6
whenever Clarabel reports optimal) and to time it beside the fast path in ``bench speed``;
it is not meant to fly.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import scipy.sparse
from numpy.typing import NDArray

from groundstation.control.condensing import StageProblem, condense
from groundstation.control.controller import ControllerKind, ControlOutput, ControlStatus
from groundstation.control.diagnostics import QpDiagnostics, QpOutcome, QpStage
from groundstation.control.exact_mpc import MpcPlan
from groundstation.core.errors import DesignError

logger = logging.getLogger(__name__)

CLARABEL_SETTINGS: dict[str, Any] = {
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
    "max_iter": 300,
}
"""Tighter than Clarabel's defaults (1e-8) so that u_0 is accurate well beyond 1e-6."""


def _segments(problem: StageProblem) -> list[tuple[int, int]]:
    """Maximal runs ``[a, b)`` of consecutive stages with the same model."""
    segs = []
    a = 0
    for i in range(1, problem.stages + 1):
        if (
            i == problem.stages
            or not np.array_equal(problem.A[i], problem.A[a])
            or not np.array_equal(problem.B[i], problem.B[a])
        ):
            segs.append((a, i))
            a = i
    return segs


class ReferenceMpc:
    """MPC or MPCMB (``kind``) solved by CVXPY + Clarabel on every step."""

    def __init__(self, *, kind: ControllerKind, problem: StageProblem) -> None:
        import cvxpy as cp

        self.kind = kind
        self.problem = problem
        self.window_rows = problem.window_rows
        S, n = problem.stages, problem.moves
        m = cp.Variable(n, name="moves")
        x = cp.Variable((S + 1, 2), name="states")
        x0 = cp.Parameter(2, name="x0")
        ref = cp.Parameter((S + 1, 2), name="reference")
        T = problem.blocking
        u = m if np.array_equal(T, np.eye(S)) else scipy.sparse.csr_matrix(T) @ m
        cons = [x[0] == x0]
        for a, b in _segments(problem):
            A, B = problem.A[a], problem.B[a, :, 0]
            for j in range(2):
                cons.append(
                    x[a + 1 : b + 1, j] == A[j, 0] * x[a:b, 0] + A[j, 1] * x[a:b, 1] + B[j] * u[a:b]
                )
        cons += [m <= problem.u_max, m >= problem.u_lo]
        for j in range(2):
            cons.append(cp.abs(x[1:, j]) <= problem.x_max[j])
        L = np.linalg.cholesky(problem.Q)
        sw = np.sqrt(problem.state_weight)[:, None]
        ru = np.sqrt(problem.R * problem.input_weight)
        cost = cp.sum_squares(cp.multiply(sw, (x[1:] - ref[1:]) @ L)) + cp.sum_squares(
            cp.multiply(ru, u)
        )
        self._prob = cp.Problem(cp.Minimize(cost), cons)
        if not self._prob.is_dpp():
            raise DesignError("the reference MPC problem is not DPP")
        self._cp = cp
        self._m, self._x0, self._ref = m, x0, ref
        # Fallback law: the unconstrained u_0 = k_x x + k_r vec(x̄), from the condensed problem.
        cond = condense(problem)
        kx, kr = cond.optimum_rows(np.array([0]))
        self._kx, self._kr = kx[0], kr[0]
        self._warm = False

    def reset(self) -> None:
        self._warm = False

    def _solve(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> tuple[str, int]:
        if window.shape[0] < self.window_rows:
            raise ValueError(
                f"{self.kind.value}: the reference window has {window.shape[0]} rows, the "
                f"controller needs {self.window_rows}"
            )
        self._x0.value = np.asarray(x, dtype=float)
        self._ref.value = np.ascontiguousarray(window[self.problem.sample_index])
        try:
            self._prob.solve(solver=self._cp.CLARABEL, warm_start=self._warm, **CLARABEL_SETTINGS)
        except self._cp.error.SolverError as exc:
            logger.warning("%s reference: Clarabel failed: %s", self.kind.value, exc)
            return "solver_error", 0
        self._warm = True
        stats = self._prob.solver_stats
        return str(self._prob.status), int(stats.num_iters or 0) if stats else 0

    def _fallback(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> float:
        refs = window[self.problem.sample_index].reshape(-1)
        return float(self._kx @ x + self._kr @ refs)

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        status, iterations = self._solve(x, window)
        if status == self._cp.OPTIMAL:
            u0, st = float(self._m.value[0]), ControlStatus.OK
        else:
            u0 = self._fallback(x, window)
            infeasible = "infeasible" in status
            st = ControlStatus.INFEASIBLE if infeasible else ControlStatus.SOLVER_FAILURE
        return ControlOutput(
            u=min(max(u0, self.problem.u_lo), self.problem.u_max),
            status=st,
            solve_time_s=time.perf_counter() - t0,
            qp=QpDiagnostics(stage=QpStage.FULL, iterations=iterations),
        )

    def plan(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> MpcPlan:
        """The optimiser of this step as Clarabel found it (outcome OPTIMAL only if it says so)."""
        x = np.asarray(x, dtype=float)
        status, iterations = self._solve(x, window)
        p = self.problem
        ok = status == self._cp.OPTIMAL
        moves = np.array(self._m.value, dtype=float) if ok else np.full(p.moves, np.nan)
        if "infeasible" in status:
            outcome = QpOutcome.INFEASIBLE
        else:
            outcome = QpOutcome.OPTIMAL if ok else QpOutcome.FAILED
        return MpcPlan(
            moves=moves,
            inputs=p.blocking @ moves,
            states=p.rollout(x, moves),
            times=p.times,
            cost=p.cost(x, window, moves) if ok else float("nan"),
            unconstrained_cost=float("nan"),
            outcome=outcome,
            stage=QpStage.FULL,
            iterations=iterations,
        )
