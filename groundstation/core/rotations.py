"""Right-handed ZYX Euler angles and unit quaternions (x, y, z, w), scalar maths.

``R = R_z(ψ) R_y(θ) R_x(φ)`` maps body to world. Written out rather than through
``scipy.spatial.transform.Rotation`` because the plant and the driver call these
once per physics step or per log sample, where a ``Rotation`` object costs ~10 µs.
"""

from __future__ import annotations

import math


def quaternion_from_euler(
    roll: float, pitch: float, yaw: float
) -> tuple[float, float, float, float]:
    """(x, y, z, w) of ``R_z(ψ) R_y(θ) R_x(φ)``, angles [rad]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def euler_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float, float]:
    """(φ, θ, ψ) [rad] of a unit quaternion; θ is clamped to ±π/2 at the singularity."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    pitch = math.asin(s if -1.0 <= s <= 1.0 else -1.0 if s < -1.0 else 1.0)  # NaN gives π/2
    # ψ as in yaw_from_quaternion, written out: the plant calls this at 500 Hz
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """ψ [rad] of a unit quaternion."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
