"""Crazyflies on simulated Crazyradios, through cflib's radio driver and pyusb unchanged.

The nRF side's safelink and ack-payload rules against the firmware's; three vehicles on two
dongles (two sharing one channel, addresses …01 and …02) reached by the ground station's
driver, each answering from its own position and moved only by its own setpoints; a URI
with no vehicle behind it does not connect (exit 1, no log); two vehicles on one
address and non-radio URIs are refused (exit 2). The whole missions (real time: the
preflight waits for the estimator, several seconds per vehicle) are marked slow.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from swarm_missions import PAIR, fly_text

from groundstation.drivers.mock.crazyradio import (
    SimulatedRadios,
    VehicleSpec,
    last_simulation,
)
from groundstation.drivers.mock.firmware import SimulatedCrazyflie
from groundstation.drivers.mock.nrf import RadioVehicle
from groundstation.flightlog.integrity import verify_log

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

# The shared pair, given 5 s to connect (a radio link's connect is slower than mock://'s).
RADIO_PAIR = PAIR.replace("[geofence]", "[failsafe]\nconnect_timeout_s = 5\n[geofence]", 1)
ONE_DONGLE = ("radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E702")
TWO_DONGLES = ("radio://0/80/2M/E7E7E7E701", "radio://1/90/2M/E7E7E7E702")


def _header(port: int, channel: int, up: int, down: int) -> int:
    return (port << 4) | (up << 3) | (down << 2) | channel


def test_nrf_answers_as_the_firmware():
    """Safelink echo, the answer in the ack of the next packet, empty acks, duplicates."""
    v = RadioVehicle(80, "2M", "E7E7E7E701", SimulatedCrazyflie())
    assert v.receive(bytes([0xFF, 0x05, 0x01])) == bytes([0xFF, 0x05, 0x01])
    # cflib's counters start at 0 after the handshake, the firmware's at 1
    request = bytes([_header(2, 0, 0, 0), 3])  # parameter TOC info (v2)
    first = v.receive(request)
    assert first == bytes([0xF3])  # nothing queued yet: the empty ack (down bit 0)
    assert v.counters.forwarded == 1
    second = v.receive(bytes([_header(15, 3, 1, 1)]))  # a null packet pulls the answer
    assert second[0] >> 4 == 2 and second[0] & 0x03 == 0 and second[1] == 3
    assert second[0] & 0x04 == 0x04  # the firmware's downlink bit, now 1
    again = v.receive(bytes([_header(15, 3, 1, 1)]))  # same bits: a retransmission
    assert again == second  # the host missed the ack: the same payload again
    assert v.counters.duplicates == 1 and v.counters.forwarded == 2


@pytest.fixture(scope="module")
def three_on_two_dongles():
    from groundstation.drivers.cflib_driver import CflibDriver

    specs = [
        VehicleSpec(80, "2M", "E7E7E7E701", (-0.5, 0.0)),
        VehicleSpec(80, "2M", "E7E7E7E702", (0.5, 0.0)),
        VehicleSpec(90, "2M", "E7E7E7E7E7", (0.0, 1.0)),
    ]
    uris = ["radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E702", "radio://1/90/2M"]
    with SimulatedRadios(2, specs) as air:
        drivers = [CflibDriver(u) for u in uris]
        try:
            threads = [threading.Thread(target=d.connect, args=(10.0,)) for d in drivers]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            time.sleep(0.3)
            poses = [d.latest_pose() for d in drivers]
            cf = drivers[1].crazyflie  # only b gets thrust
            drivers[1].arm()
            end = time.monotonic() + 0.8
            while time.monotonic() < end:
                cf.commander.send_setpoint(0.0, 0.0, 0.0, 52000)
                time.sleep(0.01)
            heights = [v.sim.true_state().position[2] for v in air.vehicles]
            cf.commander.send_stop_setpoint()
        finally:
            for d in drivers:
                d.close()
    return air, poses, heights


def test_each_vehicle_answers_from_its_own_place(three_on_two_dongles):
    _, poses, _ = three_on_two_dongles
    for pose, (x, y) in zip(poses, [(-0.5, 0.0), (0.5, 0.0), (0.0, 1.0)], strict=True):
        assert pose is not None
        assert abs(pose.position[0] - x) < 0.05 and abs(pose.position[1] - y) < 0.05


def test_setpoints_reach_only_their_vehicle(three_on_two_dongles):
    _, _, heights = three_on_two_dongles
    assert heights[1] > 0.05  # b climbed on its thrust
    assert heights[0] == pytest.approx(0.0, abs=1e-3) and heights[2] == pytest.approx(0.0, abs=1e-3)


def test_shared_dongle_switches_address_per_packet(three_on_two_dongles):
    air, _, _ = three_on_two_dongles
    shared, alone = air.dongles
    assert shared.counters.acked > 0 and alone.counters.acked > 0
    assert shared.counters.not_acked == 0 and alone.counters.not_acked == 0
    # cflib sets the address before each packet of the other link: a control request each
    assert shared.counters.control > shared.counters.exchanges / 3
    assert alone.counters.control < 20  # its settings never change after the set-up


def _fly(tmp_path: Path, uris, *options: str, tag: str = "f"):
    return fly_text(tmp_path, RADIO_PAIR, *options, uris=list(uris), tag=tag)


def test_uri_without_vehicle_does_not_connect(tmp_path):
    """a's Crazyflie is set to …03: a's URI …01 gets no ack, cflib loses the link, none flies."""
    sim = ["--sim-radio"]
    for u in ("radio://0/80/2M/E7E7E7E703", ONE_DONGLE[1]):
        sim += ["--sim-crazyflie", u]
    result, log, _ = _fly(tmp_path, ONE_DONGLE, *sim)
    assert result.exit_code == 1, result.output
    assert "vehicle a (radio://0/80/2M/E7E7E7E701) did not connect" in result.output
    assert "none of the 2 vehicles flew" in result.output
    assert not log.exists()  # nothing connected: no log, as with a real radio
    assert "simulated radio 0: " in result.output and " not acked" in result.output
    air = last_simulation()
    assert air is not None and air.dongles[0].counters.not_acked >= 100
    assert all(v.sim.true_state().position[2] == 0.0 for v in air.vehicles)


@pytest.mark.parametrize(
    ("uris", "options", "message"),
    [
        (
            ("radio://0/80/2M/E7E7E7E701", "radio://1/80/2M/E7E7E7E701"),
            (),
            "share radio channel 80, 2M, address E7E7E7E701",
        ),
        (
            ("mock://0?x=-0.4", "mock://1?x=0.4"),
            ("--sim-radio",),
            "flies radio:// URIs only",
        ),
        (ONE_DONGLE, ("--sim-crazyflie", ONE_DONGLE[0]), "add --sim-radio"),
        (ONE_DONGLE, ("--sim-radio", "--onboard"), "--onboard with --sim-radio"),
    ],
)
def test_bad_radio_setups_exit_2(tmp_path, uris, options, message):
    result, log, _ = _fly(tmp_path, uris, *options)
    assert result.exit_code == 2, result.output
    assert message in result.output.replace("\n", " ")
    assert not log.exists()


def _watch_heights(stop: threading.Event, top: dict[int, float]) -> None:
    while not stop.is_set():
        air = last_simulation()
        if air is not None and air.active:
            for i, v in enumerate(air.vehicles):
                top[i] = max(top.get(i, 0.0), float(v.sim.true_state().position[2]))
        stop.wait(0.05)


@pytest.mark.slow
@pytest.mark.parametrize("uris", [ONE_DONGLE, TWO_DONGLES], ids=["one-dongle", "two-dongles"])
def test_two_vehicles_fly_the_mission_over_the_radio(tmp_path, uris):
    """End to end in real time: both connect, fly the hover side by side and land."""
    top: dict[int, float] = {}
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_heights, args=(stop, top), daemon=True)
    watcher.start()
    try:
        result, log, doc = _fly(tmp_path, uris, "--sim-radio")
    finally:
        stop.set()
        watcher.join()
    assert result.exit_code == 0, result.output
    assert doc["mission"]["completed"] is True
    # real time on a shared machine: a tick past its deadline is skipped, not sent late
    assert all(140 <= doc["vehicles"][n]["control_actions"] <= 150 for n in "ab")
    assert verify_log(log).ok
    air = last_simulation()
    assert len(air.dongles) == (1 if uris == ONE_DONGLE else 2)
    for i, x in enumerate((-0.4, 0.4)):
        assert top[i] > 0.35  # the true vehicle climbed to the 0.4 m hover
        p = air.vehicles[i].sim.true_state().position
        assert abs(p[0] - x) < 0.1 and abs(p[1]) < 0.1 and p[2] < 0.05  # landed at its place
