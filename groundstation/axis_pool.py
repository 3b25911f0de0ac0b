"""The axis controllers of one vehicle, bound to a reference buffer: serial or a process pool.

Both implementations answer ``step(states, k)``: for each axis ``a`` with
state ``x_a = states[i]`` they return ``κ_a(x_a, R_k^a)`` where
``R_k^a = buffer[a][k : k + N_a]`` is the preview window (row 0 = x̄_k).

- ``SerialAxes`` steps the controllers one after the other in this process.
- ``LatencyCompensated`` wraps either: with a known input delay of ``d`` ticks it steps
  the controllers on the state predicted ``d`` ticks ahead from the inputs in flight
  (groundstation.control.latency) and on the reference row ``k + d``.
- ``AxisPool`` (``--parallel``) keeps one persistent worker process per
  axis. Each worker designs its own controller from ``(kind, axis,
  options)`` (the design cache makes this cheap after the first run) and
  receives a copy of its axis' reference buffer once, at start; per tick
  only ``(k, p, v)`` (24 bytes) goes out over a pipe and
  ``(u, status, c, branch, solve time)`` (26 bytes) comes back, so the
  overhead is two small pipe messages per axis and a process wake-up.
  ``ControlOutput.qp`` (the QP diagnostics) is not carried back.

Alternatives: an axis may be given other designs of the same controller (other
``ControllerOptions``, e.g. the z input boxes of every thrust calibration the flight may
find, groundstation.control.authority), designed with the primary one before the flight;
``select(axis, i)`` makes design ``i`` (0 = the primary) the one stepped, from the next
step on, without designing anything.

Workers use the ``spawn`` start method: the parent may run threads (the live
progress display), which ``fork`` does not tolerate. (So a script that
starts a pool needs the usual ``if __name__ == "__main__":`` guard.) Each
worker is started with one BLAS/OpenMP thread: three workers each spinning
up a multi-threaded BLAS on a 2-core machine would fight over the cores.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing as mp
import struct
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from groundstation.control.controller import (
    AxisController,
    ControllerKind,
    ControllerOptions,
    ControlOutput,
    ControlStatus,
    EicBranch,
)
from groundstation.control.latency import DelayPredictor, delay_ticks
from groundstation.control.model import TS, Axis, axis_model
from groundstation.core.errors import DesignError
from groundstation.workers import single_thread_env, stop_workers

logger = logging.getLogger(__name__)

ControllerFactory = Callable[[ControllerKind, Axis, ControllerOptions], AxisController]

_REQUEST = struct.Struct("<qdd")  # k, p, v
_REPLY = struct.Struct("<dBdBd")  # u, status index, c, branch index, solve_time_s
_STATUSES = tuple(ControlStatus)
_BRANCHES = tuple(EicBranch)
_STOP = b"q"
_RESET = b"r"
_SELECT = struct.Struct("<cq")  # b"s", index of the design to step


def default_factory() -> ControllerFactory:
    """``groundstation.control.factory.make_axis_controller`` (imported on use)."""
    mod = importlib.import_module("groundstation.control.factory")
    return mod.make_axis_controller  # type: ignore[no-any-return]


class AxisSet(Protocol):
    """Axis controllers bound to a reference buffer."""

    axes: tuple[Axis, ...]
    horizons: tuple[int, ...]  # rows of the window each controller needs

    def step(self, states: NDArray[np.float64], k: int) -> tuple[ControlOutput, ...]:
        """states: (n_axes, 2) [m, m/s] axis states; k: index of the current reference sample."""
        ...

    def reset(self) -> None: ...

    def close(self) -> None: ...


def _check_buffers(
    axes: Sequence[Axis], references: Mapping[Axis, NDArray[np.float64]], horizons: Sequence[int]
) -> None:
    for axis, rows in zip(axes, horizons, strict=True):
        buf = references[axis]
        if buf.ndim != 2 or buf.shape[1] != 2:
            raise ValueError(f"reference buffer of axis {axis.value} must be (M, 2)")
        if rows > buf.shape[0]:
            raise ValueError(
                f"controller of axis {axis.value} needs {rows} window rows, buffer has "
                f"{buf.shape[0]}; sample the trajectory with horizon >= {rows}"
            )


class SerialAxes:
    """The controllers stepped in this process, one after the other."""

    def __init__(
        self,
        controllers: Sequence[AxisController],
        axes: Sequence[Axis],
        references: Mapping[Axis, NDArray[np.float64]],
        *,
        alternatives: Mapping[Axis, Sequence[tuple[ControllerOptions, AxisController]]]
        | None = None,
        options: ControllerOptions | None = None,
    ) -> None:
        self.axes = tuple(Axis(a) for a in axes)
        self._controllers = list(controllers)
        self.horizons = tuple(int(c.window_rows) for c in self._controllers)
        _check_buffers(self.axes, references, self.horizons)
        self._references = references
        primary = options if options is not None else ControllerOptions()
        self._choices: dict[Axis, list[tuple[ControllerOptions, AxisController]]] = {
            a: [(primary, c)] for a, c in zip(self.axes, self._controllers, strict=True)
        }
        for a, alts in (alternatives or {}).items():
            i = self.axes.index(Axis(a))
            for _, c in alts:
                if int(c.window_rows) != self.horizons[i]:
                    raise DesignError(f"an alternative design of axis {a} reads other rows")
            self._choices[Axis(a)].extend(alts)
        self._bind()

    def _bind(self) -> None:
        self._plan = tuple(
            (i, c, self._references[a], n)
            for i, (c, a, n) in enumerate(
                zip(self._controllers, self.axes, self.horizons, strict=True)
            )
        )

    def choices(self, axis: Axis) -> tuple[ControllerOptions, ...]:
        """The designs ``select`` can choose for ``axis``: (primary, *alternatives)."""
        return tuple(o for o, _ in self._choices[Axis(axis)])

    def select(self, axis: Axis, index: int) -> None:
        """Step design ``index`` of ``choices(axis)`` for ``axis`` from the next step on."""
        a = Axis(axis)
        self._controllers[self.axes.index(a)] = self._choices[a][index][1]
        self._bind()

    @classmethod
    def build(
        cls,
        kind: ControllerKind,
        axes: Sequence[Axis],
        options: ControllerOptions,
        references: Mapping[Axis, NDArray[np.float64]],
        *,
        factory: ControllerFactory | None = None,
        alternatives: Mapping[Axis, Sequence[ControllerOptions]] | None = None,
    ) -> SerialAxes:
        make = factory or default_factory()
        k = ControllerKind(kind)
        ctrls = [make(k, Axis(a), options) for a in axes]
        alts = {
            Axis(a): [(o, make(k, Axis(a), o)) for o in opts]
            for a, opts in (alternatives or {}).items()
        }
        return cls(ctrls, axes, references, alternatives=alts, options=options)

    def step(self, states: NDArray[np.float64], k: int) -> tuple[ControlOutput, ...]:
        return tuple(c.step(states[i], b[k : k + n]) for i, c, b, n in self._plan)

    def reset(self) -> None:
        for c in self._controllers:
            c.reset()

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> SerialAxes:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _worker(
    conn: Any,
    kind: ControllerKind,
    axis: Axis,
    options: ControllerOptions,
    reference: NDArray[np.float64],
    factory: ControllerFactory | None,
    alternatives: Sequence[ControllerOptions] = (),
) -> None:
    """Worker process: design the controller (and its alternatives), then answer step and
    select requests until told to stop."""
    try:
        make = factory or default_factory()
        designs = [make(kind, axis, o) for o in (options, *alternatives)]
        ctrl = designs[0]
        rows = int(ctrl.window_rows)
        if rows > reference.shape[0] or any(int(d.window_rows) != rows for d in designs):
            raise ValueError(
                f"axis {axis.value} needs {rows} rows, buffer has {reference.shape[0]}"
            )
        conn.send(("ready", rows))
    except Exception as exc:  # reported to the parent, which raises
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    buf = np.ascontiguousarray(reference)
    x = np.zeros(2)
    unpack, pack = _REQUEST.unpack, _REPLY.pack
    st_index = {s: i for i, s in enumerate(_STATUSES)}
    br_index = {b: i for i, b in enumerate(_BRANCHES)}
    recv, send = conn.recv_bytes, conn.send_bytes
    while True:
        try:
            msg = recv()
        except EOFError:
            return
        if len(msg) != _REQUEST.size:
            if msg == _RESET:
                ctrl.reset()
                continue
            if len(msg) == _SELECT.size and msg[:1] == b"s":
                ctrl = designs[_SELECT.unpack(msg)[1]]
                continue
            return
        k, x[0], x[1] = unpack(msg)
        out = ctrl.step(x, buf[k : k + rows])
        send(pack(out.u, st_index[out.status], out.c, br_index[out.branch], out.solve_time_s))


class AxisPool:
    """One persistent worker process per axis, each holding its own designed controller."""

    def __init__(
        self,
        kind: ControllerKind,
        axes: Sequence[Axis],
        options: ControllerOptions,
        references: Mapping[Axis, NDArray[np.float64]],
        *,
        factory: ControllerFactory | None = None,
        start_timeout_s: float = 600.0,
        alternatives: Mapping[Axis, Sequence[ControllerOptions]] | None = None,
    ) -> None:
        self.axes = tuple(Axis(a) for a in axes)
        alts = {Axis(a): tuple(o) for a, o in (alternatives or {}).items()}
        self._choices = {a: (options, *alts.get(a, ())) for a in self.axes}
        ctx = mp.get_context("spawn")
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        try:
            with single_thread_env():  # inherited by the spawned workers only
                for axis in self.axes:
                    parent, child = ctx.Pipe(duplex=True)
                    proc = ctx.Process(
                        target=_worker,
                        args=(
                            child,
                            ControllerKind(kind),
                            axis,
                            options,
                            np.asarray(references[axis]),
                            factory,
                            alts.get(axis, ()),
                        ),
                        name=f"axis-{axis.value}",
                        daemon=True,
                    )
                    proc.start()
                    child.close()
                    self._conns.append(parent)
                    self._procs.append(proc)
            horizons = []
            deadline = time.monotonic() + start_timeout_s
            for axis, conn in zip(self.axes, self._conns, strict=True):
                if not conn.poll(max(0.0, deadline - time.monotonic())):
                    raise DesignError(f"axis {axis.value} worker did not start in time")
                try:
                    tag, value = conn.recv()
                except EOFError:
                    tag, value = "error", "the worker process exited while starting"
                if tag != "ready":
                    raise DesignError(f"axis {axis.value} worker failed: {value}")
                horizons.append(int(value))
            self.horizons = tuple(horizons)
        except BaseException:
            self.close()
            raise

    def step(self, states: NDArray[np.float64], k: int) -> tuple[ControlOutput, ...]:
        pack = _REQUEST.pack
        for i, conn in enumerate(self._conns):
            conn.send_bytes(pack(k, float(states[i, 0]), float(states[i, 1])))
        outs = []
        for conn in self._conns:
            u, si, c, bi, ts = _REPLY.unpack(conn.recv_bytes())
            outs.append(
                ControlOutput(u=u, status=_STATUSES[si], c=c, branch=_BRANCHES[bi], solve_time_s=ts)
            )
        return tuple(outs)

    def reset(self) -> None:
        for conn in self._conns:
            conn.send_bytes(_RESET)

    def choices(self, axis: Axis) -> tuple[ControllerOptions, ...]:
        return self._choices[Axis(axis)]

    def select(self, axis: Axis, index: int) -> None:
        if not 0 <= index < len(self._choices[Axis(axis)]):
            raise IndexError(f"axis {Axis(axis).value} has no design {index}")
        self._conns[self.axes.index(Axis(axis))].send_bytes(_SELECT.pack(b"s", index))

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        stop_workers(self._conns, self._procs, lambda conn: conn.send_bytes(_STOP))
        self._conns, self._procs = [], []

    def __enter__(self) -> AxisPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LatencyCompensated:
    """An axis set stepped on ``(x̂_{k+d}, R_{k+d})``: the state each new input will meet
    after the delay of ``d`` ticks, predicted with the axis model from the inputs in flight.

    The reference row ``k + d`` is clamped to the last row with a full window.
    """

    def __init__(
        self,
        inner: SerialAxes | AxisPool,
        references: Mapping[Axis, NDArray[np.float64]],
        latency_s: float,
        *,
        Ts: float = TS,
    ) -> None:
        self._inner = inner
        self.axes = inner.axes
        self.horizons = inner.horizons
        self.latency_s = float(latency_s)
        self.d = delay_ticks(latency_s, Ts)
        self._predictors = tuple(
            DelayPredictor(m.A, m.B, self.d) for m in (axis_model(a, Ts) for a in self.axes)
        )
        self._last_row = min(
            references[a].shape[0] - n for a, n in zip(self.axes, self.horizons, strict=True)
        )
        self._pred = np.zeros((len(self.axes), 2))

    def step(self, states: NDArray[np.float64], k: int) -> tuple[ControlOutput, ...]:
        for i, pr in enumerate(self._predictors):
            self._pred[i] = pr.predict(states[i])
        outs = self._inner.step(self._pred, min(k + self.d, self._last_row))
        for pr, o in zip(self._predictors, outs, strict=True):
            pr.record(o.u)
        return outs

    def reset(self) -> None:
        self._inner.reset()
        for pr in self._predictors:
            pr.reset()

    def close(self) -> None:
        self._inner.close()

    def choices(self, axis: Axis) -> tuple[ControllerOptions, ...]:
        return self._inner.choices(axis)

    def select(self, axis: Axis, index: int) -> None:
        self._inner.select(axis, index)

    def __enter__(self) -> LatencyCompensated:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_axis_set(
    kind: ControllerKind | str,
    axes: Sequence[Axis],
    options: ControllerOptions,
    references: Mapping[Axis, NDArray[np.float64]],
    *,
    parallel: bool = False,
    factory: ControllerFactory | None = None,
    latency_s: float = 0.0,
    alternatives: Mapping[Axis, Sequence[ControllerOptions]] | None = None,
) -> SerialAxes | AxisPool | LatencyCompensated:
    """Serial controllers, or the process pool when ``parallel``; compensating a known input
    delay of ``latency_s`` [s] when it is positive (``controller.options.latency_s``);
    ``alternatives``: other designs per axis for ``select`` (module docstring)."""
    k = ControllerKind(kind)
    inner: SerialAxes | AxisPool
    if parallel:
        inner = AxisPool(k, axes, options, references, factory=factory, alternatives=alternatives)
    else:
        inner = SerialAxes.build(
            k, axes, options, references, factory=factory, alternatives=alternatives
        )
    if latency_s > 0.0:
        try:
            return LatencyCompensated(inner, references, latency_s)
        except BaseException:
            inner.close()
            raise
    return inner
