"""The controllers of several vehicles in a persistent process pool, whole vehicles per worker.

``W = min(cores, N)`` worker processes (``spawn``, one BLAS thread each); vehicle ``i``
lives in worker ``i mod W``, which designs its axis controllers once
(:func:`groundstation.axis_pool.make_axis_set`, serial, with the latency compensation
of its mission) and keeps a copy of its nominal reference buffers. Per tick the loop
sends each worker one message with ``(i, states_i, row_i)`` for its vehicles that fly
their nominal plan this tick and gets one back with their :class:`ControlOutput`
tuples (or the text of the exception a vehicle's controllers raised), so a tick costs
one round trip per worker, not per axis or vehicle. The inputs are those of the same
controllers stepped serially (a test compares the two flights' logs).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.control.controller import ControllerKind, ControllerOptions, ControlOutput
from groundstation.control.model import Axis
from groundstation.workers import single_thread_env, stop_workers


@dataclass(frozen=True)
class VehicleControllers:
    """What a worker needs to build one vehicle's controllers."""

    index: int  # the vehicle's position in the mission
    kind: ControllerKind
    axes: tuple[Axis, ...]
    options: ControllerOptions
    buffers: Mapping[Axis, NDArray[np.float64]]  # axis → (K + N, 2) nominal reference rows
    latency_s: float = 0.0  # [s] input delay compensated


def _worker(conn: Any, specs: list[VehicleControllers]) -> None:
    """Design the vehicles, then answer ``[(i, states, row), …]`` with their outputs."""
    from groundstation.axis_pool import make_axis_set

    try:
        runners = {
            s.index: make_axis_set(
                s.kind, s.axes, s.options, dict(s.buffers), parallel=False, latency_s=s.latency_s
            )
            for s in specs
        }
        conn.send(("ready", None))
    except Exception as exc:  # reported to the parent, which refuses the flight
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    while True:
        try:
            request = conn.recv()
        except EOFError:
            return
        if request is None:
            break
        replies: list[tuple[int, tuple[ControlOutput, ...] | str]] = []
        for i, states, row in request:
            try:
                replies.append((i, runners[i].step(states, row)))
            except Exception as exc:  # noqa: BLE001 - that vehicle's controller failure
                replies.append((i, f"{type(exc).__name__}: {exc}"))
        conn.send(replies)
    for r in runners.values():
        close = getattr(r, "close", None)
        if close is not None:
            close()


def pool_workers(n_vehicles: int) -> int:
    """``min(cores, N)``: at most one worker per core, at least one vehicle per worker."""
    return max(1, min(os.cpu_count() or 1, n_vehicles))


class VehiclePool:
    """The persistent workers; :meth:`step` runs one tick's nominal controller steps."""

    def __init__(
        self,
        specs: Sequence[VehicleControllers],
        *,
        workers: int | None = None,
        start_timeout_s: float = 600.0,
    ) -> None:
        w = workers if workers is not None else pool_workers(len(specs))
        self.workers = w  # processes started
        self.worker_of = {s.index: j % w for j, s in enumerate(specs)}
        groups: list[list[VehicleControllers]] = [[] for _ in range(w)]
        for j, s in enumerate(specs):
            groups[j % w].append(s)
        ctx = mp.get_context("spawn")
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        with single_thread_env():  # inherited by the spawned workers only
            try:
                for g in groups:
                    parent, child = ctx.Pipe()
                    p = ctx.Process(target=_worker, args=(child, g), daemon=True)
                    p.start()
                    child.close()
                    self._conns.append(parent)
                    self._procs.append(p)
            except BaseException:
                self.close()
                raise
        try:
            deadline = time.monotonic() + start_timeout_s
            for conn in self._conns:
                if not conn.poll(max(0.0, deadline - time.monotonic())):
                    raise RuntimeError(
                        f"a vehicle pool worker did not start within {start_timeout_s:g} s"
                    )
                tag, text = conn.recv()
                if tag != "ready":
                    raise RuntimeError(f"a vehicle pool worker failed to design: {text}")
        except BaseException:
            self.close()
            raise

    def step(
        self, requests: Sequence[tuple[int, NDArray[np.float64], int]]
    ) -> dict[int, tuple[ControlOutput, ...] | str]:
        """``{i: outputs or error text}`` for ``[(i, states (n_axes, 2), buffer row), …]``."""
        batches: list[list[tuple[int, NDArray[np.float64], int]]] = [[] for _ in self._conns]
        for req in requests:
            batches[self.worker_of[req[0]]].append(req)
        busy = [j for j, b in enumerate(batches) if b]
        for j in busy:
            self._conns[j].send(batches[j])
        out: dict[int, tuple[ControlOutput, ...] | str] = {}
        for j in busy:
            out.update(self._conns[j].recv())
        return out

    def close(self) -> None:
        """Stop the workers (a second call does nothing)."""
        stop_workers(self._conns, self._procs, lambda c: c.send(None))
        self._conns, self._procs = [], []
