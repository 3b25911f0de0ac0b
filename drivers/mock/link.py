"""The ``mock://`` CRTP link driver: a simulated Crazyflie below cflib's unchanged stack.

``register_mock_driver()`` inserts :class:`MockDriver` into
``cflib.crtp.CLASSES`` (idempotent; cflib has no register API). Every
connection boots a fresh simulated Crazyflie (like powering one on) and
records it in a module-level registry, so that the ground station and tests
can reach the simulated Crazyflie behind ``mock://N`` (its true state) and its
clock with :func:`get_simulated_crazyflie` and :func:`get_clock`.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass

import cflib.crtp
from cflib.crtp.crtpdriver import CRTPDriver
from cflib.crtp.crtpstack import CRTPPacket
from cflib.crtp.exceptions import WrongUriType

from groundstation.drivers.mock.clock import LockstepClock, SimWallClock
from groundstation.drivers.mock.crtp import Packet
from groundstation.drivers.mock.engine import SimEngine
from groundstation.drivers.mock.faults import MockUri, is_mock_uri, parse_mock_uri
from groundstation.drivers.mock.firmware import SimulatedCrazyflie

logger = logging.getLogger(__name__)


@dataclass
class MockDevice:
    """What the registry knows about ``mock://N``: the simulation, its engine and clock."""

    uri: MockUri
    sim: SimulatedCrazyflie
    engine: SimEngine
    clock: LockstepClock | SimWallClock


_REGISTRY: dict[int, MockDevice] = {}
_REGISTRY_LOCK = threading.Lock()
_STORAGE: dict[int, dict[str, bytes]] = {}
"""Each vehicle's non-volatile memory (EEPROM, persistent parameters, Lighthouse data):
kept over reboots for as long as the process lives."""


def register_mock_driver() -> None:
    """Let cflib's ``open_link('mock://…')`` reach the simulated Crazyflie (idempotent)."""
    if MockDriver not in cflib.crtp.CLASSES:
        cflib.crtp.CLASSES.insert(0, MockDriver)


def get_device(number: int = 0) -> MockDevice:
    """The simulated device behind ``mock://number`` (booted by the last connect)."""
    with _REGISTRY_LOCK:
        if number not in _REGISTRY:
            raise KeyError(f"no simulated Crazyflie mock://{number} has been connected yet")
        return _REGISTRY[number]


def get_simulated_crazyflie(number: int = 0) -> SimulatedCrazyflie:
    """The :class:`SimulatedCrazyflie` behind ``mock://number`` (true state in ``.quad``)."""
    return get_device(number).sim


def get_clock(number: int = 0) -> LockstepClock | SimWallClock:
    """The clock of ``mock://number``: lock-step when the URI said ``lockstep=1``."""
    return get_device(number).clock


def clock_for_uri(uri: str) -> LockstepClock | SimWallClock:
    """The clock of the simulated Crazyflie behind a ``mock://`` URI (after connecting)."""
    return get_clock(parse_mock_uri(uri).number)


class MockDriver(CRTPDriver):
    """cflib link driver for ``mock://N?…`` (see :mod:`groundstation.drivers.mock.faults`)."""

    def __init__(self) -> None:
        super().__init__()
        self.needs_resending = False
        self.uri = ""
        self._device: MockDevice | None = None
        self._rx: collections.deque[CRTPPacket] = collections.deque()
        self._cond = threading.Condition()
        self._waiting = 0
        self._closed = False
        self._attached = False
        self._previous_deliver = None
        self._link_error_callback = None

    # -- cflib driver API -----------------------------------------------------
    def connect(self, uri, radio_link_statistics_callback, link_error_callback):  # noqa: D401
        if not is_mock_uri(uri):
            raise WrongUriType("Not a mock URI")
        parsed = parse_mock_uri(uri)  # UserInputError on bad values (cflib reports it)
        self.uri = uri
        self._link_error_callback = link_error_callback
        with _REGISTRY_LOCK:
            storage = _STORAGE.setdefault(parsed.number, {})
            running = _REGISTRY.get(parsed.number)
        if parsed.attach and running is not None and running.engine.running:
            # cflib's PowerSwitch / Cloader: a second link to the vehicle that is on
            self._device, self._attached = running, True
            self._previous_deliver = running.engine.deliver_to(self._deliver)
            running.engine.on_refusal = self._refused
            logger.info("mock link %s attached to the running vehicle", uri)
            return
        sim = SimulatedCrazyflie(parsed.faults, storage=storage, position=parsed.position)
        engine = SimEngine(sim, self._deliver, lockstep=parsed.faults.lockstep)
        engine.drain = self.wait_drained
        engine.on_refusal = self._refused
        clock = LockstepClock(engine) if parsed.faults.lockstep else SimWallClock(engine)
        device = MockDevice(parsed, sim, engine, clock)
        engine.on_reboot = lambda new: setattr(device, "sim", new)
        with _REGISTRY_LOCK:
            old = _REGISTRY.get(parsed.number)
            _REGISTRY[parsed.number] = device
        if old is not None:
            old.engine.stop()
        self._device = device
        engine.start()
        logger.info("mock link %s connected (lockstep=%s)", uri, parsed.faults.lockstep)

    def send_packet(self, pk):
        if self._device is None or self._closed:
            return
        self._device.engine.uplink(pk.port, pk.channel, bytes(pk.data))

    def receive_packet(self, wait=0):
        with self._cond:
            if not self._rx and wait != 0 and not self._closed:
                self._waiting += 1
                self._cond.notify_all()
                try:
                    if wait < 0:
                        while not self._rx and not self._closed:
                            self._cond.wait()
                    else:
                        deadline = time.monotonic() + wait
                        while not self._rx and not self._closed:
                            left = deadline - time.monotonic()
                            if left <= 0.0:
                                break
                            self._cond.wait(left)
                finally:
                    self._waiting -= 1
            if self._rx:
                return self._rx.popleft()
            return None

    def get_status(self):
        return "simulated Crazyflie (no hardware)"

    def get_name(self):
        return "mock"

    def scan_interface(self, address=None):
        return [["mock://0", "simulated Crazyflie"]]

    def enum(self):
        return [["mock://0", "simulated Crazyflie"]]

    def get_help(self):
        return (
            "mock://N[?loss=&latency_ms=&silent=1&dropout_after_s=&dropout_s="
            "&link_lost_after_s=&vbat=&lockstep=1]"
        )

    def close(self):
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._device is not None and not self._attached:
            self._device.engine.stop()
        elif self._device is not None and self._previous_deliver is not None:
            self._device.engine.deliver_to(self._previous_deliver)  # back to the first link

    def _refused(self, message: str) -> None:
        if self._link_error_callback is not None and not self._closed:
            self._link_error_callback(message)

    # -- lock-step support ----------------------------------------------------
    def _deliver(self, pkt: Packet) -> None:
        port, channel, data = pkt
        packet = CRTPPacket((port << 4) | channel, data)
        with self._cond:
            self._rx.append(packet)
            self._cond.notify_all()

    def wait_drained(self, timeout: float) -> bool:
        """Wait until the receive queue is empty and cflib's thread is waiting in receive_packet."""
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._closed or (not self._rx and self._waiting > 0), timeout=timeout
            )
        if not ok:
            logger.warning("cflib did not consume the simulated packets within %.1f s", timeout)
        return ok
