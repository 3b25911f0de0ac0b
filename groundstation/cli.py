"""The ``groundstation`` command line (Typer).

Each command lives in ``groundstation/commands/<name>.py``; this file only
assembles them, in the order of the data flow.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="groundstation",
    help=(
        "Crazyflie ground station: fly trajectories with interpolating control (IC, eIC), "
        "MPC and move-blocking MPC; reproduce the paper's simulations; log to MCAP and "
        "replay in Rerun."
    ),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

# Registration, one line per command module (see groundstation/commands/).
from groundstation.commands.bench import bench_app  # noqa: E402

app.add_typer(bench_app, name="bench")

from groundstation.commands.bench_speed import bench_speed_command  # noqa: E402

bench_app.command("speed")(bench_speed_command)

from groundstation.commands.logs import logs_app  # noqa: E402

app.add_typer(logs_app, name="logs")

from groundstation.commands.sim import sim_command  # noqa: E402

app.command("sim")(sim_command)

from groundstation.commands.replay import replay  # noqa: E402

app.command("replay")(replay)

import groundstation.commands.bench_paper  # noqa: E402, F401  (registers `bench paper`)

from groundstation.commands.fly import fly_command  # noqa: E402

app.command("fly")(fly_command)

from groundstation.commands.missions import missions_app  # noqa: E402

app.add_typer(missions_app, name="missions")

from groundstation.commands.design import design_command  # noqa: E402

app.command("design")(design_command)

from groundstation.commands.sim_cf import sim_cf_command  # noqa: E402

app.command("sim-cf")(sim_cf_command)
