"""The vehicles of a mission connect at once (swarm.connect_all), all or none.

Fake drivers stand in for links: two that can only finish while the other is connecting
too (a barrier) show the connects overlap; one that fails cancels the others, which end
as Cancelled, and the failure is the one reported.
"""

from __future__ import annotations

import threading
import time

from groundstation.core.errors import ConnectTimeoutError
from groundstation.drivers.base import Cancelled
from groundstation.flight.loop import Interrupt
from groundstation.flight.swarm import connect_all

WAIT_S = 5.0  # [s, wall] bound on every wait (never reached when the code is right)


class _Fake:
    def __init__(self, uri: str, connect) -> None:
        self.uri = uri
        self._connect = connect

    def connect(self, timeout_s: float, cancel=None) -> None:
        self._connect(cancel)


def test_connects_overlap():
    barrier = threading.Barrier(2, timeout=WAIT_S)
    drivers = [_Fake(f"mock://{i}", lambda cancel: barrier.wait()) for i in range(2)]
    assert connect_all(drivers, 1.0, Interrupt()) == [None, None]


def test_one_failure_cancels_the_others():
    def waits_for_cancel(cancel) -> None:
        deadline = time.monotonic() + WAIT_S
        while not cancel():
            assert time.monotonic() < deadline, "never cancelled"
            time.sleep(0.005)
        raise Cancelled("connecting cancelled; the link is closed")

    def fails(cancel) -> None:
        raise ConnectTimeoutError("no answer from mock://1")

    drivers = [_Fake("mock://0", waits_for_cancel), _Fake("mock://1", fails)]
    out = connect_all(drivers, 1.0, Interrupt())
    assert isinstance(out[0], Cancelled)
    assert isinstance(out[1], ConnectTimeoutError) and "mock://1" in str(out[1])
