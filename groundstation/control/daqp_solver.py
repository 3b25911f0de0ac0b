"""The budgeted daqp solver of the box-constrained QP of a condensed MPC step.

**Exact fast path** (``BoxQpSolver``): (1) if ``m*`` and ``X*`` satisfy every
constraint, ``δ = 0`` is optimal (the caller checks this); (2) otherwise solve the relaxation
with only the input boxes (simple bounds, cheap); if its plan satisfies the state boxes
it is optimal for the full problem (a relaxation's optimum that is feasible is
optimal); (3) otherwise solve the full QP with the state rows.

**Per-step limits** (``StepLimits``, ``ControllerOptions.qp_budget_s``, default 10 ms). A
full-QP iteration at N = 800 checks all 2 400 constraint rows, and a hard step — a reference
held beyond the position box for the whole horizon — needs about 1 000 of them cold, far more
than one 10 ms period. So the iterations of a step are capped. The caps are part of the
design and the same on every machine: the budget is turned into iterations by a fixed
*nominal* cost model of one daqp solve (``nominal_cost``: a call overhead and a cost per
iteration, each linear in the entries of the constraint matrix, O(n_m²) for the input boxes
and O((n_m + 2S) n_m) with the state rows), not by timing the solver on the machine that
builds the controller. ``python -m benchmarks mpc_budget`` measures the real costs beside the
nominal ones. daqp's own ``time_limit`` setting exists (exit flag -7) but is checked only
every 32 iterations, too coarse for a 10 ms step. A capped step returns outcome BUDGET; the
model that reached its cap forgets its working set.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import daqp
import numpy as np
from numpy.typing import NDArray

from groundstation.control.condensing import StateDelta
from groundstation.control.diagnostics import QpOutcome, QpStage
from groundstation.core.errors import DesignError

logger = logging.getLogger(__name__)

DAQP_PRIMAL_TOL = 1e-9
"""daqp's primal feasibility tolerance (docs/control.md#fast-exact-path): the default 1e-6
moved u_0 by 1e-2 when the active set changed; 1e-9 did not."""

_DAQP_ACTIVE = 1  # daqp constraint-state bits (the ``sense`` array)
_DAQP_LOWER = 2
DAQP_EXIT_INFEASIBLE = -1  # daqp exit flags (daqp's constants.h)
_DAQP_EXIT_ITERLIMIT = -4

RELAXED_PRIMAL_TOL = 1e-6
"""Primal tolerance of the one cold retry after daqp declared the full QP infeasible at
``DAQP_PRIMAL_TOL``: reproduced at y = 1.9 m, v = 1 m/s (braking at 5 m/s² stops exactly at
the 2 m wall, zero slack) daqp said infeasible at 1e-9 where Clarabel found the plan; at
1e-8 daqp finds it too (u_0 agrees to 1e-13). Clarabel also reports "optimal" for
v = 1 + 1e-10 … 1 + 1e-7 (infeasible by 2e-11 … 2e-8 m, inside its tolerance); the retry at
1e-6 agrees at 1 + 1e-10. A retried plan is accepted only if it meets every bound to 1e-6."""

ITERATION_LIMIT = 5000
"""daqp iterations per solve when no budget is given (the limit before budgets existed)."""

BUDGET_RESERVE = 0.1
"""Fraction of the step budget the daqp caps leave for the rest of the step (the unconstrained
optimum, the fallback controller) and for iterations dearer than the calibrated ones."""

FEASIBILITY_TOL = 1e-9
"""Slack [same units as the constraint] with which a candidate plan is accepted as feasible
(the solver's own primal tolerance)."""


@dataclass(frozen=True)
class QpResult:
    """``δ = m - m*`` of one step and how the solver obtained it."""

    delta: NDArray[np.float64]  # (n_m,)
    outcome: QpOutcome
    stage: QpStage
    iterations: int  # daqp iterations of the step, both stages and any retry
    exitflag: int
    # BUDGET: the input-box relaxation's optimum if that stage converged (its plan meets the
    # input box but not the state box), else None.
    box_delta: NDArray[np.float64] | None = None
    iteration_cap: int = ITERATION_LIMIT  # the cap this step ran under (both stages together)
    relaxed: bool = False  # OPTIMAL only at RELAXED_PRIMAL_TOL (the knife-edge retry)


@dataclass(frozen=True)
class IterationCost:
    """Time of the two daqp models of a ``BoxQpSolver``: a solve of ``k`` iterations costs
    ``overhead + k · per_iteration`` (the update of the bounds and the call, then iterations
    whose cost is dominated by the slack check of every constraint row)."""

    box_overhead_s: float  # [s] update + solve call of the input-box model
    box_iteration_s: float  # [s] one input-box iteration
    full_overhead_s: float  # [s] update + solve call of the full model
    full_iteration_s: float  # [s] one full-QP iteration


NOMINAL_COST_MODEL = "daqp-nominal-1"
"""Names the constants below; it is part of every MPC/MPCMB design hash. Bump with them."""

CALL_OVERHEAD_S = 5e-6
"""[s] Nominal fixed cost of one daqp update + solve call."""
ITERATION_FLOOR_S = 2.5e-7
"""[s] Nominal fixed cost of one daqp iteration."""
BOX_OVERHEAD_S_PER_ENTRY = 1.5e-9
"""[s] Nominal call cost of the input-box model per entry of its n_m × n_m Hessian."""
BOX_ITERATION_S_PER_ENTRY = 2.0e-10
"""[s] Nominal iteration cost of the input-box model per Hessian entry."""
FULL_OVERHEAD_S_PER_ENTRY = 6.0e-10
"""[s] Nominal call cost of the full model per entry of its (n_m + 2S) × n_m rows."""
FULL_ITERATION_S_PER_ENTRY = 2.8e-10
"""[s] Nominal iteration cost of the full model per constraint-matrix entry."""


def nominal_cost(moves: int, state_rows: int) -> IterationCost:
    """The fixed cost model of a ``BoxQpSolver`` with ``moves`` variables and ``state_rows``
    state constraints (module docstring): a deterministic function of the problem size."""
    box = float(moves * moves)
    full = float((moves + state_rows) * moves)
    return IterationCost(
        box_overhead_s=CALL_OVERHEAD_S + BOX_OVERHEAD_S_PER_ENTRY * box,
        box_iteration_s=ITERATION_FLOOR_S + BOX_ITERATION_S_PER_ENTRY * box,
        full_overhead_s=CALL_OVERHEAD_S + FULL_OVERHEAD_S_PER_ENTRY * full,
        full_iteration_s=ITERATION_FLOOR_S + FULL_ITERATION_S_PER_ENTRY * full,
    )


@dataclass(frozen=True)
class StepLimits:
    """How many daqp iterations one step may spend (both stages together).

    With a time budget ``B`` (of which daqp gets ``B' = (1 - BUDGET_RESERVE) B``) and an
    ``IterationCost`` (a controller's: ``nominal_cost``, through ``StepLimits.nominal``): the
    input-box stage may run ``⌊(B' - o_box) / t_box⌋``
    iterations; after it used ``k`` the full QP may run ``⌊(B' - o_box - k·t_box - o_full) /
    t_full⌋`` (none left: it is not started). An explicit ``iteration_limit`` caps the two
    stages' sum as well. No budget and no limit: 5000 per solve.
    """

    budget_s: float | None = None  # [s] time budget of the step's QP work
    iteration_limit: int | None = None  # daqp iterations of the step, both stages
    cost: IterationCost | None = None  # required with budget_s

    def __post_init__(self) -> None:
        if self.budget_s is not None and self.cost is None:
            raise ValueError("StepLimits: a time budget needs an IterationCost")

    @classmethod
    def nominal(
        cls, budget_s: float | None, iteration_limit: int | None, moves: int, state_rows: int
    ) -> StepLimits:
        """The limits of a controller: the budget through ``nominal_cost`` of its size."""
        cost = nominal_cost(moves, state_rows) if budget_s is not None else None
        return cls(budget_s, iteration_limit, cost)

    def describe(self) -> dict[str, float | int | str | None]:
        """What the limits are, for the design hash and the flight log: the budget, the
        explicit limit, the cost model and the caps it gives (the full QP's after 0
        input-box iterations)."""
        return {
            "budget_s": self.budget_s,
            "iteration_limit": self.iteration_limit,
            "cost_model": NOMINAL_COST_MODEL if self.cost is not None else None,
            "box_cap": self.box_cap() if self.bounded else ITERATION_LIMIT,
            "full_cap": self.full_cap(0) if self.bounded else ITERATION_LIMIT,
        }

    @property
    def bounded(self) -> bool:
        return self.budget_s is not None or self.iteration_limit is not None

    def box_cap(self) -> int:
        """Iterations the input-box stage may use."""
        cap = ITERATION_LIMIT
        if self.budget_s is not None and self.cost is not None:
            c = self.cost
            usable = self.budget_s * (1.0 - BUDGET_RESERVE)
            cap = min(cap, int((usable - c.box_overhead_s) // c.box_iteration_s))
        if self.iteration_limit is not None:
            cap = min(cap, self.iteration_limit)
        return max(cap, 1)

    def full_cap(self, box_iterations: int) -> int:
        """Iterations left for the full QP after the input-box stage used ``box_iterations``
        (0: do not start it)."""
        cap = ITERATION_LIMIT
        if self.budget_s is not None and self.cost is not None:
            c = self.cost
            usable = self.budget_s * (1.0 - BUDGET_RESERVE)
            left = usable - c.box_overhead_s - box_iterations * c.box_iteration_s
            cap = min(cap, int((left - c.full_overhead_s) // c.full_iteration_s))
        if self.iteration_limit is not None:
            cap = min(cap, self.iteration_limit - box_iterations)
        return max(cap, 0)

    def retry_cap(self, box_iterations: int, full_iterations: int) -> int:
        """Iterations a second (cold) full solve may use after a first one used
        ``full_iterations``: the rest of ``full_cap``, less a second full overhead."""
        cap = self.full_cap(box_iterations) - full_iterations
        if self.budget_s is not None and self.cost is not None:
            c = self.cost
            cap -= int(np.ceil(c.full_overhead_s / c.full_iteration_s))
        return max(cap, 0)

    def total_cap(self) -> int:
        """The most iterations a step can spend (the cap reported with a result)."""
        if not self.bounded:
            return 2 * ITERATION_LIMIT
        return max(self.box_cap(), self.full_cap(0))


class BoxQpSolver:
    """``min ½ δᵀHδ`` s.t. ``lo_u ≤ δ ≤ hi_u``, ``lo_x ≤ Γ_x δ ≤ hi_x``, by the three stages of
    the module docstring; two daqp workspaces set up once, warm-started by daqp itself (each
    keeps its last working set, which the receding horizon changes little).

    ``limits`` bounds the daqp iterations of one ``solve`` (``StepLimits``); a solve that
    reaches its cap returns outcome BUDGET and the model that reached it forgets its working
    set, so the next step starts cold instead of from a half-built set.
    """

    def __init__(
        self,
        H: NDArray[np.float64],
        state_rows: NDArray[np.float64],
        limits: StepLimits | None = None,
    ) -> None:
        n = H.shape[0]
        self.n = n
        self.m_x = state_rows.shape[0]
        Hc = np.array(H, dtype=float, order="C")  # daqp takes a writable buffer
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
            model.settings = {"primal_tol": DAQP_PRIMAL_TOL, "iter_limit": ITERATION_LIMIT}
        self._caps = [ITERATION_LIMIT, ITERATION_LIMIT]  # iter_limit now set on (bounds, full)
        self._sense_u = np.zeros(n, dtype=np.int32)
        self._cold_u = np.zeros(n, dtype=np.int32)
        self._cold_full = np.zeros(n + self.m_x, dtype=np.int32)
        self._lo = np.empty(n + self.m_x)
        self._hi = np.empty(n + self.m_x)
        # Start (bounds, full) cold at the next solve: folded into that solve's update of the
        # bounds, because an update of the full model costs about 1 ms at N = 800.
        self._cold_next = [False, False]
        self.limits = StepLimits()
        self._box_cap = ITERATION_LIMIT
        self.set_limits(limits if limits is not None else StepLimits())

    def set_limits(self, limits: StepLimits) -> None:
        """Bound the iterations of every following ``solve``."""
        self.limits = limits
        self._box_cap = limits.box_cap() if limits.bounded else ITERATION_LIMIT

    def _set_cap(self, which: int, cap: int) -> None:
        if self._caps[which] != cap:
            model = self._full if which else self._bounds
            settings = model.settings
            settings["iter_limit"] = int(cap)
            model.settings = settings
            self._caps[which] = cap

    def reset(self) -> None:
        """Forget the working sets (next solves start cold)."""
        self._cold_next = [True, True]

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
        (the clipped unconstrained plan) instead of daqp's last working set, and the full QP
        cold; better when those sets are stale (the previous steps needed no QP, or solved a
        different problem).
        """
        limits = self.limits
        bounded = limits.bounded
        total_cap = limits.total_cap()
        self._set_cap(0, self._box_cap)
        if guess_working_set:
            sense = self._sense_u
            sense[:] = 0
            sense[hi_u < 0.0] = _DAQP_ACTIVE
            sense[lo_u > 0.0] = _DAQP_ACTIVE | _DAQP_LOWER
            self._bounds.update(bupper=hi_u, blower=lo_u, sense=sense)
        elif self._cold_next[0]:
            self._bounds.update(bupper=hi_u, blower=lo_u, sense=self._cold_u)
        else:
            self._bounds.update(bupper=hi_u, blower=lo_u)
        self._cold_next[0] = False
        delta, _, flag, info = self._bounds.solve()
        iterations = int(info["iterations"])
        box_delta = None
        if flag >= 1:
            dx = state_delta(delta)
            if np.all(dx <= hi_x + FEASIBILITY_TOL) and np.all(dx >= lo_x - FEASIBILITY_TOL):
                return QpResult(
                    delta, QpOutcome.OPTIMAL, QpStage.INPUT_BOXES, iterations, flag, None, total_cap
                )
            box_delta = np.array(delta)
        elif bounded and flag == _DAQP_EXIT_ITERLIMIT:
            self._cold_next[0] = True  # a half-built set: start the next step cold
            return self._budget(QpStage.INPUT_BOXES, iterations, flag, None, total_cap)
        full_cap = limits.full_cap(iterations) if bounded else ITERATION_LIMIT
        if full_cap < 1:
            return self._budget(QpStage.FULL, iterations, 0, box_delta, total_cap)
        lo, hi = self._lo, self._hi
        lo[: self.n] = lo_u
        hi[: self.n] = hi_u
        lo[self.n :] = lo_x
        hi[self.n :] = hi_x
        self._set_cap(1, full_cap)
        if guess_working_set or self._cold_next[1]:
            self._full.update(bupper=hi, blower=lo, sense=self._cold_full)
        else:
            self._full.update(bupper=hi, blower=lo)
        self._cold_next[1] = False
        delta, _, flag, info = self._full.solve()
        used = int(info["iterations"])
        if flag < 0 and flag not in (DAQP_EXIT_INFEASIBLE, _DAQP_EXIT_ITERLIMIT):
            # A stale working set can be singular or cycle: one cold retry, within the cap.
            left = limits.retry_cap(iterations, used) if bounded else ITERATION_LIMIT
            if left >= 1:
                self._set_cap(1, left)
                self._full.update(sense=self._cold_full)
                delta, _, flag, info = self._full.solve()
                used += int(info["iterations"])
            else:
                flag = _DAQP_EXIT_ITERLIMIT
        relaxed = False
        if flag == DAQP_EXIT_INFEASIBLE:
            # A working set that certified infeasibility is no warm start for anything.
            self._cold_next[1] = True
            left = limits.retry_cap(iterations, used) if bounded else ITERATION_LIMIT
            if left >= 1:
                self._full.update(sense=self._cold_full)
                # Knife edge: a plan with zero slack (e.g. braking at u_max that stops exactly
                # at the wall, as the nominal closed loop produces when it holds a plan
                # against the box) is declared infeasible at 1e-9 by rounding. One cold
                # retry at RELAXED_PRIMAL_TOL, accepted only if its plan really is within it.
                self._set_cap(1, left)
                self._set_primal_tol(RELAXED_PRIMAL_TOL)
                delta2, _, flag2, info = self._full.solve()
                self._set_primal_tol(DAQP_PRIMAL_TOL)
                used += int(info["iterations"])
                if flag2 >= 1 and self._within(
                    np.asarray(delta2), lo_u, hi_u, lo_x, hi_x, state_delta, RELAXED_PRIMAL_TOL
                ):
                    delta, flag, relaxed = delta2, flag2, True
                elif flag2 == _DAQP_EXIT_ITERLIMIT:
                    flag = flag2
        iterations += used
        if bounded and flag == _DAQP_EXIT_ITERLIMIT:
            self._cold_next[1] = True  # a half-built set: start the next step cold
            return self._budget(QpStage.FULL, iterations, flag, box_delta, total_cap)
        if flag >= 1:
            outcome = QpOutcome.OPTIMAL
        else:
            outcome = QpOutcome.INFEASIBLE if flag == DAQP_EXIT_INFEASIBLE else QpOutcome.FAILED
            self._cold_next[1] = True
        return QpResult(
            np.asarray(delta),
            outcome,
            QpStage.FULL,
            iterations,
            int(flag),
            box_delta,
            total_cap,
            relaxed,
        )

    def _set_primal_tol(self, tol: float) -> None:
        settings = self._full.settings
        settings["primal_tol"] = tol
        self._full.settings = settings

    @staticmethod
    def _within(
        delta: NDArray[np.float64],
        lo_u: NDArray[np.float64],
        hi_u: NDArray[np.float64],
        lo_x: NDArray[np.float64],
        hi_x: NDArray[np.float64],
        state_delta: StateDelta,
        tol: float,
    ) -> bool:
        """Does δ meet every bound to ``tol``?"""
        if np.any(delta > hi_u + tol) or np.any(delta < lo_u - tol):
            return False
        dx = state_delta(delta)
        return bool(np.all(dx <= hi_x + tol) and np.all(dx >= lo_x - tol))

    def _budget(
        self,
        stage: QpStage,
        iterations: int,
        flag: int,
        box_delta: NDArray[np.float64] | None,
        total_cap: int,
    ) -> QpResult:
        return QpResult(
            np.zeros(self.n), QpOutcome.BUDGET, stage, iterations, int(flag), box_delta, total_cap
        )
