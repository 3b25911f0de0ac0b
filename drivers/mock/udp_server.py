"""The simulated Crazyflie over UDP, for cflib's stock ``udp://host:port`` driver.

Wire format (cflib ``udpdriver``): one CRTP packet per datagram, the header byte
``(port << 4) | 0x0C | channel`` followed by up to 30 payload bytes. A lone ``0xFF``
datagram is cflib's scan probe and is answered with ``0xFF``.

Sessions: the first client to send a packet owns the vehicle until it falls silent for
``session_timeout_s`` (a connected cflib pings ten times a second); datagrams from any
other address are refused (counted, logged once per address). The last 64 datagrams of
the latest refused address are kept and replayed when it gets the session, so a client
that reconnects right after closing connects about a second later instead of never. With
``allow_clients=True`` every client is served and answers go to the last one that sent.

A reader thread only moves datagrams from the socket into a bounded queue (the socket's
receive buffer is enlarged too), so a burst of back-to-back packets, such as cflib's link
bandwidth test, is not dropped by the kernel while the simulation holds its lock; a
sender thread paces the answers (:meth:`UdpCrazyflieServer._send`) so that the client's
own receive buffer does not overflow either.

Real time by default. With ``lockstep=True`` the low-level setpoint stream is the clock
while it has control: simulated time advances by one control period (10 ms) per setpoint
received (3:0 and 7:0 packets), however long the ground station takes between them. While
no low-level setpoint has control (before the first one, and after
``send_notify_setpoint_stop`` handed over to the high-level commander) there is no
stream to count, so simulated time follows the wall clock, in the same 10 ms steps: a
script that connects, resets the estimator and flies by high-level commands with sleeps
in between sees them flown in real time. The next setpoint takes the clock back.
"""

from __future__ import annotations

import collections
import logging
import queue
import socket
import threading
import time

from groundstation.core.errors import UserInputError
from groundstation.drivers.mock.commander import PRIORITY_CRTP
from groundstation.drivers.mock.crtp import PORT_COMMANDER, PORT_GENERIC, Packet
from groundstation.drivers.mock.engine import SimEngine
from groundstation.drivers.mock.faults import Faults
from groundstation.drivers.mock.firmware import SimulatedCrazyflie

logger = logging.getLogger(__name__)

SCAN_PROBE = b"\xff"
LOCKSTEP_PERIOD_S = 0.01
LOCKSTEP_MAX_CATCH_UP_S = 0.1  # [s] of wall time made up at once (a starved process slows down)
SOCKET_BUFFER_BYTES = 4 << 20
QUEUE_DATAGRAMS = 8192  # a bound on what a flood can make us hold
MAX_DATAGRAM = 64  # CRTP: 1 header byte + at most 30 payload bytes
SESSION_TIMEOUT_S = 1.0
CANDIDATE_BACKLOG = 64  # datagrams of a waiting newcomer kept for when it gets the session
DOWNLINK_RATE = 2000.0  # [datagrams/s] answers and log data to the client
DOWNLINK_BURST = 64


class UdpCrazyflieServer:
    """Serve one simulated Crazyflie on ``host:port`` (UDP)."""

    def __init__(
        self,
        port: int = 19850,
        *,
        host: str = "127.0.0.1",
        lockstep: bool = False,
        faults: Faults | None = None,
        allow_clients: bool = False,
        session_timeout_s: float = SESSION_TIMEOUT_S,
        storage: dict[str, bytes] | None = None,
        position: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        if not 0 <= port <= 65535:  # 0: any free port
            raise UserInputError(f"--port {port} is not a UDP port; give 1..65535, e.g. 19850")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, SOCKET_BUFFER_BYTES)
            except OSError:  # capped by the system; the reader thread still drains it
                pass
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise UserInputError(
                f"cannot listen on udp://{host}:{port} ({exc.strerror}); choose a free port "
                "with --port (cflib scans 19850-19859)"
            ) from None
        self.host, self.port = host, self.sock.getsockname()[1]
        faults = faults or Faults()
        self.lockstep = lockstep or faults.lockstep
        self.allow_clients = allow_clients
        self.session_timeout_s = session_timeout_s
        self.sim = SimulatedCrazyflie(faults, storage=storage, position=position)
        self.engine = SimEngine(self.sim, self._deliver, lockstep=self.lockstep)
        self.engine.on_reboot = self._rebooted
        self._client: tuple[str, int] | None = None
        self._last_seen = 0.0
        self._refused: set[tuple[str, int]] = set()
        self._candidate: tuple[tuple[str, int], collections.deque[bytes]] | None = None
        self.refused_datagrams = 0
        self.dropped_datagrams = 0
        self._queue: queue.Queue[tuple[bytes, tuple[str, int]]] = queue.Queue(QUEUE_DATAGRAMS)
        self._out: queue.Queue[tuple[bytes, tuple[str, int]]] = queue.Queue(QUEUE_DATAGRAMS)
        self._stop = threading.Event()
        self._wall_credit = 0.0  # [s] wall time not yet simulated (lock-step, no setpoints)
        self._last_wall = time.monotonic()

    @property
    def uri(self) -> str:
        return f"udp://{self.host}:{self.port}"

    @property
    def client(self) -> tuple[str, int] | None:
        """The address the session is bound to (None: free)."""
        return self._client

    def _rebooted(self, sim: SimulatedCrazyflie) -> None:
        self.sim = sim

    def _deliver(self, pkt: Packet) -> None:
        port, channel, data = pkt
        client = self._client
        if client is None:
            return
        try:
            self._out.put_nowait((bytes([(port << 4) | 0x0C | (channel & 0x03)]) + data, client))
        except queue.Full:
            self.dropped_datagrams += 1

    def _send(self) -> None:
        """Bounded queue → socket at most ``DOWNLINK_RATE`` datagrams a second.

        cflib's UDP driver keeps the system's default receive buffer (about 270 small
        datagrams on Linux) and drains it from a Python thread; a burst of answers faster
        than that thread gets the GIL overflows it, and the kernel drops the rest. A real
        link is paced too (a Crazyradio carries about 1000 packets a second each way)."""
        budget, last = float(DOWNLINK_BURST), time.monotonic()
        while not self._stop.is_set():
            try:
                datagram, client = self._out.get(timeout=0.2)
            except queue.Empty:
                continue
            now = time.monotonic()
            budget = min(float(DOWNLINK_BURST), budget + (now - last) * DOWNLINK_RATE)
            last = now
            if budget < 1.0:
                time.sleep((1.0 - budget) / DOWNLINK_RATE)
                budget, last = 1.0, time.monotonic()
            budget -= 1.0
            try:
                self.sock.sendto(datagram, client)
            except OSError as exc:  # client went away; keep serving
                logger.debug("sendto %s failed: %s", client, exc)

    def _admit(self, datagram: bytes, addr: tuple[str, int]) -> bool:
        """Whether ``addr`` may talk to the vehicle (binding a free session to it)."""
        now = time.monotonic()
        if self.allow_clients:
            self._client, self._last_seen = addr, now
            return True
        self._expire(now)
        if self._client is None:
            self._client = addr
            logger.info("udp://%s:%d: session bound to %s:%d", self.host, self.port, *addr)
        if addr == self._client:
            self._last_seen = now
            return True
        self.refused_datagrams += 1
        # the latest newcomer's packets are kept (bounded) and replayed if it gets the
        # session: cflib sends its connection requests once over UDP, so a client that
        # reconnects right after closing would otherwise wait forever
        if self._candidate is None or self._candidate[0] != addr:
            self._candidate = (addr, collections.deque(maxlen=CANDIDATE_BACKLOG))
        self._candidate[1].append(datagram)
        if addr not in self._refused and len(self._refused) < 1024:
            self._refused.add(addr)
            logger.warning(
                "udp://%s:%d: refused %s:%d, the vehicle is in a session with %s:%d "
                "until it is silent for %.1f s (start sim-cf with --allow-clients to serve "
                "several)",
                self.host, self.port, *addr, *self._client, self.session_timeout_s,
            )  # fmt: skip
        return False

    def _expire(self, now: float) -> None:
        """End a silent session; the waiting newcomer, if any, takes it over."""
        if self._client is None or now - self._last_seen <= self.session_timeout_s:
            return
        logger.info("udp://%s:%d: session of %s:%d ended (silent)", self.host, self.port,
                    *self._client)  # fmt: skip
        self._client = None
        candidate, self._candidate = self._candidate, None
        if candidate is not None:
            addr, backlog = candidate
            self._client, self._last_seen = addr, now
            logger.info("udp://%s:%d: session bound to %s:%d", self.host, self.port, *addr)
            for datagram in backlog:
                self.handle_datagram(datagram, addr)

    def handle_datagram(self, datagram: bytes, addr: tuple[str, int]) -> None:
        if datagram == SCAN_PROBE:
            self.sock.sendto(SCAN_PROBE, addr)
            return
        if not datagram or len(datagram) > 31 or not self._admit(datagram, addr):
            return
        header = datagram[0]
        port, channel = (header >> 4) & 0x0F, header & 0x03
        self.engine.uplink(port, channel, datagram[1:])
        if self.lockstep and channel == 0 and port in (PORT_COMMANDER, PORT_GENERIC):
            self.engine.advance(self.sim.t + LOCKSTEP_PERIOD_S)

    def follow_wall_clock(self, now: float) -> None:
        """Lock-step while no low-level setpoint has control (the commander's priority is
        not the CRTP one): advance by the wall time since the previous call (``now``,
        ``time.monotonic()``) in 10 ms steps, at most ``LOCKSTEP_MAX_CATCH_UP_S`` at once."""
        elapsed = min(max(0.0, now - self._last_wall), LOCKSTEP_MAX_CATCH_UP_S)
        self._last_wall = now
        if not self.lockstep or self.sim.commander.priority == PRIORITY_CRTP:
            self._wall_credit = 0.0
            return
        self._wall_credit += elapsed
        while self._wall_credit >= LOCKSTEP_PERIOD_S - 1e-9:
            self._wall_credit -= LOCKSTEP_PERIOD_S
            self.engine.advance(self.sim.t + LOCKSTEP_PERIOD_S)

    def _read(self) -> None:
        """Socket → bounded queue, as fast as the datagrams come."""
        while not self._stop.is_set():
            try:
                datagram, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                break
            try:
                self._queue.put_nowait((datagram, addr))
            except queue.Full:
                self.dropped_datagrams += 1

    def serve_forever(self) -> None:
        """Answer datagrams until :meth:`stop` (or KeyboardInterrupt in the caller)."""
        self.engine.start()
        self.sock.settimeout(0.2)
        reader = threading.Thread(target=self._read, name=f"SimCfUdpIn{self.port}", daemon=True)
        sender = threading.Thread(target=self._send, name=f"SimCfUdpOut{self.port}", daemon=True)
        reader.start()
        sender.start()
        # lock-step: wake every period, for the wall clock while no setpoint stream has control
        wait = LOCKSTEP_PERIOD_S if self.lockstep else 0.2
        try:
            while not self._stop.is_set():
                try:
                    datagram, addr = self._queue.get(timeout=wait)
                except queue.Empty:
                    self._expire(time.monotonic())
                else:
                    self.handle_datagram(datagram, addr)
                if self.lockstep:
                    self.follow_wall_clock(time.monotonic())
        finally:
            self._stop.set()
            reader.join(timeout=1.0)
            sender.join(timeout=1.0)
            self.engine.stop()

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.stop()
        self.engine.stop()
        self.sock.close()
