"""The saturated tracking LQR with preview (Anderson & Moore), one axis.

    u_k = sat( -K_h x_k + Σ_{i=0}^{N-1} L_i x̄_{k+i} ),   sat(u) = clip(u, u_lo, u_hi)

with ``L_i = G (A_Kᵀ)ⁱ Q`` (groundstation.control.lqr). The preview sum is one
dot product of the flat gain ``[L_0, L_1, …]`` with ``window.ravel()``. With
``PreviewWindow.NEXT`` the window holds one more row and the flat gain starts
with two zeros, so the sum runs over ``x̄_{k+1} … x̄_{k+N}``.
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
    PreviewWindow,
)
from groundstation.control.design import AxisDesign
from groundstation.core.errors import UserInputError

logger = logging.getLogger(__name__)


def window_rows_for(horizon: int, preview_window: PreviewWindow) -> int:
    """Rows of the reference window a preview controller expects (N, or N+1 for NEXT)."""
    return horizon + (1 if PreviewWindow(preview_window) is PreviewWindow.NEXT else 0)


def flat_preview_gain(L: NDArray[np.float64], preview_window: PreviewWindow) -> NDArray[np.float64]:
    """(rows·2,) gain such that ``gain @ window.ravel() = Σ L_i x̄_{k+i(+1)}``."""
    flat = np.ascontiguousarray(L, dtype=float).reshape(-1)
    if PreviewWindow(preview_window) is PreviewWindow.NEXT:
        flat = np.concatenate([np.zeros(L.shape[1]), flat])
    flat.setflags(write=False)
    return flat


def check_window(window: NDArray[np.float64], rows: int) -> None:
    """Raise a clear error if ``window`` is not (rows, 2)."""
    shape = np.shape(window)
    if shape != (rows, 2):
        raise UserInputError(
            f"reference window has shape {shape}, expected ({rows}, 2): pass rows "
            f"x̄_k … x̄_(k+{rows - 1}) (use window_rows() from groundstation.control.factory)"
        )


class LqrTracker:
    """Saturated preview tracker ``u = sat(-K_h x + L_h R_k)`` (AxisController)."""

    kind = ControllerKind.LQR

    def __init__(self, design: AxisDesign) -> None:
        opts = design.options
        high = design.high
        self.design = design
        self.design_key = design.key  # the design cache key, = the flight log's design hash
        self.window_rows = window_rows_for(opts.horizon, opts.preview_window)
        self._window_shape = (self.window_rows, 2)
        self._k0, self._k1 = (float(v) for v in high.K)
        self._gain = flat_preview_gain(high.preview, opts.preview_window)
        self._u_lo = float(design.model.u_lo)
        self._u_max = float(design.model.u_max)

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        if window.shape != self._window_shape:
            check_window(window, self.window_rows)
        p = float(self._gain @ window.ravel())
        u = p - self._k0 * float(x[0]) - self._k1 * float(x[1])
        u = min(max(u, self._u_lo), self._u_max)
        return ControlOutput(
            u=u,
            status=ControlStatus.OK,
            c=0.0,
            branch=EicBranch.NONE,
            solve_time_s=time.perf_counter() - t0,
        )
