"""``groundstation replay LOG [--save FILE.rrd | --spawn | --serve-web]``: a flight log in Rerun."""

from __future__ import annotations

import ipaddress
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated
from urllib.parse import quote

import typer

from groundstation.commands.common import handle_errors
from groundstation.core.errors import FlightError, UserInputError

if TYPE_CHECKING:
    from groundstation.flightlog.reader import FlightLog

logger = logging.getLogger(__name__)

STARTUP_S = 30.0  # [s] longest wait for the Rerun web server to listen


@handle_errors
def replay(
    log_path: Annotated[Path, typer.Argument(help="An MCAP flight log.")],
    save: Annotated[
        Path | None, typer.Option("--save", help="Write a Rerun recording (.rrd) and exit.")
    ] = None,
    spawn: Annotated[bool, typer.Option("--spawn", help="Open the native Rerun viewer.")] = False,
    serve_web: Annotated[
        bool,
        typer.Option(
            "--serve-web",
            help="Serve the web viewer (and its gRPC data server) on --bind until Ctrl-C.",
        ),
    ] = False,
    bind: Annotated[
        str,
        typer.Option(
            "--bind",
            metavar="ADDR",
            help="Address the --serve-web servers listen on: 127.0.0.1 (default) reaches only "
            "this machine; 0.0.0.0 (or ::) opens them to the network, with no authentication.",
        ),
    ] = "127.0.0.1",
    web_port: Annotated[int, typer.Option(help="Web viewer port (with --serve-web).")] = 9090,
    grpc_port: Annotated[
        int, typer.Option(help="Port of the gRPC server the web viewer reads (--serve-web).")
    ] = 9876,
    serve_seconds: Annotated[
        float | None,
        typer.Option(help="With --serve-web: stop after this many seconds instead of Ctrl-C."),
    ] = None,
) -> None:
    """Replay LOG in Rerun: 3D trail/reference/pose/geofence, per-axis plots, c, timing, events.

    A damaged or cut-off log replays its intact part and exits 1.
    """
    chosen = [
        name
        for name, on in (("--save", save), ("--spawn", spawn), ("--serve-web", serve_web))
        if on
    ]
    if len(chosen) != 1:
        raise UserInputError(
            "replay needs exactly one of --save FILE.rrd, --spawn or --serve-web "
            f"(got {', '.join(chosen) if chosen else 'none'})"
        )
    if bind != "127.0.0.1" and not serve_web:
        raise UserInputError("--bind only applies to --serve-web")
    bind = _check_bind(bind)
    if save is not None and save.suffix != ".rrd":
        raise UserInputError(f"--save {save}: the file name must end in .rrd, e.g. {save.stem}.rrd")

    from groundstation.flightlog.reader import read_flight_log

    t0 = time.perf_counter()
    log = read_flight_log(log_path, allow_damaged=True)
    if not log.complete:
        typer.secho(
            f"warning: {log_path} is damaged or cut off ({log.damage}); replaying its intact part",
            fg=typer.colors.YELLOW,
            err=True,
        )
    # several vehicles: each one's steps, all in one scene
    vehicles = {v: read_flight_log(log_path, allow_damaged=True, vehicle=v) for v in log.vehicles}
    _send(log, save, spawn, bind, grpc_port, web_port, serve_seconds, t0, vehicles)
    if not log.complete:
        typer.secho(
            f"{log_path} was damaged: only its intact part was replayed (exit 1); "
            f"`groundstation logs recover {log_path}` rewrites it into a complete file",
            fg=typer.colors.YELLOW,
            err=True,
        )
        raise typer.Exit(1)


def _send(
    log: FlightLog,
    save: Path | None,
    spawn: bool,
    bind: str,
    grpc_port: int,
    web_port: int,
    serve_seconds: float | None,
    t0: float,
    vehicles: dict[str, FlightLog] | None = None,
) -> None:
    from groundstation import replay as rp

    rec = rp.new_recording(log)
    bp = rp.blueprint(log, vehicles)
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        rec.save(save, default_blueprint=bp)
        stats = rp.send_log(log, rec, vehicles)
        rec.flush()
        rec.disconnect()
        typer.echo(
            f"{save}: {stats.steps} steps, {stats.events} events, {len(stats.rows)} entities "
            f"in {time.perf_counter() - t0:.3f} s"
        )
        return
    if spawn:
        rec.spawn(default_blueprint=bp)
        stats = rp.send_log(log, rec, vehicles)
        rec.flush()
        typer.echo(f"sent {stats.steps} steps to the Rerun viewer")
        return

    for option, port in (("--grpc-port", grpc_port), ("--web-port", web_port)):
        _check_port_free(port, option, bind)
    # The SDK's in-process servers (RecordingStream.serve_grpc, rerun.serve_web_viewer) take
    # no bind address and listen on every interface; the viewer executable that ships with
    # the SDK takes one (--bind). So the recording goes to a temporary .rrd that it serves.
    with tempfile.TemporaryDirectory(prefix="gs-replay-") as tmp:
        rrd = Path(tmp) / "replay.rrd"
        rec.save(rrd, default_blueprint=bp)
        stats = rp.send_log(log, rec, vehicles)
        rec.flush()
        rec.disconnect()
        cmd = [
            _rerun_executable(),
            "--serve-web",
            "--bind",
            bind,
            "--port",
            str(grpc_port),
            "--web-viewer-port",
            str(web_port),
            str(rrd),
        ]
        # its own session: a Ctrl-C reaches this process, which then stops the server
        server = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
        )
        try:
            _wait_listening(server, bind, (grpc_port, web_port))
            host = _connect_host(bind)
            page = "localhost" if _loopback(host.strip("[]")) else host
            uri = f"rerun+http://{host}:{grpc_port}/proxy"
            url = f"http://{page}:{web_port}/?url={quote(uri, safe=':/')}"
            where = "this machine only" if _loopback(bind) else f"the network ({bind})"
            typer.echo(
                f"serving {stats.steps} steps: open {url}  (listening on {where}; Ctrl-C to stop)",
                color=False,
            )
            deadline = None if serve_seconds is None else time.monotonic() + serve_seconds
            while deadline is None or time.monotonic() < deadline:
                if server.poll() is not None:
                    raise FlightError(f"the Rerun web server stopped: {_stderr_tail(server)}")
                time.sleep(0.2)
        except KeyboardInterrupt:
            typer.echo("stopped")
        finally:
            _stop(server)


def _rerun_executable() -> str:
    """The ``rerun`` viewer executable of the installed SDK (next to this Python first)."""
    here = Path(sys.executable).with_name("rerun")
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if found is None:
        raise FlightError(
            "the rerun executable (installed with rerun-sdk) is not on PATH; "
            "reinstall with pip install -e ."
        )
    return found


def _connect_host(bind: str) -> str:
    """Where a browser on this machine reaches servers bound to ``bind`` (URL form)."""
    if bind == "0.0.0.0":
        return "127.0.0.1"
    if bind == "::":
        return "[::1]"
    return f"[{bind}]" if ":" in bind else bind


def _loopback(bind: str) -> bool:
    return ipaddress.ip_address(bind).is_loopback


def _check_bind(bind: str) -> str:
    """An IP address to listen on (exit 2 for anything else)."""
    try:
        return str(ipaddress.ip_address(bind))
    except ValueError:
        raise UserInputError(
            f"--bind {bind!r} is not an IP address; use 127.0.0.1 (this machine only, the "
            "default), 0.0.0.0 (all IPv4 interfaces) or :: (all interfaces)"
        ) from None


def _stderr_tail(proc: subprocess.Popen) -> str:
    err = proc.stderr.read().decode(errors="replace") if proc.stderr is not None else ""
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit code {proc.returncode}"


def _wait_listening(proc: subprocess.Popen, bind: str, ports: tuple[int, ...]) -> None:
    """Wait (at most STARTUP_S) until ``proc`` accepts connections on every port."""
    host = _connect_host(bind).strip("[]")
    end = time.monotonic() + STARTUP_S
    pending = list(ports)
    while pending:
        if proc.poll() is not None:
            raise FlightError(f"the Rerun web server did not start: {_stderr_tail(proc)}")
        if time.monotonic() > end:
            raise FlightError(f"the Rerun web server did not listen within {STARTUP_S:g} s")
        try:
            with socket.create_connection((host, pending[0]), timeout=0.5):
                pending.pop(0)
        except OSError:
            time.sleep(0.1)


def _stop(proc: subprocess.Popen) -> None:
    """Stop the server's whole session: the ``rerun`` launcher runs the viewer as a child."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=10)
            # the launcher is gone; its child may still be exiting: wait for the group
            end = time.monotonic() + 10
            while time.monotonic() < end:
                os.killpg(proc.pid, 0)
                time.sleep(0.05)
        except subprocess.TimeoutExpired:
            continue
        except ProcessLookupError:
            break


def _check_port_free(port: int, option: str, bind: str = "127.0.0.1") -> None:
    """Fail with exit 2 (not a traceback from the Rerun server) if ``port`` is taken."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((bind, port))
        except OSError as exc:
            raise UserInputError(
                f"port {port} is not free ({exc.strerror}); choose another with {option} PORT"
            ) from None
