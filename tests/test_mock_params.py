"""Persistent parameters and the parameter misc channel through cflib's Param API."""

from __future__ import annotations

import threading

import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from mock_helpers import answer

from groundstation.drivers.mock import get_simulated_crazyflie, register_mock_driver

register_mock_driver()

NAME = "supervisor.crashDetectGs"


def _call(start) -> tuple:  # noqa: ANN001
    return answer(start, "on the parameter misc channel")


def _set(cf: Crazyflie, name: str, value: float) -> None:
    got = threading.Event()
    group, short = name.split(".")
    cf.param.add_update_callback(group=group, name=short, cb=lambda *_: got.set())
    cf.param.set_value(name, value)
    assert got.wait(5.0)


def test_persistent_flags_store_get_state_clear_and_reboot():
    uri = "mock://40?lockstep=1"
    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:
        param = scf.cf.param
        toc = param.toc
        assert toc.get_element_by_complete_name(NAME).is_persistent()
        assert toc.get_element_by_complete_name("supervisor.tmblChckEn").is_persistent()
        assert not toc.get_element_by_complete_name("kalman.resetEstimation").is_persistent()
        with pytest.raises(AttributeError, match="not persistent"):
            param.persistent_store("kalman.resetEstimation", lambda *_: None)

        _, state = _call(lambda cb: param.persistent_get_state(NAME, cb))
        assert (state.is_stored, state.default_value, state.stored_value) == (False, 0.0, None)
        _set(scf.cf, NAME, 3.5)
        assert _call(lambda cb: param.persistent_store(NAME, cb)) == (NAME, True)
        _, state = _call(lambda cb: param.persistent_get_state(NAME, cb))
        assert (state.is_stored, state.default_value, state.stored_value) == (True, 0.0, 3.5)
        _set(scf.cf, NAME, 1.0)  # not stored: lost at the reboot
        assert _call(lambda cb: param.get_default_value(NAME, cb)) == (NAME, 0.0)

    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:  # reboot: the stored value is applied
        param = scf.cf.param
        assert float(param.get_value(NAME)) == 3.5
        assert get_simulated_crazyflie(40).supervisor.p_crash_gs.value == 3.5
        assert _call(lambda cb: param.persistent_clear(NAME, cb)) == (NAME, True)
        _, state = _call(lambda cb: param.persistent_get_state(NAME, cb))
        assert not state.is_stored
        assert _call(lambda cb: param.persistent_clear(NAME, cb)) == (NAME, False)

    with SyncCrazyflie(uri, cf=Crazyflie()) as scf:
        assert float(scf.cf.param.get_value(NAME)) == 0.0


def test_set_value_raw_by_name_and_default_of_a_read_only_parameter():
    with SyncCrazyflie("mock://41?lockstep=1", cf=Crazyflie()) as scf:
        param = scf.cf.param
        param.set_value_raw("posCtlPid.thrustBase", 0x09, 39000)  # u16 by name (misc 0)
        sim = get_simulated_crazyflie(41)
        deadline = threading.Event()
        for _ in range(100):
            if sim.param_value("posCtlPid.thrustBase") == 39000.0:
                break
            deadline.wait(0.01)
        assert sim.quad.controller.gains.thrust_base == 39000.0
        assert _call(lambda cb: param.get_default_value("deck.bcLighthouse4", cb)) == (
            "deck.bcLighthouse4",
            None,
        )
        assert _call(lambda cb: param.get_default_value("posCtlPid.thrustBase", cb))[1] == 36000
