"""The mission file's schema (``format_version = 1``): pydantic models, frozen, defaults here.

Each TOML table is one model with ``extra="forbid"`` (an unknown key is an error, named);
numbers are strict (``"2.0"`` and ``true`` are not numbers, integers are) and finite;
every string and list has a length limit and every coordinate a room's size, so that no
file can make the ground station allocate or compute without bound before it flies.
``MissionFile.model_json_schema()`` is what ``groundstation missions schema`` prints.

Bounds that are not a single field's (all checked here, before anything is designed):

- ``|coordinate| ≤ ROOM_M`` (100 m) for every point, amplitude and fence corner;
- ``geofence.min < geofence.max`` on every axis;
- ``limits.max_thrust_n`` above the weight ``m g``;
- MPCMB: ``Σ mpcmb_blocking · mpcmb_coarse_ts ≤ horizon · Ts`` (the plan fits the horizon)
  and ``mpcmb_coarse_ts`` a whole multiple of Ts; MPC: ``horizon ≥ 2`` (:func:`check_horizon`).

The design's memory and build time for the horizon and controller are checked after these,
by :func:`groundstation.mission.load.validate_data` through
:func:`groundstation.control.design_estimate.check_design_size`.

Several vehicles: a single-vehicle mission is the top-level ``uri`` with the ``[vehicle]``
table (:class:`VehicleSection`). A ``[[vehicles]]`` list (:class:`VehicleEntry`, at most
``MAX_VEHICLES``) instead names each vehicle: its URI (``mock://i`` for the i-th by
default), where it stands before take-off, and its trajectory — its own, or the mission's
shared one moved by ``offset`` and shifted in time by ``time_shift_s``,
``p_i(t) = p(t + time_shift_s) + offset`` — and its controller, its own or the shared one.
Everything else (take-off, landing, geofence, limits, failsafe) is the mission's.
``min_separation_m`` bounds the distance between any two vehicles' planned paths
(checked on the flight's plans by :func:`groundstation.flight.separation.check_separation`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Annotated, Any, Literal, cast

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from groundstation.control.authority import ZAuthority
from groundstation.control.controller import (
    ControllerKind,
    ControllerOptions,
    MpcmbWeighting,
    PreviewWindow,
)
from groundstation.control.latency import MAX_LATENCY_S
from groundstation.control.model import TS, WeightPreset
from groundstation.control.motor_lag import MOTOR_LAG_TARGET_S
from groundstation.core.command import CommandMode, ThrustMap
from groundstation.core.constants import GRAVITY
from groundstation.core.thrust_map import identified_motor_lag
from groundstation.trajectory import (
    Trajectory,
    VelocityReference,
    ellipse,
    hover,
    lab_mission,
    lemniscate,
    sinusoid,
)

FORMAT_VERSION = 1
DEFAULT_URI = "mock://0"

ROOM_M = 100.0
"""[m] largest |coordinate| of any point, amplitude or fence corner (a room, with margin)."""
MAX_NAME_CHARS = 64
MAX_DESCRIPTION_CHARS = 2000
MAX_URI_CHARS = 256
MAX_HORIZON = 5000
"""[samples] longest horizon of any controller (50 s; MPC's is bounded further by its design
cost, ``groundstation.control.design_estimate``)."""
MAX_BLOCKS = 100
MAX_VEHICLES = 64
"""Longest ``[[vehicles]]`` list (the pairwise separation check is quadratic in it)."""
"""Longest ``mpcmb_blocking`` list (the QP has one variable per block)."""
LEMNISCATE_SWING_M = 0.8
"""[m] the 3D lemniscate's and ellipse's height swing: height = h - 0.8 cos 3ωt."""

_D = ControllerOptions()

# --- field types ---------------------------------------------------------------------------


def _number(lo: float, hi: float, *, lo_open: bool = False) -> Any:
    """A strict, finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    return Field(
        strict=True,
        allow_inf_nan=False,
        le=hi,
        gt=lo if lo_open else None,
        ge=None if lo_open else lo,
    )


Coordinate = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-ROOM_M, le=ROOM_M)]
Point = Annotated[
    list[Coordinate],
    Field(
        min_length=3,
        max_length=3,
        description=f"[x, y, z] in metres, world frame, each within ±{ROOM_M:g} m",
    ),
]
Horizontal = Annotated[
    list[Coordinate],
    Field(min_length=2, max_length=2, description=f"[x, y] in metres, each within ±{ROOM_M:g} m"),
]
StrictInt = Annotated[int, Field(strict=True)]
StrictBool = Annotated[bool, Field(strict=True)]


class _Table(BaseModel):
    """One TOML table: frozen, unknown keys refused."""

    model_config = ConfigDict(extra="forbid", frozen=True)


# --- trajectory ----------------------------------------------------------------------------


class _TrajectoryBase(_Table):
    duration_s: Annotated[float, _number(10 * TS, 3600.0)] = Field(
        description="[s] length of the track phase"
    )
    velocity: VelocityReference = Field(
        default=VelocityReference.ZERO,
        description="reference velocities: 'zero' (the paper) or 'analytic' (the derivative)",
    )


class HoverTrajectory(_TrajectoryBase):
    """Hold ``position`` for ``duration_s``."""

    kind: Literal["hover"]
    position: Point = Field(description="[x, y, z] m, the point to hold")

    def build(self) -> Trajectory:
        return hover(
            position=self.position, duration=self.duration_s, velocity_reference=self.velocity
        )


class LabTrajectory(_TrajectoryBase):
    """The paper's lab lemniscate (docs/control.md#reference-trajectories).

    ``x = 1.5 cos 0.6t, y = 0.75 sin 1.2t, height = 0.7 - 0.56 cos 0.9t``.
    """

    kind: Literal["lab"]

    def build(self) -> Trajectory:
        return lab_mission(duration=self.duration_s, velocity_reference=self.velocity)


class _Figure3d(_TrajectoryBase):
    """The paper's 3D references, moved to ``centre`` and ``height_m``.

    ``x = c_x + 1.8 cos ωt``, ``y = c_y + A_y sin(k ωt)``, ``height = h - 0.8 cos 3ωt``
    (lemniscate: ``A_y = 0.75, k = 2``; ellipse: ``A_y = 1.0, k = 1``): 3.6 m long,
    1.5 m (2.0 m) wide, starting at ``(c_x, c_y, h - 0.8)`` and reaching ``h + 0.8``.
    """

    omega: Annotated[float, _number(0.0, 5.0, lo_open=True)] = Field(description="[rad/s] ω")
    centre: Horizontal = Field(
        default=[0.0, 0.0], description="[x, y] m, the horizontal centre (default the origin)"
    )
    height_m: Annotated[float, _number(0.0, ROOM_M)] = Field(
        default=1.0, description="[m] mean height; the height swings ±0.8 m around it (default 1.0)"
    )

    def _placed(self, traj: Trajectory) -> Trajectory:
        return replace(traj, centre=np.array([self.centre[0], self.centre[1], self.height_m]))


class LemniscateTrajectory(_Figure3d):
    __doc__ = _Figure3d.__doc__
    kind: Literal["lemniscate"]

    def build(self) -> Trajectory:
        return self._placed(
            lemniscate(
                omega=self.omega,
                duration=self.duration_s,
                model="3d",
                velocity_reference=self.velocity,
            )
        )


class EllipseTrajectory(_Figure3d):
    __doc__ = _Figure3d.__doc__
    kind: Literal["ellipse"]

    def build(self) -> Trajectory:
        return self._placed(
            ellipse(
                omega=self.omega,
                duration=self.duration_s,
                model="3d",
                velocity_reference=self.velocity,
            )
        )


class SinusoidTrajectory(_TrajectoryBase):
    """``p_i = c_i + a_i sin(ω_i t + φ_i)`` per world axis."""

    kind: Literal["sinusoid"]
    centre: Point = Field(description="[x, y, z] m, c")
    amplitude: Point = Field(description=f"[x, y, z] m, a, each within ±{ROOM_M:g} m")
    angular_rate: Annotated[
        list[Annotated[float, _number(-20.0, 20.0)]], Field(min_length=3, max_length=3)
    ] = Field(description="[x, y, z] rad/s, ω, each within ±20 rad/s")
    phase: Annotated[
        list[Annotated[float, _number(-math.tau, math.tau)]], Field(min_length=3, max_length=3)
    ] = Field(default=[0.0, 0.0, 0.0], description="[x, y, z] rad, φ, each within ±2π")

    def build(self) -> Trajectory:
        return sinusoid(
            centre=self.centre,
            amplitude=self.amplitude,
            angular_rate=self.angular_rate,
            phase=self.phase,
            duration=self.duration_s,
            velocity_reference=self.velocity,
        )


TrajectorySection = Annotated[
    HoverTrajectory | LabTrajectory | LemniscateTrajectory | EllipseTrajectory | SinusoidTrajectory,
    Field(discriminator="kind"),
]

# --- controller ----------------------------------------------------------------------------


class ControllerOptionsSection(_Table):
    """Design options (groundstation.control.controller.ControllerOptions; docs/control.md)."""

    horizon: Annotated[StrictInt, Field(ge=1, le=MAX_HORIZON)] = Field(
        default=_D.horizon, description=f"N, preview / prediction samples of Ts = {TS} s"
    )
    preview_window: PreviewWindow = _D.preview_window
    mpcmb_blocking: Annotated[
        list[Annotated[StrictInt, Field(ge=1, le=MAX_HORIZON)]],
        Field(min_length=1, max_length=MAX_BLOCKS),
    ] = Field(
        default=list(_D.mpcmb_blocking),
        description="MPCMB: coarse stages per move, positive integers; their sum times "
        "mpcmb_coarse_ts fits the horizon",
    )
    mpcmb_coarse_ts: Annotated[float, _number(TS, 2.0)] = Field(
        default=_D.mpcmb_coarse_ts, description=f"[s] MPCMB coarse step, a whole multiple of {TS} s"
    )
    mpcmb_weighting: MpcmbWeighting = _D.mpcmb_weighting
    mpcmb_tied: StrictBool = _D.mpcmb_tied
    reference_solver: StrictBool = Field(
        default=_D.reference_solver,
        description="MPC/MPCMB through CVXPY + Clarabel (slow; for checking)",
    )
    qp_budget_s: Annotated[float, _number(0.0, 1.0, lo_open=True)] = Field(
        default=cast(float, _D.qp_budget_s),
        description="[s] MPC/MPCMB QP time budget per axis step",
    )

    latency_s: Annotated[float, _number(0.0, MAX_LATENCY_S)] | Literal["auto"] = Field(
        default=0.0,
        description="[s] known input delay the controller compensates: it steps on the "
        "state predicted over round(latency_s / Ts) ticks from the inputs in flight; 0 = off; "
        '"auto" = the loop delay estimated from the link after the preflight (the log\'s '
        "firmware timestamps, or cflib's round trip)",
    )

    @field_validator("mpcmb_coarse_ts")
    @classmethod
    def _whole_multiple(cls, v: float) -> float:
        ratio = v / TS
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise PydanticCustomError(
                "coarse_ts", "must be a whole multiple of Ts = {ts} s, e.g. 0.2", {"ts": TS}
            )
        return v

    def to_options(self, preset: WeightPreset) -> ControllerOptions:
        return ControllerOptions(
            preset=preset,
            horizon=self.horizon,
            preview_window=self.preview_window,
            mpcmb_blocking=tuple(self.mpcmb_blocking),
            mpcmb_coarse_ts=self.mpcmb_coarse_ts,
            mpcmb_weighting=self.mpcmb_weighting,
            mpcmb_tied=self.mpcmb_tied,
            reference_solver=self.reference_solver,
            qp_budget_s=self.qp_budget_s,
        )


def check_horizon(kind: ControllerKind, options: ControllerOptionsSection) -> None:
    """The horizon a controller can use: MPC needs ``N ≥ 2``; MPCMB's plan, ``Σ blocking``
    coarse stages of ``Ts2``, must fit in ``N · Ts`` (its QP then has at most
    ``MAX_BLOCKS + 1`` variables and ``N / (Ts2/Ts)`` stages)."""
    if kind is ControllerKind.MPC and options.horizon < 2:
        raise PydanticCustomError(
            "horizon",
            "MPC needs controller.options.horizon ≥ 2 samples (got {n}); the default is 800",
            {"n": options.horizon},
        )
    if kind is ControllerKind.MPCMB:
        ratio = round(options.mpcmb_coarse_ts / TS)
        stages = sum(options.mpcmb_blocking)
        if stages * ratio > options.horizon:
            raise PydanticCustomError(
                "horizon",
                "MPCMB plan of sum(controller.options.mpcmb_blocking) = {c} coarse stages of "
                "{ts2} s = {plan} s is longer than controller.options.horizon = {n} samples "
                "= {h} s; shorten the blocking pattern or raise the horizon",
                {
                    "c": stages,
                    "ts2": options.mpcmb_coarse_ts,
                    "plan": f"{stages * options.mpcmb_coarse_ts:g}",
                    "n": options.horizon,
                    "h": f"{options.horizon * TS:g}",
                },
            )


class ControllerSection(_Table):
    kind: ControllerKind = Field(description="the controller of the track phase")
    preset: WeightPreset = Field(
        default=WeightPreset.AS_FLOWN,
        description="weights: 'as-flown' (the authors' files) or 'printed' (the paper's text)",
    )
    options: ControllerOptionsSection = ControllerOptionsSection()

    @model_validator(mode="after")
    def _horizon(self) -> ControllerSection:
        check_horizon(self.kind, self.options)
        return self


# --- take-off, landing, geofence, limits, failsafe, vehicle ---------------------------------


class TakeoffSection(_Table):
    """Climb vertically to ``height_m``, fly to ``start`` and hold; the track begins there."""

    height_m: Annotated[float, _number(0.1, 2.4)] = Field(
        default=0.5, description="[m] climb height"
    )
    climb_speed: Annotated[float, _number(0.05, 1.5, lo_open=True)] = Field(
        default=0.4, description="[m/s] mean vertical speed of the climb"
    )
    transit_speed: Annotated[float, _number(0.05, 1.5, lo_open=True)] = Field(
        default=0.5, description="[m/s] mean speed of the flight to the start point"
    )
    hold_s: Annotated[float, _number(0.0, 30.0)] = Field(
        default=1.0, description="[s] hover at the start point before tracking"
    )
    start: Point | None = Field(
        default=None, description="[x, y, z] m; default the trajectory at t = 0"
    )


class LandingSection(_Table):
    descent_speed: Annotated[float, _number(0.05, 1.0, lo_open=True)] = Field(
        default=0.3, description="[m/s]"
    )
    cutoff_height_m: Annotated[float, _number(0.0, 0.3)] = Field(
        default=0.05, description="[m] the motors stop below this height"
    )
    hold_s: Annotated[float, _number(0.0, 30.0)] = Field(
        default=0.5, description="[s] hover at the end point before descending"
    )


class GeofenceSection(_Table):
    """The box ``min ≤ p ≤ max`` (world frame) the vehicle must stay in."""

    min: Point = Field(description="[x, y, z] m, the lower corner")
    max: Point = Field(description="[x, y, z] m, the upper corner")

    @model_validator(mode="after")
    def _ordered(self) -> GeofenceSection:
        for axis, lo, hi in zip("xyz", self.min, self.max, strict=True):
            if not lo < hi:
                raise PydanticCustomError(
                    "geofence_order",
                    "min {axis} = {lo} is not below max {axis} = {hi}; give min < max on "
                    "every axis",
                    {"axis": axis, "lo": lo, "hi": hi},
                )
        return self


class LimitsSection(_Table):
    max_tilt_deg: Annotated[float, _number(1.0, 45.0)] = Field(
        default=30.0, description="[deg] |roll|, |pitch| of every command"
    )
    max_thrust_n: Annotated[float, _number(0.1, 1.0)] = Field(
        default=0.44,
        description="[N] collective thrust of every command, above the weight m g; default "
        "the stock Crazyflie 2.1+'s ceiling (60000 counts of 0.12 N per motor); the flight "
        "never commands more than the vehicle's ceiling through its thrust map",
    )
    mass_kg: Annotated[float, _number(0.01, 0.2, lo_open=True)] = Field(
        default=0.032, description="[kg] used by the cascade F_T = m (a_z + g)"
    )

    @model_validator(mode="after")
    def _can_hover(self) -> LimitsSection:
        if self.max_thrust_n <= self.mass_kg * GRAVITY:
            raise PydanticCustomError(
                "cannot_hover",
                "limits.max_thrust_n = {f} N is not above the weight m g = {w} N of "
                "limits.mass_kg; the vehicle could not hover: raise max_thrust_n or fix mass_kg",
                {"f": self.max_thrust_n, "w": f"{self.mass_kg * GRAVITY:.3f}"},
            )
        return self


class FailsafeSection(_Table):
    stale_pose_s: Annotated[float, _number(0.02, 2.0)] = Field(
        default=0.25, description="[s] no pose sample for this long: blind landing"
    )
    low_battery_v: Annotated[float, _number(2.5, 4.2)] = Field(
        default=3.1, description="[V] in flight, filtered over 1 s, below this: land"
    )
    min_preflight_battery_v: Annotated[float, _number(2.5, 4.3)] = Field(
        default=3.6, description="[V] refuse to take off below this"
    )
    connect_timeout_s: Annotated[float, _number(0.1, 120.0, lo_open=True)] = Field(
        default=10.0, description="[s] bound on the connection"
    )
    estimator_timeout_s: Annotated[float, _number(0.1, 120.0, lo_open=True)] = Field(
        default=15.0, description="[s] bound on the estimator convergence after its reset"
    )
    require_lighthouse: StrictBool = Field(
        default=False, description="refuse to fly unless lighthouse.status = 2"
    )
    geofence_margin_m: Annotated[float, _number(0.0, 1.0)] = Field(
        default=0.05, description="[m] the planned path must stay this far inside the fence"
    )
    blind_landing_s: Annotated[float, _number(0.0, 10.0)] = Field(
        default=1.0, description="[s] blind landing: reduced thrust this long after touchdown"
    )


class SwarmSection(_Table):
    """How several vehicles (``[[vehicles]]``) fly together."""

    executor: Literal["auto", "serial", "pool"] = Field(
        default="auto",
        description="where the vehicles' controllers run each tick: 'serial' (this process), "
        "'pool' (a persistent process pool, at most one worker per core, whole vehicles per "
        "worker), 'auto' (the pool for MPC from 8 vehicles, MPCMB from 16; docs/flight.md); "
        "fly --serial/--pool overrides it",
    )
    lost_link: Literal["land-all", "continue"] = Field(
        default="land-all",
        description="when one vehicle's link is lost (its motors stop): 'land-all' lands "
        "the others, 'continue' lets them fly on",
    )


class VehicleSection(_Table):
    """The vehicle flown (one per mission in format 1)."""

    thrust_map: ThrustMap = Field(
        default=ThrustMap.COMPENSATED_21P,
        description="how the firmware turns a thrust command into thrust: "
        "'compensated-2.1+' (stock firmware, default), 'compensated-upgrade' (thrust "
        "upgrade kit), 'uncompensated' (no battery compensation)",
    )
    calibrate_thrust: StrictBool = Field(
        True,
        description="scale the thrust map from the take-off hold (thrust mode; bounded, "
        "logged, in the summary); false keeps the map as it is",
    )
    motor_lag_s: Annotated[float, _number(0.0, 1.0)] | None = Field(
        default=None,
        description="[s] the vehicle's first-order thrust lag (command to collective thrust), "
        "used by the hold calibration and the lag compensation; default the identified lag "
        "of the map's propellers (0.126 s 2.1+, 0.090 s upgrade kit)",
    )
    compensate_motor_lag: StrictBool = Field(
        True,
        description="thrust mode: lead the thrust command so that the thrust follows the "
        "cascade's through motor_lag_target_s instead of motor_lag_s; false sends it as it is",
    )
    motor_lag_target_s: Annotated[float, _number(0.0, 0.5)] = Field(
        default=MOTOR_LAG_TARGET_S,
        description="[s] the thrust lag the compensation makes of the motors' (at most "
        "motor_lag_s; 0 = dead-beat)",
    )
    z_authority: ZAuthority = Field(
        default=ZAuthority.SYMMETRIC,
        description="thrust mode: the z designs' input box from the vehicle's thrust "
        "(ceiling through the calibrated map, floor 0), within the paper's ±5 m/s²: "
        "'symmetric' (default) ± the weaker side, 'asymmetric' from what the floor allows to "
        "what the ceiling gives, 'paper' ±5 m/s² whatever the vehicle gives (and the "
        "motor-lag lead down to zero thrust)",
    )

    @model_validator(mode="after")
    def _target_within_lag(self) -> VehicleSection:
        lag = self.resolved_motor_lag_s
        if self.compensate_motor_lag and self.motor_lag_target_s > lag:
            raise PydanticCustomError(
                "lag_target",
                "motor_lag_target_s = {t} s is above the motor lag {lag} s: the compensation "
                "would slow the thrust down; lower motor_lag_target_s to at most {lag} s or set "
                "compensate_motor_lag = false",
                {"t": self.motor_lag_target_s, "lag": f"{lag:.4g}"},
            )
        return self

    @property
    def resolved_motor_lag_s(self) -> float:
        """[s] ``motor_lag_s``, or the identified lag of the map's propellers."""
        if self.motor_lag_s is not None:
            return self.motor_lag_s
        return identified_motor_lag(self.thrust_map)


class VehicleEntry(VehicleSection):
    """One vehicle of a ``[[vehicles]]`` list: a :class:`VehicleSection` with a name, a URI,
    a ground position and its trajectory and controller (its own or the mission's)."""

    name: str = Field(
        min_length=1,
        max_length=MAX_NAME_CHARS,
        pattern=r"^[A-Za-z0-9._-]+$",
        description="letters, digits, '-', '_' or '.'; unique within the mission",
    )
    uri: str | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_URI_CHARS,
        description="a cflib URI; default 'mock://i' for the i-th vehicle (from 0), booted "
        "at its ground position",
    )
    ground: Horizontal | None = Field(
        default=None,
        description="[x, y] m where the vehicle stands before take-off (the planned "
        "take-off point); default the x, y of its start point",
    )
    offset: Point = Field(
        default=[0.0, 0.0, 0.0],
        description="[x, y, z] m added to the trajectory and to takeoff.start",
    )
    time_shift_s: Annotated[float, _number(-3600.0, 3600.0)] = Field(
        default=0.0, description="[s] the vehicle flies the trajectory at t + time_shift_s"
    )
    trajectory: TrajectorySection | None = Field(
        default=None, description="this vehicle's own trajectory; default the mission's"
    )
    controller: ControllerSection | None = Field(
        default=None, description="this vehicle's own controller; default the mission's"
    )

    @field_validator("uri")
    @classmethod
    def _has_scheme(cls, v: str | None) -> str | None:
        if v is not None and "://" not in v:
            raise PydanticCustomError(
                "uri_scheme",
                "expected a cflib URI such as 'mock://1', 'radio://0/80/2M/E7E7E7E7E7' or "
                "'udp://127.0.0.1:19850'",
            )
        return v


# --- the file ------------------------------------------------------------------------------


class MissionFile(_Table):
    """A mission file, ``format_version = 1``."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        title="groundstation mission",
        json_schema_extra={"$schema": "https://json-schema.org/draft/2020-12/schema"},
    )

    format_version: Literal[1] = Field(description="always 1")
    name: str = Field(
        min_length=1,
        max_length=MAX_NAME_CHARS,
        pattern=r"^[A-Za-z0-9._-]+$",
        description="letters, digits, '-', '_' or '.' (it becomes part of the log file name)",
    )
    description: str = Field(default="", max_length=MAX_DESCRIPTION_CHARS)
    uri: str = Field(
        default=DEFAULT_URI,
        min_length=1,
        max_length=MAX_URI_CHARS,
        description="a cflib URI such as 'mock://0', 'radio://0/80/2M/E7E7E7E7E7' or "
        "'udp://127.0.0.1:19850'; --uri overrides it",
    )
    command_mode: CommandMode = Field(
        default=CommandMode.THRUST,
        description="'thrust': send_setpoint, all axes ours; 'zdistance': the firmware "
        "holds the height",
    )
    trajectory: TrajectorySection
    controller: ControllerSection
    takeoff: TakeoffSection = TakeoffSection()
    landing: LandingSection = LandingSection()
    geofence: GeofenceSection
    limits: LimitsSection = LimitsSection()
    failsafe: FailsafeSection = FailsafeSection()
    vehicle: VehicleSection = VehicleSection()
    vehicles: Annotated[list[VehicleEntry], Field(min_length=1, max_length=MAX_VEHICLES)] | None = (
        Field(
            default=None,
            description="several vehicles, one [[vehicles]] entry each (replaces uri and "
            "[vehicle])",
        )
    )
    min_separation_m: Annotated[float, _number(0.0, 10.0, lo_open=True)] = Field(
        default=0.5,
        description="[m] with [[vehicles]]: the least distance between any two vehicles' "
        "planned paths (take-off, transit, track, landing) at the same time, and between "
        "their measured positions in flight (closer lands all)",
    )
    swarm: SwarmSection = SwarmSection()

    @model_validator(mode="after")
    def _one_way_to_name_vehicles(self) -> MissionFile:
        if self.vehicles is None:
            return self
        for key in ("uri", "vehicle"):
            if key in self.model_fields_set:
                raise PydanticCustomError(
                    "vehicles_and_single",
                    "'{key}' and [[vehicles]] are both given; with [[vehicles]], give each "
                    "vehicle's uri and thrust settings in its own entry",
                    {"key": key},
                )
        names = [v.name for v in self.vehicles]
        uris = [v.uri or f"mock://{i}" for i, v in enumerate(self.vehicles)]
        for what, values in (("name", names), ("uri", uris)):
            seen = {x for x in values if values.count(x) > 1}
            if seen:
                raise PydanticCustomError(
                    "vehicles_unique",
                    "vehicles {what} {dup} is used twice; give every vehicle its own {what}",
                    {"what": what, "dup": sorted(seen)[0]},
                )
        return self

    @field_validator("uri")
    @classmethod
    def _has_scheme(cls, v: str) -> str:
        if "://" not in v:
            raise PydanticCustomError(
                "uri_scheme",
                "expected a cflib URI such as 'mock://0', 'radio://0/80/2M/E7E7E7E7E7' or "
                "'udp://127.0.0.1:19850'",
            )
        return v
