"""Where a several-vehicle tick's time goes: each vehicle's part of it, and the threads.

    python -m benchmarks swarm_tick --vehicles 8                      # lock-step mock://
    python -m benchmarks swarm_tick --vehicles 8 --sim-cf --realtime  # real time, sim-cf

Flies the ``bench swarm --flights`` mission (every vehicle hovering above its boot point,
eIC by default) once and times, around every call, the four parts of a vehicle's tick
(``FlightLoop.decide``: read and step the machine; ``control``: controllers, cascade;
``send``: cflib's setpoint; ``record``: the step record and the log hand-over) by wall clock
and by the control thread's own CPU time (``time.thread_time``; wall minus CPU is time the
thread waited: the interpreter lock or the scheduler), summed over the vehicles of a tick.
With ``--sim-cf`` it also reads every thread's CPU time from ``/proc/self/task`` over the
flight (cflib's receive threads, the log's sidecar). Lock-step (the default) runs the
simulated vehicles in this process: the control thread's numbers are its own work,
independent of the machine's load; the simulator's time is in the sleeps. Prints numbers,
asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import re
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

PARTS = ("decide", "control", "send", "record")


class _Timer:
    """Wraps FlightLoop's per-vehicle tick methods; sums each tick's wall and CPU time."""

    def __init__(self) -> None:
        self.wall: dict[str, list[float]] = {p: [] for p in PARTS}
        self.cpu: dict[str, list[float]] = {p: [] for p in PARTS}
        self._tick: dict[str, list[float]] = {}

    def install(self) -> Any:
        from groundstation.flight import loop as loop_mod

        originals = {p: getattr(loop_mod.FlightLoop, p) for p in PARTS}
        run_ticks = loop_mod.run_ticks
        timer = self

        def wrap(part: str, fn: Any) -> Any:
            def timed(self_: Any, *args: Any, **kwargs: Any) -> Any:
                w0, c0 = time.perf_counter(), time.thread_time()
                try:
                    return fn(self_, *args, **kwargs)
                finally:
                    acc = timer._tick.setdefault(part, [0.0, 0.0])
                    acc[0] += time.perf_counter() - w0
                    acc[1] += time.thread_time() - c0

            return timed

        for p, fn in originals.items():
            setattr(loop_mod.FlightLoop, p, wrap(p, fn))

        def flush() -> None:
            for p in PARTS:
                w, c = timer._tick.pop(p, (0.0, 0.0))
                timer.wall[p].append(w)
                timer.cpu[p].append(c)

        # One tick ends where run_ticks looks at the clock for the next deadline: flush then.
        class _Clock:
            def __init__(self, inner: Any) -> None:
                self.inner = inner

            def now(self) -> float:
                return self.inner.now()

            def sleep_until(self, t: float) -> None:
                if timer._tick:
                    flush()
                self.inner.sleep_until(t)

        def timed_run_ticks(loops: Any, clock: Any, *args: Any, **kwargs: Any) -> Any:
            try:
                return run_ticks(loops, _Clock(clock), *args, **kwargs)
            finally:
                if timer._tick:
                    flush()

        loop_mod.run_ticks = timed_run_ticks
        return lambda: (
            [setattr(loop_mod.FlightLoop, p, fn) for p, fn in originals.items()],
            setattr(loop_mod, "run_ticks", run_ticks),
        )


def _threads() -> dict[int, tuple[str, int, int]]:
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                run_ns, wait_ns, _ = (int(x) for x in f.read().split())
            with open(f"/proc/self/task/{tid}/comm") as f:
                comm = f.read().strip()
        except OSError:
            continue
        out[int(tid)] = (comm, run_ns, wait_ns)
    return out


def _lockstep_mission(n: int, kind: str, track_s: float) -> str:
    from groundstation.bench.swarm_flight import COLUMNS, SPACING_M, bench_mission

    lines = []
    for line in bench_mission(n, kind, track_s=track_s, port=0).splitlines():
        m = re.match(r'uri = "udp://127.0.0.1:(\d+)"', line)
        if m:
            k = int(m.group(1))
            x, y = SPACING_M * (k % COLUMNS), SPACING_M * (k // COLUMNS)
            line = f'uri = "mock://{k}?lockstep=1&x={x:g}&y={y:g}"'
        lines.append(line)
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=8)
    ap.add_argument("--kind", default="eic")
    ap.add_argument("--track-s", type=float, default=5.0)
    ap.add_argument("--sim-cf", action="store_true", help="real time on sim-cf over UDP")
    ap.add_argument("--realtime", action="store_true", help="SCHED_FIFO (with --sim-cf)")
    ap.add_argument("--port", type=int, default=19900)
    a = ap.parse_args()

    from groundstation.flight import swarm as swarm_mod

    timer = _Timer()
    undo = timer.install()
    names: dict[int, str] = {}
    snap: dict[str, Any] = {}
    fly = swarm_mod.fly_loops

    def watched(*args: Any, **kwargs: Any) -> Any:
        names.update({t.native_id: t.name for t in threading.enumerate() if t.native_id})
        snap["before"], snap["t0"] = _threads(), time.perf_counter()
        try:
            return fly(*args, **kwargs)
        finally:
            snap["wall"] = time.perf_counter() - snap["t0"]
            snap["after"] = _threads()
            names.update({t.native_id: t.name for t in threading.enumerate() if t.native_id})

    swarm_mod.fly_loops = watched
    print(f"nproc {os.cpu_count()}, 1-min load average {os.getloadavg()[0]:.2f} before")
    try:
        if a.sim_cf:
            from groundstation.bench.swarm_flight import fly_swarm_realtime

            row = fly_swarm_realtime(
                a.vehicles, a.kind, track_s=a.track_s, realtime=a.realtime, port=a.port
            )
            print(
                f"{a.vehicles} x {a.kind} on sim-cf{' --realtime' if a.realtime else ''}: "
                f"completed {row.completed}, overruns {row.overruns}, track actions "
                f"{row.actions_sent} / {row.actions_expected}, tick compute median "
                f"{row.tick_median_ms:.2f} p99 {row.tick_p99_ms:.2f} max {row.tick_max_ms:.2f} ms"
                + (f" ({row.failsafes})" if row.failsafes else "")
            )
        else:
            from groundstation.flight.mission_run import fly_swarm_mission, prepare_flight

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "m.toml"
                path.write_text(_lockstep_mission(a.vehicles, a.kind, a.track_s))
                run = fly_swarm_mission(prepare_flight(path, [], log_path=Path(tmp) / "l.mcap"))
                s = run.summary
                c = s["tick_compute_ms"]
                print(
                    f"{a.vehicles} x {a.kind} lock-step: completed {s['completed']}, "
                    f"{s['ticks']} ticks, tick compute median {c['median']:.3f} "
                    f"p99 {c['p99']:.3f} ms"
                )
    finally:
        undo()
        swarm_mod.fly_loops = fly
    print(f"1-min load average {os.getloadavg()[0]:.2f} after")
    n = a.vehicles
    print(f"\nper tick, all {n} vehicles, ms: wall median / p99 | control thread CPU median / p99")
    tot_w = np.zeros(len(timer.wall["decide"]))
    tot_c = np.zeros_like(tot_w)
    for p in PARTS:
        w = np.array(timer.wall[p]) * 1e3
        c = np.array(timer.cpu[p]) * 1e3
        tot_w += w
        tot_c += c
        print(
            f"  {p:8s} {np.median(w):6.3f} / {np.percentile(w, 99):6.3f} | "
            f"{np.median(c):6.3f} / {np.percentile(c, 99):6.3f}   "
            f"({np.median(w) / n * 1e3:.0f} us per vehicle)"
        )
    print(
        f"  {'sum':8s} {np.median(tot_w):6.3f} / {np.percentile(tot_w, 99):6.3f} | "
        f"{np.median(tot_c):6.3f} / {np.percentile(tot_c, 99):6.3f}"
    )
    worst = np.argsort(tot_w)[::-1][:8]
    print(
        "  slowest ticks (index: decide, control, send, record wall ms): "
        + "; ".join(
            f"{k}: " + ", ".join(f"{timer.wall[p][k] * 1e3:.2f}" for p in PARTS) for k in worst
        )
    )
    if "after" in snap:
        wall = snap["wall"]
        groups: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
        for tid, (comm, run_ns, wait_ns) in snap["after"].items():
            _, r0, w0 = snap["before"].get(tid, (comm, 0, 0))
            g = re.sub(r"[-_]?\d+$", "", names.get(tid, comm))
            groups[g][0] += (run_ns - r0) / 1e9
            groups[g][1] += (wait_ns - w0) / 1e9
            groups[g][2] += 1
        print(f"\nthreads over the {wall:.2f} s loop: CPU s (% of one core), run-queue wait s")
        for g, (run_s, wait_s, count) in sorted(groups.items(), key=lambda x: -x[1][0]):
            if run_s > 0.001:
                print(
                    f"  {g:32s} x{int(count):<3d} {run_s:7.3f} ({run_s / wall * 100:5.1f} %)  "
                    f"{wait_s:6.3f}"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
