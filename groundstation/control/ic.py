"""Interpolating control (IC), tracking version (docs/control.md#ic), one axis.

With ``e = x - x̄_k``: if ``e ∈ Ω_h``, ``c = 0`` and ``u = u_h(x)``, the
saturated preview tracker. Otherwise solve (only Ω_h is shifted)

    min c   s.t.  F_l r ≤ c g_l,   F_h (x - r) ≤ (1 - c)(g_h + F_h x̄_k),   0 ≤ c ≤ 1

and apply ``u = sat([-K_l r + c L_l R_k] + [-K_h (x - r) + (1 - c) L_h R_k])``.
If the LP is infeasible (``x ∉ Ω_l``) the step falls back to the saturated
low-gain tracker ``sat(-K_l x + L_l R_k)`` with status FALLBACK and ``c = 1``.
``sat`` clips to the model's input box ``[u_lo, u_hi]`` (the sets are designed in it).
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
from groundstation.control.interpolation import interpolation_solver
from groundstation.control.lqr_tracker import check_window, flat_preview_gain, window_rows_for

logger = logging.getLogger(__name__)

SET_TOL = 1e-9
"""Slack [m, m/s] allowed when testing ``e ∈ Ω`` (the sets' rows are unit vectors)."""


def interpolated_input(
    c: float,
    r: NDArray[np.float64],
    x0: float,
    x1: float,
    k_outer: tuple[float, float],
    p_outer: float,
    k_inner: tuple[float, float],
    p_inner: float,
    u_lo: float,
    u_hi: float,
) -> float:
    """``sat([-K_o r + c p_o] + [-K_i (x - r) + (1 - c) p_i])``: each law applied to its part
    of the decomposition ``x = r + (x - r)``, its reference term weighted by its share
    (``p`` is the law's preview or setpoint term: ``L R_k`` or ``L_sp x̄_k``)."""
    r0, r1 = float(r[0]), float(r[1])
    u = (
        -k_outer[0] * r0
        - k_outer[1] * r1
        + c * p_outer
        - k_inner[0] * (x0 - r0)
        - k_inner[1] * (x1 - r1)
        + (1.0 - c) * p_inner
    )
    return min(max(u, u_lo), u_hi)


class HighLowLaws:
    """What IC and eIC hold alike: the window, the high and low gains, ``Ω_h``, ``u_max``.

    The high law is the preview tracker ``u_h = -K_h x + L_h R_k``; ``Ω_h = {F_h e ≤ g_h}``
    is kept column-major with ``SET_TOL`` added to ``g_h``. Both controllers are stateless.
    """

    def __init__(self, design: AxisDesign) -> None:
        opts = design.options
        high, low = design.high, design.low
        self.design = design
        self.design_key = design.key  # the design cache key, = the flight log's design hash
        self.window_rows = window_rows_for(opts.horizon, opts.preview_window)
        self._window_shape = (self.window_rows, 2)
        self._kh0, self._kh1 = (float(v) for v in high.K)
        self._kl0, self._kl1 = (float(v) for v in low.K)
        self._kh, self._kl = (self._kh0, self._kh1), (self._kl0, self._kl1)
        self._gain_h = flat_preview_gain(high.preview, opts.preview_window)
        self._Fh = np.asfortranarray(high.omega.F)  # column-major: faster matrix-vector
        self._buf_h = np.empty(self._Fh.shape[0])
        self._gh = np.ascontiguousarray(high.omega.g) + SET_TOL
        # |e| inside this box ⇒ e ∈ Ω_h: eIC's steps there skip the F_h e ≤ g_h product
        self._box_h = high.omega.inner_box()
        self._zero = np.zeros(2)
        self._u_lo = float(design.model.u_lo)
        self._u_max = float(design.model.u_max)

    def reset(self) -> None:
        """Stateless: nothing to forget."""


class IcController(HighLowLaws):
    """IC between the high-gain and the low-gain preview trackers (AxisController)."""

    kind = ControllerKind.IC

    def __init__(self, design: AxisDesign, *, lp_method: str = "auto") -> None:
        super().__init__(design)
        self._gain_l = flat_preview_gain(design.low.preview, design.options.preview_window)
        self._lp = interpolation_solver(design.low.omega, design.high.omega, method=lp_method)

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        if window.shape != self._window_shape:
            check_window(window, self.window_rows)
        w = window.ravel()
        p_h = float(self._gain_h @ w)
        x0, x1 = float(x[0]), float(x[1])
        xbar = window[0]
        u_lo, u_max = self._u_lo, self._u_max
        if (np.dot(self._Fh, x - xbar, out=self._buf_h) <= self._gh).all():
            u = p_h - self._kh0 * x0 - self._kh1 * x1
            u = min(max(u, u_lo), u_max)
            return ControlOutput(u, ControlStatus.OK, 0.0, EicBranch.HIGH, time.perf_counter() - t0)
        p_l = float(self._gain_l @ w)
        res = self._lp.solve(np.asarray(x, dtype=float), self._zero, xbar)
        if not res.feasible:
            u = p_l - self._kl0 * x0 - self._kl1 * x1
            u = min(max(u, u_lo), u_max)
            return ControlOutput(
                u, ControlStatus.FALLBACK, 1.0, EicBranch.OUTSIDE, time.perf_counter() - t0
            )
        c = res.c
        u = interpolated_input(c, res.r, x0, x1, self._kl, p_l, self._kh, p_h, u_lo, u_max)
        return ControlOutput(u, ControlStatus.OK, c, EicBranch.LOW_HIGH, time.perf_counter() - t0)
