"""The supervisor (port 9) as the stock firmware has it: a state machine over conditions.

Every 40 ms (``RATE_SUPERVISOR``, 25 Hz) the supervisor evaluates its conditions (armed,
flying, tumbled, commander watchdog warning / timeout, emergency stop, crashed, preflight
and landing timeouts) and takes the first transition of its state's table whose triggers
match and whose blockers do not (:data:`TRANSITIONS`, :func:`next_state`). The state
decides what reaches the motors (:meth:`Supervisor.effective_setpoint`): nothing unless it
can fly (ready to fly, flying, landed, warning level-out); level-out replaces roll and
pitch by 0 and the yaw rate by 0 and keeps z.

A tumble (body acceleration ``acc.z`` below 0.5 g for 1 s, or below -0.2 g for 0.1 s;
free fall resets the clock) or, with ``supervisor.crashDetectGs`` > 0 (0 by default), an
acceleration norm further than that from 1 g, is the "tumbled" condition (only while
``supervisor.tmblChckEn``): in flight it leads to *crashed*, left by the crash-recovery
request once no longer tumbled. An emergency stop (9:1 ``[0x03]``, ``stabilizer.stop``,
a lapsed emergency-stop watchdog) or the 2 s commander watchdog in flight leads through
free fall to *locked*, left only by a reboot. CF2 builds arm automatically
(``CONFIG_MOTORS_REQUIRE_ARMING`` is off by default).

Physical damage is the plant's business (:class:`groundstation.sim.quadrotor.Quadrotor`
``crashed``); the supervisor sees only what its sensors show.
"""

from __future__ import annotations

import enum
import logging
import math
import random
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING

from groundstation.core.constants import GRAVITY
from groundstation.drivers.mock.crtp import PORT_SUPERVISOR, Packet
from groundstation.drivers.mock.params import F32, U8, U16
from groundstation.sim.onboard import Setpoint, SetpointKind

if TYPE_CHECKING:
    from groundstation.drivers.mock.firmware import SimulatedCrazyflie

logger = logging.getLogger(__name__)

# supervisor.info bits (supervisor.c updateLogData; cflib.crazyflie.supervisor)
BIT_CAN_ARM, BIT_ARMED, BIT_AUTO_ARMED, BIT_CAN_FLY = 0, 1, 2, 3
BIT_FLYING, BIT_TUMBLED, BIT_LOCKED, BIT_CRASHED = 4, 5, 6, 7
HL_DISABLED_BITS = 1 << 10  # the high-level planner produces no setpoints

SUPERVISOR_PERIOD_S = 0.04  # RATE_SUPERVISOR = 25 Hz
WATCHDOG_LEVEL_S = 0.5  # COMMANDER_WDT_TIMEOUT_STABILIZE
WATCHDOG_SHUTDOWN_S = 2.0  # COMMANDER_WDT_TIMEOUT_SHUTDOWN
IS_FLYING_HYSTERESIS_S = 2.0
EMERGENCY_STOP_WATCHDOG_S = 1.0
PREFLIGHT_TIMEOUT_MS = 30000
LANDING_TIMEOUT_MS = 3000
ARMING_SPINUP_TIMEOUT_MS = 2000
TILT_ACC_Z = 0.5  # [g] 60° of tilt when stationary
TILT_TIME_S = 1.0
UPSIDE_DOWN_ACC_Z = -0.2  # [g]
UPSIDE_DOWN_TIME_S = 0.1
FREE_FALL_ACC = 0.1  # [g] on every axis
AUTO_ARMING = True
ACC_NOISE_G = 0.002  # accelerometer white noise (ours)

CMD_ARM, CMD_RECOVER, CMD_ESTOP, CMD_ESTOP_WATCHDOG = 0x01, 0x02, 0x03, 0x04
CMD_GET_STATE_BITFIELD, CMD_RESPONSE = 0x0C, 0x80


class State(enum.IntEnum):
    """supervisorState_t."""

    NOT_INITIALIZED = 0
    PRE_FLIGHT_CHECKS_NOT_PASSED = 1
    PRE_FLIGHT_CHECKS_PASSED = 2
    ARMING = 3
    READY_TO_FLY = 4
    FLYING = 5
    LANDED = 6
    RESET = 7
    WARNING_LEVEL_OUT = 8
    EXCEPT_FREE_FALL = 9
    LOCKED = 10
    CRASHED = 11


class Cond(enum.IntFlag):
    """supervisorConditionBits_t."""

    NONE = 0
    ARMED = 1 << 0
    IS_FLYING = 1 << 1
    IS_TUMBLED = 1 << 2
    WDT_WARNING = 1 << 3
    WDT_TIMEOUT = 1 << 4
    EMERGENCY_STOP = 1 << 5
    CRASHED = 1 << 6
    PREFLIGHT_TIMEOUT = 1 << 7
    LANDING_TIMEOUT = 1 << 8
    DECK_FAULT = 1 << 9
    RPM_AT_ARMING_VALID = 1 << 10
    SPINUP_TIMEOUT = 1 << 11
    MOTORS_NOT_RESPONDING = 1 << 12


class Combiner(enum.Enum):
    ALL = "all"  # every trigger set and no negated trigger set
    ANY = "any"  # some trigger set or some negated trigger clear
    ALWAYS = "always"
    NEVER = "never"


@dataclass(frozen=True)
class Transition:
    """To ``new`` when the triggers match and the blockers do not."""

    new: State
    triggers: Cond = Cond.NONE
    negated_triggers: Cond = Cond.NONE
    trigger: Combiner = Combiner.ALL
    blockers: Cond = Cond.NONE
    negated_blockers: Cond = Cond.NONE
    blocker: Combiner = Combiner.NEVER


def _met(conditions: Cond, req: Cond, neg: Cond, combiner: Combiner) -> bool:
    if combiner is Combiner.ALL:
        return (~conditions & req) == 0 and (conditions & neg) == 0
    if combiner is Combiner.ANY:
        return (conditions & req) != 0 or (~conditions & neg) != 0
    return combiner is Combiner.ALWAYS


S, C, A = State, Cond, Combiner
_ESTOP = Transition(S.EXCEPT_FREE_FALL, C.EMERGENCY_STOP, trigger=A.ANY)
TRANSITIONS: dict[State, tuple[Transition, ...]] = {
    S.NOT_INITIALIZED: (Transition(S.PRE_FLIGHT_CHECKS_NOT_PASSED, trigger=A.ALWAYS),),
    S.PRE_FLIGHT_CHECKS_NOT_PASSED: (
        _ESTOP,
        Transition(
            S.PRE_FLIGHT_CHECKS_PASSED,
            trigger=A.ALWAYS,
            blockers=C.IS_TUMBLED | C.DECK_FAULT,
            blocker=A.ANY,
        ),
    ),
    S.PRE_FLIGHT_CHECKS_PASSED: (
        _ESTOP,
        Transition(S.PRE_FLIGHT_CHECKS_NOT_PASSED, C.IS_TUMBLED | C.DECK_FAULT, trigger=A.ANY),
        Transition(S.ARMING, C.ARMED, blockers=C.IS_TUMBLED, blocker=A.ANY),
    ),
    S.ARMING: (
        _ESTOP,
        Transition(
            S.PRE_FLIGHT_CHECKS_NOT_PASSED,
            C.IS_TUMBLED | C.SPINUP_TIMEOUT,
            C.ARMED,
            trigger=A.ANY,
        ),
        Transition(S.READY_TO_FLY, C.RPM_AT_ARMING_VALID),
    ),
    S.READY_TO_FLY: (
        Transition(S.EXCEPT_FREE_FALL, C.EMERGENCY_STOP | C.MOTORS_NOT_RESPONDING, trigger=A.ANY),
        Transition(
            S.PRE_FLIGHT_CHECKS_NOT_PASSED,
            C.IS_TUMBLED | C.PREFLIGHT_TIMEOUT | C.DECK_FAULT,
            C.ARMED,
            trigger=A.ANY,
        ),
        Transition(S.FLYING, C.IS_FLYING),
    ),
    S.FLYING: (
        Transition(
            S.EXCEPT_FREE_FALL,
            C.WDT_TIMEOUT | C.EMERGENCY_STOP | C.DECK_FAULT | C.MOTORS_NOT_RESPONDING,
            trigger=A.ANY,
        ),
        Transition(S.CRASHED, C.IS_TUMBLED, trigger=A.ANY),
        Transition(S.RESET, negated_triggers=C.ARMED),
        Transition(S.WARNING_LEVEL_OUT, C.WDT_WARNING),
        Transition(S.LANDED, negated_triggers=C.IS_FLYING),
    ),
    S.LANDED: (
        Transition(S.RESET, C.LANDING_TIMEOUT, C.ARMED, trigger=A.ANY),
        Transition(S.EXCEPT_FREE_FALL, C.MOTORS_NOT_RESPONDING),
        Transition(S.FLYING, C.IS_FLYING),
    ),
    S.RESET: (Transition(S.PRE_FLIGHT_CHECKS_NOT_PASSED, trigger=A.ALWAYS),),
    S.WARNING_LEVEL_OUT: (
        Transition(
            S.EXCEPT_FREE_FALL,
            C.WDT_TIMEOUT | C.IS_TUMBLED | C.EMERGENCY_STOP | C.DECK_FAULT,
            trigger=A.ANY,
        ),
        Transition(S.EXCEPT_FREE_FALL, C.MOTORS_NOT_RESPONDING),
        Transition(S.FLYING, negated_triggers=C.WDT_WARNING | C.WDT_TIMEOUT),
    ),
    S.EXCEPT_FREE_FALL: (Transition(S.LOCKED, trigger=A.ALWAYS),),
    S.LOCKED: (Transition(S.LOCKED, trigger=A.NEVER, blocker=A.ALWAYS),),
    S.CRASHED: (
        Transition(S.PRE_FLIGHT_CHECKS_NOT_PASSED, negated_triggers=C.CRASHED | C.IS_TUMBLED),
        Transition(S.LOCKED, C.EMERGENCY_STOP),
    ),
}
del S, C, A

CAN_FLY_STATES = frozenset(
    {State.READY_TO_FLY, State.FLYING, State.WARNING_LEVEL_OUT, State.LANDED}
)
FLYING_STATES = frozenset({State.FLYING, State.WARNING_LEVEL_OUT})
ARMED_STATES = CAN_FLY_STATES | {State.ARMING}


def next_state(state: State, conditions: Cond) -> State:
    """One step of the firmware's state machine (pure): the first valid transition wins."""
    for tr in TRANSITIONS[state]:
        if _met(conditions, tr.triggers, tr.negated_triggers, tr.trigger) and not _met(
            conditions, tr.blockers, tr.negated_blockers, tr.blocker
        ):
            return tr.new
    return state


class Supervisor:
    """The supervisor of one simulated Crazyflie: conditions, state, override, CRTP service.

    Fault injection (:class:`groundstation.drivers.mock.faults.Faults`): ``crashed`` boots
    in the crashed state, ``locked`` boots locked, ``lock_after_s`` raises an emergency
    stop at that simulated time, ``tumble_after_s`` makes the tumble condition true from
    that time on (the plant is not rotated: what a knocked-over vehicle's IMU reports).
    """

    def __init__(self, fw: SimulatedCrazyflie) -> None:
        self.fw = fw
        self.state = State.NOT_INITIALIZED
        self.is_arming_activated = False
        self.is_crashed = False
        self.is_tumbled = False
        self.conditions = Cond.NONE
        self.emergency_stop_requested = False
        self.estop_watchdog_t: float | None = None
        self.latest_thrust_t: float | None = None
        self.initial_tumble_t: float | None = None
        self.latest_arming_t = 0.0
        self.latest_landing_t: float | None = None
        self.arming_spinup_t: float | None = None
        self.acc = (0.0, 0.0, 1.0)  # [g] body-frame specific force, latest sample
        self.acc_norm = 1.0  # [g]
        self._acc_peak_dev = 0.0  # [g] largest | |acc| - 1 | since the last supervisor step
        self._v_prev = (0.0, 0.0, 0.0)
        self._rng = random.Random(fw.faults.seed + 104729)
        self._next_step = 0.0
        self.hl_info = lambda: HL_DISABLED_BITS
        """Bits 8-10 of ``supervisor.info`` (set by the high-level commander)."""
        add = fw.params.add
        add("supervisor", "infdmp", U8, 0)
        self.p_preflight = add(
            "supervisor", "prefltTimeout", U16, PREFLIGHT_TIMEOUT_MS, persistent=True
        )
        self.p_landed = add("supervisor", "landedTimeout", U16, LANDING_TIMEOUT_MS, persistent=True)
        self.p_tumble = add("supervisor", "tmblChckEn", U8, 1, persistent=True)
        add("supervisor", "spinupTimeout", U16, ARMING_SPINUP_TIMEOUT_MS, persistent=True)
        self.p_crash_gs = add("supervisor", "crashDetectGs", F32, 0.0, persistent=True)
        self.p_stop = add("stabilizer", "stop", U8, 0)
        self._boot()

    # -- read-out ------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.is_arming_activated

    @property
    def can_fly(self) -> bool:
        return self.state in CAN_FLY_STATES

    @property
    def locked(self) -> bool:
        return self.state is State.LOCKED

    @property
    def flying(self) -> bool:
        return self.state in FLYING_STATES

    @property
    def tumbled(self) -> bool:
        return self.is_tumbled

    def bits(self) -> int:
        """The ``supervisor.info`` bit field (supervisor.c updateLogData)."""
        bits = 0
        if self.state is State.PRE_FLIGHT_CHECKS_PASSED:
            bits |= 1 << BIT_CAN_ARM
        if self.is_arming_activated:
            bits |= 1 << BIT_ARMED
        if AUTO_ARMING:
            bits |= 1 << BIT_AUTO_ARMED
        if self.can_fly:
            bits |= 1 << BIT_CAN_FLY
        if self.flying:
            bits |= 1 << BIT_FLYING
        if self.is_tumbled:
            bits |= 1 << BIT_TUMBLED
        if self.locked:
            bits |= 1 << BIT_LOCKED
        if self.is_crashed:
            bits |= 1 << BIT_CRASHED
        return bits | self.hl_info()

    # -- time ----------------------------------------------------------------
    def _boot(self) -> None:
        """Run the state machine at rest until it settles, as during the firmware's boot."""
        faults = self.fw.faults
        if faults.locked:
            self.state = State.LOCKED
            return
        if faults.crashed:
            self.state = State.CRASHED
            self.is_crashed = True
            return
        for _ in range(len(State)):
            before = self.state
            self._update(0.0, self._conditions(0.0))
            if self.state is before:
                break

    def tick(self, t: float, h: float) -> None:
        """Housekeeping step of ``h`` seconds ending at ``t``: sensors, then the supervisor
        at 25 Hz, then the setpoint override."""
        self._sense(h)
        if t >= self._next_step - 1e-9:
            self._next_step += SUPERVISOR_PERIOD_S
            if self._next_step <= t:
                self._next_step = t + SUPERVISOR_PERIOD_S
            self._update(t, self._conditions(t))
            self._acc_peak_dev = 0.0
        self.fw.apply_setpoint()

    def _sense(self, h: float) -> None:
        """Accelerometer [g]: the body-frame specific force, from the velocity change over
        the last step (a floor impact shows as its mean over that step)."""
        quad = self.fw.quad
        v0, v1, v2 = quad._v
        if h > 0.0:
            u0, u1, u2 = self._v_prev
            ax, ay, az = (v0 - u0) / h, (v1 - u1) / h, (v2 - u2) / h
        else:
            ax = ay = az = 0.0
        self._v_prev = (v0, v1, v2)
        fx, fy, fz = ax / GRAVITY, ay / GRAVITY, az / GRAVITY + 1.0
        qx, qy, qz, qw = quad._q
        # body = Rᵀ world
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qz * qw)
        r02 = 2 * (qx * qz + qy * qw)
        r10 = 2 * (qx * qy + qz * qw)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qx * qw)
        r20 = 2 * (qx * qz - qy * qw)
        r21 = 2 * (qy * qz + qx * qw)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        n = self._rng.gauss
        self.acc = (
            r00 * fx + r10 * fy + r20 * fz + n(0.0, ACC_NOISE_G),
            r01 * fx + r11 * fy + r21 * fz + n(0.0, ACC_NOISE_G),
            r02 * fx + r12 * fy + r22 * fz + n(0.0, ACC_NOISE_G),
        )
        a0, a1, a2 = self.acc
        self.acc_norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        self._acc_peak_dev = max(self._acc_peak_dev, abs(self.acc_norm - 1.0))

    def _tumble_check(self, t: float) -> bool:
        faults = self.fw.faults
        if t >= faults.tumble_after_s:
            return True
        gs = self.p_crash_gs.value
        if gs > 0.0 and self._acc_peak_dev > gs:
            logger.info("supervisor: crash detected at %.2f g (max %.2f)", self._acc_peak_dev, gs)
            return True
        ax, ay, az = self.acc
        if abs(ax) < FREE_FALL_ACC and abs(ay) < FREE_FALL_ACC and abs(az) < FREE_FALL_ACC:
            self.initial_tumble_t = None  # falling is fine
        if az < TILT_ACC_Z:
            if self.initial_tumble_t is None:
                self.initial_tumble_t = t
            tilted_for = t - self.initial_tumble_t
            if az < UPSIDE_DOWN_ACC_Z and tilted_for > UPSIDE_DOWN_TIME_S:
                return True
            return tilted_for > TILT_TIME_S
        self.initial_tumble_t = None
        return False

    def _flying_check(self, t: float) -> bool:
        if max(self.fw.quad._pwm) > 0.0:  # idle thrust is 0 without required arming
            self.latest_thrust_t = t
        return (
            self.latest_thrust_t is not None and t - self.latest_thrust_t < IS_FLYING_HYSTERESIS_S
        )

    def _conditions(self, t: float) -> Cond:
        c = Cond.RPM_AT_ARMING_VALID  # brushed motors: no RPM check
        if self.is_arming_activated:
            c |= Cond.ARMED
        if self._flying_check(t):
            c |= Cond.IS_FLYING
        if self._tumble_check(t) and self.p_tumble.value:
            c |= Cond.IS_TUMBLED
        last = self.fw.commander.last_setpoint_t
        age = t - (last if last is not None else 0.0)
        if age > WATCHDOG_LEVEL_S:
            c |= Cond.WDT_WARNING
        if age > WATCHDOG_SHUTDOWN_S:
            c |= Cond.WDT_TIMEOUT
        if (
            self.estop_watchdog_t is not None
            and t >= self.estop_watchdog_t + EMERGENCY_STOP_WATCHDOG_S
        ):
            c |= Cond.EMERGENCY_STOP
        if self.emergency_stop_requested or self.p_stop.value:
            c |= Cond.EMERGENCY_STOP
        if t >= self.fw.faults.lock_after_s:
            c |= Cond.EMERGENCY_STOP
        if self.is_crashed:
            c |= Cond.CRASHED
        if (
            self.state is State.READY_TO_FLY
            and t - self.latest_arming_t > self.p_preflight.value / 1000
        ):
            c |= Cond.PREFLIGHT_TIMEOUT
        if (
            self.latest_landing_t is not None
            and t - self.latest_landing_t > self.p_landed.value / 1000
        ):
            c |= Cond.LANDING_TIMEOUT
        return c

    def _update(self, t: float, conditions: Cond) -> None:
        new = next_state(self.state, conditions)
        if new is not self.state:
            previous, self.state = self.state, new
            logger.info("supervisor: %s -> %s", previous.name, new.name)
            self._after_transition(t)
        self.conditions = conditions
        self.is_tumbled = bool(conditions & Cond.IS_TUMBLED)

    def _after_transition(self, t: float) -> None:
        """postTransitionActions: timers, crash flag, disarm outside the armed states, auto-arm."""
        new = self.state
        self.arming_spinup_t = t if new is State.ARMING else None
        if new is State.READY_TO_FLY:
            self.latest_arming_t = t
        if new is State.LANDED:
            self.latest_landing_t = t
        if new is State.LOCKED:
            self.fw.console("SUP: Locked, reboot required\n")
        if new is State.CRASHED:
            self.fw.console("SUP: Crashed, recovery required\n")
            self.is_crashed = True
        if new is State.EXCEPT_FREE_FALL:
            self.fw.console("SUP: free falling!\n")
        if new not in ARMED_STATES:
            self.is_arming_activated = False
        if AUTO_ARMING and new is State.PRE_FLIGHT_CHECKS_PASSED:
            self.is_arming_activated = True

    # -- what reaches the motors --------------------------------------------------
    def effective_setpoint(self, commanded: Setpoint) -> Setpoint:
        """supervisorOverrideSetpoint: the commanded setpoint as the controller gets it."""
        if self.state is State.WARNING_LEVEL_OUT:
            if commanded.kind is SetpointKind.RPYT:
                return Setpoint(SetpointKind.RPYT, thrust_pwm=commanded.thrust_pwm)
            if commanded.kind in (SetpointKind.NONE, SetpointKind.STOP):
                return commanded
            if commanded.kind is SetpointKind.VELOCITY:
                # z velocity mode kept in the firmware; here: hold the current height
                z = float(self.fw.quad.estimate.position[2])
                return Setpoint(SetpointKind.ZDISTANCE, z=z)
            return Setpoint(SetpointKind.ZDISTANCE, z=commanded.z)
        if self.can_fly:
            return commanded
        return Setpoint(SetpointKind.NONE)

    # -- CRTP --------------------------------------------------------------------
    def request_arming(self, do_arm: bool) -> bool:
        if do_arm == self.is_arming_activated:
            return True
        if do_arm and self.state is not State.PRE_FLIGHT_CHECKS_PASSED:
            return False
        self.is_arming_activated = do_arm
        return True

    def request_crash_recovery(self) -> bool:
        if not self.is_crashed:
            return True
        if not self.is_tumbled:
            self.is_crashed = False
            return True
        return False

    def handle(self, channel: int, data: bytes) -> list[Packet]:
        if not data:
            return []
        cmd = data[0]
        if channel == 0:
            bits = self.bits()
            if cmd == CMD_GET_STATE_BITFIELD:
                return [(PORT_SUPERVISOR, 0, struct.pack("<BH", CMD_RESPONSE | cmd, bits))]
            if 0x01 <= cmd <= 0x0B:  # one bit each, CMD_CAN_BE_ARMED .. CMD_HL_CONTROL_DISABLED
                return [(PORT_SUPERVISOR, 0, bytes([CMD_RESPONSE | cmd, (bits >> (cmd - 1)) & 1]))]
            return []
        if channel != 1:
            return []
        if cmd == CMD_ESTOP:
            self.emergency_stop_requested = True
        elif cmd == CMD_ESTOP_WATCHDOG:
            self.estop_watchdog_t = self.fw.t
        elif cmd == CMD_ARM:
            ok = self.request_arming(bool(data[1]) if len(data) > 1 else False)
            return [(PORT_SUPERVISOR, 1, bytes([CMD_RESPONSE | cmd, int(ok), int(self.armed)]))]
        elif cmd == CMD_RECOVER:
            ok = self.request_crash_recovery()
            return [
                (PORT_SUPERVISOR, 1, bytes([CMD_RESPONSE | cmd, int(ok), int(not self.is_crashed)]))
            ]
        return []
