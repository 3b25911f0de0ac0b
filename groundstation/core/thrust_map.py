"""What a Crazyflie 2.x thrust command means, as the stock firmware defines it.

Motor voltage and thrust (one motor; ``platform_defaults_cf2.h``): a motor driven at the
PWM ratio ``u ∈ [0, 65535]`` from a battery at ``V_bat`` sees ``v = u/65535 · V_bat`` and
gives the thrust of the propeller fit

    f(v) = k0 + k1 v + k2 v² + k3 v³   [N],

monotone on ``v ≥ 0`` for the three shipped fits (2.1+, legacy, thrust upgrade kit).

Battery compensation (``motors.c``, Kconfig ``ENABLE_THRUST_BAT_COMPENSATED``, default on):
the firmware reads a motor command ``c`` as the thrust ``f* = c/65535 · f_max``, gives 0
when ``f* < f_min`` or ``V < 2 V``, and otherwise drives the motor at

    u = 65535 · f⁻¹(f*) / V,

``V`` its low-passed battery voltage; ``u`` may exceed 65535, the power distribution caps
it. Without compensation (older firmware, or the option off) ``u = c``.

The ground station's map from a collective thrust ``F`` [N] to the RPYT thrust integer
follows that meaning (:class:`ThrustCommandMap`): compensated firmware ``c = 65535 F/(4 f_max)``;
uncompensated, Förster 2015's PWM curve ``F/4 = a c² + b c + d``. A calibration scale
``s`` (the vehicle gives ``s`` times the thrust the map expects) is divided out:
``c = map(F / s)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from groundstation.core.command import ThrustMap
from groundstation.core.constants import (
    CRAZYFLOW_MOTOR_TAU,
    FIRMWARE_COMPENSATION_MIN_VBAT,
    FORSTER_THRUST_CURVE,
    MOTORS,
    PROPELLERS,
    PropellerFit,
)

UINT16_MAX = 65535
"""Largest motor command and PWM ratio."""

THRUST_CMD_MAX = 60000
"""The firmware caps the RPYT thrust at this value."""

THRUST_CMD_MIN = 1000
"""The ground station never sends a positive thrust below this (the mock firmware treats
less as zero; a real one would spin the motors at an idle that cannot lift)."""


def identified_motor_lag(kind: ThrustMap) -> float:
    """[s] the identified first-order thrust lag (command → collective thrust) of the
    propellers a map is for: 2.1+ for ``compensated-2.1+`` and ``uncompensated`` (the
    default propellers), the upgrade kit's for ``compensated-upgrade`` (docs/plants.md)."""
    if kind is ThrustMap.COMPENSATED_UPGRADE:
        return CRAZYFLOW_MOTOR_TAU["upgrade"]
    return CRAZYFLOW_MOTOR_TAU["2.1+"]


def reported_thrust(kind: ThrustMap, pwm: tuple[int, ...], vbat: float) -> float:
    """[N] collective thrust of the PWM ratios a vehicle reports (``motor.m1…m4`` at the
    battery voltage ``vbat``) by the firmware's fit of the map's propellers (2.1+ for
    ``uncompensated``): ``Σ f(m_i/65535 · V_bat)``."""
    fit = PROPELLERS["upgrade" if kind is ThrustMap.COMPENSATED_UPGRADE else "2.1+"]
    return sum(thrust_from_voltage(fit, m / UINT16_MAX * vbat) for m in pwm)


def thrust_from_voltage(fit: PropellerFit, v: float) -> float:
    """f(v) [N] of one motor at motor voltage ``v`` [V] (0 where the fit is negative)."""
    k0, k1, k2, k3 = fit.vmotor2thrust
    f = k0 + v * (k1 + v * (k2 + v * k3))
    return f if f > 0.0 else 0.0


def voltage_for_thrust(fit: PropellerFit, thrust_n: float) -> float:
    """f⁻¹: the motor voltage [V] at which one motor gives ``thrust_n`` [N].

    The root of the cubic on its increasing branch ``v ≥ 0``: Newton's method inside a
    bracket that every step shrinks (a step leaving the bracket is replaced by bisection),
    to 1e-13 V.
    """
    k0, k1, k2, k3 = fit.vmotor2thrust
    lo, hi = 0.0, 1.0
    while k0 + hi * (k1 + hi * (k2 + hi * k3)) < thrust_n:
        hi *= 2.0
        if hi > 1e3:
            raise ValueError(f"thrust {thrust_n} N is out of reach of the {fit.name} fit")
    v = hi
    for _ in range(60):
        g = k0 + v * (k1 + v * (k2 + v * k3)) - thrust_n
        if g > 0.0:
            hi = v
        else:
            lo = v
        dg = k1 + v * (2.0 * k2 + 3.0 * v * k3)
        nxt = v - g / dg if dg > 0.0 else 0.5 * (lo + hi)
        if not lo <= nxt <= hi:
            nxt = 0.5 * (lo + hi)
        if abs(nxt - v) < 1e-13:
            return nxt
        v = nxt
    return v


def compensated_ratio(fit: PropellerFit, command: float, supply_v: float) -> float:
    """The firmware's battery compensation: PWM ratio for a motor command (uncapped).

    ``command`` is the mixed motor command [0 … 65535 ↔ 0 … f_max], ``supply_v`` the
    firmware's filtered battery voltage [V]. Returns ``65535 f⁻¹(f*) / V``, 0 below
    ``f_min`` or below 2 V.
    """
    if supply_v < FIRMWARE_COMPENSATION_MIN_VBAT:
        return 0.0
    return compensated_numerator(fit, command) / supply_v


def compensated_numerator(fit: PropellerFit, command: float) -> float:
    """``65535 f⁻¹(c/65535 · f_max)`` [V], 0 below ``f_min``: the part of
    :func:`compensated_ratio` that does not depend on the battery (a function of the
    command alone, so a caller may cache it per command)."""
    thrust = command / UINT16_MAX * fit.thrust_max
    if thrust < fit.thrust_min:
        return 0.0
    return UINT16_MAX * voltage_for_thrust(fit, thrust)


@dataclass(frozen=True)
class ThrustCommandMap:
    """Collective thrust [N] ↔ RPYT thrust integer, for one firmware meaning (``kind``, the
    mission's ``[vehicle] thrust_map``; default the stock firmware's).

    ``scale`` s: the vehicle gives s × the thrust the nominal map expects (a calibration
    result; 1 = nominal).
    """

    kind: ThrustMap = ThrustMap.COMPENSATED_21P
    scale: float = 1.0

    def with_scale(self, scale: float) -> ThrustCommandMap:
        """The same map with calibration scale ``scale``."""
        return replace(self, scale=float(scale))

    def command_float(self, thrust_n: float) -> float:
        """The (unrounded, uncapped) command that gives ``thrust_n`` [N] collective."""
        per_motor = thrust_n / (MOTORS * self.scale)
        if self.kind is ThrustMap.UNCOMPENSATED:
            a, b, c = FORSTER_THRUST_CURVE
            if per_motor <= c:
                return 0.0
            return (-b + math.sqrt(b * b - 4.0 * a * (c - per_motor))) / (2.0 * a)
        return per_motor / self.thrust_max_per_motor * UINT16_MAX

    def newtons_float(self, command: float) -> float:
        """Collective thrust [N] the map expects from ``command`` (inverse of the above)."""
        if self.kind is ThrustMap.UNCOMPENSATED:
            if command <= 0.0:
                return 0.0
            a, b, c = FORSTER_THRUST_CURVE
            per_motor = a * command * command + b * command + c
        else:
            per_motor = command / UINT16_MAX * self.thrust_max_per_motor
        return MOTORS * self.scale * per_motor

    @property
    def thrust_max_per_motor(self) -> float:
        """[N] the f_max a compensated firmware reads 65535 as."""
        if self.kind is ThrustMap.COMPENSATED_UPGRADE:
            return PROPELLERS["upgrade"].thrust_max
        return PROPELLERS["2.1+"].thrust_max

    def command(self, thrust_n: float) -> int:
        """The RPYT thrust integer for a collective thrust F_T [N] (0 … 60000).

        Zero or negative (or non-finite) thrust is 0; a positive thrust is never rounded
        down to an "off" command: it is at least 1000.
        """
        if not math.isfinite(thrust_n) or thrust_n <= 0.0:
            return 0
        c = self.command_float(thrust_n)
        if c <= 0.0:
            return 0
        return int(min(max(round(c), THRUST_CMD_MIN), THRUST_CMD_MAX))

    @property
    def ceiling_n(self) -> float:
        """[N] the largest collective thrust the map can command: the firmware's RPYT cap
        (60 000 counts) read through the map and its scale."""
        return self.newtons_float(float(THRUST_CMD_MAX))

    def newtons(self, cmd: int) -> float:
        """Collective thrust [N] the map expects for an RPYT thrust integer (0 below 1000)."""
        if cmd < THRUST_CMD_MIN:
            return 0.0
        return self.newtons_float(float(min(cmd, THRUST_CMD_MAX)))
