"""``groundstation bench``: the group of ``bench paper``, ``speed``, ``fidelity``, ``sweep`` and
``swarm``."""

from __future__ import annotations

import typer

bench_app = typer.Typer(
    help="Benchmarks: the paper's tables (bench paper), controller speed (bench speed), "
    "the simulated Crazyflie beside crazyflow (bench fidelity), robustness sweeps "
    "(bench sweep) and the tick's compute for many vehicles (bench swarm).",
    no_args_is_help=True,
)
