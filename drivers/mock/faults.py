"""``mock://N?…`` URIs: the simulated Crazyflie's number and its injected faults.

See docs/firmware.md#fault-injection.

``mock://N?loss=P&latency_ms=L&silent=1&dropout_after_s=T&dropout_s=D&vbat=V&lockstep=1&seed=S``
``&constants=C&thrust_scale=K&mass_scale=M&motor_tau_scale=T&thrust_compensation=0``
``&wind_gust_mps=A&battery_r_ohm=R&link_lost_after_s=T``
(and the vehicle faults below; cflib's own radio options ``safelink``, ``autoping``,
``ackfilter`` are accepted and have no effect on a link that loses nothing by itself)

- ``loss``: probability in [0, 1) that a streaming packet is lost (setpoints
  up, log data down). Request/response traffic (TOC, parameters, supervisor)
  is reliable, as on a Crazyradio whose link layer retries.
- ``latency_ms``: one-way delay of every packet, each direction.
- ``silent=1``: the device never answers (a connection attempt cannot finish).
- ``dropout_after_s``, ``dropout_s``: from this simulated time on, for this
  long, the pose stops arriving (stateEstimate log blocks are not sent and
  ``lighthouse.status`` drops to 0).
- ``log_delay_after_s``, ``log_delay_growth``: from this simulated time T on, every log
  packet leaves ``growth × (t − T)`` seconds later than it would (a downlink queue that
  keeps growing, as on a saturated Crazyradio): poses keep arriving, in order and about
  regularly, but ever older (docs/radio.md#old-poses-on-a-saturated-link).
- ``link_lost_after_s``: from this simulated time on the vehicle answers nothing at all
  (out of range, or its radio lost power): no packet reaches it and none comes back. cflib's
  link reports ``Too many packets lost`` :data:`LINK_LOSS_DETECT_S` later, as its radio
  driver does after 100 unacknowledged packets. The vehicle gets no more setpoints: its
  commander's watchdog levels it after 0.5 s and stops the motors after 2 s.
- ``vbat``: battery voltage at boot [V].
- ``lockstep=1``: simulated time advances only through the ground station's
  clock (:class:`groundstation.drivers.mock.clock.LockstepClock`).
- ``seed``: seed of the pose noise and packet loss.
- ``x``, ``y``: where the vehicle boots [m, world] (several vehicles share one world).

Vehicle faults (the supervisor's states, docs/firmware.md#supervisor):

- ``crashed=1``: boots in the supervisor's *crashed* state (as after a crash detected
  before this connection); cflib's ``send_crash_recovery_request`` makes it flyable.
- ``locked=1``: boots *locked*; only a reboot helps.
- ``lock_after_s=S``: at simulated time S an emergency stop locks the supervisor (motors
  stop; the vehicle falls).
- ``tumble_after_s=S``: from simulated time S on the supervisor's tumble condition holds
  (what the IMU of a knocked-over vehicle reports); in flight the motors stop and it is
  *crashed*, and recovery is refused while it stays tumbled.
- ``damage_speed=V``: physical damage of the plant: touching the floor faster than V m/s
  breaks it (motors no longer turn); by default the plant survives any impact.

Plant and firmware build (docs/plants.md#plant-mismatch-in-the-uri):

- ``constants``: the plant's constant set (``stock``, default; ``crazyflow``, ``legacy``,
  ``upgrade``, ``paper``; :func:`groundstation.sim.quadrotor.constant_set`).
- ``thrust_scale``: the vehicle's true thrust is this times its propellers' fit
  (worn or different propellers, a wrong map), in [0.5, 1.5].
- ``mass_scale``: the vehicle's mass is this times the set's (a deck, a cage), in [0.5, 2].
- ``motor_tau_scale``: the motor lag is this times the set's, in [0.1, 10].
- ``thrust_compensation=0``: firmware built without battery compensation (the motor
  command is the PWM ratio, as in firmware before 2024); default 1, the stock build.
- ``wind_gust_mps``: peak speed of the horizontal "1 − cosine" wind gusts, one of 2 s every
  4 s, each in a seeded direction, acting through the drag
  (:class:`groundstation.sim.quadrotor.QuadrotorParams` ``gust_peak``), in [0, 20] m/s;
  default 0 (still air).
- ``battery_r_ohm``: the battery's internal resistance (default 0.12 Ω; a worn cell
  0.2–0.5 Ω): the voltage sags by ``R I`` under the motors' current
  (:class:`groundstation.drivers.mock.power.Battery`), in [0, 2] Ω.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from urllib.parse import parse_qsl, urlsplit

from groundstation.core.errors import UserInputError
from groundstation.sim.quadrotor import CONSTANT_SETS, QuadrotorParams, constant_set

logger = logging.getLogger(__name__)

SCHEME = "mock"
LINK_LOSS_DETECT_S = 0.1
"""[s] how long after the vehicle fell silent cflib's link reports the loss: its radio
driver gives up after 100 consecutive packets without an acknowledgement
(``cflib/crtp/radiodriver.py``, ``_nr_of_retries``), sent back to back while none is
acknowledged, about 1 ms each (the nRF24's own retries and the USB round trip)."""
CFLIB_OPTIONS = ("safelink", "autoping", "ackfilter")
KNOWN = (
    "loss",
    "latency_ms",
    "silent",
    "dropout_after_s",
    "dropout_s",
    "link_lost_after_s",
    "log_delay_after_s",
    "log_delay_growth",
    "vbat",
    "lockstep",
    "seed",
    "crashed",
    "locked",
    "lock_after_s",
    "tumble_after_s",
    "damage_speed",
    "x",
    "y",
    "constants",
    "thrust_scale",
    "mass_scale",
    "motor_tau_scale",
    "thrust_compensation",
    "wind_gust_mps",
    "battery_r_ohm",
    *CFLIB_OPTIONS,
)


@dataclass(frozen=True)
class Faults:
    """Fault injection of one simulated Crazyflie (see module docstring)."""

    loss: float = 0.0  # [probability]
    latency_ms: float = 0.0  # [ms] one way
    silent: bool = False
    dropout_after_s: float = math.inf  # [s, simulated time since boot]
    dropout_s: float = 0.0  # [s]
    link_lost_after_s: float = math.inf  # [s, simulated time since boot]
    log_delay_after_s: float = math.inf  # [s, simulated time since boot]
    log_delay_growth: float = 0.0  # [s of delay per s] after log_delay_after_s
    vbat: float = 4.1  # [V] at boot
    lockstep: bool = False
    seed: int = 0
    crashed: bool = False
    locked: bool = False
    lock_after_s: float = math.inf  # [s, simulated time since boot]
    tumble_after_s: float = math.inf  # [s, simulated time since boot]
    damage_speed: float = math.inf  # [m/s] impact speed that breaks the plant
    constants: str = "stock"  # plant constant set
    thrust_scale: float = 1.0  # true thrust / the propellers' fit
    mass_scale: float = 1.0  # true mass / the set's
    motor_tau_scale: float = 1.0  # true motor lag / the set's
    thrust_compensation: bool = True  # firmware compensates for the battery voltage
    wind_gust_mps: float = 0.0  # [m/s] peak gust speed (0: still air)
    battery_r_ohm: float = 0.12  # [Ω] the battery's internal resistance

    def plant_params(self) -> QuadrotorParams:
        """The simulated vehicle's constants: the set, then the mismatch factors."""
        base = constant_set(self.constants)
        return replace(
            base,
            thrust_scale=base.thrust_scale * self.thrust_scale,
            mass=base.mass * self.mass_scale,
            motor_tau=base.motor_tau * self.motor_tau_scale,
            compensation=base.compensation and self.thrust_compensation,
            gust_peak=self.wind_gust_mps,
        )

    def in_dropout(self, t: float) -> bool:
        """Whether the pose is missing at simulated time ``t`` [s]."""
        return self.dropout_after_s <= t < self.dropout_after_s + self.dropout_s

    def log_delay(self, t: float) -> float:
        """[s] the extra delay of a log packet sent at simulated time ``t`` [s]."""
        return self.log_delay_growth * max(t - self.log_delay_after_s, 0.0)

    def link_lost(self, t: float) -> bool:
        """Whether the vehicle is out of reach at simulated time ``t`` [s] (for good)."""
        return t >= self.link_lost_after_s


@dataclass(frozen=True)
class MockUri:
    """A parsed ``mock://N?…`` URI."""

    number: int
    faults: Faults
    position: tuple[float, float] = (0.0, 0.0)  # [m, world] where the vehicle boots
    attach: bool = False
    """``safelink=0`` (cflib's PowerSwitch and Cloader): talk to the running vehicle
    instead of booting a new one."""


_BOOLS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}


def _bad(name: str, value: str, fix: str) -> UserInputError:
    return UserInputError(f"mock URI parameter '{name}={value}' is invalid: {fix}")


def _float(name: str, value: str, lo: float, hi: float, fix: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise _bad(name, value, fix) from None
    if not (lo <= x <= hi) or math.isnan(x):
        raise _bad(name, value, fix)
    return x


def is_mock_uri(uri: str) -> bool:
    return uri.startswith(SCHEME + "://")


def parse_mock_uri(uri: str) -> MockUri:
    """Parse ``mock://N?…``; a bad value raises :class:`UserInputError` naming it and the fix."""
    if not is_mock_uri(uri):
        raise UserInputError(
            f"'{uri}' is not a mock:// URI; use e.g. mock://0 or mock://0?lockstep=1"
        )
    parts = urlsplit(uri)
    host = parts.netloc or "0"
    try:
        number = int(host)
        if number < 0:
            raise ValueError
    except ValueError:
        raise UserInputError(
            f"mock URI '{uri}': the device number '{host}' must be a non-negative integer, "
            "e.g. mock://0"
        ) from None
    kw: dict[str, object] = {}
    position = [0.0, 0.0]
    attach = False
    # cflib's PowerSwitch appends '?safelink=0&…' even to a URI that has a query
    for name, value in parse_qsl(parts.query.replace("?", "&"), keep_blank_values=True):
        if name == "loss":
            kw[name] = _float(
                name, value, 0.0, 0.999, "give a probability in [0, 1), e.g. loss=0.05"
            )
        elif name == "latency_ms":
            kw[name] = _float(name, value, 0.0, 10_000.0, "give milliseconds in [0, 10000]")
        elif name == "constants":
            if value not in CONSTANT_SETS:
                raise _bad(name, value, "use one of " + ", ".join(CONSTANT_SETS))
            kw[name] = value
        elif name == "thrust_scale":
            kw[name] = _float(name, value, 0.5, 1.5, "give a factor in [0.5, 1.5], e.g. 0.9")
        elif name == "mass_scale":
            kw[name] = _float(name, value, 0.5, 2.0, "give a factor in [0.5, 2], e.g. 1.1")
        elif name == "wind_gust_mps":
            kw[name] = _float(name, value, 0.0, 20.0, "give a peak gust speed in [0, 20] m/s")
        elif name == "battery_r_ohm":
            kw[name] = _float(name, value, 0.0, 2.0, "give a resistance in [0, 2] ohm, e.g. 0.3")
        elif name == "motor_tau_scale":
            kw[name] = _float(name, value, 0.1, 10.0, "give a factor in [0.1, 10], e.g. 2")
        elif name in ("silent", "lockstep", "crashed", "locked", "thrust_compensation"):
            if value.lower() not in _BOOLS:
                raise _bad(name, value, f"use {name}=1 or {name}=0")
            kw[name] = _BOOLS[value.lower()]
        elif name == "dropout_after_s":
            kw[name] = _float(name, value, 0.0, 1e9, "give seconds >= 0 of simulated time")
        elif name == "dropout_s":
            kw[name] = _float(name, value, 0.0, 1e9, "give a duration in seconds >= 0")
        elif name == "vbat":
            kw[name] = _float(name, value, 2.5, 4.3, "give a battery voltage in [2.5, 4.3] V")
        elif name == "log_delay_growth":
            kw[name] = _float(
                name, value, 0.0, 10.0, "give seconds of delay per second in [0, 10], e.g. 0.5"
            )
        elif name in ("lock_after_s", "tumble_after_s", "link_lost_after_s", "log_delay_after_s"):
            kw[name] = _float(name, value, 0.0, 1e9, "give seconds >= 0 of simulated time")
        elif name == "damage_speed":
            kw[name] = _float(name, value, 0.1, 1e3, "give an impact speed in m/s, e.g. 3")
        elif name in CFLIB_OPTIONS:
            if value.lower() not in _BOOLS:
                raise _bad(name, value, f"cflib's {name} option takes 0 or 1")
            attach = attach or (name == "safelink" and not _BOOLS[value.lower()])
        elif name in ("x", "y"):
            position["xy".index(name)] = _float(
                name, value, -100.0, 100.0, "give the start position in metres, |x|, |y| <= 100"
            )
        elif name == "seed":
            try:
                kw[name] = int(value)
            except ValueError:
                raise _bad(name, value, "give an integer seed") from None
        else:
            raise UserInputError(
                f"mock URI parameter '{name}' is unknown; known: {', '.join(KNOWN)}"
            )
    if "log_delay_growth" in kw and "log_delay_after_s" not in kw:
        kw["log_delay_after_s"] = 0.0
    if "dropout_s" in kw and "dropout_after_s" not in kw:
        kw["dropout_after_s"] = 0.0
    return MockUri(
        number=number,
        faults=Faults(**kw),  # type: ignore[arg-type]
        position=(position[0], position[1]),
        attach=attach,
    )
