"""The high-level commander (CRTP port 8) of the emulated firmware.

Decodes the commands of ``crtp_commander_high_level.c``
(docs/firmware.md#high-level-commander) and flies them with the firmware's planner
(:mod:`groundstation.sim.planner`): every 10 ms of simulated time (``RATE_HL_COMMANDER``,
100 Hz) the planner's current goal becomes a position setpoint (x, y, z, yaw absolute) of
the on-board position controller.

Priority as in ``commander.c`` (:class:`~groundstation.drivers.mock.commander.Commander`):
a low-level setpoint (ports 3 and 7) takes over and stops the planner;
``send_notify_setpoint_stop`` (7:1) hands control back. Every tick the high-level
commander submits a setpoint at its priority, which counts while nothing outranks it: the
goal while flying or landing, the null setpoint (motors off) while idle, nothing while
disabled. Commands are refused with EBUSY while the supervisor does not allow flight,
which also stops the planner.
"""

from __future__ import annotations

import logging
import math
import struct
from typing import TYPE_CHECKING

from groundstation.core.rotations import yaw_from_quaternion
from groundstation.drivers.mock.commander import PRIORITY_HIGHLEVEL
from groundstation.drivers.mock.crtp import ENOEXEC, PORT_HIGH_LEVEL, Packet
from groundstation.drivers.mock.params import F32, U8
from groundstation.sim.onboard import Setpoint, SetpointKind
from groundstation.sim.planner import (
    POLY4D_BYTES,
    ZERO3,
    CompressedTrajectory,
    PiecewiseTrajectory,
    Planner,
    PlanState,
    Poly4D,
    TrajEval,
)

if TYPE_CHECKING:
    from groundstation.drivers.mock.firmware import SimulatedCrazyflie

logger = logging.getLogger(__name__)

EBUSY = 16
NUM_TRAJECTORY_DEFINITIONS = 31
LOCATION_MEM = 1
TYPE_POLY4D, TYPE_POLY4D_COMPRESSED = 0, 1

CMD_SET_GROUP_MASK = 0
CMD_TAKEOFF = 1
CMD_LAND = 2
CMD_STOP = 3
CMD_GO_TO = 4
CMD_START_TRAJECTORY = 5
CMD_DEFINE_TRAJECTORY = 6
CMD_TAKEOFF_2 = 7
CMD_LAND_2 = 8
CMD_TAKEOFF_WITH_VELOCITY = 9
CMD_LAND_WITH_VELOCITY = 10
CMD_SPIRAL = 11
CMD_GO_TO_2 = 12
CMD_START_TRAJECTORY_2 = 13

# supervisor.info bits 8-10
BIT_HL_ACTIVE, BIT_HL_FINISHED, BIT_HL_DISABLED = 8, 9, 10

NULL_SETPOINT = Setpoint(SetpointKind.NONE)  # nullSetpoint: every mode off, as at boot


class HighLevelCommander:
    """Port-8 service and 100 Hz tick of one simulated Crazyflie."""

    def __init__(self, fw: SimulatedCrazyflie, trajectory_memory: bytearray) -> None:
        self.fw = fw
        self.trajectory_memory = trajectory_memory
        """The RAM behind the TYPE_TRAJ memory (the memory port writes it)."""
        self.planner = Planner()
        self.descriptions: dict[int, tuple[int, int, int, int]] = {}
        """trajectory id → (location, type, offset, pieces)"""
        self.blocked = False
        self.pos: tuple[float, float, float] = ZERO3  # last setpoint [m]
        self.vel: tuple[float, float, float] = ZERO3  # [m/s]
        self.yaw = 0.0  # [rad]
        fw.params.add("hlCommander", "vtoff", F32, 0.5)
        fw.params.add("hlCommander", "vland", F32, 0.5)
        fw.params.add("hlCommander", "groupmask", U8, 0)

    # ------------------------------------------------------------------ priority
    def low_level_setpoint(self) -> None:
        """A CRTP setpoint took over: it stops the planner (``commanderSetSetpoint``)."""
        self.planner.stop()

    def _tell_state(self) -> None:
        quad = self.fw.quad
        self.pos = tuple(quad._est_p)  # type: ignore[assignment]
        self.vel = tuple(quad._est_v)  # type: ignore[assignment]
        self.yaw = yaw_from_quaternion(*quad._q)

    def info_bits(self, t: float) -> int:
        """Bits 8-10 of ``supervisor.info``: active (flying or landing), finished, disabled."""
        bits = 0
        st = self.planner.state
        if st & PlanState.FLYING:
            bits |= 1 << BIT_HL_ACTIVE
        if self.planner.is_finished(t):
            bits |= 1 << BIT_HL_FINISHED
        if st is PlanState.DISABLED:
            bits |= 1 << BIT_HL_DISABLED
        return bits

    # ------------------------------------------------------------------ 100 Hz
    def tick(self, t: float) -> None:
        fw = self.fw
        if not fw.supervisor.can_fly:  # crtpCommanderBlock(true)
            if not self.blocked and not (self.planner.is_disabled or self.planner.is_stopped):
                self.planner.stop()
            self.blocked = True
            return
        self.blocked = False
        ev = self.planner.current_goal(t)
        if self.planner.is_disabled or self.planner.is_stopped:
            self._tell_state()
            if self.planner.is_stopped and ev is None:
                self._submit(NULL_SETPOINT)
            elif ev is not None:  # a landing finished this tick: its last goal, then off
                self._submit_goal(ev)
            return
        if ev is None:  # not disabled or stopped but no goal: the firmware disables
            self.planner.disable()
            return
        self._submit_goal(ev)

    def _submit_goal(self, ev: TrajEval) -> None:
        self.pos, self.vel, self.yaw = ev.pos, ev.vel, ev.yaw
        (x, y, z), (vx, vy, vz), (ax, ay, az) = ev.pos, ev.vel, ev.acc
        # velocity, acceleration and yaw rate ride along for ctrltarget.*; the PID ignores them
        sp = Setpoint(
            SetpointKind.POSITION,
            x=x,
            y=y,
            z=z,
            yaw=ev.yaw,
            vx=vx,
            vy=vy,
            vz=vz,
            ax=ax,
            ay=ay,
            az=az,
            yaw_rate=ev.omega[2],
        )
        self._submit(sp)

    def _submit(self, sp: Setpoint) -> None:
        """``commanderSetSetpoint`` at high-level priority (it keeps the watchdog fed)."""
        self.fw.commander.submit(sp, PRIORITY_HIGHLEVEL)

    # ------------------------------------------------------------------ port 8
    def handle(self, channel: int, data: bytes) -> list[Packet]:
        if not data:
            return []
        ret = self._command(data[0], bytes(data[1:]))
        head = (bytes(data[:3]) + bytes(3))[:3]
        return [(PORT_HIGH_LEVEL, channel, head + bytes([ret & 0xFF]))]

    def _in_group(self, mask: int) -> bool:
        return mask == 0 or (mask & int(self.fw.params.value("hlCommander.groupmask"))) != 0

    def _command(self, cmd: int, d: bytes) -> int:
        t = self.fw.t
        if cmd == CMD_SET_GROUP_MASK:
            self.fw.params.set("hlCommander.groupmask", d[0])
            return 0
        if cmd == CMD_DEFINE_TRAJECTORY:
            tid, loc, ttype, offset, n = struct.unpack("<BBBIB", d[:8])
            if tid >= NUM_TRAJECTORY_DEFINITIONS:
                return ENOEXEC
            self.descriptions[tid] = (loc, ttype, offset, n)
            return 0
        if cmd == CMD_STOP:
            if self._in_group(d[0]):
                self.planner.stop()
            return 0
        if cmd not in _DECODERS:
            return ENOEXEC
        if self.blocked:
            return EBUSY
        fmt, handler = _DECODERS[cmd]
        args = struct.unpack(fmt, d[: struct.calcsize(fmt)])
        if not self._in_group(args[0]):
            return 0
        return handler(self, t, *args[1:])

    # each handler gets the command's fields after the group mask
    def _takeoff(self, t: float, height: float, duration: float) -> int:
        return self.planner.takeoff(self.pos, self.yaw, height, 0.0, duration, t)

    def _land(self, t: float, height: float, duration: float) -> int:
        return self.planner.land(self.pos, self.yaw, height, 0.0, duration, t)

    def _takeoff2(self, t: float, height: float, yaw: float, cur_yaw: bool, duration: float) -> int:
        hover_yaw = self.yaw if cur_yaw else yaw
        return self.planner.takeoff(self.pos, self.yaw, height, hover_yaw, duration, t)

    def _land2(self, t: float, height: float, yaw: float, cur_yaw: bool, duration: float) -> int:
        hover_yaw = self.yaw if cur_yaw else yaw
        return self.planner.land(self.pos, self.yaw, height, hover_yaw, duration, t)

    def _takeoff_v(
        self, t: float, height: float, rel: bool, yaw: float, cur_yaw: bool, velocity: float
    ) -> int:
        hover_yaw = self.yaw if cur_yaw else yaw
        if rel:
            height += self.pos[2]
        v = velocity if velocity > 0 else self.fw.params.value("hlCommander.vtoff")
        duration = abs(height - self.pos[2]) / v
        return self.planner.takeoff(self.pos, self.yaw, height, hover_yaw, duration, t)

    def _land_v(
        self, t: float, height: float, rel: bool, yaw: float, cur_yaw: bool, velocity: float
    ) -> int:
        hover_yaw = self.yaw if cur_yaw else yaw
        if rel:
            height = self.pos[2] - height
        v = velocity if velocity > 0 else self.fw.params.value("hlCommander.vland")
        duration = abs(height - self.pos[2]) / v
        return self.planner.land(self.pos, self.yaw, height, hover_yaw, duration, t)

    def _from_here(self) -> TrajEval:
        return TrajEval(self.pos, self.vel, ZERO3, ZERO3, ZERO3, self.yaw)

    def _go_to(
        self,
        t: float,
        relative: int,
        x: float,
        y: float,
        z: float,
        yaw: float,
        duration: float,
        linear: int = 0,
    ) -> int:
        p = self.planner
        if p.is_disabled or p.is_stopped:
            return p.go_to_from(
                self._from_here(), bool(relative), bool(linear), (x, y, z), yaw, duration, t
            )
        return p.go_to(bool(relative), bool(linear), (x, y, z), yaw, duration, t)

    def _go_to2(
        self,
        t: float,
        relative: int,
        linear: int,
        x: float,
        y: float,
        z: float,
        yaw: float,
        duration: float,
    ) -> int:
        return self._go_to(t, relative, x, y, z, yaw, duration, linear)

    def _spiral(
        self,
        t: float,
        sideways: int,
        clockwise: int,
        phi: float,
        r0: float,
        rf: float,
        dz: float,
        duration: float,
    ) -> int:
        return self.planner.spiral_from(
            self._from_here(), bool(sideways), bool(clockwise), phi, r0, rf, dz, duration, t
        )

    def _start1(self, t: float, relative: int, reversed_: int, tid: int, scale: float) -> int:
        return self._start(t, bool(relative), False, bool(reversed_), tid, scale)

    def _start2(
        self, t: float, rel_pos: int, rel_yaw: int, reversed_: int, tid: int, scale: float
    ) -> int:
        return self._start(t, bool(rel_pos), bool(rel_yaw), bool(reversed_), tid, scale)

    def _start(
        self, t: float, rel_pos: bool, rel_yaw: bool, reversed_: bool, tid: int, scale: float
    ) -> int:
        desc = self.descriptions.get(tid)
        if desc is None or desc[0] != LOCATION_MEM:
            return 0  # the firmware ignores an undefined trajectory
        _, ttype, offset, n = desc
        mem = bytes(self.trajectory_memory)
        if ttype == TYPE_POLY4D:
            if n == 0 or offset + n * POLY4D_BYTES > len(mem):
                return 0
            pieces = [Poly4D.unpack(mem[offset + i * POLY4D_BYTES :]) for i in range(n)]
            if not all(math.isfinite(p.duration) and p.duration > 0 for p in pieces):
                logger.warning("trajectory %d: a piece has no positive duration", tid)
            traj = PiecewiseTrajectory(pieces, t_begin=t, timescale=scale)
            return self.planner.start_trajectory(
                traj, reversed_, rel_pos, rel_yaw, self.pos, self.yaw
            )
        if ttype == TYPE_POLY4D_COMPRESSED:
            if scale != 1.0 or reversed_:
                return ENOEXEC
            ctraj = CompressedTrajectory.parse(mem, offset)
            ctraj.t_begin = t
            return self.planner.start_compressed(ctraj, rel_pos, self.pos)
        return 0


_DECODERS = {
    CMD_TAKEOFF: ("<Bff", HighLevelCommander._takeoff),
    CMD_LAND: ("<Bff", HighLevelCommander._land),
    CMD_TAKEOFF_2: ("<Bff?f", HighLevelCommander._takeoff2),
    CMD_LAND_2: ("<Bff?f", HighLevelCommander._land2),
    CMD_TAKEOFF_WITH_VELOCITY: ("<Bf?f?f", HighLevelCommander._takeoff_v),
    CMD_LAND_WITH_VELOCITY: ("<Bf?f?f", HighLevelCommander._land_v),
    CMD_GO_TO: ("<BBfffff", HighLevelCommander._go_to),
    CMD_GO_TO_2: ("<BBBfffff", HighLevelCommander._go_to2),
    CMD_SPIRAL: ("<BBBfffff", HighLevelCommander._spiral),
    CMD_START_TRAJECTORY: ("<BBBBf", HighLevelCommander._start1),
    CMD_START_TRAJECTORY_2: ("<BBBBBf", HighLevelCommander._start2),
}
