"""``controller.options.latency_s = "auto"``: the loop's delay estimated from the link.

The delay the controller compensates is the loop's: the age of the pose when the ground
station receives it (downlink ``d↓``) plus the time its setpoint takes to reach the vehicle
(uplink ``d↑``),  ``L = d↓ + d↑``. Two measurements give it (docs/sweeps.md#auto):

- **the log's firmware timestamps**: every pose log packet carries the firmware's time
  ``τ_i`` of its sample; the ground station stamps its arrival ``t_i`` on the flight clock.
  ``t_i - τ_i = θ + d↓_i`` with ``θ`` the offset of the two clocks. When the flight clock is
  the firmware's own (the simulated Crazyflie: ``θ = 0``), ``d↓ = median_i (t_i - τ_i)``;
  the uplink is taken equal (the mock delays both directions by its ``latency_ms``; a
  Crazyradio carries the downlink in the acknowledgements of the uplink packets), so
  ``L = 2 d↓``.
- **cflib's round trip**: ``cflib.crazyflie.link_statistics`` pings the vehicle every
  0.1 s (an echo on port 15) and keeps the 95th percentile of the round trip over the last
  100; with an unknown ``θ`` (a real radio link) ``L = RTT``, i.e. ``d↓ = d↑ = RTT / 2``.

The pose timestamps are whole milliseconds and the ground station looks at the pose once a
tick, so the estimate is good to about a millisecond; the controller rounds it to whole
ticks anyway (groundstation.control.latency.delay_ticks).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from groundstation.control.latency import MAX_LATENCY_S
from groundstation.drivers.base import LinkTiming

MIN_SAMPLES = 10
"""Fewest timestamped pose samples the log method needs."""


@dataclass(frozen=True)
class LinkDelayEstimate:
    """The loop delay to compensate and how it was obtained."""

    latency_s: float  # [s] L = d↓ + d↑, clipped to [0, MAX_LATENCY_S]
    downlink_s: float  # [s] d↓
    uplink_s: float  # [s] d↑
    method: str  # "log timestamps" | "round trip"
    samples: int  # pose samples (log timestamps) used; 0 for the round trip
    round_trip_s: float  # [s] cflib's round trip as measured (NaN: none)

    def describe(self) -> str:
        rtt = "none" if math.isnan(self.round_trip_s) else f"{self.round_trip_s * 1e3:.1f} ms"
        return (
            f"latency_s = auto: {self.latency_s * 1e3:.1f} ms from the {self.method} "
            f"(downlink {self.downlink_s * 1e3:.1f} ms, uplink {self.uplink_s * 1e3:.1f} ms, "
            f"{self.samples} pose samples; cflib round trip {rtt})"
        )

    def metadata(self) -> dict[str, str]:
        """The log's ``latency`` record (strings)."""
        return {
            "mode": "auto",
            "latency_s": f"{self.latency_s:.6g}",
            "downlink_s": f"{self.downlink_s:.6g}",
            "uplink_s": f"{self.uplink_s:.6g}",
            "method": self.method,
            "samples": str(self.samples),
            "round_trip_s": f"{self.round_trip_s:.6g}",
        }


class LinkDelayError(ValueError):
    """Neither method has the data it needs."""


def estimate_link_delay(timing: LinkTiming) -> LinkDelayEstimate:
    """``L`` from the log timestamps when the clock offset is known (and there are at least
    MIN_SAMPLES), else from cflib's round trip; LinkDelayError when neither is available."""
    n = min(len(timing.firmware_s), len(timing.received_s))
    rtt = timing.round_trip_s
    if timing.clock_offset_s is not None and n >= MIN_SAMPLES:
        ages = [
            t - tau - timing.clock_offset_s
            for tau, t in zip(timing.firmware_s[-n:], timing.received_s[-n:], strict=True)
        ]
        down = max(0.0, statistics.median(ages))
        return LinkDelayEstimate(
            latency_s=min(MAX_LATENCY_S, 2.0 * down),
            downlink_s=down,
            uplink_s=down,
            method="log timestamps",
            samples=n,
            round_trip_s=rtt,
        )
    if math.isfinite(rtt) and rtt >= 0.0:
        return LinkDelayEstimate(
            latency_s=min(MAX_LATENCY_S, rtt),
            downlink_s=rtt / 2.0,
            uplink_s=rtt / 2.0,
            method="round trip",
            samples=0,
            round_trip_s=rtt,
        )
    raise LinkDelayError(
        f"latency_s = 'auto' cannot be estimated: {n} timestamped pose samples "
        f"(clock offset {'known' if timing.clock_offset_s is not None else 'unknown'}) and no "
        "cflib round trip; give the delay in seconds, e.g. latency_s = 0.04"
    )


def auto_latency(timing: LinkTiming | None) -> LinkDelayEstimate:
    """The estimate from a driver's ``link_timing()``; LinkDelayError naming the fix when the
    link measured nothing."""
    if timing is None:
        raise LinkDelayError(
            "latency_s = 'auto' cannot be estimated: this link measures no timestamps or round "
            "trip; give the delay in seconds, e.g. latency_s = 0.04"
        )
    return estimate_link_delay(timing)
