"""``groundstation fly MISSION.toml``: fly a mission on a Crazyflie (or the simulated one).

connect → preflight → arm → take off → go to start → track → land → disarm
→ close; the log is written throughout and always closed. A failsafe
(geofence, stale pose, lost link, controller failure, low battery, Ctrl-C or
SIGTERM) lands and exits 1; a bad mission or option exits 2.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from groundstation.commands.common import handle_errors
from groundstation.core.errors import UserInputError

logger = logging.getLogger(__name__)

LOG_DIR_ENV = "GROUNDSTATION_LOG_DIR"
"""Environment variable naming the log folder (``--log-dir`` wins; default ``logs/``)."""


def fly_command(
    mission: Annotated[Path, typer.Argument(help="Mission file (TOML).")],
    uri: Annotated[
        list[str] | None,
        typer.Option(
            help="Override the mission's URI: radio://I/C/R/A, udp://host:port, mock://N?… "
            "(once: a mission flies one vehicle).",
            metavar="URI",
        ),
    ] = None,
    log: Annotated[
        Path | None,
        typer.Option(help="Flight log (MCAP); default LOG_DIR/<UTC time>_<mission>.mcap."),
    ] = None,
    log_dir: Annotated[
        Path | None,
        typer.Option(
            "--log-dir",
            envvar=LOG_DIR_ENV,
            metavar="DIR",
            help=f"Folder for the flight log (created); also ${LOG_DIR_ENV}; default logs/ of "
            "the current directory. Ignored with --log.",
        ),
    ] = None,
    metrics: Annotated[
        Path | None, typer.Option(help="Write the track-phase metrics JSON (same as sim).")
    ] = None,
    parallel: Annotated[
        bool,
        typer.Option(help="One vehicle: step its axis controllers in a persistent process pool."),
    ] = False,
    pool: Annotated[
        bool | None,
        typer.Option(
            "--pool/--serial",
            help="Several vehicles ([[vehicles]]): their controllers in a persistent process "
            "pool (one worker per core, whole vehicles each) or serially; default the "
            "mission's swarm.executor (auto: docs/flight.md#several-vehicles).",
            show_default=False,
        ),
    ] = None,
    recover_crash: Annotated[
        bool,
        typer.Option(
            "--recover-crash",
            help="If the vehicle's supervisor reports a crash, send the crash-recovery "
            "request before the preflight checks (put it upright first); several vehicles: "
            "each crashed one. A locked vehicle needs a restart instead.",
        ),
    ] = False,
    realtime: Annotated[
        bool,
        typer.Option(
            "--realtime",
            help="Run at SCHED_FIFO real-time priority with memory locked, where the system "
            "permits (root, CAP_SYS_NICE/CAP_IPC_LOCK or rtprio/memlock limits); says what "
            "was refused and flies on at normal priority.",
        ),
    ] = False,
    view: Annotated[
        str | None,
        typer.Option(
            "--view",
            metavar="spawn|web|foxglove",
            help="Watch the flight as it happens (the entities of `replay`): web = Rerun's web "
            "viewer (prints the URL), spawn = the native Rerun viewer, foxglove = a Foxglove "
            "WebSocket server with the log's topics and schemas. Never delays the loop: "
            "frames it cannot take are dropped and counted in the summary.",
        ),
    ] = None,
    bind: Annotated[
        str,
        typer.Option(
            "--bind",
            metavar="ADDR",
            help="Address the --view servers listen on: 127.0.0.1 (default) reaches only this "
            "machine; 0.0.0.0 (or ::) opens them to the network, with no authentication.",
        ),
    ] = "127.0.0.1",
    web_port: Annotated[int, typer.Option(help="Web viewer port (--view web).")] = 9090,
    grpc_port: Annotated[int, typer.Option(help="Rerun gRPC port (--view web and spawn).")] = 9876,
    foxglove_port: Annotated[
        int, typer.Option(help="Foxglove WebSocket port (--view foxglove).")
    ] = 8765,
    onboard: Annotated[
        bool,
        typer.Option(
            "--onboard",
            help="Fly the track with the vehicle's own position loop (the mission's IC/eIC "
            "exported as the firmware's out-of-tree controller; docs/onboard.md): upload the "
            "trajectory, select the controller, start it, watch and land as in any flight. "
            "mock:// runs the export's host build; a Crazyflie needs its firmware built with it.",
        ),
    ] = False,
    sim_radio: Annotated[
        bool,
        typer.Option(
            "--sim-radio",
            help="Fly the radio:// URIs against simulated Crazyradios (radio://0/…, "
            "radio://1/…) with a simulated Crazyflie behind each URI's channel, data rate and "
            "address, through cflib's radio driver unchanged and in real time, the radios' "
            "packet rate shared by the vehicles on one dongle as on the hardware: checks a "
            "swarm's URIs and radio load before the real flight (docs/radio.md).",
        ),
    ] = False,
    sim_crazyflie: Annotated[
        list[str] | None,
        typer.Option(
            "--sim-crazyflie",
            metavar="RADIO_URI",
            help="With --sim-radio: the simulated Crazyflies are these instead (the channel, "
            "data rate and address each is set to; once per vehicle, the i-th booted where "
            "the i-th vehicle stands), so a URI with no Crazyflie behind it fails to connect "
            "as it would in the lab.",
        ),
    ] = None,
) -> None:
    """Fly MISSION: take off, track the trajectory with its controller at 100 Hz, land.

    Ctrl-C or SIGTERM: land now (from a connect or a preflight: stop there), close the log,
    exit 1; a second one stops the motors at once. Exit codes: 0 the whole track was flown
    and the vehicle landed; 1 the flight ended early (failsafe, Ctrl-C, SIGTERM, lost link,
    refused preflight); 2 bad input (mission, option, URI, path), nothing flew.
    """
    # handle_errors is applied inside so that the log is closed before the exit code.
    handle_errors(_fly)(
        mission,
        uri or [],
        log,
        metrics,
        parallel,
        recover_crash,
        realtime,
        log_dir=log_dir,
        view=view,
        bind=bind,
        ports={"--web-port": web_port, "--grpc-port": grpc_port, "--foxglove-port": foxglove_port},
        onboard=onboard,
        pool=pool,
        sim_radio=sim_radio,
        sim_crazyflie=sim_crazyflie or [],
    )


def _fly(
    mission_path: Path,
    uris: list[str],
    log_path: Path | None,
    metrics_path: Path | None,
    parallel: bool,
    recover_crash: bool = False,
    realtime: bool = False,
    *,
    log_dir: Path | None = None,
    view: str | None = None,
    bind: str = "127.0.0.1",
    ports: dict[str, int] | None = None,
    onboard: bool = False,
    pool: bool | None = None,
    sim_radio: bool = False,
    sim_crazyflie: list[str] | None = None,
) -> None:
    import contextlib

    from groundstation.flight.mission_run import prepare_flight

    setup = prepare_flight(mission_path, uris, log_path=log_path, log_dir=log_dir)
    radios = _radio_simulation(setup, sim_radio, sim_crazyflie or [], onboard=onboard)
    with radios if radios is not None else contextlib.nullcontext():
        try:
            _fly_setup(
                setup,
                metrics_path,
                parallel,
                recover_crash,
                realtime,
                view=view,
                bind=bind,
                ports=ports,
                onboard=onboard,
                pool=pool,
            )
        finally:
            if radios is not None:
                _report_radios(radios)


def _radio_simulation(
    setup: Any, sim_radio: bool, sim_crazyflie: list[str], *, onboard: bool
) -> Any:
    """Refuse two vehicles on one link; the simulated radios for --sim-radio (or None)."""
    from groundstation.drivers.uri import check_distinct_links

    m = setup.mission
    names = [v.name for v in m.vehicles] or [m.name]
    uris = list(setup.uris) or [setup.uri]
    check_distinct_links(names, uris)
    if not sim_radio:
        if sim_crazyflie:
            raise UserInputError("--sim-crazyflie is for --sim-radio; add --sim-radio")
        return None
    if onboard:
        raise UserInputError(
            "--onboard with --sim-radio: the simulated Crazyflies behind the radios run the "
            "stock firmware; fly --onboard on mock:// (the export's host build) instead"
        )
    from groundstation.drivers.mock.crazyradio import simulation_for

    grounds = [(float(v.ground[0]), float(v.ground[1])) for v in m.vehicles] or [(0.0, 0.0)]
    return simulation_for(uris, grounds, sim_crazyflie)


def _report_radios(radios: Any) -> None:
    """What the simulated radios carried: per dongle and per Crazyflie (--sim-radio)."""
    from rich.console import Console

    out = Console()
    span = max(radios.duration_s, 1e-9)
    for d in radios.dongles:
        c = d.counters
        out.print(
            f"simulated radio {d.index}: {c.exchanges} packets ({c.exchanges / span:.0f}/s, "
            f"busy {100 * c.busy_s / span:.0f} %), {c.control} control requests, "
            f"{c.not_acked} not acked",
            highlight=False,
            soft_wrap=True,
        )
    for v in radios.vehicles:
        c = v.counters
        out.print(
            f"simulated Crazyflie radio://…/{v.channel}/{v.data_rate}/{v.address}: "
            f"{c.received} packets in, {c.downlink} out, {c.log_dropped} log packets dropped "
            "on a full queue" + (" (the radio is saturated)" if c.log_dropped else ""),
            highlight=False,
            soft_wrap=True,
        )


def _fly_setup(
    setup: Any,
    metrics_path: Path | None,
    parallel: bool,
    recover_crash: bool,
    realtime: bool,
    *,
    view: str | None,
    bind: str,
    ports: dict[str, int] | None,
    onboard: bool,
    pool: bool | None,
) -> None:
    import contextlib
    import tempfile

    m, uri = setup.mission, setup.uri
    if m.vehicles:
        if parallel:
            raise UserInputError(
                f"--parallel steps one vehicle's axes in a process pool; mission {m.name!r} "
                f"flies {len(m.vehicles)} vehicles: use --pool (whole vehicles per worker, one "
                "worker per core) or --serial instead"
            )
        if onboard:
            raise UserInputError(
                f"--onboard: for one vehicle only (it uploads one trajectory and controller); "
                f"mission {m.name!r} flies {len(m.vehicles)} vehicles: fly it without --onboard"
            )
    elif pool is not None:
        raise UserInputError(
            f"--{'pool' if pool else 'serial'} is for missions with several vehicles; "
            f"{m.name!r} flies one: use --parallel for its axis pool"
        )
    if metrics_path is not None:
        if metrics_path.is_dir():
            raise UserInputError(
                f"--metrics {metrics_path} is a directory; give a file like m.json"
            )
        if not metrics_path.parent.is_dir():
            raise UserInputError(
                f"--metrics {metrics_path}: directory {metrics_path.parent} does not exist; "
                "create it or choose another path"
            )
    live_view = _check_view(view, bind, ports or {})
    if m.vehicles:
        from rich.console import Console

        out = Console()
        _fly_swarm(
            setup,
            metrics_path,
            pool,
            recover_crash,
            realtime,
            Console(stderr=True),
            out,
            _live_starter(live_view, bind, ports or {}, m, out),
        )
        return
    exported = tempfile.TemporaryDirectory(prefix="gs-onboard-") if onboard else None
    with exported or contextlib.nullcontext() as export_dir:
        design = None
        if export_dir is not None:
            from groundstation.flight.onboard import prepare_onboard

            # exit 2 before anything connects: MPC, z-distance, a trajectory over the memory
            design = prepare_onboard(m, uri, Path(export_dir))
        _fly_and_report(
            setup,
            metrics_path,
            parallel,
            recover_crash,
            realtime,
            live_view,
            bind,
            ports or {},
            design,
        )


def _fly_and_report(
    setup: Any,
    metrics_path: Path | None,
    parallel: bool,
    recover_crash: bool,
    realtime: bool,
    live_view: Any,
    bind: str,
    ports: dict[str, int],
    onboard: Any,
) -> None:
    from rich.console import Console

    from groundstation.commands.status import LiveStatus
    from groundstation.commands.summary import summary_lines, summary_table
    from groundstation.flight.mission_run import fly_mission

    m, uri = setup.mission, setup.uri
    console = Console(stderr=True)
    out = Console()

    start_live = _live_starter(live_view, bind, ports, m, out)

    run = fly_mission(
        setup,
        parallel=parallel,
        recover_crash=recover_crash,
        realtime=realtime,
        status_panel=lambda: LiveStatus(mission_name=m.name, uri=uri, console=console),
        start_live=start_live,
        notify=lambda text: console.print(text, highlight=False, soft_wrap=True),
        onboard=onboard,
    )
    out.print(summary_table(m, run.result, run.metrics))
    for line in summary_lines(run.result, run.metrics):
        out.print(line, highlight=False, soft_wrap=True)
    _finish(run, setup.log_path, metrics_path, out)


def _fly_swarm(
    setup: Any,
    metrics_path: Path | None,
    pool: bool | None,
    recover_crash: bool,
    realtime: bool,
    console: Any,
    out: Any,
    start_live: Any = None,
) -> None:
    from groundstation.commands.summary import summary_lines, summary_table
    from groundstation.flight.mission_run import fly_swarm_mission

    m = setup.mission

    def say(text: str) -> None:
        console.print(text, highlight=False, soft_wrap=True)

    run = fly_swarm_mission(
        setup,
        executor=None if pool is None else ("pool" if pool else "serial"),
        recover_crash=recover_crash,
        realtime=realtime,
        start_live=start_live,
        on_phase=lambda name: console.print(
            f"[{m.name}] phase {name}", markup=False, highlight=False
        ),
        notify=say,
    )
    r = run.result
    for v, res, mm in zip(m.vehicles, r.results, run.metrics, strict=True):
        out.print(summary_table(v.mission, res, mm))
        for line in summary_lines(res, mm)[:2]:
            out.print(f"{v.name}: {line}", highlight=False, soft_wrap=True)
    s = run.summary
    c, j = s["tick_compute_ms"], s["jitter_ms"]
    for line in (
        f"mission: {s['vehicles']} vehicles, {'completed' if s['completed'] else 'ended early'}"
        + (f" (all landed: {s['swarm_failsafe']})" if s["swarm_failsafe"] else ""),
        f"controllers: {s['executor']}" + (f", {s['workers']} workers" if s["workers"] else ""),
        f"track phase: N_s = {s['control_actions']} control actions sent (all vehicles), "
        f"ISE {s['ISE']:.4f}, E {s['E']:.2f}, J {s['J']:.3f} (sums)",
        f"loop: {s['ticks']} ticks, {s['overruns']} overruns, {s['skipped_deadlines']} "
        f"deadlines skipped, {s['setpoints_superseded']} setpoints superseded; "
        f"compute per tick (all vehicles): median {c['median']:.3f} ms, "
        f"p99 {c['p99']:.3f} ms, max {c['max']:.3f} ms; period error median "
        f"{j['median']:.3f} ms, p99 {j['p99']:.3f} ms, max {j['max']:.3f} ms",
    ):
        out.print(line, highlight=False, soft_wrap=True)
    _finish(run, setup.log_path, metrics_path, out)


def _finish(run: Any, log_path: Path, metrics_path: Path | None, out: Any) -> None:
    """The end of a flown mission's output: the live view's counters, the log, the metrics
    file; then the exit its outcome asks for."""
    if run.live_stats is not None:
        out.print(run.live_stats.describe(), highlight=False, soft_wrap=True)
    out.print(f"log: {log_path}", highlight=False, soft_wrap=True)
    if metrics_path is not None:
        from groundstation.commands.common import write_json

        write_json(metrics_path, run.document, what="metrics file")
    run.raise_for_outcome()


def _live_starter(live_view: Any, bind: str, ports: dict[str, int], m: Any, out: Any) -> Any:
    """``start_live(writer, metadata)`` for the flight of mission ``m`` (None without
    --view): starts the viewer, prints where to open it, and returns the session. A
    several-vehicle mission's view shows every vehicle with its own reference."""

    def start_live(writer: Any, metadata: dict[str, str]) -> Any:
        if live_view is None:
            return None
        from groundstation.commands.live_view import start_live_view
        from groundstation.flight.loop import controlled_axes
        from groundstation.flightlog.reader import parse_geofence

        live = start_live_view(
            live_view,
            bind=bind,
            ports=ports or {},
            recording_id=f"flight-{writer.start_time_ns}",
            axes=[a.value for a in controlled_axes(m.command_mode)],
            document=_run_document(metadata, m.source_text),
            reference_path=None if m.vehicles else _track_reference(m),
            fence=parse_geofence(metadata),
            start_time_ns=writer.start_time_ns,
            name=f"groundstation {m.name}",
            vehicles={v.name: _track_reference(v.mission) for v in m.vehicles} or None,
        )
        out.print(
            f"live view ({live_view.value}): {live.stream.where}  {live.text}",
            highlight=False,
            soft_wrap=True,
        )
        sys.stdout.flush()
        writer.add_metadata("live", {"view": live_view.value, "bind": bind})
        return _LiveSession(live, bind)

    return start_live


class _LiveSession:
    """The live view as the flight sees it: a second sink beside the log, closed at the end."""

    def __init__(self, live: Any, bind: str) -> None:
        self._live = live
        self._bind = bind

    def wrap(self, log: Any) -> Any:
        from groundstation.live.stream import Tee

        return Tee(log, self._live.stream)

    def wrap_vehicle(self, name: str, log: Any) -> Any:
        from groundstation.live.stream import Tee

        return Tee(log, self._live.stream.vehicle(name))

    def close(self) -> tuple[Any, dict[str, str]]:
        stats = self._live.close()
        return stats, _live_metadata(stats, self._bind)


def _check_view(view: str | None, bind: str, ports: dict[str, int]) -> Any:
    """The --view value (or None), its --bind address and free ports; exit 2 otherwise."""
    from groundstation.commands.live_view import View, check_ports
    from groundstation.commands.replay import _check_bind

    if view is None:
        if bind != "127.0.0.1":
            raise UserInputError("--bind only applies with --view spawn, web or foxglove")
        return None
    try:
        chosen = View(view)
    except ValueError:
        raise UserInputError(
            f"--view {view!r} is not one of spawn, web, foxglove; e.g. --view web"
        ) from None
    check_ports(chosen, _check_bind(bind), ports)
    return chosen


def _run_document(metadata: dict[str, str], mission_text: str) -> str:
    lines = ["# Run (live)", ""] + [f"- **{k}**: {v}" for k, v in metadata.items()]
    return "\n".join(lines + ["", "## mission file", "", "```toml", mission_text.rstrip(), "```"])


def _track_reference(mission: Any) -> Any:
    """The track phase's reference path (K, 3) [m, world], every 20 ms, for the 3D view."""
    import numpy as np

    traj = mission.trajectory.trajectory
    return traj.position(np.arange(0.0, mission.trajectory.duration_s, 0.02))


def _live_metadata(stats: Any, bind: str) -> dict[str, str]:
    return {
        "view": stats.view,
        "bind": bind,
        "where": stats.where,
        "steps_sent": str(stats.steps_sent),
        "steps_dropped": str(stats.steps_dropped),
        "events_sent": str(stats.events_sent),
        "events_dropped": str(stats.events_dropped),
        "error": stats.error or "",
    }
