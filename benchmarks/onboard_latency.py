"""Ground-station eIC against onboard eIC under link latency and packet loss (lock step).

``python -m benchmarks onboard_latency [--mission M] [--jobs J] [--seed S] [--out FILE]``
flies the mission (default: the lab lemniscate, eIC) on ``mock://N?lockstep=1`` with
``latency_ms`` 0, 20, 50 at no loss and ``loss`` 0.05, 0.2 at no latency, each twice:
``groundstation fly`` (the controller on the ground station, its commands over the link)
and ``groundstation fly --onboard`` (the exported controller as the simulated firmware's
out-of-tree controller; the link carries only the keep-alive setpoints and the log).
Both fly the mission with ``[vehicle] compensate_motor_lag = false`` and ``z_authority =
"paper"``: the export has no motor-lag lead and designs z on the paper's box (the vehicle
has no calibration to select another), so this is the same law on the ground and on the
vehicle (the take-off
and hold before the track too). Each flight runs in its own process through the CLI;
the table is taken from their ``--metrics`` files: ISE, E over the track, the control
actions of the track ``N_s`` (commands sent by the ground station; onboard, the ticks
that recorded a vehicle step),
the steps with a fallback law and the constraint violations, and how each flight ended;
from each flight's log, how far the vehicle was from the start point when the track began
and the ISE after the track's first 5 s. Take-off, the go-to and the hold before the track
are flown by the ground station over the same link in both flights, so with latency the
onboard track starts wherever that hold left the vehicle.
Latency is one way and applies to both directions (setpoints up, log data down); loss
hits the streaming packets (setpoints up, log data down), as docs/firmware.md describes.
The onboard scores are measured from the vehicle's log as the ground station receives it,
so a lost log packet holds the last received pose and input for that tick, as a lost pose
does in the ground-station flight.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

SETTLED_S = 5.0
"""[s] of the track left out of the "settled" ISE (the convergence from the start point)."""
CONDITIONS = ((0.0, 0.0), (20.0, 0.0), (50.0, 0.0), (0.0, 0.05), (0.0, 0.2))
"""(one-way latency [ms], loss probability) of the flights."""


def _fly(mission: str, n: int, latency: float, loss: float, onboard: bool, seed: int, d: Path):
    query = f"lockstep=1&seed={seed}"
    if latency:
        query += f"&latency_ms={latency:g}"
    if loss:
        query += f"&loss={loss:g}"
    metrics = d / f"{n}.json"
    cmd = [
        sys.executable, "-c", "from groundstation.cli import app; app()", "fly", mission, "--uri", f"mock://{n}?{query}",
        "--metrics", str(metrics), "--log", str(d / f"{n}.mcap"),
    ]  # fmt: skip
    if onboard:
        cmd.append("--onboard")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if not metrics.exists():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return {"exit": proc.returncode, "error": " / ".join(tail)}
    doc = json.loads(metrics.read_text())
    return {"exit": proc.returncode, **doc, **_from_log(d / f"{n}.mcap")}


def _from_log(path: Path) -> dict:
    """From the flight log: how far the track began from its start point, and the ISE of the
    track after its first SETTLED_S (the tracking, without the initial convergence)."""
    from groundstation.flightlog.reader import read_flight_log
    from groundstation.metrics import metrics_from_records

    log = read_flight_log(path)
    track = [r for r in log.steps if r.phase == "track"]
    holds = [r for r in log.steps if r.phase == "goto"]
    if not track or not holds:
        return {}
    hold = holds[-1]
    later = [r for r in track if r.t - track[0].t >= SETTLED_S]
    m = metrics_from_records(later, controller="eic", model="flight", trajectory="lab")
    return {
        "start_error_m": float(np.linalg.norm(track[0].position - hold.reference_position)),
        "ISE_settled": m.ISE,
    }


def _same_law(mission: Path, d: Path) -> Path:
    """The mission without the ground station's motor-lag lead, which the export lacks."""
    text = mission.read_text()
    law = 'compensate_motor_lag = false\nz_authority = "paper"'
    if "[vehicle]" in text:
        text = text.replace("[vehicle]", f"[vehicle]\n{law}", 1)
    else:
        text = text.replace("[trajectory]", f"[vehicle]\n{law}\n\n[trajectory]", 1)
    out = d / mission.name
    out.write_text(text)
    return out


def _f(r: dict, key: str, digits: int) -> str:
    return f"{r[key]:.{digits}f}" if key in r else "–"


def _row(latency: float, loss: float, where: str, r: dict) -> str:
    if "ISE" not in r:
        return (
            f"| {latency:g} | {loss:g} | {where} | – | – | – | – | – | – | – | "
            f"exit {r['exit']}: {r['error']} |"
        )
    run = r.get("run", {})
    ended = "completed" if r["exit"] == 0 else f"exit {r['exit']} ({run.get('failsafe')})"
    return (
        f"| {latency:g} | {loss:g} | {where} | {_f(r, 'start_error_m', 3)} | {r['ISE']:.4f} | "
        f"{_f(r, 'ISE_settled', 4)} | {r['E']:.2f} | "
        f"{r['control_actions']} | {r['infeasible_steps']} | {r['constraint_violations']} | "
        f"{ended} |"
    )


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks onboard_latency")
    ap.add_argument("--mission", default="missions/lab_lemniscate_eic.toml")
    ap.add_argument("--jobs", type=int, default=2, help="flights at once (processes)")
    ap.add_argument("--seed", type=int, default=16, help="seed of the loss and the pose noise")
    ap.add_argument("--out", type=Path, help="also write the table (Markdown) here")
    ap.add_argument("--keep", type=Path, help="keep the flights' logs and metrics here")
    args = ap.parse_args()
    runs = [(lat, loss, ob) for lat, loss in CONDITIONS for ob in (False, True)]
    with tempfile.TemporaryDirectory(prefix="onboard-latency-") as tmp:
        d = Path(tmp) if args.keep is None else args.keep
        d.mkdir(parents=True, exist_ok=True)
        mission = _same_law(Path(args.mission), d)
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            futures = [
                pool.submit(_fly, str(mission), 20 + i, lat, loss, ob, args.seed, d)
                for i, (lat, loss, ob) in enumerate(runs)
            ]
            results = [f.result() for f in futures]
    lines = [
        f"mission {args.mission} with compensate_motor_lag = false, mock:// lock step, "
        f"seed {args.seed}",
        "",
        "| latency [ms] | loss | position loop | start error [m] | ISE [m²s] | "
        f"ISE after {SETTLED_S:g} s | E [m²/s³] | N_s (track) | fallback steps | violations | "
        "flight |",
        "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for (lat, loss, ob), r in zip(runs, results, strict=True):
        lines.append(_row(lat, loss, "onboard eIC" if ob else "ground-station eIC", r))
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0
