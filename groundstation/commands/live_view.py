"""``fly --view spawn|web|foxglove``: start the viewer side of a live view, and stop it.

- ``web``: the ``rerun`` executable of the SDK serves the web viewer over HTTP
  (``--web-port``) and a gRPC proxy (``--grpc-port``) on ``--bind``; the
  flight's recording connects to the proxy and the page reads from it.
- ``spawn``: the native Rerun viewer, its gRPC server on ``--bind`` and
  ``--grpc-port``.
- ``foxglove``: a Foxglove WebSocket server on ``--bind`` and
  ``--foxglove-port`` (Foxglove: "Open connection", ``ws://…``).

The SDK's in-process Rerun servers take no bind address (they listen on every
interface), so both Rerun views run the SDK's viewer executable, which does
(as ``replay --serve-web``).
"""

from __future__ import annotations

import logging
import socket
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any
from urllib.parse import quote

import numpy as np

from groundstation.commands.replay import (
    _connect_host,
    _loopback,
    _rerun_executable,
    _stop,
    _wait_listening,
)
from groundstation.core.errors import UserInputError
from groundstation.live.stream import LiveStream

logger = logging.getLogger(__name__)


RERUN_BATCH_S = 0.25
"""[s] batches to Rerun: every batch is a chunk per entity (about 40), and a viewer
ingests a few hundred chunks a second with ease, not thousands (the Foxglove stream goes
out every 50 ms, groundstation.live.stream.BATCH_S)."""


class View(str, Enum):
    SPAWN = "spawn"
    WEB = "web"
    FOXGLOVE = "foxglove"


@dataclass
class LiveView:
    """A started live view: the stream the flight writes to, and what to stop at the end."""

    stream: LiveStream
    text: str  # how to open it, for the terminal
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def close(self) -> Any:
        try:
            return self.stream.close()
        finally:
            for proc in self.processes:
                _stop(proc)


def check_ports(view: View, bind: str, ports: dict[str, int]) -> None:
    """Exit 2 before the flight when a port the view needs is taken."""
    needed = {
        View.WEB: ("--grpc-port", "--web-port"),
        View.SPAWN: ("--grpc-port",),
        View.FOXGLOVE: ("--foxglove-port",),
    }[view]
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    for option in needed:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            # as the servers do: a port in TIME_WAIT (a viewer that just left) is free
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((bind, ports[option]))
            except OSError as exc:
                raise UserInputError(
                    f"port {ports[option]} is not free ({exc.strerror}); choose another with "
                    f"{option} PORT"
                ) from None


def start_live_view(
    view: View,
    *,
    bind: str,
    ports: dict[str, int],
    recording_id: str,
    axes: list[str],
    document: str,
    reference_path: np.ndarray | None,
    fence: tuple[np.ndarray, np.ndarray] | None,
    start_time_ns: int,
    name: str,
    vehicles: Mapping[str, np.ndarray | None] | None = None,
) -> LiveView:
    """Start the viewer side of ``view`` and the stream into it; ``vehicles``: several
    vehicles' names and reference paths (their topics and entities; ``reference_path``
    unused)."""
    host = _connect_host(bind)
    where_net = (
        "this machine only" if _loopback(bind) else f"the network ({bind}), no authentication"
    )
    if view is View.FOXGLOVE:
        from groundstation.live.foxglove_view import FoxgloveLive

        sink = FoxgloveLive(
            host=bind,
            port=ports["--foxglove-port"],
            start_time_ns=start_time_ns,
            name=name,
            vehicles=tuple(vehicles or ()),
        )
        where = f"ws://{host}:{sink.port}"
        text = f"(Foxglove: Open connection → Foxglove WebSocket; {where_net})"
        return LiveView(LiveStream(sink, view=view.value, where=where), text)

    from groundstation.live.rerun_view import RerunLive

    grpc = ports["--grpc-port"]
    if view is View.WEB:
        web = ports["--web-port"]
        cmd = [_rerun_executable(), "--serve-web", "--bind", bind, "--port", str(grpc)]
        cmd += ["--web-viewer-port", str(web)]
        listen = (grpc, web)
    else:
        cmd = [_rerun_executable(), "--bind", bind, "--port", str(grpc)]
        listen = (grpc,)
    # its own session: a Ctrl-C for the flight does not reach the viewer; we stop it at the end
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        _wait_listening(proc, bind, listen)
        url = f"rerun+http://{host}:{grpc}/proxy"
        sink = RerunLive.connect(
            url,
            recording_id=recording_id,
            axes=axes,
            document=document,
            reference_path=reference_path,
            fence=fence,
            vehicles=vehicles,
        )
    except BaseException:
        _stop(proc)
        raise
    if view is View.WEB:
        page = "localhost" if _loopback(host.strip("[]")) else host
        where = f"http://{page}:{ports['--web-port']}/?url={quote(url, safe=':/')}"
        text = f"(open it in a browser; {where_net})"
    else:
        where = url
        text = f"(the native Rerun viewer reads it; {where_net})"
    stream = LiveStream(sink, view=view.value, where=where, batch_s=RERUN_BATCH_S)
    return LiveView(stream, text, [proc])
