"""The vehicle's z input box (groundstation.control.authority) and the designs on an
asymmetric box: invariance, the LQR inside the inner set, the MPC's box and reach."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from groundstation.control.authority import (
    GRID_STEP,
    ZAuthority,
    candidate_bounds,
    pick_bounds,
    quantised,
    z_input_bounds,
)
from groundstation.control.condensing import condense, reach_bounds
from groundstation.control.controller import ControllerKind, ControllerOptions, EicBranch
from groundstation.control.design import compute_axis_design, design_key
from groundstation.control.eic import EicController
from groundstation.control.factory import controller_model, make_axis_controller
from groundstation.control.ic import IcController
from groundstation.control.model import Axis, axis_model

M, G = 0.032, 9.81
BOX = (-5.0, 2.5)  # a 10 % weak Crazyflie's: up to 0.396 N / 32 g - g, down the paper's
SHORT = replace(ControllerOptions(), horizon=60, qp_budget_s=None)


@pytest.fixture(scope="module")
def design():
    return compute_axis_design(axis_model(Axis.Z, input_bounds=BOX), SHORT)


def test_the_box_is_what_the_thrust_gives_within_the_papers():
    # the stock 2.1+ ceiling 0.44 N on 32 g: 3.94 m/s² up; the floor (0 N) allows -g < -5
    lo, hi = z_input_bounds(0.44, M, ZAuthority.ASYMMETRIC)
    assert (lo, hi) == (-5.0, pytest.approx(0.44 / M - G))
    assert z_input_bounds(0.44, M, ZAuthority.SYMMETRIC) == (-hi, hi)
    assert z_input_bounds(0.44, M, ZAuthority.PAPER) is None
    assert z_input_bounds(0.6, M, ZAuthority.SYMMETRIC) is None  # more than ±5: the paper's
    # a thrust floor above m (g - 5) narrows the lower side
    assert z_input_bounds(0.44, M, ZAuthority.ASYMMETRIC, f_min_n=0.2)[0] == pytest.approx(
        0.2 / M - G
    )


def test_candidates_cover_every_calibration_and_never_exceed_the_vehicle():
    cands = candidate_bounds(0.44, M, ZAuthority.ASYMMETRIC, (0.7, 1.3), limit_n=0.44)
    his = [c[1] for c in cands]
    assert his == sorted(his) and np.allclose(np.diff(his), GRID_STEP)
    assert his[-1] <= 0.44 / M - G  # the limit does not scale with the calibration
    for s in np.linspace(0.72, 1.3, 30):
        want = z_input_bounds(min(0.44, 0.44 * s), M, ZAuthority.ASYMMETRIC)
        got = pick_bounds(cands, want)
        assert got[1] <= want[1] + 1e-12 and want[1] - got[1] < GRID_STEP + 1e-9
    # a symmetric box quantises both sides; the paper's box stays the paper's
    assert quantised((-2.6, 2.6)) == (-2.5, 2.5) and quantised(None) is None


def test_the_sets_are_invariant_in_the_asymmetric_box(design):
    for level in design.levels.values():
        omega, K, A_K = level.omega, level.K, level.lqr.A_K
        v = omega.vertices()
        u = -(v @ K)
        assert u.min() >= BOX[0] - 1e-9 and u.max() <= BOX[1] + 1e-9
        assert np.all(np.abs(v) <= design.model.x_max + 1e-9)
        # e ∈ Ω ⇒ A_K e ∈ Ω (Ω a polygon: its vertices suffice)
        assert np.all(omega.F @ (A_K @ v.T) <= omega.g[:, None] + 1e-9)
        # the box is used: the upper side binds somewhere, the lower one is not mirrored
        assert u.max() == pytest.approx(BOX[1], abs=1e-6)
        assert u.min() < -BOX[1] - 0.5


def test_the_asymmetric_design_has_its_own_hash_and_the_papers_keeps_its(design):
    paper = axis_model(Axis.Z)
    assert design.key != design_key(paper, SHORT)
    symmetric = paper.with_input_bounds(-5.0, 5.0)
    assert symmetric.u_min is None and design_key(symmetric, SHORT) == design_key(paper, SHORT)


@pytest.mark.parametrize("cls", [IcController, EicController], ids=["ic", "eic"])
def test_the_high_gain_law_inside_the_inner_set_and_the_box_everywhere(design, cls):
    ic = cls(design)
    high = design.high
    rng = np.random.default_rng(5)
    window = np.zeros((ic.window_rows, 2))
    window[:, 0] = -0.3  # a constant reference: x̄ = (-0.3, 0)
    p_h = float(ic._gain_h @ window.ravel())
    v = high.omega.vertices()
    inside = 0
    for _ in range(200):
        w = rng.dirichlet(np.ones(len(v)))
        e = 0.98 * (w @ v)  # a point of Ω_h
        x = e + window[0]
        out = ic.step(x, window)
        assert out.branch is EicBranch.HIGH and out.c == 0.0
        assert out.u == pytest.approx(p_h - high.K @ x, abs=1e-12)
        inside += BOX[0] < out.u < BOX[1]
    assert inside > 150  # mostly unsaturated: the law itself
    # outside Ω_h (but in Ω_l) the interpolation never leaves the box either
    low = design.low.omega.vertices()
    for _ in range(200):
        e = 0.95 * (rng.dirichlet(np.ones(len(low))) @ low)
        out = ic.step(e + window[0], window)
        assert BOX[0] - 1e-12 <= out.u <= BOX[1] + 1e-12


@pytest.mark.parametrize("kind", [ControllerKind.MPC, ControllerKind.MPCMB])
def test_mpc_plans_in_the_asymmetric_box_and_its_reach_is_attained(kind):
    opts = replace(SHORT, z_input_bounds=BOX)
    ctrl = make_axis_controller(
        kind,
        Axis.Z,
        opts
        if kind is ControllerKind.MPC
        else replace(ControllerOptions(), qp_budget_s=None, z_input_bounds=BOX),
    )
    problem = ctrl.problem
    assert (problem.u_lo, problem.u_max) == BOX
    lo, hi = reach_bounds(problem)
    G1 = condense(problem, hessian=np.eye(problem.moves)).Gamma[1:].reshape(-1, problem.moves)
    for r in np.random.default_rng(2).choice(G1.shape[0], size=10, replace=False):
        up = np.where(G1[r] > 0, BOX[1], BOX[0])
        assert G1[r] @ up == pytest.approx(hi[r], rel=1e-9, abs=1e-12)
        assert G1[r] @ np.where(G1[r] > 0, BOX[0], BOX[1]) == pytest.approx(lo[r], abs=1e-12)
    # falling at 1.15 m/s 0.3 m above the floor towards a reference 5 cm above it: the plan
    # brakes at the box's upper side (0.26 m at 2.5 m/s²) and stays above the floor
    x0 = np.array([-0.95, -1.15])
    window = np.tile([-1.2, 0.0], (ctrl.window_rows, 1))
    plan = ctrl.plan(x0, window)
    assert plan.inputs.min() >= BOX[0] - 1e-7 and plan.inputs.max() <= BOX[1] + 1e-7
    assert plan.inputs.max() == pytest.approx(BOX[1], abs=1e-6)
    assert plan.states[:, 0].min() >= -1.25 - 1e-7
    out = ctrl.step(x0, window)
    assert BOX[0] <= out.u <= BOX[1]


def test_the_factory_designs_z_only_on_the_vehicles_box():
    opts = replace(ControllerOptions(), z_input_bounds=BOX)
    assert (controller_model(Axis.Z, opts).u_lo, controller_model(Axis.Z, opts).u_hi) == BOX
    x = controller_model(Axis.X, opts)
    assert x.symmetric and x.u_max == axis_model(Axis.X).u_max
    with pytest.raises(ValueError, match="interior"):
        axis_model(Axis.Z, input_bounds=(0.5, 2.0))
