"""The z designs of a thrust-mode flight from its vehicle's thrust.

See docs/control.md#vehicle-input-bounds.

The mission's controller options carry the z input box of the uncalibrated vehicle
(``ŝ = 1``, :func:`groundstation.mission.values.vehicle_z_bounds`); before the flight the z
axis is designed on it and the alternatives for every calibration scale the hold may find
(:func:`groundstation.control.authority.candidate_bounds`); at the calibration the loop
selects the one the calibrated vehicle can realise (:func:`selection`), without a design
in the tick.
"""

from __future__ import annotations

from dataclasses import replace

from groundstation.control.authority import (
    Bounds,
    ZAuthority,
    candidate_bounds,
    pick_bounds,
)
from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.model import Axis
from groundstation.core.command import CommandMode
from groundstation.core.thrust_map import ThrustCommandMap
from groundstation.flight.thrust_calibration import SCALE_BOUNDS
from groundstation.mission.values import Mission, vehicle_z_bounds


def z_alternatives(mission: Mission) -> dict[Axis, tuple[ControllerOptions, ...]]:
    """The z designs for the calibration to choose from, besides :func:`flight_options`:
    none without a calibration, in z-distance mode, with ``z_authority = "paper"``, and for
    MPC (its 800-move condensed QP per candidate is too much to build before every flight:
    MPC keeps the uncalibrated box)."""
    veh = mission.vehicle
    if (
        mission.command_mode is not CommandMode.THRUST
        or not veh.calibrate_thrust
        or veh.z_authority is ZAuthority.PAPER
        or mission.controller.kind is ControllerKind.MPC
    ):
        return {}
    primary = mission.controller.options
    boxes = candidate_bounds(
        ThrustCommandMap(veh.thrust_map).ceiling_n,
        mission.limits.mass_kg,
        veh.z_authority,
        SCALE_BOUNDS,
        limit_n=mission.limits.max_thrust_n,
    )
    alts = tuple(replace(primary, z_input_bounds=b) for b in boxes if b != primary.z_input_bounds)
    return {Axis.Z: alts} if alts else {}


def selection(
    choices: tuple[ControllerOptions, ...], mission: Mission, scale: float
) -> tuple[int, Bounds | None, Bounds | None]:
    """``(index, chosen, wanted)``: the design of ``choices`` whose z box is the largest
    inside ``wanted``, the box of the vehicle with the map scaled by ``scale``."""
    wanted = vehicle_z_bounds(mission, scale)
    boxes = [c.z_input_bounds for c in choices]
    chosen = pick_bounds(boxes, wanted)
    return boxes.index(chosen), chosen, wanted
