"""The generic setpoint types (7:0) beyond position, velocity, z-distance and hover.

Decoders of ``crtp_commander_generic.c`` (docs/firmware.md#other-setpoints) for the types
the base :mod:`~groundstation.drivers.mock.commander` does not decode, registered through
:attr:`Commander.generic_decoders`. Angles on the wire are degrees with the firmware's
legacy pitch (nose up positive, so right-handed pitch and pitch rate are the negated
values); yaw rates are the firmware's (counter-clockwise positive) except in the legacy
types 1, 2 and 5, which negate them.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING

from cflib.utils.encoding import decompress_quaternion

from groundstation.drivers.mock.params import F32
from groundstation.sim.onboard import Setpoint, SetpointKind

if TYPE_CHECKING:
    from groundstation.drivers.mock.firmware import SimulatedCrazyflie

D = math.pi / 180.0
PWM_MAX = 65535.0

GENERIC_LEGACY_VELOCITY_WORLD = 1
GENERIC_LEGACY_ZDISTANCE = 2
GENERIC_CPPM_EMU = 3
GENERIC_ALT_HOLD = 4
GENERIC_LEGACY_HOVER = 5
GENERIC_FULL_STATE = 6
GENERIC_MANUAL = 11

# cppm emulation scales (parameters cppm.*), the firmware's defaults
CPPM_DEFAULTS = {
    "rateRoll": 720.0,
    "ratePitch": 720.0,
    "angPitch": 50.0,
    "angRoll": 50.0,
    "rateYaw": 400.0,
}


def _legacy_velocity(data: bytes) -> Setpoint:
    vx, vy, vz, yaw_rate = struct.unpack("<ffff", data[:16])
    return Setpoint(SetpointKind.VELOCITY, vx=vx, vy=vy, vz=vz, yaw_rate=-yaw_rate * D)


def _legacy_zdistance(data: bytes) -> Setpoint:
    roll, pitch, yaw_rate, z = struct.unpack("<ffff", data[:16])
    return Setpoint(
        SetpointKind.ZDISTANCE, roll=roll * D, pitch=-pitch * D, yaw_rate=-yaw_rate * D, z=z
    )


def _legacy_hover(data: bytes) -> Setpoint:
    vx, vy, yaw_rate, z = struct.unpack("<ffff", data[:16])
    return Setpoint(SetpointKind.HOVER, vx=vx, vy=vy, yaw_rate=-yaw_rate * D, z=z)


def _alt_hold(data: bytes) -> Setpoint:
    # roll, pitch go into the attitude setpoint [deg] (the firmware's comment says rad)
    roll, pitch, yaw_rate, vz = struct.unpack("<ffff", data[:16])
    return Setpoint(
        SetpointKind.ALT_HOLD, roll=roll * D, pitch=-pitch * D, yaw_rate=yaw_rate * D, vz=vz
    )


def _full_state(data: bytes) -> Setpoint:
    """``<hhhhhhhhhihhh``: position [mm], velocity [mm/s], acceleration [mm/s²], the packed
    quaternion, body rates [mrad/s]; the PID controller uses the position and the
    quaternion's yaw."""
    x, y, z, vx, vy, vz, ax, ay, az, quat, wr, wp, wy = struct.unpack("<9hI3h", data[:28])
    qx, qy, qz, qw = decompress_quaternion(quat)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    m = 1e-3
    return Setpoint(
        SetpointKind.FULL_STATE,
        x=x * m,
        y=y * m,
        z=z * m,
        vx=vx * m,
        vy=vy * m,
        vz=vz * m,
        ax=ax * m,
        ay=ay * m,
        az=az * m,
        yaw=yaw,
        yaw_rate=wy * m,
        roll_rate=wr * m,
        pitch_rate=wp * m,
    )


def _angles_or_rates(
    rate: bool, roll: float, pitch: float, yaw_rate: float, thrust: float
) -> Setpoint:
    """RPYT from roll, pitch [deg] or, with ``rate``, RATE from roll, pitch rates [deg/s];
    the firmware's pitch sign inverted; ``yaw_rate`` [rad/s], ``thrust`` [PWM]."""
    if rate:
        return Setpoint(
            SetpointKind.RATE,
            roll_rate=roll * D,
            pitch_rate=-pitch * D,
            yaw_rate=yaw_rate,
            thrust_pwm=thrust,
        )
    return Setpoint(
        SetpointKind.RPYT, roll=roll * D, pitch=-pitch * D, yaw_rate=yaw_rate, thrust_pwm=thrust
    )


def _manual(data: bytes) -> Setpoint:
    """``<fffHB``: roll, pitch [deg, or deg/s with ``rate``], yaw rate, thrust, rate."""
    roll, pitch, yaw_rate, thrust, rate = struct.unpack("<fffHB", data[:15])
    return _angles_or_rates(bool(rate), roll, pitch, yaw_rate * D, float(thrust))


def _cppm(value: Callable[[str], float]) -> Callable[[bytes], Setpoint | None]:
    """RC channels (µs, 1000-2000) as ``cppmEmuDecoder``: self-levelling unless the first
    aux channel is below 1500; roll, pitch and yaw inverted, thrust over 1000-2000."""

    def decode(data: bytes) -> Setpoint | None:
        n_aux = data[0] & 0x0F
        if len(data) != 9 + 2 * n_aux or n_aux > 10:
            return None  # the firmware asserts
        ch_roll, ch_pitch, ch_yaw, ch_thrust = struct.unpack("<4H", data[1:9])
        aux = struct.unpack(f"<{n_aux}H", data[9:])
        level = not (n_aux >= 1 and aux[0] < 1500)

        def unit(v: int) -> float:
            return (v - 1500.0) / 500.0

        yaw_rate = -unit(ch_yaw) * value("cppm.rateYaw") * D
        thrust = max(0.0, (ch_thrust - 1000.0) / 1000.0 * PWM_MAX)
        if level:
            roll = -unit(ch_roll) * value("cppm.angRoll")
            pitch = -unit(ch_pitch) * value("cppm.angPitch")
        else:
            roll = -unit(ch_roll) * value("cppm.rateRoll")
            pitch = -unit(ch_pitch) * value("cppm.ratePitch")
        return _angles_or_rates(not level, roll, pitch, yaw_rate, thrust)

    return decode


def register(fw: SimulatedCrazyflie) -> None:
    """Add the decoders (and the ``cppm`` parameters) to one simulated Crazyflie."""
    for name, v in CPPM_DEFAULTS.items():
        fw.params.add("cppm", name, F32, v, persistent=True)
    fw.commander.generic_decoders.update(
        {
            GENERIC_LEGACY_VELOCITY_WORLD: _legacy_velocity,
            GENERIC_LEGACY_ZDISTANCE: _legacy_zdistance,
            GENERIC_CPPM_EMU: _cppm(fw.params.value),
            GENERIC_ALT_HOLD: _alt_hold,
            GENERIC_LEGACY_HOVER: _legacy_hover,
            GENERIC_FULL_STATE: _full_state,
            GENERIC_MANUAL: _manual,
        }
    )
