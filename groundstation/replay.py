"""Replay a flight log in Rerun: one columnar send per entity, and a layout made for this job.

Entities (timeline ``time``: seconds since the start of the run):

- ``world`` (static, right-handed z up): ``reference_path`` (the whole reference
  as a line strip), ``geofence`` (a wire box, when the log's ``run`` metadata has
  ``geofence_min``/``geofence_max``), ``trail`` (one point per step; the 3D view
  shows it from the start up to the time cursor, so it grows with the cursor),
  ``reference_point`` (the current reference sample), ``cf`` (the pose as a
  ``Transform3D`` per step) with ``cf/body`` (a static box and body axes).
- ``position/<axis>/{flown,reference}`` [m], ``error/<axis>`` (p - p̄ [m]),
  ``interpolation/<axis>`` (c),
  ``input/<axis>`` (u [m/s²]), ``timing/{compute_ms,period_ms}`` and
  ``timing/solve_ms/<axis>``, ``command/{roll,pitch,yaw_rate}`` [rad, rad/s]
  and ``command/{thrust [N] | z [m]}``, ``events`` (text log), ``run`` (the
  metadata and mission as a document).

Several vehicles (a log with ``run`` ``vehicles``): one scene, each vehicle ``v`` under
``world/<v>/`` (``cf``, ``cf/body``, ``trail`` in its own colour, ``reference_path``,
``reference_point``) and its series as the last part of the path (``position/x/<v>/flown``,
``error/x/<v>``, ``interpolation/x/<v>``, ``timing/compute_ms/<v>``, ``command/roll/<v>``…),
so the views above show all vehicles together.

Everything temporal goes through ``RecordingStream.send_columns``: one call
per entity, whatever the flight length.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from groundstation.flightlog.reader import FlightLog, StepArrays
from groundstation.flightlog.writer import EVENT_SOURCE

logger = logging.getLogger(__name__)

APPLICATION_ID = "groundstation_replay"
TIMELINE = "time"

_AXIS_COLORS = {"x": (230, 80, 80), "y": (80, 190, 80), "z": (80, 130, 240)}
_FLOWN = (255, 170, 40)
_REFERENCE = (170, 170, 170)
_LEVELS = {
    "debug": "DEBUG",
    "info": "INFO",
    "warning": "WARN",
    "error": "ERROR",
    "fatal": "CRITICAL",
    "unknown": "INFO",
}


@dataclass(frozen=True)
class ReplayStats:
    """What was sent: rows per temporal entity."""

    steps: int
    events: int
    rows: dict[str, int]  # entity path → temporal rows sent


def new_recording(log: FlightLog, *, recording_id: str | None = None) -> rr.RecordingStream:
    """A RecordingStream for one log (its id defaults to the log's start time, so it is stable)."""
    rid = recording_id or f"flight-{log.start_time_ns}"
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=True)
    return rec


# one trail colour per vehicle of several (cycled)
_VEHICLE_COLORS = (
    (255, 170, 40),
    (60, 200, 255),
    (230, 90, 200),
    (120, 220, 90),
    (250, 240, 90),
    (160, 120, 255),
    (255, 110, 90),
    (90, 230, 200),
)


def vehicle_color(j: int) -> tuple[int, int, int]:
    """The trail colour of the j-th vehicle of several (replay and live view alike)."""
    return _VEHICLE_COLORS[j % len(_VEHICLE_COLORS)]


def blueprint(log: FlightLog, vehicles: dict[str, FlightLog] | None = None) -> rrb.Blueprint:
    """3D scene and events on the left; position vs reference, c, timing and commands right."""
    steps = next((v.steps for v in vehicles.values() if v.steps), ()) if vehicles else log.steps
    return blueprint_for_axes(
        [a.axis.value for a in steps[0].axes] if steps else None,
        vehicles=tuple(vehicles) if vehicles else (),
    )


def blueprint_for_axes(
    controlled: list[str] | None = None, vehicles: tuple[str, ...] = ()
) -> rrb.Blueprint:
    """The layout of :func:`blueprint` for the controlled axes (default x, y, z); with
    several ``vehicles``, a trail per vehicle."""
    arrays_axes = controlled or ["x", "y", "z"]
    trail_range = rrb.VisibleTimeRanges(
        [
            rrb.VisibleTimeRange(
                TIMELINE,
                start=rrb.TimeRangeBoundary.infinite(),
                end=rrb.TimeRangeBoundary.cursor_relative(),
            )
        ]
    )
    scene = rrb.Spatial3DView(
        origin="world",
        name="3D: flown trail, reference, pose, geofence",
        overrides={
            path: [rr.Points3D.from_fields(), trail_range]
            for path in ([f"world/{v}/trail" for v in vehicles] or ["world/trail"])
        },
    )
    position_views = [
        rrb.TimeSeriesView(origin=f"position/{axis}", name=f"{axis}: flown vs reference [m]")
        for axis in arrays_axes
    ]
    lower = rrb.Tabs(
        rrb.TimeSeriesView(origin="interpolation", name="interpolation c"),
        rrb.TimeSeriesView(origin="error", name="error p - p̄ [m]"),
        rrb.TimeSeriesView(origin="timing", name="compute [ms]"),
        rrb.TimeSeriesView(origin="command", name="commands"),
        rrb.TimeSeriesView(origin="input", name="input u [m/s²]"),
        active_tab=0,
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                scene,
                rrb.Tabs(
                    rrb.TextLogView(origin="events", name="events"),
                    rrb.TextDocumentView(origin="run", name="run"),
                ),
                row_shares=[3, 1],
            ),
            rrb.Vertical(*position_views, lower, row_shares=[1] * len(position_views) + [1.3]),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(state="expanded"),
        collapse_panels=True,
    )


def _time_column(t: np.ndarray) -> rr.TimeColumn:
    """Seconds → a ``time`` column in whole nanoseconds, rounded (not truncated)."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _scalar_series(
    rec: rr.RecordingStream,
    path: str,
    times: rr.TimeColumn,
    values: np.ndarray,
    *,
    name: str,
    color: tuple[int, int, int],
    rows: dict[str, int],
    styles: bool = True,
) -> None:
    if styles:
        rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[1.5]), static=True)
    rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=values))
    rows[path] = rows.get(path, 0) + int(values.shape[0])


def send_log(
    log: FlightLog, rec: rr.RecordingStream, vehicles: dict[str, FlightLog] | None = None
) -> ReplayStats:
    """Send a whole log to ``rec`` (columnar), statics included; ``vehicles``: a
    several-vehicle log's per-vehicle reads (``read_flight_log(…, vehicle=name)``)."""
    rows: dict[str, int] = {}
    if not vehicles:
        a = StepArrays.from_steps(log.steps)
        k = a.t.shape[0]
        send_statics(
            rec,
            document=_run_document(log),
            reference_path=a.reference_position if k else None,
            fence=log.geofence(),
        )
        if k:
            send_steps(rec, a, rows)
    else:
        k = 0
        send_statics(
            rec, document=_run_document(log), reference_path=None, fence=log.geofence(), body=False
        )
        for j, (name, vlog) in enumerate(vehicles.items()):
            a = StepArrays.from_steps(vlog.steps)
            color = vehicle_color(j)
            send_vehicle_statics(
                rec,
                name,
                reference_path=a.reference_position if a.t.shape[0] else None,
                color=color,
            )
            if a.t.shape[0]:
                send_steps(rec, a, rows, vehicle=name, color=color)
            k += a.t.shape[0]
    events = [
        (e.t, e.level, e.text if e.source == EVENT_SOURCE else f"{e.source}: {e.text}")
        for e in log.events
    ]
    send_events(rec, events, rows)
    return ReplayStats(steps=k, events=len(log.events), rows=rows)


def send_vehicle_statics(
    rec: rr.RecordingStream,
    vehicle: str,
    *,
    reference_path: np.ndarray | None,
    color: tuple[int, int, int],
) -> None:
    """One vehicle of several: its reference path (K, 3) [m] and its body, under world/<v>."""
    if reference_path is not None:
        rec.log(
            f"world/{vehicle}/reference_path",
            rr.LineStrips3D([reference_path], colors=[_REFERENCE], radii=[0.004]),
            static=True,
        )
    _send_body(rec, f"world/{vehicle}/cf/body", color, label=vehicle)


def send_statics(
    rec: rr.RecordingStream,
    *,
    document: str,
    reference_path: np.ndarray | None,
    fence: tuple[np.ndarray, np.ndarray] | None,
    body: bool = True,
) -> None:
    """World frame, run document, reference path (K, 3) [m], geofence box, vehicle body
    (``body``: one vehicle's, at ``world/cf``)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("run", rr.TextDocument(document, media_type="text/markdown"), static=True)
    if reference_path is not None:
        rec.log(
            "world/reference_path",
            rr.LineStrips3D([reference_path], colors=[_REFERENCE], radii=[0.004]),
            static=True,
        )
    if fence is not None:
        lo, hi = fence
        rec.log(
            "world/geofence",
            rr.Boxes3D(
                centers=[(lo + hi) / 2],
                half_sizes=[(hi - lo) / 2],
                colors=[(220, 60, 60)],
                radii=[0.006],
                fill_mode="majorwireframe",
                labels=["geofence"],
            ),
            static=True,
        )
    if body:
        _send_body(rec, "world/cf/body", (60, 60, 60))


def _send_body(
    rec: rr.RecordingStream, path: str, color: tuple[int, int, int], label: str | None = None
) -> None:
    rec.log(
        path,
        rr.Boxes3D(
            half_sizes=[(0.046, 0.046, 0.012)],
            colors=[color],
            fill_mode="solid",
            labels=[label] if label else None,
        ),
        rr.Arrows3D(
            vectors=[(0.12, 0, 0), (0, 0.12, 0), (0, 0, 0.12)],
            colors=[(230, 60, 60), (60, 200, 60), (60, 100, 240)],
            radii=[0.006],
        ),
        static=True,
    )


def send_steps(
    rec: rr.RecordingStream,
    a: StepArrays,
    rows: dict[str, int],
    *,
    styles: bool = True,
    vehicle: str | None = None,
    color: tuple[int, int, int] = _FLOWN,
) -> None:
    """The temporal entities of steps ``a`` (one ``send_columns`` per entity); ``rows`` counts.

    ``styles``: also log each entity's static styling (once per recording is enough; a
    live stream sends its later batches without it). ``vehicle``: one of several (its
    entities under ``world/<vehicle>/`` and its series ending in ``/<vehicle>``), its
    trail in ``color``.
    """
    times = _time_column(a.t)
    k = a.t.shape[0]
    world = "world" if vehicle is None else f"world/{vehicle}"

    def tagged(path: str, leaf: str = "") -> str:
        """``path[/leaf]``, with the vehicle's name before the leaf (or at the end)."""
        base = path if vehicle is None else f"{path}/{vehicle}"
        return f"{base}/{leaf}" if leaf else base

    rec.send_columns(
        f"{world}/cf",
        indexes=[times],
        columns=rr.Transform3D.columns(translation=a.position, quaternion=a.quaternion),
    )
    rows[f"{world}/cf"] = rows.get(f"{world}/cf", 0) + k
    if styles:
        rec.log(
            f"{world}/trail", rr.Points3D.from_fields(colors=[color], radii=[0.008]), static=True
        )
        rec.log(
            f"{world}/reference_point",
            rr.Points3D.from_fields(colors=[(40, 200, 255)], radii=[0.02]),
            static=True,
        )
    rec.send_columns(
        f"{world}/trail", indexes=[times], columns=rr.Points3D.columns(positions=a.position)
    )
    rows[f"{world}/trail"] = rows.get(f"{world}/trail", 0) + k
    rec.send_columns(
        f"{world}/reference_point",
        indexes=[times],
        columns=rr.Points3D.columns(positions=a.reference_position),
    )
    rows[f"{world}/reference_point"] = rows.get(f"{world}/reference_point", 0) + k
    who = "" if vehicle is None else f"{vehicle} "

    def series(path: str, values: np.ndarray, name: str, color: tuple[int, int, int]) -> None:
        _scalar_series(
            rec, path, times, values, name=who + name, color=color, rows=rows, styles=styles
        )

    for j, axis in enumerate("xyz"):
        series(tagged(f"position/{axis}", "flown"), a.position[:, j], f"{axis} flown", color)
        series(
            tagged(f"position/{axis}", "reference"),
            a.reference_position[:, j],
            f"{axis} reference",
            _REFERENCE,
        )
        series(
            tagged(f"error/{axis}"),
            a.position[:, j] - a.reference_position[:, j],
            f"{axis} error",
            _AXIS_COLORS[axis],
        )
    for j, axis in enumerate(a.axes):
        axis_color = _AXIS_COLORS.get(axis, (200, 200, 200))
        series(tagged(f"interpolation/{axis}"), a.c[:, j], f"c {axis}", axis_color)
        series(tagged(f"input/{axis}"), a.u[:, j], f"u {axis}", axis_color)
        series(
            tagged(f"timing/solve_ms/{axis}"),
            a.solve_time_s[:, j] * 1e3,
            f"solve {axis}",
            axis_color,
        )
    series(tagged("timing/compute_ms"), a.compute_s * 1e3, "step compute", (240, 240, 240))
    series(tagged("timing/period_ms"), a.period_s * 1e3, "loop period", (150, 110, 220))
    sent = a.has_command
    if np.any(sent):
        cmd_times = _time_column(a.t[sent])
        cmd = a.command[sent]
        names = ("roll", "pitch", "yaw_rate", "thrust", "z")
        colors = ((230, 80, 80), (80, 190, 80), (200, 200, 80), (240, 240, 240), (80, 130, 240))
        for j, name in enumerate(names):
            column = cmd[:, j]
            if not np.any(np.isfinite(column)):
                continue  # thrust in zdistance mode, z in thrust mode
            _scalar_series(
                rec,
                tagged(f"command/{name}"),
                cmd_times,
                column,
                name=who + name,
                color=colors[j],
                rows=rows,
                styles=styles,
            )


def send_events(
    rec: rr.RecordingStream, events: list[tuple[float, str, str]], rows: dict[str, int]
) -> None:
    """Events (t [s], level, text) as a text log."""
    if not events:
        return
    ev_times = _time_column(np.array([t for t, _, _ in events]))
    rec.send_columns(
        "events",
        indexes=[ev_times],
        columns=rr.TextLog.columns(
            text=[text for _, _, text in events],
            level=[_LEVELS.get(level, "INFO") for _, level, _ in events],
        ),
    )
    rows["events"] = rows.get("events", 0) + len(events)


def _run_document(log: FlightLog) -> str:
    lines = ["# Run", ""]
    for name, record in log.metadata.items():
        lines.append(f"## {name}")
        lines.extend(f"- **{k}**: {v}" for k, v in record.items())
        lines.append("")
    mission = log.mission_text
    if mission:
        lines += ["## mission file", "", "```toml", mission.rstrip(), "```"]
    if not log.complete:
        lines += ["", f"**Warning**: the log is damaged or cut off ({log.damage})."]
    return "\n".join(lines)
