"""IC and eIC: theorems on the designed sets, on the linear model.

See docs/control.md#interpolating-control.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from groundstation.control.controller import (
    ControllerOptions,
    ControlStatus,
    EicBranch,
    PreviewWindow,
)
from groundstation.control.design import AxisDesign, design_axis
from groundstation.control.eic import EicController
from groundstation.control.ic import IcController
from groundstation.control.lqr_tracker import LqrTracker
from groundstation.control.model import Axis
from groundstation.control.polytope import Polytope
from groundstation.core.errors import UserInputError

N = 800
AXES = (Axis.Y, Axis.Z)


@cache
def design(axis: Axis, window: PreviewWindow = PreviewWindow.CURRENT) -> AxisDesign:
    return design_axis(axis, ControllerOptions(preview_window=window), use_cache=False)


def random_window(rng: np.random.Generator, axis: Axis, rows: int = N) -> np.ndarray:
    """A smooth random reference: a sinusoid in position with its velocity (or zero velocity)."""
    m = design(axis).model
    t = np.arange(rows) * m.Ts
    amp, omega, phase = rng.uniform(0.2, 0.8) * m.x_max[0], rng.uniform(0.2, 1.0), rng.uniform(0, 6)
    w = np.empty((rows, 2))
    w[:, 0] = amp * np.cos(omega * t + phase)
    w[:, 1] = -amp * omega * np.sin(omega * t + phase) * rng.integers(0, 2)
    return w


def point_in(P: Polytope, rng: np.random.Generator) -> np.ndarray:
    v = P.vertices()
    return rng.dirichlet(np.ones(len(v)) * 0.5) @ v


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("cls", [IcController, EicController])
def test_inside_shifted_high_set_equals_the_lqr_tracker(axis: Axis, cls: type) -> None:
    d = design(axis)
    ctrl, lqr = cls(d), LqrTracker(d)
    rng = np.random.default_rng(21)
    for _ in range(500):
        window = random_window(rng, axis)
        x = window[0] + point_in(d.high.omega, rng)
        out = ctrl.step(x, window)
        assert out.branch is EicBranch.HIGH
        assert out.status is ControlStatus.OK
        assert out.c == 0.0
        assert out.u == lqr.step(x, window).u


@pytest.mark.parametrize("axis", AXES)
def test_eic_inner_box_shortcut_changes_no_step(axis: Axis) -> None:
    """The high set's inner box only skips the F_h e ≤ g_h product: every output (branch, u,
    c) equals the one without it, for errors inside, around and far beyond the box."""
    d = design(axis)
    fast, full = EicController(d), EicController(d)
    full._box_h = (-1.0, -1.0)  # never inside: always the full test
    a, b = fast._box_h
    assert a > 0.0 and b > 0.0
    rng = np.random.default_rng(3)
    for scale in (0.5, 1.0, 1.1, 4.0):
        for _ in range(100):
            window = random_window(rng, axis)
            x = window[0] + rng.uniform(-1.0, 1.0, 2) * [a, b] * scale
            got, want = fast.step(x, window), full.step(x, window)
            assert (got.branch, got.u, got.c, got.status) == (
                want.branch,
                want.u,
                want.c,
                want.status,
            )


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("cls", [IcController, EicController])
def test_c_is_always_in_the_unit_interval(axis: Axis, cls: type) -> None:
    d = design(axis)
    ctrl = cls(d)
    rng = np.random.default_rng(22)
    seen = set()
    for _ in range(2000):
        window = random_window(rng, axis)
        x = rng.uniform(-1.2, 1.2, 2) * d.model.x_max
        out = ctrl.step(x, window)
        seen.add(out.branch)
        assert 0.0 <= out.c <= 1.0
        assert abs(out.u) <= d.model.u_max
        assert out.solve_time_s > 0.0
        assert (out.status is ControlStatus.FALLBACK) == (out.branch is EicBranch.OUTSIDE)
    expected = (
        {EicBranch.HIGH, EicBranch.LOW_HIGH, EicBranch.OUTSIDE}
        if cls is IcController
        else {EicBranch.HIGH, EicBranch.MEDIUM_HIGH, EicBranch.LOW_MEDIUM, EicBranch.OUTSIDE}
    )
    assert expected <= seen


@pytest.mark.parametrize("axis", AXES)
def test_outside_low_set_falls_back_to_the_saturated_low_gain_law(axis: Axis) -> None:
    d = design(axis)
    ic, eic = IcController(d), EicController(d)
    window = np.zeros((N, 2))
    window[:, 0] = 0.3
    Kl = d.low.K
    for x in (np.array([0.0, 4.99]), np.array([-0.9 * d.model.x_max[0], -4.9])):
        assert not d.low.omega.contains(x)
        out = ic.step(x, window)
        assert out.status is ControlStatus.FALLBACK and out.branch is EicBranch.OUTSIDE
        u_l = -Kl @ x + d.low.preview.ravel() @ window.ravel()
        assert out.u == pytest.approx(np.clip(u_l, -5.0, 5.0), abs=1e-12)
        out = eic.step(x, window)
        assert out.status is ControlStatus.FALLBACK and out.branch is EicBranch.OUTSIDE
        u_l = -Kl @ x + d.low.setpoint @ window[0]
        assert out.u == pytest.approx(np.clip(u_l, -5.0, 5.0), abs=1e-12)


@pytest.mark.parametrize("axis", AXES)
def test_ic_input_is_the_interpolation_of_the_two_trackers(axis: Axis) -> None:
    """u = -K_l r + c L_l R + -K_h (x - r) + (1 - c) L_h R, with (c, r) from the LP."""
    d = design(axis)
    ic = IcController(d)
    rng = np.random.default_rng(23)
    checked = 0
    while checked < 200:
        window = random_window(rng, axis)
        x = point_in(d.low.omega, rng)
        out = ic.step(x, window)
        if out.branch is not EicBranch.LOW_HIGH:
            continue
        res = ic._lp.solve(x, None, window[0])
        pl, ph = d.low.preview.ravel() @ window.ravel(), d.high.preview.ravel() @ window.ravel()
        u = -d.low.K @ res.r + res.c * pl - d.high.K @ (x - res.r) + (1 - res.c) * ph
        assert out.c == res.c
        assert out.u == pytest.approx(np.clip(u, -5, 5), abs=1e-12)
        checked += 1


def simulate_regulation(ctrl, d: AxisDesign, x0: np.ndarray, steps: int) -> tuple:
    """Linear model x⁺ = A x + B u to the origin (zero reference window)."""
    A, B = d.model.A, d.model.B.reshape(-1)
    window = np.zeros((ctrl.window_rows, 2))
    x = x0.copy()
    xs, cs, branches = [x.copy()], [], []
    for _ in range(steps):
        out = ctrl.step(x, window)
        cs.append(out.c)
        branches.append(out.branch)
        x = A @ x + B * out.u
        xs.append(x.copy())
    return np.array(xs), np.array(cs), branches


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("cls", [IcController, EicController])
def test_regulation_from_the_low_set_respects_constraints_and_converges(
    axis: Axis, cls: type
) -> None:
    d = design(axis)
    ctrl = cls(d)
    rng = np.random.default_rng(24)
    v = d.low.omega.vertices()
    starts = [0.999 * v[i] for i in rng.choice(len(v), 6, replace=False)]
    starts += [point_in(d.low.omega, rng) for _ in range(6)]
    for x0 in starts:
        xs, cs, branches = simulate_regulation(ctrl, d, x0, 3000)
        # State constraints hold and the LP stays feasible (never OUTSIDE).
        assert np.all(np.abs(xs) <= d.model.x_max + 1e-9)
        assert EicBranch.OUTSIDE not in branches
        if cls is IcController:
            # IC: x ∈ c Ω_l ⊕ (1-c) Ω_h ⊆ Ω_l at every step (Ω_h ⊆ Ω_l).
            assert np.all(d.low.omega.contains(xs, tol=1e-9))
        # Converges to the origin: inside Ω_h (c = 0) and then to zero.
        assert cs[-1] == 0.0
        assert np.max(np.abs(xs[-1])) < 1e-3
        if cls is IcController:
            # IC's coefficient is non-increasing along the closed loop.
            assert np.all(np.diff(cs) <= 1e-9)


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("cls", [IcController, EicController])
def test_regulation_inputs_need_no_saturation(axis: Axis, cls: type) -> None:
    """From Ω_l the interpolated input is a convex combination of admissible inputs."""
    d = design(axis)
    ctrl = cls(d)
    A, B = d.model.A, d.model.B.reshape(-1)
    window = np.zeros((N, 2))
    rng = np.random.default_rng(25)
    interpolated = 0
    res = None
    v = d.low.omega.vertices()
    for i in rng.choice(len(v), 4, replace=False):
        x = 0.999 * v[i]
        for _ in range(1500):
            out = ctrl.step(x, window)
            if out.branch is EicBranch.LOW_HIGH:  # IC
                res = ctrl._lp.solve(x, None, window[0])
                u = -d.low.K @ res.r - d.high.K @ (x - res.r)
            elif out.branch is EicBranch.MEDIUM_HIGH:
                xbar = window[0]
                res = ctrl._lp_mh.solve(x, xbar, xbar)
                u = -d.medium.K @ res.r - d.high.K @ (x - res.r)
            elif out.branch is EicBranch.LOW_MEDIUM:
                res = ctrl._lp_lm.solve(x, None, window[0])
                u = -d.low.K @ res.r - d.medium.K @ (x - res.r)
            else:
                assert out.branch is EicBranch.HIGH
                u = -d.high.K @ x
            assert out.branch is EicBranch.HIGH or res.c == out.c
            assert abs(u) <= d.model.u_max + 1e-9
            assert out.u == pytest.approx(u, abs=1e-12)
            interpolated += out.branch is not EicBranch.HIGH
            x = A @ x + B * out.u
    assert interpolated > 100


@pytest.mark.parametrize("cls", [LqrTracker, IcController, EicController])
def test_next_window_uses_rows_one_to_n(cls: type) -> None:
    cur, nxt = design(Axis.Y), design(Axis.Y, PreviewWindow.NEXT)
    a, b = cls(cur), cls(nxt)
    assert b.window_rows == a.window_rows + 1
    rng = np.random.default_rng(26)
    for _ in range(50):
        window = random_window(rng, Axis.Y, N + 1)
        x = window[0] + point_in(cur.high.omega, rng)
        # NEXT on rows 0..N equals CURRENT's preview of rows 1..N with the sets at row 0:
        ph_next = cur.high.preview.ravel() @ window[1:].ravel()
        u_next = b.step(x, window).u
        u_expected = np.clip(ph_next - cur.high.K @ x, -5, 5)
        assert u_next == pytest.approx(u_expected, abs=1e-12)


def test_wrong_window_shape_is_a_clear_user_error() -> None:
    ctrl = IcController(design(Axis.Y))
    with pytest.raises(UserInputError, match=r"expected \(800, 2\)"):
        ctrl.step(np.zeros(2), np.zeros((799, 2)))


@pytest.mark.parametrize("cls", [LqrTracker, IcController, EicController])
@pytest.mark.parametrize("shape", [(799, 2), (800, 3), (1600,)])
def test_every_controller_rejects_a_misshaped_window(cls: type, shape: tuple) -> None:
    ctrl = cls(design(Axis.Z))
    with pytest.raises(UserInputError, match="reference window has shape"):
        ctrl.step(np.array([0.5, 0.0]), np.zeros(shape))
