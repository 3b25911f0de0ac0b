"""``groundstation bench``: the group holding ``bench paper`` and ``bench speed``."""

from __future__ import annotations

import typer

bench_app = typer.Typer(
    help="Benchmarks: the paper's tables (bench paper) and controller speed (bench speed).",
    no_args_is_help=True,
)
