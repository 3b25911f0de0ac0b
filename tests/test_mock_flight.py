"""Flights through cflib's unchanged stack against mock:// (issue 3, "Must show").

The real-time tests use only cflib's public API (Crazyflie, SyncCrazyflie,
LogConfig, SyncLogger, param, commander, supervisor); the lock-step ones add
the mock's clock (to move simulated time) and its registry (to check the
true state behind the estimate).
"""

from __future__ import annotations

import glob
import os
import threading
import time

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from mock_helpers import HOLD_S, TARGET_Z, LatestPose, fly_lockstep, fly_with_synclogger

from groundstation.core.errors import ConnectTimeoutError
from groundstation.drivers.connect import open_with_timeout, wait_for_estimator
from groundstation.drivers.mock import get_clock, get_simulated_crazyflie, register_mock_driver

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

register_mock_driver()


def _set_param_and_wait(cf: Crazyflie, name: str, value: float) -> str:
    got = threading.Event()
    seen: list[str] = []

    def cb(_name: str, v: str) -> None:
        seen.append(v)
        got.set()

    group, short = name.split(".")
    cf.param.add_update_callback(group=group, name=short, cb=cb)
    cf.param.set_value(name, value)
    assert got.wait(5.0), f"no echo for {name}"
    cf.param.remove_update_callback(group=group, name=short, cb=cb)
    return seen[-1]


def test_toc_cache_connect_param_and_rpyt_hover_real_time(tmp_path):
    """Connect, TOCs (then from cache), set a parameter, unlock, take off with
    send_setpoint to 0.5 m, hold within 5 cm for 5 s at 100 Hz, land, disconnect."""
    ro, rw = str(tmp_path / "ro"), str(tmp_path / "rw")
    os.makedirs(ro)
    with SyncCrazyflie("mock://0", cf=Crazyflie(ro_cache=ro, rw_cache=rw)) as scf:
        scf.wait_for_params()
        log_toc = scf.cf.log.toc.toc
        assert "x" in log_toc["stateEstimate"] and "quat" in log_toc["stateEstimateZ"]
        assert scf.cf.param.get_value("stabilizer.estimator") == "2"
        assert scf.cf.param.get_value("deck.bcLighthouse4") == "1"
        uncached_in = get_simulated_crazyflie(0).packets_in
    cache_files = sorted(glob.glob(rw + "/*.json"))
    assert len(cache_files) == 2  # log and param TOCs: distinct CRCs

    with SyncCrazyflie("mock://0", cf=Crazyflie(ro_cache=ro, rw_cache=rw)) as scf:
        scf.wait_for_params()
        sim = get_simulated_crazyflie(0)
        # from cache: no TOC items requested, only the two TOC infos and the values
        n_toc_items = len(sim.log_vars) + len(sim.params)
        assert sim.packets_in <= uncached_in - n_toc_items
        assert set(scf.cf.param.toc.toc) >= {"stabilizer", "kalman", "pid_rate"}

        assert _set_param_and_wait(scf.cf, "posCtlPid.thrustBase", 38000) == "38000"
        assert sim.param_value("posCtlPid.thrustBase") == 38000.0
        with pytest.raises(AttributeError):  # read-only in the TOC
            scf.cf.param.set_value("deck.bcLighthouse4", 0)

        rec = fly_with_synclogger(scf, mode="thrust")
        assert len(rec.hold_z) >= 0.9 * 100 * HOLD_S  # stateEstimate at 100 Hz
        assert max(abs(z - TARGET_Z) for z in rec.hold_z) < 0.05
        periods = np.diff(rec.hold_ts_ms)
        assert np.median(periods) == 10  # firmware timestamps 10 ms apart
        time.sleep(0.3)
        state = sim.quad.state
        assert state.on_ground and not state.crashed
    assert not scf.is_link_open()


def test_zdistance_hover_real_time():
    with SyncCrazyflie("mock://1", cf=Crazyflie()) as scf:
        rec = fly_with_synclogger(scf, mode="zdistance")
        assert len(rec.hold_z) >= 0.9 * 100 * HOLD_S
        assert max(abs(z - TARGET_Z) for z in rec.hold_z) < 0.05
        time.sleep(0.3)
        assert get_simulated_crazyflie(1).quad.state.on_ground


@pytest.mark.parametrize("mode", ["thrust", "zdistance"])
def test_lockstep_hover_is_deterministic_and_tracks_the_truth(mode):
    records, truths = [], []
    for _ in range(2):
        with SyncCrazyflie("mock://2?lockstep=1&seed=5", cf=Crazyflie()) as scf:
            clock = get_clock(2)
            sim = get_simulated_crazyflie(2)
            rec = fly_lockstep(scf.cf, clock, mode=mode)
            records.append(rec)
            truths.append(sim.quad.state.position.copy())
            assert max(abs(z - TARGET_Z) for z in rec.hold_z) < 0.05
            assert len(rec.hold_z) == 100 * HOLD_S
            # a sample per 10 ms of simulated time, none lost or late
            assert rec.hold_ts_ms == sorted(set(rec.hold_ts_ms))
            assert np.all(np.diff(rec.hold_ts_ms) == 10)
            assert sim.quad.state.on_ground and not sim.quad.crashed
    assert records[0].hold_z == records[1].hold_z  # same seed, same clock: same flight
    np.testing.assert_array_equal(truths[0], truths[1])


def _bits(cf: Crazyflie) -> int:
    time.sleep(0.12)  # cflib caches the bitfield for 0.1 s of wall time
    return cf.supervisor.read_bitfield()


def test_watchdog_levels_then_stops_and_locks():
    """Stop sending while flying tilted: level after 0.5 s, motors off and locked after 2 s."""
    from cflib.crazyflie.supervisor import BIT_IS_FLYING, BIT_IS_LOCKED

    with SyncCrazyflie("mock://3?lockstep=1", cf=Crazyflie()) as scf:
        cf, clock = scf.cf, get_clock(3)
        sim = get_simulated_crazyflie(3)
        pose = LatestPose()
        from cflib.crazyflie.log import LogConfig

        lc = LogConfig("att", 10)
        for v in ("stateEstimate.roll", "stateEstimate.z", "motor.m1", "motor.m3"):
            lc.add_variable(v)
        lc.data_received_cb.add_callback(pose)
        cf.log.add_config(lc)
        lc.start()
        t = clock.now()
        for _ in range(200):  # climb to ~0.5 m on board, then tilt 8° in roll
            cf.commander.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.5)
            t += 0.01
            clock.sleep_until(t)
        for _ in range(50):
            cf.commander.send_zdistance_setpoint(8.0, 0.0, 0.0, 0.5)
            t += 0.01
            clock.sleep_until(t)
        assert pose.data["stateEstimate.roll"] == pytest.approx(8.0, abs=1.5)
        assert _bits(cf) & (1 << BIT_IS_FLYING)
        last = clock.now()
        clock.sleep_until(last + 0.45)  # before the 0.5 s timeout: still tilted
        assert pose.data["stateEstimate.roll"] > 5.0
        clock.sleep_until(last + 1.5)  # levelled, height kept
        assert abs(pose.data["stateEstimate.roll"]) < 1.0
        assert pose.data["stateEstimate.z"] == pytest.approx(0.5, abs=0.1)
        assert pose.data["motor.m1"] > 0 and not _bits(cf) & (1 << BIT_IS_LOCKED)
        clock.sleep_until(last + 2.1)  # shut down: motors stop, supervisor locks
        assert pose.data["motor.m1"] == 0 and pose.data["motor.m3"] == 0
        assert _bits(cf) & (1 << BIT_IS_LOCKED)
        assert cf.supervisor.is_locked
        # a locked Crazyflie ignores setpoints
        for _ in range(20):
            cf.commander.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.5)
            t = clock.now() + 0.01
            clock.sleep_until(t)
        assert pose.data["motor.m1"] == 0
        clock.sleep_until(clock.now() + 1.0)
        assert sim.quad.state.on_ground


def test_thrust_is_locked_until_a_zero_thrust_setpoint():
    with SyncCrazyflie("mock://4?lockstep=1", cf=Crazyflie()) as scf:
        cf, clock = scf.cf, get_clock(4)
        sim = get_simulated_crazyflie(4)
        t = clock.now()
        for _ in range(50):
            cf.commander.send_setpoint(0.0, 0.0, 0.0, 50000)
            t += 0.01
            clock.sleep_until(t)
        assert sim.quad.state.motor_pwm.max() == 0.0
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        for _ in range(5):
            cf.commander.send_setpoint(0.0, 0.0, 0.0, 999)  # below 1000 is 0
            t += 0.01
            clock.sleep_until(t)
        assert sim.quad.state.motor_pwm.max() == 0.0
        for _ in range(5):
            cf.commander.send_setpoint(0.0, 0.0, 0.0, 65000)  # capped at 60000
            t += 0.01
            clock.sleep_until(t)
        assert sim.quad.setpoint.thrust_pwm == 60000.0
        assert sim.quad.state.motor_pwm.max() > 0.0


def test_silent_device_connect_fails_within_the_timeout():
    scf = SyncCrazyflie("mock://5?silent=1", cf=Crazyflie())
    with pytest.raises(ConnectTimeoutError, match="no answer"):
        open_with_timeout(scf, 0.5)
    assert not scf.is_link_open()


def test_estimator_reset_converges_in_lockstep():
    with SyncCrazyflie("mock://6?lockstep=1", cf=Crazyflie()) as scf:
        clock = get_clock(6)
        took = wait_for_estimator(scf, clock=clock, timeout_s=20.0)
        # ten 500 ms samples spanning < 0.001 after the variance decayed (τ = 0.3 s)
        assert 4.5 <= took <= 10.0
        assert get_simulated_crazyflie(6).estimator.var < 1e-3


def test_cflib_reset_estimator_works_in_real_time(capsys):
    """cflib.utils.reset_estimator: ten 500 ms variance samples spanning < 0.001 (≈ 5 s)."""
    from cflib.utils.reset_estimator import reset_estimator

    with SyncCrazyflie("mock://10", cf=Crazyflie()) as scf:
        scf.wait_for_params()
        reset_estimator(scf)
        assert "success" in capsys.readouterr().out
        sim = get_simulated_crazyflie(10)
        assert sim.param_value("kalman.resetEstimation") == 0.0
        assert sim.estimator.var < 1e-3
