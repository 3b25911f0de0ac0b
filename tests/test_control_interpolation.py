"""The interpolation LP: exact 2-D closed form against HiGHS, and LP optimality certificates."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from groundstation.control.design import AxisDesign, design_axis
from groundstation.control.interpolation import (
    Exact2DInterpolation,
    HighsInterpolation,
    interpolation_solver,
)
from groundstation.control.model import Axis
from groundstation.control.polytope import Polytope

TOL = 1e-8


@cache
def design(axis: Axis) -> AxisDesign:
    return design_axis(axis, use_cache=False)


def pairs(axis: Axis) -> dict[str, tuple[Polytope, Polytope, bool, bool]]:
    """name -> (outer A, inner B, A shifted by x̄, B shifted by x̄) as IC and eIC use them."""
    d = design(axis)
    return {
        "ic l-h": (d.low.omega, d.high.omega, False, True),
        "eic m-h": (d.medium.omega, d.high.omega, True, True),
        "eic l-m": (d.low.omega, d.medium.omega, False, True),
    }


CASES = [(axis, name) for axis in (Axis.Y, Axis.Z) for name in ("ic l-h", "eic m-h", "eic l-m")]


def random_problem(rng: np.random.Generator, axis: Axis) -> tuple[np.ndarray, np.ndarray]:
    m = design(axis).model
    x = rng.uniform(-1.0, 1.0, 2) * m.x_max
    xbar = rng.uniform(-0.9, 0.9, 2) * m.x_max * [1.0, 0.3]
    return x, xbar


def check_certificate(
    A: Polytope, B: Polytope, x: np.ndarray, xa: np.ndarray, xb: np.ndarray, c: float, r: np.ndarray
) -> None:
    """r ∈ c (x̄_A + A) and x - r ∈ (1 - c)(x̄_B + B)."""
    assert np.all(A.F @ r <= c * (A.g + A.F @ xa) + TOL)
    assert np.all(B.F @ (x - r) <= (1.0 - c) * (B.g + B.F @ xb) + TOL)


@pytest.mark.parametrize(("axis", "name"), CASES)
def test_exact_2d_solver_agrees_with_highs(axis: Axis, name: str) -> None:
    A, B, shift_a, shift_b = pairs(axis)[name]
    fast, general = Exact2DInterpolation(A, B), HighsInterpolation(A, B)
    rng = np.random.default_rng(1000 + CASES.index((axis, name)))
    feasible = unique = 0
    for _ in range(1200):
        x, xbar = random_problem(rng, axis)
        xa = xbar if shift_a else None
        xb = xbar if shift_b else None
        a = fast.solve(x, xa, xb)
        b = general.solve(x, xa, xb)
        assert a.feasible == b.feasible
        if not a.feasible:
            continue
        feasible += 1
        assert 0.0 <= a.c <= 1.0
        assert abs(a.c - b.c) <= TOL
        za = np.zeros(2) if xa is None else xa
        zb = np.zeros(2) if xb is None else xb
        check_certificate(A, B, x, za, zb, a.c, a.r)
        if a.unique:
            unique += 1
            assert np.max(np.abs(a.r - b.r)) <= TOL
    # The sample exercises both the interpolating and the infeasible cases.
    assert 100 < feasible < 1200
    assert unique > 0


@pytest.mark.parametrize(("axis", "name"), CASES)
def test_c_is_zero_exactly_inside_the_inner_set(axis: Axis, name: str) -> None:
    A, B, shift_a, shift_b = pairs(axis)[name]
    fast = Exact2DInterpolation(A, B)
    rng = np.random.default_rng(11)
    for _ in range(300):
        _, xbar = random_problem(rng, axis)
        v = B.vertices()
        w = rng.dirichlet(np.ones(len(v)))
        x = xbar + w @ v  # a point of x̄ + B
        res = fast.solve(x, xbar if shift_a else None, xbar)
        if A.shift(xbar if shift_a else np.zeros(2)).contains(x):
            assert res.feasible and res.c <= 1e-9


def test_c_is_one_on_the_outer_boundary_far_from_the_inner_set() -> None:
    d = design(Axis.Y)
    fast = Exact2DInterpolation(d.low.omega, d.high.omega)
    for v in d.low.omega.vertices():
        res = fast.solve(v, None, np.zeros(2))
        assert res.feasible
        assert res.c == pytest.approx(1.0, abs=1e-9)
        assert np.allclose(res.r, v)
    res = fast.solve(1.01 * d.low.omega.vertices()[0], None, np.zeros(2))
    assert not res.feasible


def test_highs_path_in_three_dimensions_matches_the_closed_form() -> None:
    """Cubes A = [-2, 2]³, B = [-1, 1]³: c A ⊕ (1-c) B = [-(1+c), 1+c]³, c* = max(0, ‖x‖∞ - 1)."""
    A = Polytope.from_bounds([-2.0] * 3, [2.0] * 3)
    B = Polytope.from_bounds([-1.0] * 3, [1.0] * 3)
    solver = interpolation_solver(A, B)
    assert isinstance(solver, HighsInterpolation)
    rng = np.random.default_rng(5)
    for _ in range(200):
        x = rng.uniform(-2.5, 2.5, 3)
        res = solver.solve(x, None, None)
        inf_norm = float(np.max(np.abs(x)))
        if inf_norm > 2.0 + 1e-9:
            assert not res.feasible
            continue
        assert res.feasible
        assert res.c == pytest.approx(max(0.0, inf_norm - 1.0), abs=1e-8)
        check_certificate(A, B, x, np.zeros(3), np.zeros(3), res.c, res.r)


def test_highs_path_with_shifted_sets_in_three_dimensions() -> None:
    """Both cubes shifted by x̄: c* = max(0, ‖x - x̄‖∞ - 1)."""
    A = Polytope.from_bounds([-2.0] * 3, [2.0] * 3)
    B = Polytope.from_bounds([-1.0] * 3, [1.0] * 3)
    solver = HighsInterpolation(A, B)
    rng = np.random.default_rng(6)
    for _ in range(100):
        xbar = rng.uniform(-0.5, 0.5, 3)
        x = xbar + rng.uniform(-1.9, 1.9, 3)
        res = solver.solve(x, xbar, xbar)
        assert res.c == pytest.approx(max(0.0, float(np.max(np.abs(x - xbar))) - 1.0), abs=1e-8)
        check_certificate(A, B, x, xbar, xbar, res.c, res.r)


def test_solver_selection() -> None:
    d = design(Axis.Y)
    assert isinstance(interpolation_solver(d.low.omega, d.high.omega), Exact2DInterpolation)
    assert isinstance(
        interpolation_solver(d.low.omega, d.high.omega, method="highs"), HighsInterpolation
    )
    with pytest.raises(ValueError, match="unknown interpolation method"):
        interpolation_solver(d.low.omega, d.high.omega, method="simplex")
