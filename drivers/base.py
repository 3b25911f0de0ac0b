"""The one interface the flight loop talks to, whatever carries the packets.

A driver connects (with a bounded timeout), reports preflight information,
arms and disarms, keeps the latest pose sample with the time it arrived,
sends :class:`~groundstation.records.Command` values (SI units; the
conversion to cflib's units is the driver's job, see drivers/conventions.py),
stops the motors and closes. Times are on the flight clock (``clock.now()``)
so that a lock-step simulation and a real radio look the same to the loop.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from groundstation.core.clock import Clock
from groundstation.core.command import Command
from groundstation.core.errors import FlightError

Cancel = Callable[[], bool]
"""Polled during connect and preflight: True once the user asked to stop (SIGINT, SIGTERM)."""

CANCEL_POLL_S = 0.05
"""[s, wall] longest time a connect or preflight wait goes without polling its ``cancel``."""


@dataclass(frozen=True)
class PoseSample:
    """The latest state estimate received from the vehicle."""

    t: float  # [s, flight clock] when the ground station received it
    position: NDArray[np.float64]  # (3,) [m, world]
    velocity: NDArray[np.float64]  # (3,) [m/s, world]
    quaternion: NDArray[np.float64]  # (4,) x, y, z, w body → world
    seq: int  # increases by one per received sample
    sampled_t: float = math.nan
    """[s, flight clock] when the vehicle sampled it: its firmware timestamp τ plus the
    least ``t − τ`` seen on this link (NaN: unknown). ``now − sampled_t`` is the pose's age
    beyond the link's least delay; a constant clock offset and one-way delay do not count."""


@dataclass(frozen=True)
class PreflightInfo:
    """What the vehicle reports before take-off."""

    battery_v: float  # [V]; NaN if unknown
    lighthouse_status: int  # lighthouse.status (2 = data reaching the estimator); -1 if absent
    lighthouse_deck: bool  # a Lighthouse deck is attached
    estimator_converged: bool  # the Kalman variances settled after the reset
    estimator_settle_s: float  # [s] how long the convergence took
    firmware_protocol: int  # CRTP protocol version; -1 if unknown
    name: str  # link description (URI)
    parameters: tuple[str, ...] = ()  # "group.name=value" set on the vehicle at preflight
    variance_rate_hz: float = math.nan  # [Hz] Kalman-variance samples received while it settled
    variance_rate_expected_hz: float = math.nan  # [Hz] their log block's configured rate


SUPERVISOR_BITS = (
    "can be armed",
    "armed",
    "auto armed",
    "can fly",
    "flying",
    "tumbled",
    "locked",
    "crashed",
)
"""Bits 0–7 of the firmware's ``supervisor.info`` (src/modules/src/supervisor.c)."""


@dataclass(frozen=True)
class VehicleStatus:
    """The Crazyflie's own view of itself: its supervisor's ``supervisor.info`` bit field."""

    bits: int  # supervisor.info
    t: float  # [s, flight clock] when it arrived

    def _bit(self, name: str) -> bool:
        return bool(self.bits >> SUPERVISOR_BITS.index(name) & 1)

    @property
    def can_fly(self) -> bool:
        return self._bit("can fly")

    @property
    def tumbled(self) -> bool:
        return self._bit("tumbled")

    @property
    def locked(self) -> bool:
        return self._bit("locked")

    @property
    def crashed(self) -> bool:
        return self._bit("crashed")

    def describe(self) -> str:
        """The bits that are set, by name ('none' if none)."""
        names = [n for i, n in enumerate(SUPERVISOR_BITS) if self.bits >> i & 1]
        return ", ".join(names) or "none"

    def problems(self) -> tuple[str, ...]:
        """The states in which the vehicle must not fly: locked, crashed, tumbled."""
        return tuple(n for n in ("locked", "crashed", "tumbled") if self._bit(n))

    def fix(self) -> str:
        """What the user does about :meth:`problems`."""
        if self.locked:
            return "a locked Crazyflie must be restarted (power cycle it), then fly again"
        if self.crashed:
            return "put it upright on the floor and fly again with --recover-crash"
        if self.tumbled:
            return "put it upright on the floor"
        return "check that it is armed and that its preflight checks pass"


@dataclass(frozen=True)
class MotorReport:
    """What the vehicle logs of its motors: the PWM ratios it drives (after its battery
    compensation) and its battery voltage."""

    pwm: tuple[int, ...]  # motor.m1 … m4, 0 … 65535
    vbat: float  # [V] pm.vbat in the same log packet
    t: float  # [s, flight clock] when it arrived


class LinkLostError(RuntimeError):
    """The link to the vehicle is gone; nothing more can be sent."""


@dataclass(frozen=True)
class LinkTiming:
    """What a driver measured of its link's delay (groundstation.flight.link_delay)."""

    firmware_s: tuple[float, ...]  # [s, firmware clock] τ_i: when each pose was sampled
    received_s: tuple[float, ...]  # [s, flight clock] t_i: when it arrived
    clock_offset_s: float | None  # [s] θ = flight clock - firmware clock; None: unknown
    round_trip_s: float  # [s] cflib's ping round trip (95th percentile); NaN: none


class Cancelled(FlightError):
    """``connect`` or ``preflight`` stopped early because ``cancel()`` became true."""


class Driver(ABC):
    """What the loop needs from a vehicle link."""

    def scale_thrust_map(self, scale: float) -> None:  # noqa: B027 - optional, no-op default
        """Scale the newton → thrust-command map by a calibration ``scale`` (the vehicle gives
        ``scale`` × the thrust the map expects); a driver without such a map ignores it."""

    uri: str
    clock: Clock  # the flight clock; may change at connect (a simulated device's own clock)

    @abstractmethod
    def connect(self, timeout_s: float, cancel: Cancel | None = None) -> None:
        """Open the link and wait at most ``timeout_s`` for it to be ready.

        Raises groundstation.core.errors.ConnectTimeoutError when nothing answers in time,
        :class:`Cancelled` (link closed again) within ``CANCEL_POLL_S`` of ``cancel()``
        turning true, FlightError for any other connection failure.
        """

    @abstractmethod
    def preflight(self, estimator_timeout_s: float, cancel: Cancel | None = None) -> PreflightInfo:
        """Reset the estimator, wait for it to converge, read battery and Lighthouse status.

        Raises :class:`Cancelled` within about ``CANCEL_POLL_S`` of ``cancel()`` turning true.
        """

    @abstractmethod
    def arm(self) -> None:
        """Arm the motors (and release the firmware's thrust lock)."""

    @abstractmethod
    def disarm(self) -> None:
        """Disarm (motors cannot spin until the next arm)."""

    @abstractmethod
    def latest_pose(self) -> PoseSample | None:
        """The newest pose sample, or None before the first one."""

    @abstractmethod
    def battery_v(self) -> float:
        """The latest battery voltage [V] (NaN if unknown)."""

    @abstractmethod
    def send(self, command: Command) -> None:
        """Send one setpoint; raises LinkLostError if the link is gone."""

    def setpoints_superseded(self) -> int:
        """Setpoints replaced by a newer command before they went out (a driver whose sends
        never wait reports 0)."""
        return 0

    @abstractmethod
    def stop_motors(self) -> None:
        """Stop the motors now (stop setpoint). Never raises."""

    @abstractmethod
    def link_lost(self) -> str | None:
        """Why the link was lost ('' never), or None while it is up."""

    def vehicle_status(self) -> VehicleStatus | None:
        """The latest ``supervisor.info`` (None if the firmware does not report it)."""
        return None

    def motor_report(self) -> MotorReport | None:
        """The latest motor PWM ratios and battery voltage (None if the firmware does not
        report them)."""
        return None

    def link_timing(self) -> LinkTiming | None:
        """The link's timestamps and round trip (None: this link measures none)."""
        return None

    def recover_crash(self) -> None:
        """Ask the firmware to leave its crashed state (supervisor crash-recovery request)."""
        raise FlightError(f"{self.uri}: this link cannot send a crash-recovery request")

    @abstractmethod
    def close(self) -> None:
        """Stop streaming and close the link. Safe to call twice, never raises."""
