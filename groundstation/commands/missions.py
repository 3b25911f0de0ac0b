"""``groundstation missions validate FILE``: check a mission file without flying it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from groundstation.commands.common import handle_errors

missions_app = typer.Typer(help="Mission files: validate them before flying.", no_args_is_help=True)


@missions_app.command("validate")
@handle_errors
def validate_command(
    mission: Annotated[Path, typer.Argument(help="Mission file (TOML, format_version = 1).")],
) -> None:
    """Validate a mission file: exit 0 if it can be flown, 2 with the bad field named if not."""
    from groundstation.mission import load_mission

    m = load_mission(mission)
    t = m.trajectory
    start = [round(float(v), 3) for v in m.takeoff.start]
    typer.echo(
        f"{mission}: ok — mission {m.name!r}, {m.controller.kind.value} "
        f"({m.controller.options.preset.value}), {m.command_mode.value} mode, "
        f"{t.trajectory.name} for {t.duration_s:g} s ({t.velocity.value} velocity references), "
        f"take-off to {m.takeoff.height_m:g} m, start {start}, "
        f"geofence {m.geofence.lo.tolist()} … {m.geofence.hi.tolist()} m, "
        f"max tilt {math.degrees(m.limits.max_tilt_rad):g}°, uri {m.uri}"
    )
