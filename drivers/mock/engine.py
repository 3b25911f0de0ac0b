"""Time and delivery around a :class:`SimulatedCrazyflie`: real time or lock-step, latency, loss.

It also plays the radio chip (nRF51) for 15:3: cflib's ``PowerSwitch`` (``[0xFE, cmd]``:
all off, STM32 off, STM32 on, reset) and ``Cloader``'s warm boot (``[target, 0xFF]`` →
``[target, 0xFF, address]``; ``[target, 0xF0, 1]`` reboots to the firmware). A reboot
restarts the emulated firmware (:meth:`SimEngine.reboot`); a reboot into the bootloader
or any bootloader command is refused with an error (flashing is not emulated).

Real time: a background thread advances the simulation to the wall clock every
2 ms (the physics still steps at 1 kHz inside each chunk). Lock-step: nothing
moves until :meth:`SimEngine.advance` is called (by the lock-step clock).

Packets from the host go through :meth:`SimEngine.uplink`; answers and log
data leave through the ``deliver`` callable given at construction (the mock
driver's receive queue or a UDP socket). Latency delays both directions
(wall time in real time; simulated time for setpoints and log data in
lock-step, where request/response traffic is answered at once because
simulated time cannot pass while cflib waits for it). Loss drops setpoints and
log data only. From ``link_lost_after_s`` on nothing passes either way, and the link is
told ``Too many packets lost`` once, :data:`LINK_LOSS_DETECT_S` later (as cflib's radio
driver tells it).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections.abc import Callable

from groundstation.drivers.mock.crtp import (
    PORT_COMMANDER,
    PORT_GENERIC,
    PORT_LINKCTRL,
    PORT_LOG,
    Packet,
)
from groundstation.drivers.mock.faults import LINK_LOSS_DETECT_S
from groundstation.drivers.mock.firmware import SimulatedCrazyflie

logger = logging.getLogger(__name__)

REALTIME_CHUNK_S = 0.002
NRF_POWER = 0xFE  # 15:3 [0xFE, cmd]: the power switch
POWER_ALL_OFF, POWER_SYS_OFF, POWER_SYS_ON = 0x01, 0x02, 0x03
BOOT_RESET_INIT, BOOT_RESET = 0xFF, 0xF0  # [target, cmd(, to firmware)]: warm boot


class SimEngine:
    """Drives one simulated Crazyflie in real time or lock-step."""

    def __init__(
        self,
        sim: SimulatedCrazyflie,
        deliver: Callable[[Packet], None],
        *,
        lockstep: bool,
    ) -> None:
        self.sim = sim
        self.lockstep = lockstep
        self._deliver = deliver
        self._latency = sim.faults.latency_ms / 1000.0
        self._seq = itertools.count()
        self._up: list[tuple[float, int, Packet]] = []  # (due, seq, packet)
        self._down: list[tuple[float, int, Packet]] = []
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.drain: Callable[[float], bool] | None = None
        """Set by the link: waits until the host has consumed everything delivered."""
        self.on_reboot: Callable[[SimulatedCrazyflie], None] | None = None
        """Called with the new firmware after a reboot (power switch, warm boot)."""
        self.on_refusal: Callable[[str], None] | None = None
        """Called with a message when the link fails: the host asked for something not
        emulated (flashing), or the vehicle is out of reach (``link_lost_after_s``)."""
        self._loss_reported = False

    # -- time ----------------------------------------------------------------
    def wall_sim_time(self) -> float:
        """Real time: simulated time that corresponds to now [s since boot]."""
        return time.monotonic() - self._t0

    def start(self) -> None:
        if self.lockstep or self._thread is not None:
            return
        self._t0 = time.monotonic() - self.sim.t
        self.sim.stamp_time = self.wall_sim_time
        self._thread = threading.Thread(target=self._run, name="SimCrazyflieRealtime", daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        return not self._stop.is_set()

    def deliver_to(self, deliver: Callable[[Packet], None]) -> Callable[[Packet], None]:
        """Send answers and log data to another link from now on; returns the previous one."""
        previous, self._deliver = self._deliver, deliver
        return previous

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None

    def _run(self) -> None:
        while not self._stop.is_set():
            target = self.wall_sim_time()
            with self.sim.lock:
                self._apply_uplinks(wall=time.monotonic())
                for t_emit, pkt in self.sim.advance_to(target):
                    self._schedule_down(pkt, self._t0 + t_emit)
                self._flush_down(time.monotonic())
            self._report_link_loss()
            self._stop.wait(REALTIME_CHUNK_S)

    def advance(self, t: float, *, drain_timeout: float = 5.0, wait: bool = True) -> None:
        """Lock-step: advance to ``t`` [s], deliver what is due, wait until the host took it
        (``wait=False``: return at once; the caller waits with :meth:`wait_drained`)."""
        sim = self.sim
        if self.drain is not None:
            # first let cflib finish what it is doing (e.g. answering a log-block "created"
            # with "start"), so that requests sent before this call take effect before t
            self.drain(drain_timeout)
        with sim.lock:
            while True:
                target = t
                if self._up and self._up[0][0] < target:
                    target = max(self._up[0][0], sim.t)
                for t_emit, pkt in sim.advance_to(target):
                    self._schedule_down(pkt, t_emit)
                self._apply_uplinks(wall=None)
                if sim.t >= t - 1e-9:
                    break
            self._flush_down(sim.t)
        self._report_link_loss()
        if wait:
            self.wait_drained(drain_timeout)

    def wait_drained(self, timeout: float = 5.0) -> None:
        """Lock-step: wait until the host has consumed everything delivered."""
        if self.drain is not None:
            self.drain(timeout)

    # -- packets ---------------------------------------------------------------
    def uplink(self, port: int, channel: int, data: bytes) -> None:
        """A packet from the host."""
        sim = self.sim
        if sim.faults.silent or self._out_of_reach():
            return
        if port == PORT_LINKCTRL and channel == 3:  # the radio chip (nRF51), not the STM32
            with sim.lock:
                self._nrf(bytes(data))
            return
        streaming = port in (PORT_COMMANDER, PORT_GENERIC)
        with sim.lock:
            if streaming and sim.lose():
                return
            if self._latency > 0.0 and (streaming or not self.lockstep):
                due = (sim.t if self.lockstep else time.monotonic()) + self._latency
                heapq.heappush(self._up, (due, next(self._seq), (port, channel, bytes(data))))
                return
            self._handle(port, channel, bytes(data))

    # -- the radio chip: power switch and warm boot (cflib PowerSwitch, Cloader) --------
    def _nrf(self, data: bytes) -> None:
        if len(data) < 2:
            return
        if data[0] == NRF_POWER:
            cmd = data[1]
            self._deliver((PORT_LINKCTRL, 3, bytes(data[:2])))
            if cmd in (POWER_ALL_OFF, POWER_SYS_OFF):
                logger.info("power switch: STM32 off")
                self.sim.power_off()
            elif cmd == POWER_SYS_ON and not self.sim.powered:
                self.reboot()
            elif cmd == BOOT_RESET and len(data) > 2:
                self._reset(to_firmware=bool(data[2]))
            return
        target, cmd = data[0], data[1]
        if cmd == BOOT_RESET_INIT:  # answer with the address the bootloader would use
            self._deliver((PORT_LINKCTRL, 3, bytes([target, cmd]) + b"\xe7\xe7\xe7\xe7\xe7"))
        elif cmd == BOOT_RESET and len(data) > 2:
            self._reset(to_firmware=bool(data[2]))
        else:  # a bootloader command (get info, flash pages): there is no bootloader
            self._refuse()

    def _reset(self, *, to_firmware: bool) -> None:
        if to_firmware:
            self.reboot()
        else:
            self.sim.power_off()
            self._refuse()

    def _refuse(self) -> None:
        msg = (
            "the simulated Crazyflie has no bootloader: flashing firmware is not emulated; "
            "reboot to firmware (PowerSwitch.reboot_to_fw) or reconnect"
        )
        logger.error(msg)
        if self.on_refusal is not None:
            self.on_refusal(msg)

    def reboot(self) -> None:
        """Restart the emulated firmware (a fresh boot; the non-volatile memory stays)."""
        old = self.sim
        x, y, _ = old.quad._p
        new = SimulatedCrazyflie(old.faults, storage=old.storage, position=(x, y))
        new.lock = old.lock  # other threads may be waiting on it
        new.stamp_time = old.stamp_time
        logger.info("reboot: the emulated firmware starts again")
        self.sim = new
        if not self.lockstep:
            self._t0 = time.monotonic()
        if self.on_reboot is not None:
            self.on_reboot(new)

    def _handle(self, port: int, channel: int, data: bytes) -> None:
        for answer in self.sim.handle(port, channel, data):
            if self._latency > 0.0 and not self.lockstep:
                heapq.heappush(
                    self._down, (time.monotonic() + self._latency, next(self._seq), answer)
                )
            else:
                self._deliver(answer)

    def _apply_uplinks(self, *, wall: float | None) -> None:
        now = self.sim.t if wall is None else wall
        while self._up and self._up[0][0] <= now + 1e-9:
            _, _, (port, channel, data) = heapq.heappop(self._up)
            self._handle(port, channel, data)

    def _schedule_down(self, pkt: Packet, due_base: float) -> None:
        extra = 0.0
        if pkt[0] == PORT_LOG:
            if self.sim.lose():
                return
            # the delay grows with the packet's own emission time (simulated)
            extra = self.sim.faults.log_delay(due_base if self.lockstep else due_base - self._t0)
        heapq.heappush(self._down, (due_base + self._latency + extra, next(self._seq), pkt))

    def _flush_down(self, now: float) -> None:
        gone = self._out_of_reach()
        while self._down and self._down[0][0] <= now + 1e-9:
            _, _, pkt = heapq.heappop(self._down)
            if gone:
                continue
            self.sim.packets_out += 1
            self._deliver(pkt)

    # -- link loss (link_lost_after_s) -------------------------------------------------
    def _out_of_reach(self) -> bool:
        """The vehicle is out of the radio's reach now (simulated time)."""
        return self.sim.faults.link_lost(self.sim.t)

    def _report_link_loss(self) -> None:
        """Tell the link once, as cflib's radio driver would after its retries ran out
        (outside the simulation's lock: the link's handler closes the link)."""
        sim = self.sim
        if self._loss_reported or sim.t < sim.faults.link_lost_after_s + LINK_LOSS_DETECT_S:
            return
        self._loss_reported = True
        logger.info("the simulated Crazyflie is out of reach since t = %.3f s", sim.t)
        if self.on_refusal is not None:
            self.on_refusal("Too many packets lost")
