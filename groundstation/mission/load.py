"""Reading a mission: bounded file → TOML → schema → :class:`Mission` → whole-mission checks.

Every problem is a :class:`~groundstation.core.errors.MissionError` (exit 2) that names the
field, the bad value and what is allowed; nothing a file holds can raise anything else:
files over ``MAX_FILE_BYTES`` are refused before they are read, TOML nested too deeply for
the parser (``RecursionError``) is refused as such.
"""

from __future__ import annotations

import logging
import math
import re
import sys
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from groundstation.control.design_estimate import check_design_size
from groundstation.control.model import axis_model
from groundstation.core.command import CommandMode
from groundstation.core.constants import Z_ORIGIN_HEIGHT
from groundstation.core.errors import MissionError, UserInputError
from groundstation.mission.messages import describe, show
from groundstation.mission.schema import (
    FORMAT_VERSION,
    ControllerSection,
    MissionFile,
    VehicleSection,
)
from groundstation.mission.values import (
    ControllerSpec,
    FailsafeSpec,
    Geofence,
    LandingSpec,
    Limits,
    Mission,
    SwarmSpec,
    TakeoffSpec,
    TrajectorySpec,
    VehiclePlan,
    VehicleSpec,
    with_vehicle_z_bounds,
)
from groundstation.trajectory import Trajectory, TrajectoryKind

logger = logging.getLogger(__name__)

MAX_FILE_BYTES = 256 * 1024
"""Largest mission file read (the longest shipped one is under 4 kB)."""


def _toml(text: str, source: str) -> dict[str, Any]:
    if len(text) > MAX_FILE_BYTES:
        raise MissionError(
            f"mission file {source}: {len(text)} characters, more than the "
            f"{MAX_FILE_BYTES} a mission may have; is it the right file?"
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"mission file {source}: not valid TOML: {exc}") from None
    except ValueError:  # tomllib's int() of a literal longer than Python reads
        limit = sys.get_int_max_str_digits()
        long = re.search(rf"[0-9_]{{{limit},}}", text)
        where = f" (line {text.count(chr(10), 0, long.start()) + 1})" if long else ""
        raise MissionError(
            f"mission file {source}: a number{where} has more than "
            f"{limit} digits; a mission's numbers have a few digits"
        ) from None
    except RecursionError:
        raise MissionError(
            f"mission file {source}: tables or lists nested too deeply to read; a mission "
            "nests at most three levels ([controller.options])"
        ) from None


def _vehicle(v: VehicleSection) -> VehicleSpec:
    return VehicleSpec(
        thrust_map=v.thrust_map,
        calibrate_thrust=v.calibrate_thrust,
        motor_lag_s=v.resolved_motor_lag_s,
        compensate_motor_lag=v.compensate_motor_lag,
        motor_lag_target_s=v.motor_lag_target_s,
        z_authority=v.z_authority,
    )


def _controller(c: ControllerSection) -> ControllerSpec:
    return ControllerSpec(
        kind=c.kind, options=c.options.to_options(c.preset), latency_s=c.options.latency_s
    )


def _moved(traj: Trajectory, offset: NDArray[np.float64], time_shift_s: float) -> Trajectory:
    """``p(t + time_shift_s) + offset``: the centre moved, each phase advanced by ``ω_i s``."""
    return replace(
        traj, centre=traj.centre + offset, phase=traj.phase + traj.angular_rate * time_shift_s
    )


def _vehicle_plans(f: MissionFile, base: Mission) -> tuple[VehiclePlan, ...]:
    """One :class:`VehiclePlan` per ``[[vehicles]]`` entry: its own single-vehicle mission."""
    plans = []
    for i, v in enumerate(f.vehicles or ()):
        section = v.trajectory if v.trajectory is not None else f.trajectory
        offset = np.array(v.offset, dtype=float)
        trajectory = TrajectorySpec(
            kind=TrajectoryKind(section.kind),
            trajectory=_moved(section.build(), offset, v.time_shift_s),
        )
        start = (
            np.array(f.takeoff.start, dtype=float) + offset
            if f.takeoff.start is not None
            else trajectory.start
        )
        ground = np.array([*(v.ground if v.ground is not None else start[:2]), 0.0])
        uri = v.uri
        if uri is None:  # the i-th simulated Crazyflie, booted where the vehicle stands
            uri = f"mock://{i}"
            if np.any(ground[:2] != 0.0):
                uri += f"?x={ground[0]:g}&y={ground[1]:g}"
        mission = replace(
            base,
            uri=uri,
            trajectory=trajectory,
            controller=_controller(v.controller) if v.controller is not None else base.controller,
            takeoff=replace(base.takeoff, start=start),
            vehicle=_vehicle(v),
        )
        mission = with_vehicle_z_bounds(mission)
        plans.append(VehiclePlan(name=v.name, ground=ground, mission=mission))
    return tuple(plans)


def to_mission(f: MissionFile, *, text: str = "", source: str = "<string>") -> Mission:
    """The frozen values the flight reads, from a file that matched the schema."""
    trajectory = TrajectorySpec(
        kind=TrajectoryKind(f.trajectory.kind), trajectory=f.trajectory.build()
    )
    t = f.takeoff
    start = np.array(t.start, dtype=float) if t.start is not None else trajectory.start
    fs = f.failsafe
    base = Mission(
        name=f.name,
        description=f.description,
        uri=f.uri,
        trajectory=trajectory,
        controller=_controller(f.controller),
        command_mode=f.command_mode,
        takeoff=TakeoffSpec(
            height_m=t.height_m,
            climb_speed=t.climb_speed,
            transit_speed=t.transit_speed,
            hold_s=t.hold_s,
            start=start,
        ),
        landing=LandingSpec(
            descent_speed=f.landing.descent_speed,
            cutoff_height_m=f.landing.cutoff_height_m,
            hold_s=f.landing.hold_s,
        ),
        geofence=Geofence(
            lo=np.array(f.geofence.min, dtype=float), hi=np.array(f.geofence.max, dtype=float)
        ),
        limits=Limits(
            max_tilt_rad=math.radians(f.limits.max_tilt_deg),
            max_thrust_n=f.limits.max_thrust_n,
            mass_kg=f.limits.mass_kg,
        ),
        failsafe=FailsafeSpec(
            stale_pose_s=fs.stale_pose_s,
            low_battery_v=fs.low_battery_v,
            min_preflight_battery_v=fs.min_preflight_battery_v,
            connect_timeout_s=fs.connect_timeout_s,
            estimator_timeout_s=fs.estimator_timeout_s,
            require_lighthouse=fs.require_lighthouse,
            geofence_margin_m=fs.geofence_margin_m,
            blind_landing_s=fs.blind_landing_s,
        ),
        vehicle=_vehicle(f.vehicle),
        source_text=text,
        source_path=source,
    )
    base = with_vehicle_z_bounds(base)
    if f.vehicles is None:
        return base
    return replace(
        base,
        vehicles=_vehicle_plans(f, base),
        min_separation_m=f.min_separation_m,
        swarm=SwarmSpec(executor=f.swarm.executor, lost_link=f.swarm.lost_link),
    )


def validate_data(data: dict[str, Any]) -> MissionFile:
    """Check parsed TOML against the schema, then the design's memory and build time
    (``control.design_estimate``); raises MissionError naming every bad field."""
    version = data.get("format_version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise MissionError(
            f"mission field 'format_version' = {show(version)}: this ground station reads "
            f"format_version = {FORMAT_VERSION}; add or fix that line at the top of the file"
        )
    try:
        f = MissionFile.model_validate(data)
    except ValidationError as exc:
        raise MissionError(describe(exc, data)) from None
    # what the design will cost, before anything is built: z-distance designs x and y only
    axes = 2 if f.command_mode is CommandMode.ZDISTANCE else 3
    controllers = [("controller", f.controller)] + [
        (f"vehicles[{i}].controller", v.controller)
        for i, v in enumerate(f.vehicles or ())
        if v.controller is not None
    ]
    for where, c in controllers:
        try:
            check_design_size(c.kind, c.options.to_options(c.preset), axes=axes)
        except UserInputError as exc:
            raise MissionError(f"mission field '{where}.options': {exc}") from None
    return f


def parse_mission(text: str, source: str = "<string>") -> Mission:
    """Parse and validate mission TOML text into a :class:`Mission` (raises MissionError)."""
    mission = to_mission(validate_data(_toml(text, source)), text=text, source=source)
    check_mission(mission)
    for v in mission.vehicles:
        try:
            check_mission(v.mission)
        except MissionError as exc:
            raise MissionError(f"vehicle {v.name!r}: {exc}") from None
    return mission


def check_mission(mission: Mission) -> None:
    """Refuse a mission whose planned path leaves the geofence or the controllers' boxes.

    Checked at every Ts sample of the track phase and at the take-off and start points.
    """
    fence = mission.geofence
    margin = mission.failsafe.geofence_margin_m
    times = mission.trajectory.times()
    pos, vel = mission.trajectory.sample(times)
    inside = np.all((pos >= fence.lo + margin) & (pos <= fence.hi - margin), axis=1)
    if not np.all(inside):
        k = int(np.argmin(inside))
        raise MissionError(
            f"mission field 'trajectory': at t = {times[k]:.2f} s the reference "
            f"{np.round(pos[k], 3).tolist()} m is outside the geofence shrunk by "
            f"failsafe.geofence_margin_m = {margin} m "
            f"({fence.violation(pos[k], margin)}); "
            "move or shrink the trajectory, or enlarge [geofence]"
        )
    # The controllers' state boxes (docs/control.md#constraints): |x|, |y| ≤ 2 m,
    # 0 ≤ height ≤ 2.5 m.
    p_xy = float(axis_model("y").x_max[0])
    p_z = float(axis_model("z").x_max[0])
    z_axis = pos[:, 2] - Z_ORIGIN_HEIGHT
    if np.any(np.abs(pos[:, :2]) > p_xy) or np.any(np.abs(z_axis) > p_z):
        raise MissionError(
            f"mission field 'trajectory': the reference leaves the controllers' position box "
            f"(|x|, |y| ≤ {p_xy} m, 0 ≤ z ≤ {2 * p_z} m); scale the trajectory down"
        )
    v_max = float(axis_model("y").x_max[1])
    if np.any(np.abs(vel) > v_max):
        raise MissionError(
            f"mission field 'trajectory': the reference velocity exceeds {v_max} m/s; "
            "lower the omegas or the amplitudes"
        )
    start = mission.takeoff.start
    if not fence.contains(start, margin):
        raise MissionError(
            f"mission field 'takeoff.start' = {np.round(start, 3).tolist()}: outside the "
            f"geofence shrunk by {margin} m; move it inside [geofence]"
        )
    h = mission.takeoff.height_m
    if not fence.lo[2] + margin <= h <= fence.hi[2] - margin:
        raise MissionError(
            f"mission field 'takeoff.height_m' = {h}: outside the geofence's z range "
            f"[{fence.lo[2] + margin}, {fence.hi[2] - margin}] m (with the margin); lower it"
        )


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file (raises MissionError with the field named)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise MissionError(
            f"mission file {p}: not found; give the path to a .toml mission"
        ) from None
    except IsADirectoryError:
        raise MissionError(f"mission file {p}: is a directory; give a .toml file") from None
    except OSError as exc:
        raise MissionError(f"mission file {p}: cannot be read ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise MissionError(
            f"mission file {p}: larger than the {MAX_FILE_BYTES // 1024} KiB a mission may "
            "have; is it the right file?"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(
            f"mission file {p}: not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    return parse_mission(text, source=str(p))
