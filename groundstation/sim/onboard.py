"""Firmware-like on-board control of the simulated Crazyflie (pure numerics).

A re-implementation, from the published structure and default gains of the
Crazyflie firmware's PID controller (``controller_pid.c``,
``attitude_pid_controller.c``, ``position_controller_pid.c``,
``power_distribution_quadrotor.c``, defaults in ``platform_defaults_cf2.h``),
of what runs on board:

- attitude PID (500 Hz): angle error [deg] -> body-rate setpoint [deg/s],
  ``Kp = 6, Ki = 3, Kd = 0, i-limit 20`` (roll, pitch), yaw
  ``Kp = 6, Ki = 1, Kd = 0.35, i-limit 360``;
- rate PID (500 Hz): rate error [deg/s] -> actuator command [int16 PWM units],
  ``Kp = 250, Ki = 500, Kd = 2.5, i-limit 33.3`` (roll, pitch), yaw
  ``Kp = 120, Ki = 16.7, Kd = 0, i-limit 166.7``; every PID (``pid.c``) takes its D term
  on the measurement, ``D = -(y_k - y_{k-1}) / dt``, unfiltered (the firmware's rate and
  attitude D filters are off by default);
- position PID (100 Hz): ``x, y: Kp = 2`` -> velocity setpoint (limit 1.1 m/s);
  ``z: Kp = 2, Ki = 0.5``; velocity PID ``vx, vy: Kp = 25, Ki = 1`` -> angle
  [deg] limited to ±22°; ``vz: Kp = 25, Ki = 15`` -> thrust
  ``1000 · out + 36000`` PWM, at least 20000;
- legacy power distribution (X layout, M1 front right, counting clockwise
  seen from above): ``m1 = T - r/2 + p/2 + y``, ``m2 = T - r/2 - p/2 - y``,
  ``m3 = T + r/2 - p/2 + y``, ``m4 = T + r/2 + p/2 - y`` with the firmware's
  legacy signs (pitch positive nose up, yaw command negated) and its integer
  truncations; then (``stabilizer.c``) the battery compensation of each motor
  command (:class:`MotorStage`, groundstation.core.thrust_map) and the cap
  (``powerDistributionCap``): all four lowered by the excess of the largest over
  65535, clipped at 0.

All angles here are right-handed (records.py); the legacy pitch sign of the
firmware appears only inside :func:`power_distribution`. The PID loops work in
degrees, as the firmware does, so that its gains are used unchanged.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import Enum

from groundstation.core.constants import (
    FIRMWARE_COMPENSATION_MIN_VBAT,
    FIRMWARE_VBAT_FILTER_GAIN,
    FIRMWARE_VBAT_FILTER_START,
    PropellerFit,
)
from groundstation.core.thrust_map import compensated_numerator

logger = logging.getLogger(__name__)

ATTITUDE_RATE_HZ = 500
POSITION_RATE_HZ = 100
PWM_MAX = 65535
INT16_MAX = 32767
THRUST_SCALE = 1000.0  # position_controller_pid.c: thrust = out · 1000 + base
THRUST_BASE = 36000.0  # PID_VEL_THRUST_BASE
THRUST_MIN = 20000.0  # PID_VEL_THRUST_MIN
RP_LIMIT_DEG = 20.0 * 1.1  # PID_VEL_ROLL_MAX · rpLimitOverhead
VEL_MAX = 1.0 * 1.1  # PID_POS_VEL_*_MAX · velMaxOverhead
_DEG = 180.0 / math.pi
_DT_ATT = 1.0 / ATTITUDE_RATE_HZ  # [s]
_OFF = (0.0, 0.0, 0.0, 0.0)


class SetpointKind(str, Enum):
    """Which commander packet produced the active setpoint."""

    NONE = "none"
    """Nothing received yet (or after stop): motors off."""
    RPYT = "rpyt"
    """Absolute roll/pitch angles, yaw rate, base thrust (3:0)."""
    ZDISTANCE = "zdistance"
    """Absolute roll/pitch angles, yaw rate, absolute height held on board (7:0 type 9)."""
    POSITION = "position"
    """Absolute x, y, z and yaw (7:0 type 7)."""
    HOVER = "hover"
    """Body-frame vx, vy, yaw rate and absolute height (7:0 type 10)."""
    VELOCITY = "velocity"
    """World-frame vx, vy, vz and yaw rate (7:0 type 8)."""
    STOP = "stop"
    """Motors off (7:0 type 0)."""
    RATE = "rate"
    """Roll/pitch rates, yaw rate, base thrust (7:0 types 3 and 11 in rate mode)."""
    ALT_HOLD = "alt_hold"
    """Absolute roll/pitch angles, yaw rate, vertical velocity held on board (7:0 type 4)."""
    FULL_STATE = "full_state"
    """Absolute x, y, z and the yaw of an attitude quaternion (7:0 type 6)."""


@dataclass(frozen=True)
class Setpoint:
    """One commander setpoint in SI units, right-handed angles."""

    kind: SetpointKind
    roll: float = 0.0  # φ̄ [rad]
    pitch: float = 0.0  # θ̄ [rad]
    yaw: float = 0.0  # ψ̄ [rad] (POSITION)
    yaw_rate: float = 0.0  # ψ̇̄ [rad/s]
    thrust_pwm: float = 0.0  # base motor command [0..65535] (RPYT; a thrust when compensated)
    x: float = 0.0  # [m, world] (POSITION)
    y: float = 0.0  # [m, world] (POSITION)
    z: float = 0.0  # [m, world] height (ZDISTANCE, POSITION, HOVER)
    vx: float = 0.0  # [m/s] (HOVER: body frame; VELOCITY: world)
    vy: float = 0.0  # [m/s]
    vz: float = 0.0  # [m/s] (VELOCITY, ALT_HOLD)
    roll_rate: float = 0.0  # [rad/s] (RATE)
    pitch_rate: float = 0.0  # [rad/s] (RATE)
    ax: float = 0.0  # [m/s², world] feed-forward the PID does not use (FULL_STATE, high level)
    ay: float = 0.0  # [m/s²]
    az: float = 0.0  # [m/s²]


STOP = Setpoint(kind=SetpointKind.STOP)


@dataclass(frozen=True)
class PidGains:
    """Gains of one firmware PID (``pid.c``): u = kp e + ki ∫e + kd ė, |∫e| ≤ i_limit."""

    kp: float
    ki: float
    kd: float
    i_limit: float = 0.0  # 0 = no limit [error unit · s]
    output_limit: float = 0.0  # 0 = no limit [output unit]


@dataclass(frozen=True)
class FirmwareGains:
    """The firmware defaults of ``platform_defaults_cf2.h`` (degrees, PWM units)."""

    roll_rate: PidGains = PidGains(250.0, 500.0, 2.5, 33.3)
    pitch_rate: PidGains = PidGains(250.0, 500.0, 2.5, 33.3)
    yaw_rate: PidGains = PidGains(120.0, 16.7, 0.0, 166.7)
    roll: PidGains = PidGains(6.0, 3.0, 0.0, 20.0)
    pitch: PidGains = PidGains(6.0, 3.0, 0.0, 20.0)
    yaw: PidGains = PidGains(6.0, 1.0, 0.35, 360.0)
    pos_x: PidGains = PidGains(2.0, 0.0, 0.0, 5000.0, VEL_MAX)
    pos_y: PidGains = PidGains(2.0, 0.0, 0.0, 5000.0, VEL_MAX)
    pos_z: PidGains = PidGains(2.0, 0.5, 0.0, 5000.0, VEL_MAX)
    vel_x: PidGains = PidGains(25.0, 1.0, 0.0, 5000.0, RP_LIMIT_DEG)
    vel_y: PidGains = PidGains(25.0, 1.0, 0.0, 5000.0, RP_LIMIT_DEG)
    vel_z: PidGains = PidGains(25.0, 15.0, 0.0, 5000.0, INT16_MAX / THRUST_SCALE)
    thrust_base: float = THRUST_BASE  # [PWM]
    thrust_min: float = THRUST_MIN  # [PWM]


class Pid:
    """Discrete PID as in the firmware's ``pid.c`` (mutable controller state).

    e_k = r_k - y_k;  D_k = -(y_k - y_{k-1}) / dt  (on the measurement: no derivative kick);
    I_k = clip(I_{k-1} + e_k dt, ±i_limit);  u_k = clip(kp e_k + kd D_k + ki I_k, ±output_limit).
    :meth:`update` is the same with the error given (for loops whose measurement is not at
    hand, all with kd = 0, where both forms agree).
    """

    __slots__ = ("gains", "dt", "integ", "prev_measured")

    def __init__(self, gains: PidGains, dt: float) -> None:
        self.gains = gains
        self.dt = dt
        self.integ = 0.0
        self.prev_measured = 0.0

    def reset(self, measured: float = 0.0) -> None:
        """``pidReset``: integral cleared, the previous measurement set to ``measured``."""
        self.integ = 0.0
        self.prev_measured = measured

    def update(self, error: float) -> float:
        return self._output(error, 0.0)

    def update_measured(self, desired: float, measured: float, wrap_deg: bool = False) -> float:
        """One step from setpoint and measurement; ``wrap_deg`` wraps error and delta to ±180°."""
        error = desired - measured
        delta = -(measured - self.prev_measured)
        if wrap_deg:
            error = _wrap_deg(error)
            delta = _wrap_deg(delta)
        self.prev_measured = measured
        # _output, inlined: this runs six times per 500 Hz attitude step
        g = self.gains
        dt = self.dt
        integ = self.integ + error * dt
        lim = g.i_limit
        if lim > 0.0:
            if integ > lim:
                integ = lim
            elif integ < -lim:
                integ = -lim
        self.integ = integ
        out = g.kp * error + g.kd * (delta / dt) + g.ki * integ
        lim = g.output_limit
        if lim > 0.0:
            if out > lim:
                out = lim
            elif out < -lim:
                out = -lim
        return out

    def _output(self, error: float, deriv: float) -> float:
        g = self.gains
        self.integ += error * self.dt
        if g.i_limit > 0.0:
            if self.integ > g.i_limit:
                self.integ = g.i_limit
            elif self.integ < -g.i_limit:
                self.integ = -g.i_limit
        out = g.kp * error + g.kd * deriv + g.ki * self.integ
        if g.output_limit > 0.0:
            if out > g.output_limit:
                out = g.output_limit
            elif out < -g.output_limit:
                out = -g.output_limit
        return out


def _wrap_deg(a: float) -> float:
    """a wrapped into [-180, 180] in constant time (a loop never ends for |a| ~ 1e30)."""
    if -180.0 <= a <= 180.0:  # the IEEE remainder of these is a itself
        return a
    return math.remainder(a, 360.0) if math.isfinite(a) else 0.0


def _sat_int16(v: float) -> float:
    """``saturateSignedInt16``: clip to ±32767 and truncate towards zero."""
    if v > INT16_MAX:
        return float(INT16_MAX)
    if v < -INT16_MAX:
        return float(-INT16_MAX)
    return float(int(v))


Motors = tuple[float, float, float, float]


def power_distribution(
    thrust: float, roll_cmd: float, pitch_cmd_rh: float, yaw_cmd_rh: float
) -> Motors:
    """Legacy quadrotor mixing to uncapped motor commands (M1..M4), as integers.

    ``roll_cmd``, ``pitch_cmd_rh``, ``yaw_cmd_rh`` are the rate-PID outputs in
    right-handed sense; the firmware's legacy pitch (nose up positive) is
    ``-pitch_cmd_rh`` and its yaw command is negated before mixing. The halves of roll
    and pitch are truncated to int16 and each sum to int32, as in the firmware.
    """
    r = float(int(roll_cmd / 2.0))
    p = float(int(-pitch_cmd_rh / 2.0))
    y = -yaw_cmd_rh
    return (
        float(int(thrust - r + p + y)),
        float(int(thrust - r - p - y)),
        float(int(thrust + r - p + y)),
        float(int(thrust + r + p - y)),
    )


def power_distribution_cap(m: Motors) -> Motors:
    """``powerDistributionCap``: keep the differences, lower all by the excess over 65535,
    clip at 0 (no idle thrust)."""
    m1, m2, m3, m4 = m
    top = max(m1, m2, m3, m4)
    excess = top - PWM_MAX if top > PWM_MAX else 0.0
    m1 -= excess
    m2 -= excess
    m3 -= excess
    m4 -= excess
    return (
        0.0 if m1 < 0.0 else m1,
        0.0 if m2 < 0.0 else m2,
        0.0 if m3 < 0.0 else m3,
        0.0 if m4 < 0.0 else m4,
    )


class MotorStage:
    """The firmware between the mixer and the motors: battery compensation, then the cap.

    With ``fit`` (a :class:`~groundstation.core.constants.PropellerFit`, the firmware
    build's propellers) each command ``c`` becomes ``65535 f⁻¹(c/65535 · f_max) / V``
    (:func:`~groundstation.core.thrust_map.compensated_ratio`), ``V`` the low-passed
    battery voltage ``V ← V + b (V_bat - V)`` per 1 kHz step from 4.2 V; ``fit=None`` is the
    uncompensated firmware (the command is the PWM ratio). Ratios are truncated to
    integers as the firmware's int32 motor list does.
    """

    __slots__ = ("fit", "supply_v", "_numerators")

    _CACHE_LIMIT = 1 << 16  # distinct motor commands kept (they are integers)

    def __init__(self, fit: PropellerFit | None) -> None:
        self.fit = fit
        self.supply_v = FIRMWARE_VBAT_FILTER_START
        # command -> compensated_numerator(fit, command): the root-finding of f⁻¹ is the
        # costliest part of a 500 Hz tick and the mixer's commands are integers that repeat.
        self._numerators: dict[float, float] = {}

    def filter_voltage(self, vbat: float) -> None:
        """One 1 kHz step of the firmware's battery-voltage low-pass."""
        self.supply_v += FIRMWARE_VBAT_FILTER_GAIN * (vbat - self.supply_v)

    def ratios(self, mix: Motors) -> Motors:
        """PWM ratios (M1..M4) for the uncapped mixer output ``mix``."""
        fit = self.fit
        if fit is None:
            return power_distribution_cap(mix)
        v = self.supply_v
        if v < FIRMWARE_COMPENSATION_MIN_VBAT:
            return power_distribution_cap((0.0, 0.0, 0.0, 0.0))
        cache = self._numerators
        comp = [0.0, 0.0, 0.0, 0.0]
        for i in range(4):
            c = mix[i]
            if c <= 0.0:
                continue
            num = cache.get(c)
            if num is None:
                if len(cache) >= self._CACHE_LIMIT:
                    cache.clear()
                num = cache[c] = compensated_numerator(fit, c)
            comp[i] = float(int(num / v))
        return power_distribution_cap(comp)  # type: ignore[arg-type]


class OnboardController:
    """The firmware's PID cascade: position (100 Hz) -> attitude -> rate (500 Hz) -> mixer.

    Call :meth:`attitude_step` at 500 Hz and :meth:`position_step` at 100 Hz with
    the *estimated* state, as the firmware does.
    """

    def __init__(self, gains: FirmwareGains | None = None) -> None:
        self.gains = gains or FirmwareGains()
        g = self.gains
        dt_a = 1.0 / ATTITUDE_RATE_HZ
        dt_p = 1.0 / POSITION_RATE_HZ
        self.pid_roll = Pid(g.roll, dt_a)
        self.pid_pitch = Pid(g.pitch, dt_a)
        self.pid_yaw = Pid(g.yaw, dt_a)
        self.pid_roll_rate = Pid(g.roll_rate, dt_a)
        self.pid_pitch_rate = Pid(g.pitch_rate, dt_a)
        self.pid_yaw_rate = Pid(g.yaw_rate, dt_a)
        self.pid_x = Pid(g.pos_x, dt_p)
        self.pid_y = Pid(g.pos_y, dt_p)
        self.pid_z = Pid(g.pos_z, dt_p)
        self.pid_vx = Pid(g.vel_x, dt_p)
        self.pid_vy = Pid(g.vel_y, dt_p)
        self.pid_vz = Pid(g.vel_z, dt_p)
        self.setpoint: Setpoint = Setpoint(kind=SetpointKind.NONE)
        self.desired_roll_deg = 0.0
        self.desired_pitch_deg = 0.0
        self.desired_yaw_deg = 0.0
        self.actuator_thrust = 0.0  # [PWM]
        self.motor_command: Motors = (0.0, 0.0, 0.0, 0.0)
        """Uncapped mixer output (before battery compensation)."""
        self.rate_desired_deg = (0.0, 0.0, 0.0)  # attitude PIDs' output [deg/s], right-handed
        self.rate_command = (0.0, 0.0, 0.0)  # rate PIDs' output (int16), right-handed

    # -- setpoints ---------------------------------------------------------
    def set_setpoint(self, sp: Setpoint, yaw_deg_now: float) -> None:
        """Install a new setpoint; a change of mode resets all PIDs (controllerPid)."""
        if sp.kind != self.setpoint.kind:
            self._reset_all(yaw_deg_now)
        self.setpoint = sp

    def _reset_all(self, yaw_deg_now: float, roll_deg: float = 0.0, pitch_deg: float = 0.0) -> None:
        """``controllerPidReinitialize``: attitude PIDs from the attitude, the rest from 0."""
        for pid in (
            self.pid_roll_rate,
            self.pid_pitch_rate,
            self.pid_yaw_rate,
            self.pid_x,
            self.pid_y,
            self.pid_z,
            self.pid_vx,
            self.pid_vy,
            self.pid_vz,
        ):
            pid.reset()
        self.pid_roll.reset(roll_deg)
        self.pid_pitch.reset(pitch_deg)
        self.pid_yaw.reset(yaw_deg_now)
        self.desired_yaw_deg = yaw_deg_now

    # -- 100 Hz ------------------------------------------------------------
    def position_step(
        self,
        position: tuple[float, float, float],
        velocity: tuple[float, float, float],
        yaw_rad: float,
    ) -> None:
        """Position/velocity PIDs for the modes that hold z or x/y on board."""
        sp = self.setpoint
        kind = sp.kind
        if kind in (SetpointKind.NONE, SetpointKind.STOP, SetpointKind.RPYT, SetpointKind.RATE):
            return
        cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
        px, py, pz = position
        vx, vy, vz = velocity
        # Velocity setpoint in the body-yaw frame.
        if kind is SetpointKind.POSITION or kind is SetpointKind.FULL_STATE:
            ex = (sp.x - px) * cy + (sp.y - py) * sy
            ey = -(sp.x - px) * sy + (sp.y - py) * cy
            vsx = self.pid_x.update(ex)
            vsy = self.pid_y.update(ey)
        elif kind is SetpointKind.HOVER:
            vsx, vsy = sp.vx, sp.vy
        elif kind is SetpointKind.VELOCITY:
            vsx = sp.vx * cy + sp.vy * sy
            vsy = -sp.vx * sy + sp.vy * cy
        else:
            vsx = vsy = 0.0
        if kind is SetpointKind.VELOCITY or kind is SetpointKind.ALT_HOLD:
            vsz = sp.vz
        else:
            vsz = self.pid_z.update(sp.z - pz)
        if kind is not SetpointKind.ZDISTANCE and kind is not SetpointKind.ALT_HOLD:
            bvx = vx * cy + vy * sy
            bvy = -vx * sy + vy * cy
            # firmware: legacy pitch = -PID(vx) (i.e. right-handed pitch = +PID), roll = -PID(vy)
            pitch = self.pid_vx.update(vsx - bvx)
            roll = -self.pid_vy.update(vsy - bvy)
            self.desired_pitch_deg = max(-RP_LIMIT_DEG / 1.1, min(RP_LIMIT_DEG / 1.1, pitch))
            self.desired_roll_deg = max(-RP_LIMIT_DEG / 1.1, min(RP_LIMIT_DEG / 1.1, roll))
        thrust = self.pid_vz.update(vsz - vz) * THRUST_SCALE + self.gains.thrust_base
        if thrust < self.gains.thrust_min:
            thrust = self.gains.thrust_min
        self.actuator_thrust = min(float(PWM_MAX), thrust)

    # -- 500 Hz ------------------------------------------------------------
    def attitude_step(
        self,
        attitude_rad: tuple[float, float, float],
        gyro_rad_s: tuple[float, float, float],
    ) -> Motors:
        """Attitude and rate PIDs and the mixer; returns the uncapped motor commands (M1..M4)
        that :class:`MotorStage` turns into PWM ratios."""
        sp = self.setpoint
        kind = sp.kind
        deg = _DEG
        roll = attitude_rad[0] * deg
        pitch = attitude_rad[1] * deg
        yaw = attitude_rad[2] * deg
        if kind is SetpointKind.NONE or kind is SetpointKind.STOP:
            self._reset_all(yaw, roll, pitch)
            self.actuator_thrust = 0.0
            self.motor_command = _OFF
            return _OFF
        if kind is SetpointKind.POSITION or kind is SetpointKind.FULL_STATE:
            self.desired_yaw_deg = sp.yaw * deg
        else:
            self.desired_yaw_deg = _wrap_deg(self.desired_yaw_deg + sp.yaw_rate * deg * _DT_ATT)
        if (
            kind is SetpointKind.RPYT
            or kind is SetpointKind.ZDISTANCE
            or kind is SetpointKind.ALT_HOLD
        ):
            self.desired_roll_deg = sp.roll * deg
            self.desired_pitch_deg = sp.pitch * deg
        if kind is SetpointKind.RPYT or kind is SetpointKind.RATE:
            self.actuator_thrust = sp.thrust_pwm
        if self.actuator_thrust <= 0.0:
            self._reset_all(yaw, roll, pitch)
            self.motor_command = _OFF
            return _OFF
        rate_roll_des = self.pid_roll.update_measured(self.desired_roll_deg, roll)
        rate_pitch_des = self.pid_pitch.update_measured(self.desired_pitch_deg, pitch)
        rate_yaw_des = self.pid_yaw.update_measured(self.desired_yaw_deg, yaw, wrap_deg=True)
        if kind is SetpointKind.RATE:  # roll and pitch in velocity mode: rates given
            rate_roll_des, rate_pitch_des = sp.roll_rate * deg, sp.pitch_rate * deg
        self.rate_desired_deg = (rate_roll_des, rate_pitch_des, rate_yaw_des)
        gx, gy, gz = gyro_rad_s[0] * deg, gyro_rad_s[1] * deg, gyro_rad_s[2] * deg
        u_roll = _sat_int16(self.pid_roll_rate.update_measured(rate_roll_des, gx))
        u_pitch = _sat_int16(self.pid_pitch_rate.update_measured(rate_pitch_des, gy))
        u_yaw = _sat_int16(self.pid_yaw_rate.update_measured(rate_yaw_des, gz))
        self.rate_command = (u_roll, u_pitch, u_yaw)
        self.motor_command = power_distribution(self.actuator_thrust, u_roll, u_pitch, u_yaw)
        return self.motor_command
