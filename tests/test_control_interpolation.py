"""The interpolation LP: exact 2-D closed form against HiGHS, and LP optimality certificates."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from groundstation.control.controller import ControllerOptions
from groundstation.control.design import AxisDesign, design_axis
from groundstation.control.interpolation import (
    Exact2DInterpolation,
    HighsInterpolation,
    interpolation_solver,
)
from groundstation.control.model import Axis, WeightPreset
from groundstation.control.polytope import Polytope

TOL = 1e-8


@cache
def design(axis: Axis, preset: WeightPreset = WeightPreset.AS_FLOWN) -> AxisDesign:
    return design_axis(axis, ControllerOptions(preset=preset), use_cache=False)


def pairs(
    axis: Axis, preset: WeightPreset = WeightPreset.AS_FLOWN
) -> dict[str, tuple[Polytope, Polytope, bool, bool]]:
    """name -> (outer A, inner B, A shifted by x̄, B shifted by x̄) as IC and eIC use them."""
    d = design(axis, preset)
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


def agree_with_highs(
    A: Polytope, B: Polytope, shift_a: bool, shift_b: bool, axis: Axis, seed: int, n: int
) -> None:
    fast, general = Exact2DInterpolation(A, B), HighsInterpolation(A, B)
    rng = np.random.default_rng(seed)
    feasible = unique = 0
    for _ in range(n):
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
    assert 50 < feasible < n
    assert unique > 0


@pytest.mark.parametrize(("axis", "name"), CASES)
def test_exact_2d_solver_agrees_with_highs(axis: Axis, name: str) -> None:
    A, B, shift_a, shift_b = pairs(axis)[name]
    agree_with_highs(A, B, shift_a, shift_b, axis, 1000 + CASES.index((axis, name)), 1200)


@pytest.mark.parametrize(("axis", "name"), CASES)
def test_exact_2d_solver_agrees_with_highs_when_inner_is_not_inside_outer(
    axis: Axis, name: str
) -> None:
    """The printed preset: Ω_h ⊄ Ω_l, so some rows bound c from above even unshifted."""
    A, B, shift_a, shift_b = pairs(axis, WeightPreset.PRINTED)[name]
    agree_with_highs(A, B, shift_a, shift_b, axis, 2000 + CASES.index((axis, name)), 300)


def test_exact_2d_solver_agrees_with_highs_for_different_shifts() -> None:
    """x̄_A ≠ x̄_B, both non-zero (the general stacked path)."""
    d = design(Axis.Y)
    A, B = d.low.omega, d.high.omega
    fast, general = Exact2DInterpolation(A, B), HighsInterpolation(A, B)
    rng = np.random.default_rng(3000)
    feasible = 0
    for _ in range(1000):
        x, xb = random_problem(rng, Axis.Y)
        xa = 0.2 * rng.uniform(-1.0, 1.0, 2)
        a, b = fast.solve(x, xa, xb), general.solve(x, xa, xb)
        assert a.feasible == b.feasible
        if a.feasible:
            feasible += 1
            assert abs(a.c - b.c) <= TOL
            check_certificate(A, B, x, xa, xb, a.c, a.r)
            if a.unique:
                assert np.max(np.abs(a.r - b.r)) <= TOL
    assert feasible > 100


@pytest.mark.parametrize(("axis", "name"), CASES)
def test_c_is_zero_exactly_inside_the_inner_set_and_positive_outside(axis: Axis, name: str) -> None:
    A, B, shift_a, shift_b = pairs(axis)[name]
    fast = Exact2DInterpolation(A, B)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(300):
        _, xbar = random_problem(rng, axis)
        v = B.vertices()
        w = rng.dirichlet(np.ones(len(v)))
        x = xbar + w @ v  # a point of x̄ + B
        res = fast.solve(x, xbar if shift_a else None, xbar)
        if A.shift(xbar if shift_a else np.zeros(2)).contains(x):
            assert res.feasible and res.c <= 1e-9
            checked += 1
        # Just outside x̄ + B (beyond a vertex, away from the centre): c > 0 if feasible.
        y = xbar + 1.01 * v[rng.integers(len(v))]
        out = fast.solve(y, xbar if shift_a else None, xbar)
        assert not B.shift(xbar).contains(y)
        assert not out.feasible or out.c > 0.0
    assert checked > 100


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


def test_exact_2d_solver_agrees_with_highs_for_overlapping_random_polygons() -> None:
    """B sticks out of A: rows with d_i < 0 bound c from above, on the same-shift path too."""
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(4000)
    checked = 0
    for _ in range(6):
        pa = rng.normal(size=(25, 2)) * [2.0, 1.0]
        pb = rng.normal(size=(25, 2)) * [0.5, 1.5] + [0.3, 0.0]
        A = Polytope.from_vertices_2d(pa[ConvexHull(pa).vertices])
        B = Polytope.from_vertices_2d(pb[ConvexHull(pb).vertices])
        assert not B.is_subset_of(A)
        fast, general = Exact2DInterpolation(A, B), HighsInterpolation(A, B)
        for _ in range(200):
            x = rng.normal(size=2) * 1.5
            xbar = rng.normal(size=2) * 0.3
            for xa in (xbar, None):
                a, b = fast.solve(x, xa, xbar), general.solve(x, xa, xbar)
                assert a.feasible == b.feasible
                if a.feasible:
                    checked += 1
                    assert abs(a.c - b.c) <= TOL
                    za = np.zeros(2) if xa is None else xa
                    check_certificate(A, B, x, za, xbar, a.c, a.r)
    assert checked > 200


@pytest.mark.parametrize(("axis", "name"), CASES)
def test_a_deep_copy_of_the_exact_solver_solves_like_a_fresh_one(axis: Axis, name: str) -> None:
    """copy.deepcopy copies each array on its own: a solver that kept views of its scratch
    buffer would read stale rows in the copy (IC and eIC controllers are copied so that many
    vehicles share one design: ``groundstation bench swarm``)."""
    import copy

    A, B, shift_a, shift_b = pairs(axis)[name]
    original = Exact2DInterpolation(A, B)
    rng = np.random.default_rng(4000)
    copied = copy.deepcopy(original)
    general = HighsInterpolation(A, B)
    for _ in range(300):
        x, xbar = random_problem(rng, axis)
        xa = xbar if shift_a else None
        xb = xbar if shift_b else None
        a, b = copied.solve(x, xa, xb), general.solve(x, xa, xb)
        assert a.feasible == b.feasible
        if a.feasible:
            assert abs(a.c - b.c) <= TOL
        fresh = original.solve(x, xa, xb)
        assert (fresh.feasible, fresh.c) == (a.feasible, a.c) or (
            not fresh.feasible and not a.feasible
        )
