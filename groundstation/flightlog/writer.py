"""Recording flight logs: MCAP, protobuf encoding, crash-tolerant.

The format: docs/contracts.md#flight-logs-mcap.

A log is an MCAP file (https://mcap.dev/spec) whose channels all use the
``protobuf`` message encoding, so Foxglove and Rerun decode it without our code:

=================  =============================================  =======================
topic              schema                                         per
=================  =============================================  =======================
``/cf/pose``       ``foxglove.PoseInFrame`` (frame ``world``)     step
``/tf``            ``foxglove.FrameTransform`` (``world → cf``)   step
``/cf/velocity``   ``groundstation.flightlog.Velocity``           step
``/reference``     ``groundstation.flightlog.Reference``          step
``/control``       ``groundstation.flightlog.Control``            step (one entry per axis)
``/command``       ``groundstation.flightlog.Command``            step with a command sent
``/timing``        ``groundstation.flightlog.Timing``             step
``/events``        ``foxglove.Log``                               event
=================  =============================================  =======================

Several vehicles (a ``[[vehicles]]`` mission, ``vehicles=(name, …)``): each vehicle's step
topics are its own, prefixed with ``/<name>`` (``/a/cf/pose``, ``/a/tf`` with child frame
``a``, …, ``/a/timing``), its steps numbered on their own; the events of all vehicles and
of the mission share ``/events``, each ``foxglove.Log`` naming its vehicle (``name``; the
mission's own events: ``groundstation``); ``run`` metadata ``vehicles`` lists the names.

Every message of step ``k`` carries MCAP ``sequence = k`` (mod 2³²) and
``log_time = start_time_ns + t_k`` [ns], so a reader joins a step's messages
exactly. Metadata records: ``run`` (what the caller passes: mission,
controller, design hash, ``geofence_min``/``geofence_max`` as ``"x,y,z"`` in
metres, …), ``versions`` (package, cflib, numpy, mcap, protobuf, Python) and
``log`` (format version, start time). The mission file is an attachment.

Crash tolerance: the open chunk is closed and handed to the operating system
(``Writer.flush``) at least every ``flush_interval_s`` of the writer's clock,
checked on every write, so a process killed by SIGKILL loses at most the last
interval plus one step. When writes stop (a stall, a hang in preflight), a timer
thread flushes what is pending within 1.5 intervals. ``fsync=True`` also survives
a power cut, at the cost of a disk sync per interval. A file cut off this way has
no summary and footer; ``groundstation logs recover`` rewrites it into a complete
one.
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import threading
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from importlib import metadata as importlib_metadata
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set

from groundstation.core.errors import LogFileError
from groundstation.flightlog.proto import flightlog_pb2 as pb
from groundstation.records import StepRecord

logger = logging.getLogger(__name__)

FORMAT_VERSION = "1"
"""Version of the topic/schema layout above; bump on incompatible changes."""

PROFILE = "groundstation"
"""MCAP header profile of our logs."""

WORLD_FRAME = "world"
BODY_FRAME = "cf"

TOPIC_POSE = "/cf/pose"
TOPIC_TF = "/tf"
TOPIC_VELOCITY = "/cf/velocity"
TOPIC_REFERENCE = "/reference"
TOPIC_CONTROL = "/control"
TOPIC_COMMAND = "/command"
TOPIC_TIMING = "/timing"
TOPIC_EVENTS = "/events"

STEP_TOPICS = (
    TOPIC_POSE,
    TOPIC_TF,
    TOPIC_VELOCITY,
    TOPIC_REFERENCE,
    TOPIC_CONTROL,
    TOPIC_COMMAND,
    TOPIC_TIMING,
)
"""Topics written by ``write_step`` (``/command`` only when a command was sent)."""

_TOPIC_TYPES: dict[str, Any] = {
    TOPIC_POSE: PoseInFrame,
    TOPIC_TF: FrameTransform,
    TOPIC_VELOCITY: pb.Velocity,
    TOPIC_REFERENCE: pb.Reference,
    TOPIC_CONTROL: pb.Control,
    TOPIC_COMMAND: pb.Command,
    TOPIC_TIMING: pb.Timing,
    TOPIC_EVENTS: Log,
}

METADATA_RUN = "run"
METADATA_VERSIONS = "versions"
METADATA_LOG = "log"
METADATA_METRICS = "metrics"

EVENT_LEVELS: dict[str, int] = {
    "debug": Log.DEBUG,
    "info": Log.INFO,
    "warning": Log.WARNING,
    "error": Log.ERROR,
    "fatal": Log.FATAL,
}
"""Event level names accepted by ``FlightLogWriter.event`` → ``foxglove.Log.Level``."""

_SEQUENCE_MODULUS = 2**32  # MCAP Message.sequence is uint32
EVENT_SOURCE = "groundstation"  # foxglove.Log.name of the run's own events


def vehicle_topic(vehicle: str, topic: str) -> str:
    """The topic of one vehicle's step stream: ``/<vehicle><topic>`` (``/a/cf/pose``)."""
    return f"/{vehicle}{topic}"


def software_versions() -> dict[str, str]:
    """Versions of the software that produced a log (read from package metadata, no imports)."""
    versions = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ("groundstation", "cflib", "numpy", "scipy", "mcap", "protobuf", "rerun-sdk"):
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def default_log_path(directory: str | Path = "logs", *, prefix: str = "flight") -> Path:
    """``<directory>/<prefix>-YYYYMMDDTHHMMSSZ.mcap`` (UTC now); a suffix keeps it unique."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(directory) / f"{prefix}-{stamp}"
    path = base.with_suffix(".mcap")
    n = 1
    while path.exists():
        path = Path(f"{base}-{n}.mcap")
        n += 1
    return path


def _set_stamp(stamp: Any, ns: int) -> None:
    stamp.seconds, stamp.nanos = divmod(ns, 1_000_000_000)


def _set_vec(vec: Any, values: Any) -> None:
    vec.x, vec.y, vec.z = float(values[0]), float(values[1]), float(values[2])


class FlightLogWriter:
    """An open flight log; write steps and events, then ``close()`` (safe twice).

    Use as a context manager or close in ``finally``: closing always writes the
    summary and footer, so the file is complete even after an exception.

    >>> with FlightLogWriter.open("logs/run.mcap", metadata={"mission": "lab"}) as log:
    ...     log.event(0.0, "info", "takeoff")
    ...     log.write_step(record)
    """

    def __init__(
        self,
        stream: IO[bytes],
        *,
        owns_stream: bool,
        metadata: Mapping[str, str],
        mission_text: str | None,
        mission_name: str,
        flush_interval_s: float,
        fsync: bool,
        start_time_ns: int,
        chunk_size: int,
        clock: Callable[[], float],
        background_flush: bool,
        vehicles: tuple[str, ...] = (),
    ) -> None:
        self._stream = stream
        self._owns_stream = owns_stream
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._clock = clock
        self._lock = threading.Lock()
        self._closed = False
        self.start_time_ns = start_time_ns  # [ns, Unix epoch] wall time of t = 0
        self.steps_written = 0
        self.events_written = 0
        self._event_sequence = 0

        self._mcap = McapWriter(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(profile=PROFILE, library=f"groundstation {_package_version()}")
        self._channels: dict[str, int] = {}
        self.vehicles = vehicles
        for topic, message_type in _TOPIC_TYPES.items():
            schema_id = self._mcap.register_schema(
                name=message_type.DESCRIPTOR.full_name,
                encoding=SchemaEncoding.Protobuf,
                data=build_file_descriptor_set(message_type).SerializeToString(),
            )
            names = (
                [vehicle_topic(v, topic) for v in vehicles]
                if vehicles and topic in STEP_TOPICS
                else [topic]
            )
            for name in names:
                self._channels[name] = self._mcap.register_channel(
                    topic=name, message_encoding=MessageEncoding.Protobuf, schema_id=schema_id
                )
        self._vehicle_steps = dict.fromkeys(vehicles, 0)
        self._mcap.add_metadata(METADATA_RUN, {str(k): str(v) for k, v in metadata.items()})
        self._mcap.add_metadata(METADATA_VERSIONS, software_versions())
        self._mcap.add_metadata(
            METADATA_LOG,
            {
                "format_version": FORMAT_VERSION,
                "start_time_ns": str(start_time_ns),
                "start_time_utc": datetime.fromtimestamp(start_time_ns / 1e9, UTC).isoformat(),
                "flush_interval_s": repr(flush_interval_s),
            },
        )
        if mission_text is not None:
            self._mcap.add_attachment(
                create_time=start_time_ns,
                log_time=start_time_ns,
                name=mission_name,
                media_type="application/toml",
                data=mission_text.encode("utf-8"),
            )
        self._sync()
        self._last_flush = clock()
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        if background_flush:
            # Data written just before the loop goes quiet (an event, then a hang in
            # preflight) must reach the OS too, not wait for the next write.
            self._flusher = threading.Thread(
                target=self._flush_when_idle, name="flightlog-flush", daemon=True
            )
            self._flusher.start()

    @classmethod
    def open(
        cls,
        target: str | os.PathLike[str] | IO[bytes],
        *,
        metadata: Mapping[str, str],
        mission_text: str | None = None,
        mission_name: str = "mission.toml",
        flush_interval_s: float = 0.5,
        fsync: bool = False,
        start_time_ns: int | None = None,
        chunk_size: int = 1024 * 1024,
        clock: Callable[[], float] = time.monotonic,
        background_flush: bool | None = None,
        vehicles: tuple[str, ...] = (),
    ) -> FlightLogWriter:
        """Start a log at a path (parent directories created) or on a binary stream.

        metadata: string key/values for the ``run`` record (mission, controller,
            design_hash, geofence_min/geofence_max as ``"x,y,z"`` [m], …).
        mission_text: the mission file's text, stored as attachment ``mission_name``.
        flush_interval_s: longest time [s, ``clock``] between two flushes to the OS.
        fsync: also ``os.fsync`` at every flush (power-cut safe; a stream must have a fileno).
        start_time_ns: wall time of t = 0 [ns since the Unix epoch]; default now.
        clock: the flush clock [s] (tests pass a simulated one).
        background_flush: also flush from a timer thread when no writes come (default:
            on with the real clock), so the last data before a stall is on disk too.
        vehicles: several vehicles' names: per-vehicle step topics (:meth:`write_vehicle_step`).
        A stream passed in stays open after ``close()``; a path is closed.
        """
        if not flush_interval_s > 0:
            raise LogFileError(
                f"flush_interval_s must be > 0 (got {flush_interval_s}); use e.g. 0.5"
            )
        if start_time_ns is None:
            start_time_ns = time.time_ns()
        if isinstance(target, (str, os.PathLike)):
            path = Path(target)
            if path.is_dir():
                raise LogFileError(
                    f"log path {path} is a directory; give a file name such as {path}/run.mcap"
                )
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                stream: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
            except OSError as exc:
                raise LogFileError(
                    f"cannot create log file {path}: {exc.strerror}; "
                    "choose a writable location with --log"
                ) from exc
            owns = True
        else:
            stream, owns = target, False
            if fsync:
                try:
                    stream.fileno()
                except (AttributeError, OSError) as exc:
                    raise LogFileError(
                        "fsync=True needs a stream backed by a file (one with fileno()); "
                        "pass a path, or fsync=False"
                    ) from exc
        try:
            return cls(
                stream,
                owns_stream=owns,
                metadata=metadata,
                mission_text=mission_text,
                mission_name=mission_name,
                flush_interval_s=flush_interval_s,
                fsync=fsync,
                start_time_ns=start_time_ns,
                chunk_size=chunk_size,
                clock=clock,
                background_flush=(
                    clock is time.monotonic if background_flush is None else background_flush
                ),
                vehicles=tuple(vehicles),
            )
        except BaseException:
            if owns:
                stream.close()
            raise

    # -- writing --------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    def write_step(self, record: StepRecord) -> None:
        """Append one step: pose, transform, velocity, reference, control, command, timing."""
        ns = self.start_time_ns + round(record.t * 1e9)
        with self._lock:
            self._check_open()
            seq = self.steps_written % _SEQUENCE_MODULUS
            add = self._mcap.add_message
            ch = self._channels
            for topic, data in encode_step(record, ns, self.steps_written):
                add(ch[topic], ns, data, ns, seq)
            self.steps_written += 1
            self._maybe_flush()

    def write_vehicle_step(self, vehicle: str, record: StepRecord) -> None:
        """Append one step of ``vehicle`` (one of ``vehicles``) to its own topics."""
        ns = self.start_time_ns + round(record.t * 1e9)
        with self._lock:
            self._check_open()
            n = self._vehicle_steps[vehicle]
            seq = n % _SEQUENCE_MODULUS
            add = self._mcap.add_message
            ch = self._channels
            for topic, data in encode_step(record, ns, n, body_frame=vehicle):
                add(ch[vehicle_topic(vehicle, topic)], ns, data, ns, seq)
            self._vehicle_steps[vehicle] = n + 1
            self.steps_written += 1
            self._maybe_flush()

    def event(self, t: float, level: str, text: str, *, source: str = EVENT_SOURCE) -> None:
        """Record an event (``foxglove.Log``) at run time ``t`` [s]; level in ``EVENT_LEVELS``;
        ``source``: the vehicle it is about (``foxglove.Log.name``), default the run's own."""
        if level not in EVENT_LEVELS:
            raise LogFileError(
                f"event level {level!r} is not one of {', '.join(EVENT_LEVELS)}; use one of them"
            )
        ns = self.start_time_ns + round(t * 1e9) if math.isfinite(t) else self.start_time_ns
        message = Log(level=EVENT_LEVELS[level], message=text, name=source)
        _set_stamp(message.timestamp, ns)
        with self._lock:
            self._check_open()
            self._mcap.add_message(
                self._channels[TOPIC_EVENTS],
                ns,
                message.SerializeToString(),
                ns,
                self._event_sequence % _SEQUENCE_MODULUS,
            )
            self._event_sequence += 1
            self.events_written += 1
            self._maybe_flush()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a metadata record, e.g. ``"metrics"`` at the end of a flight (flushed now)."""
        with self._lock:
            self._check_open()
            self._mcap.add_metadata(name, {str(k): str(v) for k, v in data.items()})
            self._sync()

    def write_metrics(self, metrics_json: Mapping[str, Any]) -> None:
        """Store the run's final metrics JSON (metadata ``metrics``, key ``json``).

        ``groundstation logs info`` recomputes the metrics from the steps and says
        whether they equal these.
        """
        self.add_metadata(METADATA_METRICS, {"json": json.dumps(metrics_json, allow_nan=True)})

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS now (``fsync`` if configured)."""
        with self._lock:
            self._check_open()
            self._sync()

    def close(self) -> None:
        """Write the summary and footer and close a file we opened; a second call does nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            try:
                self._mcap.finish()
                self._stream.flush()
                if self._owns_stream:
                    os.fsync(self._stream.fileno())
            finally:
                if self._owns_stream:
                    self._stream.close()
            logger.debug(
                "flight log closed: %d steps, %d events", self.steps_written, self.events_written
            )

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- internals ------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the flight log is closed; open a new FlightLogWriter")

    def _maybe_flush(self) -> None:
        self._dirty = True
        now = self._clock()
        if now - self._last_flush >= self._flush_interval_s:
            self._sync()
            self._last_flush = now

    def _flush_when_idle(self) -> None:
        period = self._flush_interval_s / 2
        while not self._stop.wait(period):
            with self._lock:
                if self._closed:
                    return
                if self._dirty and self._clock() - self._last_flush >= self._flush_interval_s:
                    try:
                        self._sync()
                    except (OSError, ValueError) as exc:  # the next write reports it
                        logger.error("flight log background flush failed: %s", exc)
                        return
                    self._last_flush = self._clock()

    def _sync(self) -> None:
        self._mcap.flush()  # closes the open chunk (if it holds messages) and flushes the stream
        self._dirty = False
        if self._fsync:
            os.fsync(self._stream.fileno())


def _package_version() -> str:
    try:
        return importlib_metadata.version("groundstation")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def topic_schemas() -> dict[str, tuple[str, bytes]]:
    """Topic → (schema name, serialized protobuf FileDescriptorSet) of every channel."""
    return {
        topic: (
            message_type.DESCRIPTOR.full_name,
            build_file_descriptor_set(message_type).SerializeToString(),
        )
        for topic, message_type in _TOPIC_TYPES.items()
    }


def encode_step(
    record: StepRecord, ns: int, step: int, *, body_frame: str = BODY_FRAME
) -> list[tuple[str, bytes]]:
    """The serialized messages of one step, in the order written: (topic, protobuf bytes).

    ``ns`` is the step's stamp [ns, Unix epoch]; ``step`` its index in the run;
    ``body_frame`` the child frame of ``/tf`` (a vehicle's name with several).
    ``/command`` is there only when a command was sent.
    """
    out: list[tuple[str, bytes]] = []
    pose = PoseInFrame(frame_id=WORLD_FRAME)
    _set_stamp(pose.timestamp, ns)
    _set_vec(pose.pose.position, record.position)
    q = pose.pose.orientation
    q.x, q.y, q.z, q.w = (float(v) for v in record.quaternion)
    out.append((TOPIC_POSE, pose.SerializeToString()))

    tf = FrameTransform(parent_frame_id=WORLD_FRAME, child_frame_id=body_frame)
    _set_stamp(tf.timestamp, ns)
    tf.translation.CopyFrom(pose.pose.position)
    tf.rotation.CopyFrom(q)
    out.append((TOPIC_TF, tf.SerializeToString()))

    vel = pb.Velocity(frame_id=WORLD_FRAME)
    _set_stamp(vel.timestamp, ns)
    _set_vec(vel.linear, record.velocity)
    out.append((TOPIC_VELOCITY, vel.SerializeToString()))

    ref = pb.Reference()
    _set_stamp(ref.timestamp, ns)
    _set_vec(ref.position, record.reference_position)
    _set_vec(ref.velocity, record.reference_velocity)
    out.append((TOPIC_REFERENCE, ref.SerializeToString()))

    control = pb.Control()
    _set_stamp(control.timestamp, ns)
    for axis_step in record.axes:
        o = axis_step.output
        entry = control.axes.add(
            axis=axis_step.axis.value,
            position=float(axis_step.state[0]),
            velocity=float(axis_step.state[1]),
            reference_position=float(axis_step.reference[0]),
            reference_velocity=float(axis_step.reference[1]),
            u=float(o.u),
            c=float(o.c),
            branch=o.branch.value,
            status=o.status.value,
            solve_time_s=float(o.solve_time_s),
        )
        if o.qp is not None:
            entry.extra.update(o.qp.to_log())
    out.append((TOPIC_CONTROL, control.SerializeToString()))

    cmd = record.command
    if cmd is not None:
        command = pb.Command(
            mode=cmd.mode.value,
            roll=cmd.roll,
            pitch=cmd.pitch,
            yaw_rate=cmd.yaw_rate,
            thrust=cmd.thrust,
            z=cmd.z,
        )
        _set_stamp(command.timestamp, ns)
        out.append((TOPIC_COMMAND, command.SerializeToString()))

    timing = pb.Timing(
        step=step,
        t=record.t,
        phase=record.phase,
        compute_s=record.compute_s,
        period_s=record.period_s,
        overrun=record.overrun,
        has_command=cmd is not None,
    )
    _set_stamp(timing.timestamp, ns)
    out.append((TOPIC_TIMING, timing.SerializeToString()))
    return out
