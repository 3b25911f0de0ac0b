"""The one protocol every axis controller satisfies, and its typed output.

An axis controller maps the axis state ``x = [p, v]`` and the preview window
of reference states ``R_k = [x̄_k, x̄_{k+1}, …, x̄_{k+N-1}]`` (shape (N, 2),
the first row is the *current* reference sample) to a desired acceleration.
Everything expensive is designed offline; ``step`` does only per-tick work.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from groundstation.control.diagnostics import QpDiagnostics
from groundstation.control.model import WeightPreset


class ControllerKind(str, Enum):
    """The controllers of the paper; the same values are CLI options and mission values."""

    LQR = "lqr"
    """Tracking LQR with preview (Anderson & Moore), saturated to the input box."""
    IC = "ic"
    """Interpolating control between the high-gain tracker and the low-gain LQR."""
    EIC = "eic"
    """Extended IC: high tracker, medium and low setpoint LQRs, two interpolation LPs."""
    MPC = "mpc"
    """Constrained MPC, horizon N = 800 (8 s), exact QP."""
    MPCMB = "mpcmb"
    """Move-blocking MPC, 8 s horizon on a coarse 0.2 s grid (Baca et al. 2019)."""


class ControlStatus(str, Enum):
    """How a step's input was obtained."""

    OK = "ok"
    """The control law as designed (LQR inside Ω_h, an interpolation, a converged QP)."""
    FALLBACK = "fallback"
    """The state is outside the largest set: the saturated low-gain law was applied."""
    INFEASIBLE = "infeasible"
    """The QP was infeasible: the saturated high-gain (preview) law was applied."""
    SOLVER_FAILURE = "solver_failure"
    """The solver did not converge: the saturated high-gain law was applied."""


class EicBranch(str, Enum):
    """Which interpolation an (e)IC step took."""

    NONE = "none"
    """Not an interpolating controller (LQR, MPC, MPCMB)."""
    HIGH = "h"
    """Inside Ω_h around the reference: the high-gain law alone, c = 0."""
    MEDIUM_HIGH = "m-h"
    """eIC inside Ω_m: interpolation medium ↔ high (IC: low ↔ high uses this too)."""
    LOW_MEDIUM = "l-m"
    """eIC outside Ω_m: interpolation low ↔ medium."""
    LOW_HIGH = "l-h"
    """IC outside Ω_h: interpolation low ↔ high."""
    OUTSIDE = "outside"
    """Outside Ω_l: no interpolation exists (status FALLBACK)."""


class PreviewWindow(str, Enum):
    """Where the preview window of the tracking LQR starts.

    See docs/control.md#preview-window-convention.
    """

    CURRENT = "current"
    """``x̄_k … x̄_{k+N-1}``: the authors' convention (default, reproduces the paper)."""
    NEXT = "next"
    """``x̄_{k+1} … x̄_{k+N}``: the textbook form."""


class MpcmbWeighting(str, Enum):
    """Stage weights of the move-blocking MPC's coarse stages."""

    SCALED = "scaled"
    """Each coarse stage's Q, R multiplied by its length Ts2/Ts (default)."""
    UNSCALED = "unscaled"
    """Coarse stages weighted like fine ones: sluggish, becomes infeasible."""


@dataclass(frozen=True)
class ControllerOptions:
    """Everything besides the axis model that a controller design depends on."""

    preset: WeightPreset = WeightPreset.AS_FLOWN
    horizon: int = 800  # N, preview / prediction length [samples of Ts]
    preview_window: PreviewWindow = PreviewWindow.CURRENT
    mpcmb_blocking: tuple[int, ...] = (1, 1, 1, 1, 1, 5, 5, 5, 5, 5, 10)
    mpcmb_coarse_ts: float = 0.2  # [s]
    mpcmb_weighting: MpcmbWeighting = MpcmbWeighting.SCALED
    mpcmb_tied: bool = False  # the first fine step shares the first coarse move
    reference_solver: bool = False  # MPC/MPCMB: use the CVXPY + Clarabel formulation
    qp_budget_s: float | None = 0.01  # MPC/MPCMB: QP time budget of an axis step [s]; None: none
    qp_iteration_limit: int | None = None  # MPC/MPCMB: daqp iterations a step; None: from budget
    # (u_lo, u_hi) [m/s²] the z axis' input box instead of the paper's ±u_max: what the
    # vehicle's thrust can give (docs/control.md#vehicle-input-bounds); None: the paper's
    z_input_bounds: tuple[float, float] | None = None


@dataclass(frozen=True)
class ControlOutput:
    """One axis controller step."""

    u: float  # desired acceleration [m/s²], inside the input box
    status: ControlStatus
    c: float = 0.0  # interpolation coefficient in [0, 1] (0 = high gain alone)
    branch: EicBranch = EicBranch.NONE
    solve_time_s: float = 0.0  # time spent in the step [s]
    qp: QpDiagnostics | None = None  # MPC/MPCMB: how the QP step obtained u


@runtime_checkable
class AxisController(Protocol):
    """``u_k = κ(x_k, R_k)`` for one axis."""

    kind: ControllerKind
    window_rows: int  # rows of the window ``step`` expects (N, N + 1, or a coarse grid's span)

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        """x: (2,) [m, m/s] axis state; window: (window_rows, 2) reference states, row 0 = x̄_k."""
        ...

    def reset(self) -> None:
        """Forget warm starts and any other state carried between steps."""
        ...
