"""The emulated Crazyflie firmware: CRTP services on top of the 3D plant.

Speaks CRTP protocol version 12 (docs/firmware.md): link source and ping echo (15),
platform version (13), memory count (4), log (5,
:mod:`~groundstation.drivers.mock.logblocks`), parameters (2,
:mod:`~groundstation.drivers.mock.params`), the RPYT (3) and generic (7) commanders
(:mod:`~groundstation.drivers.mock.commander`) and the supervisor (9,
:mod:`~groundstation.drivers.mock.supervisor`). Behind them run the plant and the on-board
PIDs of :mod:`groundstation.sim.quadrotor`, a Kalman-like variance model for the estimator
reset, Lighthouse status and a battery (:mod:`~groundstation.drivers.mock.power`).

Services are looked up by port in :attr:`SimulatedCrazyflie.services` (a port's handler
takes ``(channel, payload)`` and returns the immediate answers); per-tick work (every
10 ms of simulated time) is in :attr:`SimulatedCrazyflie.tick_hooks`, run before the
supervisor. New subsystems register themselves there in ``__init__``.

This class is not thread-safe by itself: the link (``groundstation.drivers.mock.link``) and
the UDP server serialise calls with :attr:`SimulatedCrazyflie.lock`.
Sign conventions on the wire (checked against the firmware sources):

- RPYT 3:0 ``<fffH``: roll [deg] right-handed; cflib sends ``-pitch`` and the
  firmware uses the value as its legacy (nose-up positive) pitch, so the
  right-handed pitch is the value cflib was *given*; yaw rate [deg/s] is
  inverted (``attitudeRate.yaw = -yaw``), i.e. positive is clockwise.
- z-distance 7:0 type 9 ``<Bffff``: roll, pitch [deg] go unchanged into the
  firmware's setpoint (pitch therefore in the legacy sense: right-handed
  pitch = -value), yaw rate [deg/s] not inverted, z [m] absolute.
- ``stateEstimate.pitch`` is logged inverted (legacy), roll and yaw not.
"""

from __future__ import annotations

import logging
import math
import random
import struct
import threading
from collections.abc import Callable
from dataclasses import replace

from cflib.utils.encoding import compress_quaternion

from groundstation.core.rotations import euler_from_quaternion
from groundstation.drivers.mock import generic_setpoints, state_logs
from groundstation.drivers.mock.commander import Commander
from groundstation.drivers.mock.crtp import (
    FIRMWARE_VERSION,
    PORT_COMMANDER,
    PORT_CONSOLE,
    PORT_GENERIC,
    PORT_HIGH_LEVEL,
    PORT_LINKCTRL,
    PORT_LOCALIZATION,
    PORT_LOG,
    PORT_MEM,
    PORT_PARAM,
    PORT_PLATFORM,
    PORT_SUPERVISOR,
    PROTOCOL_VERSION,
    Packet,
)
from groundstation.drivers.mock.faults import Faults
from groundstation.drivers.mock.high_level import HighLevelCommander
from groundstation.drivers.mock.logblocks import (
    LOG_F32,
    LOG_I8,
    LOG_I16,
    LOG_U8,
    LOG_U16,
    LOG_U32,
    LogTable,
    LogVar,
    Snapshot,
)
from groundstation.drivers.mock.memory import MemoryService
from groundstation.drivers.mock.oot import OutOfTreeApp
from groundstation.drivers.mock.params import F32, U8, U16, ParamEntry, ParamTable
from groundstation.drivers.mock.power import Battery, Estimator
from groundstation.drivers.mock.supervisor import BIT_CAN_FLY, Supervisor
from groundstation.sim.quadrotor import Quadrotor, QuadrotorParams, QuadrotorState

logger = logging.getLogger(__name__)

HOUSEKEEPING_S = 0.01  # firmware bookkeeping and log scheduling granularity
LH_PERSIST_DATA = 11  # localization generic channel: store Lighthouse data
BOOT_LINES = (  # what the firmware's modules print while booting (main lines, our build)
    "SYS: ----------------------------",
    "SYS: Crazyflie 2.1 is up and running!",
    f"SYS: Build 0:2a18fc299d7b ({FIRMWARE_VERSION}) CLEAN",
    "SYS: I am 0x20373347574B500A0035003B and I have 1024KB of flash!",
    "CFGBLK: v1, verification [OK]",
    "DECK_CORE: 1 deck(s) found",
    "DECK_CORE: Calling INIT on driver bcLighthouse4 for deck 0",
    "EEPROM: I2C connection [OK].",
    "STORAGE: Storage check [OK].",
    "DECK_CORE: Deck 0 test [OK].",
    "SYS: Self test passed!",
    "STAB: Wait for sensor calibration...",
    "STAB: Starting stabilizer loop",
)

Service = Callable[[int, bytes], list[Packet]]


class SimulatedCrazyflie:
    """One simulated Crazyflie: firmware services and the plant, stepped in simulated time."""

    def __init__(
        self,
        faults: Faults | None = None,
        params: QuadrotorParams | None = None,
        *,
        storage: dict[str, bytes] | None = None,
        position: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.faults = faults or Faults()
        self.storage: dict[str, bytes] = {} if storage is None else storage
        """Non-volatile memory (the EEPROM): survives a reboot when the caller keeps it."""
        self.lock = threading.RLock()
        # physical damage is a fault of the plant (URI damage_speed), not a supervisor flag
        self.quad = Quadrotor(
            params or replace(self.faults.plant_params(), crash_speed=self.faults.damage_speed),
            seed=self.faults.seed,
            position=(position[0], position[1], 0.0),
        )
        self.powered = True
        """False after the power switch turned the STM32 off (then nothing answers)."""
        self.battery = Battery.from_voltage(self.faults.vbat)
        self.battery.resistance = self.faults.battery_r_ohm
        self.quad.vbat = self.battery.voltage
        self.estimator = Estimator()
        self.stamp_time: Callable[[], float] = lambda: self.quad.t
        """Simulated time at which a setpoint counts as received (the engine's wall-clock
        time base in real time, so that a simulation thread starved of CPU does not
        trip the watchdog on setpoints that did arrive in time)."""
        self._next_housekeeping = 0.0
        self._loss_rng = random.Random(self.faults.seed + 7919)
        self.packets_in = 0
        self.packets_out = 0
        self.malformed = 0
        self._console: list[Packet] = []
        self.params = ParamTable(self.storage)
        self.logs = LogTable()
        self.commander = Commander(self)
        self.supervisor = Supervisor(self)
        self.memory = MemoryService(self)
        self.tick_hooks: list[Callable[[float], None]] = []
        """Run every 10 ms of simulated time (with the time) before the supervisor."""
        self.services: dict[int, Service] = {
            PORT_LINKCTRL: self._linkctrl,
            PORT_PLATFORM: self._platform,
            PORT_LOG: lambda ch, d: self.logs.handle(ch, d, self.t, HOUSEKEEPING_S),
            PORT_PARAM: self.params.handle,
            PORT_MEM: self.memory.handle,
            PORT_COMMANDER: self.commander.handle_rpyt,
            PORT_GENERIC: self.commander.handle_generic,
            PORT_SUPERVISOR: self.supervisor.handle,
            PORT_LOCALIZATION: self._localization,
        }
        self._build_log_toc()
        self._build_param_toc()
        self.high_level = HighLevelCommander(self, self.memory.trajectory)
        self.services[PORT_HIGH_LEVEL] = self.high_level.handle
        self.tick_hooks.append(self.high_level.tick)
        self.commander.on_crtp_setpoint.append(self.high_level.low_level_setpoint)
        self.supervisor.hl_info = lambda: self.high_level.info_bits(self.t)
        generic_setpoints.register(self)
        self.imu = state_logs.register(self)
        self.out_of_tree = OutOfTreeApp(self)
        """The out-of-tree controller app (empty until a host build is loaded)."""
        self.tick_hooks.append(self.out_of_tree.tick)
        self.params.load_stored()
        self.console("".join(f"{line}\n" for line in BOOT_LINES))

    # ------------------------------------------------------------------ TOCs
    def _build_log_toc(self) -> None:
        add = self.logs.add
        for k in ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "qx", "qy", "qz", "qw"):
            add("stateEstimate", k, LOG_F32, lambda s, k=k: s[k])
        for k in ("x", "y", "z", "vx", "vy", "vz"):
            add("stateEstimateZ", k, LOG_I16, lambda s, k=k: s[k] * 1000.0)
        add("stateEstimateZ", "quat", LOG_U32, lambda s: s["quat_c"])
        for k in ("rateRoll", "ratePitch", "rateYaw"):
            add("stateEstimateZ", k, LOG_I16, lambda s, k=k: s[k] * 1000.0)
        for k in ("varPX", "varPY", "varPZ"):
            add("kalman", k, LOG_F32, lambda s: s["var"])
        add("lighthouse", "status", LOG_U8, lambda s: s["lh_status"])
        add("lighthouse", "bsActive", LOG_U16, lambda s: s["lh_bs"])
        add("pm", "vbat", LOG_F32, lambda s: s["vbat"])
        add("pm", "state", LOG_I8, lambda s: s["pm_state"])
        add("pm", "batteryLevel", LOG_U8, lambda s: s["bat_level"])
        add("supervisor", "info", LOG_U16, lambda s: s["sup_bits"])
        for k in ("roll", "pitch", "yaw", "thrust"):
            add("stabilizer", k, LOG_F32, lambda s, k=k: s["stab_" + k])
        for i in range(4):
            add("motor", f"m{i + 1}", LOG_U16, lambda s, i=i: s[f"m{i + 1}"])
        add("supervisor", "accNorm", LOG_F32, lambda s: s["acc_norm"])
        for k in "xyz":
            add("acc", k, LOG_F32, lambda s, k=k: s["acc_" + k])
        add("memTst", "errCntW", LOG_U32, lambda s: s["mem_errors"])
        add("sys", "canfly", LOG_U8, lambda s: s["canfly"])
        add("sys", "isFlying", LOG_U8, lambda s: s["flying"])
        add("sys", "isTumbled", LOG_U8, lambda s: s["tumbled"])

    def _build_param_toc(self) -> None:
        add = self.params.add
        ctl = self.quad.controller
        g = ctl.gains
        add("stabilizer", "estimator", U8, 2)
        add("stabilizer", "controller", U8, 1)
        add("kalman", "resetEstimation", U8, 0, on_write=self._on_reset_estimation)
        for k in ("initialX", "initialY", "initialZ", "initialYaw"):
            add("kalman", k, F32, 0.0)
        add("deck", "bcLighthouse4", U8, 1, readonly=True)
        add("memTst", "resetW", U8, 0, on_write=self._on_mem_tester_reset)
        add("commander", "enHighLevel", U8, 0)
        add("pm", "lowVoltage", F32, 3.2)
        add("pm", "criticalLowVoltage", F32, 3.0)
        for axis in ("roll", "pitch", "yaw"):
            pid = getattr(ctl, "pid_" + axis)
            rpid = getattr(ctl, f"pid_{axis}_rate")
            for term in ("kp", "ki", "kd"):
                add("pid_attitude", f"{axis}_{term}", F32, getattr(pid.gains, term),
                    on_write=_gain_setter(pid, term))  # fmt: skip
                add("pid_rate", f"{axis}_{term}", F32, getattr(rpid.gains, term),
                    on_write=_gain_setter(rpid, term))  # fmt: skip
        add("posCtlPid", "thrustBase", U16, g.thrust_base, on_write=self._thrust_base_setter)
        add("posCtlPid", "thrustMin", U16, g.thrust_min)

    def _thrust_base_setter(self, v: float) -> None:
        ctl = self.quad.controller
        ctl.gains = replace(ctl.gains, thrust_base=float(v))

    def _on_mem_tester_reset(self, v: float) -> None:
        if v:
            self.memory.tester_write_errors = 0
            self.params.get("memTst.resetW").value = 0.0

    def _on_reset_estimation(self, v: float) -> None:
        if v:
            self.estimator.reset()
            initial = tuple(self.param_value(f"kalman.initial{a}") for a in "XYZ")
            self.quad.reset_estimator(initial, tau=self.estimator.tau)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ read-out
    @property
    def log_vars(self) -> list[LogVar]:
        return self.logs.variables

    @property
    def last_setpoint_t(self) -> float | None:
        """Simulated time of the last accepted setpoint (None: the watchdog is idle)."""
        return self.commander.last_setpoint_t

    @last_setpoint_t.setter
    def last_setpoint_t(self, t: float | None) -> None:
        self.commander.last_setpoint_t = t

    @property
    def setpoints_received(self) -> int:
        return self.commander.setpoints_received

    def true_state(self) -> QuadrotorState:
        """The plant's true state, read consistently (under :attr:`lock`)."""
        with self.lock:
            return self.quad.state

    def param_value(self, full_name: str) -> float:
        """Current value of a parameter (for tests and the UDP server)."""
        return self.params.value(full_name)

    def param_entry(self, full_name: str) -> ParamEntry:
        return self.params.get(full_name)

    def supervisor_bits(self) -> int:
        return self.supervisor.bits()

    def rpy(self) -> tuple[float, float, float]:
        """True roll, pitch, yaw [rad] of the plant (what the on-board IMU fusion sees)."""
        return euler_from_quaternion(*self.quad._q)

    def apply_setpoint(self) -> None:
        """Hand the plant's controller what the supervisor lets through of the commanded
        setpoint (after every setpoint and every 10 ms)."""
        eff = self.out_of_tree.override(self.supervisor.effective_setpoint(self.commander.setpoint))
        current = self.quad.setpoint
        if eff is not current and eff != current:
            self.quad.set_setpoint(eff)

    def console(self, text: str) -> None:
        """Print on the console (port 0), in packets of at most 30 bytes."""
        raw = text.encode()
        for i in range(0, len(raw), 30):
            self._console.append((PORT_CONSOLE, 0, raw[i : i + 30]))

    # ------------------------------------------------------------------ time
    @property
    def t(self) -> float:
        """Simulated time since boot [s]."""
        return self.quad.t

    def advance_to(self, t_end: float) -> list[tuple[float, Packet]]:
        """Step the simulation up to ``t_end`` [s]; returns the log packets emitted, timestamped."""
        out: list[tuple[float, Packet]] = []
        quad = self.quad
        while True:
            if quad.t >= self._next_housekeeping - 1e-9:  # includes a tick exactly at t_end
                self._housekeeping(out)
                self._next_housekeeping += HOUSEKEEPING_S
            if quad.t >= t_end - 1e-9:
                return out
            step_end = min(t_end, self._next_housekeeping)
            n = max(1, int(round((step_end - quad.t) * 1000.0)))
            for _ in range(n):
                quad._physics_step()

    def _housekeeping(self, out: list[tuple[float, Packet]]) -> None:
        t = self.quad.t
        h = HOUSEKEEPING_S
        self.battery.step(self.quad.total_pwm, h)
        self.quad.vbat = self.battery.voltage  # the motors see the voltage under load
        self.estimator.step(h, not self.faults.in_dropout(t))
        if not self.powered:
            return
        for hook in self.tick_hooks:
            hook(t)
        self.supervisor.tick(t, h if t > 0.0 else 0.0)
        if self._console:
            out.extend((t, pkt) for pkt in self._console)
            self._console = []
        due = self.logs.due(t)
        if due:
            snap = self._snapshot()
            dropout = self.faults.in_dropout(t)
            for b in due:
                if dropout and b.has_pose:
                    continue
                out.append((t, (PORT_LOG, 2, self.logs.data(b, snap, t))))

    def _snapshot(self) -> Snapshot:
        quad = self.quad
        px, py, pz = quad._est_p
        vx, vy, vz = quad._est_v
        qx, qy, qz, qw = quad._q
        roll, pitch, yaw = euler_from_quaternion(qx, qy, qz, qw)
        wx, wy, wz = quad._w
        deg = 180.0 / math.pi
        pwm = quad._pwm
        v = self.battery.voltage
        dropout = self.faults.in_dropout(quad.t)
        acc = self.supervisor.acc
        snap = _LazySnapshot(self._snapshot_rest)
        snap.update(
            {
                "x": px,
                "y": py,
                "z": pz,
                "vx": vx,
                "vy": vy,
                "vz": vz,
                "roll": roll * deg,
                "pitch": -pitch * deg,  # legacy: logged inverted
                "yaw": yaw * deg,
                "qx": qx,
                "qy": qy,
                "qz": qz,
                "qw": qw,
                "rateRoll": wx,
                "ratePitch": -wy,
                "rateYaw": wz,
                "var": self.estimator.var,
                "lh_status": 0.0 if dropout else 2.0,
                "lh_bs": 0.0 if dropout else 3.0,
                "vbat": v,
                "bat_level": max(0.0, min(100.0, 100.0 * self.battery.soc)),
                "stab_roll": roll * deg,
                "stab_pitch": -pitch * deg,
                "stab_yaw": yaw * deg,
                "stab_thrust": quad.controller.actuator_thrust,
                "m1": pwm[0],
                "m2": pwm[1],
                "m3": pwm[2],
                "m4": pwm[3],
                "flying": float(self.supervisor.flying),
                "tumbled": float(self.supervisor.tumbled),
                "acc_x": acc[0],
                "acc_y": acc[1],
                "acc_z": acc[2],
                "acc_norm": self.supervisor.acc_norm,
                "mem_errors": float(self.memory.tester_write_errors),
            }
        )
        return snap

    def _snapshot_rest(self, snap: Snapshot) -> None:
        """The snapshot's costlier values, computed only when a running block logs one
        (the state has not moved since :meth:`_snapshot`)."""
        q = self.quad._q
        sup = self.supervisor.bits()
        snap["quat_c"] = float(compress_quaternion([q[0], q[1], q[2], q[3]]))
        snap["pm_state"] = 3.0 if self.battery.voltage < self.param_value("pm.lowVoltage") else 0.0
        snap["sup_bits"] = float(sup)
        snap["canfly"] = float(bool(sup & (1 << BIT_CAN_FLY)))

    # ------------------------------------------------------------------ packets
    def handle(self, port: int, channel: int, data: bytes) -> list[Packet]:
        """Process one packet from the host; returns the immediate answers."""
        self.packets_in += 1
        service = self.services.get(port)
        if service is None or not self.powered:
            return []
        try:
            return service(channel, data)
        except (struct.error, IndexError, ValueError) as exc:
            # the firmware drops what it cannot decode; warn once, count the rest
            self.malformed += 1
            log = logger.warning if self.malformed == 1 else logger.debug
            log("malformed packet %d:%d %s dropped: %s", port, channel, data[:31].hex(), exc)
        return []

    def power_off(self) -> None:
        """The power switch turns the STM32 off: motors stop, nothing answers."""
        self.powered = False
        self.quad.motors_enabled = False

    def _linkctrl(self, channel: int, data: bytes) -> list[Packet]:
        if channel == 0:  # echo (ping)
            return [(PORT_LINKCTRL, 0, bytes(data))]
        if channel == 1:  # link source
            return [(PORT_LINKCTRL, 1, b"Bitcraze Crazyflie".ljust(30, b"\0"))]
        return []

    def _platform(self, channel: int, data: bytes) -> list[Packet]:
        if channel == 1 and data:
            if data[0] == 0:
                return [(PORT_PLATFORM, 1, bytes([0]) + struct.pack("<i", PROTOCOL_VERSION))]
            if data[0] == 1:
                return [(PORT_PLATFORM, 1, bytes([1]) + FIRMWARE_VERSION.encode()[:29])]
        return []

    def _localization(self, channel: int, data: bytes) -> list[Packet]:
        # generic channel: the legacy emergency stop (3) and its watchdog (4), Lighthouse
        # persistence (11)
        if channel != 1 or not data:
            return []
        if data[0] in (3, 4):
            return self.supervisor.handle(1, data[:1])
        if data[0] == LH_PERSIST_DATA and len(data) >= 5:
            geo, calib = struct.unpack("<HH", data[1:5])
            ok = self.memory.lighthouse_persist(geo, calib)
            return [(PORT_LOCALIZATION, 1, bytes([LH_PERSIST_DATA, int(ok)]))]
        return []

    # ------------------------------------------------------------------ faults
    def lose(self) -> bool:
        """Draw whether a streaming packet is lost (``loss`` of the URI)."""
        return self.faults.loss > 0.0 and self._loss_rng.random() < self.faults.loss


class _LazySnapshot(dict):
    """A :data:`Snapshot` whose missing values ``fill(snapshot)`` adds on first use."""

    __slots__ = ("_fill",)

    def __init__(self, fill: Callable[[Snapshot], None]) -> None:
        super().__init__()
        self._fill = fill

    def __missing__(self, key: str) -> float:
        fill, self._fill = self._fill, None
        if fill is None:
            raise KeyError(key)
        fill(self)
        return self[key]


def _gain_setter(pid, term: str) -> Callable[[float], None]:  # noqa: ANN001
    def setter(v: float) -> None:
        pid.gains = replace(pid.gains, **{term: float(v)})

    return setter
