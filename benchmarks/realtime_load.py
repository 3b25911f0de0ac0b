"""Real-time flights with and without ``fly --realtime``, idle and beside CPU-bound work.

``python -m benchmarks realtime_load [MISSION] [--load 2] [--configs idle,load] [--runs 1]
[--probe-s 30]``

Flies MISSION (default: the lab lemniscate, eIC, about 45 s) with ``groundstation fly``
on the real-time simulated Crazyflie (``mock://0``) four times per run: {idle, beside
``--load`` CPU-bound processes (busy loops at normal priority)} × {normal priority,
``--realtime``}. From each flight's log it prints the overruns, the control actions sent
(whole flight and track phase), the failsafe if any, and the loop period error
``|t_k - t_{k-1} - Ts|`` (median, p99, max) over every tick.

Beside each pair of flights, under the same load, a *wake-up floor*: one process with one
thread that only sleeps to deadlines ``Ts`` apart for ``--probe-s`` seconds with the
flight's clock (``MonotonicClock.sleep_until``), at the control thread's real-time
priority with memory locked (``enter_realtime`` + ``promote_current_thread``). No
interpreter lock is shared and nothing is computed, so its period error is what the
kernel and the (virtual) machine give any real-time thread here: a flight cannot do
better. Each row also gives the CPU time the hypervisor took from this machine meanwhile
(steal, ``/proc/stat``, summed over the cores).

"Idle" means no load of ours: whatever else runs on the machine runs on (the load average
is printed). Numbers only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TS = 0.01
BUSY = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"
PROBE = """
import json, sys
from groundstation.core.clock import MonotonicClock
from groundstation.flight.realtime import enter_realtime, promote_current_thread
report = enter_realtime()
promote_current_thread()
clock = MonotonicClock()
ts, n = {ts}, int({seconds} / {ts})
deadline = clock.now()
starts = []
for _ in range(n):
    clock.sleep_until(deadline)
    starts.append(clock.now())
    deadline += ts
print(json.dumps({{"report": report.describe(), "starts": starts}}))
"""


def _steal_s() -> float:
    """CPU time stolen by the hypervisor so far, all cores [s] (0 where not reported)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _fly(mission: str, realtime: bool, log: Path, metrics: Path) -> tuple[int, str]:
    exe = Path(sys.executable).with_name("groundstation")
    cmd = [str(exe), "fly", mission, "--uri", "mock://0", "--log", str(log)]
    cmd += ["--metrics", str(metrics)]
    if realtime:
        cmd.append("--realtime")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    said = [ln for ln in proc.stderr.splitlines() if ln.startswith("real time:")]
    return proc.returncode, (said[0] if said else "")


def _stats(err_ms: np.ndarray) -> dict:
    nan = float("nan")
    return {
        "median_ms": float(np.median(err_ms)) if err_ms.size else nan,
        "p99_ms": float(np.percentile(err_ms, 99)) if err_ms.size else nan,
        "max_ms": float(err_ms.max()) if err_ms.size else nan,
        "over_2ms": int((err_ms > 2.0).sum()),
        "periods": int(err_ms.size),
    }


def _row(name: str, log: Path, code: int, said: str) -> dict:
    from groundstation.flightlog.reader import read_flight_log

    flight = read_flight_log(log, allow_damaged=True)
    steps = flight.steps
    err = np.abs(np.array([s.period_s for s in steps[1:]]) - TS) * 1e3
    failsafe = next((e.text for e in flight.events if e.text.startswith("failsafe")), "")
    return {
        "config": name,
        "exit": code,
        "overruns": int(sum(s.overrun for s in steps)),
        "actions": int(sum(s.command is not None for s in steps)),
        "track_actions": int(sum(s.command is not None and s.phase == "track" for s in steps)),
        **_stats(err),
        "failsafe": failsafe,
        "realtime": said,
    }


def _probe(name: str, seconds: float) -> dict:
    script = PROBE.format(ts=TS, seconds=seconds)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=seconds + 120
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    starts = np.asarray(out["starts"])
    err = np.abs(np.diff(starts) - TS) * 1e3
    return {"config": name, "exit": proc.returncode, **_stats(err), "realtime": out["report"]}


def _print(row: dict) -> None:
    if "overruns" in row:
        head = (
            f"exit {row['exit']}  overruns {row['overruns']:3d}  actions {row['actions']:5d} "
            f"(track {row['track_actions']:5d})"
        )
    else:
        head = f"exit {row['exit']}  {'wake-up floor, no flight':>45s}"
    print(
        f"{row['config']:34s} {head}  period error median {row['median_ms']:.3f} ms  "
        f"p99 {row['p99_ms']:.3f} ms  max {row['max_ms']:.3f} ms  (>2 ms: {row['over_2ms']})  "
        f"steal {row['steal_ms']:.0f} ms  load avg {row['loadavg']:.2f}"
        + (f"  [{row['failsafe']}]" if row.get("failsafe") else ""),
        flush=True,
    )
    if row["realtime"]:
        print(f"    {row['realtime']}", flush=True)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?", default="missions/lab_lemniscate_eic.toml")
    ap.add_argument("--load", type=int, default=2, help="CPU-bound processes beside the flight")
    ap.add_argument("--configs", default="idle,load", help="idle, load or both (comma list)")
    ap.add_argument("--runs", type=int, default=1, help="repeat the whole set this many times")
    ap.add_argument(
        "--probe-s", type=float, default=30.0, help="wake-up floor duration [s]; 0: none"
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = ap.parse_args(argv)

    print(f"cores: {os.cpu_count()}, load average before: {os.getloadavg()[0]:.2f}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="gs-rt-") as tmp:
        for run in range(1, args.runs + 1):
            for config in args.configs.split(","):
                busy = []
                if config == "load":
                    busy = [
                        subprocess.Popen([sys.executable, "-c", BUSY.format(s=900)])
                        for _ in range(args.load)
                    ]
                    time.sleep(1.0)  # let them take their share before the flight starts
                try:
                    jobs: list[tuple[str, bool | None]] = [
                        (f"{config}, normal priority", False),
                        (f"{config}, --realtime", True),
                    ]
                    if args.probe_s > 0:
                        jobs.append((f"{config}, floor (--realtime)", None))
                    for name, realtime in jobs:
                        steal0 = _steal_s()
                        if realtime is None:
                            row = _probe(name, args.probe_s)
                        else:
                            log = Path(tmp) / f"{len(rows)}.mcap"
                            code, said = _fly(args.mission, realtime, log, Path(tmp) / "m.json")
                            row = _row(name, log, code, said)
                        row["run"] = run
                        row["steal_ms"] = (_steal_s() - steal0) * 1e3
                        row["loadavg"] = os.getloadavg()[0]
                        rows.append(row)
                        _print(row)
                finally:
                    for p in busy:
                        p.kill()
                        p.wait()
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
