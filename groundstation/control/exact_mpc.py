"""An exact MPC step for a condensed stage problem: unconstrained optimum, then the QP.

``ExactBoxMpc`` is what MPC and MPCMB fly: it takes the unconstrained optimum ``m*`` of the
stage problem (the O(N) tracker for MPC, an affine map for MPCMB), returns it if it meets
every bound, and otherwise corrects it with the budgeted daqp solver
(``daqp_solver.BoxQpSolver``), warm-started when the last step solved nearly this problem.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from groundstation.control import design_cache
from groundstation.control.condensing import (
    Condensed,
    StageProblem,
    StateDelta,
    condense,
    reach_bounds,
)
from groundstation.control.controller import (
    ControllerKind,
    ControllerOptions,
    ControlOutput,
    ControlStatus,
)
from groundstation.control.daqp_solver import (
    DAQP_EXIT_INFEASIBLE,
    ITERATION_LIMIT,
    RELAXED_PRIMAL_TOL,
    BoxQpSolver,
    QpResult,
    StepLimits,
)
from groundstation.control.diagnostics import QpDiagnostics, QpFallback, QpOutcome, QpStage
from groundstation.core.errors import DesignError, UserInputError

logger = logging.getLogger(__name__)

STALE_FRACTION = 0.25
"""daqp's working sets count as stale when this step's ``m*`` differs from the last QP
step's (shifted by one step) by more than this fraction of the input box's half width
somewhere."""


MPC_DESIGN_VERSION = "exact-mpc-1"
"""Bump when anything an MPC/MPCMB design computes changes: it is part of the design key."""


def mpc_design_key(
    kind: ControllerKind,
    axis: str,
    problem: StageProblem,
    limits: StepLimits,
    options: ControllerOptions,
) -> str:
    """The design cache key of an MPC/MPCMB axis controller, which the flight log records as
    its design hash: the stage problem (every array), the per-step limits (budget, explicit
    limit, cost model and the caps they give), every ``ControllerOptions`` field, the design
    version and the library versions."""
    # z_input_bounds is in the problem's input box; an unset field adds no key, so the
    # paper's (symmetric) designs keep their hashes
    fields = {
        f.name: getattr(options, f.name)
        for f in dataclasses.fields(options)
        if f.name != "z_input_bounds"
    }
    problem_arrays = {
        f.name: getattr(problem, f.name)
        for f in dataclasses.fields(problem)
        if not (f.name == "u_min" and problem.u_min is None)
    }
    return design_cache.content_key(
        f"{kind.value}-{axis}",
        {
            "version": MPC_DESIGN_VERSION,
            "problem": problem_arrays,
            "limits": limits.describe(),
            "options": fields,
        },
    )


def cached_condense(kind: ControllerKind, axis: str, key: str, problem: StageProblem) -> Condensed:
    """``condense(problem)`` with its Hessian, the expensive product, from the design cache."""
    name = f"{kind.value}-{axis}"
    entry = design_cache.load(name, key)
    if entry is not None and "H" in entry.arrays:
        try:
            return condense(problem, hessian=entry.arrays["H"])
        except ValueError as exc:
            logger.warning("design cache entry %s: %s; recomputing", key[:32], exc)
    cond = condense(problem)
    design_cache.store(name, key, {"H": cond.H}, {"moves": problem.moves, "stages": problem.stages})
    return cond


def step_limits(options: ControllerOptions, problem: StageProblem) -> StepLimits:
    """The per-step limits of ``problem`` from ``qp_budget_s`` and ``qp_iteration_limit``
    (checked; the budget through the nominal cost of the problem's size)."""
    budget = options.qp_budget_s
    limit = options.qp_iteration_limit
    if budget is not None and not (isinstance(budget, int | float) and 0 < budget <= 10.0):
        raise UserInputError(
            f"qp_budget_s = {budget!r} must be a time in seconds in (0, 10], for example 0.005, "
            "or None for no budget"
        )
    if limit is not None and not (
        isinstance(limit, int) and not isinstance(limit, bool) and 1 <= limit <= ITERATION_LIMIT
    ):
        raise UserInputError(
            f"qp_iteration_limit = {limit!r} must be a whole number of daqp iterations in "
            f"[1, {ITERATION_LIMIT}], or None to derive it from qp_budget_s"
        )
    return StepLimits.nominal(
        None if budget is None else float(budget), limit, problem.moves, 2 * problem.stages
    )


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
    on an infeasible or failed QP the unconstrained ``u_0`` saturated to the box. Before the
    solver, the reachability bound (``condensing.reach_half_widths``) certifies the plainly
    infeasible steps: a row of ``Φ x_0`` outside the state box by more than the input box can
    move it (stage FULL, 0 iterations, outcome INFEASIBLE, as daqp would end).

    **Limits.** ``limits`` (``step_limits``: fixed caps from the budget and the problem's
    size) bound the daqp iterations of a step. A step that reaches its cap has status
    SOLVER_FAILURE and applies the best input it has: ``u_0`` of the input-box relaxation if
    that stage converged (inside the input box, state box not guaranteed), else the
    unconstrained ``u_0`` saturated to the box — unless a ``fallback`` controller is given
    (MPC: a move-blocked MPC on the same window, ``mpc.fallback_controller``) and its QP, a
    dozen variables, is solved: then its ``u_0``, whose plan meets the state box on its grid.
    ``ControlOutput.qp`` (``QpDiagnostics``) records the stage, the iterations, the cap and
    the fallback taken.
    """

    def __init__(
        self,
        *,
        kind: ControllerKind,
        problem: StageProblem,
        unconstrained: Unconstrained,
        solver: BoxQpSolver,
        state_delta: StateDelta,
        limits: StepLimits,
        design_key: str,
        fallback: ExactBoxMpc | None = None,
    ) -> None:
        if not np.all(problem.blocking[0, 1:] == 0) or problem.blocking[0, 0] != 1:
            raise DesignError("stage 0 must apply move 0 alone")
        self.kind = kind
        self.design_key = design_key  # the design cache key, = the flight log's design hash
        self.problem = problem
        self.window_rows = problem.window_rows
        self._unconstrained = unconstrained
        self._solver = solver
        self._state_delta = state_delta
        S = problem.stages
        self._x_hi = np.tile(problem.x_max, S)  # (2S,)
        # (2S,) each: how far down and up the input box can move each row
        self._reach_lo, self._reach_hi = reach_bounds(problem)
        self._u_lo = problem.u_lo
        self._u_max = problem.u_max
        idx = problem.sample_index
        contiguous = bool(np.array_equal(idx, np.arange(idx.shape[0])))
        self._ref_slice = slice(0, idx.shape[0]) if contiguous else None
        self._qp_last_step = False  # did the previous step need the QP (daqp's set is fresh)?
        self._m_prev = np.zeros(problem.moves)  # m* of that step
        # One step later the same plan is the old one shifted by one move (MPC) or, on a
        # coarse grid, about the old one (MPCMB).
        self._shift = 1 if np.array_equal(problem.blocking, np.eye(problem.stages)) else 0
        if fallback is not None and fallback.window_rows > self.window_rows:
            raise DesignError("the fallback controller reads more window rows than this one")
        self._fallback = fallback
        self.limits = limits
        solver.set_limits(limits)

    def reset(self) -> None:
        self._solver.reset()
        self._qp_last_step = False
        if self._fallback is not None:
            self._fallback.reset()

    def _refs(self, window: NDArray[np.float64]) -> NDArray[np.float64]:
        if window.shape[0] < self.window_rows:
            raise ValueError(
                f"{self.kind.value}: the reference window has {window.shape[0]} rows, the "
                f"controller needs {self.window_rows} (x̄_k … x̄_(k+{self.window_rows - 1})); "
                f"sample the reference buffer with horizon >= {self.window_rows}"
            )
        if self._ref_slice is not None:
            return window[self._ref_slice]
        return window[self.problem.sample_index]

    def _solve(
        self, x: NDArray[np.float64], refs: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], QpResult | None]:
        m, X = self._unconstrained(x, refs)
        ulo, umax = self._u_lo, self._u_max
        Xs = X[1:].reshape(-1)
        if (
            np.max(m) <= umax
            and np.min(m) >= ulo
            and np.all(Xs <= self._x_hi)
            and np.all(Xs >= -self._x_hi)
        ):
            self._qp_last_step = False
            return m, X, None
        # A state outside the box that no admissible input brings back in time (a vehicle on
        # the floor whose estimate reads below it): some row of Φ x_0 is farther outside than
        # the input box can reach, so the QP is infeasible. Said without a solve, which would
        # spend its iterations on all 2S state rows to find the same.
        free = Xs - self._state_delta(m)  # Φ x_0: the predicted states with no input
        tol = RELAXED_PRIMAL_TOL  # the most the solver's own retry accepts
        if np.any(free + self._reach_lo > self._x_hi + tol) or np.any(
            free + self._reach_hi < -self._x_hi - tol
        ):
            self._qp_last_step = False
            infeasible = QpResult(
                np.zeros_like(m),
                QpOutcome.INFEASIBLE,
                QpStage.FULL,
                0,
                DAQP_EXIT_INFEASIBLE,
                None,
                self._solver.limits.total_cap(),
            )
            return m, X, infeasible
        # daqp's working sets are a good start if the last step solved nearly this problem:
        # its m* shifted by a step is close to this one (the receding horizon). Otherwise
        # (a jump of the reference, unrelated problems one after another) they are stale.
        n, s = m.shape[0], self._shift
        stale = STALE_FRACTION * 0.5 * (umax - ulo)
        fresh = self._qp_last_step and float(np.max(np.abs(m[: n - s] - self._m_prev[s:]))) <= stale
        self._m_prev[:] = m
        result = self._solver.solve(
            lo_u=ulo - m,
            hi_u=umax - m,
            lo_x=-self._x_hi - Xs,
            hi_x=self._x_hi - Xs,
            state_delta=self._state_delta,
            guess_working_set=not fresh,
        )
        # The input-box model keeps a fresh working set unless it was the one that hit the cap
        # (then it starts cold, and guessing from m* is the better cold start).
        self._qp_last_step = not (
            result.outcome is QpOutcome.BUDGET and result.stage is QpStage.INPUT_BOXES
        )
        return m, X, result

    @staticmethod
    def _applied_moves(m: NDArray[np.float64], result: QpResult | None) -> NDArray[np.float64]:
        """The plan whose first move the step applies (before clipping)."""
        if result is None:
            return m
        if result.outcome is QpOutcome.OPTIMAL:
            return m + result.delta
        if result.outcome is QpOutcome.BUDGET and result.box_delta is not None:
            return m + result.box_delta
        return m

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        m, _, result = self._solve(x, self._refs(window))
        if result is None:
            u0 = float(m[0])
            status = ControlStatus.OK
            diagnostics = QpDiagnostics(stage=QpStage.UNCONSTRAINED, iterations=0)
        else:
            u0 = float(self._applied_moves(m, result)[0])
            if result.outcome is QpOutcome.OPTIMAL:
                status = ControlStatus.OK
            elif result.outcome is QpOutcome.INFEASIBLE:
                status = ControlStatus.INFEASIBLE
            else:
                status = ControlStatus.SOLVER_FAILURE
            diagnostics = QpDiagnostics(
                stage=result.stage, iterations=result.iterations, relaxed=result.relaxed
            )
            if result.outcome is QpOutcome.BUDGET:
                fallback = (
                    QpFallback.SATURATED if result.box_delta is None else QpFallback.RELAXATION
                )
                fallback_iterations = None
                if self._fallback is not None:
                    fm, _, fr = self._fallback._solve(x, self._fallback._refs(window))
                    fallback_iterations = 0 if fr is None else fr.iterations
                    if fr is None or fr.outcome is QpOutcome.OPTIMAL:
                        u0 = float(self._fallback._applied_moves(fm, fr)[0])
                        fallback = QpFallback.MOVE_BLOCKED
                diagnostics = replace(
                    diagnostics,
                    budget_hit=True,
                    iteration_cap=result.iteration_cap,
                    fallback=fallback,
                    fallback_iterations=fallback_iterations,
                )
        u0 = min(max(u0, self._u_lo), self._u_max)
        return ControlOutput(
            u=u0, status=status, solve_time_s=time.perf_counter() - t0, qp=diagnostics
        )

    def plan(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> MpcPlan:
        """The whole optimiser of this step (for tests, plots and logs; not on the fast path)."""
        x = np.asarray(x, dtype=float)
        m, _, result = self._solve(x, self._refs(window))
        if result is not None and result.outcome is QpOutcome.BUDGET and self._fallback is not None:
            fplan = self._fallback.plan(x, window)
            if fplan.outcome is QpOutcome.OPTIMAL:  # the fallback's plan, on its own grid
                return replace(
                    fplan,
                    outcome=QpOutcome.BUDGET,
                    stage=result.stage,
                    iterations=result.iterations,
                    unconstrained_cost=self.problem.cost(x, window, m),
                )
        p = self.problem
        moves = self._applied_moves(m, result).copy()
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
