"""Starting and shutting down a set of persistent worker processes joined by pipes."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextmanager
def single_thread_env() -> Iterator[None]:
    """Set :data:`SINGLE_THREAD_ENV` while the block runs, then restore the environment.

    Processes spawned inside the block inherit one BLAS/OpenMP thread each (one core per
    worker); this process's own libraries, already loaded, keep their thread counts.
    """
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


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
