"""A live view beside the flight loop: a third consumer of its step records and events.

The loop hands every step record and event to the log (through the flight
sidecar) and, through :class:`LiveStream`, to a viewer. The loop's side of
it is one ``queue.Queue.put_nowait`` per record: when the queue is full (a
viewer that cannot keep up, a stalled socket) the record is dropped and
counted, never waited for. A worker thread wakes every ``batch_s``, takes
whatever is queued and hands it to the sink as one batch, so the viewer
receives columns (one send per entity and batch) instead of 100 small
messages a second.

Several vehicles: :meth:`LiveStream.vehicle` gives each vehicle's FlightLog-shaped
consumer on the same queue; a batch reaches the sink as one ``send`` per vehicle (its
steps and events, ``vehicle=name``) and one for the mission's own events.

A sink that fails (the viewer went away) stops the stream: the first error
is kept in :attr:`LiveStream.error`, what comes after it counts as dropped,
and the flight goes on.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from typing import Protocol

from groundstation.records import StepRecord

logger = logging.getLogger(__name__)

BATCH_S = 0.05
"""[s] how often the worker hands what is queued to the viewer (20 Hz)."""

CAPACITY = 1000
"""Records and events the queue holds (10 s of steps at 100 Hz) before it drops."""


Event = tuple[float, str, str]
"""(t [s, run time], level, text)"""


class LiveSink(Protocol):
    """Where a live stream's batches go (a Rerun recording, a Foxglove server)."""

    def send(
        self, steps: list[StepRecord], events: list[Event], vehicle: str | None = None
    ) -> None:
        """One batch of one vehicle of several (``vehicle``), or of the only one."""

    def close(self) -> None: ...


@dataclass(frozen=True)
class LiveStats:
    """What the live view received and what it dropped."""

    view: str
    where: str  # the URL or address to open
    steps_sent: int
    steps_dropped: int
    events_sent: int
    events_dropped: int
    batches: int
    error: str | None

    def describe(self) -> str:
        text = (
            f"live view ({self.view}): {self.steps_sent} steps and {self.events_sent} events "
            f"streamed in {self.batches} batches, {self.steps_dropped} steps and "
            f"{self.events_dropped} events dropped"
        )
        return text + (f"; stopped early: {self.error}" if self.error else "")


class LiveStream:
    """A FlightLog-shaped consumer (``write_step``, ``event``) that never blocks the caller."""

    def __init__(
        self,
        sink: LiveSink,
        *,
        view: str,
        where: str,
        capacity: int = CAPACITY,
        batch_s: float = BATCH_S,
    ) -> None:
        self._sink = sink
        self.view = view
        self.where = where
        self._queue: queue.Queue[tuple[StepRecord | None, Event | None, str | None]] = queue.Queue(
            maxsize=capacity
        )
        self._batch_s = batch_s
        self._stop = threading.Event()
        self.steps_sent = 0
        self.steps_dropped = 0
        self.events_sent = 0
        self.events_dropped = 0
        self._lost_steps = 0  # handed over but not delivered (worker side: sink failed)
        self._lost_events = 0
        self.batches = 0
        self.error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._work, name="live-view", daemon=True)
        self._thread.start()

    # -- the loop's side (control thread) ----------------------------------------------------
    def write_step(self, record: StepRecord, vehicle: str | None = None) -> None:
        try:
            self._queue.put_nowait((record, None, vehicle))
        except queue.Full:
            self.steps_dropped += 1

    def event(self, t: float, level: str, text: str, vehicle: str | None = None) -> None:
        try:
            self._queue.put_nowait((None, (t, level, text), vehicle))
        except queue.Full:
            self.events_dropped += 1

    def vehicle(self, name: str) -> VehicleStream:
        """The FlightLog-shaped consumer of one vehicle of several."""
        return VehicleStream(self, name)

    # -- worker ------------------------------------------------------------------------------
    def _drain(self) -> None:
        groups: dict[str | None, tuple[list[StepRecord], list[Event]]] = {}
        while True:
            try:
                record, ev, vehicle = self._queue.get_nowait()
            except queue.Empty:
                break
            steps, events = groups.setdefault(vehicle, ([], []))
            if record is not None:
                steps.append(record)
            elif ev is not None:
                events.append(ev)
        if not groups:
            return
        for vehicle, (steps, events) in groups.items():
            if self.error is not None:
                self._lost_steps += len(steps)
                self._lost_events += len(events)
                continue
            try:
                self._sink.send(steps, events, vehicle)
            except Exception as exc:  # noqa: BLE001 - the flight goes on without its viewer
                logger.warning("live view stopped: %s", exc)
                self.error = exc
                self._lost_steps += len(steps)
                self._lost_events += len(events)
                continue
            self.steps_sent += len(steps)
            self.events_sent += len(events)
        if self.error is None:
            self.batches += 1

    def _work(self) -> None:
        while not self._stop.wait(self._batch_s):
            self._drain()
        self._drain()

    def close(self) -> LiveStats:
        """Send what is queued, stop the worker and the sink; what was streamed and dropped."""
        if not self._closed:
            self._closed = True
            self._stop.set()
            self._thread.join(timeout=30)
            try:
                self._sink.close()
            except Exception as exc:  # noqa: BLE001 - reported, the flight is over anyway
                self.error = self.error or exc
        return LiveStats(
            view=self.view,
            where=self.where,
            steps_sent=self.steps_sent,
            steps_dropped=self.steps_dropped + self._lost_steps,
            events_sent=self.events_sent,
            events_dropped=self.events_dropped + self._lost_events,
            batches=self.batches,
            error=None if self.error is None else f"{type(self.error).__name__}: {self.error}",
        )


class VehicleStream:
    """One vehicle's side of a :class:`LiveStream` (``write_step``, ``event``)."""

    def __init__(self, stream: LiveStream, name: str) -> None:
        self._stream = stream
        self.name = name

    def write_step(self, record: StepRecord) -> None:
        self._stream.write_step(record, self.name)

    def event(self, t: float, level: str, text: str) -> None:
        self._stream.event(t, level, text, self.name)


class Tee:
    """One FlightLog that forwards every write to several (the sidecar, the live stream)."""

    def __init__(self, *logs: object) -> None:
        self._logs = logs

    def write_step(self, record: StepRecord) -> None:
        for log in self._logs:
            log.write_step(record)  # type: ignore[attr-defined]

    def event(self, t: float, level: str, text: str) -> None:
        for log in self._logs:
            log.event(t, level, text)  # type: ignore[attr-defined]
