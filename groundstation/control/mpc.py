"""MPC with an 8 s horizon (N = 800), exact, in about a tenth of a millisecond per step.

Paper eq. (4) at the current step, with the window ``x̄_0 … x̄_N`` (row 0 = x̄_k, the
current state's reference, so the controller reads N + 1 rows)::

    min_{u_0..u_{N-1}}  Σ_{i=0}^{N-1} [(x_i - x̄_i)ᵀQ_h(x_i - x̄_i) + u_iᵀR_h u_i]
                        + (x_N - x̄_N)ᵀQ_h(x_N - x̄_N)
    s.t. x_{i+1} = A x_i + B u_i,  u_lo ≤ u_i ≤ u_hi,  |x_i| ≤ x_max (i = 1..N),  x_0 = x_k.

``Q_h, R_h`` = ``weights(preset, axis, HIGH)``; the terminal weight is ``Q_h``. The state
of the current step is given, so it carries no constraint (a state outside the box still
gets a plan back into it).

Fast exact path (``exact_mpc.ExactBoxMpc``): the unconstrained optimum by an O(N)
tracking sweep (``horizon_tracker``); if it is feasible it is the answer (most steps of a
tracking run); else the input-box relaxation with daqp, accepted if its plan meets the state
box; else the full condensed QP with daqp (``daqp_solver``). Infeasible QP → status
INFEASIBLE and the unconstrained ``u_0`` (≈ the preview LQR's) saturated to the input box;
a current state that no admissible input brings back into the box in time (a row of
``Φ x_0`` outside it by more than the input box can move it) is found infeasible before any
solve.

Per-step limits (``options.qp_budget_s``, default 10 ms per axis step; ``qp_iteration_limit``):
the daqp iterations of a step are capped (``daqp_solver.StepLimits``, fixed caps from the
budget and the problem's size, part of the design hash). A step that reaches the cap has
status SOLVER_FAILURE and applies the ``u_0`` of a move-blocked MPC on the same window
(``fallback_controller``: MPCMB's grid cut to 39 coarse stages, 12 moves, the state box on
its grid), else the input-box relaxation's ``u_0``, else the saturated unconstrained one.
``python -m benchmarks mpc_budget`` times hard steps with and without the budget.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from groundstation.control.condensing import LtiStateDelta, StageProblem
from groundstation.control.controller import AxisController, ControllerKind, ControllerOptions
from groundstation.control.daqp_solver import BoxQpSolver
from groundstation.control.exact_mpc import (
    ExactBoxMpc,
    cached_condense,
    mpc_design_key,
    step_limits,
)
from groundstation.control.horizon_tracker import FiniteHorizonTracker
from groundstation.control.interruptible import checkpoint
from groundstation.control.model import AxisModel, GainLevel, weights
from groundstation.core.errors import UserInputError

logger = logging.getLogger(__name__)


def mpc_problem(model: AxisModel, options: ControllerOptions) -> StageProblem:
    """Paper eq. (4) as a stage problem: N stages of the Ts model, one move per stage."""
    N = int(options.horizon)
    if N < 2:
        raise UserInputError(f"MPC horizon must be at least 2 samples, got {N}")
    w = weights(options.preset, model.axis, GainLevel.HIGH)
    return StageProblem(
        A=np.broadcast_to(model.A, (N, 2, 2)).copy(),
        B=np.broadcast_to(model.B, (N, 2, 1)).copy(),
        Q=np.array(w.Q, dtype=float),
        R=float(w.R[0, 0]),
        state_weight=np.ones(N),
        input_weight=np.ones(N),
        blocking=np.eye(N),
        sample_index=np.arange(N + 1),
        stage_duration=np.full(N, model.Ts),
        x_max=np.array(model.x_max, dtype=float),
        u_max=float(model.u_max),
        u_min=None if model.symmetric else model.u_lo,
    )


FALLBACK_ITERATIONS = 200
"""daqp iterations the fallback move-blocked MPC may use (it needs a dozen or two)."""


def fallback_controller(model: AxisModel, options: ControllerOptions) -> ExactBoxMpc | None:
    """The move-blocked MPC whose ``u_0`` a budget-limited MPC step applies (if it solves).

    MPCMB's default grid and scaled weights (not the ``mpcmb_*`` options, which configure the
    MPCMB controller), with the blocking pattern cut so that it reads no more than MPC's
    ``N + 1`` window rows: ``C = ⌊(N - 1)·Ts/Ts2⌋`` coarse stages (39, 7.8 s, at N = 800).
    Its plan meets the state box at its grid points, which the input-box relaxation does
    not; None when the horizon is shorter than one coarse stage.
    """
    from groundstation.control.mpcmb import build_mpcmb, coarse_ratio

    defaults = ControllerOptions()
    r = coarse_ratio(model, defaults.mpcmb_coarse_ts)
    C = (int(options.horizon) - 1) // r
    pattern: list[int] = []
    for block in defaults.mpcmb_blocking:
        take = min(int(block), C - sum(pattern))
        if take < 1:
            break
        pattern.append(take)
    if not pattern:
        return None
    fb_options = replace(
        defaults,
        preset=options.preset,
        mpcmb_blocking=tuple(pattern),
        qp_budget_s=None,
        qp_iteration_limit=FALLBACK_ITERATIONS,
    )
    fallback = build_mpcmb(model, fb_options)
    return fallback if isinstance(fallback, ExactBoxMpc) else None


def window_rows(options: ControllerOptions) -> int:
    """Rows of the reference window MPC reads: x̄_k … x̄_{k+N} (N + 1)."""
    return int(options.horizon) + 1


class Mpc(ExactBoxMpc):
    """MPC, N = options.horizon, on the fast exact path (``build_mpc``)."""


def design_key(model: AxisModel, options: ControllerOptions) -> str:
    """The design key (= design hash) of the MPC of ``model``'s axis, without building it."""
    problem = mpc_problem(model, options)
    limits = step_limits(options, problem)
    return mpc_design_key(ControllerKind.MPC, model.axis.value, problem, limits, options)


def build_mpc(model: AxisModel, options: ControllerOptions) -> AxisController:
    """The MPC controller of one axis (offline design: about a second at N = 800; the
    condensed Hessian comes from the design cache when it is there).

    ``options.reference_solver`` selects the CVXPY + Clarabel formulation instead.
    """
    problem = mpc_problem(model, options)
    limits = step_limits(options, problem)  # checked before the (slow) design
    if options.reference_solver:
        from groundstation.control.mpc_reference import ReferenceMpc

        return ReferenceMpc(kind=ControllerKind.MPC, problem=problem)
    key = mpc_design_key(ControllerKind.MPC, model.axis.value, problem, limits, options)
    tracker = FiniteHorizonTracker.design(
        A=model.A, B=model.B, Q=problem.Q, R=problem.R, Q_N=problem.Q, N=problem.stages
    )
    checkpoint()
    cond = cached_condense(ControllerKind.MPC, model.axis.value, key, problem)
    if logger.isEnabledFor(logging.DEBUG):
        logger.debug("MPC %s: cond(H) = %.3g", model.axis.value, cond.condition_number())
    checkpoint()
    solver = BoxQpSolver(cond.H, cond.state_rows)
    checkpoint()
    return Mpc(
        kind=ControllerKind.MPC,
        problem=problem,
        unconstrained=tracker.solve,
        solver=solver,
        state_delta=LtiStateDelta(model.A, model.B, problem.stages),
        limits=limits,
        design_key=key,
        fallback=fallback_controller(model, options) if limits.bounded else None,
    )
