"""``groundstation onboard export``: a mission's IC/eIC design as a firmware out-of-tree
controller app (docs/onboard.md).

The directory written:

- ``src/gsic.h``, ``src/gsic.c``: the position loop (fixed C, the mission's cascade
  constants filled in); ``src/gsic_data.h``, ``src/gsic_data.c``: the design's const
  tables; ``src/gsic_mission.c``: the mission's trajectory as const pieces (the host
  and MCU checks use it; the firmware reads the uploaded trajectory memory instead);
- ``src/out_of_tree_controller.c``: the firmware glue (``controllerOutOfTreeInit``,
  ``…Test``, ``controllerOutOfTree``), ``Makefile``, ``Kbuild``, ``src/Kbuild``,
  ``app-config``: the layout of the firmware's ``examples/app_out_of_tree_controller``;
- ``trajectory.bin``: the poly4d pieces to upload into the trajectory memory;
- ``export.json``: what was exported (sizes, fit error, design keys);
- ``README.md``: how a lab builds and flies it.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from groundstation.control.controller import ControllerKind, ControllerOptions, PreviewWindow
from groundstation.control.design import AxisDesign, design_axis
from groundstation.control.model import TS, Axis
from groundstation.core.command import CommandMode, ThrustMap
from groundstation.core.constants import FORSTER_THRUST_CURVE as THRUST_CURVE
from groundstation.core.constants import GRAVITY, Z_ORIGIN_HEIGHT
from groundstation.core.errors import UserInputError
from groundstation.core.thrust_map import UINT16_MAX, ThrustCommandMap
from groundstation.mission import Mission
from groundstation.onboard import csource, firmware
from groundstation.onboard.poly import (
    MAX_PIECES,
    PIECE_SAMPLES,
    Poly4dTrajectory,
    trajectory_pieces,
)
from groundstation.onboard.tables import DATA_HEADER, design_c, f32, tau_c

logger = logging.getLogger(__name__)

SUPPORTED = (ControllerKind.IC, ControllerKind.EIC)


@dataclass(frozen=True)
class OnboardExport:
    """What ``export_mission`` wrote."""

    directory: Path
    kind: ControllerKind
    trajectory: Poly4dTrajectory
    designs: dict[str, AxisDesign]  # "xy", "z"
    files: tuple[Path, ...]


def check_exportable(mission: Mission) -> None:
    """Refuse what the onboard loop cannot fly (a user error naming the fix)."""
    kind = mission.controller.kind
    if kind not in SUPPORTED:
        raise UserInputError(
            f"mission {mission.name!r}: controller.kind = {kind.value!r} cannot run onboard; "
            "only the interpolating controllers have a fixed-cost step that fits the "
            'STM32F405 (set controller.kind = "eic" or "ic")'
        )
    if mission.command_mode is not CommandMode.THRUST:
        raise UserInputError(
            f"mission {mission.name!r}: command_mode = {mission.command_mode.value!r}; the "
            'onboard loop drives all three axes and the thrust (set command_mode = "thrust")'
        )


def export_options(mission: Mission) -> ControllerOptions:
    """The options the export designs with: the mission's, with the paper's z input box (the
    vehicle has no calibration to select another; the ground station flies the vehicle's,
    docs/control.md#vehicle-input-bounds)."""
    return replace(mission.controller.options, z_input_bounds=None)


def _designs(mission: Mission) -> dict[str, AxisDesign]:
    opts = export_options(mission)
    return {"xy": design_axis(Axis.Y, opts), "z": design_axis(Axis.Z, opts)}


def _pieces_c(traj: Poly4dTrajectory) -> str:
    rows = []
    d = f32(traj.samples_per_piece * traj.Ts)
    for piece in traj.coefficients:
        axes = ", ".join("{" + ", ".join(f32(v) for v in piece[a]) + "}" for a in range(4))
        rows.append(f"  {{{{{axes}}}, {d}}}")
    return (
        "/* gsic_mission.c: the exported mission's trajectory as const poly4d pieces. */\n"
        '#include "gsic.h"\n\n'
        f"const gsic_poly4d_t gsic_mission_pieces[{traj.pieces}] = {{\n"
        + ",\n".join(rows)
        + "\n};\n"
    )


def generate_sources(
    mission: Mission, designs: dict[str, AxisDesign], traj: Poly4dTrajectory
) -> dict[str, str]:
    """Relative path → text of every generated C file (no I/O)."""
    kind = mission.controller.kind
    opts = mission.controller.options
    lim = mission.limits
    analytic = mission.trajectory.velocity.value == "analytic"
    fields = {
        "kind_upper": kind.value.upper(),
        "kind_macro": "GSIC_KIND_EIC" if kind is ControllerKind.EIC else "GSIC_KIND_IC",
        "mission": mission.name,
        "keys": f"{designs['xy'].key[:16]}, {designs['z'].key[:16]}",
        "horizon": int(opts.horizon),
        "window_offset": 1 if opts.preview_window is PreviewWindow.NEXT else 0,
        "velocity_analytic": 1 if analytic else 0,
        "ts": repr(TS),
        "z_origin": repr(Z_ORIGIN_HEIGHT),
        "max_pieces": MAX_PIECES,
        "traj_pieces": traj.pieces,
        "samples_per_piece": traj.samples_per_piece,
        "traj_steps": traj.steps,
        "max_samples_per_piece": max(PIECE_SAMPLES),
        "gravity": repr(GRAVITY),
        "max_tilt": repr(float(np.float32(lim.max_tilt_rad))),
        "mass": repr(lim.mass_kg),
        "f_max": repr(lim.max_thrust_n),
        "curve_a": repr(THRUST_CURVE[0]),
        "curve_b": repr(THRUST_CURVE[1]),
        "curve_c": repr(THRUST_CURVE[2]),
        "thrust_map": mission.vehicle.thrust_map.value,
    }
    # the mission's thrust map: what the firmware makes of the command (core.thrust_map)
    thrust_map = ThrustCommandMap(mission.vehicle.thrust_map)
    if mission.vehicle.thrust_map is ThrustMap.UNCOMPENSATED:
        body = csource.THRUST_UNCOMPENSATED.format(**fields)
    else:
        f_max = thrust_map.thrust_max_per_motor
        body = csource.THRUST_COMPENSATED.format(
            thrust_map=fields["thrust_map"],
            motor_f_max=repr(f_max),
            motor_scale=repr(float(np.float32(UINT16_MAX / f_max))),
        )
    fields["thrust_command_body"] = body
    data = (
        "/* gsic_data.c: the design of the mission, const (flash), float32 exactly as\n"
        " * groundstation.onboard.tables rounds it. */\n"
        '#include "gsic.h"\n#include "gsic_data.h"\n\n'
        + design_c(kind, designs["xy"], "xy", velocity=analytic)
        + "\n"
        + design_c(kind, designs["z"], "z", velocity=analytic)
        + "\n"
        + tau_c(max(PIECE_SAMPLES), TS)
    )
    return {
        "src/gsic.h": csource.HEADER.format(**fields),
        "src/gsic.c": csource.CORE.format(**fields),
        "src/gsic_data.h": DATA_HEADER,
        "src/gsic_data.c": data,
        "src/gsic_mission.c": _pieces_c(traj),
        "src/out_of_tree_controller.c": firmware.GLUE.format(**fields),
        "src/Kbuild": firmware.SRC_KBUILD,
        "Kbuild": firmware.KBUILD,
        "Makefile": firmware.MAKEFILE,
        "app-config": firmware.APP_CONFIG,
    }


def export_mission(mission: Mission, directory: Path) -> OnboardExport:
    """Write the app for ``mission`` into ``directory`` (created)."""
    check_exportable(mission)
    traj = trajectory_pieces(mission.trajectory.trajectory)
    designs = _designs(mission)
    sources = generate_sources(mission, designs, traj)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        written = []
        for rel, text in sources.items():
            path = directory / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            written.append(path)
        blob = directory / "trajectory.bin"
        blob.write_bytes(traj.to_bytes())
        written.append(blob)
        info = {
            "mission": mission.name,
            "controller": mission.controller.kind.value,
            "preset": mission.controller.options.preset.value,
            "horizon": int(mission.controller.options.horizon),
            "velocity_reference": mission.trajectory.velocity.value,
            "thrust_map": mission.vehicle.thrust_map.value,
            "design_keys": {k: d.key for k, d in designs.items()},
            "trajectory": {
                "pieces": traj.pieces,
                "bytes": len(traj.to_bytes()),
                "piece_duration_s": traj.samples_per_piece * traj.Ts,
                "steps": traj.steps,
                "fit_error_m": traj.fit_error_m,
                "fit_error_velocity_m_s": traj.fit_error_velocity,
            },
        }
        (directory / "export.json").write_text(json.dumps(info, indent=2) + "\n")
        written.append(directory / "export.json")
        readme = directory / "README.md"
        readme.write_text(firmware.readme(mission, traj))
        written.append(readme)
    except OSError as exc:
        raise UserInputError(
            f"cannot write the onboard export to {directory}: {exc.strerror}; "
            "choose a writable directory with -o"
        ) from exc
    logger.info(
        "onboard export of %s: %d pieces, fit %.2e m", mission.name, traj.pieces, traj.fit_error_m
    )
    return OnboardExport(
        directory=directory,
        kind=mission.controller.kind,
        trajectory=traj,
        designs=designs,
        files=tuple(written),
    )


__all__ = ["OnboardExport", "export_mission", "check_exportable", "generate_sources"]
