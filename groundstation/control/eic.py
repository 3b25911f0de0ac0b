"""Extended interpolating control (eIC), tracking version (docs/control.md#eic), one axis.

Three laws: high = preview tracker ``u_h = -K_h x + L_h R_k``; medium and low
= setpoint LQRs ``u_j = -K_j x + L_j,sp x̄_k``. With ``e = x - x̄_k``:

- ``e ∈ Ω_h``: ``c = 0``, ``u = sat(u_h(x))`` (branch HIGH);
- ``e ∈ Ω_m``: ``min c`` s.t. ``F_m r ≤ c (g_m + F_m x̄_k)``,
  ``F_h (x - r) ≤ (1 - c)(g_h + F_h x̄_k)``;
  ``u = sat([-K_m r + c L_m,sp x̄_k] + [-K_h (x - r) + (1 - c) L_h R_k])`` (MEDIUM_HIGH);
- otherwise: ``min c`` s.t. ``F_l r ≤ c g_l``, ``F_m (x - r) ≤ (1 - c)(g_m + F_m x̄_k)``;
  ``u = sat([-K_l r + c L_l,sp x̄_k] + [-K_m (x - r) + (1 - c) L_m,sp x̄_k])`` (LOW_MEDIUM);
- that LP infeasible (``x ∉ Ω_l``): ``u = sat(-K_l x + L_l,sp x̄_k)``, status
  FALLBACK, ``c = 1`` (OUTSIDE).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numpy.typing import NDArray

from groundstation.control.controller import (
    ControllerKind,
    ControlOutput,
    ControlStatus,
    EicBranch,
)
from groundstation.control.design import AxisDesign
from groundstation.control.ic import SET_TOL, HighLowLaws, interpolated_input
from groundstation.control.interpolation import interpolation_solver
from groundstation.control.lqr_tracker import check_window

logger = logging.getLogger(__name__)


class EicController(HighLowLaws):
    """eIC: high preview tracker, medium and low setpoint LQRs, two LPs (AxisController)."""

    kind = ControllerKind.EIC

    def __init__(self, design: AxisDesign, *, lp_method: str = "auto") -> None:
        super().__init__(design)
        high, med, low = design.high, design.medium, design.low
        self._km0, self._km1 = (float(v) for v in med.K)
        self._km = (self._km0, self._km1)
        self._sp_m = np.array(med.setpoint)
        self._sp_l = np.array(low.setpoint)
        self._Fm = np.asfortranarray(med.omega.F)
        self._buf_m = np.empty(self._Fm.shape[0])
        self._gm = np.ascontiguousarray(med.omega.g) + SET_TOL
        self._lp_mh = interpolation_solver(med.omega, high.omega, method=lp_method)
        self._lp_lm = interpolation_solver(low.omega, med.omega, method=lp_method)

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        if window.shape != self._window_shape:
            check_window(window, self.window_rows)
        x = np.asarray(x, dtype=float)
        x0, x1 = x.tolist()
        xb0, xb1 = window[0].tolist()
        u_lo, u_max = self._u_lo, self._u_max
        a, b = self._box_h
        inside = abs(x0 - xb0) <= a and abs(x1 - xb1) <= b  # e = x - x̄ in the inner box
        if not inside:
            xbar = window[0]
            e = x - xbar
            inside = bool((np.dot(self._Fh, e, out=self._buf_h) <= self._gh).all())
        if inside:
            # ndarray.dot: the same ddot as ``@`` for two vectors, with less dispatch
            u = float(self._gain_h.dot(window.ravel())) - self._kh0 * x0 - self._kh1 * x1
            u = min(max(u, u_lo), u_max)
            return ControlOutput(u, ControlStatus.OK, 0.0, EicBranch.HIGH, time.perf_counter() - t0)
        sp_m = float(self._sp_m[0]) * xb0 + float(self._sp_m[1]) * xb1
        if (np.dot(self._Fm, e, out=self._buf_m) <= self._gm).all():
            res = self._lp_mh.solve(x, xbar, xbar)
            if res.feasible:
                p_h = float(self._gain_h @ window.ravel())
                c = res.c
                u = interpolated_input(c, res.r, x0, x1, self._km, sp_m, self._kh, p_h, u_lo, u_max)
                return ControlOutput(
                    u, ControlStatus.OK, c, EicBranch.MEDIUM_HIGH, time.perf_counter() - t0
                )
            # e ∈ Ω_m within SET_TOL but the LP says no: treat as the outer branch.
        sp_l = float(self._sp_l[0]) * xb0 + float(self._sp_l[1]) * xb1
        res = self._lp_lm.solve(x, self._zero, xbar)
        if not res.feasible:
            u = sp_l - self._kl0 * x0 - self._kl1 * x1
            u = min(max(u, u_lo), u_max)
            return ControlOutput(
                u, ControlStatus.FALLBACK, 1.0, EicBranch.OUTSIDE, time.perf_counter() - t0
            )
        c = res.c
        u = interpolated_input(c, res.r, x0, x1, self._kl, sp_l, self._km, sp_m, u_lo, u_max)
        return ControlOutput(u, ControlStatus.OK, c, EicBranch.LOW_MEDIUM, time.perf_counter() - t0)
