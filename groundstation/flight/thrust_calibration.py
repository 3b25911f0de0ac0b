"""Thrust-map calibration from the take-off hold (pure numerics, no clock or driver).

While the vehicle holds its start point, the vertical dynamics are

    m v̇_z = s F̃ cos θ cos φ − m g,      F̃ = lag(F),

``F`` the collective thrust the ground station commanded [N] (what its thrust map
expected), ``F̃`` that command through the motors' first-order lag ``τ``, ``m`` the mass
the ground station assumes and ``s`` the unknown ratio of the thrust the vehicle gives to
the thrust the map expects: it lumps a wrong mass, other propellers, a worn motor and a
map that does not match the firmware. Integrated over the window ``[t_0, t_N]``:

    ŝ = m (v_z(t_N) − v_z(t_0) + g (t_N − t_0)) / ∫ F̃ cos θ cos φ dt,

exact for any thrust history (no steady state needed), with the velocity noise entering
only through the two end points (each the mean of ``ends`` samples). The map is then
scaled by ``ŝ`` (:meth:`~groundstation.core.thrust_map.ThrustCommandMap.with_scale`), so
that the command for ``F`` is the nominal command for ``F/ŝ``. ``ŝ`` is clamped to
``[lo, hi]``: a result outside is reported as clamped (and logged), never used blindly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike

from groundstation.core.constants import CRAZYFLOW_MOTOR_TAU, GRAVITY

SCALE_BOUNDS = (0.7, 1.3)
"""Default bounds [−] of the calibration scale."""

MIN_WINDOW_S = 0.3
"""[s] a shorter hold gives no calibration."""


class CalibrationStatus(str, Enum):
    OK = "ok"
    """ŝ within the bounds, applied."""
    CLAMPED = "clamped"
    """ŝ outside the bounds: the bound is applied (check the mass, propellers and map)."""
    INSUFFICIENT = "insufficient"
    """Too short a window, too few samples or no thrust: the map is left as it is."""


@dataclass(frozen=True)
class ThrustCalibration:
    """Result of one calibration."""

    status: CalibrationStatus
    scale: float  # [−] applied: the vehicle gives `scale` × the thrust the map expects
    raw_scale: float  # [−] the estimate before clamping (NaN when insufficient)
    window_s: float  # [s] t_N − t_0
    samples: int


def estimate_thrust_scale(
    t: ArrayLike,
    thrust_cmd_n: ArrayLike,
    velocity_z: ArrayLike,
    tilt_cos: ArrayLike,
    mass_kg: float,
    *,
    motor_tau_s: float = CRAZYFLOW_MOTOR_TAU["2.1+"],
    bounds: tuple[float, float] = SCALE_BOUNDS,
    ends: int = 5,
    g: float = GRAVITY,
) -> ThrustCalibration:
    """ŝ from hold samples (module docstring).

    ``t`` [s] increasing; ``thrust_cmd_n`` [N] the commanded collective thrust held from
    each sample to the next; ``velocity_z`` [m/s] the measured vertical velocity (world);
    ``tilt_cos`` = cos θ cos φ (the body z axis' vertical component); ``motor_tau_s`` the
    motors' lag [s] (default the identified 2.1+ value; 0 = none); ``ends`` samples
    averaged at each end of the window.
    """
    t_a = np.asarray(t, dtype=float)
    f = np.asarray(thrust_cmd_n, dtype=float)
    vz = np.asarray(velocity_z, dtype=float)
    c = np.asarray(tilt_cos, dtype=float)
    n = len(t_a)
    window = float(t_a[-1] - t_a[0]) if n else 0.0
    lo, hi = bounds
    none = ThrustCalibration(CalibrationStatus.INSUFFICIENT, 1.0, math.nan, window, n)
    if n < 2 * ends + 2 or window < MIN_WINDOW_S or not np.all(np.isfinite(f)) or f.min() <= 0:
        return none
    # the thrust the motors give: F through the lag, exact for a zero-order-held command
    lagged = np.empty(n)
    lagged[0] = f[0]
    for k in range(1, n):
        h = t_a[k] - t_a[k - 1]
        a = math.exp(-h / motor_tau_s) if motor_tau_s > 0.0 else 0.0
        lagged[k] = a * lagged[k - 1] + (1.0 - a) * f[k - 1]
    lift = lagged * c
    i0, i1 = ends // 2, n - 1 - ends // 2  # the mid-times of the averaged ends
    v0, v1 = float(vz[:ends].mean()), float(vz[-ends:].mean())
    seg = slice(i0, i1 + 1)
    integral = float(np.trapezoid(lift[seg], t_a[seg]))
    if not integral > 0.0:
        return none
    raw = mass_kg * (v1 - v0 + g * (t_a[i1] - t_a[i0])) / integral
    if lo <= raw <= hi:
        return ThrustCalibration(CalibrationStatus.OK, raw, raw, window, n)
    return ThrustCalibration(CalibrationStatus.CLAMPED, min(max(raw, lo), hi), raw, window, n)


MAP_CHECK_TOLERANCE = 0.05
"""[−] a map check further than this from 1 is a warning."""


@dataclass(frozen=True)
class ThrustMapCheck:
    """The map against the vehicle's own motor report over the hold.

    ``ratio`` r = mean thrust of the reported PWM ratios through the propellers' fit
    (:func:`~groundstation.core.thrust_map.reported_thrust`) / mean thrust the map
    expected of the commands sent. r ≈ 1: the firmware reads the commands as the map
    does, and the calibration's ŝ is the vehicle (mass, worn motors); r ≠ 1: the map does
    not match the firmware (another ``thrust_map``, compensation off, other propellers).
    """

    ratio: float  # [−]
    samples: int  # motor reports in the window

    @property
    def ok(self) -> bool:
        return abs(self.ratio - 1.0) <= MAP_CHECK_TOLERANCE


def check_thrust_map(reported_n: ArrayLike, expected_n: ArrayLike) -> ThrustMapCheck | None:
    """r = mean(reported) / mean(expected) [N/N]; None without reports or thrust."""
    rep = np.asarray(reported_n, dtype=float)
    exp = np.asarray(expected_n, dtype=float)
    if rep.size == 0 or exp.size == 0 or not float(exp.mean()) > 0.0:
        return None
    return ThrustMapCheck(float(rep.mean()) / float(exp.mean()), int(rep.size))
