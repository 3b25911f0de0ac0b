"""The simulated Crazyflie over UDP (``groundstation sim-cf``) with cflib's stock udp:// driver."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cflib.crtp
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from mock_helpers import HOLD_S, TARGET_Z, fly_with_synclogger, free_udp_port

from groundstation.core.errors import ConnectTimeoutError, UserInputError
from groundstation.drivers.connect import open_with_timeout
from groundstation.drivers.mock.commander import PRIORITY_CRTP
from groundstation.drivers.mock.udp_server import UdpCrazyflieServer

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

GROUNDSTATION = Path(sys.executable).with_name("groundstation")


@pytest.fixture(scope="module", autouse=True)
def _udp_driver():
    if not any(c.__name__ == "UdpDriver" for c in cflib.crtp.CLASSES):
        cflib.crtp.init_drivers()


def test_sim_cf_subprocess_connect_and_hover():
    port = free_udp_port()
    proc = subprocess.Popen(
        [str(GROUNDSTATION), "sim-cf", "--port", str(port)],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        banner = proc.stderr.readline()
        assert f"udp://127.0.0.1:{port}" in banner
        scf = SyncCrazyflie(f"udp://127.0.0.1:{port}", cf=Crazyflie())
        open_with_timeout(scf, 10.0)
        try:
            assert "stateEstimate" in scf.cf.log.toc.toc
            rec = fly_with_synclogger(scf, mode="thrust")
        finally:
            scf.close_link()
        assert len(rec.hold_z) >= 0.9 * 100 * HOLD_S
        assert max(abs(z - TARGET_Z) for z in rec.hold_z) < 0.05
    finally:
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=10)[1]
    assert proc.returncode == 0
    assert "sim-cf stopped" in out


def test_scan_probe_is_answered():
    server = UdpCrazyflieServer(free_udp_port())
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2.0)
            s.sendto(b"\xff", ("127.0.0.1", server.port))
            assert s.recv(64) == b"\xff"
            s.sendto(bytes([0xF0 | 0x0C | 1, 0]), ("127.0.0.1", server.port))  # link source
            answer = s.recv(64)
            assert answer[0] >> 4 == 15 and answer[1:19] == b"Bitcraze Crazyflie"
    finally:
        server.close()
        thread.join(2.0)


def _wait_for(condition, timeout: float = 60.0) -> bool:  # noqa: ANN001
    """Poll ``condition()`` every 10 ms of wall time until it holds (False after ``timeout``)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _stream_start(server: UdpCrazyflieServer, out: list) -> None:
    """Record (simulated time, setpoints received) once a setpoint stream has control."""
    if _wait_for(lambda: server.sim.commander.priority == PRIORITY_CRTP):
        with server.sim.lock:
            out.append((server.sim.t, server.sim.setpoints_received))


def test_lockstep_udp_hover_advances_10_ms_per_setpoint():
    server = UdpCrazyflieServer(free_udp_port(), lockstep=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    start: list[tuple[float, int]] = []
    watcher = threading.Thread(target=_stream_start, args=(server, start), daemon=True)
    watcher.start()
    try:
        with SyncCrazyflie(server.uri, cf=Crazyflie()) as scf:
            rec = fly_with_synclogger(scf, mode="zdistance")
        assert max(abs(z - TARGET_Z) for z in rec.hold_z) < 0.05
        # one setpoint per log sample: once the stream has control (before it, time
        # followed the wall clock), simulated time = 10 ms per setpoint received
        watcher.join(1.0)
        [(t0, n0)] = start
        assert server.sim.t - t0 == pytest.approx(
            0.01 * (server.sim.setpoints_received - n0), abs=0.05
        )
    finally:
        server.close()
        thread.join(2.0)


def test_lockstep_udp_high_level_flight_follows_the_wall_clock():
    """`sim-cf --lockstep` and a script of high-level commands and sleeps (no setpoint
    stream): simulated time follows the wall clock, so the vehicle takes off and lands;
    a setpoint takes the clock back (10 ms per setpoint, nothing in between)."""
    server = UdpCrazyflieServer(free_udp_port(), lockstep=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with SyncCrazyflie(server.uri, cf=Crazyflie()) as scf:
            sim = server.sim
            hl = scf.cf.high_level_commander
            t0 = sim.t
            hl.takeoff(0.4, 1.0)
            assert _wait_for(lambda: sim.t > t0 + 2.0)
            assert sim.true_state().position[2] == pytest.approx(0.4, abs=0.05)
            t1 = sim.t
            hl.land(0.0, 1.0)
            assert _wait_for(lambda: sim.t > t1 + 2.0)
            assert sim.true_state().position[2] == 0.0 and sim.quad.total_pwm == 0.0
            n = sim.setpoints_received
            scf.cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
            assert _wait_for(lambda: sim.setpoints_received == n + 1)
            t2 = sim.t
            time.sleep(0.3)
            assert sim.t == t2  # the stream has the clock: nothing moves without setpoints
    finally:
        server.close()
        thread.join(2.0)


def test_nobody_listening_times_out_with_a_clear_message():
    scf = SyncCrazyflie(f"udp://127.0.0.1:{free_udp_port()}", cf=Crazyflie())
    with pytest.raises((ConnectTimeoutError,)):
        open_with_timeout(scf, 0.5)


def test_port_in_use_is_a_user_error():
    server = UdpCrazyflieServer(free_udp_port())
    try:
        with pytest.raises(UserInputError, match="--port"):
            UdpCrazyflieServer(server.port)
    finally:
        server.close()


def test_sim_cf_bad_options_exit_2():
    for args in (["--port", "70000"], ["--faults", "latency_ms=abc"]):
        r = subprocess.run(
            [str(GROUNDSTATION), "sim-cf", *args], capture_output=True, text=True, timeout=30
        )
        assert r.returncode == 2
        assert "Traceback" not in r.stderr and "error:" in r.stderr


def test_sim_cf_listens_on_this_machine_unless_bind_opens_it():
    r = subprocess.run(
        [str(GROUNDSTATION), "sim-cf", "--help"], capture_output=True, text=True, timeout=30
    )
    assert r.returncode == 0
    assert "--bind" in r.stdout and "127.0.0.1" in r.stdout and "--host" not in r.stdout
    for bad, says in (("localhost", "not an IP address"), ("::", "IPv4")):
        r = subprocess.run(
            [str(GROUNDSTATION), "sim-cf", "--bind", bad],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and says in r.stderr and "--bind" in r.stderr


def _two_free_ports() -> int:
    """A port p with p and p + 1 free (sim-cf --count 2 takes consecutive ports)."""
    for _ in range(50):
        p = free_udp_port()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", p + 1))
            except OSError:
                continue
        return p
    raise RuntimeError("no two consecutive free UDP ports")


def test_sim_cf_count_serves_distinct_vehicles_to_cflib_swarm():
    """`sim-cf --count 2`: two vehicles on consecutive ports, flown by cflib's Swarm: each
    boots where it should (x = 0 and 0.5 m) and keeps its own parameters."""
    from cflib.crazyflie.swarm import Swarm
    from cflib.crazyflie.syncLogger import SyncLogger
    from mock_helpers import pose_config

    port = _two_free_ports()
    proc = subprocess.Popen(
        [str(GROUNDSTATION), "sim-cf", "--port", str(port), "--count", "2"],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        banners = [proc.stderr.readline() for _ in range(2)]
        uris = [f"udp://127.0.0.1:{port + k}" for k in range(2)]
        for uri, banner in zip(uris, banners, strict=True):
            assert uri in banner
        xs: dict[str, float] = {}
        lows: dict[str, float] = {}

        def visit(scf, low: float) -> None:  # noqa: ANN001
            scf.cf.param.set_value("pm.lowVoltage", low)
            with SyncLogger(scf, pose_config()) as log:
                for _, data, _ in log:
                    xs[scf.cf.link_uri] = data["stateEstimate.x"]
                    break

        def read_back(scf) -> None:  # noqa: ANN001  (after both vehicles were written)
            got = threading.Event()

            def updated(_name: str, value: str) -> None:
                lows[scf.cf.link_uri] = float(value)
                got.set()

            scf.cf.param.add_update_callback(group="pm", name="lowVoltage", cb=updated)
            scf.cf.param.request_param_update("pm.lowVoltage")
            assert got.wait(10.0)

        with Swarm(uris) as swarm:
            swarm.parallel_safe(visit, args_dict={uris[0]: [3.1], uris[1]: [3.3]})
            swarm.parallel_safe(read_back)
        assert xs[uris[0]] == pytest.approx(0.0, abs=0.05)
        assert xs[uris[1]] == pytest.approx(0.5, abs=0.05)
        assert (lows[uris[0]], lows[uris[1]]) == pytest.approx((3.1, 3.3))  # its own parameters
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    assert proc.returncode == 0
