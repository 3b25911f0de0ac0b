"""Polytope: H-representation operations, checked against closed forms and scipy's ConvexHull."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from groundstation.control.polytope import Polytope
from groundstation.core.errors import DesignError


def random_polygon(rng: np.random.Generator, k: int = 30) -> tuple[Polytope, np.ndarray]:
    """Convex hull of k random points, as an H-rep with redundant rows, and its hull vertices."""
    pts = rng.normal(size=(k, 2)) * [2.0, 0.7] + rng.normal(size=2)
    hull = ConvexHull(pts)
    F, g = hull.equations[:, :2], -hull.equations[:, 2]
    # Redundant rows: loosened copies of the facets and a huge box.
    F_red = np.vstack([F, F[:5], np.eye(2), -np.eye(2)])
    g_red = np.concatenate([g, g[:5] + 0.5, [100.0, 100.0, 100.0, 100.0]])
    return Polytope(F_red, g_red), pts[hull.vertices]


def test_box_from_bounds_contains_its_corners_and_not_beyond() -> None:
    box = Polytope.from_bounds([-2.0, -5.0], [2.0, 5.0])
    assert box.contains([2.0, 5.0])
    assert box.contains([-2.0, -5.0])
    assert not box.contains([2.0 + 1e-6, 0.0])
    assert box.contains([2.0 + 1e-10, 0.0], tol=1e-9)


def test_contains_vectorised_equals_pointwise() -> None:
    rng = np.random.default_rng(1)
    P, _ = random_polygon(rng)
    pts = rng.normal(size=(500, 2)) * 2.0
    many = P.contains(pts)
    assert many.shape == (500,)
    assert many.tolist() == [P.contains(p) for p in pts]
    assert 0 < many.sum() < 500


def test_minimal_removes_exactly_the_redundant_rows() -> None:
    rng = np.random.default_rng(2)
    for _ in range(5):
        P, hull_vertices = random_polygon(rng)
        M = P.minimal()
        assert M.n_facets == len(hull_vertices)
        assert np.allclose(np.linalg.norm(M.F, axis=1), 1.0)


def test_vertices_equal_convex_hull_vertices() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        P, hull_vertices = random_polygon(rng)
        v = P.vertices()
        assert len(v) == len(hull_vertices)
        # Same set of points (order: both counter-clockwise, start may differ).
        d = np.linalg.norm(v[:, None, :] - hull_vertices[None, :, :], axis=2)
        assert np.max(np.min(d, axis=1)) < 1e-9
        # Counter-clockwise: positive area.
        assert P.area() > 0.0


def test_area_equals_convex_hull_volume() -> None:
    rng = np.random.default_rng(4)
    P, hull_vertices = random_polygon(rng)
    assert P.area() == pytest.approx(ConvexHull(hull_vertices).volume, rel=1e-12)


def test_chebyshev_radius_of_box_and_triangle() -> None:
    box = Polytope.from_bounds([-1.0, -3.0], [1.0, 3.0])
    centre, radius = box.chebyshev()
    assert radius == pytest.approx(1.0)
    assert abs(centre[0]) < 1e-9 and abs(centre[1]) <= 2.0 + 1e-9
    # Right triangle with legs a, b: inradius (a + b - hypot(a, b)) / 2.
    a, b = 3.0, 4.0
    tri = Polytope.from_vertices_2d([[0.0, 0.0], [a, 0.0], [0.0, b]])
    assert tri.chebyshev_radius == pytest.approx((a + b - np.hypot(a, b)) / 2.0)


def test_shift_moves_every_point() -> None:
    rng = np.random.default_rng(5)
    P, _ = random_polygon(rng)
    xbar = np.array([0.3, -0.8])
    S = P.shift(xbar)
    pts = rng.normal(size=(300, 2)) * 2.0
    assert S.contains(pts + xbar).tolist() == P.contains(pts).tolist()


def test_support_equals_lp_and_max_over_vertices() -> None:
    rng = np.random.default_rng(6)
    P, hull_vertices = random_polygon(rng)
    for a in rng.normal(size=(20, 2)):
        res = linprog(-a, A_ub=P.F, b_ub=P.g, bounds=[(None, None)] * 2, method="highs")
        assert P.support(a) == pytest.approx(-res.fun, abs=1e-9)
        assert P.support(a) == pytest.approx(np.max(hull_vertices @ a), abs=1e-9)


def test_support_in_three_dimensions_uses_lp() -> None:
    cube = Polytope.from_bounds([-1.0, -2.0, -3.0], [1.0, 2.0, 3.0])
    a = np.array([1.0, -1.0, 2.0])
    assert cube.support(a) == pytest.approx(1.0 + 2.0 + 6.0)


def test_intersection_and_subset() -> None:
    big = Polytope.from_bounds([-2.0, -2.0], [2.0, 2.0])
    small = Polytope.from_bounds([-1.0, -1.0], [1.0, 1.0])
    shifted = Polytope.from_bounds([0.0, 0.0], [3.0, 3.0])
    assert small.is_subset_of(big)
    assert not big.is_subset_of(small)
    inter = big.intersect(shifted).minimal()
    assert inter.n_facets == 4
    assert inter.area() == pytest.approx(4.0)


def test_empty_polytope_is_reported() -> None:
    empty = Polytope(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]))
    assert empty.is_empty()
    with pytest.raises(DesignError):
        empty.intersect(Polytope.from_bounds([-1, -1], [1, 1])).vertices()


def test_polytope_is_immutable() -> None:
    box = Polytope.from_bounds([-1.0, -1.0], [1.0, 1.0])
    with pytest.raises(ValueError):
        box.F[0, 0] = 5.0


def test_inner_box_corners_are_inside_and_a_polytope_without_the_origin_has_none() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        P, _ = random_polygon(rng)
        P = P.shift(-P.chebyshev()[0])  # the origin strictly inside
        a, b = P.inner_box()
        assert a > 0.0 and b > 0.0
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                assert P.contains([sx * a, sy * b], tol=0.0)
        # the box touches the boundary: twice its size leaves the polytope
        assert not all(P.contains([sx * 2 * a, sy * 2 * b]) for sx in (-1, 1) for sy in (-1, 1))
    off = Polytope.from_bounds([1.0, 1.0], [2.0, 2.0])
    assert off.inner_box() == (-1.0, -1.0)
