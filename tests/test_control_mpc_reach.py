"""The reachability bound of the exact MPC: what the input box can reach, and the steps it
certifies infeasible before any solve (a vehicle on the floor whose estimate reads below it).

Independent checks: the reachable interval of each predicted state by simulating the
bang-bang input that attains it (``StageProblem.rollout``); infeasibility by daqp itself on
the same bounds (``BoxQpSolver.solve``, which the certificate skips).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.control.condensing import condense, reach_bounds
from groundstation.control.controller import ControllerKind, ControllerOptions, ControlStatus
from groundstation.control.diagnostics import QpOutcome, QpStage
from groundstation.control.factory import make_axis_controller
from groundstation.control.model import Axis, axis_model
from groundstation.control.mpc import build_mpc, mpc_problem
from groundstation.control.mpcmb import build_mpcmb

SHORT = replace(ControllerOptions(), horizon=60)


@pytest.mark.parametrize("kind", ["mpc", "mpcmb"])
def test_reach_bounds_are_attained_by_the_bang_bang_input(kind: str) -> None:
    model = axis_model(Axis.Z)
    ctrl = build_mpc(model, SHORT) if kind == "mpc" else build_mpcmb(model, ControllerOptions())
    problem = ctrl.problem
    lo, hi = reach_bounds(problem)
    np.testing.assert_allclose(lo, -hi, rtol=0, atol=1e-15)  # the symmetric box
    widths = hi.reshape(problem.stages, 2)
    G = condense(problem, hessian=np.eye(problem.moves)).Gamma[1:]  # (S, 2, n_m)
    x0 = np.array([0.3, -0.5])
    free = problem.rollout(x0, np.zeros(problem.moves))[1:]
    rng = np.random.default_rng(3)
    for i in rng.choice(problem.stages, size=8, replace=False):
        for j in range(2):
            m = problem.u_max * np.sign(G[i, j])  # the input that pushes row (i, j) furthest
            reached = problem.rollout(x0, m)[i + 1, j]
            assert reached - free[i, j] == pytest.approx(widths[i, j], rel=1e-9, abs=1e-12)
            # no admissible input gets further: the bound is the interval's end
            other = problem.rollout(x0, rng.uniform(-1, 1, problem.moves) * problem.u_max)
            assert abs(other[i + 1, j] - free[i, j]) <= widths[i, j] + 1e-12


@settings(max_examples=60, deadline=None)
@given(
    p=st.floats(-1.4, -1.2),
    v=st.floats(-1.0, 1.0),
    ref=st.floats(-1.25, -0.5),
)
def test_a_certified_step_is_one_daqp_finds_infeasible(p: float, v: float, ref: float) -> None:
    """Soundness: whenever the step says infeasible without a solve, daqp, given the same
    bounds, says infeasible too (z axis near the floor, the box edge at -1.25 m)."""
    ctrl = _short_z()
    ctrl.reset()
    x0 = np.array([p, v])
    window = np.tile([ref, 0.0], (ctrl.window_rows, 1))
    out = ctrl.step(x0, window)
    if not (out.status is ControlStatus.INFEASIBLE and out.qp.iterations == 0):
        return
    m, X = ctrl._unconstrained(x0, ctrl._refs(window))
    Xs = X[1:].reshape(-1)
    hi = ctrl._x_hi
    result = ctrl._solver.solve(
        lo_u=ctrl._u_lo - m,
        hi_u=ctrl._u_max - m,
        lo_x=-hi - Xs,
        hi_x=hi - Xs,
        state_delta=ctrl._state_delta,
        guess_working_set=True,
    )
    assert result.outcome is QpOutcome.INFEASIBLE
    assert out.u == pytest.approx(float(np.clip(m[0], -ctrl._u_max, ctrl._u_max)))


_SHORT_Z: list = []


def _short_z():
    if not _SHORT_Z:
        _SHORT_Z.append(build_mpc(axis_model(Axis.Z), replace(SHORT, qp_budget_s=None)))
    return _SHORT_Z[0]


def test_below_the_floor_on_the_ground_is_infeasible_without_a_solve() -> None:
    """An estimate 15 mm below the floor at rest (the Lighthouse bias of a vehicle on the
    ground): no input lifts it 15 mm in one 10 ms step, so the QP is infeasible; the step
    says so with 0 daqp iterations and applies the saturated unconstrained input."""
    ctrl = make_axis_controller(ControllerKind.MPC, Axis.Z, ControllerOptions())
    x0 = np.array([-1.265, 0.0])
    window = np.tile([-1.265, 0.0], (ctrl.window_rows, 1))
    window[100:, 0] = -0.45  # the take-off to 0.8 m after a second
    out = ctrl.step(x0, window)
    assert out.status is ControlStatus.INFEASIBLE
    assert out.qp.stage is QpStage.FULL and out.qp.iterations == 0
    m, _ = ctrl._unconstrained(x0, ctrl._refs(window))
    assert out.u == pytest.approx(float(np.clip(m[0], -5.0, 5.0)))
    # inside the box the same window solves as before
    ctrl.reset()
    assert ctrl.step(np.array([-1.2, 0.0]), window).status is ControlStatus.OK


def test_the_problem_of_the_mpc_is_the_one_bounded() -> None:
    problem = mpc_problem(axis_model(Axis.Z), SHORT)
    w = reach_bounds(problem)[1].reshape(problem.stages, 2)
    t = np.arange(1, problem.stages + 1) * 0.01
    # a double integrator from rest under ±u_max: ½ u_max t² and u_max t
    np.testing.assert_allclose(w[:, 0], 0.5 * 5.0 * t**2, rtol=1e-9)
    np.testing.assert_allclose(w[:, 1], 5.0 * t, rtol=1e-9)
