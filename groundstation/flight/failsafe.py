"""Failsafes: what ends a flight early, and the laws that still bring the vehicle down.

Every failsafe ends in a controlled landing, or in a motor stop where
landing is impossible or pointless, with an event in the log and a non-zero
exit. Which failsafe wins, and how each is answered in the air and before
take-off, is the one table ``groundstation.flight.machine.PRIORITY``
(docs/flight.md shows it).

The safety controller is the setpoint LQR ``u = sat(-K (x - x̄_k))`` with the
high-gain weights of the axis (a closed form that cannot fail). The blind
landing holds a level attitude and descends open loop at about the descent
speed from the last known height (see :func:`blind_landing_command`); then
the motors stop. If fresh pose samples return while it is still in the air,
the loop logs it and lands the rest of the way closed loop with the safety
LQR from where the vehicle is.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are

from groundstation.control.controller import ControllerKind, ControlOutput, ControlStatus
from groundstation.control.model import GainLevel, WeightPreset, axis_model, weights
from groundstation.core.command import Command, CommandMode
from groundstation.core.constants import GRAVITY

logger = logging.getLogger(__name__)


class FailsafeReason(str, Enum):
    """Why a flight ended early."""

    GEOFENCE = "geofence"
    STALE_POSE = "stale-pose"
    LOST_LINK = "lost-link"
    CONTROLLER_FAILURE = "controller-failure"
    LOW_BATTERY = "low-battery"
    INTERRUPT = "interrupt"
    PREFLIGHT = "preflight"
    VEHICLE = "vehicle-state"  # the Crazyflie's supervisor: tumbled, locked, crashed
    NO_CLIMB = "no-climb"  # the take-off did not climb within its bound
    ON_FLOOR = "on-floor"  # on the floor while it should be airborne
    SWARM = "swarm"  # several vehicles: another vehicle's trouble, or too close, lands all


class Response(str, Enum):
    """How the loop reacts to a failsafe."""

    LAND = "land"
    BLIND_LAND = "blind-land"
    MOTOR_STOP = "motor-stop"


@dataclass(frozen=True)
class FailsafeEvent:
    """A failsafe that fired."""

    t: float  # [s] run time
    reason: FailsafeReason
    response: Response
    text: str  # what happened, for the terminal and the log


class SafetyController:
    """``u = sat(-K (x - x̄_k))``: the setpoint LQR of one axis with its high-gain weights."""

    kind = ControllerKind.LQR

    def __init__(
        self,
        axis: str,
        preset: WeightPreset = WeightPreset.AS_FLOWN,
        *,
        input_bounds: tuple[float, float] | None = None,
    ) -> None:
        model = axis_model(axis)
        w = weights(preset, model.axis, GainLevel.HIGH)
        P = solve_discrete_are(model.A, model.B, w.Q, w.R)
        B = model.B
        self.K = np.linalg.solve(B.T @ P @ B + w.R, B.T @ P @ model.A)[0]  # (2,)
        self._paper = model.u_max
        self.u_lo, self.u_max = model.u_lo, model.u_max
        if input_bounds is not None:
            self.bound(input_bounds)
        self.window_rows = 1

    def bound(self, input_bounds: tuple[float, float] | None) -> None:
        """Saturate at ``(u_lo, u_hi)`` [m/s²] (None: the paper's ``±u_max``) from now on."""
        lo, hi = (-self._paper, self._paper) if input_bounds is None else input_bounds
        self.u_lo, self.u_max = float(lo), float(hi)

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        e0 = float(x[0]) - float(window[0, 0])
        e1 = float(x[1]) - float(window[0, 1])
        u = -(self.K[0] * e0 + self.K[1] * e1)
        u = max(self.u_lo, min(self.u_max, u))
        return ControlOutput(u=u, status=ControlStatus.OK)

    def reset(self) -> None:
        return None


class BatteryFilter:
    """First-order low-pass ``v ← v + α (v_meas - v)`` so that a motor-load dip does not land us."""

    def __init__(self, time_constant_s: float = 1.0, Ts: float = 0.01) -> None:
        self.alpha = Ts / (time_constant_s + Ts)
        self.value = math.nan

    def update(self, v: float) -> float:
        if math.isfinite(v):
            self.value = (
                v if not math.isfinite(self.value) else self.value + self.alpha * (v - self.value)
            )
        return self.value


def blind_landing_command(
    *,
    mode: CommandMode,
    elapsed_s: float,
    settle_s: float,
    mass_kg: float,
    z_start: float,
    descent_speed: float,
) -> Command | None:
    """The open-loop landing command ``elapsed_s`` into a blind landing (None: stop motors).

    Thrust mode, with v = descent_speed and the last known height z₀:
    ``0.9 m g`` for ``t₁ = v / (0.1 g)`` (reaching about v downwards), then
    ``m g`` (coasting) until ``t₂ = t₁ + z₀ / v``, then ``0.85 m g`` for
    ``settle_s`` (touch down and stay down), then stop. Z-distance mode: the
    height setpoint ramps ``z₀ - v t`` to 0 (the firmware holds it), then
    ``settle_s`` at 0, then stop. Level attitude and no yaw rate throughout.
    """
    v = descent_speed
    if mode is CommandMode.THRUST:
        t1 = v / (0.1 * GRAVITY)
        t2 = t1 + max(z_start, 0.0) / v
        if elapsed_s < t1:
            frac = 0.9
        elif elapsed_s < t2:
            frac = 1.0
        elif elapsed_s < t2 + settle_s:
            frac = 0.85
        else:
            return None
        return Command(
            mode=mode,
            roll=0.0,
            pitch=0.0,
            yaw_rate=0.0,
            thrust=frac * mass_kg * GRAVITY,
            z=math.nan,
        )
    t_down = max(z_start, 0.0) / v
    if elapsed_s >= t_down + settle_s:
        return None
    z = max(z_start - v * elapsed_s, 0.0)
    return Command(mode=mode, roll=0.0, pitch=0.0, yaw_rate=0.0, thrust=math.nan, z=z)
