"""The cflib driver's setpoint sender: a send that blocks in cflib does not hold up the caller.

cflib's radio driver blocks ``send_packet`` while its one-packet out queue is full. A fake
commander that blocks the same way (until the test lets it go) stands in for the link; the
driver must return from ``send`` at once, let a newer setpoint replace one still waiting
(counted), and send a stop after the setpoint already going out, superseding the waiting one.
"""

from __future__ import annotations

import math
import threading
import time

import pytest

from groundstation.core.command import Command, CommandMode
from groundstation.drivers.cflib_driver import CflibDriver

WAIT_S = 5.0  # [s, wall] generous bound on the sender thread's hand-overs (never reached)


class _BlockingCommander:
    """Records what goes out; the first setpoint blocks until ``release`` is set."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, float]] = []
        self.release = threading.Event()
        self.entered = threading.Event()

    def send_setpoint(self, roll, pitch, yawrate, thrust) -> None:
        self.entered.set()
        assert self.release.wait(WAIT_S)
        self.sent.append(("setpoint", float(thrust)))

    def send_stop_setpoint(self) -> None:
        self.sent.append(("stop", math.nan))


class _FakeCrazyflie:
    def __init__(self) -> None:
        self.commander = _BlockingCommander()
        self.link = object()


def _command(thrust_n: float) -> Command:
    return Command(
        mode=CommandMode.THRUST, roll=0.0, pitch=0.0, yaw_rate=0.0, thrust=thrust_n, z=math.nan
    )


@pytest.fixture
def driver():
    d = CflibDriver("radio://0/80/2M/E7E7E7E701")
    d._cf = _FakeCrazyflie()
    d._start_sender()
    yield d
    d._cf.commander.release.set()
    d._cf = None
    d.close()


def test_a_blocking_link_does_not_block_send_and_the_newest_setpoint_wins(driver):
    cmd = driver._cf.commander
    driver.send(_command(0.20))
    assert cmd.entered.wait(WAIT_S)  # the sender thread is now stuck in cflib's send
    start = time.monotonic()
    driver.send(_command(0.25))  # waits in the mailbox
    driver.send(_command(0.30))  # replaces it
    returned_s = time.monotonic() - start
    assert driver.setpoints_superseded() == 1
    assert cmd.sent == []  # nothing went out yet: the calls above did not wait for the link
    assert returned_s < WAIT_S
    cmd.release.set()
    deadline = time.monotonic() + WAIT_S
    while len(cmd.sent) < 2 and time.monotonic() < deadline:
        time.sleep(0.001)
    thrusts = [t for kind, t in cmd.sent]
    assert len(thrusts) == 2 and thrusts[0] < thrusts[1]  # 0.20 N, then 0.30 N; 0.25 N never


def test_a_stop_goes_after_the_setpoint_in_flight_and_supersedes_the_waiting_one(driver):
    cmd = driver._cf.commander
    driver.send(_command(0.20))
    assert cmd.entered.wait(WAIT_S)
    driver.send(_command(0.30))
    threading.Timer(0.05, cmd.release.set).start()
    driver.stop_motors()  # waits for the setpoint going out, then the stop: in call order
    assert [kind for kind, _ in cmd.sent] == ["setpoint", "stop"]
    assert driver.setpoints_superseded() == 1
    time.sleep(0.05)  # the sender thread has nothing left to send after the stop
    assert [kind for kind, _ in cmd.sent] == ["setpoint", "stop"]
