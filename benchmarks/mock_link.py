"""Benchmark of the simulated Crazyflie through cflib: prints numbers, asserts nothing.

``python -m benchmarks mock_link``: connect time (uncached and cached TOCs, until
``connected`` and until all parameter values arrived), achieved log rate of a
10 ms ``stateEstimate`` block in real time, cflib's link bandwidth test over UDP (1 000
back-to-back echoes to a ``sim-cf`` process: received, packets/s), and how much faster
than real time lock-step flies a 30 s z-distance hover at 100 Hz (one setpoint per 10 ms)
with 1, 4 and 8 vehicles stepped together (``--runs N`` hovers each, median and worst;
``--hover-only`` skips the rest). The hover's CPU time is the whole process's (the
simulation and cflib's threads) over the hover alone.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time


def _connect_times(uri: str, cache: str | None) -> tuple[float, float]:
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cf = Crazyflie(rw_cache=cache) if cache else Crazyflie()
    scf = SyncCrazyflie(uri, cf=cf)
    t0 = time.perf_counter()
    scf.open_link()
    t_conn = time.perf_counter() - t0
    scf.wait_for_params()
    t_full = time.perf_counter() - t0
    scf.close_link()
    return t_conn, t_full


def _log_rate(uri: str, seconds: float) -> float:
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    count = [0]
    started = threading.Event()
    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:
        lc = LogConfig("pose", 10)
        for v in ("x", "y", "z", "vx", "vy", "vz"):
            lc.add_variable("stateEstimate." + v, "float")
        lc.data_received_cb.add_callback(lambda *_: count.__setitem__(0, count[0] + 1))
        lc.started_cb.add_callback(lambda *_: started.set())
        scf.cf.log.add_config(lc)
        lc.start()
        started.wait(5.0)
        time.sleep(0.5)
        n0, t0 = count[0], time.perf_counter()
        time.sleep(seconds)
        n1, t1 = count[0], time.perf_counter()
        lc.stop()
    return (n1 - n0) / (t1 - t0)


def _lockstep_hover(
    seconds: float, vehicles: int = 1, together: bool = False
) -> tuple[float, float, float]:
    """Wall and CPU time [s] of a lock-step hover of ``vehicles`` vehicles (each with a
    10 ms pose log block) and the lowest true height at the end; each vehicle's clock in
    turn, or (``together``) all with ``sleep_until_together``."""
    from contextlib import ExitStack

    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    from groundstation.drivers.mock import (
        get_clock,
        get_simulated_crazyflie,
        sleep_until_together,
    )

    with ExitStack() as stack:
        links = []
        for n in range(vehicles):
            scf = stack.enter_context(
                SyncCrazyflie(f"mock://{n}?lockstep=1&x={0.5 * n}", cf=Crazyflie())
            )
            lc = LogConfig("pose", 10)
            for v in ("x", "y", "z", "vx", "vy", "vz"):
                lc.add_variable("stateEstimate." + v, "float")
            scf.cf.log.add_config(lc)
            lc.start()
            links.append((scf.cf.commander, get_clock(n)))
        w0, c0 = time.perf_counter(), time.process_time()
        clocks = [clock for _, clock in links]
        for k in range(int(round(seconds * 100))):
            if together:
                for commander, _ in links:
                    commander.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.5)
                sleep_until_together(clocks, (k + 1) * 0.01)
                continue
            for commander, clock in links:
                commander.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.5)
                clock.sleep_until(clock.now() + 0.01)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        z_true = min(
            float(get_simulated_crazyflie(n).quad.state.position[2]) for n in range(vehicles)
        )
    return wall, cpu, z_true


def _hover_report(runs: int, seconds: float = 30.0) -> None:
    print(f"lock-step {seconds:.0f} s z-distance hover at 100 Hz, {runs} run(s) each:")
    for vehicles, together in ((1, False), (4, False), (8, False), (4, True), (8, True)):
        rows = [_lockstep_hover(seconds, vehicles, together) for _ in range(runs)]
        walls = [r[0] for r in rows]
        cpus = [r[1] for r in rows]
        med, worst = statistics.median(walls), max(walls)
        how = "sleep_until_together" if together else "each clock in turn"
        print(
            f"  {vehicles} vehicle(s), {how}: wall median {med:.2f} s, max {worst:.2f} s = "
            f"{seconds / med:.1f}x real time (worst {seconds / worst:.1f}x), "
            f"{seconds * vehicles / med:.0f}x vehicle-seconds; CPU median "
            f"{statistics.median(cpus):.2f} s (lowest true height at the end "
            f"{min(r[2] for r in rows):.3f} m)"
        )


def _bandwidth(count: int = 1000, size: int = 28) -> tuple[int, float]:
    """cflib's link bandwidth test against a ``sim-cf`` process: echoes back, packets/s."""
    import socket
    import struct
    import subprocess
    import sys
    from pathlib import Path

    import cflib.crtp
    from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

    if not any(c.__name__ == "UdpDriver" for c in cflib.crtp.CLASSES):
        cflib.crtp.init_drivers()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:  # a free port
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    exe = Path(sys.executable).with_name("groundstation")
    proc = subprocess.Popen(
        [str(exe), "sim-cf", "--port", str(port)], stderr=subprocess.PIPE, text=True
    )
    try:
        proc.stderr.readline()
        link = cflib.crtp.get_link_driver(f"udp://127.0.0.1:{port}")
        t0 = time.perf_counter()
        for i in range(count):
            pk = CRTPPacket()
            pk.set_header(CRTPPort.LINKCTRL, 0)
            pk.data = struct.pack("<" + "I" * (size // 4), *[i] * (size // 4))
            link.send_packet(pk)
        got, t_last = 0, t0
        while got < count:
            pk = link.receive_packet(2.0)
            if pk is None:
                break
            if pk.port == CRTPPort.LINKCTRL and pk.channel == 0:
                got += 1
                t_last = time.perf_counter()
        link.close()
    finally:
        proc.terminate()
        proc.wait(10)
    return got, got / max(t_last - t0, 1e-9)


def _udp() -> tuple[float, float, float]:
    import cflib.crtp

    from groundstation.drivers.mock.udp_server import UdpCrazyflieServer

    if not any(c.__name__ == "UdpDriver" for c in cflib.crtp.CLASSES):
        cflib.crtp.init_drivers()
    server = UdpCrazyflieServer(0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        conn, full = _connect_times(server.uri, None)
        rate = _log_rate(server.uri, 3.0)
    finally:
        server.close()
        thread.join(2.0)
    return conn, full, rate


def main() -> None:
    from groundstation.drivers.mock import register_mock_driver

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1, help="hovers per vehicle count")
    ap.add_argument("--hover-only", action="store_true", help="only the lock-step hover")
    args = ap.parse_args()
    register_mock_driver()
    print(f"nproc {os.cpu_count()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.hover_only:
        _hover_report(args.runs)
        print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        return
    with tempfile.TemporaryDirectory() as cache:
        uncached = [_connect_times("mock://0", None) for _ in range(5)]
        _connect_times("mock://0", cache)  # fill the cache
        cached = [_connect_times("mock://0", cache) for _ in range(5)]
    for name, rows in (("uncached", uncached), ("cached", cached)):
        conn = statistics.median(r[0] for r in rows) * 1000
        full = statistics.median(r[1] for r in rows) * 1000
        print(
            f"connect {name:8s}: connected {conn:6.1f} ms, all parameters {full:6.1f} ms (median)"
        )
    print(f"log rate (10 ms stateEstimate block, real time): {_log_rate('mock://0', 5.0):.1f} Hz")
    udp_conn, udp_full, udp_rate = _udp()
    print(
        f"udp (sim-cf server, cflib udp://): connected {udp_conn * 1000:.1f} ms, all parameters "
        f"{udp_full * 1000:.1f} ms, log rate {udp_rate:.1f} Hz"
    )
    for size in (28, 4):
        got, rate = _bandwidth(1000, size)
        print(f"udp bandwidth test ({size} B echoes): {got}/1000 received, {rate:.0f} packets/s")
    _hover_report(args.runs)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
