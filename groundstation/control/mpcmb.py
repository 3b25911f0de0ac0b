"""Move-blocking MPC (Baca et al. 2019 style; paper §IV): an 8 s plan on a coarse grid.

**Grid.** Stage 0 is one step of the ``Ts = 0.01 s`` model (the input applied now);
then ``C = Σ pattern`` stages of the ``Ts2 = options.mpcmb_coarse_ts`` model
(``model.discretised(Ts2)``). With the authors' pattern ``[1,1,1,1,1,5,5,5,5,5,10]``,
``C = 40`` coarse stages of 0.2 s cover exactly 8 s after the fine step (the plan
reaches ``Ts + C·Ts2 = 8.01 s``). Predicted state ``x_i`` lies at ``t_i = Ts + (i-1)·Ts2``
(``i ≥ 1``) and is compared with the window row ``1 + (i-1)·Ts2/Ts`` (``Ts2/Ts`` must be
an integer), so the controller reads ``2 + C·Ts2/Ts`` rows (802 by default).

**Moves.** Block ``j`` of the pattern holds one move for ``pattern[j]`` consecutive
coarse stages. Untied (default): the fine stage has its own move ``m_0`` and the blocks
are ``m_1 … m_{len(pattern)}`` (12 variables). Tied (``options.mpcmb_tied``): the fine
stage applies the first block's move (11 variables).

**Cost** (paper eq. (4) on this grid, ``Q_h, R_h`` of the high gain)::

    Σ_{i=1}^{C} w [(x_i - x̄_i)ᵀQ(x_i - x̄_i) + u_iᵀR u_i] + u_0ᵀR u_0 + (x_{C+1} - x̄_{C+1})ᵀQ(…)

with ``w = Ts2/Ts`` (``MpcmbWeighting.SCALED``, default: each coarse stage weighted by
its length, so the cost approximates MPC's sum over 0.01 s samples) or ``w = 1``
(``UNSCALED``: sluggish, the QP becomes infeasible after about 4.5 s of the ω = 0.6
lemniscate, docs/control.md#scaled-and-unscaled-weights). Constraints: every move in the
input box, every predicted state ``x_1 … x_{C+1}`` in the state box.

Fast exact path: the unconstrained optimum is one affine map of ``(x_k, x̄)``
(precomputed, about 8 000 multiply-adds), then ``daqp_solver.BoxQpSolver`` (daqp). The
per-step budget (``options.qp_budget_s``) applies as for MPC, but the nominal cost of a daqp
iteration on 12 variables is well under a microsecond, so the caps it gives are daqp's 5 000
and only ``qp_iteration_limit`` ever binds.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from groundstation.control.condensing import DenseStateDelta, StageProblem
from groundstation.control.controller import (
    AxisController,
    ControllerKind,
    ControllerOptions,
    MpcmbWeighting,
)
from groundstation.control.daqp_solver import BoxQpSolver
from groundstation.control.exact_mpc import (
    ExactBoxMpc,
    cached_condense,
    mpc_design_key,
    step_limits,
)
from groundstation.control.model import Axis, AxisModel, GainLevel, axis_model, weights
from groundstation.core.errors import UserInputError

logger = logging.getLogger(__name__)


def coarse_ratio(model: AxisModel, coarse_ts: float) -> int:
    """``Ts2 / Ts`` as an integer (the window is sampled every that many rows)."""
    ratio = coarse_ts / model.Ts
    r = int(round(ratio))
    if r < 1 or abs(ratio - r) > 1e-9 * max(1.0, ratio):
        raise UserInputError(
            f"mpcmb_coarse_ts = {coarse_ts} s must be a whole multiple of Ts = {model.Ts} s "
            "(for example 0.2)"
        )
    return r


def mpcmb_problem(model: AxisModel, options: ControllerOptions) -> StageProblem:
    """The move-blocking problem of this module's docstring as a stage problem."""
    pattern = tuple(options.mpcmb_blocking)
    if not pattern or any(int(b) != b or b < 1 for b in pattern):
        raise UserInputError(
            f"mpcmb_blocking = {list(pattern)} must be a non-empty list of positive integers "
            "(coarse stages per move), for example [1, 1, 1, 1, 1, 5, 5, 5, 5, 5, 10]"
        )
    r = coarse_ratio(model, options.mpcmb_coarse_ts)
    coarse = model.discretised(options.mpcmb_coarse_ts)
    C = int(sum(pattern))
    S = 1 + C
    A = np.empty((S, 2, 2))
    B = np.empty((S, 2, 1))
    A[0], B[0] = model.A, model.B
    A[1:], B[1:] = coarse.A, coarse.B
    tied = bool(options.mpcmb_tied)
    n_moves = len(pattern) + (0 if tied else 1)
    first_block = 0 if tied else 1
    T = np.zeros((S, n_moves))
    T[0, 0] = 1.0
    stage = 1
    for j, length in enumerate(pattern):
        T[stage : stage + int(length), first_block + j] = 1.0
        stage += int(length)
    w = float(r) if options.mpcmb_weighting is MpcmbWeighting.SCALED else 1.0
    state_weight = np.full(S, w)
    state_weight[-1] = 1.0  # terminal weight Q_h, as in MPC
    input_weight = np.full(S, w)
    input_weight[0] = 1.0
    wh = weights(options.preset, model.axis, GainLevel.HIGH)
    sample_index = np.concatenate(([0], 1 + r * np.arange(S))).astype(np.intp)
    return StageProblem(
        A=A,
        B=B,
        Q=np.array(wh.Q, dtype=float),
        R=float(wh.R[0, 0]),
        state_weight=state_weight,
        input_weight=input_weight,
        blocking=T,
        sample_index=sample_index,
        stage_duration=np.concatenate(([model.Ts], np.full(C, options.mpcmb_coarse_ts))),
        x_max=np.array(model.x_max, dtype=float),
        u_max=float(model.u_max),
        u_min=None if model.symmetric else model.u_lo,
    )


def window_rows(options: ControllerOptions) -> int:
    """Rows of the reference window MPCMB reads: ``2 + Σ pattern · Ts2/Ts`` (802 by default)."""
    return mpcmb_problem(axis_model(Axis.Y), options).window_rows


class _AffineOptimum:
    """``(m*, X*) = L_x x_0 + L_r vec(x̄_0 … x̄_S)``, precomputed from the condensed problem."""

    def __init__(
        self,
        Phi: NDArray[np.float64],
        Gamma: NDArray[np.float64],
        Kx: NDArray[np.float64],
        Kr: NDArray[np.float64],
    ) -> None:
        n = Kx.shape[0]
        S1 = Phi.shape[0]
        G = Gamma.reshape(-1, n)
        self.n = n
        self.S1 = S1
        self.Lx = np.vstack([Kx, Phi.reshape(-1, 2) + G @ Kx])
        self.Lr = np.vstack([Kr, G @ Kr])

    def __call__(
        self, x0: NDArray[np.float64], refs: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        v = self.Lx @ x0 + self.Lr @ refs.reshape(-1)
        return v[: self.n], v[self.n :].reshape(self.S1, 2)


class Mpcmb(ExactBoxMpc):
    """Move-blocking MPC on the fast exact path (``build_mpcmb``)."""


def design_key(model: AxisModel, options: ControllerOptions) -> str:
    """The design key (= design hash) of the MPCMB of ``model``'s axis, without building it."""
    problem = mpcmb_problem(model, options)
    limits = step_limits(options, problem)
    return mpc_design_key(ControllerKind.MPCMB, model.axis.value, problem, limits, options)


def build_mpcmb(model: AxisModel, options: ControllerOptions) -> AxisController:
    """The move-blocking MPC of one axis; ``options.reference_solver`` selects CVXPY."""
    problem = mpcmb_problem(model, options)
    limits = step_limits(options, problem)  # checked before the design
    if options.reference_solver:
        from groundstation.control.mpc_reference import ReferenceMpc

        return ReferenceMpc(kind=ControllerKind.MPCMB, problem=problem)
    key = mpc_design_key(ControllerKind.MPCMB, model.axis.value, problem, limits, options)
    cond = cached_condense(ControllerKind.MPCMB, model.axis.value, key, problem)
    solver = BoxQpSolver(cond.H, cond.state_rows)
    return Mpcmb(
        kind=ControllerKind.MPCMB,
        problem=problem,
        unconstrained=_AffineOptimum(cond.Phi, cond.Gamma, *cond.optimum_rows()),
        solver=solver,
        state_delta=DenseStateDelta(cond.state_rows),
        limits=limits,
        design_key=key,
    )
