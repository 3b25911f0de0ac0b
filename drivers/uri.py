"""Link URIs as user input: parsed and checked before anything connects.

The forms cflib 0.1.34 opens (``cflib/crtp/radiodriver.py``, ``udpdriver.py``,
``usbdriver.py``), with what each part may be:

- ``radio://I/C/R/A[?rate_limit=N]``: Crazyradio ``I`` (an interface number of at most nine
  decimal digits, or the radio's serial), channel ``C`` in 0–125, data rate ``R`` one of
  ``250K``, ``1M``, ``2M``, address ``A`` of at most 10 hex digits (5 bytes; cflib pads a
  shorter one with leading zeros); rate and address may be left off (``2M``,
  ``E7E7E7E7E7``), the channel may not (cflib fails on ``radio://0``).
- ``udp://HOST:PORT``: an IPv4 address or a host name (cflib's UDP driver opens an
  ``AF_INET`` socket) and a port in 1–65535.
- ``usb://N``: a Crazyflie on USB, device number ``N``.
- ``mock://N?…``: the simulated Crazyflie and its faults
  (:func:`groundstation.drivers.mock.faults.parse_mock_uri`).

Stricter than cflib where cflib silently does something else: an unknown data rate (cflib
flies 2M), extra path parts and unknown query keys (cflib ignores them) are refused.
Every problem is a :class:`UserInputError` naming the part, its value and the fix.
"""

from __future__ import annotations

import difflib
import ipaddress
import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from urllib.parse import parse_qsl, urlsplit

from groundstation.core.errors import UserInputError
from groundstation.drivers.mock.faults import MockUri, parse_mock_uri


class Scheme(str, Enum):
    """The link drivers a URI can name."""

    RADIO = "radio"
    UDP = "udp"
    USB = "usb"
    MOCK = "mock"


EXAMPLES = (
    "radio://0/80/2M/E7E7E7E7E7 (Crazyradio), udp://127.0.0.1:19850 (a simulator), "
    "mock://0 (in process)"
)
CHANNELS = range(0, 126)
"""Crazyradio channels: 2400 + C MHz, C in 0–125."""
DATA_RATES = ("250K", "1M", "2M")
ADDRESS_HEX_DIGITS = 10
"""A radio address is 5 bytes."""


@dataclass(frozen=True)
class RadioUri:
    """``radio://interface/channel/rate/address``."""

    interface: int | None  # the Crazyradio's number among those plugged in
    serial: str | None  # or the Crazyradio's serial
    channel: int  # 0–125
    data_rate: str  # "250K", "1M" or "2M"
    address: str  # 10 hex digits, upper case, as cflib pads it
    rate_limit: int | None  # [packets/s] cflib's optional rate limit


@dataclass(frozen=True)
class UdpUri:
    """``udp://host:port``."""

    host: str
    port: int


@dataclass(frozen=True)
class UsbUri:
    """``usb://device``."""

    device: int


@dataclass(frozen=True)
class LinkUri:
    """A URI that a link driver here can open, with its parsed parts."""

    text: str
    scheme: Scheme
    target: RadioUri | UdpUri | UsbUri | MockUri


class _Bad:
    def __init__(self, uri: str, where: str) -> None:
        self.uri, self.where = uri, where

    def __call__(self, problem: str) -> UserInputError:
        return UserInputError(f"{self.where} {self.uri!r}: {problem}")


_DIGITS = re.compile(r"[0-9]+")
_HEX = re.compile(r"[0-9A-Fa-f]+")
_SERIAL = re.compile(r"[0-9A-Za-z]+")
_HOST_LABEL = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)")


def _scheme(uri: str, bad: _Bad) -> Scheme:
    known = [s.value for s in Scheme]
    head, sep, rest = uri.partition("://")
    if not sep:
        m = re.match(r"^([A-Za-z]+):/*(.*)$", uri)
        if m and m.group(1).lower() in known:
            fixed = f"{m.group(1).lower()}://{m.group(2)}"
            raise bad(f"the scheme needs two slashes; did you mean {fixed!r}?")
        raise bad(f"not a URI (no 'scheme://'); use {EXAMPLES}")
    if head in known:
        return Scheme(head)
    if head.lower() in known:
        fixed = f"{head.lower()}://{rest}"
        raise bad(f"schemes are lower case; did you mean {fixed!r}?")
    close = difflib.get_close_matches(head.lower(), known, n=1)
    hint = f"did you mean {close[0] + '://' + rest!r}? " if close else ""
    raise bad(f"unknown scheme {head!r}; {hint}use {EXAMPLES}")


def _radio(uri: str, bad: _Bad) -> RadioUri:
    parts = urlsplit(uri)
    if parts.fragment:
        raise bad(f"unexpected '#{parts.fragment}'; a radio URI has no fragment")
    netloc = parts.netloc
    interface: int | None = None
    serial: str | None = None
    if not netloc:
        raise bad("the radio interface is missing; give its number, e.g. radio://0/80/2M")
    if _DIGITS.fullmatch(netloc) and len(netloc) < 10:
        interface = int(netloc)
    elif _SERIAL.fullmatch(netloc):
        serial = netloc.upper()  # cflib looks the radio up by its serial
    else:
        raise bad(
            f"the radio interface {netloc!r} is neither a number (0 for the first Crazyradio) "
            "nor a radio serial; e.g. radio://0/80/2M/E7E7E7E7E7"
        )
    path = parts.path.strip("/")
    fields = path.split("/") if path else []
    if not fields:
        raise bad("the radio channel is missing; give one in 0–125, e.g. radio://0/80/2M")
    if len(fields) > 3:
        raise bad(
            f"unexpected part {'/'.join(fields[3:])!r} after the address; a radio URI is "
            "radio://interface/channel/rate/address"
        )
    channel_text = fields[0]
    if not _DIGITS.fullmatch(channel_text) or int(channel_text) not in CHANNELS:
        raise bad(f"the channel {channel_text!r} must be a whole number in 0–125, e.g. 80")
    data_rate = fields[1] if len(fields) > 1 else "2M"
    if data_rate not in DATA_RATES:
        close = [r for r in DATA_RATES if r.lower() == data_rate.lower()]
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise bad(
            f"the data rate {data_rate!r} is not one of 250K, 1M, 2M; {hint}e.g. radio://0/80/2M"
        )
    address = fields[2] if len(fields) > 2 else "E7E7E7E7E7"
    if not _HEX.fullmatch(address) or len(address) > ADDRESS_HEX_DIGITS:
        raise bad(
            f"the address {address!r} must be at most {ADDRESS_HEX_DIGITS} hex digits "
            "(5 bytes), e.g. E7E7E7E7E7"
        )
    address = address.upper().rjust(ADDRESS_HEX_DIGITS, "0")
    rate_limit: int | None = None
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        if key != "rate_limit":
            raise bad(f"unknown query parameter {key!r}; a radio URI knows rate_limit=N only")
        if not _DIGITS.fullmatch(value) or int(value) < 1:
            raise bad(f"rate_limit={value!r} must be a positive whole number of packets per second")
        rate_limit = int(value)
    return RadioUri(
        interface=interface,
        serial=serial,
        channel=int(channel_text),
        data_rate=data_rate,
        address=address,
        rate_limit=rate_limit,
    )


def _host_ok(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).version == 4
    except ValueError:
        pass
    if len(host) > 253 or re.fullmatch(r"[0-9.]+", host):
        return False  # an all-numeric name is a malformed IPv4 address
    return all(_HOST_LABEL.fullmatch(label) for label in host.rstrip(".").split("."))


def _udp(uri: str, bad: _Bad) -> UdpUri:
    parts = urlsplit(uri)
    netloc = parts.netloc
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise bad("a UDP URI is udp://host:port with nothing after the port")
    if "@" in netloc:
        raise bad("a UDP URI has no user part; use udp://host:port")
    if netloc.startswith("["):
        raise bad("cflib's UDP driver speaks IPv4 only; give an IPv4 address or a host name")
    host, sep, port_text = netloc.rpartition(":")
    if not sep:
        raise bad(
            f"the port is missing; give one in 1–65535, e.g. udp://{netloc or 'localhost'}:19850"
        )
    if not host:
        raise bad(f"the host is missing; e.g. udp://127.0.0.1:{port_text or '19850'}")
    if not _host_ok(host):
        raise bad(f"the host {host!r} is not an IPv4 address or a host name, e.g. 127.0.0.1")
    if not _DIGITS.fullmatch(port_text) or not 1 <= int(port_text) <= 65535:
        raise bad(f"the port {port_text!r} must be a number in 1–65535, e.g. 19850")
    return UdpUri(host=host, port=int(port_text))


def _usb(uri: str, bad: _Bad) -> UsbUri:
    rest = uri[len("usb://") :]
    if not _DIGITS.fullmatch(rest):
        raise bad(f"the USB device {rest!r} must be a number, e.g. usb://0")
    return UsbUri(device=int(rest))


def parse_uri(uri: str, *, where: str = "--uri") -> LinkUri:
    """Parse a link URI; a bad part raises :class:`UserInputError` naming it and the fix.

    ``where`` names the URI's origin in the message (``--uri``, ``mission field 'uri'``).
    """
    bad = _Bad(uri, where)
    if not uri.strip():
        raise bad(f"empty; use {EXAMPLES}")
    if uri != uri.strip() or any(ch.isspace() for ch in uri):
        raise bad("contains white space; remove it")
    scheme = _scheme(uri, bad)
    target: RadioUri | UdpUri | UsbUri | MockUri
    if scheme is Scheme.RADIO:
        target = _radio(uri, bad)
    elif scheme is Scheme.UDP:
        target = _udp(uri, bad)
    elif scheme is Scheme.USB:
        target = _usb(uri, bad)
    else:
        try:
            target = parse_mock_uri(uri)
        except UserInputError as exc:
            raise bad(str(exc)) from None
    return LinkUri(text=uri, scheme=scheme, target=target)


def check_distinct_links(names: Sequence[str], uris: Sequence[str]) -> None:
    """Refuse two vehicles on one link: the same URI, or two radio URIs with one channel,
    data rate and address (whichever Crazyradio they name: every radio reaches every
    Crazyflie on its channel, so both Crazyflies would answer each packet)."""
    seen: dict[object, tuple[str, str]] = {}
    for name, uri in zip(names, uris, strict=True):
        parsed = parse_uri(uri, where=f"vehicle {name}: uri")
        target = parsed.target
        key: object = uri
        if isinstance(target, RadioUri):
            key = (target.channel, target.data_rate, target.address)
        if key in seen:
            other, other_uri = seen[key]
            what = (
                f"radio channel {target.channel}, {target.data_rate}, address {target.address}"
                if isinstance(target, RadioUri)
                else "one link"
            )
            raise UserInputError(
                f"vehicles {other} ({other_uri}) and {name} ({uri}) share {what}: two "
                "Crazyflies cannot answer one address; give each vehicle its own address "
                "(e.g. radio://0/80/2M/E7E7E7E701, …02) or its own channel"
            )
        seen[key] = (name, uri)
