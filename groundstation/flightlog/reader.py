"""Reading flight logs back: StepRecords, events, metadata, and columnar arrays.

A step is reassembled from the messages that share its MCAP ``sequence``
(``writer.py``): pose, velocity, reference, control, optional command and
timing (written last). Steps whose timing message is missing (the very end of
a file cut off mid-step) are counted in ``FlightLog.incomplete_steps`` and
left out.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import IO, Any, TypeVar

import numpy as np
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from numpy.typing import NDArray

from groundstation.control.controller import ControlOutput, ControlStatus, EicBranch
from groundstation.control.diagnostics import QpDiagnostics
from groundstation.control.model import Axis
from groundstation.core.command import Command, CommandMode
from groundstation.core.errors import LogFileError
from groundstation.flightlog import writer as w
from groundstation.flightlog.limits import bounded_int
from groundstation.flightlog.proto import flightlog_pb2 as pb
from groundstation.flightlog.scan import McapScan, scan_mcap
from groundstation.records import AxisStep, StepRecord

logger = logging.getLogger(__name__)

_LEVEL_NAMES = {v: k for k, v in w.EVENT_LEVELS.items()}


@dataclass(frozen=True)
class LogEvent:
    """An event of the run (``foxglove.Log`` on ``/events``)."""

    t: float  # [s] since the start of the run
    level: str  # "debug" | "info" | "warning" | "error" | "fatal" | "unknown"
    text: str
    source: str = w.EVENT_SOURCE  # the vehicle it is about (several vehicles), or the run


@dataclass(frozen=True)
class LogAttachment:
    name: str
    media_type: str
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    schema: str  # schema name, e.g. "foxglove.PoseInFrame"
    messages: int


@dataclass(frozen=True)
class FlightLog:
    """A flight log read back (from a complete file, or the intact part of a damaged one)."""

    profile: str
    library: str
    metadata: dict[str, dict[str, str]]  # record name → key/values (a later duplicate wins)
    attachments: tuple[LogAttachment, ...]
    topics: tuple[TopicInfo, ...]
    steps: tuple[StepRecord, ...]
    events: tuple[LogEvent, ...]
    start_time_ns: int  # [ns, Unix epoch] wall time of t = 0
    incomplete_steps: int  # steps with some but not all of their messages
    complete: bool  # the file had a footer and no damage
    damage: str | None  # what stopped the scan, if anything

    @property
    def run(self) -> dict[str, str]:
        """The caller's ``run`` metadata (mission, controller, …)."""
        return self.metadata.get(w.METADATA_RUN, {})

    @property
    def vehicles(self) -> tuple[str, ...]:
        """The vehicles' names of a several-vehicle log (``run`` ``vehicles``); () for one."""
        names = self.run.get("vehicles", "")
        return tuple(n for n in names.split(",") if n)

    @property
    def duration_s(self) -> float:
        """[s] from the first to the last step (0 with fewer than two)."""
        return self.steps[-1].t - self.steps[0].t if len(self.steps) > 1 else 0.0

    @property
    def mission_text(self) -> str | None:
        for a in self.attachments:
            if a.media_type == "application/toml" or a.name.endswith(".toml"):
                return a.data.decode("utf-8", errors="replace")
        return None

    def geofence(self) -> Box | None:
        """(min (3,), max (3,)) [m, world] from ``run`` metadata, if recorded."""
        return parse_geofence(self.run)


Box = tuple[NDArray[np.float64], NDArray[np.float64]]


def parse_geofence(run: Mapping[str, str]) -> Box | None:
    """``geofence_min``/``geofence_max`` = ``"x,y,z"`` [m] → arrays; None if absent or malformed."""
    try:
        lo = np.array([float(v) for v in run["geofence_min"].split(",")])
        hi = np.array([float(v) for v in run["geofence_max"].split(",")])
    except (KeyError, ValueError):
        return None
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([lo, hi])):
        return None
    if not np.all(hi > lo):
        return None
    return lo, hi


def read_flight_log(
    source: str | Path | IO[bytes] | bytes,
    *,
    allow_damaged: bool = False,
    vehicle: str | None = None,
) -> FlightLog:
    """Read a flight log; a damaged or cut-off file is a ``LogFileError`` unless ``allow_damaged``.

    With ``allow_damaged`` everything before the damage is returned (``complete`` False).
    ``vehicle``: in a several-vehicle log, the steps of that vehicle (its ``/<vehicle>/…``
    topics); without it such a log reads with no steps (its events and metadata only).
    """
    name = str(source) if isinstance(source, (str, Path)) else "log"
    scan = scan_mcap(source, name=name)
    if (scan.damage is not None or scan.bad_chunks) and not allow_damaged:
        what = "; ".join([*scan.bad_chunks, *([scan.damage] if scan.damage else [])])
        raise LogFileError(
            f"{name} is damaged or cut off ({what}); "
            f"run `groundstation logs recover {name}` to rewrite its intact part"
        )
    return flight_log_from_scan(scan, name=name, vehicle=vehicle)


def flight_log_from_scan(
    scan: McapScan, *, name: str = "log", vehicle: str | None = None
) -> FlightLog:
    """Decode our topics of a scan into steps and events.

    A value no reader of ours can take (an enum value it does not know, a start time that
    is not an int64 of nanoseconds) is a ``LogFileError`` naming ``name``, the topic and the
    field (``limits.py`` bounds the parsing).
    """
    metadata: dict[str, dict[str, str]] = {}
    for m in scan.metadata:
        metadata[m.name] = dict(m.metadata)
    start_text = metadata.get(w.METADATA_LOG, {}).get("start_time_ns")
    if start_text is None:  # not written by us: the first message's time
        start_ns = min((m.log_time for m in scan.messages), default=0)
    else:
        start_ns = bounded_int(
            start_text,
            where=f"{name}: metadata {w.METADATA_LOG}.start_time_ns",
            lo=0,
            hi=2**63 - 1,
        )

    topic_by_channel = {cid: ch.topic for cid, ch in scan.channels.items()}
    schema_by_channel = {
        cid: (scan.schemas[ch.schema_id].name if ch.schema_id in scan.schemas else "")
        for cid, ch in scan.channels.items()
    }
    counts = Counter(m.channel_id for m in scan.messages)
    topics = tuple(
        TopicInfo(topic=topic_by_channel[cid], schema=schema_by_channel[cid], messages=counts[cid])
        for cid in sorted(scan.channels)
    )

    # Our topics must carry our schemas, or the file is not one of our logs.
    decoders: dict[int, tuple[str, Any]] = {}
    prefix = w.vehicle_topic(vehicle, "") if vehicle is not None else ""
    for cid, full in topic_by_channel.items():
        topic = full
        if vehicle is not None and full.startswith(prefix + "/"):
            topic = full[len(prefix) :]
            if topic not in w.STEP_TOPICS:
                continue
        expected = w._TOPIC_TYPES.get(topic)
        if expected is None:
            continue
        if schema_by_channel[cid] != expected.DESCRIPTOR.full_name:
            raise LogFileError(
                f"topic {full} has schema {schema_by_channel[cid]!r}, expected "
                f"{expected.DESCRIPTOR.full_name!r}: not a groundstation flight log"
            )
        decoders[cid] = (topic, expected)

    pending: dict[int, dict[str, Any]] = {}
    steps: list[StepRecord] = []
    events: list[LogEvent] = []
    for msg in scan.messages:
        entry = decoders.get(msg.channel_id)
        if entry is None:
            continue
        topic, message_type = entry
        try:
            decoded = message_type.FromString(msg.data)
        except Exception as exc:
            raise LogFileError(
                f"a message on {topic} (log time {msg.log_time} ns) cannot be decoded: {exc}"
            ) from exc
        if topic == w.TOPIC_EVENTS:
            events.append(_event(decoded, start_ns))
            continue
        if topic == w.TOPIC_TF:
            continue  # the same pose as /cf/pose
        parts = pending.setdefault(msg.sequence, {})
        parts[topic] = decoded
        if topic == w.TOPIC_TIMING:
            del pending[msg.sequence]
            try:
                record = _step(parts)
            except _BadEnum as exc:
                raise LogFileError(
                    f"{name}: step {msg.sequence} (log time {msg.log_time} ns) has {exc}; "
                    "the file was not written by this version of groundstation, or was altered"
                ) from None
            if record is None:
                logger.debug("step %d is missing messages", msg.sequence)
                pending[msg.sequence] = {}  # counted as incomplete below
                continue
            steps.append(record)
    return FlightLog(
        profile=scan.header.profile if scan.header else "",
        library=scan.header.library if scan.header else "",
        metadata=metadata,
        attachments=tuple(
            LogAttachment(name=a.name, media_type=a.media_type, data=bytes(a.data))
            for a in scan.attachments
        ),
        topics=topics,
        steps=tuple(steps),
        events=tuple(events),
        start_time_ns=start_ns,
        incomplete_steps=len(pending),
        complete=scan.complete,
        damage="; ".join([*scan.bad_chunks, *([scan.damage] if scan.damage else [])]) or None,
    )


def _event(log: Log, start_ns: int) -> LogEvent:
    ns = log.timestamp.seconds * 1_000_000_000 + log.timestamp.nanos
    return LogEvent(
        t=(ns - start_ns) / 1e9,
        level=_LEVEL_NAMES.get(log.level, "unknown"),
        text=log.message,
        source=log.name or w.EVENT_SOURCE,
    )


class _BadEnum(ValueError):
    """An enum field of a message holds a value its enum does not have."""


_E = TypeVar("_E", bound=Enum)


def _enum(kind: type[_E], value: str, where: str) -> _E:
    try:
        return kind(value)
    except ValueError:
        shown = value if len(value) <= 40 else f"{value[:20]}… ({len(value)} characters)"
        allowed = ", ".join(repr(m.value) for m in kind)
        raise _BadEnum(f"{where} = {shown!r}, not one of {allowed}") from None


def _qp(a: pb.AxisControl) -> QpDiagnostics | None:
    values = dict(a.extra.items())
    try:
        return QpDiagnostics.from_log(values)
    except (ValueError, OverflowError) as exc:  # a stage or fallback it lacks, a NaN count
        shown = ", ".join(f"{k[:20]}={v!r}" for k, v in list(values.items())[:8])
        raise _BadEnum(f"{w.TOPIC_CONTROL} {a.axis} QP diagnostics {{{shown}}} ({exc})") from None


def _vec(v: Any) -> NDArray[np.float64]:
    return np.array([v.x, v.y, v.z])


def _step(parts: dict[str, Any]) -> StepRecord | None:
    timing: pb.Timing = parts[w.TOPIC_TIMING]
    try:
        pose: PoseInFrame = parts[w.TOPIC_POSE]
        vel: pb.Velocity = parts[w.TOPIC_VELOCITY]
        ref: pb.Reference = parts[w.TOPIC_REFERENCE]
        control: pb.Control = parts[w.TOPIC_CONTROL]
        cmd: pb.Command | None = parts[w.TOPIC_COMMAND] if timing.has_command else None
    except KeyError:
        return None
    o = pose.pose.orientation
    axes = tuple(
        AxisStep(
            axis=_enum(Axis, a.axis, f"{w.TOPIC_CONTROL} axis"),
            state=np.array([a.position, a.velocity]),
            reference=np.array([a.reference_position, a.reference_velocity]),
            output=ControlOutput(
                u=a.u,
                status=_enum(ControlStatus, a.status, f"{w.TOPIC_CONTROL} {a.axis} status"),
                c=a.c,
                branch=_enum(EicBranch, a.branch, f"{w.TOPIC_CONTROL} {a.axis} branch"),
                solve_time_s=a.solve_time_s,
                qp=_qp(a) if a.extra else None,
            ),
        )
        for a in control.axes
    )
    return StepRecord(
        t=timing.t,
        phase=timing.phase,
        position=_vec(pose.pose.position),
        velocity=_vec(vel.linear),
        quaternion=np.array([o.x, o.y, o.z, o.w]),
        reference_position=_vec(ref.position),
        reference_velocity=_vec(ref.velocity),
        axes=axes,
        command=None
        if cmd is None
        else Command(
            mode=_enum(CommandMode, cmd.mode, f"{w.TOPIC_COMMAND} mode"),
            roll=cmd.roll,
            pitch=cmd.pitch,
            yaw_rate=cmd.yaw_rate,
            thrust=cmd.thrust,
            z=cmd.z,
        ),
        compute_s=timing.compute_s,
        period_s=timing.period_s,
        overrun=timing.overrun,
    )


@dataclass(frozen=True)
class StepArrays:
    """A run's steps as columns (K steps, axes in the order of the first step)."""

    t: NDArray[np.float64]  # (K,) [s]
    position: NDArray[np.float64]  # (K, 3) [m, world]
    velocity: NDArray[np.float64]  # (K, 3) [m/s, world]
    quaternion: NDArray[np.float64]  # (K, 4) x, y, z, w
    reference_position: NDArray[np.float64]  # (K, 3) [m, world]
    reference_velocity: NDArray[np.float64]  # (K, 3) [m/s, world]
    axes: tuple[str, ...]  # axis names, e.g. ("x", "y", "z")
    u: NDArray[np.float64]  # (K, A) [m/s²]
    c: NDArray[np.float64]  # (K, A) interpolation coefficients
    solve_time_s: NDArray[np.float64]  # (K, A) [s]
    compute_s: NDArray[np.float64]  # (K,) [s]
    period_s: NDArray[np.float64]  # (K,) [s]
    overrun: NDArray[np.bool_]  # (K,)
    has_command: NDArray[np.bool_]  # (K,)
    command: NDArray[np.float64]  # (K, 5) roll, pitch [rad], yaw rate [rad/s], thrust [N], z [m]
    phase: tuple[str, ...]  # (K,)

    @classmethod
    def from_steps(cls, steps: tuple[StepRecord, ...] | list[StepRecord]) -> StepArrays:
        k = len(steps)
        axes = tuple(a.axis.value for a in steps[0].axes) if k else ()
        na = len(axes)
        u = np.full((k, na), math.nan)
        c = np.full((k, na), math.nan)
        st = np.full((k, na), math.nan)
        command = np.full((k, 5), math.nan)
        for i, s in enumerate(steps):
            for j, a in enumerate(s.axes[:na]):
                u[i, j] = a.output.u
                c[i, j] = a.output.c
                st[i, j] = a.output.solve_time_s
            if s.command is not None:
                m = s.command
                command[i] = (m.roll, m.pitch, m.yaw_rate, m.thrust, m.z)

        def stack(name: str, n: int) -> NDArray[np.float64]:
            if not k:
                return np.zeros((0, n))
            return np.array([getattr(s, name) for s in steps], dtype=float).reshape(k, n)

        return cls(
            t=np.array([s.t for s in steps], dtype=float),
            position=stack("position", 3),
            velocity=stack("velocity", 3),
            quaternion=stack("quaternion", 4),
            reference_position=stack("reference_position", 3),
            reference_velocity=stack("reference_velocity", 3),
            axes=axes,
            u=u,
            c=c,
            solve_time_s=st,
            compute_s=np.array([s.compute_s for s in steps], dtype=float),
            period_s=np.array([s.period_s for s in steps], dtype=float),
            overrun=np.array([s.overrun for s in steps], dtype=bool),
            has_command=np.array([s.command is not None for s in steps], dtype=bool),
            command=command,
            phase=tuple(s.phase for s in steps),
        )
