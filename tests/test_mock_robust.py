"""The simulated Crazyflie survives any datagram, and a second client cannot take it over."""

from __future__ import annotations

import math
import random
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import cflib.crtp
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crtp.crtpstack import CRTPPacket
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mock_helpers import free_udp_port

from groundstation.drivers.mock.firmware import SimulatedCrazyflie
from groundstation.drivers.mock.udp_server import UdpCrazyflieServer
from groundstation.sim.onboard import SetpointKind

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

GROUNDSTATION = Path(sys.executable).with_name("groundstation")
YAW_1E30_RPYT = struct.pack("<fffH", 0.0, 0.0, 1e30, 30000)  # the 15-byte datagram's payload


@pytest.fixture(scope="module", autouse=True)
def _udp_driver():
    if not any(c.__name__ == "UdpDriver" for c in cflib.crtp.CLASSES):
        cflib.crtp.init_drivers()


def test_a_yaw_rate_of_1e30_is_clamped_and_the_simulation_goes_on():
    sim = SimulatedCrazyflie()
    sim.handle(3, 0, struct.pack("<fffH", 0.0, 0.0, 0.0, 0))  # unlock the thrust
    sim.handle(3, 0, YAW_1E30_RPYT)
    assert sim.quad.setpoint.kind is SetpointKind.RPYT
    sim.handle(7, 0, struct.pack("<Bffff", 9, 0.0, 0.0, 1e30, 0.5))
    t0 = time.perf_counter()
    sim.advance_to(0.5)
    assert time.perf_counter() - t0 < 5.0
    assert all(math.isfinite(v) for v in sim.true_state().position)
    nan = struct.pack("<Bffff", 9, 0.0, float("nan"), 0.0, 0.5)
    inf = struct.pack("<fffH", float("inf"), 0.0, 0.0, 30000)
    before = sim.commander.setpoints_received
    sim.handle(7, 0, nan)
    sim.handle(3, 0, inf)
    assert sim.commander.setpoints_received == before and sim.commander.dropped_setpoints == 2


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    packets=st.lists(
        st.tuples(st.integers(0, 15), st.integers(0, 3), st.binary(max_size=30)),
        max_size=20,
    )
)
def test_the_firmware_handles_any_packet(packets):
    sim = SimulatedCrazyflie()
    for port, channel, data in packets:
        answers = sim.handle(port, channel, data)
        assert all(len(a[2]) <= 30 for a in answers)
    sim.advance_to(0.05)
    sim.handle(15, 0, b"ping")  # and it still answers


def _random_packets(rng: random.Random, n: int) -> list[CRTPPacket]:
    out = []
    while len(out) < n:
        port, channel = rng.randrange(16), rng.randrange(4)
        if port == 15 and channel == 3:
            continue  # the power switch: a command, not garbage
        pk = CRTPPacket()
        pk.set_header(port, channel)
        pk.data = bytes(rng.randrange(256) for _ in range(rng.randrange(31)))
        out.append(pk)
    return out


def test_sim_cf_survives_the_1e30_datagram_and_a_flood_and_serves_its_client():
    port = free_udp_port()
    proc = subprocess.Popen(
        [str(GROUNDSTATION), "sim-cf", "--port", str(port)], stderr=subprocess.PIPE, text=True
    )
    try:
        assert f"udp://127.0.0.1:{port}" in proc.stderr.readline()
        with SyncCrazyflie(f"udp://127.0.0.1:{port}", cf=Crazyflie()) as scf:
            cf = scf.cf
            pk = CRTPPacket()
            pk.set_header(3, 0)
            pk.data = YAW_1E30_RPYT
            cf.send_packet(pk)
            for pk in _random_packets(random.Random(7), 2000):
                cf.send_packet(pk)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:  # a stranger
                rng = random.Random(8)
                for _ in range(2000):
                    other.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(40))),
                                 ("127.0.0.1", port))  # fmt: skip
            time.sleep(0.5)
            got = threading.Event()
            cf.param.add_update_callback(group="stabilizer", name="estimator",
                                         cb=lambda *_: got.set())  # fmt: skip
            cf.param.request_param_update("stabilizer.estimator")
            assert got.wait(3.0), "sim-cf stopped answering its client"
        assert proc.poll() is None
    finally:
        proc.terminate()
        proc.wait(10)


def test_a_second_client_cannot_move_a_vehicle_in_flight():
    server = UdpCrazyflieServer(0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    stop = threading.Event()

    def intruder() -> None:  # stop setpoints at 100 Hz from another socket
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.is_set():
                s.sendto(bytes([(7 << 4) | 0x0C, 0]), ("127.0.0.1", server.port))
                time.sleep(0.01)

    try:
        with SyncCrazyflie(server.uri, cf=Crazyflie()) as scf:
            cf = scf.cf
            t_end = time.monotonic() + 2.0
            while time.monotonic() < t_end:  # take off
                cf.commander.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.5)
                time.sleep(0.01)
            th = threading.Thread(target=intruder, daemon=True)
            th.start()
            heights = []
            t_end = time.monotonic() + 2.0
            while time.monotonic() < t_end:
                cf.commander.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.5)
                heights.append(float(server.sim.true_state().position[2]))
                time.sleep(0.01)
            stop.set()
            th.join(1.0)
            assert min(heights) > 0.4 and server.refused_datagrams > 50
            cf.commander.send_stop_setpoint()
    finally:
        stop.set()
        server.close()
        thread.join(2.0)


def test_a_client_that_reconnects_right_after_closing_gets_the_session():
    server = UdpCrazyflieServer(0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        for _ in range(2):  # the second connect comes from a new socket within milliseconds
            with SyncCrazyflie(server.uri, cf=Crazyflie()) as scf:
                assert scf.cf.param.get_value("stabilizer.estimator") == "2"
    finally:
        server.close()
        thread.join(2.0)
