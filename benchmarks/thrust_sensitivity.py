"""Sensitivity of the lab missions to the plant's constants and to a thrust mismatch.

Flies each lab mission (eIC and IC, thrust and z-distance mode) on the simulated
Crazyflie in lock-step (``groundstation fly M --uri 'mock://0?lockstep=1&…' --metrics``,
the true path) on the default plant, on each constant set
(``groundstation.sim.quadrotor.CONSTANT_SETS``) with the matching ``[vehicle] thrust_map``,
and with ``thrust_scale`` 0.9 and 1.1, the thrust-mode ones with the take-off-hold
calibration on and off, with the motor-lag compensation on and off and with the z designs'
input box (``[vehicle] z_authority``) the vehicle's symmetric one (default), its asymmetric
one and the paper's ±5 m/s². "map known" flies the 10 % weak vehicle with the map exactly
right from take-off (no calibration; ``limits.mass_kg`` = 32 g / 0.9, which is the same
thing: every command then asks the weak vehicle for 1/0.9 of the thrust, and the ceiling
gives the vehicle's true upward authority). Prints one Markdown table (J, ISE, E, how the
flight ended, the calibration scale and the z design's input box from the summary) and,
with ``--json FILE``, the rows.

Run: ``python -m benchmarks thrust_sensitivity [--jobs 2] [--json rows.json]`` (about
50 flights of 15 s each).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = (
    "lab_lemniscate_eic",
    "lab_lemniscate_ic",
    "lab_lemniscate_eic_zdistance",
    "lab_lemniscate_ic_zdistance",
)
MATCHING_MAP = {
    "stock": "compensated-2.1+",
    "crazyflow": "compensated-2.1+",
    "legacy": "compensated-2.1+",
    "upgrade": "compensated-upgrade",
    "paper": "uncompensated",
}
MATCHING_LAG = {"legacy": 0.1451, "paper": 0.02}
"""[s] ``[vehicle] motor_lag_s`` of the sets whose lag is not the map's default."""


@dataclass(frozen=True)
class Variant:
    label: str
    query: str  # appended to mock://0?lockstep=1
    thrust_map: str
    calibrate: bool
    compensate_lag: bool = True
    motor_lag_s: float | None = None
    z_authority: str | None = None  # None: the mission's default
    mass_kg: float | None = None  # None: the mission's [limits] mass_kg


def variants(thrust_mode: bool) -> list[Variant]:
    stock = "compensated-2.1+"
    out = [Variant("default plant", "", stock, True)]
    if thrust_mode:
        out.append(Variant("default plant, no lag compensation", "", stock, True, False))
        for box in ("asymmetric", "paper"):
            out.append(Variant(f"default plant, z box {box}", "", stock, True, z_authority=box))
    for name, cmap in MATCHING_MAP.items():
        if name != "stock":
            out.append(
                Variant(
                    f"constants={name}",
                    f"&constants={name}",
                    cmap,
                    True,
                    motor_lag_s=MATCHING_LAG.get(name),
                )
            )
    for k in (0.9, 1.1):
        q = f"&thrust_scale={k}"
        out.append(Variant(f"thrust_scale={k}", q, stock, True))
        if thrust_mode:
            out.append(Variant(f"thrust_scale={k}, no calibration", q, stock, False))
            out.append(Variant(f"thrust_scale={k}, no lag compensation", q, stock, True, False))
            if k < 1.0:
                out.append(
                    Variant(f"thrust_scale={k}, neither", q, stock, False, compensate_lag=False)
                )
                for box in ("asymmetric", "paper"):
                    out.append(
                        Variant(f"thrust_scale={k}, z box {box}", q, stock, True, z_authority=box)
                    )
                    out.append(
                        Variant(
                            f"thrust_scale={k}, no calibration, z box {box}",
                            q,
                            stock,
                            False,
                            z_authority=box,
                        )
                    )
                out.append(
                    Variant(f"thrust_scale={k}, map known", q, stock, False, mass_kg=0.032 / k)
                )
    return out


def with_vehicle(text: str, v: Variant) -> str:
    """The mission text with a ``[vehicle]`` table before its first table."""
    lines = text.splitlines(keepends=True)
    first = next(i for i, line in enumerate(lines) if line.startswith("["))
    table = (
        f'[vehicle]\nthrust_map = "{v.thrust_map}"\n'
        f"calibrate_thrust = {'true' if v.calibrate else 'false'}\n"
        f"compensate_motor_lag = {'true' if v.compensate_lag else 'false'}\n"
    )
    if v.motor_lag_s is not None:
        table += f"motor_lag_s = {v.motor_lag_s}\n"
    if v.z_authority is not None:
        table += f'z_authority = "{v.z_authority}"\n'
    out = "".join(lines[:first]) + table + "\n" + "".join(lines[first:])
    if v.mass_kg is not None:
        out, n = re.subn(r"(?m)^mass_kg = [0-9.]+", f"mass_kg = {v.mass_kg!r}", out)
        assert n == 1, "the mission has one [limits] mass_kg"
    return out


def fly(mission: str, v: Variant, tmp: Path) -> dict:
    src = (ROOT / "missions" / f"{mission}.toml").read_text()
    tag = f"{mission}-{abs(hash(v.label))}"
    path = tmp / f"{tag}.toml"
    path.write_text(with_vehicle(src, v))
    metrics = tmp / f"{tag}.json"
    uri = f"mock://0?lockstep=1{v.query}"
    proc = subprocess.run(
        [
            str(Path(sys.executable).parent / "groundstation"),
            "fly",
            str(path),
            "--uri",
            uri,
            "--metrics",
            str(metrics),
            "--log",
            str(tmp / f"{tag}.mcap"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    row = {"mission": mission, "variant": v.label, "uri": uri, "exit": proc.returncode}
    if metrics.exists():
        m = json.loads(metrics.read_text())
        cal = re.search(r"thrust calibration: \w+, .* map scaled by ([0-9.]+)", proc.stdout)
        box = re.search(r"z design: input box \[([-0-9.]+), ([-0-9.]+)\]", proc.stdout)
        row.update(
            z_box=f"[{box.group(1)}, {box.group(2)}]"
            if box
            else "±5 (paper)"
            if "z design: the paper" in proc.stdout
            else "–",
            J=m["J"],
            ISE=m["ISE"],
            E=m["E"],
            completed=proc.returncode == 0,
            calibration=float(cal.group(1)) if cal else None,
        )
    return row


def main() -> int:
    ap = argparse.ArgumentParser(prog="benchmarks thrust_sensitivity")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    jobs = [(m, v) for m in MISSIONS for v in variants("zdistance" not in m)]
    with tempfile.TemporaryDirectory() as d, ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(lambda mv: fly(mv[0], mv[1], Path(d)), jobs))
    nominal = {r["mission"]: r.get("J") for r in rows if r["variant"] == "default plant"}
    print(
        "| mission | plant | J | ΔJ vs default | ISE | E | ended | calibration ŝ | z box (m/s²) |"
    )
    print("|---|---|---:|---:|---:|---:|---|---:|---|")
    for r in rows:
        if "J" not in r:
            print(f"| {r['mission']} | {r['variant']} | – | – | – | – | exit {r['exit']} | – | – |")
            continue
        dj = 100.0 * (r["J"] / nominal[r["mission"]] - 1.0) if nominal[r["mission"]] else 0.0
        ended = "completed" if r["completed"] else f"exit {r['exit']}"
        cal = "–" if r["calibration"] is None else f"{r['calibration']:.3f}"
        print(
            f"| {r['mission']} | {r['variant']} | {r['J']:.2f} | {dj:+.1f} % | "
            f"{r['ISE']:.3f} | {r['E']:.1f} | {ended} | {cal} | {r['z_box']} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
