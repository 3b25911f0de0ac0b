"""Simulated Crazyradio PA dongles under pyusb, with simulated Crazyflies on the air.

cflib's radio driver (``cflib/crtp/radiodriver.py``: one ``_SharedRadio`` thread per
dongle, each link's channel, address and data rate set before each of its packets) and
``cflib/drivers/crazyradio.py`` run unchanged: :class:`SimulatedRadios` makes
``usb.core.find`` return pyusb ``Device`` objects (VID 0x1915, PID 0x7777) on a pyusb
backend of its own, so pyusb's real ``Device`` code runs too. The dongle follows the
Crazyradio firmware's USB protocol (``crazyradio-firmware`` ``firmware/src/main.c``,
``legacyRun`` and the vendor requests; ``radio.c``):

- vendor control requests: ``0x01`` channel (wValue), ``0x02`` address (5 data bytes,
  in the URI's order), ``0x03`` data rate (0 = 250K, 1 = 1M, 2 = 2M), ``0x04`` power,
  ``0x05`` ARD (``0x80 | n``: long enough for an ``n``-byte ack payload; else steps of
  250 µs), ``0x06`` ARC, ``0x10`` ack enable, ``0x20`` continuous carrier;
- a packet written to bulk endpoint 1 is sent; bulk endpoint 0x81 then returns the ack
  status byte (bit 0 acked, bit 1 power detector, bits 4–7 retries) and the ack payload;
  status ``0`` with nothing after it when no vehicle acked within ARC retries.

A packet reaches the one simulated Crazyflie (:class:`groundstation.drivers.mock.nrf
.RadioVehicle`) whose channel, data rate and address match; with none, no ack. The air is
shared: every dongle reaches every vehicle. Each transfer takes the time
:func:`exchange_time` gives (USB, radio settling, airtime, retries); a dongle's transfers
follow one another on its own time line, slept in real time, so several links on one
dongle share its packet rate as on the hardware (docs/radio.md).
"""

from __future__ import annotations

import array
import logging
import math
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import usb.core
from usb.backend import IBackend

from groundstation.drivers.mock.faults import parse_mock_uri
from groundstation.drivers.mock.firmware import SimulatedCrazyflie
from groundstation.drivers.mock.nrf import RadioVehicle

logger = logging.getLogger(__name__)

VID, PID = 0x1915, 0x7777
BCD_DEVICE = 0x0053
"""Crazyradio PA firmware 0.53 (cflib reads the version from bcdDevice; ARC needs >= 0.4)."""
DATA_RATES = ("250K", "1M", "2M")  # the firmware's data rate codes 0, 1, 2
BIT_RATE = {"250K": 250e3, "1M": 1e6, "2M": 2e6}  # [bit/s]

USB_ROUND_TRIP_S = 0.45e-3
"""[s] USB full-speed part of one exchange (bulk OUT, then bulk IN with the ack): chosen so
that a null packet and an empty ack at 2M take 0.79 ms in all (:func:`exchange_time`), the
1 274 packets/s Bitcraze measured for one Crazyflie on one radio (crazyradio2-firmware
issue #23, its benchmark table)."""
CONTROL_TRANSFER_S = 1.0e-3
"""[s] one vendor control request (cflib sends one whenever the next packet is for a link
with another channel, address or data rate): one USB full-speed frame; an estimate, Bitcraze
state that these setup requests are slow but publish no time for them (docs/radio.md)."""
SETTLE_S = 130e-6
"""[s] nRF24L01+ TX/RX settling before each transmission (datasheet, Tstby2a)."""
ESB_OVERHEAD_BITS = 8 * (1 + 5 + 2) + 9
"""Enhanced ShockBurst framing around a payload: preamble, 5-byte address, 2-byte CRC
[bytes] and the 9-bit packet control field."""
ARD_STEPS = {"250K": (0, 0, 8, 16, 24, 32), "1M": (15, 32), "2M": (5, 32)}
"""Ack payload bytes that fit each 250 µs step of the retransmit delay (radio.c ardStep)."""
CATCH_UP_S = 20e-3
"""[s] how far a dongle's time line may lag the wall clock and still be caught up: the
simulation shares the host's cores with cflib, and a thread that wakes late (a loaded
machine) then runs its transfers back to back until it is on time again, so the packet
rate stays the modelled one on average."""
UNPLUGGED_TIMEOUT_S = 1.0
"""[s] a transfer on a dongle whose simulation ended waits cflib's USB timeout, then fails."""

SET_RADIO_CHANNEL, SET_RADIO_ADDRESS, SET_DATA_RATE, SET_RADIO_POWER = 0x01, 0x02, 0x03, 0x04
SET_RADIO_ARD, SET_RADIO_ARC, ACK_ENABLE, SET_CONT_CARRIER = 0x05, 0x06, 0x10, 0x20
GET_DESCRIPTOR, DESC_STRING = 0x06, 0x03
TYPE_VENDOR = 0x40
EP_OUT, EP_IN = 0x01, 0x81


def airtime(payload_bytes: int, data_rate: str) -> float:
    """[s] one ESB packet with ``payload_bytes`` of payload on the air."""
    return (ESB_OVERHEAD_BITS + 8 * payload_bytes) / BIT_RATE[data_rate]


def retransmit_delay(ard: int, data_rate: str) -> float:
    """[s] the nRF24's auto retransmit delay for the firmware's ARD setting."""
    if ard & 0x80:
        n = min(ard & 0x7F, 32)
        steps = ARD_STEPS[data_rate]
        step = next((i for i, fits in enumerate(steps) if fits >= n), len(steps) - 1)
    else:
        step = ard & 0x0F
    return (step + 1) * 250e-6


def exchange_time(
    up_bytes: int, ack_bytes: int | None, data_rate: str, *, arc: int = 3, ard: int = 0xA0
) -> float:
    """[s] one packet out and its ack back through the dongle: USB, settling, airtime.

    ``ack_bytes`` is the ack's payload length, ``None`` when nothing acked: the dongle
    then sends ``1 + arc`` times, waiting the retransmit delay after each.
    """
    send = SETTLE_S + airtime(up_bytes, data_rate)
    if ack_bytes is None:
        return USB_ROUND_TRIP_S + (1 + arc) * (send + retransmit_delay(ard, data_rate))
    return USB_ROUND_TRIP_S + send + SETTLE_S + airtime(ack_bytes, data_rate)


@dataclass
class DongleCounters:
    """What one simulated Crazyradio did."""

    exchanges: int = 0  # packets sent (bulk OUT + IN)
    acked: int = 0
    not_acked: int = 0
    control: int = 0  # vendor control requests
    busy_s: float = 0.0  # [s] modelled USB and radio time


@dataclass
class SimulatedCrazyradio:
    """One dongle: its radio settings and its time line."""

    index: int
    air: SimulatedRadios
    serial: str = ""
    channel: int = 2
    address: str = "E7E7E7E7E7"
    data_rate: str = "2M"
    arc: int = 3
    ard: int = 0xA0
    ack: bool = True
    counters: DongleCounters = field(default_factory=DongleCounters)
    _pending: bytes | None = None
    _free_at: float = 0.0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def _pace(self, cost: float) -> None:
        """Take ``cost`` seconds of this dongle's time line; sleep until it has passed."""
        now = time.monotonic()
        start = max(self._free_at, now - CATCH_UP_S)
        self._free_at = start + cost
        self.counters.busy_s += cost
        if self._free_at > now:
            time.sleep(self._free_at - now)

    def control(self, request: int, value: int, data: bytes) -> None:
        self.counters.control += 1
        if request == SET_RADIO_CHANNEL:
            self.channel = value
        elif request == SET_RADIO_ADDRESS:
            self.address = data[:5].hex().upper()
        elif request == SET_DATA_RATE:
            self.data_rate = DATA_RATES[value] if value < len(DATA_RATES) else "2M"
        elif request == SET_RADIO_ARD:
            self.ard = value
        elif request == SET_RADIO_ARC:
            self.arc = value & 0x0F
        elif request == ACK_ENABLE:
            self.ack = bool(value)
        self._pace(CONTROL_TRANSFER_S)

    def write(self, data: bytes) -> None:
        self._pending = bytes(data[:32])

    def read(self) -> bytes:
        """The ack status and payload of the packet written last."""
        packet, self._pending = self._pending, None
        if packet is None:
            raise usb.core.USBTimeoutError("no packet was written", errno=110)
        vehicle = self.air.vehicle_at(self.channel, self.data_rate, self.address)
        self.counters.exchanges += 1
        if not self.ack:  # a broadcast: sent once, no ack, no answer on USB
            if vehicle is not None:
                vehicle.receive(packet)
            self._pace(USB_ROUND_TRIP_S + SETTLE_S + airtime(len(packet), self.data_rate))
            raise usb.core.USBTimeoutError("no ack expected", errno=110)
        if vehicle is None:
            self.counters.not_acked += 1
            self._pace(exchange_time(len(packet), None, self.data_rate, arc=self.arc, ard=self.ard))
            return b"\x00"
        payload = vehicle.receive(packet)
        self.counters.acked += 1
        self._pace(exchange_time(len(packet), len(payload), self.data_rate))
        return bytes([0x01]) + payload  # acked at the first try, no power detected


class _Backend(IBackend):
    """The pyusb backend of the simulated dongles (pyusb's Device calls these)."""

    def __init__(self, air: SimulatedRadios) -> None:
        self.air = air

    def enumerate_devices(self) -> Iterator[SimulatedCrazyradio]:
        yield from self.air.dongles

    def get_device_descriptor(self, dev: SimulatedCrazyradio) -> Any:
        return SimpleNamespace(
            bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0, bDeviceSubClass=0,
            bDeviceProtocol=0, bMaxPacketSize0=32, idVendor=VID, idProduct=PID,
            bcdDevice=BCD_DEVICE, iManufacturer=1, iProduct=2, iSerialNumber=3,
            bNumConfigurations=1, address=dev.index + 1, bus=1, port_number=dev.index + 1,
            port_numbers=(dev.index + 1,), speed=2,
        )  # fmt: skip

    def get_configuration_descriptor(self, dev: SimulatedCrazyradio, config: int) -> Any:
        return SimpleNamespace(
            bLength=9, bDescriptorType=2, wTotalLength=32, bNumInterfaces=1,
            bConfigurationValue=1, iConfiguration=0, bmAttributes=0x80, bMaxPower=50,
            extra_descriptors=[],
        )  # fmt: skip

    def get_interface_descriptor(self, dev: Any, intf: int, alt: int, config: int) -> Any:
        return SimpleNamespace(
            bLength=9, bDescriptorType=4, bInterfaceNumber=0, bAlternateSetting=0,
            bNumEndpoints=2, bInterfaceClass=0xFF, bInterfaceSubClass=0,
            bInterfaceProtocol=0, iInterface=0, extra_descriptors=[],
        )  # fmt: skip

    def get_endpoint_descriptor(self, dev: Any, ep: int, intf: int, alt: int, config: int) -> Any:
        return SimpleNamespace(
            bLength=7, bDescriptorType=5, bEndpointAddress=(EP_IN, EP_OUT)[ep],
            bmAttributes=0x02, wMaxPacketSize=64, bInterval=6, bRefresh=0, bSynchAddress=0,
            extra_descriptors=[],
        )  # fmt: skip

    def open_device(self, dev: SimulatedCrazyradio) -> SimulatedCrazyradio:
        return dev

    def close_device(self, dev_handle: SimulatedCrazyradio) -> None:
        pass

    def set_configuration(self, dev_handle: SimulatedCrazyradio, config_value: int) -> None:
        pass

    def get_configuration(self, dev_handle: SimulatedCrazyradio) -> int:
        return 1

    def claim_interface(self, dev_handle: SimulatedCrazyradio, intf: int) -> None:
        pass

    def release_interface(self, dev_handle: SimulatedCrazyradio, intf: int) -> None:
        pass

    def reset_device(self, dev_handle: SimulatedCrazyradio) -> None:
        pass

    def _live(self, dev: SimulatedCrazyradio) -> None:
        if not self.air.active:  # the simulation ended: the dongle is gone
            time.sleep(UNPLUGGED_TIMEOUT_S)
            raise usb.core.USBError("the simulated Crazyradio is unplugged", errno=19)

    def bulk_write(self, dev_handle: SimulatedCrazyradio, ep: int, intf: int, data, timeout):
        self._live(dev_handle)
        with dev_handle._lock:
            dev_handle.write(bytes(data))
        return len(data)

    def bulk_read(self, dev_handle: SimulatedCrazyradio, ep: int, intf: int, buff, timeout):
        self._live(dev_handle)
        with dev_handle._lock:
            answer = dev_handle.read()
        n = min(len(answer), len(buff))
        buff[:n] = array.array("B", answer[:n])
        return n

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        self._live(dev_handle)
        if bmRequestType & 0x60 == TYPE_VENDOR and not bmRequestType & 0x80:
            with dev_handle._lock:
                dev_handle.control(bRequest, wValue, bytes(data))
            return len(data)
        if bmRequestType & 0x80 and bRequest == GET_DESCRIPTOR and wValue >> 8 == DESC_STRING:
            index = wValue & 0xFF
            if index == 0:
                body = (0x0409).to_bytes(2, "little")  # English (US)
            else:
                text = {1: "Bitcraze AB", 2: "Crazyradio PA (simulated)"}.get(
                    index, dev_handle.serial
                )
                body = text.encode("utf-16-le")
            desc = bytes([2 + len(body), DESC_STRING]) + body
            n = min(len(desc), len(data))
            data[:n] = array.array("B", desc[:n])
            return n
        raise usb.core.USBError(f"request 0x{bRequest:02x} is not emulated", errno=32)


_ACTIVE: SimulatedRadios | None = None
_LAST: SimulatedRadios | None = None
_ACTIVE_LOCK = threading.Lock()
_REAL_FIND = usb.core.find


def _find(*args: Any, **kwargs: Any) -> Any:
    """``usb.core.find``: the simulated Crazyradios while a simulation is on."""
    air = _ACTIVE
    if air is not None and kwargs.get("idVendor") == VID and kwargs.get("idProduct") == PID:
        kwargs["backend"] = air.backend
    return _REAL_FIND(*args, **kwargs)


@dataclass(frozen=True)
class VehicleSpec:
    """A simulated Crazyflie's radio settings and where it boots."""

    channel: int  # 0–125
    data_rate: str  # "250K", "1M", "2M"
    address: str  # 10 hex digits, upper case
    position: tuple[float, float] = (0.0, 0.0)  # [m, world] where it boots


class SimulatedRadios:
    """``dongles`` simulated Crazyradios and a simulated Crazyflie per :class:`VehicleSpec`,
    for as long as the ``with`` block runs (one such simulation per process at a time)."""

    def __init__(self, dongles: int, vehicles: Sequence[VehicleSpec]) -> None:
        keys = [(v.channel, v.data_rate, v.address) for v in vehicles]
        if len(set(keys)) != len(keys):
            raise ValueError("two simulated Crazyflies share a channel, data rate and address")
        self.backend = _Backend(self)
        self.dongles = [
            SimulatedCrazyradio(index=i, air=self, serial=f"SIM{i:07d}") for i in range(dongles)
        ]
        self.specs = tuple(vehicles)
        self.vehicles: list[RadioVehicle] = []
        self._by_key: dict[tuple[int, str, str], RadioVehicle] = {}
        self.active = False
        self.started_s = math.nan  # [s, monotonic] when the simulation was entered
        self.ended_s = math.nan  # [s, monotonic] when it ended

    @property
    def duration_s(self) -> float:
        """[s] how long the simulation ran (so far)."""
        end = time.monotonic() if self.active else self.ended_s
        return end - self.started_s

    def vehicle_at(self, channel: int, data_rate: str, address: str) -> RadioVehicle | None:
        return self._by_key.get((channel, data_rate, address))

    def simulated_crazyflie(self, i: int) -> SimulatedCrazyflie:
        """The i-th vehicle's firmware (its true state in ``.true_state()``, ``.quad``)."""
        return self.vehicles[i].sim

    def __enter__(self) -> SimulatedRadios:
        global _ACTIVE, _LAST
        with _ACTIVE_LOCK:
            if _ACTIVE is not None:
                raise RuntimeError("a radio simulation is already running in this process")
            for k, spec in enumerate(self.specs):
                x, y = spec.position
                faults = parse_mock_uri(f"mock://{k}?x={x:g}&y={y:g}")
                sim = SimulatedCrazyflie(faults.faults, storage={}, position=faults.position)
                vehicle = RadioVehicle(spec.channel, spec.data_rate, spec.address, sim)
                self.vehicles.append(vehicle)
                self._by_key[vehicle.key] = vehicle
                vehicle.start()
            self.active = True
            self.started_s = time.monotonic()
            _ACTIVE = _LAST = self
            usb.core.find = _find
        return self

    def __exit__(self, *exc: object) -> None:
        global _ACTIVE
        with _ACTIVE_LOCK:
            self.active = False
            self.ended_s = time.monotonic()
            _ACTIVE = None
            usb.core.find = _REAL_FIND
        for vehicle in self.vehicles:
            vehicle.stop()


def last_simulation() -> SimulatedRadios | None:
    """The radio simulation entered last (running or ended): its vehicles' true states."""
    return _LAST


def simulation_for(
    uris: Sequence[str],
    grounds: Sequence[tuple[float, float]],
    crazyflies: Sequence[str] = (),
) -> SimulatedRadios:
    """The simulated radios for a flight's radio URIs (``fly --sim-radio``), not yet entered.

    As many Crazyradios as the URIs number (``radio://1/…`` needs two); a simulated
    Crazyflie behind each URI, booted at the ground point of its vehicle, or, with
    ``crazyflies`` (radio URIs: their channel, data rate and address), those instead, the
    i-th at the i-th vehicle's ground point. A URI with no Crazyflie behind it then fails as
    in the lab (no ack: cflib loses the link). Bad input raises :class:`UserInputError`.
    """
    from groundstation.core.errors import UserInputError
    from groundstation.drivers.uri import RadioUri, parse_uri

    def radio(uri: str, where: str) -> RadioUri:
        target = parse_uri(uri, where=where).target
        if not isinstance(target, RadioUri):
            raise UserInputError(
                f"{where} {uri!r}: --sim-radio simulates Crazyradios and flies radio:// URIs "
                "only; give radio://I/C/R/A (or fly mock:// without --sim-radio)"
            )
        if target.interface is None:
            raise UserInputError(
                f"{where} {uri!r}: the simulated Crazyradios have no serial numbers; name the "
                "radio by its number, e.g. radio://0/80/2M/E7E7E7E701"
            )
        return target

    links = [radio(u, "--uri") for u in uris]
    if crazyflies and len(crazyflies) > len(grounds):
        raise UserInputError(
            f"--sim-crazyflie given {len(crazyflies)} times for {len(grounds)} vehicle(s): the "
            "i-th simulated Crazyflie boots where the i-th vehicle stands; give at most one "
            "per vehicle"
        )
    behind = [radio(u, "--sim-crazyflie") for u in crazyflies] if crazyflies else links
    specs = [
        VehicleSpec(t.channel, t.data_rate, t.address, (float(g[0]), float(g[1])))
        for t, g in zip(behind, grounds, strict=False)
    ]
    keys = [(s.channel, s.data_rate, s.address) for s in specs]
    for i, key in enumerate(keys):
        if key in keys[:i]:
            raise UserInputError(
                f"--sim-crazyflie {crazyflies[i]!r}: another simulated Crazyflie already has "
                f"channel {key[0]}, {key[1]}, address {key[2]}; give each its own address"
            )
    return SimulatedRadios(max(t.interface or 0 for t in links) + 1, specs)
