"""The simulated Crazyflie's radio side: its nRF51 (Enhanced ShockBurst receiver) and the
STM32's radio link, as a Crazyradio sees them (docs/radio.md).

A :class:`RadioVehicle` is one simulated Crazyflie (:class:`SimulatedCrazyflie` in real
time, its :class:`SimEngine`) listening on one channel, data rate and address. For every
packet the dongle sends it, :meth:`RadioVehicle.receive` returns the acknowledgement's
payload, following the Crazyflie 2.x firmware:

- nRF51 (``crazyflie2-nrf-firmware`` ``src/esb.c``, ``esbInterruptHandler`` and
  ``setupTx``): every packet to its address is acknowledged; the ack payload is the head
  of the nRF's TX queue (7 packets), or an empty ack ``[0xF3 | down<<2]`` when nothing is
  queued. Safelink: the service packet ``[0xFF, 0x05, on]`` is echoed back and resets
  both 1-bit counters; with safelink on, bit 3 of the header is the uplink counter (a
  repeated bit is a retransmission: acked, not forwarded) and bit 2 the downlink counter
  (a repeated bit means the host missed the last ack: the same payload is sent again).
  Bootloader-channel packets ``[0xF3, 0xFE, …]`` (cflib's power switch) are acked at once
  without the counters. Every other packet, null packets ``[0xFF]`` included, goes to the
  STM32 (``src/main.c``: ``SYSLINK_RADIO_RAW``).
- STM32 (``crazyflie-firmware`` ``src/hal/src/radiolink.c``,
  ``radiolinkSyslinkDispatch``; ``src/modules/src/crtp.c``): each packet received from
  the radio lets one queued downlink packet go to the nRF ("if a radio packet is received,
  one can be sent"), dropped if the nRF's queue is full. The CRTP TX queue holds 200
  packets; log data that finds it full is dropped (``log.c``: logging is not guaranteed).

So the downlink rides on the uplink: a vehicle gets at most one packet down per packet up,
and the answer to a request leaves in the ack of a later packet.
"""

from __future__ import annotations

import collections
import logging
import threading
from dataclasses import dataclass

from groundstation.drivers.mock.crtp import PORT_COMMANDER, PORT_GENERIC, PORT_LOG, Packet
from groundstation.drivers.mock.engine import SimEngine
from groundstation.drivers.mock.firmware import SimulatedCrazyflie

logger = logging.getLogger(__name__)

NRF_TX_QUEUE = 7
"""Downlink packets the nRF51 holds (esb.c TXQ_LEN = 8, a ring buffer that keeps one slot free)."""
CRTP_TX_QUEUE = 200
"""Downlink packets the STM32's CRTP layer holds (crtp.c CRTP_TX_QUEUE_SIZE)."""
LOG_DATA_CHANNEL = 2
SAFELINK = 0x05  # [0xFF, 0x05, on]: the safelink service packet
BOOTLOADER = 0xFE  # [0xFF, 0xFE, …]: the nRF's own channel (power switch, warm boot)
NULL_HEADER = 0xF3  # port 15, channel 3 with the link bits masked
UP_BIT, DOWN_BIT = 0x08, 0x04


@dataclass
class NrfCounters:
    """What one simulated Crazyflie's radio side saw [packets]."""

    received: int = 0  # packets acked
    forwarded: int = 0  # packets handed to the STM32
    setpoints: int = 0  # of those, setpoints (commander and generic commander ports)
    duplicates: int = 0  # safelink retransmissions acked but not forwarded
    downlink: int = 0  # ack payloads carrying a CRTP packet
    empty_acks: int = 0
    log_dropped: int = 0  # log data dropped on a full CRTP TX queue
    nrf_dropped: int = 0  # downlink dropped on a full nRF TX queue


class RadioVehicle:
    """One simulated Crazyflie on the air: channel, data rate, address and its firmware."""

    def __init__(self, channel: int, data_rate: str, address: str, sim: SimulatedCrazyflie) -> None:
        self.channel = channel
        self.data_rate = data_rate
        self.address = address  # 10 hex digits, upper case, as in the radio URI
        self.sim = sim
        self.counters = NrfCounters()
        self._lock = threading.Lock()
        self._stm32: collections.deque[Packet] = collections.deque()
        self._nrf: collections.deque[bytes] = collections.deque()
        self._safelink = False
        self._up = 1
        self._down = 1
        self._service: bytes | None = None
        self._last: str = "ack"  # what the last ack carried: "ack", "service" or "queue"
        self._last_payload = b""
        self.engine = SimEngine(sim, self._from_stm32, lockstep=False)
        self.engine.on_reboot = lambda new: setattr(self, "sim", new)

    @property
    def key(self) -> tuple[int, str, str]:
        return (self.channel, self.data_rate, self.address)

    def start(self) -> None:
        self.engine.start()

    def stop(self) -> None:
        self.engine.stop()

    # -- the STM32 side --------------------------------------------------------------------
    def _from_stm32(self, pkt: Packet) -> None:
        """A CRTP packet the firmware sends (answer or log data): into the CRTP TX queue."""
        with self._lock:
            if len(self._stm32) >= CRTP_TX_QUEUE:
                if pkt[0] == PORT_LOG and pkt[1] == LOG_DATA_CHANNEL:
                    self.counters.log_dropped += 1
                    return
                # an answer: the firmware's task would block until there is room
            self._stm32.append(pkt)

    def _stm32_to_nrf(self) -> None:
        """radiolink.c: one radio packet in lets one queued packet go to the nRF."""
        if not self._stm32:
            return
        port, channel, data = self._stm32.popleft()
        if len(self._nrf) >= NRF_TX_QUEUE:
            self.counters.nrf_dropped += 1
            return
        self._nrf.append(bytes([(port << 4) | 0x0C | (channel & 0x03)]) + bytes(data))

    # -- the nRF side ----------------------------------------------------------------------
    def _next_ack(self, *, retry: bool) -> bytes:
        """esb.c setupTx: the payload of this ack."""
        if retry:
            return self._last_payload
        if self._last == "queue" and self._nrf:
            self._nrf.popleft()  # the host got the last one: it leaves the queue
        if self._last == "service":
            self._service = None
        if self._service is not None:
            payload, self._last = self._service, "service"
        elif self._nrf:
            head = self._nrf[0]
            if self._safelink:
                head = bytes([(head[0] & 0xF3) | (self._down << 2)]) + head[1:]
            payload, self._last = head, "queue"
        else:
            payload, self._last = bytes([NULL_HEADER | (self._down << 2)]), "ack"
        self._last_payload = payload
        return payload

    def receive(self, packet: bytes) -> bytes:
        """A packet to this vehicle's address arrived: returns the ack payload."""
        if not packet:
            return b""
        with self._lock:
            self.counters.received += 1
            header = packet[0]
            link = (header & 0xF3) == NULL_HEADER
            if link and len(packet) == 3 and packet[1] == SAFELINK:
                self._safelink = bool(packet[2])
                self._service = bytes(packet[:3])
                ack = self._next_ack(retry=False)
                self._up = self._down = 1
                return self._count(ack)
            if link and len(packet) > 2 and packet[1] == BOOTLOADER:
                ack = self._next_ack(retry=False)
                forward = True
            else:
                forward = not self._safelink or (header & UP_BIT) != self._up << 3
                if forward:
                    self._up = 1 - self._up
                else:
                    self.counters.duplicates += 1
                fresh = not self._safelink or (header & DOWN_BIT) != self._down << 2
                if fresh:
                    self._down = 1 - self._down
                ack = self._next_ack(retry=not fresh)
            ack = self._count(ack)
        if forward:
            self.counters.forwarded += 1
            port, channel = header >> 4, header & 0x03
            if port in (PORT_COMMANDER, PORT_GENERIC):
                self.counters.setpoints += 1
            # the STM32 answers into its TX queue (engine → _from_stm32) ...
            self.engine.uplink(port, channel, bytes(packet[1:]))
            with self._lock:  # ... and one queued packet moves on to the nRF
                self._stm32_to_nrf()
        return ack

    def _count(self, ack: bytes) -> bytes:
        if len(ack) == 1 and (ack[0] & 0xF3) == NULL_HEADER:
            self.counters.empty_acks += 1
        else:
            self.counters.downlink += 1
        return ack
