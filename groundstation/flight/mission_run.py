"""Fly a mission file: validate, open the log, connect, run the flight, close everything.

``prepare_flight`` does everything that can fail on bad input before anything
connects (the mission, the separation of its vehicles, the URI, the log path;
exit 2 through :class:`UserInputError`); ``fly_mission`` flies it and returns a
:class:`MissionRun` (the result, the metrics JSON, the log path), with the log
always closed; :meth:`MissionRun.raise_for_outcome` raises the
:class:`FlightError` of a flight that did not do its job (exit 1).

No rendering here: the CLI (groundstation.commands.fly) passes in its status
panel, its live view and where to print, and draws the summary from the result.
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from groundstation.core.command import CommandMode
from groundstation.core.errors import FlightError, UserInputError
from groundstation.flight.loop import FlightResult, StatusSnapshot
from groundstation.metrics import RunMetrics
from groundstation.mission import Mission

if TYPE_CHECKING:
    from groundstation.flight.onboard import OnboardDesign

SWITCH_INTERVAL_S = 0.0005
"""[s] the interpreter's thread switch interval while flying."""

INTERRUPT_SIGNALS: dict[str, str] = {"SIGINT": "Ctrl-C", "SIGTERM": "SIGTERM"}
"""Signals that end a flight like Ctrl-C, and how messages name them."""


def default_log_path(mission_name: str, directory: Path = Path("logs")) -> Path:
    """``<directory>/<UTC timestamp>_<mission>.mcap``, unique."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    path = directory / f"{stamp}_{mission_name}.mcap"
    n = 1
    while path.exists():
        path = directory / f"{stamp}_{mission_name}-{n}.mcap"
        n += 1
    return path


def install_interrupt_handlers(interrupt: Any) -> dict[int, Any]:
    """Route SIGINT and SIGTERM to ``interrupt.set(name)``; returns the previous handlers.

    Only the main thread can install signal handlers; elsewhere (a test runner's
    worker thread) nothing is installed and ``{}`` is returned.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous: dict[int, Any] = {}
    for name, source in INTERRUPT_SIGNALS.items():
        signum = getattr(signal, name, None)
        if signum is None:
            continue

        def handler(signo: int, frame: Any, source: str = source) -> None:
            interrupt.set(source)

        previous[signum] = signal.signal(signum, handler)
    return previous


def restore_handlers(previous: dict[int, Any]) -> None:
    """Put back the handlers ``install_interrupt_handlers`` replaced."""
    for signum, handler in previous.items():
        signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


def is_lockstep(uri: str) -> bool:
    """A lock-step simulated Crazyflie (``mock://…?lockstep=1``): no real-time loop."""
    if not uri.startswith("mock://"):
        return False
    from groundstation.drivers.mock.faults import parse_mock_uri

    return bool(parse_mock_uri(uri).faults.lockstep)


def flight_metrics(mission: Mission, result: FlightResult, *, uri: str) -> RunMetrics:
    """The metrics JSON of a flight, over the track phase (``model = "flight"``)."""
    import math

    from groundstation.metrics import metrics_from_records

    traj = mission.trajectory.trajectory
    jitter = result.stats.jitter()
    extra: dict[str, Any] = {
        "mission": mission.name,
        "uri": uri,
        "command_mode": mission.command_mode.value,
        "completed": result.completed,
        "failsafe": None if result.failsafe is None else result.failsafe.reason.value,
        "control_actions_total": result.stats.control_actions,
        "skipped_deadlines": result.stats.skipped_deadlines,
        "setpoints_superseded": result.stats.setpoints_superseded,
        "overruns_total": result.stats.overruns,
        "jitter_median_ms": jitter.median_ms,
        "jitter_p99_ms": jitter.p99_ms,
        "jitter_max_ms": jitter.max_ms,
        "thrust_map": mission.vehicle.thrust_map.value,
    }
    cal = result.thrust_calibration
    if cal is not None:
        extra["thrust_calibration"] = {
            "status": cal.status.value,
            "scale": cal.scale,
            "raw_scale": None if math.isnan(cal.raw_scale) else cal.raw_scale,
            "window_s": cal.window_s,
            "samples": cal.samples,
        }
    if mission.command_mode is CommandMode.THRUST:
        v = mission.vehicle
        extra["thrust"] = {
            "limit_n": result.thrust_limit_n,
            "limited_track_ticks": result.stats.thrust_limited,
            "motor_lag_s": v.motor_lag_s,
            "motor_lag_compensation": None
            if math.isnan(result.motor_lag_gain)
            else {"target_s": v.motor_lag_target_s, "gain": result.motor_lag_gain},
            "map_check": None
            if result.thrust_map_check is None
            else {
                "ratio": result.thrust_map_check.ratio,
                "samples": result.thrust_map_check.samples,
                "ok": result.thrust_map_check.ok,
            },
        }
    return metrics_from_records(
        result.records,
        controller=mission.controller.kind.value,
        model="flight",
        trajectory=traj.name,
        omega=traj.omega,
        preset=mission.controller.options.preset,
        phases=("track",),
        extra=extra,
    )


def flight_identity(
    mission: Mission, result: FlightResult, *, uri: str, log_path: Path
) -> dict[str, Any]:
    """The metrics JSON's ``run`` object of a flight: which mission, vehicle and log, how it
    ended, and the software versions (docs/metrics.md#metrics-json)."""
    from groundstation.flightlog.writer import software_versions

    return {
        "mission": mission.name,
        "uri": uri,
        "log": str(log_path),
        "command_mode": mission.command_mode.value,
        "completed": result.completed,
        "failsafe": None if result.failsafe is None else result.failsafe.reason.value,
        "versions": software_versions(),
    }


class StatusPanel(Protocol):
    """Where the live status goes (the CLI's panel): a snapshot per tick, each new phase."""

    def update(self, snap: StatusSnapshot) -> None: ...

    def phase(self, name: str) -> None: ...


class LiveSession(Protocol):
    """A started live view: wraps the flight's log sink (several vehicles: each one's too),
    and stops with its metadata."""

    def wrap(self, log: Any) -> Any: ...

    def wrap_vehicle(self, name: str, log: Any) -> Any: ...

    def close(self) -> tuple[Any, dict[str, str]]: ...


@dataclass(frozen=True)
class FlightSetup:
    """A mission checked and resolved, before anything connects."""

    mission_path: Path
    mission: Mission
    uri: str  # the vehicle's URI (the mission's, or the --uri override; several: the first)
    log_path: Path  # where the flight log goes
    uris: tuple[str, ...] = ()  # several vehicles: each one's URI, in [[vehicles]] order


@dataclass(frozen=True)
class MissionRun:
    """A flown mission: the loop's result, its metrics and metrics JSON, the closed log."""

    setup: FlightSetup
    result: FlightResult
    metrics: RunMetrics
    document: dict[str, Any]  # the metrics JSON: the contract's keys, then "run"
    live_stats: Any | None  # the live view's counters (None: no live view)
    interrupts: int  # Ctrl-C / SIGTERM received
    interrupt_source: str | None

    def raise_for_outcome(self) -> None:
        """Raise the FlightError of a flight that ended early or did not fly its track."""
        log_path = self.setup.log_path
        if self.result.failsafe is not None:
            fs = self.result.failsafe
            again = (
                f"; interrupted again ({self.interrupt_source}): the motors were stopped"
                if self.interrupts >= 2
                else ""
            )
            raise FlightError(
                f"failsafe {fs.reason.value} at t = {fs.t:.2f} s: {fs.text}; "
                f"response: {fs.response.value}{again}; log closed: {log_path}"
            )
        if not self.result.completed:
            raise FlightError(
                f"the flight ended in state {self.result.final_mode} without flying its whole "
                f"track; log closed: {log_path}"
            )


BOOT_TOLERANCE_M = 0.05
"""[m] how far a simulated vehicle may boot from its planned ground point."""


def _check_boot_point(name: str, ground: Any, target: Any, where: str) -> None:
    """A ``mock://`` vehicle of a several-vehicle mission must boot where the plan has it.

    The planned separation check assumes every vehicle takes off from its ground point
    ``g``; a simulated Crazyflie booted at ``b`` with ``|b − g| > BOOT_TOLERANCE_M`` (an
    explicit ``--uri mock://i`` without the mission's ``x=…&y=…``) would take off elsewhere,
    so the flight is refused before anything connects.
    """
    from groundstation.drivers.mock.faults import MockUri

    if not isinstance(target, MockUri) or target.attach:
        return
    gx, gy = float(ground[0]), float(ground[1])
    bx, by = target.position
    if math.hypot(bx - gx, by - gy) > BOOT_TOLERANCE_M:
        raise UserInputError(
            f"{where} boots simulated vehicle {name} at ({bx:g}, {by:g}) m, but the mission "
            f"plans it on the floor at ({gx:g}, {gy:g}) m: add 'x={gx:g}&y={gy:g}' to its URI "
            f"(mock://{target.number}?x={gx:g}&y={gy:g}&…), or leave --uri out"
        )


def prepare_flight(
    mission_path: Path,
    uris: list[str],
    *,
    log_path: Path | None = None,
    log_dir: Path | None = None,
) -> FlightSetup:
    """Load and check the mission, resolve the URI and the log path; exit 2 on bad input."""
    from groundstation.drivers.uri import parse_uri
    from groundstation.flight.separation import check_separation
    from groundstation.mission import load_mission

    m = load_mission(mission_path)
    check_separation(m)
    vehicle_uris: tuple[str, ...] = ()
    if m.vehicles:
        if uris and len(uris) != len(m.vehicles):
            raise UserInputError(
                f"--uri given {len(uris)} times for the {len(m.vehicles)} vehicles of mission "
                f"{m.name!r}; give it once per vehicle, in [[vehicles]] order, or not at all"
            )
        vehicle_uris = tuple(uris) if uris else tuple(v.uri for v in m.vehicles)
        for v, u in zip(m.vehicles, vehicle_uris, strict=True):
            where = f"--uri for vehicle {v.name}" if uris else f"vehicle {v.name}: uri ="
            _check_boot_point(v.name, v.ground, parse_uri(u, where=where).target, where)
        uri = vehicle_uris[0]
    else:
        if len(uris) > 1:
            raise UserInputError(
                f"--uri given {len(uris)} times ({', '.join(uris)}); mission {m.name!r} flies "
                "one vehicle: give --uri once"
            )
        uri = uris[0] if uris else m.uri
        # exit 2 naming the bad part (scheme, channel, rate, address, host, port, mock option)
        parse_uri(uri, where="--uri" if uris else "mission field 'uri' =")
    if log_path is None:
        directory = log_dir if log_dir is not None else Path("logs")
        if directory.exists() and not directory.is_dir():
            raise UserInputError(
                f"--log-dir {directory} is a file; give a folder for the flight logs"
            )
        log_path = default_log_path(m.name, directory)
    return FlightSetup(
        mission_path=mission_path, mission=m, uri=uri, log_path=log_path, uris=vehicle_uris
    )


def flight_metadata(setup: FlightSetup, *, parallel: bool) -> dict[str, str]:
    """The log's ``run`` metadata: mission, controller, URI, geofence, the design flown."""
    from groundstation.flight.design_hash import design_metadata
    from groundstation.flight.loop import controlled_axes

    m = setup.mission
    opts = m.controller.options
    return {
        "mission": m.name,
        "mission_file": str(setup.mission_path),
        "controller": m.controller.kind.value,
        "preset": opts.preset.value,
        "command_mode": m.command_mode.value,
        "uri": setup.uri,
        "parallel": str(parallel),
        "geofence_min": ",".join(f"{v:g}" for v in m.geofence.lo),
        "geofence_max": ",".join(f"{v:g}" for v in m.geofence.hi),
        "trajectory": m.trajectory.trajectory.name,
        "duration_s": f"{m.trajectory.duration_s:g}",
        # which offline design flew (AxisDesign.key per axis for LQR/IC/eIC)
        **design_metadata(
            m.controller.kind,
            controlled_axes(m.command_mode),
            opts,
            latency_s=m.controller.latency_s,
            motor_lag=motor_lag_design(m),
        ),
    }


def motor_lag_design(m: Mission) -> tuple[float, float] | None:
    """(τ_m, τ_d) [s] of the flight's motor-lag compensation, None when it is off."""
    v = m.vehicle
    if m.command_mode is CommandMode.THRUST and v.compensate_motor_lag and v.motor_lag_s > 0.0:
        return (v.motor_lag_s, v.motor_lag_target_s)
    return None


def _auto_latency(
    driver: Any,
    m: Mission,
    writer: Any,
    notify: Callable[[str], None] | None,
    *,
    vehicle: str | None = None,
) -> float:
    """``latency_s = "auto"``: the link's loop delay (groundstation.flight.link_delay), in
    the log's ``latency`` record (``latency.<vehicle>`` for one of several vehicles, each
    from its own link) with the design hash of the value used."""
    from groundstation.flight.design_hash import design_metadata
    from groundstation.flight.link_delay import LinkDelayError, auto_latency
    from groundstation.flight.loop import controlled_axes

    try:
        est = auto_latency(driver.link_timing())
    except LinkDelayError as exc:
        raise FlightError(str(exc)) from None
    design = design_metadata(
        m.controller.kind,
        controlled_axes(m.command_mode),
        m.controller.options,
        latency_s=est.latency_s,
        latency_auto=True,
        motor_lag=motor_lag_design(m),
    )
    record = "latency" if vehicle is None else f"latency.{vehicle}"
    writer.add_metadata(record, {**est.metadata(), "design_hash": design["design_hash"]})
    if notify is not None:
        notify(est.describe() if vehicle is None else f"{vehicle}: {est.describe()}")
    return est.latency_s


@contextlib.contextmanager
def _no_panel() -> Iterator[None]:
    yield None


def _warn_if_loaded(writer: Any, notify: Callable[[str], None] | None, uris: list[str]) -> None:
    """At normal priority: warn (and log) when the machine's load will starve the loop.

    Lock-step vehicles are left out: their time is simulated and waits for the loop.
    """
    import os

    from groundstation.flight.realtime import load_warning

    if not hasattr(os, "getloadavg") or all(is_lockstep(u) for u in uris):
        return
    text = load_warning(os.getloadavg()[0], os.cpu_count() or 1)
    if text is None:
        return
    if notify is not None:
        notify(f"warning: {text}")
    writer.add_metadata("load_warning", {"text": text})


def _start_live(
    start_live: Callable[[Any, dict[str, str]], LiveSession | None] | None,
    writer: Any,
    metadata: dict[str, str],
    log_path: Path,
    previous: dict[int, Any],
) -> LiveSession | None:
    """The live view, if asked for; if it cannot start, the log (still empty) is removed and
    the signal handlers restored before the error goes on."""
    if start_live is None:
        return None
    try:
        return start_live(writer, metadata)
    except BaseException:
        writer.close()
        log_path.unlink(missing_ok=True)
        restore_handlers(previous)
        raise


def _enter_realtime(writer: Any, notify: Callable[[str], None] | None) -> None:
    """Enter the real-time policy; the report goes to ``notify`` and into the log."""
    from groundstation.flight.realtime import enter_realtime

    report = enter_realtime()
    if notify is not None:
        notify(report.describe())
    writer.add_metadata("realtime", {"report": report.describe()})


def _end_flight(
    writer: Any,
    log_path: Path,
    *,
    realtime: bool,
    switch_interval: float,
    never_connected: bool,
    previous: dict[int, Any],
    live: Any = None,
) -> None:
    """Undo what a flight set up: real time, the switch interval, a live view still open,
    the log, the signal handlers.

    The log of a flight that never connected is removed (nothing flew, nothing measured).
    """
    if realtime:
        from groundstation.flight.realtime import leave_realtime

        leave_realtime()
    sys.setswitchinterval(switch_interval)
    if live is not None:
        live.close()
    writer.close()
    if never_connected:
        log_path.unlink(missing_ok=True)
    restore_handlers(previous)


def fly_mission(
    setup: FlightSetup,
    *,
    parallel: bool = False,
    recover_crash: bool = False,
    realtime: bool = False,
    status_panel: Callable[[], AbstractContextManager[StatusPanel | None]] | None = None,
    start_live: Callable[[Any, dict[str, str]], LiveSession | None] | None = None,
    notify: Callable[[str], None] | None = None,
    onboard: OnboardDesign | None = None,
) -> MissionRun:
    """Fly ``setup``: open the log, connect, preflight, fly, land, close the log.

    ``status_panel()``: a context manager giving where the live status goes;
    ``start_live(writer, metadata)``: a started live view or None (a failure there
    removes the log, nothing flew); ``notify(text)``: messages for the operator
    (the real-time report); ``onboard``: the track is flown by the vehicle's own
    position loop (groundstation.flight.onboard, ``fly --onboard``). SIGINT and
    SIGTERM are routed to the flight's interrupt (land; a second one stops the
    motors) while it flies. Raises :class:`NotConnectedError` (no log left) when
    the link never came up, :class:`FlightError` for a refused preflight or a
    failed log; the failsafe of a flight that flew is in the result
    (:meth:`MissionRun.raise_for_outcome`).
    """
    import json

    from groundstation.axis_pool import make_axis_set
    from groundstation.control.factory import window_rows
    from groundstation.control.interruptible import interruptible
    from groundstation.core.thrust_map import ThrustCommandMap
    from groundstation.drivers.cflib_driver import CflibDriver
    from groundstation.flight.loop import Interrupt, NotConnectedError, run_mission
    from groundstation.flight.sidecar import Sidecar
    from groundstation.flight.z_authority import z_alternatives
    from groundstation.flightlog import FlightLogWriter

    # (imported when called: tests substitute the loop's Interrupt)
    m, uri, log_path = setup.mission, setup.uri, setup.log_path
    if m.vehicles:
        raise UserInputError(
            f"mission {m.name!r} names {len(m.vehicles)} vehicles: fly it with fly_swarm_mission"
        )
    metadata = flight_metadata(setup, parallel=parallel)
    if onboard is not None:
        metadata["onboard"] = "1"
    opts = m.controller.options
    horizon = window_rows(m.controller.kind, opts)
    interrupt = Interrupt()
    # SIGTERM (a service manager, `kill`) is handled exactly like Ctrl-C: land (a second
    # signal stops the motors), an event in the log, the log closed, exit 1. Installed
    # before the log is opened so that no signal can leave it unclosed.
    previous = install_interrupt_handlers(interrupt)
    try:
        writer = FlightLogWriter.open(
            log_path,
            metadata=metadata,
            mission_text=m.source_text,
            mission_name=setup.mission_path.name,
        )
        if onboard is not None:
            writer.add_metadata("onboard", onboard.info)
    except BaseException:
        restore_handlers(previous)
        raise

    live = _start_live(start_live, writer, metadata, log_path, previous)

    def make_runner(buffers: dict) -> Any:
        # after the preflight: the link has carried poses (latency_s = "auto" measures them)
        latency = m.controller.latency_s
        if latency == "auto":
            latency = _auto_latency(driver, m, writer, notify)

        def build() -> Any:
            return make_axis_set(
                m.controller.kind,
                tuple(buffers),
                opts,
                buffers,
                parallel=parallel,
                latency_s=float(latency),
                alternatives=z_alternatives(m),
            )

        # Serial designs run beside this thread, so that Ctrl-C or SIGTERM ends them at once
        # (the pool's workers design in their own processes).
        return build() if parallel else interruptible(build, interrupt.is_set)

    result = None
    live_stats = None
    never_connected = False
    # The loop shares the GIL with cflib's packet thread (and, on mock://, the simulated
    # Crazyflie's physics thread): a short switch interval bounds how long a woken loop
    # waits for the interpreter (default 5 ms, half a period).
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        if realtime:
            # Before the link opens: the threads started from here on inherit the policy.
            _enter_realtime(writer, notify)
        else:
            _warn_if_loaded(writer, notify, [uri])
        driver = CflibDriver(uri, thrust_map=ThrustCommandMap(m.vehicle.thrust_map))
        with (status_panel or _no_panel)() as panel:
            # Log writes and the status panel leave the control thread (real time only).
            sidecar = Sidecar(
                writer,
                status=None if panel is None else panel.update,
                on_phase=None if panel is None else panel.phase,
                synchronous=is_lockstep(uri),
            )
            # The live view is a third consumer of the same records, on its own thread.
            flight_log = sidecar if live is None else live.wrap(sidecar)
            try:
                result = run_mission(
                    mission=m,
                    driver=driver,
                    horizon=horizon,
                    make_runner=make_runner
                    if onboard is None
                    else onboard.wrap(make_runner, driver, uri),
                    log=flight_log,
                    interrupt=interrupt,
                    status=sidecar.status,
                    on_phase=sidecar.phase,
                    recover_crash=recover_crash,
                )
            except NotConnectedError:
                never_connected = True
                raise
            finally:
                sidecar.close()  # everything handed over is written before the log is used
                if live is not None:
                    live_stats, live_meta = live.close()
                    writer.add_metadata("live", live_meta)
        if sidecar.error is not None:
            raise FlightError(
                f"the flight log or the status failed during the flight "
                f"({type(sidecar.error).__name__}: {sidecar.error}); the flight itself went on "
                f"to its end; what was written is in {log_path}"
            )
        run_metrics = flight_metrics(m, result, uri=uri)
        # The contract's keys, as `sim` writes them, then what identifies this flight.
        doc = {
            **run_metrics.to_json(),
            "run": flight_identity(m, result, uri=uri, log_path=log_path),
        }
        # The log also keeps the flight's details (jitter, failsafe, totals) under "extra".
        writer.add_metadata(
            "metrics",
            {k: json.dumps(v) for k, v in run_metrics.to_json(include_extra=True).items()},
        )
    except NotConnectedError as exc:
        # Nothing flew and nothing was measured: no log is left behind (item of the
        # flight contract: a flight that never connected writes no log).
        raise NotConnectedError(f"{exc}; no log written") from None
    finally:
        _end_flight(
            writer,
            log_path,
            realtime=realtime,
            switch_interval=switch_interval,
            never_connected=never_connected,
            previous=previous,
        )
    return MissionRun(
        setup=setup,
        result=result,
        metrics=run_metrics,
        document=doc,
        live_stats=live_stats,
        interrupts=interrupt.count,
        interrupt_source=interrupt.source,
    )


@dataclass(frozen=True)
class SwarmRun:
    """A flown several-vehicle mission: each vehicle's result and metrics, the mission's."""

    setup: FlightSetup
    result: Any  # groundstation.flight.swarm.SwarmResult
    metrics: tuple[RunMetrics, ...]  # one per vehicle, in [[vehicles]] order
    summary: dict[str, Any]  # the mission's figures (swarm_summary)
    document: dict[str, Any]  # the metrics JSON: "vehicles", "mission", "run"
    interrupts: int
    interrupt_source: str | None
    live_stats: Any | None = None  # the live view's counters (None: no live view)

    def raise_for_outcome(self) -> None:
        """Raise the FlightError of a flight in which some vehicle did not fly its track."""
        log_path = self.setup.log_path
        r = self.result
        failed = [
            f"{name}: failsafe {res.failsafe.reason.value} at t = {res.failsafe.t:.2f} s: "
            f"{res.failsafe.text}; response: {res.failsafe.response.value}"
            for name, res in zip(r.names, r.results, strict=True)
            if res.failsafe is not None
        ]
        if failed:
            again = (
                f"; interrupted again ({self.interrupt_source}): the motors were stopped"
                if self.interrupts >= 2
                else ""
            )
            raise FlightError(
                f"{len(failed)} of {len(r.names)} vehicles ended early: "
                + " | ".join(failed)
                + f"{again}; log closed: {log_path}"
            )
        if not r.completed:
            ended = [
                f"{name} in state {res.final_mode}"
                for name, res in zip(r.names, r.results, strict=True)
                if not res.completed
            ]
            raise FlightError(
                f"not every vehicle flew its whole track ({', '.join(ended)}); "
                f"log closed: {log_path}"
            )


def swarm_summary(result: Any, metrics: tuple[RunMetrics, ...]) -> dict[str, Any]:
    """The mission's figures over all vehicles: outcome, sums of the track metrics (ISE, E,
    J, N_s), and the shared loop's compute per tick and period error (all vehicles)."""
    c = result.stats.compute()
    j = result.stats.jitter()
    return {
        "vehicles": len(result.names),
        "completed": result.completed,
        "failsafes": {
            n: None if r.failsafe is None else r.failsafe.reason.value
            for n, r in zip(result.names, result.results, strict=True)
        },
        "swarm_failsafe": result.swarm_failsafe,
        "executor": result.executor,
        "workers": result.workers,
        "ISE": float(sum(m.ISE for m in metrics)),
        "E": float(sum(m.E for m in metrics)),
        "J": float(sum(m.J for m in metrics)),
        "control_actions": int(sum(m.control_actions for m in metrics)),
        "control_actions_total": int(sum(r.stats.control_actions for r in result.results)),
        "ticks": result.stats.ticks,
        "overruns": result.stats.overruns,
        "skipped_deadlines": result.stats.skipped_deadlines,
        "setpoints_superseded": int(sum(r.stats.setpoints_superseded for r in result.results)),
        "tick_compute_ms": {"median": c.median_ms, "p99": c.p99_ms, "max": c.max_ms},
        "jitter_ms": {"median": j.median_ms, "p99": j.p99_ms, "max": j.max_ms},
    }


def swarm_metadata(setup: FlightSetup, *, executor: str) -> dict[str, str]:
    """The ``run`` metadata of a several-vehicle log (``vehicles`` lists the names)."""
    m = setup.mission
    kinds = sorted({v.mission.controller.kind.value for v in m.vehicles})
    return {
        "mission": m.name,
        "mission_file": str(setup.mission_path),
        "vehicles": ",".join(v.name for v in m.vehicles),
        "controller": ",".join(kinds),
        "command_mode": m.command_mode.value,
        "uri": ",".join(setup.uris),
        "executor": executor,
        "min_separation_m": f"{m.min_separation_m:g}",
        "geofence_min": ",".join(f"{v:g}" for v in m.geofence.lo),
        "geofence_max": ",".join(f"{v:g}" for v in m.geofence.hi),
        "trajectory": m.trajectory.trajectory.name,
        "duration_s": f"{m.trajectory.duration_s:g}",
    }


def fly_swarm_mission(
    setup: FlightSetup,
    *,
    executor: str | None = None,
    recover_crash: bool = False,
    realtime: bool = False,
    on_phase: Callable[[str], None] | None = None,
    notify: Callable[[str], None] | None = None,
    start_live: Callable[[Any, dict[str, str]], LiveSession | None] | None = None,
) -> SwarmRun:
    """Fly a ``[[vehicles]]`` mission: one log, all vehicles in one loop (groundstation.flight
    .swarm); ``executor``: "serial" | "pool" | "auto" overriding ``swarm.executor``;
    ``recover_crash``: each crashed vehicle gets the crash-recovery request in its preflight;
    ``start_live(writer, metadata)``: a started live view of all vehicles, or None.
    A vehicle with ``latency_s = "auto"`` has its controllers designed for its own link's
    delay, measured after the preflight (the log's ``latency.<name>``).

    The log has each vehicle's ``run`` details as metadata ``vehicle.<name>``, its metrics
    as ``metrics.<name>`` and the mission's as ``swarm``. Raises as :func:`fly_mission`.
    """
    import json

    from groundstation.axis_pool import make_axis_set
    from groundstation.control.factory import window_rows
    from groundstation.control.interruptible import interruptible
    from groundstation.core.thrust_map import ThrustCommandMap
    from groundstation.drivers.cflib_driver import CflibDriver
    from groundstation.flight.design_hash import design_metadata
    from groundstation.flight.loop import Interrupt, NotConnectedError, controlled_axes
    from groundstation.flight.sidecar import Sidecar
    from groundstation.flight.swarm import SwarmVehicle, choose_executor, run_swarm
    from groundstation.flight.z_authority import z_alternatives
    from groundstation.flightlog import FlightLogWriter

    m, log_path = setup.mission, setup.log_path
    chosen = choose_executor(m, executor)
    names = tuple(v.name for v in m.vehicles)
    interrupt = Interrupt()
    previous = install_interrupt_handlers(interrupt)
    metadata = swarm_metadata(setup, executor=chosen)
    try:
        writer = FlightLogWriter.open(
            log_path,
            metadata=metadata,
            mission_text=m.source_text,
            mission_name=setup.mission_path.name,
            vehicles=names,
        )
    except BaseException:
        restore_handlers(previous)
        raise
    live = _start_live(start_live, writer, metadata, log_path, previous)
    result = None
    live_stats = None
    never_connected = False
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        for v, uri in zip(m.vehicles, setup.uris, strict=True):
            vm = v.mission
            opts = vm.controller.options
            writer.add_metadata(
                f"vehicle.{v.name}",
                {
                    "uri": uri,
                    "controller": vm.controller.kind.value,
                    "preset": opts.preset.value,
                    "trajectory": vm.trajectory.trajectory.name,
                    **design_metadata(
                        vm.controller.kind,
                        controlled_axes(vm.command_mode),
                        opts,
                        latency_s=vm.controller.latency_s,
                        motor_lag=motor_lag_design(vm),
                    ),
                },
            )
        if realtime:
            _enter_realtime(writer, notify)
        else:
            _warn_if_loaded(writer, notify, list(setup.uris))
        vehicles = [
            SwarmVehicle(
                name=v.name,
                mission=v.mission,
                driver=CflibDriver(uri, thrust_map=ThrustCommandMap(v.mission.vehicle.thrust_map)),
                uri=uri,
            )
            for v, uri in zip(m.vehicles, setup.uris, strict=True)
        ]
        horizons = [
            window_rows(v.mission.controller.kind, v.mission.controller.options) for v in m.vehicles
        ]

        def make_runner(i: int, buffers: dict, latency_s: float) -> Any:
            vm = m.vehicles[i].mission

            def build() -> Any:
                return make_axis_set(
                    vm.controller.kind,
                    tuple(buffers),
                    vm.controller.options,
                    buffers,
                    latency_s=latency_s,
                    alternatives=z_alternatives(vm),
                )

            return interruptible(build, interrupt.is_set)

        def design_latency(i: int) -> float:
            # after the preflight: each link has carried poses ("auto" measures its own)
            vm = m.vehicles[i].mission
            if vm.controller.latency_s != "auto":
                return float(vm.controller.latency_s)
            return _auto_latency(vehicles[i].driver, vm, writer, notify, vehicle=names[i])

        sidecar = Sidecar(
            writer, on_phase=on_phase, synchronous=all(is_lockstep(u) for u in setup.uris)
        )
        vehicle_logs = [sidecar.vehicle(n) for n in names]
        try:
            result = run_swarm(
                mission=m,
                vehicles=vehicles,
                horizons=horizons,
                make_runner=make_runner,
                executor=chosen,
                # the live view: a third consumer of the same records, on its own thread
                log=sidecar if live is None else live.wrap(sidecar),
                vehicle_logs=vehicle_logs
                if live is None
                else [
                    live.wrap_vehicle(n, log) for n, log in zip(names, vehicle_logs, strict=True)
                ],
                interrupt=interrupt,
                on_phase=sidecar.phase,
                recover_crash=recover_crash,
                design_latency=design_latency,
            )
        except NotConnectedError:
            never_connected = True
            raise
        finally:
            sidecar.close()  # everything handed over is written before the log is used
            if live is not None:
                live_stats, live_meta = live.close()
                live = None
                writer.add_metadata("live", live_meta)
        if sidecar.error is not None:
            raise FlightError(
                f"the flight log failed during the flight ({type(sidecar.error).__name__}: "
                f"{sidecar.error}); the flight itself went on to its end; what was written "
                f"is in {log_path}"
            )
        metrics = tuple(
            flight_metrics(v.mission, r, uri=uri)
            for v, r, uri in zip(m.vehicles, result.results, setup.uris, strict=True)
        )
        summary = swarm_summary(result, metrics)
        for name, mm in zip(names, metrics, strict=True):
            writer.add_metadata(
                f"metrics.{name}",
                {k: json.dumps(v) for k, v in mm.to_json(include_extra=True).items()},
            )
        writer.add_metadata("swarm", {k: json.dumps(v) for k, v in summary.items()})
        doc = {
            "vehicles": {
                name: {
                    **mm.to_json(),
                    "run": flight_identity(v.mission, r, uri=uri, log_path=log_path),
                }
                for name, mm, v, r, uri in zip(
                    names, metrics, m.vehicles, result.results, setup.uris, strict=True
                )
            },
            "mission": summary,
            "run": {"mission": m.name, "log": str(log_path), "uris": list(setup.uris)},
        }
    except NotConnectedError as exc:
        raise NotConnectedError(f"{exc}; no log written") from None
    finally:
        _end_flight(
            writer,
            log_path,
            realtime=realtime,
            switch_interval=switch_interval,
            never_connected=never_connected,
            previous=previous,
            live=live,  # not None: the flight failed before it started: stop the viewer
        )
    return SwarmRun(
        setup=setup,
        result=result,
        metrics=metrics,
        summary=summary,
        document=doc,
        interrupts=interrupt.count,
        interrupt_source=interrupt.source,
        live_stats=live_stats,
    )
