"""Shutting down a set of persistent worker processes joined by pipes."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess


def stop_workers(
    conns: Sequence[Connection],
    procs: Sequence[BaseProcess],
    send_stop: Callable[[Connection], None],
) -> None:
    """Ask every worker to stop (``send_stop`` on its pipe), wait 5 s, then terminate.

    A pipe already closed by a dead worker is skipped; every pipe is closed at the end.
    """
    for conn in conns:
        try:
            send_stop(conn)
        except (OSError, ValueError):
            pass
    for proc in procs:
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=1.0)
    for conn in conns:
        conn.close()
