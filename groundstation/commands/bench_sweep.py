"""``groundstation bench sweep SPEC.toml --out DIR``: a robustness sweep (docs/sweeps.md)."""

from __future__ import annotations

import os
import shlex
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from groundstation.commands.common import handle_errors
from groundstation.core.errors import UserInputError


@handle_errors
def bench_sweep_command(
    spec_path: Annotated[Path, typer.Argument(metavar="SPEC.toml", help="The sweep file.")],
    out: Annotated[Path, typer.Option("--out", help="Result folder (rerun: resumes).")],
    workers: Annotated[int, typer.Option(help="Local worker processes.")] = max(
        1, os.cpu_count() or 1
    ),
    scheduler: Annotated[
        str | None,
        typer.Option(help="Dask scheduler address tcp://HOST:PORT (instead of local workers)."),
    ] = None,
    seeds: Annotated[
        str | None,
        typer.Option(
            help="Only these of the file's seeds, comma-separated (e.g. 0 or 0,1): a smaller "
            "sweep whose runs are the full one's (a rerun without it adds the others).",
        ),
    ] = None,
    no_report: Annotated[
        bool, typer.Option("--no-report", help="Only the table, no Markdown or figures.")
    ] = False,
) -> None:
    """Run every combination of the sweep file's levels; one Parquet table and a report."""
    from rich.console import Console

    from groundstation.sweep.executors import pending, run_dask, run_local
    from groundstation.sweep.report import figures, markdown
    from groundstation.sweep.runs import expand
    from groundstation.sweep.spec import load_sweep
    from groundstation.sweep.table import TABLE, combine

    if not 1 <= workers <= 1024:
        raise UserInputError(f"--workers must be between 1 and 1024, got {workers}")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise UserInputError(
            f"--scheduler {scheduler!r}: give the scheduler's address, e.g. tcp://10.0.0.5:8786"
        )
    if out.exists() and not out.is_dir():
        raise UserInputError(f"--out {out} is a file; give a folder")
    spec, mission = load_sweep(spec_path)
    if seeds is not None:
        spec = spec.model_copy(update={"seeds": _seed_subset(seeds, spec.seeds)})
    runs = expand(spec, mission)
    out.mkdir(parents=True, exist_ok=True)
    todo = len(pending(out, runs))
    console = Console(stderr=True)
    console.print(
        f"sweep {spec.name}: {len(runs)} runs, {len(runs) - todo} already finished in {out}",
        highlight=False,
    )

    def progress(done: int, total: int) -> None:
        console.print(f"  {done}/{total} runs", highlight=False)

    t0 = time.perf_counter()
    if scheduler is not None:
        n = run_dask(runs, out, scheduler=scheduler, progress=progress)
    else:
        n = run_local(runs, out, workers=workers, progress=progress)
    wall = time.perf_counter() - t0
    table = combine(out, runs)
    failed = sum(1 for s in table.column("status").to_pylist() if s != "ok")
    where = scheduler or f"{workers} local worker(s)"
    rate = f"{n / wall:.3g} runs/s" if n and wall > 0 else "nothing to run"
    console.print(f"{n} runs on {where} in {wall:.1f} s ({rate}); {failed} failed", highlight=False)
    if not no_report:
        command = "groundstation bench sweep " + " ".join(shlex.quote(a) for a in sys.argv[3:])
        figs = figures(table, out)
        (out / "report.md").write_text(
            markdown(table, title=spec.name, command=command, figs=figs), encoding="utf-8"
        )
    typer.echo(f"table: {out / TABLE}")
    if not no_report:
        typer.echo(f"report: {out / 'report.md'}")


def _seed_subset(text: str, seeds: list[int]) -> list[int]:
    """``--seeds 0,2``: the listed seeds, each one of the file's (UserInputError otherwise)."""
    try:
        chosen = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise UserInputError(
            f"--seeds {text!r}: give seeds as integers, e.g. --seeds 0,1"
        ) from None
    missing = [s for s in chosen if s not in seeds]
    if not chosen or missing:
        raise UserInputError(
            f"--seeds {text!r}: choose among the sweep file's seeds {seeds}"
            + (f" ({missing} are not)" if missing else "")
        )
    return list(dict.fromkeys(chosen))
