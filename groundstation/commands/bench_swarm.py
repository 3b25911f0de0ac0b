"""``groundstation bench swarm``: the tick's compute for 1-16 vehicles, serial and pooled;
with ``--flights``, real-time flights of N vehicles on ``sim-cf --count N``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any

import typer

from groundstation.commands.common import handle_errors, write_json
from groundstation.control.controller import ControllerKind
from groundstation.core.errors import UserInputError

MIN_HEADLINE_TICKS = 300
"""Fewer timed ticks than this: a p99 of a handful of samples, a smoke test."""
MAX_VEHICLES = 64


def _counts(text: str, option: str = "--vehicles") -> list[int]:
    try:
        counts = sorted({int(c) for c in text.split(",") if c.strip()})
    except ValueError:
        raise UserInputError(
            f"{option} {text!r}: give vehicle counts separated by commas, e.g. 1,2,4,8,16"
        ) from None
    if not counts or not all(1 <= c <= MAX_VEHICLES for c in counts):
        raise UserInputError(
            f"{option} {text!r}: every count must be between 1 and {MAX_VEHICLES}, e.g. 1,2,4,8,16"
        )
    return counts


def _kinds(text: str) -> list[ControllerKind]:
    names = [k.strip() for k in text.split(",") if k.strip()]
    known = ", ".join(k.value for k in ControllerKind)
    kinds = []
    for name in names:
        try:
            kinds.append(ControllerKind(name))
        except ValueError:
            raise UserInputError(
                f"--kinds: unknown controller {name!r}; give some of {known}, comma-separated"
            ) from None
    if not kinds:
        raise UserInputError(f"--kinds {text!r}: give some of {known}, comma-separated")
    return list(dict.fromkeys(kinds))


@handle_errors
def bench_swarm_command(
    vehicles: Annotated[str, typer.Option(help="Vehicle counts, comma-separated.")] = "1,2,4,8,16",
    kinds: Annotated[
        str, typer.Option(help="Controller kinds, comma-separated.")
    ] = "lqr,ic,eic,mpc,mpcmb",
    ticks: Annotated[int, typer.Option(help="Timed ticks per row (after 20 warm-up ticks).")] = 300,
    workers: Annotated[
        int | None, typer.Option(help="Most pool workers, at most the cores (default: the cores).")
    ] = None,
    json_path: Annotated[
        Path | None, typer.Option("--json", help="Write the rows as JSON to this file.")
    ] = None,
    flights: Annotated[
        str,
        typer.Option(
            help="Also fly this many vehicles in real time on `sim-cf --count N` (comma-"
            "separated, e.g. 1,2,4,8; default none): overruns and control actions sent."
        ),
    ] = "",
    flight_kinds: Annotated[
        str, typer.Option(help="Controllers of the real-time flights, comma-separated.")
    ] = "eic",
    flight_s: Annotated[
        float, typer.Option(help="Seconds of hover (the track) of each real-time flight.")
    ] = 5.0,
    flight_pool: Annotated[
        bool,
        typer.Option(
            "--flight-pool/--flight-serial", help="The flights' controllers pooled or serial."
        ),
    ] = False,
    realtime: Annotated[
        bool,
        typer.Option(
            "--realtime",
            help="Run at SCHED_FIFO priority with memory locked, where permitted (as fly "
            "--realtime; the pool's workers inherit it), one tick per 10 ms as in flight; "
            "with --flights, the flights (fly --realtime) and their sim-cf too.",
        ),
    ] = False,
) -> None:
    """Time one 100 Hz tick of N vehicles' controllers (three axes each), serial and in a
    persistent process pool (at most one worker per core, whole vehicles per worker), with
    the pool's inputs checked bit-equal to the serial ones; prints per controller the
    largest N whose p99 is within the 10 ms tick and within 2 ms."""
    from rich.console import Console
    from rich.table import Table

    from groundstation.bench.swarm import TARGET_MS, TICK_MS, run_swarm_bench, to_json

    counts = _counts(vehicles)
    chosen = _kinds(kinds)
    if not 1 <= ticks <= 100_000:
        raise UserInputError(f"--ticks must be between 1 and 100000, got {ticks}")
    cores = os.cpu_count() or 1
    if workers is not None and not 1 <= workers <= cores:
        raise UserInputError(
            f"--workers must be between 1 and the {cores} cores (one worker per core at "
            f"most), got {workers}"
        )
    if json_path is not None and json_path.is_dir():
        raise UserInputError(f"--json {json_path} is a directory; give a file name like s.json")
    flight_counts = _counts(flights, "--flights") if flights.strip() else []
    flight_chosen = _kinds(flight_kinds) if flight_counts else []
    if flight_counts and not 1.0 <= flight_s <= 60.0:
        raise UserInputError(f"--flight-s must be between 1 and 60 s, got {flight_s:g}")
    err = Console(stderr=True)
    if ticks < MIN_HEADLINE_TICKS:
        err.print(
            f"[yellow]note: {ticks} ticks (< {MIN_HEADLINE_TICKS}): a smoke test, "
            "not numbers to quote[/]"
        )
    rt_text = None
    if realtime:
        from groundstation.flight.realtime import enter_realtime, leave_realtime

        rt_text = enter_realtime().describe()
        err.print(rt_text)
    try:
        bench = run_swarm_bench(
            counts=counts,
            kinds=chosen,
            ticks=ticks,
            workers=workers,
            progress=lambda msg: err.print(f"[dim]{msg}[/]"),
            paced=realtime,
        )
    finally:
        if realtime:
            leave_realtime()
    doc = to_json(bench)
    doc["realtime"] = rt_text
    out = Console(width=None if Console().is_terminal else 110)
    table = Table(
        title=f"bench swarm · {ticks} ticks{', paced, real time' if realtime else ''} · "
        f"{bench.cores} cores · "
        f"1-min load {bench.load_start:.1f} → {bench.load_end:.1f}"
    )
    for col in ("N", "kind", "mode", "W", "median", "p99", "max", "pool/serial", "same u"):
        table.add_column(col, justify="left" if col in ("kind", "mode") else "right")
    serial = {(r.vehicles, r.kind): r.median_ms for r in bench.rows if r.mode == "serial"}
    for r in bench.rows:
        base = serial.get((r.vehicles, r.kind))
        table.add_row(
            str(r.vehicles),
            r.kind,
            r.mode,
            str(r.workers),
            f"{r.median_ms:.3f} ms",
            f"{r.p99_ms:.3f} ms",
            f"{r.max_ms:.3f} ms",
            f"{r.median_ms / base:.2f}" if r.mode == "pool" and base else "",
            "yes" if r.matches_serial else "NO",
            style="red" if not r.matches_serial else None,
        )
    out.print(table)
    largest = Table(title="largest N measured with p99 within the budget (0: none)")
    for col in (
        "kind",
        f"serial ≤ {TICK_MS:g} ms",
        f"pool ≤ {TICK_MS:g} ms",
        f"serial ≤ {TARGET_MS:g} ms",
        f"pool ≤ {TARGET_MS:g} ms",
    ):
        largest.add_column(col, justify="left" if col == "kind" else "right")
    for k in dict.fromkeys(r.kind for r in bench.rows):
        largest.add_row(
            k,
            *(
                str(bench.largest(k, mode, budget))
                for budget in (TICK_MS, TARGET_MS)
                for mode in ("serial", "pool")
            ),
        )
    out.print(largest)
    if flight_counts:
        doc.update(
            _flights(out, err, flight_counts, flight_chosen, flight_s, flight_pool, realtime)
        )
    if json_path is not None:
        write_json(json_path, doc, what="JSON file")
        out.print(f"wrote {json_path}")
    for r in bench.rows:
        if not r.matches_serial:
            err.print(f"[red]{r.kind} × {r.vehicles}: the pool's inputs differ, {r.mismatch}[/]")
    if not all(r.matches_serial for r in bench.rows):
        raise typer.Exit(1)  # the pool computed something else: a bug, not a timing


def _flights(
    out: Any,
    err: Any,
    counts: list[int],
    kinds: list[ControllerKind],
    track_s: float,
    pool: bool,
    realtime: bool,
) -> dict[str, Any]:
    """The real-time flights on sim-cf, their table and the largest clean N per kind."""
    from rich.table import Table

    from groundstation.bench.swarm_flight import fly_swarm_realtime, largest_clean, rows_json

    rows = []
    for kind in kinds:
        for n in counts:
            err.print(f"[dim]flying {n} x {kind.value} in real time on sim-cf --count {n}[/]")
            rows.append(
                fly_swarm_realtime(
                    n,
                    kind.value,
                    track_s=track_s,
                    executor="pool" if pool else "serial",
                    realtime=realtime,
                )
            )
    table = Table(
        title=f"real-time flights on sim-cf · {track_s:g} s hover · {os.cpu_count()} cores"
        + (" · --realtime" if realtime else "")
    )
    for col in (
        "N",
        "kind",
        "mode",
        "outcome",
        "overruns",
        "skipped",
        "actions sent",
        "tick median",
        "tick p99",
        "tick max",
        "period err p99",
    ):
        table.add_column(col, justify="left" if col in ("kind", "mode", "outcome") else "right")
    for r in rows:
        table.add_row(
            str(r.vehicles),
            r.kind,
            r.executor,
            "completed" if r.completed else (r.failsafes or r.error[:40] or "ended early"),
            str(r.overruns),
            str(r.skipped_deadlines),
            f"{r.actions_sent} / {r.actions_expected}"
            + (f" ({r.superseded} superseded)" if r.superseded else ""),
            f"{r.tick_median_ms:.3f} ms",
            f"{r.tick_p99_ms:.3f} ms",
            f"{r.tick_max_ms:.3f} ms",
            f"{r.jitter_p99_ms:.3f} ms",
            style=None if r.clean else "yellow",
        )
    out.print(table)
    best = {k.value: largest_clean(rows, k.value) for k in kinds}
    for k, n in best.items():
        out.print(
            f"largest N flown with 0 overruns and every action sent, {k}: {n}"
            + ("" if n else " (none)"),
            highlight=False,
        )
    return {"flights": rows_json(rows), "largest_clean_flight": best}
