"""Maximal positively invariant sets (Gilbert & Tan 1991).

For the autonomous closed loop ``e⁺ = A_K e`` and the constraint polytope
``X = {e | H e ≤ h}`` (state box and ``u_lo ≤ -K e ≤ u_hi``), the maximal
positively invariant set is

    O_∞ = {e | H A_Kʲ e ≤ h,  j = 0, 1, 2, …}.

Gilbert & Tan: with ``O_t = {e | H A_Kʲ e ≤ h, j = 0..t}``, if
``O_{t+1} = O_t`` then ``O_∞ = O_t``; for asymptotically stable ``A_K`` and
bounded ``X`` containing the origin in its interior this happens at a finite
``t``. Two exact implementations of the same recursion:

- ``"polygon"`` (2-D): ``O_t`` is kept as a convex polygon (vertices and the
  constraint each edge lies on) and clipped by each new half-plane; the test
  ``O_{t+1} = O_t`` is "no new half-plane cuts a vertex".
- ``"lp"`` (any dimension): each new row is kept only if ``max`` of it over the
  current set (an LP) exceeds its bound; ``minimal()`` at the end.
"""

from __future__ import annotations

import logging
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from groundstation.control.interruptible import checkpoint
from groundstation.control.polytope import Polytope, _lp_max, clip_polygon, normalise_rows
from groundstation.core.errors import DesignError

logger = logging.getLogger(__name__)

Method = Literal["auto", "polygon", "lp"]

MAX_ITERATIONS = 100_000


def closed_loop_constraints(
    *,
    K: NDArray[np.float64],
    x_max: NDArray[np.float64],
    u_max: float,
    u_min: float | None = None,
) -> Polytope:
    """``X = {e | |e_i| ≤ x_max_i, u_min ≤ -K e ≤ u_max}`` (K is (1, n) or (n,); ``u_min``
    None: ``-u_max``, the symmetric box)."""
    Kr = np.asarray(K, dtype=float).reshape(1, -1)
    lo = -u_max if u_min is None else u_min
    box = Polytope.from_bounds(-np.asarray(x_max), np.asarray(x_max))
    inp = Polytope(np.vstack([Kr, -Kr]), np.array([-lo, u_max]))
    return box.intersect(inp)


def max_positively_invariant_set(
    A_K: NDArray[np.float64],
    constraints: Polytope,
    *,
    method: Method = "auto",
    max_iterations: int = MAX_ITERATIONS,
    tol: float = 1e-10,
) -> Polytope:
    """O_∞ of ``e⁺ = A_K e`` in ``constraints`` as a minimal H-representation.

    Raises DesignError if ``O_{t+1} = O_t`` is not reached within
    ``max_iterations`` steps (e.g. an unstable ``A_K``) or the set is empty.
    """
    A = np.asarray(A_K, dtype=float)
    if method == "auto":
        method = "polygon" if A.shape[0] == 2 else "lp"
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        raise DesignError(
            "the closed loop A_K is not asymptotically stable: no finite invariant set"
        )
    if method == "polygon":
        return _mpi_polygon(A, constraints, max_iterations=max_iterations, tol=tol)
    if method == "lp":
        return _mpi_lp(A, constraints, max_iterations=max_iterations, tol=tol)
    raise ValueError(f"unknown method {method!r}")


def _not_converged(max_iterations: int) -> DesignError:
    return DesignError(
        f"invariant set did not converge within {max_iterations} Gilbert–Tan iterations; "
        "check that the closed loop is stable and the constraints bound the state"
    )


def _mpi_polygon(
    A: NDArray[np.float64], X: Polytope, *, max_iterations: int, tol: float
) -> Polytope:
    if A.shape != (2, 2) or X.dim != 2:
        raise DesignError("the polygon method needs a 2-D system")
    H, h = normalise_rows(X.F, X.g)
    verts = X.vertices()
    # Label each edge of X by the row it lies on (the row with zero slack at both ends).
    nxt = np.roll(verts, -1, axis=0)
    slack = np.abs(verts @ H.T - h) + np.abs(nxt @ H.T - h)
    labels = np.argmin(slack, axis=1)
    rows = [H]  # rows[j] = H A^j (normalised below), bounds h / ‖·‖
    bounds = [h]
    Hj = H
    scale = 1.0 + float(np.max(np.abs(verts)))
    for t in range(1, max_iterations + 1):
        checkpoint()
        Hj = Hj @ A
        Fn, gn = normalise_rows(Hj, h)
        cut = False
        for i in range(Fn.shape[0]):
            label = sum(r.shape[0] for r in rows) + i
            clipped = clip_polygon(verts, labels, Fn[i], gn[i], label, tol=tol * scale)
            if clipped is None:
                raise DesignError("the invariant set is empty")
            if clipped[0] is not verts:
                cut = True
                verts, labels = clipped
        rows.append(Fn)
        bounds.append(gn)
        if not cut:
            F_all = np.vstack(rows)
            g_all = np.concatenate(bounds)
            used = np.unique(labels)
            logger.debug("polygon MPI: %d iterations, %d facets", t, used.size)
            return Polytope._with_vertices(F_all[used], g_all[used], verts)
    raise _not_converged(max_iterations)


def _mpi_lp(A: NDArray[np.float64], X: Polytope, *, max_iterations: int, tol: float) -> Polytope:
    H, h = normalise_rows(X.F, X.g)
    F, g = H.copy(), h.copy()
    Hj = H
    for t in range(1, max_iterations + 1):
        checkpoint()
        Hj = Hj @ A
        Fn, gn = normalise_rows(Hj, h)
        new_F, new_g = [], []
        for i in range(Fn.shape[0]):
            value, _ = _lp_max(Fn[i], F, g)
            if value == float("-inf"):
                raise DesignError("the invariant set is empty")
            if value > gn[i] + tol:
                new_F.append(Fn[i])
                new_g.append(gn[i])
        if not new_F:
            logger.debug("LP MPI: %d iterations", t)
            return Polytope(F, g).minimal()
        F = np.vstack([F, np.array(new_F)])
        g = np.concatenate([g, np.array(new_g)])
    raise _not_converged(max_iterations)
