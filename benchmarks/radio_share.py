"""Several Crazyflies on one simulated Crazyradio: what each gets of the dongle's packets.

``python -m benchmarks radio_share [--seconds S] [--out benchmarks/results/radio.md]``:
for 1, 2, 4 and 8 vehicles on one dongle (same channel, addresses E7E7E7E701, …) and 8 on
two dongles, each reached through cflib's radio driver and the ground station's
:class:`CflibDriver` (its four log blocks: pose and attitude at 100 Hz, status and motors
at 10 Hz), a thread per vehicle sends a setpoint every 10 ms for S seconds (default 5).
Prints per configuration: the time to connect them all, the dongles' exchanges/s,
control requests/s and busy fraction (modelled transfer time over wall time: near 100 %
the radio is the limit, below it the host's CPU), the process's CPU time, and per vehicle
(median and worst) the setpoints delivered/s at the vehicle, the pose samples/s received
and the longest ``send`` (cflib's one-packet queue blocks the sender while the link is
busy). Real time on the simulated dongles (groundstation.drivers.mock.crazyradio,
docs/radio.md); asserts nothing.

``python -m benchmarks radio_share --connect N``: only the connect of N vehicles on one
dongle, one after another and then all at once (``groundstation.flight.swarm.connect_all``,
as ``fly`` does), each on fresh simulated radios; prints both times and their ratio.

``python -m benchmarks radio_share --stall N [--seconds S]``: N vehicles on one dongle, one
thread standing in for the control loop sends every vehicle a setpoint each 10 ms, first
through cflib inline (as the driver did before its sender threads: the loop waits whenever
a link's one-packet queue is full), then through ``CflibDriver.send`` (the mailbox); prints
per way the loop's pass over all vehicles (median, p99, max), the setpoints delivered/s per
vehicle and the setpoints superseded.
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time
from pathlib import Path

CONFIGS = ((1, 1), (2, 1), (4, 1), (8, 1), (8, 2))  # (vehicles, dongles)
SETPOINT_PERIOD_S = 0.01


def _uri(i: int, dongles: int) -> str:
    d = i % dongles
    return f"radio://{d}/{80 + 10 * d}/2M/E7E7E7E7{i + 1:02X}"


def _run(vehicles: int, dongles: int, seconds: float) -> dict[str, object]:
    from groundstation.drivers.cflib_driver import CflibDriver
    from groundstation.drivers.mock.crazyradio import SimulatedRadios, VehicleSpec
    from groundstation.drivers.uri import parse_uri

    uris = [_uri(i, dongles) for i in range(vehicles)]
    specs = []
    for i, u in enumerate(uris):
        t = parse_uri(u).target
        specs.append(VehicleSpec(t.channel, t.data_rate, t.address, (0.5 * i, 0.0)))
    with SimulatedRadios(dongles, specs) as air:
        drivers = [CflibDriver(u) for u in uris]
        t0 = time.monotonic()
        try:
            for d in drivers:
                d.connect(60.0)
            connect_s = time.monotonic() - t0
            time.sleep(1.0)  # the log blocks start
            stop = threading.Event()
            longest = [0.0] * vehicles

            def sender(k: int) -> None:
                cf = drivers[k].crazyflie
                due = time.monotonic()
                while not stop.is_set():
                    a = time.monotonic()
                    cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
                    longest[k] = max(longest[k], time.monotonic() - a)
                    due += SETPOINT_PERIOD_S
                    stop.wait(max(0.0, due - time.monotonic()))

            seq0 = [d.latest_pose().seq if d.latest_pose() else 0 for d in drivers]
            sp0 = [v.counters.setpoints for v in air.vehicles]
            ex0 = [(g.counters.exchanges, g.counters.control) for g in air.dongles]
            busy0 = sum(g.counters.busy_s for g in air.dongles)
            cpu0 = time.process_time()
            threads = [threading.Thread(target=sender, args=(k,)) for k in range(vehicles)]
            start = time.monotonic()
            for t in threads:
                t.start()
            time.sleep(seconds)
            stop.set()
            for t in threads:
                t.join()
            span = time.monotonic() - start
            seq1 = [d.latest_pose().seq if d.latest_pose() else 0 for d in drivers]
            sp1 = [v.counters.setpoints for v in air.vehicles]
            ex1 = [(g.counters.exchanges, g.counters.control) for g in air.dongles]
            busy = (sum(g.counters.busy_s for g in air.dongles) - busy0) / span / dongles
            cpu = (time.process_time() - cpu0) / span
            lost = [d.link_lost() for d in drivers if d.link_lost()]
        finally:
            for d in drivers:
                d.close()
    setpoints = [(b - a) / span for a, b in zip(sp0, sp1, strict=True)]
    poses = [(b - a) / span for a, b in zip(seq0, seq1, strict=True)]
    return {
        "vehicles": vehicles,
        "dongles": dongles,
        "connect_s": connect_s,
        "exchanges": sum(b[0] - a[0] for a, b in zip(ex0, ex1, strict=True)) / span / dongles,
        "control": sum(b[1] - a[1] for a, b in zip(ex0, ex1, strict=True)) / span / dongles,
        "setpoints": (statistics.median(setpoints), min(setpoints)),
        "poses": (statistics.median(poses), min(poses)),
        "send_max_ms": max(longest) * 1e3,
        "busy": busy,
        "cpu": cpu,
        "lost": len(lost),
    }


def _connect_times(vehicles: int) -> tuple[float, float]:
    """[s, wall] the connect of ``vehicles`` on one dongle: sequential, then concurrent."""
    from groundstation.drivers.cflib_driver import CflibDriver
    from groundstation.drivers.mock.crazyradio import SimulatedRadios, VehicleSpec
    from groundstation.drivers.uri import parse_uri
    from groundstation.flight.loop import Interrupt
    from groundstation.flight.swarm import connect_all

    uris = [_uri(i, 1) for i in range(vehicles)]
    specs = []
    for i, u in enumerate(uris):
        t = parse_uri(u).target
        specs.append(VehicleSpec(t.channel, t.data_rate, t.address, (0.5 * i, 0.0)))
    times = []
    for concurrent in (False, True):
        with SimulatedRadios(1, specs):
            drivers = [CflibDriver(u) for u in uris]
            t0 = time.monotonic()
            try:
                if concurrent:
                    outcomes = connect_all(drivers, 60.0, Interrupt())
                    assert all(o is None for o in outcomes), outcomes
                else:
                    for d in drivers:
                        d.connect(60.0)
                times.append(time.monotonic() - t0)
            finally:
                for d in drivers:
                    d.close()
    return times[0], times[1]


def _stall(vehicles: int, seconds: float) -> list[dict[str, float]]:
    """The loop's pass over ``vehicles`` on one dongle, cflib inline and through the driver."""
    import math

    import numpy as np

    from groundstation.core.command import Command, CommandMode
    from groundstation.drivers.cflib_driver import CflibDriver
    from groundstation.drivers.mock.crazyradio import SimulatedRadios, VehicleSpec
    from groundstation.drivers.uri import parse_uri
    from groundstation.flight.loop import Interrupt
    from groundstation.flight.swarm import connect_all

    uris = [_uri(i, 1) for i in range(vehicles)]
    specs = []
    for i, u in enumerate(uris):
        t = parse_uri(u).target
        specs.append(VehicleSpec(t.channel, t.data_rate, t.address, (0.5 * i, 0.0)))
    zero = Command(
        mode=CommandMode.THRUST, roll=0.0, pitch=0.0, yaw_rate=0.0, thrust=0.0, z=math.nan
    )
    rows = []
    with SimulatedRadios(1, specs) as air:
        drivers = [CflibDriver(u) for u in uris]
        try:
            outcomes = connect_all(drivers, 60.0, Interrupt())
            assert all(o is None for o in outcomes), outcomes
            time.sleep(1.0)  # the log blocks start
            for way in ("cflib inline", "CflibDriver.send"):
                passes = []
                sp0 = [v.counters.setpoints for v in air.vehicles]
                sup0 = sum(d.setpoints_superseded() for d in drivers)
                start = due = time.monotonic()
                while time.monotonic() - start < seconds:
                    a = time.monotonic()
                    for d in drivers:
                        if way == "cflib inline":
                            d.crazyflie.commander.send_setpoint(0.0, 0.0, 0.0, 0)
                        else:
                            d.send(zero)
                    passes.append(time.monotonic() - a)
                    due += SETPOINT_PERIOD_S
                    time.sleep(max(0.0, due - time.monotonic()))
                span = time.monotonic() - start
                time.sleep(0.2)  # the last mailbox setpoints go out
                sp = [
                    (v.counters.setpoints - a) / span
                    for a, v in zip(sp0, air.vehicles, strict=True)
                ]
                ms = np.asarray(passes) * 1e3
                rows.append(
                    {
                        "way": way,
                        "median_ms": float(np.median(ms)),
                        "p99_ms": float(np.percentile(ms, 99)),
                        "max_ms": float(ms.max()),
                        "passes": len(passes),
                        "setpoints": statistics.median(sp),
                        "worst": min(sp),
                        "superseded": sum(d.setpoints_superseded() for d in drivers) - sup0,
                    }
                )
        finally:
            for d in drivers:
                d.close()
    return rows


COLUMNS = (
    "vehicles", "dongles", "connect (all)", "exchanges/s per dongle", "control req/s per dongle",
    "dongle busy", "process CPU", "setpoints delivered/s per vehicle (median / worst)",
    "pose samples/s per vehicle (median / worst)", "longest send", "links lost",
)  # fmt: skip


def _table(rows: list[dict[str, object]]) -> str:
    lines = [
        "| " + " | ".join(COLUMNS) + " |",
        "|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---:|",
    ]
    for r in rows:
        sp, po = r["setpoints"], r["poses"]
        cells = (
            r["vehicles"], r["dongles"], f"{r['connect_s']:.1f} s", f"{r['exchanges']:.0f}",
            f"{r['control']:.0f}", f"{100 * r['busy']:.0f} %", f"{r['cpu']:.2f} cores",
            f"{sp[0]:.1f} / {sp[1]:.1f}", f"{po[0]:.1f} / {po[1]:.1f}",
            f"{r['send_max_ms']:.1f} ms", r["lost"],
        )  # fmt: skip
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="setpoint streaming time")
    parser.add_argument("--out", type=Path, default=None, help="write the table (markdown)")
    parser.add_argument(
        "--connect", type=int, default=0, metavar="N", help="only time the connect of N vehicles"
    )
    parser.add_argument(
        "--stall", type=int, default=0, metavar="N", help="the loop's sends to N vehicles"
    )
    args = parser.parse_args()
    import logging

    logging.getLogger("cflib").setLevel(logging.CRITICAL)
    if args.stall:
        load = os.getloadavg()[0]
        print(
            f"{args.stall} vehicles on one simulated dongle, a setpoint each every 10 ms for "
            f"{args.seconds:g} s; {os.cpu_count()} cores, load average {load:.2f} before"
        )
        print(
            "| sends | loop pass median | p99 | max | passes | setpoints delivered/s per "
            "vehicle (median / worst) | superseded |"
        )
        print("|---|---:|---:|---:|---:|---|---:|")
        for r in _stall(args.stall, args.seconds):
            print(
                f"| {r['way']} | {r['median_ms']:.2f} ms | {r['p99_ms']:.1f} ms | "
                f"{r['max_ms']:.1f} ms | {r['passes']} | {r['setpoints']:.1f} / "
                f"{r['worst']:.1f} | {r['superseded']} |"
            )
        return 0
    if args.connect:
        load = os.getloadavg()[0]
        seq, conc = _connect_times(args.connect)
        print(
            f"connect of {args.connect} vehicles on one simulated dongle: one after another "
            f"{seq:.1f} s, all at once {conc:.1f} s ({seq / conc:.1f}x); {os.cpu_count()} cores, "
            f"load average {load:.2f} before"
        )
        return 0
    load0 = os.getloadavg()
    rows = []
    for vehicles, dongles in CONFIGS:
        rows.append(_run(vehicles, dongles, args.seconds))
        print(_table(rows[-1:]).splitlines()[-1], flush=True)
    load1 = os.getloadavg()
    table = _table(rows)
    print(table)
    if args.out is not None:
        args.out.write_text(
            "# Several Crazyflies on one simulated Crazyradio\n\n"
            f"`python -m benchmarks radio_share --seconds {args.seconds:g} --out {args.out}`; "
            f"{os.cpu_count()} cores; load average {load0[0]:.2f} before, {load1[0]:.2f} after. "
            "Setpoints at 100 Hz per vehicle; the ground station's four log blocks per vehicle "
            "(pose and attitude at 100 Hz: a pose sample needs both packets). Model and "
            "constants: docs/radio.md.\n\n" + table + "\n"
        )
    return 0
