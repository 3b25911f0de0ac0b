"""Axis models, constraint boxes and weight presets.

See docs/control.md#axis-model and docs/control.md#weight-presets.

Each translational axis is a discrete double integrator with state
``x = [p, v]`` (m, m/s) and input ``u = a`` (desired acceleration, m/s²):

    x⁺ = A x + B u,   A = [[1, Ts], [0, 1]],   B = [[Ts²/2], [Ts]]

State box ``|p| ≤ p_max``, ``|v| ≤ v_max``; input box ``u_lo ≤ u ≤ u_hi``, the paper's
``|u| ≤ u_max`` unless a vehicle's thrust authority narrows it (``with_input_bounds``: the
z axis of a vehicle whose thrust ceiling gives less than ``g + u_max`` upward,
docs/control.md#vehicle-input-bounds). The z axis works in ``height - 1.25 m`` so that its
±1.25 m box is the 0–2.5 m room.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

TS = 0.01
"""Outer-loop sample time [s] (100 Hz)."""


class Axis(str, Enum):
    """A translational axis. The y design also drives x in 3D."""

    X = "x"
    Y = "y"
    Z = "z"

    @property
    def design_axis(self) -> Axis:
        """The axis whose constraints and weights this axis uses (x uses y's)."""
        return Axis.Y if self is Axis.X else self


class GainLevel(str, Enum):
    """Which of the three LQR designs of IC/eIC (high = MPC's weights)."""

    HIGH = "h"
    MEDIUM = "m"
    LOW = "l"


class WeightPreset(str, Enum):
    """Named sets of LQR weights.

    ``as-flown`` are the authors' parameter files behind every table (default);
    ``printed`` are the values printed in the paper, with which the y axis
    cannot follow the lemniscate.
    """

    AS_FLOWN = "as-flown"
    PRINTED = "printed"


@dataclass(frozen=True)
class Weights:
    """Quadratic stage cost ``xᵀ Q x + uᵀ R u``."""

    Q: NDArray[np.float64]  # (2, 2) [1/m², s²/m²]
    R: NDArray[np.float64]  # (1, 1) [s⁴/m²]


def _w(q: tuple[float, float], r: float) -> Weights:
    return Weights(Q=np.diag(np.array(q, dtype=float)), R=np.array([[r]], dtype=float))


_PRESETS: dict[WeightPreset, dict[Axis, dict[GainLevel, Weights]]] = {
    # Source: the authors' parameter files (docs/control.md#weight-presets); the DARE with Ts = 0.01
    # reproduces their gains, e.g. K_y^h = [13.746, 5.592].
    WeightPreset.AS_FLOWN: {
        Axis.Y: {
            GainLevel.HIGH: _w((8.0, 0.16), 0.04),
            GainLevel.MEDIUM: _w((0.25, 0.04), 0.04),
            GainLevel.LOW: _w((0.25, 0.04), 0.4),
        },
        Axis.Z: {
            GainLevel.HIGH: _w((15.625, 0.16), 0.04),
            GainLevel.MEDIUM: _w((0.64, 0.04), 0.04),
            GainLevel.LOW: _w((0.64, 0.04), 0.4),
        },
    },
    # Source: the paper's text: Q_y^h = diag(0.16, 0.04), R_y^h = 5,
    # Q_z^h = diag(0.64, 0.04), R_z^h = 0.04; Q^l = Q^h with R^l = 10 R^h;
    # Q^m = Q^l, R^m = R^h.
    WeightPreset.PRINTED: {
        Axis.Y: {
            GainLevel.HIGH: _w((0.16, 0.04), 5.0),
            GainLevel.MEDIUM: _w((0.16, 0.04), 5.0),
            GainLevel.LOW: _w((0.16, 0.04), 50.0),
        },
        Axis.Z: {
            GainLevel.HIGH: _w((0.64, 0.04), 0.04),
            GainLevel.MEDIUM: _w((0.64, 0.04), 0.04),
            GainLevel.LOW: _w((0.64, 0.04), 0.4),
        },
    },
}


def weights(preset: WeightPreset, axis: Axis, level: GainLevel) -> Weights:
    """The LQR weights of one axis and gain level under a preset."""
    return _PRESETS[WeightPreset(preset)][Axis(axis).design_axis][GainLevel(level)]


@dataclass(frozen=True)
class AxisModel:
    """Discrete double integrator ``x⁺ = A x + B u`` with box constraints."""

    axis: Axis
    Ts: float  # [s]
    A: NDArray[np.float64] = field(repr=False)  # (2, 2)
    B: NDArray[np.float64] = field(repr=False)  # (2, 1)
    x_max: NDArray[np.float64]  # (2,) [m, m/s], symmetric bound |x_i| ≤ x_max_i
    u_max: float  # [m/s²] upper input bound u ≤ u_max (= u_hi)
    u_min: float | None = None  # [m/s²] lower input bound u ≥ u_min; None: -u_max

    def __post_init__(self) -> None:
        lo, hi = self.u_lo, self.u_max
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0.0 < hi):
            raise ValueError(f"the input box [{lo}, {hi}] m/s² must contain 0 in its interior")

    @property
    def u_lo(self) -> float:
        """[m/s²] the lower input bound."""
        return -self.u_max if self.u_min is None else float(self.u_min)

    @property
    def u_hi(self) -> float:
        """[m/s²] the upper input bound (``u_max``)."""
        return self.u_max

    @property
    def symmetric(self) -> bool:
        """``u_lo = -u_hi``."""
        return self.u_lo == -self.u_max

    def with_input_bounds(self, u_lo: float, u_hi: float) -> AxisModel:
        """The same axis with the input box ``[u_lo, u_hi]`` (u_lo < 0 < u_hi) [m/s²]."""
        return AxisModel(
            axis=self.axis,
            Ts=self.Ts,
            A=self.A,
            B=self.B,
            x_max=self.x_max,
            u_max=float(u_hi),
            u_min=None if u_lo == -u_hi else float(u_lo),
        )

    @classmethod
    def double_integrator(
        cls, *, axis: Axis, Ts: float, p_max: float, v_max: float, u_max: float
    ) -> AxisModel:
        A = np.array([[1.0, Ts], [0.0, 1.0]])
        B = np.array([[Ts**2 / 2.0], [Ts]])
        return cls(axis=Axis(axis), Ts=Ts, A=A, B=B, x_max=np.array([p_max, v_max]), u_max=u_max)

    def discretised(self, Ts: float) -> AxisModel:
        """The same axis and constraints sampled at another period (MPCMB's coarse grid)."""
        return AxisModel.double_integrator(
            axis=self.axis,
            Ts=Ts,
            p_max=float(self.x_max[0]),
            v_max=float(self.x_max[1]),
            u_max=self.u_max,
        ).with_input_bounds(self.u_lo, self.u_hi)


# Lateral input bound: 0.5 f_max/m sin 30° = 0.5 · 0.6 N / 0.03 kg · 0.5 = 5 m/s².
_BOUNDS: dict[Axis, tuple[float, float, float]] = {
    Axis.Y: (2.0, 5.0, 5.0),
    Axis.Z: (1.25, 5.0, 5.0),
}


def axis_model(
    axis: Axis | str, Ts: float = TS, *, input_bounds: tuple[float, float] | None = None
) -> AxisModel:
    """The paper's model of one axis (x uses y's constraints); ``input_bounds`` ``(u_lo,
    u_hi)`` [m/s²] replaces the paper's ``±u_max`` (a vehicle's z authority)."""
    a = Axis(axis)
    p_max, v_max, u_max = _BOUNDS[a.design_axis]
    m = AxisModel.double_integrator(axis=a, Ts=Ts, p_max=p_max, v_max=v_max, u_max=u_max)
    return m if input_bounds is None else m.with_input_bounds(*input_bounds)
