"""mock:// URIs: parsing, clear errors for bad values, and faults seen through cflib."""

from __future__ import annotations

import math

import cflib.crtp
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from mock_helpers import LatestPose, pose_config

from groundstation.core.errors import UserInputError
from groundstation.drivers.mock import get_clock, get_simulated_crazyflie, register_mock_driver
from groundstation.drivers.mock.faults import Faults, parse_mock_uri

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

register_mock_driver()


def test_defaults_and_all_parameters():
    assert parse_mock_uri("mock://0").faults == Faults()
    u = parse_mock_uri(
        "mock://3?loss=0.1&latency_ms=25&silent=1&dropout_after_s=4&dropout_s=2"
        "&vbat=3.8&lockstep=1&seed=9"
    )
    assert u.number == 3
    f = u.faults
    assert (f.loss, f.latency_ms, f.silent, f.vbat, f.lockstep, f.seed) == (
        0.1,
        25.0,
        True,
        3.8,
        True,
        9,
    )
    assert f.in_dropout(4.0) and f.in_dropout(5.99) and not f.in_dropout(6.0)
    assert not f.in_dropout(3.9)
    assert not parse_mock_uri("mock://0").faults.in_dropout(1e6)
    assert math.isinf(Faults().dropout_after_s)


@pytest.mark.parametrize(
    ("uri", "names"),
    [
        ("mock://0?loss=1.5", ["loss", "[0, 1)"]),
        ("mock://0?loss=abc", ["loss"]),
        ("mock://0?latency_ms=-3", ["latency_ms"]),
        ("mock://0?silent=maybe", ["silent", "silent=1"]),
        ("mock://0?vbat=9", ["vbat", "V"]),
        ("mock://0?lockstep=2", ["lockstep"]),
        ("mock://0?dropout_s=x", ["dropout_s"]),
        ("mock://0?seed=1.5", ["seed"]),
        ("mock://0?speed=2", ["speed", "known"]),
        ("mock://x", ["device number", "mock://0"]),
    ],
)
def test_bad_values_name_the_parameter_and_the_fix(uri, names):
    with pytest.raises(UserInputError) as err:
        parse_mock_uri(uri)
    for n in names:
        assert n in str(err.value)


def test_register_is_idempotent_and_other_uris_are_not_ours():
    register_mock_driver()
    register_mock_driver()
    assert sum(c.__name__ == "MockDriver" for c in cflib.crtp.CLASSES) == 1
    from cflib.crtp.exceptions import WrongUriType

    from groundstation.drivers.mock import MockDriver

    with pytest.raises(WrongUriType):
        MockDriver().connect("radio://0/80/2M", None, None)


def test_vbat_reaches_the_ground_station():
    with SyncCrazyflie("mock://7?vbat=3.7&lockstep=1", cf=Crazyflie()) as scf:
        from cflib.crazyflie.log import LogConfig

        pose = LatestPose()
        lc = LogConfig("pm", 100)
        lc.add_variable("pm.vbat")
        lc.add_variable("pm.state")
        lc.data_received_cb.add_callback(pose)
        scf.cf.log.add_config(lc)
        lc.start()
        clock = get_clock(7)
        clock.sleep_until(clock.now() + 0.5)
        assert pose.data["pm.vbat"] == pytest.approx(3.7, abs=0.02)
        assert pose.data["pm.state"] == 0


def test_dropout_through_cflib_pose_stops_then_resumes():
    with SyncCrazyflie(
        "mock://8?lockstep=1&dropout_after_s=1&dropout_s=0.5", cf=Crazyflie()
    ) as scf:
        pose = LatestPose()
        lc = pose_config()
        lc.data_received_cb.add_callback(pose)
        scf.cf.log.add_config(lc)
        lc.start()
        clock = get_clock(8)
        clock.sleep_until(1.0)
        n = pose.count
        assert n >= 95
        clock.sleep_until(1.49)
        assert pose.count == n  # stale: nothing arrived for 0.5 s
        clock.sleep_until(1.6)
        assert pose.count > n


def test_latency_delays_log_data_in_real_time_too():
    """Log data (real time) arrive latency_ms late: the firmware timestamp lags the sim clock.

    (Every request/response of the connect sequence pays the round trip too.)
    """
    with SyncCrazyflie("mock://9?latency_ms=20", cf=Crazyflie()) as scf:
        pose = LatestPose()
        lc = pose_config()
        lc.data_received_cb.add_callback(pose)
        scf.cf.log.add_config(lc)
        lc.start()
        import time

        time.sleep(0.6)
        now_ms = get_clock(9).now() * 1000.0
        with pose.lock:
            lag = now_ms - pose.ts_ms
        assert lag >= 20.0
        assert get_simulated_crazyflie(9).faults.latency_ms == 20.0
