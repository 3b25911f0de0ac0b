"""The flight loop's sidecar: log writes and the terminal status on their own thread.

Measured on the real-time lab lemniscate (2 cores, under load): a rich Live
refresh of the status panel costs 4–8 ms of the 10 ms period on the control
thread (10 times a second), a log step 0.1 ms with a 2–3 ms chunk compression
every 0.5 s. None of it has to happen inside the period. :class:`Sidecar`
takes the loop's ``write_step``/``event`` calls and status snapshots, puts
them on a ``queue.SimpleQueue`` (one C-level append, never blocks) and a
worker thread hands them, in order, to the real flight log and status.

In a lock-step simulation nothing is real-time and determinism matters
more: ``synchronous=True`` calls through directly, on the caller's thread.

A failure of the log or the status on the worker never reaches the control
thread (the flight goes on and lands): the first one is kept in
:attr:`Sidecar.error` for the caller to report once the flight is over; what
comes after it is dropped.
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

from groundstation.flight.loop import FlightLog, StatusSnapshot
from groundstation.records import StepRecord

logger = logging.getLogger(__name__)

_STOP = object()


class Sidecar:
    """A FlightLog (and status sink) that does the work on a worker thread, in order."""

    def __init__(
        self,
        log: FlightLog,
        *,
        status: Callable[[StatusSnapshot], None] | None = None,
        on_phase: Callable[[str], None] | None = None,
        synchronous: bool = False,
    ) -> None:
        self._log = log
        self._status = status
        self._on_phase = on_phase
        self.synchronous = synchronous
        self.error: BaseException | None = None  # the first failure on the worker
        self.items = 0  # calls handed over
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._closed = False
        self._thread: threading.Thread | None = None
        if not synchronous:
            self._thread = threading.Thread(target=self._work, name="flight-sidecar", daemon=True)
            self._thread.start()

    # -- what the loop calls (control thread) ----------------------------------------------
    def vehicle(self, name: str) -> FlightLog:
        """The FlightLog of one vehicle of several: its steps to ``write_vehicle_step(name,
        …)`` of the log (groundstation.flightlog.FlightLogWriter), its events with
        ``source=name``, on this sidecar's worker in the same order as everything else."""
        return _VehicleLog(self, name)

    def write_step(self, record: StepRecord) -> None:
        self._put(self._log.write_step, record)

    def event(self, t: float, level: str, text: str) -> None:
        self._put(self._log.event, t, level, text)

    def status(self, snap: StatusSnapshot) -> None:
        if self._status is not None:
            self._put(self._status, snap)

    def phase(self, name: str) -> None:
        if self._on_phase is not None:
            self._put(self._on_phase, name)

    def _put(self, fn: Callable[..., Any], *args: Any) -> None:
        if self._closed:
            raise RuntimeError("the flight sidecar is closed")
        self.items += 1
        if self.synchronous:
            if self.error is None:
                try:
                    fn(*args)
                except Exception as exc:  # noqa: BLE001 - same contract as the worker
                    logger.error("flight sidecar: %s failed: %s", getattr(fn, "__name__", fn), exc)
                    self.error = exc
        else:
            self._queue.put((fn, args))

    # -- worker ------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            fn, args = item
            if self.error is not None:
                continue  # after a failure: drain, keep the control thread unaffected
            try:
                fn(*args)
            except Exception as exc:  # noqa: BLE001 - kept in self.error for the caller
                logger.error("flight sidecar: %s failed: %s", getattr(fn, "__name__", fn), exc)
                self.error = exc

    def close(self) -> None:
        """Wait until everything handed over is done (then see :attr:`error`). Safe twice."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()

    def _vehicle_step(self, name: str, record: StepRecord) -> None:
        self._put(self._log.write_vehicle_step, name, record)  # type: ignore[attr-defined]

    def _vehicle_event(self, name: str, t: float, level: str, text: str) -> None:
        self._put(functools.partial(self._log.event, source=name), t, level, text)

    def __enter__(self) -> Sidecar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _VehicleLog:
    """One vehicle's view of a :class:`Sidecar` (its steps and events, tagged with its name)."""

    def __init__(self, sidecar: Sidecar, name: str) -> None:
        self._sidecar = sidecar
        self.name = name

    def write_step(self, record: StepRecord) -> None:
        self._sidecar._vehicle_step(self.name, record)

    def event(self, t: float, level: str, text: str) -> None:
        self._sidecar._vehicle_event(self.name, t, level, text)
