"""``bench swarm``: the tick's controller compute for N vehicles, serial and in a process pool.

For each controller kind and vehicle count ``N``, the time to step the three axis controllers
of every vehicle once (one 100 Hz tick: ``u_a = κ_a(x_a, R_k^a)`` for every vehicle and
axis), over ``ticks`` ticks after ``WARMUP`` untimed ones:

- serial: all vehicles' controllers one after the other in this process;
- pool: a persistent process pool of ``W = min(cores, N)`` workers, each holding whole
  vehicles (vehicle ``i`` on worker ``i mod W``, its three designed controllers and its
  reference buffers); per tick the parent sends each worker ``k`` and its vehicles' states
  and waits for all their inputs.

Each vehicle flies the lab lemniscate shifted in time by ``i · SHIFT_S`` (the references
differ, so the controllers work on different states), in closed loop on the axis model
``x_{k+1} = A x_k + B u_k`` from a 0.1 m offset (propagated outside the timed part). The
pool's run repeats the serial run's closed loop from the same start; ``matches_serial``
says whether every input of every tick was bit-equal to the serial one. One set of
vehicles (and one pool) per kind serves every ``N``: the first ``N`` vehicles, reset
before each run. Ticks run back to back, or ``paced`` one per 10 ms period as in the flight
loop (the caches then cool between ticks as they do in flight). Timing only: nothing here
asserts a time.
"""

from __future__ import annotations

import copy
import multiprocessing as mp
import os
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.control.controller import AxisController, ControllerKind, ControllerOptions
from groundstation.control.model import TS, Axis, axis_model
from groundstation.trajectory import ReferenceBuffer, lab_mission
from groundstation.workers import single_thread_env, stop_workers

AXES = (Axis.X, Axis.Y, Axis.Z)
SHIFT_S = 2.6
"""[s] time shift between consecutive vehicles' lemniscates."""
WARMUP = 20
"""Ticks stepped before the timed ones (first-call allocations, caches)."""
DURATION_S = 30.0
"""[s] of reference per vehicle (ticks beyond it hold the last sample)."""
TICK_MS = TS * 1e3
"""[ms] the control period, the budget of a tick."""
TARGET_MS = 2.0
"""[ms] the compute a swarm tick should stay within (of the 10 ms tick)."""
KINDS: tuple[ControllerKind, ...] = (
    ControllerKind.LQR,
    ControllerKind.IC,
    ControllerKind.EIC,
    ControllerKind.MPC,
    ControllerKind.MPCMB,
)
_RESET = -1  # tick index of the message that resets a worker's vehicles


@dataclass(frozen=True)
class SwarmRow:
    """The tick's compute for ``vehicles`` vehicles of one controller kind in one mode."""

    vehicles: int
    kind: str
    mode: str  # "serial" or "pool"
    workers: int  # processes stepping controllers (1 for serial: this one)
    ticks: int  # timed ticks
    median_ms: float  # [ms] per tick, all vehicles
    p99_ms: float  # [ms]
    max_ms: float  # [ms]
    matches_serial: bool  # pool: every input bit-equal to the serial run's (serial: True)
    mismatch: str | None = None  # pool: where the inputs first differed, and by how much


@dataclass(frozen=True)
class SwarmBench:
    """All rows of one run and the machine it ran on."""

    rows: tuple[SwarmRow, ...]
    cores: int
    load_start: float  # 1-min load average before the first row
    load_end: float  # ... and after the last
    ticks: int
    paced: bool = False  # ticks 10 ms apart (else back to back)

    def largest(self, kind: str, mode: str, budget_ms: float) -> int:
        """The largest N measured whose p99 is within ``budget_ms`` (0: none)."""
        ok = [
            r.vehicles
            for r in self.rows
            if r.kind == kind and r.mode == mode and r.p99_ms <= budget_ms
        ]
        return max(ok, default=0)


_DESIGNS: dict[tuple[ControllerKind, Axis, ControllerOptions], AxisController] = {}


def _controller(kind: ControllerKind, axis: Axis, options: ControllerOptions) -> AxisController:
    """A controller of its own (state reset), copied from this process's one design per
    (kind, axis, options) when it can be copied: every vehicle flies the same design (an MPC
    design takes seconds); one holding a solver that cannot be copied (MPCMB's daqp model)
    is designed anew."""
    from groundstation.control.factory import make_axis_controller

    key = (kind, axis, options)
    if key not in _DESIGNS:
        _DESIGNS[key] = make_axis_controller(kind, axis, options)
        return _DESIGNS[key]
    try:
        c = copy.deepcopy(_DESIGNS[key])
    except TypeError:
        return make_axis_controller(kind, axis, options)
    c.reset()
    return c


class _Vehicle:
    """One vehicle's three axis controllers, reference buffers and axis-model state."""

    def __init__(self, index: int, kind: ControllerKind, options: ControllerOptions) -> None:
        self.controllers = [_controller(kind, a, options) for a in AXES]
        self.rows = [int(c.window_rows) for c in self.controllers]
        traj = lab_mission(duration=DURATION_S)
        traj = replace(traj, phase=traj.phase + traj.angular_rate * SHIFT_S * index)
        buf = ReferenceBuffer.from_trajectory(traj, Ts=TS, horizon=max(self.rows))
        self.buffers = [buf.states[a] for a in AXES]
        self.last = min(b.shape[0] - n for b, n in zip(self.buffers, self.rows, strict=True))
        self.start = np.array([b[0] for b in self.buffers]) + np.array([0.1, 0.0])
        self.state = self.start.copy()
        self.models = [axis_model(a) for a in AXES]

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()
        self.state[:] = self.start

    def step(self, states: NDArray[np.float64], k: int) -> NDArray[np.float64]:
        """(3,) inputs for the (3, 2) axis states at tick k."""
        k = min(k, self.last)
        return np.array(
            [
                c.step(states[i], b[k : k + n]).u
                for i, (c, b, n) in enumerate(
                    zip(self.controllers, self.buffers, self.rows, strict=True)
                )
            ]
        )

    def propagate(self, u: NDArray[np.float64]) -> None:
        for i, m in enumerate(self.models):
            self.state[i] = m.A @ self.state[i] + m.B[:, 0] * u[i]


def _worker(
    conn: Any, indices: list[int], kind: ControllerKind, options: ControllerOptions
) -> None:
    """Pool worker: design its vehicles, then answer each (k, active count, states) with
    the inputs of its first ``active`` vehicles; k = _RESET resets them."""
    try:
        vehicles = [_Vehicle(i, kind, options) for i in indices]
        conn.send("ready")
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(f"error: {type(exc).__name__}: {exc}")
        return
    out = np.empty((len(vehicles), 3))
    while True:
        try:
            msg = conn.recv_bytes()
        except EOFError:
            return
        if not msg:
            return
        k, active = (int(v) for v in np.frombuffer(msg, dtype=np.int64, count=2))
        if k == _RESET:
            for v in vehicles:
                v.reset()
            conn.send_bytes(b"")
            continue
        states = np.frombuffer(msg, dtype=np.float64, offset=16).reshape(active, 3, 2)
        for j in range(active):
            out[j] = vehicles[j].step(states[j], k)
        conn.send_bytes(out[:active].tobytes())


class VehiclePool:
    """``W`` persistent worker processes, each stepping whole vehicles (``i mod W``)."""

    def __init__(
        self, n: int, workers: int, kind: ControllerKind, options: ControllerOptions
    ) -> None:
        if not 1 <= workers <= n:
            raise ValueError(f"a pool of {n} vehicles needs 1 to {n} workers, got {workers}")
        ctx = mp.get_context("spawn")
        self.n = n
        self.groups = [list(range(w, n, workers)) for w in range(workers)]
        self.conns: list[Any] = []
        self.procs: list[Any] = []
        with single_thread_env():  # one core per worker: no BLAS threads
            try:
                for g in self.groups:
                    parent, child = ctx.Pipe()
                    p = ctx.Process(target=_worker, args=(child, g, kind, options), daemon=True)
                    p.start()
                    child.close()
                    self.conns.append(parent)
                    self.procs.append(p)
                for c in self.conns:
                    if not c.poll(900.0):
                        raise RuntimeError("a pool worker did not start within 900 s")
                    tag = c.recv()
                    if tag != "ready":
                        raise RuntimeError(f"a pool worker failed to design its vehicles: {tag}")
            except BaseException:
                self.close()
                raise

    def reset(self) -> None:
        """Reset every worker's vehicles (controllers and states)."""
        head = np.array([_RESET, 0], dtype=np.int64).tobytes()
        for c in self.conns:
            c.send_bytes(head)
        for c in self.conns:
            c.recv_bytes()

    def step(self, states: NDArray[np.float64], k: int) -> NDArray[np.float64]:
        """(n, 3) inputs of the first n vehicles for their (n, 3, 2) states at tick k."""
        n = states.shape[0]
        busy = []
        for c, g in zip(self.conns, self.groups, strict=True):
            mine = [i for i in g if i < n]
            if mine:
                head = np.array([k, len(mine)], dtype=np.int64).tobytes()
                c.send_bytes(head + states[mine].tobytes())
                busy.append((c, mine))
        u = np.empty((n, 3))
        for c, mine in busy:
            u[mine] = np.frombuffer(c.recv_bytes(), dtype=np.float64).reshape(len(mine), 3)
        return u

    def close(self) -> None:
        stop_workers(self.conns, self.procs, lambda c: c.send_bytes(b""))
        self.conns, self.procs = [], []


def _stats(times: list[float]) -> tuple[float, float, float]:
    ms = np.array(times) * 1e3
    return float(statistics.median(ms)), float(np.percentile(ms, 99)), float(ms.max())


class _Pace:
    """Sleeps to the next ``TS`` deadline when pacing (the flight loop's rhythm), else not."""

    def __init__(self, paced: bool) -> None:
        self.paced = paced
        self.t0 = time.perf_counter()

    def wait(self, k: int) -> None:
        if self.paced:
            delay = self.t0 + (k + 1) * TS - time.perf_counter()
            if delay > 0:
                time.sleep(delay)


def _serial(
    vehicles: list[_Vehicle], ticks: int, paced: bool
) -> tuple[list[float], list[NDArray[np.float64]]]:
    times: list[float] = []
    inputs: list[NDArray[np.float64]] = []
    pace = _Pace(paced)
    for k in range(WARMUP + ticks):
        pace.wait(k)
        states = np.array([v.state for v in vehicles])
        t0 = time.perf_counter()
        u = np.array([v.step(states[i], k) for i, v in enumerate(vehicles)])
        dt = time.perf_counter() - t0
        if k >= WARMUP:
            times.append(dt)
        inputs.append(u)
        for v, ui in zip(vehicles, u, strict=True):
            v.propagate(ui)
    return times, inputs


@dataclass(frozen=True)
class _Mismatch:
    """The first tick at which the pool's inputs differ from the serial run's."""

    tick: int
    vehicle: int
    axis: str
    difference: float  # [m/s²] |u_pool - u_serial| there

    def describe(self) -> str:
        return (
            f"first at tick {self.tick}, vehicle {self.vehicle}, axis {self.axis}: "
            f"|Δu| = {self.difference:.3g} m/s²"
        )


def _pooled(
    vehicles: list[_Vehicle],
    pool: VehiclePool,
    ticks: int,
    inputs: list[NDArray[np.float64]],
    paced: bool,
) -> tuple[list[float], _Mismatch | None]:
    """The serial run's closed loop again, inputs from the pool; from the first tick whose
    inputs differ on, the loop follows the serial inputs (the timing goes on, the states
    stay the serial run's)."""
    times: list[float] = []
    mismatch = None
    pace = _Pace(paced)
    for k in range(WARMUP + ticks):
        pace.wait(k)
        states = np.array([v.state for v in vehicles])
        t0 = time.perf_counter()
        u = pool.step(states, k)
        dt = time.perf_counter() - t0
        if k >= WARMUP:
            times.append(dt)
        if mismatch is None and not np.array_equal(u, inputs[k]):
            d = np.abs(u - inputs[k])
            i, a = np.unravel_index(int(d.argmax()), d.shape)
            mismatch = _Mismatch(k, int(i), AXES[int(a)].value, float(d.max()))
        for v, ui in zip(vehicles, inputs[k], strict=True):
            v.propagate(ui)
    return times, mismatch


def measure_kind(
    kind: ControllerKind,
    counts: Sequence[int],
    ticks: int,
    workers: int,
    options: ControllerOptions,
    progress: Callable[[str], None] = lambda _: None,
    paced: bool = False,
) -> list[SwarmRow]:
    """Serial and pool rows for every vehicle count of one controller kind; ``paced``: one
    tick per 10 ms period, as the flight loop steps them (else back to back)."""
    if not counts:
        return []
    top = max(counts)
    progress(f"{kind.value}: designing {top} vehicles")
    vehicles = [_Vehicle(i, kind, options) for i in range(top)]
    w_top = min(workers, top)
    progress(f"{kind.value}: starting a pool of {w_top} worker(s)")
    pool = VehiclePool(top, w_top, kind, options)
    rows: list[SwarmRow] = []
    try:
        for n in counts:
            group = vehicles[:n]
            for v in group:
                v.reset()
            times, inputs = _serial(group, ticks, paced)
            rows.append(SwarmRow(n, kind.value, "serial", 1, ticks, *_stats(times), True))
            for v in group:
                v.reset()
            pool.reset()
            times, mismatch = _pooled(group, pool, ticks, inputs, paced)
            w = sum(1 for g in pool.groups if g[0] < n)
            rows.append(
                SwarmRow(
                    n,
                    kind.value,
                    "pool",
                    w,
                    ticks,
                    *_stats(times),
                    mismatch is None,
                    None if mismatch is None else mismatch.describe(),
                )
            )
            s, p = rows[-2], rows[-1]
            progress(
                f"{kind.value} × {n}: serial median {s.median_ms:.3f} ms, p99 {s.p99_ms:.3f} ms; "
                f"pool ({w} workers) median {p.median_ms:.3f} ms, p99 {p.p99_ms:.3f} ms"
                + ("" if mismatch is None else f"; the pool's inputs DIFFER, {p.mismatch}")
            )
    finally:
        pool.close()
    return rows


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def run_swarm_bench(
    *,
    counts: Sequence[int] = (1, 2, 4, 8, 16),
    kinds: Sequence[ControllerKind] = KINDS,
    ticks: int = 300,
    workers: int | None = None,
    options: ControllerOptions | None = None,
    progress: Callable[[str], None] = lambda _: None,
    paced: bool = False,
) -> SwarmBench:
    """Every (kind, N) serial and in the pool; ``workers`` caps the pool (default: cores)."""
    cores = os.cpu_count() or 1
    cap = cores if workers is None else workers
    opts = ControllerOptions() if options is None else options
    load_start = _load()
    rows: list[SwarmRow] = []
    for kind in kinds:
        rows.extend(measure_kind(kind, sorted(set(counts)), ticks, cap, opts, progress, paced))
    return SwarmBench(tuple(rows), cores, load_start, _load(), ticks, paced)


def to_json(
    bench: SwarmBench, budgets_ms: Sequence[float] = (TICK_MS, TARGET_MS)
) -> dict[str, Any]:
    """The run as JSON: machine, rows, and per kind and mode the largest N within each budget."""
    kinds = list(dict.fromkeys(r.kind for r in bench.rows))
    return {
        "cores": bench.cores,
        "load_1min_start": bench.load_start,
        "load_1min_end": bench.load_end,
        "tick_ms": TICK_MS,
        "ticks": bench.ticks,
        "warmup_ticks": WARMUP,
        "paced": bench.paced,
        "rows": [asdict(r) for r in bench.rows],
        "largest_n": {
            f"p99<={b:g}ms": {
                k: {m: bench.largest(k, m, b) for m in ("serial", "pool")} for k in kinds
            }
            for b in budgets_ms
        },
    }
