"""3D Crazyflie plant: rigid body, X motors, firmware-like on-board PIDs.

See docs/plants.md#3d-crazyflie-plant.

Rigid body (world frame right-handed, z up; body frame x forward, y left):

    m p̈ = R (0, 0, Σ f_i) - m g e_z - k_d ⊙ (ṗ - w(t))
    J ω̇ = τ - ω × J ω,        q̇ = ½ q ⊗ (ω, 0)

Motors (X layout, M1 front right, M2 back right, M3 back left, M4 front left;
M1, M3 counter-clockwise), each at ``(±d, ±d)`` with ``d = arm/√2``:

    τ_x = d (-f1 - f2 + f3 + f4),  τ_y = d (-f1 + f2 + f3 - f4),
    τ_z = k_τ (-f1 + f2 - f3 + f4)

Per-motor thrust from the motor voltage, with a first-order motor lag:

    f*(u) = s_f · f(u/65535 · V_bat)   (0 if u = 0),   ḟ_i = (f*(u_i) - f_i) / τ_m,

``u`` the PWM ratio the firmware drives (after its battery compensation,
:class:`~groundstation.sim.onboard.MotorStage`), ``V_bat`` the battery voltage under load,
``f`` the firmware's fit of the vehicle's propellers (groundstation.core.thrust_map) and
``s_f`` a plant mismatch (``thrust_scale``). The constant set ``"paper"`` instead uses
Förster 2015's PWM curve ``f(u) = 2.130295e-11 u² + 1.032633e-6 u + 5.484560e-4`` [N]
with no voltage dependence (the plant before the firmware's motors were modelled).

Wind ``w(t)`` (horizontal, world; 0 unless ``gust_peak > 0``): from ``t = gust_period`` on,
one "1 − cosine" gust per ``gust_period`` seconds, ``w = ½ A (1 − cos 2π τ/D) (cos ψ_n,
sin ψ_n, 0)`` for ``0 ≤ τ < D`` (``A = gust_peak``, ``D = gust_duration``, ``τ`` the time
into the n-th gust, ``ψ_n`` uniform, seeded), 0 between gusts; it acts through the drag.

Floor: the body cannot go below z = 0; while the thrust cannot lift it, it stands on
its feet, tips about them when the motors' torque exceeds what the feet carry
(:meth:`Quadrotor._rock_on_feet`) and slides when the thrust's horizontal part exceeds
the feet's friction (:meth:`Quadrotor._slide`); hitting the floor faster than
``crash_speed`` from the air sets ``crashed`` (motors then stay off).

Integration: semi-implicit Euler at 1 kHz (the on-board attitude loops run
every second physics step, 500 Hz; the position loops every tenth, 100 Hz).
The on-board loops see a Lighthouse-like estimate: true state plus mm-level
white jitter and a cm-level slowly varying bias (first-order Gauss–Markov),
seeded, plus a constant ``position_bias`` (a mis-surveyed base station, a wrong origin);
the attitude and body rates they see are the true ones (a Crazyflie's
IMU-based attitude is far better than its position). Scalars are plain floats, the
constants of a parameter set are computed once when it is set (``Quadrotor.params``), for
speed (benchmarks/results/mock_link.md).
"""

from __future__ import annotations

import logging
import math
import random
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from groundstation.core.constants import (
    ARM_LENGTH,
    CRAZYFLIE_MASS,
    CRAZYFLOW_DRAG,
    CRAZYFLOW_INERTIA,
    CRAZYFLOW_MASS,
    CRAZYFLOW_MOTOR_TAU,
    FIRMWARE_ARM_LENGTH,
    FORSTER_INERTIA,
    FORSTER_THRUST_CURVE,
    GRAVITY,
    LANDRY_INERTIA,
    LIGHTHOUSE_DECK_MASS,
    PROPELLERS,
    VBAT_NOMINAL,
)
from groundstation.core.rotations import euler_from_quaternion as quaternion_to_rpy
from groundstation.core.rotations import quaternion_from_euler as rpy_to_quaternion
from groundstation.core.thrust_map import thrust_from_voltage
from groundstation.sim.onboard import (
    ATTITUDE_RATE_HZ,
    POSITION_RATE_HZ,
    FirmwareGains,
    MotorStage,
    OnboardController,
    Setpoint,
    SetpointKind,
)

logger = logging.getLogger(__name__)

PHYSICS_HZ = 1000
_ATT_EVERY = PHYSICS_HZ // ATTITUDE_RATE_HZ  # 2
_POS_EVERY = PHYSICS_HZ // POSITION_RATE_HZ  # 10
_H = 1.0 / PHYSICS_HZ  # [s] physics step
_POS_H = 1.0 / POSITION_RATE_HZ  # [s] position-loop step
_MOTORS_OFF = (0.0, 0.0, 0.0, 0.0)

FORSTER_PWM = "forster-pwm"
"""``QuadrotorParams.propellers`` value for Förster 2015's PWM curve (no voltage)."""


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical constants of the simulated Crazyflie 2.x and its firmware build (SI).

    The defaults are the stock Crazyflie 2.1+ with a Lighthouse deck (constant set
    ``"stock"``, docs/plants.md lists each source); :func:`constant_set` gives the others.
    """

    mass: float = CRAZYFLIE_MASS + LIGHTHOUSE_DECK_MASS  # [kg] body + Lighthouse deck
    inertia: tuple[float, float, float] = FORSTER_INERTIA  # [kg·m²] diagonal
    arm: float = FIRMWARE_ARM_LENGTH  # [m] centre to motor
    propellers: str = "2.1+"
    """The vehicle's propellers: a key of ``PROPELLERS`` (its thrust fit and yaw torque)
    or ``"forster-pwm"``."""
    thrust_scale: float = 1.0  # s_f: true thrust / the fit's (plant mismatch)
    torque_per_thrust: float | None = None
    """k_τ [N·m/N]; ``None``: the propellers' firmware ``THRUST2TORQUE``."""
    motor_tau: float = CRAZYFLOW_MOTOR_TAU["2.1+"]  # [s] first-order thrust lag
    drag: tuple[float, float, float] = CRAZYFLOW_DRAG["2.1+"]  # k_d [N·s/m] linear drag
    compensation: bool = True  # the firmware compensates for the battery voltage
    firmware_propellers: str | None = None
    """Propellers the firmware was built for (its compensation fit); ``None``: the vehicle's."""
    supply_voltage: float = VBAT_NOMINAL  # [V] battery voltage when nothing drives it
    gravity: float = GRAVITY  # [m/s²]
    floor_friction: float = 0.5  # μ, Coulomb friction of the feet on the floor (ours)
    crash_speed: float = 1.5  # [m/s] impact that counts as a crash (a drop from 11 cm; ours)
    jitter_std: float = 0.001  # [m] Lighthouse white position jitter
    bias_std: float = 0.01  # [m] stationary std of the slowly varying bias
    bias_tau: float = 5.0  # [s] correlation time of the bias
    velocity_jitter_std: float = 0.005  # [m/s] estimated velocity noise
    position_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m, world] constant
    gust_peak: float = 0.0  # [m/s] A, peak horizontal wind speed of a gust (0: no wind)
    gust_period: float = 4.0  # [s] one gust per period, the first at t = gust_period
    gust_duration: float = 2.0  # [s] D, length of one gust (≤ gust_period)

    def __post_init__(self) -> None:
        if self.propellers != FORSTER_PWM and self.propellers not in PROPELLERS:
            raise ValueError(f"unknown propellers {self.propellers!r}")
        if not 0.0 < self.gust_duration <= self.gust_period:
            raise ValueError("gust_duration must be in (0, gust_period]")

    @property
    def yaw_torque_per_thrust(self) -> float:
        """k_τ [N·m/N] in use."""
        if self.torque_per_thrust is not None:
            return self.torque_per_thrust
        if self.propellers == FORSTER_PWM:
            return PROPELLERS["legacy"].thrust2torque
        return PROPELLERS[self.propellers].thrust2torque

    def motor_stage(self) -> MotorStage:
        """The firmware's compensation and cap for this build."""
        if not self.compensation:
            return MotorStage(None)
        name = self.firmware_propellers or self.propellers
        return MotorStage(PROPELLERS["2.1+" if name == FORSTER_PWM else name])

    def motor_thrust(self, pwm: float, vbat: float | None = None) -> float:
        """Steady-state thrust of one motor [N] at PWM ratio ``pwm`` and battery ``vbat`` [V]
        (default ``supply_voltage``); 0 when stopped."""
        if pwm <= 0.0:
            return 0.0
        if self.propellers == FORSTER_PWM:
            a, b, c = FORSTER_THRUST_CURVE
            f = a * pwm * pwm + b * pwm + c
        else:
            v = self.supply_voltage if vbat is None else vbat
            f = thrust_from_voltage(PROPELLERS[self.propellers], pwm / 65535.0 * v)
        return self.thrust_scale * f

    def hover_thrust(self) -> float:
        """[N] per motor that carries the weight: m g / 4."""
        return self.mass * self.gravity / 4.0


def constant_set(name: str) -> QuadrotorParams:
    """The plant constants called ``name`` (docs/plants.md#constant-sets):

    - ``stock``: the defaults (firmware 2.1+ fit, arm and THRUST2TORQUE; Förster's inertia;
      crazyflow's cf2x_P250 motor lag and drag; 32 g);
    - ``crazyflow``: crazyflow's cf2x_P250 throughout (mass, inertia, lag, drag) with the
      firmware's 2.1+ fit;
    - ``legacy``: crazyflow's cf2x_L250 with the firmware's legacy-propeller fit;
    - ``upgrade``: crazyflow's cf2x_T350 with the thrust-upgrade-kit fit;
    - ``paper``: the plant before the firmware's motors were modelled (Landry's inertia,
      the 0.0397 m arm, Förster's PWM curve, k_τ 0.005964552, 20 ms lag, no compensation).
    """
    if name == "stock":
        return QuadrotorParams()
    if name == "crazyflow":
        return QuadrotorParams(mass=CRAZYFLOW_MASS["2.1+"], inertia=CRAZYFLOW_INERTIA)
    if name in ("legacy", "upgrade"):
        return QuadrotorParams(
            mass=CRAZYFLOW_MASS[name],
            inertia=CRAZYFLOW_INERTIA,
            propellers=name,
            motor_tau=CRAZYFLOW_MOTOR_TAU[name],
            drag=CRAZYFLOW_DRAG[name],
        )
    if name == "paper":
        return QuadrotorParams(
            inertia=LANDRY_INERTIA,
            arm=ARM_LENGTH,
            propellers=FORSTER_PWM,
            torque_per_thrust=0.005964552,
            motor_tau=0.02,
            drag=(0.01, 0.01, 0.02),
            compensation=False,
        )
    raise ValueError(f"unknown constant set {name!r}; use one of {', '.join(CONSTANT_SETS)}")


CONSTANT_SETS = ("stock", "crazyflow", "legacy", "upgrade", "paper")
"""Names :func:`constant_set` knows."""


@dataclass(frozen=True)
class QuadrotorState:
    """True state of the plant at time ``t``."""

    t: float  # [s] since boot
    position: NDArray[np.float64]  # (3,) [m, world]
    velocity: NDArray[np.float64]  # (3,) [m/s, world]
    quaternion: NDArray[np.float64]  # (4,) x, y, z, w body → world
    angular_velocity: NDArray[np.float64]  # (3,) [rad/s, body]
    rpy: NDArray[np.float64]  # (3,) roll, pitch, yaw [rad], right-handed ZYX
    motor_pwm: NDArray[np.float64]  # (4,) commanded PWM M1..M4
    motor_thrust: NDArray[np.float64]  # (4,) actual thrust [N] M1..M4
    on_ground: bool
    crashed: bool


@dataclass(frozen=True)
class PoseEstimate:
    """What the on-board estimator reports (Lighthouse-like noise)."""

    t: float  # [s]
    position: NDArray[np.float64]  # (3,) [m, world]
    velocity: NDArray[np.float64]  # (3,) [m/s, world]
    quaternion: NDArray[np.float64]  # (4,) x, y, z, w
    rpy: NDArray[np.float64]  # (3,) [rad], right-handed


class Quadrotor:
    """The simulated Crazyflie's body and on-board controllers.

    ``Quadrotor(params, seed)`` (``position`` [m] and ``yaw`` [rad] at start,
    ``noise=False`` for a noise-free estimate, ``motor_thrust`` [N] per motor
    at start, e.g. ``params.hover_thrust()`` to start in hover);
    command it with :meth:`set_rpyt`, :meth:`set_zdistance`, :meth:`set_position`,
    :meth:`set_hover` or :meth:`stop`; :meth:`advance` steps physics at 1 kHz and the on-board loops
    at 500/100 Hz; read :attr:`state` (truth) and :attr:`estimate`.
    """

    def __init__(
        self,
        params: QuadrotorParams | None = None,
        seed: int = 0,
        *,
        position: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
        gains: FirmwareGains | None = None,
        noise: bool = True,
        motor_thrust: float = 0.0,
    ) -> None:
        self.params = params or QuadrotorParams()  # also caches its constants
        self.controller = OnboardController(gains)
        self._rng = random.Random(seed)
        self._seed = seed
        self._gust = (-1, 0.0)  # (n, ψ_n) of the last gust drawn
        self._noise = noise
        self._step = 0
        self.t = 0.0
        self._p = list(map(float, position))
        self._v = [0.0, 0.0, 0.0]
        self._q = list(rpy_to_quaternion(0.0, 0.0, yaw))
        self._w = [0.0, 0.0, 0.0]
        self._f = [float(motor_thrust)] * 4  # [N] per motor, e.g. already spinning at hover
        self._pwm = (0.0, 0.0, 0.0, 0.0)
        self._target = [0.0, 0.0, 0.0, 0.0]  # [N] steady thrust of the current PWMs
        self.motors = self.params.motor_stage()
        self.vbat = self.params.supply_voltage
        """[V] battery voltage under load (a battery model sets it; the motors see it)."""
        self.motors.supply_v = self.vbat  # booted long ago: the firmware's filter has settled
        self.on_ground = self._p[2] <= 0.0
        self.crashed = False
        self.last_impact_speed = 0.0  # [m/s] speed of the last touchdown
        self.motors_enabled = True
        self._bias = [0.0, 0.0, 0.0]
        self._bias_rate = [0.0, 0.0, 0.0]
        self._reset_offset = [0.0, 0.0, 0.0]  # [m] estimator re-converging after a reset
        self._reset_tau = 0.3  # [s]
        self._est_p = list(self._p)
        self._est_v = [0.0, 0.0, 0.0]
        self._update_estimate(0.0)

    @property
    def params(self) -> QuadrotorParams:
        """The plant's constants (assignable: a new set takes effect at the next step)."""
        return self._params

    @params.setter
    def params(self, params: QuadrotorParams) -> None:
        self._params = params
        # the per-step constants, computed as the step used to compute them every time
        self._alpha = (1.0 / PHYSICS_HZ) / params.motor_tau
        self._d = params.arm / math.sqrt(2.0)
        self._k_tau = params.yaw_torque_per_thrust
        if params.propellers == FORSTER_PWM:
            self._thrust_poly = None
        else:
            self._thrust_poly = PROPELLERS[params.propellers].vmotor2thrust

    # -- commands (SI, right-handed) ----------------------------------------
    def set_setpoint(self, setpoint: Setpoint) -> None:
        """Install any on-board setpoint (see :class:`Setpoint`)."""
        self.controller.set_setpoint(setpoint, math.degrees(self._yaw()))

    def set_rpyt(
        self, roll_rad: float, pitch_rad: float, yawrate_rad_s: float, thrust_pwm: float
    ) -> None:
        """Absolute roll/pitch [rad], yaw rate [rad/s], base motor command [0..65535]."""
        self.set_setpoint(
            Setpoint(
                SetpointKind.RPYT,
                roll=roll_rad,
                pitch=pitch_rad,
                yaw_rate=yawrate_rad_s,
                thrust_pwm=max(0.0, min(65535.0, thrust_pwm)),
            )
        )

    def set_zdistance(
        self, roll_rad: float, pitch_rad: float, yawrate_rad_s: float, z: float
    ) -> None:
        """Absolute roll/pitch [rad], yaw rate [rad/s], height [m] held on board."""
        self.set_setpoint(
            Setpoint(
                SetpointKind.ZDISTANCE, roll=roll_rad, pitch=pitch_rad, yaw_rate=yawrate_rad_s, z=z
            )
        )

    def set_position(self, x: float, y: float, z: float, yaw_rad: float) -> None:
        """Absolute position [m, world] and yaw [rad] held on board."""
        self.set_setpoint(Setpoint(SetpointKind.POSITION, x=x, y=y, z=z, yaw=yaw_rad))

    def set_hover(self, vx: float, vy: float, yawrate_rad_s: float, z: float) -> None:
        """Body-frame velocity [m/s], yaw rate [rad/s], absolute height [m]."""
        self.set_setpoint(Setpoint(SetpointKind.HOVER, vx=vx, vy=vy, yaw_rate=yawrate_rad_s, z=z))

    def stop(self) -> None:
        """Motors off."""
        self.set_setpoint(Setpoint(SetpointKind.STOP))

    # -- read-out -----------------------------------------------------------
    @property
    def setpoint(self) -> Setpoint:
        return self.controller.setpoint

    @property
    def state(self) -> QuadrotorState:
        qx, qy, qz, qw = self._q
        return QuadrotorState(
            t=self.t,
            position=np.array(self._p),
            velocity=np.array(self._v),
            quaternion=np.array(self._q),
            angular_velocity=np.array(self._w),
            rpy=np.array(quaternion_to_rpy(qx, qy, qz, qw)),
            motor_pwm=np.array(self._pwm),
            motor_thrust=np.array(self._f),
            on_ground=self.on_ground,
            crashed=self.crashed,
        )

    @property
    def estimate(self) -> PoseEstimate:
        qx, qy, qz, qw = self._q
        return PoseEstimate(
            t=self.t,
            position=np.array(self._est_p),
            velocity=np.array(self._est_v),
            quaternion=np.array(self._q),
            rpy=np.array(quaternion_to_rpy(qx, qy, qz, qw)),
        )

    @property
    def total_pwm(self) -> float:
        """Sum of the four PWM ratios driven (for the battery model)."""
        return sum(self._pwm)

    def _yaw(self) -> float:
        qx, qy, qz, qw = self._q
        return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))

    def reset_estimator(self, initial: tuple[float, float, float], tau: float = 0.3) -> None:
        """Kalman reset: the estimate restarts at ``initial`` [m] and re-converges to the
        Lighthouse position with time constant ``tau`` [s]."""
        self._reset_tau = tau
        for i in range(3):
            self._reset_offset[i] = initial[i] - (self._p[i] + self._bias[i])
        self._update_estimate(0.0)

    # -- time ---------------------------------------------------------------
    def advance(self, dt: float) -> None:
        """Advance by ``dt`` seconds (rounded to whole 1 ms physics steps)."""
        n = int(round(dt * PHYSICS_HZ))
        for _ in range(n):
            self._physics_step()

    def _update_estimate(self, h: float) -> None:
        """Lighthouse-like estimate: truth + white jitter + Gauss–Markov bias."""
        p = self.params
        noise = self._noise
        gauss = self._rng.gauss
        bias = self._bias
        if noise and h > 0.0:
            a = math.exp(-h / p.bias_tau)
            s = p.bias_std * math.sqrt(1.0 - a * a)
            for i in range(3):
                old = bias[i]
                bias[i] = a * old + s * gauss(0.0, 1.0)
                self._bias_rate[i] = (bias[i] - old) / h
        offset = self._reset_offset
        pos, vel = self._p, self._v
        est_p, est_v = self._est_p, self._est_v
        for i in range(3):
            jitter = gauss(0.0, p.jitter_std) if noise else 0.0
            vj = gauss(0.0, p.velocity_jitter_std) if noise else 0.0
            if h > 0.0 and offset[i] != 0.0:
                offset[i] *= math.exp(-h / self._reset_tau)
            est_p[i] = pos[i] + bias[i] + jitter + offset[i]
            est_v[i] = vel[i] + vj
        pb = p.position_bias
        if pb[0] or pb[1] or pb[2]:  # (skipped at 0: the estimate stays bit-identical)
            for i in range(3):
                est_p[i] += pb[i]

    def _motor_targets(self, pwm: tuple[float, float, float, float]) -> list[float]:
        """Steady thrust [N] of each motor at its PWM ratio and the present battery voltage:
        :meth:`QuadrotorParams.motor_thrust` for the four at once."""
        prm = self._params
        poly = self._thrust_poly
        scale = prm.thrust_scale
        out = [0.0, 0.0, 0.0, 0.0]
        if poly is None:
            a, b, c = FORSTER_THRUST_CURVE
            for i in range(4):
                u = pwm[i]
                if u > 0.0:
                    out[i] = scale * (a * u * u + b * u + c)
            return out
        k0, k1, k2, k3 = poly
        vbat = self.vbat
        for i in range(4):
            u = pwm[i]
            if u > 0.0:
                v = u / 65535.0 * vbat
                f = k0 + v * (k1 + v * (k2 + v * k3))
                out[i] = scale * (f if f > 0.0 else 0.0)
        return out

    def _physics_step(self) -> None:
        prm = self._params
        h = _H
        k = self._step
        qx, qy, qz, qw = self._q
        if k % _POS_EVERY == 0:
            self._update_estimate(_POS_H)
            yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            self.controller.position_step(tuple(self._est_p), tuple(self._est_v), yaw)
        motors = self.motors
        motors.filter_voltage(self.vbat)
        if k % _ATT_EVERY == 0:
            w = self._w
            mix = self.controller.attitude_step(
                quaternion_to_rpy(qx, qy, qz, qw), (w[0], w[1], w[2])
            )
            if not self.motors_enabled or self.crashed:
                pwm = _MOTORS_OFF
            else:
                pwm = motors.ratios(mix)
            self._pwm = pwm
            self._target = self._motor_targets(pwm)
        k += 1
        self._step = k
        self.t = k * h

        # motors: first-order lag towards the steady thrust of the driven voltage
        f = self._f
        alpha = self._alpha
        target = self._target
        f1 = f[0] + (target[0] - f[0]) * alpha
        f2 = f[1] + (target[1] - f[1]) * alpha
        f3 = f[2] + (target[2] - f[2]) * alpha
        f4 = f[3] + (target[3] - f[3]) * alpha
        f[0], f[1], f[2], f[3] = f1, f2, f3, f4
        total = f1 + f2 + f3 + f4
        d = self._d
        tx = d * (-f1 - f2 + f3 + f4)
        ty = d * (-f1 + f2 + f3 - f4)
        tz = self._k_tau * (-f1 + f2 - f3 + f4)

        # translational dynamics
        m = prm.mass
        bx = 2.0 * (qx * qz + qy * qw)
        by = 2.0 * (qy * qz - qx * qw)
        bz = 1.0 - 2.0 * (qx * qx + qy * qy)
        v = self._v
        vx, vy, vz = v
        kdx, kdy, kdz = prm.drag
        az = (total * bz - kdz * vz) / m - prm.gravity

        if self.on_ground and az <= 0.0:
            # on the floor: yaw kept; it may rock on its feet and slide
            self._p[2] = 0.0
            self._slide(total * bx, total * by, m * prm.gravity - total * bz, h)
            self._rock_on_feet(tx, ty, total, h)
            return
        self.on_ground = False

        if prm.gust_peak > 0.0:
            gx, gy = self.wind(self.t)
            vx += (total * bx - kdx * (vx - gx)) / m * h
            vy += (total * by - kdy * (vy - gy)) / m * h
        else:
            vx += (total * bx - kdx * vx) / m * h
            vy += (total * by - kdy * vy) / m * h
        vz += az * h
        v[0], v[1], v[2] = vx, vy, vz
        p = self._p
        p[0] += vx * h
        p[1] += vy * h
        p[2] += vz * h

        # rotational dynamics (body frame)
        jx, jy, jz = prm.inertia
        wx, wy, wz = self._w
        dwx = (tx - (wy * jz * wz - wz * jy * wy)) / jx
        dwy = (ty - (wz * jx * wx - wx * jz * wz)) / jy
        dwz = (tz - (wx * jy * wy - wy * jx * wx)) / jz
        wx += dwx * h
        wy += dwy * h
        wz += dwz * h
        self._w = [wx, wy, wz]
        # q ← q ⊗ exp(½ ω h)
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        if wn > 1e-12:
            half = 0.5 * wn * h
            s = math.sin(half) / wn
            rx, ry, rz, rw = wx * s, wy * s, wz * s, math.cos(half)
            nx = qw * rx + qx * rw + qy * rz - qz * ry
            ny = qw * ry - qx * rz + qy * rw + qz * rx
            nz = qw * rz + qx * ry - qy * rx + qz * rw
            nw = qw * rw - qx * rx - qy * ry - qz * rz
            n = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
            self._q = [nx / n, ny / n, nz / n, nw / n]

        if p[2] <= 0.0:
            self.last_impact_speed = -vz
            if -vz > prm.crash_speed:
                self.crashed = True
                logger.info("crashed into the floor at %.2f m/s", -vz)
            p[2] = 0.0
            self._v = [0.0, 0.0, 0.0]
            self._w = [0.0, 0.0, 0.0]
            self.on_ground = True
            self._level_on_floor()

    def wind(self, t: float) -> tuple[float, float]:
        """``w(t)`` [m/s, world x, y]: the gust in progress at ``t`` [s] (module docstring)."""
        prm = self.params
        n, tau = divmod(t, prm.gust_period)
        if prm.gust_peak <= 0.0 or n < 1.0 or tau >= prm.gust_duration:
            return 0.0, 0.0
        if self._gust[0] != int(n):
            # ψ_n from its own stream: the gusts do not change the noise the estimate draws
            rng = random.Random(self._seed * 1_000_003 + int(n))
            self._gust = (int(n), rng.uniform(0.0, 2.0 * math.pi))
        psi = self._gust[1]
        speed = 0.5 * prm.gust_peak * (1.0 - math.cos(2.0 * math.pi * tau / prm.gust_duration))
        return speed * math.cos(psi), speed * math.sin(psi)

    def _slide(self, fx: float, fy: float, normal: float, h: float) -> None:
        """Horizontal motion on the floor under the thrust's horizontal part ``(fx, fy)`` [N]
        and Coulomb friction ``μ N`` (``μ = floor_friction``, ``N`` = ``normal`` [N], the load
        on the feet): at rest while ``|F| ≤ μ N``; sliding, friction opposes the motion
        until it stops."""
        prm = self.params
        m = prm.mass
        limit = prm.floor_friction * max(0.0, normal)
        vx, vy = self._v[0], self._v[1]
        fx -= prm.drag[0] * vx
        fy -= prm.drag[1] * vy
        speed = math.hypot(vx, vy)
        if speed > 0.0:
            nvx = vx + (fx - limit * vx / speed) / m * h
            nvy = vy + (fy - limit * vy / speed) / m * h
            if nvx * vx + nvy * vy <= 0.0:  # friction brought it to rest
                nvx = nvy = 0.0
        else:
            f = math.hypot(fx, fy)
            if f <= limit:
                nvx = nvy = 0.0
            else:
                nvx = (fx - limit * fx / f) / m * h
                nvy = (fy - limit * fy / f) / m * h
        self._v = [nvx, nvy, 0.0]
        self._p[0] += nvx * h
        self._p[1] += nvy * h

    def _rock_on_feet(self, tx: float, ty: float, total: float, h: float) -> None:
        """Roll and pitch of a body standing on its feet (one axis at a time).

        The feet under the motors, ``d = arm/√2`` from the centre along each body axis,
        carry what the thrust does not, ``N = m g - Σf``. Level, the body stays put while
        the motors' torque is at most ``d N``; beyond, it tips about the lower feet, whose
        load pulls it back, ``J ω̇ = τ - sgn(angle) d N``, until it is level again (then at
        rest: the feet do not bounce).
        """
        prm = self.params
        support = prm.arm / math.sqrt(2.0) * max(0.0, prm.mass * prm.gravity - total)
        qx, qy, qz, qw = self._q
        roll, pitch, yaw = quaternion_to_rpy(qx, qy, qz, qw)
        wx, wy = self._w[0], self._w[1]
        roll, wx = _tip(roll, wx, tx, support, prm.inertia[0], h)
        pitch, wy = _tip(pitch, wy, ty, support, prm.inertia[1], h)
        self._w = [wx, wy, 0.0]
        self._q = list(rpy_to_quaternion(roll, pitch, yaw))

    def _level_on_floor(self) -> None:
        yaw = self._yaw()
        self._q = [0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)]


def _tip(
    angle: float, rate: float, torque: float, support: float, inertia: float, h: float
) -> tuple[float, float]:
    """One step of :meth:`Quadrotor._rock_on_feet` about one axis: (angle [rad], rate [rad/s])."""
    if angle == 0.0 and rate == 0.0:
        if abs(torque) <= support:
            return 0.0, 0.0
        net = torque - math.copysign(support, torque)
    else:
        net = torque - math.copysign(support, angle if angle != 0.0 else rate)
    rate += net / inertia * h
    new = angle + rate * h
    if angle != 0.0 and (new == 0.0 or (new > 0.0) != (angle > 0.0)):
        return 0.0, 0.0  # back on all feet
    return new, rate
