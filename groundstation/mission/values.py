"""The validated mission as frozen values: what the flight loop, the simulator and the logs read.

:mod:`groundstation.mission.schema` describes the file;
:func:`groundstation.mission.load.parse_mission` turns a file that matches it into a
:class:`Mission` of these values (SI units, radians, numpy arrays for points, the
controller's own option type).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from groundstation.control.authority import ZAuthority, z_input_bounds
from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.model import TS
from groundstation.control.motor_lag import MOTOR_LAG_TARGET_S
from groundstation.core.command import CommandMode, ThrustMap
from groundstation.core.constants import CRAZYFLOW_MOTOR_TAU
from groundstation.core.thrust_map import ThrustCommandMap
from groundstation.trajectory import Trajectory, TrajectoryKind, VelocityReference

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class TrajectorySpec:
    """The reference to track during the track phase (groundstation.trajectory), world frame."""

    kind: TrajectoryKind
    trajectory: Trajectory  # p(t) = c + a ⊙ sin(ω ⊙ t + φ), 3D, with its velocity mode

    @property
    def duration_s(self) -> float:
        """[s] length of the track phase."""
        return self.trajectory.duration

    @property
    def velocity(self) -> VelocityReference:
        return self.trajectory.velocity_reference

    def sample(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions and reference velocities at t: two (len(t), 3) arrays [m], [m/s]."""
        t = np.asarray(t, dtype=float)
        return self.trajectory.position(t), self.trajectory.reference_velocity(t)

    def times(self, Ts: float = TS) -> NDArray[np.float64]:
        """The sample times of the track phase: t_k = k Ts, k < K = round(duration/Ts)."""
        return np.arange(self.trajectory.steps(Ts)) * Ts

    @property
    def start(self) -> NDArray[np.float64]:
        """(3,) [m, world] the reference position at t = 0."""
        return np.asarray(self.trajectory.position(0.0), dtype=float)


@dataclass(frozen=True)
class Geofence:
    """Axis-aligned box ``{p : lo ≤ p ≤ hi}`` the vehicle must stay in (world frame)."""

    lo: NDArray[np.float64]  # (3,) [m]
    hi: NDArray[np.float64]  # (3,) [m]

    def contains(self, p: NDArray[np.float64], margin: float = 0.0) -> bool:
        """True if p is inside the box shrunk by ``margin`` [m] on every side."""
        # Element by element on floats: the same comparisons as numpy's on (3,) arrays (a
        # NaN is outside), without the array temporaries (23 µs -> 1 µs measured per call;
        # the flight loop asks once per vehicle and tick).
        x, y, z = np.asarray(p, dtype=float).tolist()
        lo, hi = self.lo.tolist(), self.hi.tolist()
        return (
            lo[0] + margin <= x <= hi[0] - margin
            and lo[1] + margin <= y <= hi[1] - margin
            and lo[2] + margin <= z <= hi[2] - margin
        )

    def violation(self, p: NDArray[np.float64], margin: float = 0.0) -> str:
        """Which axis and side p is outside of, for the box shrunk by margin ('' inside)."""
        parts = []
        lo, hi = self.lo + margin, self.hi - margin
        for i, name in enumerate(AXES):
            if p[i] < lo[i]:
                parts.append(f"{name} = {p[i]:.3f} m < {lo[i]:.3f} m")
            elif p[i] > hi[i]:
                parts.append(f"{name} = {p[i]:.3f} m > {hi[i]:.3f} m")
        return ", ".join(parts)


@dataclass(frozen=True)
class TakeoffSpec:
    """Take off vertically to ``height_m``, fly to ``start`` and hold; the track begins there.

    A start away from the trajectory's t = 0 point makes the track phase begin
    with a step in the reference (initial convergence is part of the test, as
    in the paper's simulations).
    """

    height_m: float  # [m, world z]
    climb_speed: float  # [m/s] mean vertical speed of the take-off
    transit_speed: float  # [m/s] mean speed of the flight to the start point
    hold_s: float  # [s] hover at the start point before tracking
    start: NDArray[np.float64]  # (3,) [m, world]; the trajectory's t = 0 point by default


@dataclass(frozen=True)
class LandingSpec:
    """Descend at ``descent_speed`` to ``cutoff_height_m``, then stop the motors."""

    descent_speed: float  # [m/s]
    cutoff_height_m: float  # [m] motors stop below this height
    hold_s: float  # [s] hover at the end point before descending


@dataclass(frozen=True)
class Limits:
    """Hard bounds applied to every command before it is sent."""

    max_tilt_rad: float  # [rad] |roll|, |pitch|
    max_thrust_n: float  # [N] collective thrust, THRUST mode
    mass_kg: float  # [kg] vehicle mass used by the cascade (F_T = m (a_z + g))


@dataclass(frozen=True)
class FailsafeSpec:
    """When the flight is ended early (each ends in a landing or a motor stop)."""

    stale_pose_s: float  # [s] no new pose sample for this long → land
    low_battery_v: float  # [V] in flight, below this (filtered) → land
    min_preflight_battery_v: float  # [V] refuse to take off below this
    connect_timeout_s: float  # [s] bound on the connection (cflib's open_link has none)
    estimator_timeout_s: float  # [s] bound on the estimator convergence
    require_lighthouse: bool  # refuse to fly without Lighthouse data (radio:// only)
    geofence_margin_m: float  # [m] validation keeps the planned path this far inside
    blind_landing_s: float  # [s] blind landing: reduced thrust after the planned touchdown


@dataclass(frozen=True)
class ControllerSpec:
    """Which controller, with which design options."""

    kind: ControllerKind
    options: ControllerOptions
    latency_s: float | str = 0.0  # [s] input delay compensated; "auto": estimated at preflight


@dataclass(frozen=True)
class VehicleSpec:
    """What the ground station assumes about the vehicle it flies.

    A single-vehicle mission's ``[vehicle]``, or one ``[[vehicles]]`` entry's thrust settings.
    """

    thrust_map: ThrustMap = ThrustMap.COMPENSATED_21P  # how a thrust command becomes thrust
    calibrate_thrust: bool = True  # scale the map from the take-off hold (thrust mode)
    motor_lag_s: float = CRAZYFLOW_MOTOR_TAU["2.1+"]  # [s] thrust lag, command → thrust
    compensate_motor_lag: bool = True  # lead the thrust command over the lag (thrust mode)
    motor_lag_target_s: float = MOTOR_LAG_TARGET_S  # [s] the lag the compensation leaves
    z_authority: ZAuthority = ZAuthority.SYMMETRIC  # the z designs' input box (thrust mode)


@dataclass(frozen=True)
class SwarmSpec:
    """How the vehicles of a ``[[vehicles]]`` mission fly together."""

    executor: str = "auto"  # "auto" | "serial" | "pool": where the controllers run
    lost_link: str = "land-all"  # "land-all" | "continue": one vehicle's lost link


@dataclass(frozen=True)
class Mission:
    """A validated mission file."""

    name: str
    description: str
    uri: str
    trajectory: TrajectorySpec
    controller: ControllerSpec
    command_mode: CommandMode
    takeoff: TakeoffSpec
    landing: LandingSpec
    geofence: Geofence
    limits: Limits
    failsafe: FailsafeSpec
    vehicle: VehicleSpec = VehicleSpec()
    source_text: str = field(default="", repr=False)  # the TOML text, for the log
    source_path: str = ""
    vehicles: tuple[VehiclePlan, ...] = ()  # [[vehicles]]: one each; () for one vehicle
    min_separation_m: float = 0.0  # [m] least planned distance between two vehicles
    swarm: SwarmSpec = SwarmSpec()


def vehicle_z_bounds(mission: Mission, scale: float = 1.0) -> tuple[float, float] | None:
    """The z input box [m/s²] of ``mission``'s vehicle with its thrust map scaled by
    ``scale`` (:func:`groundstation.control.authority.z_input_bounds`: thrust from 0 to
    ``min(limits.max_thrust_n, the map's ceiling)``); None: the paper's box, and always in
    z-distance mode, where the firmware holds z (docs/control.md#vehicle-input-bounds)."""
    if mission.command_mode is not CommandMode.THRUST:
        return None
    ceiling = ThrustCommandMap(mission.vehicle.thrust_map).with_scale(scale).ceiling_n
    f_max = min(mission.limits.max_thrust_n, ceiling)
    return z_input_bounds(f_max, mission.limits.mass_kg, mission.vehicle.z_authority)


def with_vehicle_z_bounds(mission: Mission) -> Mission:
    """``mission`` with its controller designed on its vehicle's z input box (ŝ = 1)."""
    c = mission.controller
    options = replace(c.options, z_input_bounds=vehicle_z_bounds(mission))
    return replace(mission, controller=replace(c, options=options))


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle of a several-vehicle mission: its name, where it stands, what it flies.

    ``mission`` is this vehicle's own single-vehicle :class:`Mission` (its URI, its
    trajectory ``p(t + time_shift_s) + offset``, its controller, the shared take-off,
    landing, geofence, limits and failsafes), so each vehicle can be planned and flown as
    one mission is.
    """

    name: str
    ground: NDArray[np.float64]  # (3,) [m, world] the planned take-off point on the floor
    mission: Mission

    @property
    def uri(self) -> str:
        return self.mission.uri
