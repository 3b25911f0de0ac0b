"""The link as cflib drives it: bandwidth over UDP, cflib's URI options, power switch,
warm boot, console."""

from __future__ import annotations

import logging
import struct
import subprocess
import sys
import threading
from pathlib import Path

import cflib.crtp
import pytest
from cflib.bootloader.cloader import Cloader
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort
from cflib.utils.power_switch import PowerSwitch
from mock_helpers import free_udp_port

from groundstation.drivers.mock import get_clock, get_simulated_crazyflie, register_mock_driver

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

GROUNDSTATION = Path(sys.executable).with_name("groundstation")
register_mock_driver()


@pytest.fixture(scope="module", autouse=True)
def _udp_driver():
    if not any(c.__name__ == "UdpDriver" for c in cflib.crtp.CLASSES):
        cflib.crtp.init_drivers()


def _echo_burst(uri: str, count: int, size: int) -> list[int]:
    """cflib's link bandwidth test: ``count`` echoes sent back to back, then received."""
    link = cflib.crtp.get_link_driver(uri)
    try:
        for i in range(count):
            pk = CRTPPacket()
            pk.set_header(CRTPPort.LINKCTRL, 0)
            pk.data = struct.pack("<" + "I" * (size // 4), *[i] * (size // 4))
            link.send_packet(pk)
        got: list[int] = []
        while len(got) < count:
            pk = link.receive_packet(3.0)
            if pk is None:
                break
            if pk.port == CRTPPort.LINKCTRL and pk.channel == 0:
                got.append(struct.unpack("<I", pk.data[:4])[0])
        return got
    finally:
        link.close()


def test_bandwidth_test_over_udp_loses_no_echo():
    port = free_udp_port()
    proc = subprocess.Popen(
        [str(GROUNDSTATION), "sim-cf", "--port", str(port)], stderr=subprocess.PIPE, text=True
    )
    try:
        assert f"udp://127.0.0.1:{port}" in proc.stderr.readline()
        for size in (28, 4):
            assert _echo_burst(f"udp://127.0.0.1:{port}", 1000, size) == list(range(1000))
    finally:
        proc.terminate()
        proc.wait(10)


def test_cflib_uri_options_are_accepted():
    with SyncCrazyflie("mock://50?safelink=1&autoping=1&ackfilter=0&lockstep=1", cf=Crazyflie()):
        assert get_simulated_crazyflie(50).powered


def test_power_switch_turns_the_vehicle_off_and_on_and_reboots_it(caplog):
    uri = "mock://51"
    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:
        first = get_simulated_crazyflie(51)
        switch = PowerSwitch(uri)  # attaches to the running vehicle
        switch.stm_power_down()
        switch.close()
        assert not first.powered
        bits = threading.Event()
        scf.cf.add_port_callback(CRTPPort.SUPERVISOR, lambda _pk: bits.set())
        pk = CRTPPacket()
        pk.set_header(CRTPPort.SUPERVISOR, 0)
        pk.data = bytes([0x0C])
        scf.cf.send_packet(pk)
        assert not bits.wait(0.5)  # the STM32 is off: no answer
        switch = PowerSwitch(uri)
        switch.stm_power_up()  # boots again: a fresh firmware
        switch.close()
        second = get_simulated_crazyflie(51)
        assert second is not first and second.powered
        scf.cf.send_packet(pk)
        assert bits.wait(2.0)
        switch = PowerSwitch(uri)
        switch.reboot_to_fw()
        switch.close()
        assert get_simulated_crazyflie(51) is not second
        with caplog.at_level(logging.ERROR):
            switch = PowerSwitch(uri)
            switch.reboot_to_bootloader()
            switch.close()
        assert "no bootloader" in caplog.text and "flashing" in caplog.text


def test_warm_boot_to_firmware_through_cloader():
    with SyncCrazyflie("mock://52", cf=Crazyflie()):
        first = get_simulated_crazyflie(52)
        loader = Cloader(None)
        loader.link = cflib.crtp.get_link_driver("mock://52?safelink=0")
        assert loader.reset_to_firmware(0xFF)  # answers as the radio chip does
        loader.close()
        assert get_simulated_crazyflie(52) is not first


def test_console_shows_the_boot_lines():
    text: list[str] = []
    cf = Crazyflie()
    cf.console.receivedChar.add_callback(text.append)
    with SyncCrazyflie("mock://53?lockstep=1", cf=cf):
        get_clock(53).sleep_until(0.1)
    out = "".join(text)
    assert "SYS: Crazyflie 2.1 is up and running!" in out
    assert "STAB: Starting stabilizer loop" in out
