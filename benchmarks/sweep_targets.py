"""The latency-compensation targets (issue 15) checked on a sweep's results.parquet.

    python -m benchmarks sweep_targets benchmarks/results/sweep/full

Per controller and packet loss: the nominal ISE (latency 0, loss 0, no compensation; median
over seeds), the compensated ISE at 20 ms and 50 ms with its ratio, the runs with a
constraint violation or a failsafe, and whether the targets hold: at 20 ms within 1.2x, at
50 ms within 2x the nominal ISE, no violation and no failsafe (every seed's run counted).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import pyarrow.parquet as pq

TARGETS = {20.0: 1.2, 50.0: 2.0}
"""[ms] one-way link latency → the largest ISE ratio allowed with compensation."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks sweep_targets")
    ap.add_argument("folder", type=Path, help="a sweep's result folder (results.parquet)")
    ap.add_argument("--auto", action="store_true", help="the latency_s = auto rows")
    args = ap.parse_args(argv)
    rows = pq.read_table(args.folder / "results.parquet").to_pylist()
    nominal_rows = rows
    if args.auto:
        # the nominal of an auto-only sweep is the full sweep's (same runs, same ids)
        full = args.folder.parent / "full" / "results.parquet"
        nominal_rows = pq.read_table(full).to_pylist()
    seeds = sorted({r["seed"] for r in rows})
    print(f"{args.folder}: {len(rows)} runs, seeds {seeds}")
    print()
    print("| controller | loss | nominal ISE | 20 ms, comp. | 50 ms, comp. | targets |")
    print("|---|---|---|---|---|---|")
    for ctrl in ("eic", "ic", "mpc", "mpcmb"):
        base = [
            r["ISE"]
            for r in nominal_rows
            if r["controller"] == ctrl
            and r["latency_ms"] == 0.0
            and r["loss"] == 0.0
            and not r["compensation"]
            and r["status"] == "ok"
        ]
        if not base:
            continue
        nominal = statistics.median(base)
        for loss in sorted({r["loss"] for r in rows}):
            cells, met = [], True
            for lat, limit in TARGETS.items():
                sel = [
                    r
                    for r in rows
                    if r["controller"] == ctrl
                    and r["latency_ms"] == lat
                    and r["loss"] == loss
                    and r["compensation"]
                    and bool(r.get("latency_auto")) == args.auto
                ]
                ok = [r for r in sel if r["status"] == "ok"]
                if not sel:
                    cells.append("—")
                    continue
                viol = sum(1 for r in ok if r["violations"] > 0)
                fail = len(sel) - len(ok)
                ratio = statistics.median(r["ISE"] for r in ok) / nominal if ok else float("inf")
                met = met and ratio <= limit and viol == 0 and fail == 0
                worst = max((r["ISE"] / nominal for r in ok), default=float("inf"))
                cells.append(f"{ratio:.2f}× (worst {worst:.2f}×), v{viol} f{fail} of {len(sel)}")
            verdict = "met" if met and "—" not in cells else "**not met**"
            print(f"| {ctrl} | {loss:g} | {nominal:.4f} | {cells[0]} | {cells[1]} | {verdict} |")
    return 0
