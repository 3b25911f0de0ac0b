"""The interpolation LP of IC and eIC, exactly and fast.

Given two polytopes ``A = {y | F_A y ≤ g_A}`` (the "outer", lower-gain set)
and ``B = {y | F_B y ≤ g_B}`` (the "inner", higher-gain set), each shifted by
its own reference point ``x̄_A``, ``x̄_B``, the interpolation LP is

    c*(x) = min c   s.t.  r ∈ c (x̄_A + A),   x - r ∈ (1 - c)(x̄_B + B),   0 ≤ c ≤ 1,

i.e. ``F_A r ≤ c (g_A + F_A x̄_A)`` and ``F_B (x - r) ≤ (1 - c)(g_B + F_B x̄_B)``
(docs/control.md#interpolation-lp; x̄ = 0 gives an unshifted set).

Exact 2-D solver. For ``c ∈ [0, 1]`` the set ``c A' ⊕ (1-c) B'`` (A', B' the
shifted sets) is the polygon whose edge normals are among the union ``{n_i}`` of
both sets' edge normals and whose support function is
``c h_A'(n) + (1 - c) h_B'(n)``, with ``h_A'(n) = h_A(n) + nᵀx̄_A``. So

    x ∈ c A' ⊕ (1-c) B'  ⇔  s_i ≤ c d_i ∀i,
    s_i = n_iᵀ(x - x̄_B) - h_B(n_i),   d_i = h_A(n_i) - h_B(n_i) + n_iᵀ(x̄_A - x̄_B),

and ``c* = max(0, max_{d_i > 0} s_i / d_i)`` if that value satisfies every row
with ``d_i ≤ 0`` and is ≤ 1 (else infeasible): two matrix-vector products and
a max. The decomposition follows from the active row ``i``: ``r`` lies on the
face ``c* F_A'(n_i)`` and ``x - r`` on ``(1-c*) F_B'(n_i)``; if ``F_A'(n_i)`` is a
vertex ``a``, ``r = c* a``; else if ``F_B'(n_i)`` is a vertex ``b``,
``r = x - (1-c*) b``; else both faces are parallel edges and every ``r`` of the
overlap segment is optimal (the midpoint is returned, ``unique = False``).

General solver (any dimension): the same LP on a reused HiGHS model with
variables ``(c, r', q')``, ``r = c x̄_A + r'``, ``x - r = (1-c) x̄_B + q'``:
``F_A r' ≤ c g_A``, ``F_B q' ≤ (1 - c) g_B``, ``r' + q' + c (x̄_A - x̄_B) = x - x̄_B``;
per solve only the equality rows' bounds and their ``c`` coefficients change.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from groundstation.control.polytope import Polytope, normalise_rows
from groundstation.core.errors import DesignError

logger = logging.getLogger(__name__)

_D_EPS = 1e-12  # |d_i| below this: the row does not bound c
_FEAS_TOL = 1e-9  # slack allowed on rows that do not bound c


class InterpolationResult(NamedTuple):
    """Solution of the interpolation LP (``feasible = False``: x ∉ x̄_A + A)."""

    feasible: bool
    c: float  # interpolation coefficient in [0, 1] (nan if infeasible)
    r: NDArray[np.float64]  # (n,) the part of x in c (x̄_A + A) [m, m/s]
    unique: bool = True  # False if the optimal r is not unique (a midpoint is returned)


_INFEASIBLE_2D = InterpolationResult(False, float("nan"), np.full(2, np.nan), True)


class InterpolationSolver(Protocol):
    def solve(
        self,
        x: NDArray[np.float64],
        xbar_a: NDArray[np.float64] | None,
        xbar_b: NDArray[np.float64] | None,
    ) -> InterpolationResult:
        """x: (n,) state; xbar_a, xbar_b: (n,) shifts of A and B (None: unshifted)."""
        ...


class Exact2DInterpolation:
    """Exact closed-form solver of the interpolation LP for 2-D polygons (see module doc)."""

    def __init__(self, outer: Polytope, inner: Polytope) -> None:
        if outer.dim != 2 or inner.dim != 2:
            raise DesignError("Exact2DInterpolation needs 2-D sets")
        va, vb = outer.vertices(), inner.vertices()
        Fa, _ = normalise_rows(outer.F, outer.g)
        Fb, _ = normalise_rows(inner.F, inner.g)
        # Union of normals; a normal of B parallel to one of A is merged into it.
        parallel = np.max(Fb @ Fa.T, axis=1) > 1.0 - 1e-12
        N = np.ascontiguousarray(np.vstack([Fa, Fb[~parallel]]))
        self.N = N  # (M, 2) unit edge normals of both sets
        self.h_a = np.max(N @ va.T, axis=1)  # (M,) support of A
        self.h_b = np.max(N @ vb.T, axis=1)  # (M,) support of B
        self.d0 = self.h_a - self.h_b  # (M,) d_i when x̄_A = x̄_B
        pos0 = self.d0 > _D_EPS
        # Same shift on both sets: d is constant, so 1/d is precomputed (0 on rows not bounding c).
        self._inv_d0 = np.where(pos0, 1.0 / np.where(pos0, self.d0, 1.0), 0.0)
        self._flat0 = np.flatnonzero(~pos0)  # rows that bound c from above (or not at all)
        self._d0_flat = self.d0[self._flat0]
        self.tangent = np.column_stack([-N[:, 1], N[:, 0]])  # (M, 2)
        self.a_face = [self._face(va, n, h) for n, h in zip(N, self.h_a, strict=True)]
        self.b_face = [self._face(vb, n, h) for n, h in zip(N, self.h_b, strict=True)]
        self._zero = np.zeros(2)
        m = N.shape[0]
        # s = N x - N x̄_B - h_B ;  d = d0 + N x̄_A - N x̄_B  (columns: x, x̄_B, x̄_A, 1)
        M = np.zeros((2 * m, 7))
        M[:m, 0:2] = N
        M[:m, 2:4] = -N
        M[:m, 6] = -self.h_b
        M[m:, 2:4] = -N
        M[m:, 4:6] = N
        M[m:, 6] = self.d0
        self._M = np.asfortranarray(M)
        self._z = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        self._M5 = np.asfortranarray(M[:, [0, 1, 2, 3, 6]])
        self._z5 = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
        self._m = m
        self._sd = np.empty(2 * m)
        self._s = np.empty(m)
        self._ratio = np.empty(m)
        self._NF = np.asfortranarray(N)

    @staticmethod
    def _face(v: NDArray[np.float64], n: NDArray[np.float64], h: float) -> NDArray[np.float64]:
        """The face of the polygon maximising nᵀy: (1, 2) vertex or (2, 2) edge endpoints."""
        scale = 1.0 + float(np.max(np.abs(v)))
        on = np.flatnonzero(v @ n >= h - 1e-10 * scale)
        if on.size == 1:
            return v[on]
        t = np.array([-n[1], n[0]])
        along = v[on] @ t
        return np.vstack([v[on[np.argmin(along)]], v[on[np.argmax(along)]]])

    def solve(
        self,
        x: NDArray[np.float64],
        xbar_a: NDArray[np.float64] | None,
        xbar_b: NDArray[np.float64] | None,
    ) -> InterpolationResult:
        """c* and r for state x (2,); ``xbar_a is xbar_b`` takes the constant-d path."""
        if xbar_b is None:
            xbar_b = self._zero
        d = None
        if xbar_a is xbar_b or (xbar_a is None and xbar_b is self._zero):
            s = self._s
            np.dot(self._NF, x - xbar_b, out=s)
            s -= self.h_b
            ratio = self._ratio
            np.multiply(s, self._inv_d0, out=ratio)
            i = int(ratio.argmax())
            c = float(ratio[i])
            if self._flat0.size:
                # Rows with d_i ≤ 0 (B pokes out of A there) need s_i ≤ c d_i.
                cc = min(max(c, 0.0), 1.0)
                if float((s[self._flat0] - cc * self._d0_flat).max()) > _FEAS_TOL:
                    return _INFEASIBLE_2D
        else:
            # [s; d] = M [x; x̄_B; x̄_A; 1] in one product (x̄_A columns dropped if unshifted).
            # (Column-major matrices and preallocated outputs: half the cost of ``M @ z``.)
            sd = self._sd
            if xbar_a is None:
                z = self._z5
                z[0:2] = x
                z[2:4] = xbar_b
                np.dot(self._M5, z, out=sd)
            else:
                z = self._z
                z[0:2] = x
                z[2:4] = xbar_b
                z[4:6] = xbar_a
                np.dot(self._M, z, out=sd)
            # Views of sd taken here, not kept: a copy of the solver (copy.deepcopy copies
            # every array on its own) would keep views of the old buffer.
            s, d = sd[: self._m], sd[self._m :]
            # Rows with d_i ≤ ε get ratio s_i/ε: ≤ 0 if s_i ≤ 0 (no bound), > 1 if s_i > 0
            # (infeasible, as it must be); rows with d_i < 0 are upper bounds, checked below.
            ratio = self._ratio
            np.maximum(d, _D_EPS, out=ratio)
            np.divide(s, ratio, out=ratio)
            i = int(ratio.argmax())
            c = float(ratio[i])
        if c <= 0.0:
            c = 0.0
        elif c > 1.0 + _FEAS_TOL:
            return _INFEASIBLE_2D
        elif c > 1.0:
            c = 1.0
        if d is not None and float((s - c * d).max()) > _FEAS_TOL:
            return _INFEASIBLE_2D
        if c == 0.0:
            return InterpolationResult(True, 0.0, np.zeros(2), True)
        if c == 1.0:
            return InterpolationResult(True, 1.0, np.array(x, dtype=float), True)
        fa = self.a_face[i]
        if fa.shape[0] == 1:
            r = c * fa[0] if xbar_a is None else c * (fa[0] + xbar_a)
            return InterpolationResult(True, c, r, True)
        xa = self._zero if xbar_a is None else xbar_a
        fb = self.b_face[i]
        if fb.shape[0] == 1:
            return InterpolationResult(True, c, x - (1.0 - c) * (fb[0] + xbar_b), True)
        # Both faces are edges on the same line: r ranges over the overlap segment.
        t = self.tangent[i]
        a0 = c * (fa[0] + xa)
        a1 = c * (fa[1] + xa)
        b0 = x - (1.0 - c) * (fb[0] + xbar_b)
        b1 = x - (1.0 - c) * (fb[1] + xbar_b)
        ta0, ta1 = float(t @ a0), float(t @ a1)
        tb = sorted((float(t @ b0), float(t @ b1)))
        lo, hi = max(min(ta0, ta1), tb[0]), min(max(ta0, ta1), tb[1])
        mid = 0.5 * (lo + hi)
        return InterpolationResult(True, c, a0 + (mid - ta0) * t, bool(hi - lo <= 1e-12))


@contextlib.contextmanager
def _fd1_silenced() -> Iterator[None]:
    """Send C-level writes to stdout (file descriptor 1) to /dev/null for the block."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no usable fd 1 (embedded interpreter): nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


class HighsInterpolation:
    """The interpolation LP on a reused HiGHS model (any dimension; see module doc)."""

    def __init__(self, outer: Polytope, inner: Polytope) -> None:
        import highspy

        n = outer.dim
        if inner.dim != n:
            raise DesignError("the two sets of the interpolation LP differ in dimension")
        Fa, ga = outer.F, outer.g
        Fb, gb = inner.F, inner.g
        ma, mb = Fa.shape[0], Fb.shape[0]
        nv = 1 + 2 * n
        A = np.zeros((ma + mb + n, nv))
        A[:ma, 0] = -ga
        A[:ma, 1 : 1 + n] = Fa
        A[ma : ma + mb, 0] = gb
        A[ma : ma + mb, 1 + n :] = Fb
        A[ma + mb :, 1 : 1 + n] = np.eye(n)
        A[ma + mb :, 1 + n :] = np.eye(n)
        inf = highspy.kHighsInf
        lp = highspy.HighsLp()
        lp.num_col_ = nv
        lp.num_row_ = A.shape[0]
        lp.col_cost_ = np.eye(1, nv).reshape(-1)
        lp.col_lower_ = np.concatenate([[0.0], np.full(2 * n, -inf)])
        lp.col_upper_ = np.concatenate([[1.0], np.full(2 * n, inf)])
        lp.row_lower_ = np.concatenate([np.full(ma + mb, -inf), np.zeros(n)])
        lp.row_upper_ = np.concatenate([np.zeros(ma), gb, np.zeros(n)])
        # Column-wise sparse matrix with the c column kept dense so its entries stay editable.
        starts: list[int] = [0]
        index: list[int] = []
        value: list[float] = []
        for j in range(nv):
            rows = np.arange(A.shape[0]) if j == 0 else np.flatnonzero(A[:, j])
            index.extend(rows.tolist())
            value.extend(A[rows, j].tolist())
            starts.append(len(index))
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.array(starts, dtype=np.int32)
        lp.a_matrix_.index_ = np.array(index, dtype=np.int32)
        lp.a_matrix_.value_ = np.array(value, dtype=float)
        with _fd1_silenced():  # highspy prints a banner on construction
            h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("presolve", "off")
        h.setOptionValue("primal_feasibility_tolerance", 1e-10)
        h.setOptionValue("dual_feasibility_tolerance", 1e-10)
        h.passModel(lp)
        self._highs = h
        self._optimal = highspy.HighsModelStatus.kOptimal
        self._n = n
        self._eq_rows = np.arange(ma + mb, ma + mb + n, dtype=np.int32)
        self._c_coef = np.zeros(n)

    def solve(
        self,
        x: NDArray[np.float64],
        xbar_a: NDArray[np.float64] | None,
        xbar_b: NDArray[np.float64] | None,
    ) -> InterpolationResult:
        h = self._highs
        n = self._n
        if xbar_a is None:
            xbar_a = np.zeros(n)
        if xbar_b is None:
            xbar_b = np.zeros(n)
        coef = xbar_a - xbar_b
        for k in range(n):
            if coef[k] != self._c_coef[k]:
                h.changeCoeff(int(self._eq_rows[k]), 0, float(coef[k]))
        self._c_coef = np.array(coef, dtype=float)
        rhs = np.asarray(x - xbar_b, dtype=float)
        h.changeRowsBounds(n, self._eq_rows, rhs, rhs)
        h.run()
        if h.getModelStatus() != self._optimal:
            return InterpolationResult(False, float("nan"), np.full(n, np.nan), True)
        z = np.asarray(h.getSolution().col_value)
        c = float(z[0])
        return InterpolationResult(True, c, c * xbar_a + z[1 : 1 + n], True)


def interpolation_solver(
    outer: Polytope, inner: Polytope, *, method: str = "auto"
) -> Exact2DInterpolation | HighsInterpolation:
    """The exact 2-D solver for planar sets ("auto" or "exact-2d"), else HiGHS ("highs")."""
    if method == "highs" or (method == "auto" and outer.dim != 2):
        return HighsInterpolation(outer, inner)
    if method in ("auto", "exact-2d"):
        return Exact2DInterpolation(outer, inner)
    raise ValueError(f"unknown interpolation method {method!r}; use auto, exact-2d or highs")
