"""The ``groundstation`` command line (Typer).

Each command lives in ``groundstation/commands/<name>.py``; this file only
assembles them, in the order of the data flow: design → simulate → benchmark
→ missions → fly → onboard → logs → replay, and the simulated Crazyflie for other tools.
"""

from __future__ import annotations

import typer
import typer.core

from groundstation.commands.bench import bench_app
from groundstation.commands.bench_fidelity import bench_fidelity_command
from groundstation.commands.bench_paper import bench_paper_command
from groundstation.commands.bench_speed import bench_speed_command
from groundstation.commands.bench_swarm import bench_swarm_command
from groundstation.commands.bench_sweep import bench_sweep_command
from groundstation.commands.design import design_command
from groundstation.commands.fly import fly_command
from groundstation.commands.logs import logs_app
from groundstation.commands.missions import missions_app
from groundstation.commands.onboard import onboard_app
from groundstation.commands.replay import replay
from groundstation.commands.scan import scan_command
from groundstation.commands.sim import sim_command
from groundstation.commands.sim_cf import sim_cf_command


def _flag_display_type(original):  # type: ignore[no-untyped-def]
    """Typer's rich help writes ``<bool>`` beside every flag; a flag takes no value."""

    def display_type_rich(self, ctx):  # type: ignore[no-untyped-def]
        if getattr(self, "is_flag", False):
            return None
        return original(self, ctx)

    return display_type_rich


typer.core.TyperOption.display_type_rich = _flag_display_type(  # type: ignore[method-assign]
    typer.core.TyperOption.display_type_rich
)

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

app.command("design")(design_command)
app.command("sim")(sim_command)
bench_app.command("paper")(bench_paper_command)
bench_app.command("speed")(bench_speed_command)
bench_app.command("fidelity")(bench_fidelity_command)
bench_app.command("sweep")(bench_sweep_command)
bench_app.command("swarm")(bench_swarm_command)
app.add_typer(bench_app, name="bench")
app.add_typer(missions_app, name="missions")
app.command("fly")(fly_command)
app.add_typer(onboard_app, name="onboard")
app.add_typer(logs_app, name="logs")
app.command("replay")(replay)
app.command("sim-cf")(sim_cf_command)
app.command("scan")(scan_command)
