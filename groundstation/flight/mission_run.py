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
    """A started live view: wraps the flight's log sink, and stops with its metadata."""

    def wrap(self, log: Any) -> Any: ...

    def close(self) -> tuple[Any, dict[str, str]]: ...


@dataclass(frozen=True)
class FlightSetup:
    """A mission checked and resolved, before anything connects."""

    mission_path: Path
    mission: Mission
    uri: str  # the vehicle's URI (the mission's, or the --uri override)
    log_path: Path  # where the flight log goes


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

    if len(uris) > 1:
        raise UserInputError(
            f"--uri given {len(uris)} times ({', '.join(uris)}); a mission flies one vehicle "
            "until missions name several: give --uri once"
        )
    m = load_mission(mission_path)
    check_separation(m)
    if m.vehicles:
        raise UserInputError(
            f"mission {m.name!r} names {len(m.vehicles)} vehicles ([[vehicles]]); `fly` "
            "flies a single-vehicle mission: give one without [[vehicles]]"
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
    return FlightSetup(mission_path=mission_path, mission=m, uri=uri, log_path=log_path)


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
        ),
    }


def _auto_latency(
    driver: Any, setup: FlightSetup, writer: Any, notify: Callable[[str], None] | None
) -> float:
    """``latency_s = "auto"``: the link's loop delay (groundstation.flight.link_delay), in
    the log's ``latency`` record with the design hash of the value used."""
    from groundstation.flight.design_hash import design_metadata
    from groundstation.flight.link_delay import LinkDelayError, auto_latency
    from groundstation.flight.loop import controlled_axes

    m = setup.mission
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
    )
    writer.add_metadata("latency", {**est.metadata(), "design_hash": design["design_hash"]})
    if notify is not None:
        notify(est.describe())
    return est.latency_s


@contextlib.contextmanager
def _no_panel() -> Iterator[None]:
    yield None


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
    from groundstation.flightlog import FlightLogWriter

    # (imported when called: tests substitute the loop's Interrupt)
    m, uri, log_path = setup.mission, setup.uri, setup.log_path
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

    live: LiveSession | None = None
    if start_live is not None:
        try:
            live = start_live(writer, metadata)
        except BaseException:
            writer.close()
            log_path.unlink(missing_ok=True)
            restore_handlers(previous)
            raise

    def make_runner(buffers: dict) -> Any:
        # after the preflight: the link has carried poses (latency_s = "auto" measures them)
        latency = m.controller.latency_s
        if latency == "auto":
            latency = _auto_latency(driver, setup, writer, notify)

        def build() -> Any:
            return make_axis_set(
                m.controller.kind,
                tuple(buffers),
                opts,
                buffers,
                parallel=parallel,
                latency_s=float(latency),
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
            from groundstation.flight.realtime import enter_realtime

            # Before the link opens: the threads started from here on inherit the policy.
            report = enter_realtime()
            if notify is not None:
                notify(report.describe())
            writer.add_metadata("realtime", {"report": report.describe()})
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
        if realtime:
            from groundstation.flight.realtime import leave_realtime

            leave_realtime()
        sys.setswitchinterval(switch_interval)
        writer.close()
        if never_connected:
            log_path.unlink(missing_ok=True)
        restore_handlers(previous)
    return MissionRun(
        setup=setup,
        result=result,
        metrics=run_metrics,
        document=doc,
        live_stats=live_stats,
        interrupts=interrupt.count,
        interrupt_source=interrupt.source,
    )
