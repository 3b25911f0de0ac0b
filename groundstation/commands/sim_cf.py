"""``groundstation sim-cf``: serve simulated Crazyflies over UDP for cflib's ``udp://`` driver."""

from __future__ import annotations

import logging
import threading

import typer

from groundstation.commands.common import handle_errors

logger = logging.getLogger(__name__)

MAX_VEHICLES = 16
SPACING_M = 0.5  # vehicles boot on a line along x, this far apart


def threading_is_main() -> bool:
    return threading.current_thread() is threading.main_thread()


@handle_errors
def sim_cf_command(
    port: int = typer.Option(19850, "--port", help="UDP port (cflib scans 19850-19859)."),
    count: int = typer.Option(
        1,
        "--count",
        help=f"Number of vehicles (1-{MAX_VEHICLES}): one port each, consecutive from --port; "
        f"vehicle k boots at x = {SPACING_M} k m (see --columns).",
    ),
    columns: int = typer.Option(
        0,
        "--columns",
        help=f"Boot the vehicles on a grid this many wide: vehicle k at x = {SPACING_M} "
        f"(k mod C), y = {SPACING_M} (k div C) m; 0 (default): one line along x.",
    ),
    lockstep: bool = typer.Option(
        False,
        "--lockstep",
        help="Advance simulated time by 10 ms per setpoint received instead of in real time "
        "(while no setpoint stream has control, e.g. a flight by high-level commands only, "
        "it follows the wall clock).",
    ),
    bind: str = typer.Option(
        "127.0.0.1",
        "--bind",
        metavar="ADDR",
        help="IPv4 address to listen on: 127.0.0.1 (default) reaches only this machine; "
        "0.0.0.0 opens the simulated vehicles to the network, with no authentication "
        "(any host that sends can fly them).",
    ),
    allow_clients: bool = typer.Option(
        False,
        "--allow-clients",
        help="Serve every client that sends (answers go to the last one); by default the "
        "first client owns a vehicle until it is silent for 1 s and others are refused.",
    ),
    faults: str = typer.Option(
        "",
        "--faults",
        help="Fault injection as a mock:// query, e.g. 'loss=0.05&latency_ms=20&vbat=3.9'.",
    ),
) -> None:
    """Serve simulated Crazyflies over UDP: connect with cflib to udp://HOST:PORT."""
    from groundstation.commands.replay import _check_bind, _loopback
    from groundstation.core.errors import UserInputError
    from groundstation.drivers.mock.faults import parse_mock_uri
    from groundstation.drivers.mock.udp_server import UdpCrazyflieServer

    bind = _check_bind(bind)
    if ":" in bind:
        raise UserInputError(
            f"--bind {bind}: sim-cf serves IPv4 (cflib's udp:// driver); use 127.0.0.1 (this "
            "machine only, the default), 0.0.0.0 (all IPv4 interfaces) or one of its addresses"
        )
    if not 1 <= count <= MAX_VEHICLES:
        raise UserInputError(f"--count {count} is out of range; give 1..{MAX_VEHICLES}")
    if not 0 <= columns <= MAX_VEHICLES:
        raise UserInputError(f"--columns {columns} is out of range; give 0..{MAX_VEHICLES}")
    wide = columns or count
    if not 1 <= port <= 65536 - count:
        raise UserInputError(
            f"--port {port} is not a UDP port for {count} vehicle(s); give 1..{65536 - count}, "
            "e.g. 19850"
        )
    try:
        parsed = parse_mock_uri("mock://0" + (f"?{faults.lstrip('?')}" if faults else ""))
    except UserInputError as exc:
        raise UserInputError(f"--faults: {exc}") from None
    servers: list[UdpCrazyflieServer] = []
    try:
        for k in range(count):
            servers.append(
                UdpCrazyflieServer(
                    port + k,
                    host=bind,
                    lockstep=lockstep,
                    faults=parsed.faults,
                    allow_clients=allow_clients,
                    position=(SPACING_M * (k % wide), SPACING_M * (k // wide)),
                )
            )
    except UserInputError:
        for s in servers:
            s.close()
        raise
    import signal

    stop = threading.Event()

    def _stop(*_: object) -> None:
        stop.set()
        for s in servers:
            s.stop()

    if threading_is_main():
        # SIGTERM (e.g. from a process manager) stops as cleanly as Ctrl-C
        signal.signal(signal.SIGTERM, _stop)
    mode = "lock-step (10 ms per setpoint)" if servers[0].lockstep else "real time"
    for s in servers:
        typer.echo(f"simulated Crazyflie on {s.uri} ({mode}); Ctrl-C to stop", err=True)
    if not _loopback(bind):
        typer.echo(
            f"warning: listening on the network ({bind}), no authentication: any host that "
            "sends can fly these vehicles",
            err=True,
        )
    threads = [
        threading.Thread(target=s.serve_forever, name=f"sim-cf-{s.port}", daemon=True)
        for s in servers
    ]
    for th in threads:
        th.start()
    try:
        while not stop.wait(0.5):
            if not any(th.is_alive() for th in threads):
                break
    except KeyboardInterrupt:
        pass
    finally:
        _stop()
        for th in threads:
            th.join(timeout=3.0)
        for s in servers:
            s.close()
    for s in servers:
        typer.echo(
            f"sim-cf stopped: {s.uri} after {s.sim.t:.1f} s simulated, {s.sim.packets_in} "
            f"packets in, {s.sim.packets_out} out, {s.refused_datagrams} refused",
            err=True,
        )
