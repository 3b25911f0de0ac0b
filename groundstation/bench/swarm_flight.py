"""Real-time flights of N vehicles on ``sim-cf --count N``: overruns and control actions sent.

``fly_swarm_realtime(n, kind)`` starts ``groundstation sim-cf --count N --columns 4`` in its
own process (the simulated vehicles on a grid 0.5 m apart, served over UDP from port
``port`` on; with ``realtime`` at SCHED_FIFO priority 1 where permitted, below the flight's
loop, so that the simulator keeps real time on a loaded machine too), writes a mission in
which every vehicle takes off above its boot point to 0.5 m and hovers ``track_s`` with
controller ``kind``, and flies it in real time through cflib
(groundstation.flight.mission_run.fly_swarm_mission: one 100 Hz loop for all vehicles).
The row: completed or not, overruns and deadlines skipped of the shared loop, the track's
control actions sent against the N · track_s / Ts expected, the tick's compute (all
vehicles) and the loop period error.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from groundstation.control.model import TS
from groundstation.core.errors import FlightError

COLUMNS = 4  # vehicles per row of the boot grid
SPACING_M = 0.5  # [m] sim-cf's spacing of the boot grid
HEIGHT_M = 0.5  # [m] hover height
START_TIMEOUT_S = 60.0  # [s] for sim-cf to serve every vehicle


@dataclass(frozen=True)
class FlightRow:
    """One real-time flight of ``vehicles`` vehicles flown with ``kind``."""

    vehicles: int
    kind: str
    executor: str  # "serial" | "pool"
    completed: bool  # every vehicle flew its whole track and landed
    error: str  # why not ("" when completed)
    failsafes: str  # "cf0 stale-pose, cf1 swarm": each vehicle's that had one ("" none)
    ticks: int
    overruns: int
    skipped_deadlines: int
    actions_sent: int  # track-phase control actions, all vehicles
    actions_expected: int  # N · track_s / Ts
    tick_median_ms: float  # [ms] compute per tick, all vehicles
    tick_p99_ms: float
    tick_max_ms: float
    jitter_p99_ms: float  # [ms] |period error|
    jitter_max_ms: float
    wall_s: float  # [s] the whole flight, connect to close
    superseded: int = 0  # setpoints a newer one replaced before the link took them (flight)

    @property
    def clean(self) -> bool:
        """Flown to the end with 0 overruns and every control action of the track sent (none
        superseded in the driver's mailbox)."""
        return (
            self.completed
            and self.overruns == 0
            and self.actions_sent == self.actions_expected
            and self.superseded == 0
        )


def bench_mission(n: int, kind: str, *, track_s: float, port: int) -> str:
    """The TOML of the flight: vehicle k on ``udp://127.0.0.1:port+k`` above its grid point."""
    xs = [SPACING_M * (k % COLUMNS) for k in range(n)]
    ys = [SPACING_M * (k // COLUMNS) for k in range(n)]
    lines = [
        "format_version = 1",
        f'name = "bench_swarm_{n}_{kind}"',
        'command_mode = "thrust"',
        "min_separation_m = 0.3",
        "[trajectory]",
        'kind = "hover"',
        f"duration_s = {track_s}",
        f"position = [0.0, 0.0, {HEIGHT_M}]",
        "[controller]",
        f'kind = "{kind}"',
        "[takeoff]",
        f"height_m = {HEIGHT_M}",
        "hold_s = 0.5",
        "[geofence]",
        "min = [-1.0, -1.0, -0.2]",
        f"max = [{max(xs) + 1.0}, {max(ys) + 1.0}, 1.5]",
        "[swarm]",
        'executor = "serial"',
    ]
    for k in range(n):
        lines += [
            "[[vehicles]]",
            f'name = "cf{k}"',
            f'uri = "udp://127.0.0.1:{port + k}"',
            f"ground = [{xs[k]}, {ys[k]}]",
            f"offset = [{xs[k]}, {ys[k]}, 0.0]",
        ]
    return "\n".join(lines) + "\n"


def _fifo_child() -> None:
    """In the sim-cf child (``realtime``): SCHED_FIFO priority 1, below the flight's loop
    and above the machine's ordinary load; left at normal priority where refused."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (AttributeError, OSError):
        pass


def _start_sim_cf(n: int, port: int, realtime: bool = False) -> subprocess.Popen[bytes]:
    """``groundstation sim-cf --count n --port port --columns 4``, once it serves them all
    (``realtime``: the simulator too at real-time priority, where permitted)."""
    cmd = [
        sys.executable,
        "-c",
        "from groundstation.cli import app; app()",
        "sim-cf",
        "--count",
        str(n),
        "--port",
        str(port),
        "--columns",
        str(COLUMNS),
    ]
    proc = subprocess.Popen(
        cmd,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        preexec_fn=_fifo_child if realtime else None,  # noqa: PLW1509 - no threads touched
    )
    assert proc.stderr is not None
    served = 0
    end = time.monotonic() + START_TIMEOUT_S
    while served < n:
        line = proc.stderr.readline().decode(errors="replace")
        if not line:
            proc.kill()
            proc.wait()
            raise RuntimeError(f"sim-cf --count {n} ended before serving its vehicles")
        if "simulated Crazyflie on" in line:
            served += 1
        if time.monotonic() > end:
            _stop(proc)
            raise RuntimeError(f"sim-cf --count {n} did not serve its vehicles in time")
    return proc


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def fly_swarm_realtime(
    n: int,
    kind: str,
    *,
    track_s: float = 5.0,
    executor: str = "serial",
    port: int = 19900,
    realtime: bool = False,
    log_dir: Path | None = None,
) -> FlightRow:
    """Fly ``n`` vehicles with ``kind`` for ``track_s`` in real time on sim-cf (see module)."""
    from groundstation.flight.mission_run import fly_swarm_mission, prepare_flight

    expected = n * round(track_s / TS)
    t0 = time.perf_counter()
    proc = _start_sim_cf(n, port, realtime)
    try:
        with tempfile.TemporaryDirectory(prefix="bench-swarm-") as tmp:
            mission = Path(tmp) / "mission.toml"
            mission.write_text(bench_mission(n, kind, track_s=track_s, port=port))
            log = (log_dir or Path(tmp)) / f"bench_swarm_{n}_{kind}_{executor}.mcap"
            setup = prepare_flight(mission, [], log_path=log)
            try:
                run = fly_swarm_mission(setup, executor=executor, realtime=realtime)
            except FlightError as exc:
                return _failed(n, kind, executor, str(exc), expected, time.perf_counter() - t0)
            s = run.summary
            error = ""
            try:
                run.raise_for_outcome()
            except FlightError as exc:
                error = str(exc)
    finally:
        _stop(proc)
    return FlightRow(
        vehicles=n,
        kind=kind,
        executor=s["executor"],
        completed=bool(s["completed"]),
        error=error,
        failsafes=", ".join(f"{k} {v}" for k, v in s["failsafes"].items() if v),
        ticks=int(s["ticks"]),
        overruns=int(s["overruns"]),
        skipped_deadlines=int(s["skipped_deadlines"]),
        actions_sent=int(s["control_actions"]),
        actions_expected=expected,
        tick_median_ms=float(s["tick_compute_ms"]["median"]),
        tick_p99_ms=float(s["tick_compute_ms"]["p99"]),
        tick_max_ms=float(s["tick_compute_ms"]["max"]),
        jitter_p99_ms=float(s["jitter_ms"]["p99"]),
        jitter_max_ms=float(s["jitter_ms"]["max"]),
        wall_s=time.perf_counter() - t0,
        superseded=int(s.get("setpoints_superseded", 0)),
    )


def _failed(n: int, kind: str, executor: str, error: str, expected: int, wall: float) -> FlightRow:
    nan = float("nan")
    return FlightRow(
        n, kind, executor, False, error, 0, 0, 0, 0, expected, nan, nan, nan, nan, nan, wall
    )


def largest_clean(rows: list[FlightRow], kind: str) -> int:
    """The largest N of ``kind`` flown with 0 overruns and every action sent (0: none)."""
    return max((r.vehicles for r in rows if r.kind == kind and r.clean), default=0)


def rows_json(rows: list[FlightRow]) -> list[dict[str, Any]]:
    return [{**asdict(r), "clean": r.clean} for r in rows]
