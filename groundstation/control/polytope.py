"""Polytope: ``{x ∈ Rⁿ | F x ≤ g}``, an immutable H-representation.

Every operation returns a new value. Linear programs go through scipy's
``linprog`` (HiGHS); the 2-D helpers (vertices, area, support) are exact
closed forms on the vertex list.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.errors import DesignError

logger = logging.getLogger(__name__)

_LP_TOL = 1e-9


def _lp_max(
    a: NDArray[np.float64], F: NDArray[np.float64], g: NDArray[np.float64]
) -> tuple[float, NDArray[np.float64] | None]:
    """max aᵀx s.t. F x ≤ g; returns (value, argmax), value = +inf if unbounded, -inf if empty."""
    from scipy.optimize import linprog  # heavy import, needed only when designing

    res = linprog(-a, A_ub=F, b_ub=g, bounds=[(None, None)] * F.shape[1], method="highs")
    if res.status == 0:
        return float(-res.fun), np.asarray(res.x)
    if res.status == 3:
        return float("inf"), None
    if res.status == 2:
        return float("-inf"), None
    raise DesignError(f"linear program failed: {res.message}")


def normalise_rows(
    F: NDArray[np.float64], g: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Scale each inequality ``f_iᵀ x ≤ g_i`` to ``‖f_i‖ = 1``; zero rows are dropped."""
    norms = np.linalg.norm(F, axis=1)
    keep = norms > 0.0
    return F[keep] / norms[keep, None], g[keep] / norms[keep]


@dataclass(frozen=True, eq=False)
class Polytope:
    """Polytope: ``{x ∈ Rⁿ | F x ≤ g}``.

    ``F`` is (m, n), ``g`` is (m,). Rows are not assumed normalised or
    irredundant; ``minimal()`` returns the unique minimal representation with
    unit-norm rows.
    """

    F: NDArray[np.float64] = field(repr=False)  # (m, n)
    g: NDArray[np.float64] = field(repr=False)  # (m,)

    def __post_init__(self) -> None:
        F = np.array(self.F, dtype=float, ndmin=2)
        g = np.array(self.g, dtype=float).reshape(-1)
        if F.shape[0] != g.shape[0]:
            raise ValueError(f"F has {F.shape[0]} rows but g has {g.shape[0]} entries")
        F.setflags(write=False)
        g.setflags(write=False)
        object.__setattr__(self, "F", F)
        object.__setattr__(self, "g", g)

    def __repr__(self) -> str:
        return f"Polytope(dim={self.dim}, facets={self.n_facets})"

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_bounds(cls, lo: ArrayLike, hi: ArrayLike) -> Polytope:
        """The box ``{x | lo ≤ x ≤ hi}`` (rows: x_i ≤ hi_i, then -x_i ≤ -lo_i)."""
        lo_a = np.asarray(lo, dtype=float).reshape(-1)
        hi_a = np.asarray(hi, dtype=float).reshape(-1)
        if lo_a.shape != hi_a.shape:
            raise ValueError("lo and hi must have the same shape")
        n = lo_a.size
        eye = np.eye(n)
        return cls(np.vstack([eye, -eye]), np.concatenate([hi_a, -lo_a]))

    @classmethod
    def _with_vertices(
        cls, F: NDArray[np.float64], g: NDArray[np.float64], vertices: NDArray[np.float64]
    ) -> Polytope:
        """A 2-D polytope whose vertex list (counter-clockwise) is already known exactly."""
        P = cls(F, g)
        v = np.ascontiguousarray(vertices, dtype=float)
        v.setflags(write=False)
        P.__dict__["_vertices"] = v  # primes the cached_property
        return P

    @classmethod
    def from_vertices_2d(cls, vertices: ArrayLike) -> Polytope:
        """The convex polygon with the given vertices in counter-clockwise order."""
        v = np.asarray(vertices, dtype=float)
        edges = np.roll(v, -1, axis=0) - v
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        F, g = normalise_rows(normals, np.einsum("ij,ij->i", normals, v))
        return cls(F, g)

    # ------------------------------------------------------------------ basic values
    @property
    def dim(self) -> int:
        return int(self.F.shape[1])

    @property
    def n_facets(self) -> int:
        """Number of rows (the number of facets once ``minimal()``)."""
        return int(self.F.shape[0])

    # ------------------------------------------------------------------ operations
    def intersect(self, other: Polytope) -> Polytope:
        """``self ∩ other`` (rows stacked, not reduced)."""
        return Polytope(np.vstack([self.F, other.F]), np.concatenate([self.g, other.g]))

    def shift(self, xbar: ArrayLike) -> Polytope:
        """``x̄ + self = {x | F (x - x̄) ≤ g} = {x | F x ≤ g + F x̄}``."""
        return Polytope(self.F, self.g + self.F @ np.asarray(xbar, dtype=float))

    def scale(self, c: float) -> Polytope:
        """``c · self`` for ``c > 0``."""
        if c <= 0.0:
            raise ValueError("scale factor must be positive")
        return Polytope(self.F, c * self.g)

    def preimage(self, A: ArrayLike) -> Polytope:
        """``{x | A x ∈ self} = {x | F A x ≤ g}``."""
        return Polytope(self.F @ np.asarray(A, dtype=float), self.g)

    def contains(self, x: ArrayLike, tol: float = 1e-9) -> bool | NDArray[np.bool_]:
        """``F x ≤ g + tol``; x (n,) gives a bool, x (k, n) a (k,) bool array."""
        xa = np.asarray(x, dtype=float)
        if xa.ndim == 1:
            return bool(np.all(self.F @ xa <= self.g + tol))
        inside: NDArray[np.bool_] = np.all(xa @ self.F.T <= self.g + tol, axis=1)
        return inside

    def support(self, a: ArrayLike) -> float:
        """Support function ``h(a) = max_{x ∈ self} aᵀx`` (+inf if unbounded)."""
        av = np.asarray(a, dtype=float).reshape(-1)
        if self.dim == 2 and self._vertices_or_none is not None:
            return float(np.max(self._vertices_or_none @ av))
        return _lp_max(av, self.F, self.g)[0]

    def support_many(self, A: ArrayLike) -> NDArray[np.float64]:
        """Support function at each row of ``A`` (k, n)."""
        Am = np.asarray(A, dtype=float)
        if self.dim == 2 and self._vertices_or_none is not None:
            values: NDArray[np.float64] = np.max(Am @ self._vertices_or_none.T, axis=1)
            return values
        return np.array([_lp_max(a, self.F, self.g)[0] for a in Am])

    def is_empty(self) -> bool:
        return _lp_max(np.zeros(self.dim), self.F, self.g)[0] == float("-inf")

    def is_subset_of(self, other: Polytope, tol: float = 1e-8) -> bool:
        """``self ⊆ other`` by LP: ``h_self(f_i) ≤ g_i`` for every row of ``other``."""
        return bool(np.all(self.support_many(other.F) <= other.g + tol))

    def chebyshev(self) -> tuple[NDArray[np.float64], float]:
        """Chebyshev centre and radius: ``max ρ s.t. f_iᵀ x + ρ ‖f_i‖ ≤ g_i``."""
        norms = np.linalg.norm(self.F, axis=1)
        A = np.column_stack([self.F, norms])
        a = np.zeros(self.dim + 1)
        a[-1] = 1.0
        value, z = _lp_max(a, A, self.g)
        if z is None:
            raise DesignError("Chebyshev ball of an empty or unbounded polytope")
        return z[:-1], float(value)

    def inner_box(self) -> tuple[float, float]:
        """Half-widths ``(a, b)`` of a box ``|x_0| ≤ a, |x_1| ≤ b`` inside a 2-D polytope that
        holds the origin strictly (``g > 0``); ``(-1, -1)`` when it does not.

        The box has the aspect of the axis intercepts ``w_j = min_i g_i / |F_ij|``, scaled by
        ``s = 1 / max_i (|F_i0| w_0 + |F_i1| w_1) / g_i`` so that every row holds on all its
        corners: ``|F_i0| a + |F_i1| b ≤ g_i``. A point in the box is in the polytope, a
        cheap sufficient test before the ``F x ≤ g`` one.
        """
        F, g = np.abs(self.F), self.g
        if self.dim != 2 or g.size == 0 or not np.all(g > 0.0):
            return -1.0, -1.0
        with np.errstate(divide="ignore"):
            w = np.min(g[:, None] / F, axis=0)
        if not np.all(np.isfinite(w)):
            return -1.0, -1.0
        s = 1.0 / float(np.max((F @ w) / g))
        # shrunk by a relative 1e-12: the corners hold in floating point too
        return float(s * w[0]) * (1.0 - 1e-12), float(s * w[1]) * (1.0 - 1e-12)

    @property
    def chebyshev_radius(self) -> float:
        return self.chebyshev()[1]

    @property
    def chebyshev_center(self) -> NDArray[np.float64]:
        return self.chebyshev()[0]

    def minimal(self, tol: float = _LP_TOL) -> Polytope:
        """Minimal H-representation with unit rows (LP redundancy removal).

        Row i is redundant iff ``max f_iᵀx`` over the other remaining rows (with
        row i relaxed by one) does not exceed ``g_i + tol``.
        """
        F, g = normalise_rows(self.F, self.g)
        # Duplicates (same normal): keep the tightest.
        order = np.lexsort(np.round(F, 12).T[::-1])
        F, g = F[order], g[order]
        keep_rows: list[int] = []
        for i in range(F.shape[0]):
            if keep_rows and np.allclose(F[i], F[keep_rows[-1]], atol=1e-12):
                if g[i] < g[keep_rows[-1]]:
                    keep_rows[-1] = i
                continue
            keep_rows.append(i)
        F, g = F[keep_rows], g[keep_rows]
        keep = np.ones(F.shape[0], dtype=bool)
        for i in range(F.shape[0]):
            keep[i] = False
            rows = np.flatnonzero(keep)
            Fi = np.vstack([F[rows], F[i]])
            gi = np.concatenate([g[rows], [g[i] + 1.0]])
            value, _ = _lp_max(F[i], Fi, gi)
            if value == float("-inf"):
                raise DesignError("minimal(): the polytope is empty")
            keep[i] = value > g[i] + tol
        return Polytope(F[keep], g[keep])

    # ------------------------------------------------------------------ 2-D geometry
    @cached_property
    def _vertices_or_none(self) -> NDArray[np.float64] | None:
        if self.dim != 2:
            return None
        try:
            return self.vertices()
        except DesignError:
            return None

    def vertices(self) -> NDArray[np.float64]:
        """Vertices of a bounded 2-D polytope, (k, 2), counter-clockwise.

        Exact: the box of the rows' extent is clipped by every half-plane.
        Computed once per value (the result is read-only).
        """
        return self._vertices

    @cached_property
    def _vertices(self) -> NDArray[np.float64]:
        if self.dim != 2:
            raise DesignError("vertices() is implemented for 2-D polytopes only")
        F, g = normalise_rows(self.F, self.g)
        # Start from a box surely containing the set, then clip.
        lo, hi = np.empty(2), np.empty(2)
        for j in range(2):
            e = np.zeros(2)
            e[j] = 1.0
            hi[j] = _lp_max(e, F, g)[0]
            lo[j] = -_lp_max(-e, F, g)[0]
        if not np.all(np.isfinite(np.concatenate([lo, hi]))):
            raise DesignError("vertices(): the polytope is empty or unbounded")
        verts = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        labels = np.full(4, -1)
        for i in range(F.shape[0]):
            clipped = clip_polygon(verts, labels, F[i], g[i], i, tol=1e-12)
            if clipped is None:
                raise DesignError("vertices(): the polytope is empty")
            verts, labels = clipped
        # The bounding box's own edges have (near) zero length once clipped.
        edge_len = np.linalg.norm(np.roll(verts, -1, axis=0) - verts, axis=1)
        out = np.ascontiguousarray(verts[edge_len > 1e-10 * (1.0 + float(np.max(np.abs(verts))))])
        out.setflags(write=False)
        return out

    def area(self) -> float:
        """Area of a 2-D polytope (shoelace formula on the vertices)."""
        v = self.vertices()
        x, y = v[:, 0], v[:, 1]
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def clip_polygon(
    verts: NDArray[np.float64],
    labels: NDArray[np.int_],
    a: NDArray[np.float64],
    b: float,
    label: int,
    *,
    tol: float,
) -> tuple[NDArray[np.float64], NDArray[np.int_]] | None:
    """Clip a convex polygon by the half-plane ``aᵀx ≤ b`` (Sutherland–Hodgman, one plane).

    ``verts`` (k, 2) counter-clockwise; ``labels[i]`` names the constraint of the
    edge ``verts[i] → verts[i+1]``. Vertices violating by at most ``tol`` count
    as inside, so a plane that cuts by less than ``tol`` leaves the polygon
    unchanged (the same arrays are returned). Returns None if nothing remains.
    """
    s = verts @ a - b
    outside = s > tol
    if not outside.any():
        return verts, labels
    if outside.all():
        return None
    k = len(s)
    nxt = np.roll(outside, -1)
    exits = np.flatnonzero(~outside & nxt)  # edge i leaves the half-plane
    entries = np.flatnonzero(outside & ~nxt)  # edge j re-enters
    if len(exits) != 1 or len(entries) != 1:
        raise DesignError("polygon clipping met a non-convex vertex list")
    i, j = int(exits[0]), int(entries[0])
    i1, j1 = (i + 1) % k, (j + 1) % k
    p = verts[i] + (s[i] / (s[i] - s[i1])) * (verts[i1] - verts[i])
    q = verts[j] + (s[j] / (s[j] - s[j1])) * (verts[j1] - verts[j])
    keep = np.arange(j1, j1 + ((i - j1) % k) + 1) % k  # inside arc j+1 … i
    new_verts = [verts[keep]]
    new_labels = [labels[keep]]
    scale = 1e-13 * (1.0 + float(np.max(np.abs(verts))))
    if np.linalg.norm(p - verts[i]) <= scale:
        # p is the vertex v_i: edge i has vanished, the new edge starts at v_i.
        new_labels[0] = np.concatenate([labels[keep[:-1]], [label]])
    else:
        new_verts.append(p[None, :])
        new_labels.append(np.array([label]))
    if np.linalg.norm(q - verts[j1]) > scale:
        new_verts.append(q[None, :])
        new_labels.append(np.array([labels[j]]))
    return np.vstack(new_verts), np.concatenate(new_labels)
