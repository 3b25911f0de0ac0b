"""The memory subsystem through cflib's own MemoryElement classes, unchanged."""

from __future__ import annotations

import threading

import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.mem import (
    LighthouseBsGeometry,
    LighthouseMemHelper,
    MemoryElement,
    Poly4D,
)
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from mock_helpers import answer

from groundstation.drivers.mock import get_simulated_crazyflie, register_mock_driver
from groundstation.drivers.mock.memory import TRAJECTORY_MEMORY_SIZE

register_mock_driver()

URI = "mock://30?lockstep=1"


def _wait(start) -> tuple:  # noqa: ANN001
    return answer(start, "from the memory")


def test_the_memory_list_of_a_crazyflie_21_with_a_lighthouse_deck():
    with SyncCrazyflie(URI, cf=Crazyflie()) as scf:
        mems = scf.cf.mem.mems
        assert [m.type for m in mems] == [
            MemoryElement.TYPE_I2C,
            MemoryElement.TYPE_TRAJ,
            MemoryElement.TYPE_MEMORY_TESTER,
            MemoryElement.TYPE_1W,
            MemoryElement.TYPE_DECK_MEMORY,
            MemoryElement.TYPE_DECKCTRL_DFU,
            MemoryElement.TYPE_LH,
        ]
        assert [m.id for m in mems] == list(range(7))
        (traj,) = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        assert traj.size == TRAJECTORY_MEMORY_SIZE == 4096
        (ow,) = scf.cf.mem.get_mems(MemoryElement.TYPE_1W)
        # read at connect by cflib: the Lighthouse deck's identity
        assert ow.valid and (ow.vid, ow.pid) == (0xBC, 0x10)
        assert ow.elements["Board name"] == "bcLighthouse4"
        assert scf.cf.mem.ow_search(vid=0xBC, pid=0x10) is ow


def test_eeprom_config_block_reads_writes_back_and_survives_a_reboot():
    uri = "mock://31?lockstep=1"
    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:
        (eeprom,) = scf.cf.mem.get_mems(MemoryElement.TYPE_I2C)
        _wait(eeprom.update)
        assert eeprom.valid
        e = eeprom.elements
        assert (e["version"], e["radio_channel"], e["radio_speed"]) == (1, 80, 2)
        assert e["radio_address"] == 0xE7E7E7E7E7 and e["pitch_trim"] == 0.0
        e["radio_channel"], e["radio_address"], e["roll_trim"] = 42, 0xE7E7E7E701, 0.5
        _wait(eeprom.write_data)
    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:  # reconnect: a fresh boot
        (eeprom,) = scf.cf.mem.get_mems(MemoryElement.TYPE_I2C)
        _wait(eeprom.update)
        assert eeprom.valid
        e = eeprom.elements
        assert (e["radio_channel"], e["radio_address"], e["roll_trim"]) == (42, 0xE7E7E7E701, 0.5)


def test_one_wire_deck_memory_writes_back():
    with SyncCrazyflie(URI, cf=Crazyflie()) as scf:
        (ow,) = scf.cf.mem.get_mems(MemoryElement.TYPE_1W)
        ow.elements["Board revision"] = "D"
        _wait(ow.write_data)
        ow.elements = {}
        _wait(ow.update)
        assert ow.valid and ow.elements == {"Board name": "bcLighthouse4", "Board revision": "D"}


def test_deck_memory_lists_the_lighthouse_deck_and_refuses_flashing():
    with SyncCrazyflie(URI, cf=Crazyflie()) as scf:
        (mgr,) = scf.cf.mem.get_mems(MemoryElement.TYPE_DECK_MEMORY)
        (decks,) = _wait(mgr.query_decks)
        assert list(decks) == [0]
        deck = decks[0]
        assert deck.name == "bcLighthouse4"
        assert deck.is_valid and deck.is_started and deck.supports_read
        assert deck.supports_fw_upgrade and not deck.is_bootloader_active
        assert deck.required_length == 104092
        assert deck.read_sync(0, 16) == b"\xff" * 16
        assert not deck.write_sync(0, b"\x00" * 8)


def test_lighthouse_geometry_and_calibration_read_write_and_persist():
    uri = "mock://32?lockstep=1"
    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:
        helper = LighthouseMemHelper(scf.cf)
        (geos,) = _wait(helper.read_all_geos)
        assert sorted(geos) == [0, 1, 2, 3]  # four stations in this build
        assert geos[0].valid and geos[1].valid and not geos[2].valid
        assert geos[0].origin == pytest.approx([-2.0, -2.0, 2.5])
        (calibs,) = _wait(helper.read_all_calibs)
        assert calibs[1].valid and calibs[1].uid == 0x1A2B3C41
        new = LighthouseBsGeometry()
        new.origin = [1.0, 2.0, 3.0]
        new.rotation_matrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        new.valid = True
        (ok,) = _wait(lambda cb: helper.write_geos({2: new}, cb))
        assert ok
        (geos,) = _wait(helper.read_all_geos)
        assert geos[2].valid and geos[2].origin == pytest.approx([1.0, 2.0, 3.0])
        got = threading.Event()
        scf.cf.loc.receivedLocationPacket.add_callback(
            lambda pk: got.set() if pk.type == 11 and pk.data is True else None
        )
        scf.cf.loc.send_lh_persist_data_packet([0, 1, 2], [0, 1])
        assert got.wait(5.0)
    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:  # persisted over a reboot
        (geos,) = _wait(LighthouseMemHelper(scf.cf).read_all_geos)
        assert geos[2].valid and geos[2].origin == pytest.approx([1.0, 2.0, 3.0])


def test_trajectory_memory_takes_poly4d_pieces_and_reads_them_back():
    with SyncCrazyflie(URI, cf=Crazyflie()) as scf:
        (traj,) = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        p = Poly4D(1.5, Poly4D.Poly([0.1 * i for i in range(8)]), Poly4D.Poly(), Poly4D.Poly(),
                   Poly4D.Poly([1.0] * 8))  # fmt: skip
        traj.trajectory = [p, p]
        assert traj.write_data_sync()
        data = bytes(p.pack() * 2)
        (mem, addr, got) = _wait(
            lambda cb: (
                scf.cf.mem.mem_read_cb.add_callback(cb),
                scf.cf.mem.read(traj, 0, len(data)),
            )
        )
        assert (mem.id, addr, bytes(got)) == (traj.id, 0, data)
        assert bytes(get_simulated_crazyflie(30).memory.trajectory[: len(data)]) == data
        too_far = Poly4D(1.0)
        traj.trajectory = [too_far]
        assert not traj.write_data_sync(start_addr=TRAJECTORY_MEMORY_SIZE - 10)


def test_memory_tester_reads_and_verifies_writes():
    with SyncCrazyflie(URI, cf=Crazyflie()) as scf:
        (tester,) = scf.cf.mem.get_mems(MemoryElement.TYPE_MEMORY_TESTER)
        _wait(lambda cb: tester.read_data(250, 60, cb))
        assert tester.readValidationSuccess
        _wait(lambda cb: tester.write_data(1000, 50, cb))
        assert get_simulated_crazyflie(30).memory.tester_write_errors == 0
