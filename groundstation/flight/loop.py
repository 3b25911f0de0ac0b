"""The timed 100 Hz flight loop and the phase sequence around it.

Phases: connect (bounded timeout) → preflight (battery, Lighthouse,
estimator reset and convergence) → arm → take off → go to start → track →
land → disarm → close.

What happens when is decided by the pure state machine
(groundstation.flight.machine: states, transitions, the failsafe priority
table); this module only sleeps, reads, steps the machine, carries out its
action and logs. Each tick ``k`` starts at its deadline ``d_k`` (deadline
scheduling: ``d_{k+1} = d_k + Ts``, never ``sleep(Ts)``): read the latest pose,
the battery, the link and the vehicle's supervisor bits, step the machine,
then (when it says fly) step the axis controllers on their preview windows
``R_k = plan[k : k + N]``, run the cascade (accelerations → roll, pitch,
thrust; docs/control.md#3d-cascade) and send the command, all inside ``[d_k, d_{k+1})``. A
tick that ends after ``d_{k+1}`` is an overrun: it is counted, logged, and
the missed deadlines are skipped (the reference index advances with them, so
the reference never lags wall time and nothing is sent twice in a burst).
The period error ``(t_k - t_{k-1}) - Ts`` of the tick start times measures
the jitter. Compute time is measured with ``time.perf_counter`` even on a
lock-step clock.

One loop flies one vehicle or several (:func:`run_ticks` over a list of
:class:`FlightLoop`; several vehicles add their rules of landing all,
groundstation.flight.swarm): each vehicle's part of a tick is
:meth:`FlightLoop.decide`, :meth:`FlightLoop.control`, :meth:`FlightLoop.send`
and :meth:`FlightLoop.record`, the one place that decides what a vehicle does.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NoReturn, Protocol, runtime_checkable

import numpy as np

from groundstation.control.authority import ZAuthority
from groundstation.control.cascade import spatial_attitude_thrust
from groundstation.control.controller import ControlOutput
from groundstation.control.interruptible import DesignCancelled
from groundstation.control.model import TS, Axis, axis_model
from groundstation.control.motor_lag import MotorLagCompensator
from groundstation.core.clock import Clock
from groundstation.core.command import Command, CommandMode
from groundstation.core.constants import GRAVITY, Z_ORIGIN_HEIGHT
from groundstation.core.errors import FlightError
from groundstation.core.thrust_map import ThrustCommandMap, reported_thrust
from groundstation.drivers.base import (
    Cancelled,
    Driver,
    LinkLostError,
    PoseSample,
    PreflightInfo,
    VehicleStatus,
)
from groundstation.drivers.conventions import yaw_from_quaternion
from groundstation.flight.failsafe import (
    BatteryFilter,
    FailsafeEvent,
    FailsafeReason,
    Response,
    SafetyController,
)
from groundstation.flight.machine import (
    ARM_CONFIRM_S,
    Action,
    ActionKind,
    ArmDone,
    Connected,
    FlightState,
    Mode,
    PreflightDone,
    Tick,
    completed,
    initial_state,
    preflight_problems,
    start,
    step,
)
from groundstation.flight.phases import Phase, ReferencePlan, mission_plan
from groundstation.flight.realtime import promote_current_thread
from groundstation.flight.thrust_calibration import (
    CalibrationStatus,
    ThrustCalibration,
    ThrustMapCheck,
    check_thrust_map,
    estimate_thrust_scale,
)
from groundstation.flight.z_authority import selection
from groundstation.metrics import TimingStats
from groundstation.mission import Mission
from groundstation.records import AxisStep, StepRecord

logger = logging.getLogger(__name__)

AXES = (Axis.X, Axis.Y, Axis.Z)
_OFFSET = np.array([0.0, 0.0, Z_ORIGIN_HEIGHT])  # world → axis coordinates
YAW_GAIN = 1.0  # [1/s] ψ̇̄ = -k ψ keeps the heading at 0
YAW_RATE_MAX = math.radians(90.0)  # [rad/s]
GC_EVERY = 50  # ticks between collections of the young generations during a flight
FRESH_POSE_S = 0.03  # [s] the first tick waits for a pose this young (3 log periods)
FRESH_WAIT_S = 0.5  # [s] beyond stale_pose_s, longest wait for it
TICK_SWITCH_S = 0.02  # [s] the interpreter's switch interval inside a tick (run_ticks)


class FlightLog(Protocol):
    """What the loop writes to (groundstation.flightlog.FlightLogWriter satisfies it)."""

    def write_step(self, record: StepRecord) -> None: ...

    def event(self, t: float, level: str, text: str) -> None: ...


class AxisRunner(Protocol):
    """Axis controllers bound to a reference buffer (groundstation.axis_pool.AxisSet)."""

    axes: tuple[Axis, ...]

    def step(self, states: np.ndarray, k: int) -> tuple[ControlOutput, ...]:
        """states: (n_axes, 2) [m, m/s]; k: buffer row of the current sample (plan.row)."""
        ...


CEILING_TOLERANCE = 1.01
"""A ``limits.max_thrust_n`` more than 1 % above the vehicle's ceiling is a warning."""


@runtime_checkable
class TrackDelegate(Protocol):
    """A runner that hands the track to another controller (the vehicle's own position
    loop: groundstation.flight.onboard.OnboardTrack)."""

    def ticks(self, state: FlightState, ticks: int) -> int:
        """The periods the machine advances on this tick (``ticks``: the clock's)."""
        ...

    def outputs(self, action: Action) -> tuple[ControlOutput, ...] | None:
        """The axes' outputs of this flying tick, or None: the runner's step gives them."""
        ...

    def release(self) -> None:
        """Take the vehicle back (an action that does not fly the nominal plan, the end)."""
        ...

    def bind(self, event: Callable[[str, str], None]) -> None:
        """Where its events go (level, text): the flight log."""
        ...


class SafetyAxes:
    """The failsafe landing's controllers: the safety LQR of each axis on a landing plan."""

    def __init__(
        self, axes: tuple[Axis, ...], plan: ReferencePlan, controllers: dict[Axis, SafetyController]
    ) -> None:
        self.axes = axes
        self._ctrl = [controllers[a] for a in axes]
        self._bufs = [plan.buffers[AXES.index(a)] for a in axes]

    def step(self, states: np.ndarray, k: int) -> tuple[ControlOutput, ...]:
        return tuple(
            c.step(states[i], b[k : k + 1])
            for i, (c, b) in enumerate(zip(self._ctrl, self._bufs, strict=True))
        )


@dataclass(frozen=True)
class StatusSnapshot:
    """What the live terminal status shows, once per tick."""

    t: float  # [s] run time
    phase: str
    position_error_m: float  # ‖p - p̄‖ [m]
    interpolation: dict[str, float]  # axis → c
    compute_ms: float  # [ms] this tick's cascade
    battery_v: float  # [V]
    control_actions: int  # N_s so far
    overruns: int


@dataclass
class LoopStats:
    """Counters and timing the loop accumulates."""

    control_actions: int = 0  # N_s over the whole flight
    track_actions: int = 0  # N_s over the track phase
    overruns: int = 0
    skipped_deadlines: int = 0
    thrust_limited: int = 0  # track ticks whose thrust command was at the vehicle's ceiling
    setpoints_superseded: int = 0  # replaced by a newer command before the link took them
    period_errors_s: list[float] = field(default_factory=list)  # (t_k - t_{k-1}) - Ts

    def jitter(self) -> TimingStats:
        """Statistics of |period error| (``count``: the periods measured)."""
        return TimingStats.from_seconds(np.abs(np.asarray(self.period_errors_s, dtype=float)))


def note_superseded(stats: LoopStats, driver: Driver, event: Callable[[str, str], None]) -> None:
    """Copy the driver's count of superseded setpoints into ``stats``; log it when any were."""
    stats.setpoints_superseded = driver.setpoints_superseded()
    if stats.setpoints_superseded:
        event(
            "warning",
            f"{stats.setpoints_superseded} setpoints superseded before the link took them "
            "(the radio was busy; a newer setpoint went instead, docs/radio.md)",
        )


@dataclass(frozen=True)
class FlightResult:
    """How a flight ended."""

    completed: bool  # the whole track flown, no failsafe, landed (machine.completed)
    failsafe: FailsafeEvent | None
    records: list[StepRecord]  # every tick of every phase
    stats: LoopStats
    preflight: PreflightInfo | None
    phases_reached: tuple[str, ...]
    battery_v: float  # [V] last filtered value
    final_mode: str = ""  # the machine's last state (done, stopped)
    thrust_calibration: ThrustCalibration | None = None  # from the hold (thrust mode)
    thrust_limit_n: float = math.nan  # [N] the thrust limit in force at the end (thrust mode)
    motor_lag_gain: float = math.nan  # κ of the motor-lag compensation (NaN: off)
    thrust_map_check: ThrustMapCheck | None = None  # the map against the motor reports
    # [m/s²] (u_lo, u_hi) of the z design flown at the end (None: the paper's ±u_max)
    z_input_bounds: tuple[float, float] | None = None

    def track_records(self) -> list[StepRecord]:
        return [r for r in self.records if r.phase == Phase.TRACK.value]


class Interrupt:
    """A flag set from a signal handler; counts how often it was raised and by what.

    ``source`` names the first signal for messages ("Ctrl-C" for SIGINT,
    "SIGTERM"); SIGTERM and SIGINT are handled alike.
    """

    def __init__(self) -> None:
        self._event = threading.Event()
        self.count = 0
        self.source = "Ctrl-C"

    def set(self, source: str = "Ctrl-C") -> None:
        if self.count == 0:
            self.source = source
        self.count += 1
        self._event.set()

    def is_set(self) -> bool:
        # No wait() here: a signal handler runs on the main thread, and an Event.wait of
        # the main thread interrupted inside its lock would deadlock the handler's set().
        return self._event.is_set()


def _box(bounds: tuple[float, float] | None) -> str:
    u_max = axis_model(Axis.Z).u_max
    lo, hi = (-u_max, u_max) if bounds is None else bounds
    return f"[{lo:.2f}, {hi:.2f}]"


def controlled_axes(mode: CommandMode) -> tuple[Axis, ...]:
    """The axes our controllers fly: x, y, z in thrust mode; x, y in z-distance mode."""
    return AXES if mode is CommandMode.THRUST else (Axis.X, Axis.Y)


def _axis_states(pose: PoseSample, axes: tuple[Axis, ...]) -> np.ndarray:
    """(n_axes, 2) [m, m/s] axis states of the controlled axes (z: height - 1.25 m)."""
    out = np.empty((len(axes), 2))
    for i, a in enumerate(axes):
        j = AXES.index(a)
        out[i, 0] = pose.position[j] - _OFFSET[j]
        out[i, 1] = pose.velocity[j]
    return out


class FlightLoop:
    """Runs one mission on a connected, armed driver: take off → track → land."""

    def __init__(
        self,
        *,
        mission: Mission,
        driver: Driver,
        clock: Clock,
        runner: AxisRunner,
        horizon: int,
        log: FlightLog,
        t0: float,
        interrupt: Interrupt | None = None,
        status: Callable[[StatusSnapshot], None] | None = None,
        Ts: float = TS,
    ) -> None:
        self.mission = mission
        self.driver = driver
        self.clock = clock
        self.runner = runner
        self.horizon = horizon
        self.log = log
        self.t0 = t0
        self.interrupt = interrupt or Interrupt()
        self.status = status
        self.Ts = Ts
        self.stats = LoopStats()
        self.records: list[StepRecord] = []
        self._hold: list[StepRecord] = []  # see _keep_hold
        self.failsafe: FailsafeEvent | None = None
        self.battery = BatteryFilter(Ts=Ts)
        self.phases_reached: list[str] = []
        self.controlled = controlled_axes(mission.command_mode)
        self.delegate = runner if isinstance(runner, TrackDelegate) else None
        if self.delegate is not None:
            self.delegate.bind(self._event)
        self.thrust_calibration: ThrustCalibration | None = None
        # [m/s²] the input box of the z design stepped (None: the paper's)
        self.z_input_bounds = mission.controller.options.z_input_bounds
        self._lead_floor_n = self._lead_floor()
        self._calibrate = (
            mission.vehicle.calibrate_thrust and mission.command_mode is CommandMode.THRUST
        )
        veh = mission.vehicle
        thrust_mode = mission.command_mode is CommandMode.THRUST
        # The driver's map, mirrored for its ceiling (the firmware's 60 000 counts in newtons,
        # times the calibration scale): no command asks for more than the vehicle can give.
        self.thrust_map = ThrustCommandMap(veh.thrust_map)
        self._limit_of: ThrustCommandMap | None = None  # the map _limit_n was computed for
        self._limit_n = math.nan
        self.motor_lag = (
            MotorLagCompensator(veh.motor_lag_s, veh.motor_lag_target_s, Ts)
            if thrust_mode and veh.compensate_motor_lag and veh.motor_lag_s > 0.0
            else None
        )
        self._ceiling_told = not thrust_mode
        self._map_check_pending = thrust_mode
        self._motor_thrust: list[tuple[float, float]] = []  # (t [s, flight clock], [N])
        self.thrust_map_check: ThrustMapCheck | None = None
        # Designed now, not when a failsafe fires: a DARE per axis (cold: ~25 ms measured)
        # inside the tick that starts a landing would overrun it.
        preset = mission.controller.options.preset
        self.safety = {
            a: SafetyController(
                a.value, preset, input_bounds=self.z_input_bounds if a is Axis.Z else None
            )
            for a in self.controlled
        }
        # The tick's part (prepare, then run_ticks): the machine's state, the controllers
        # flying now (the runner, the safety LQRs of a failsafe landing; None: the pool's),
        # this tick's pose, whether the motors still run.
        self.state = replace(initial_state(mission, Ts), mode=Mode.TAKEOFF)
        self.current: AxisRunner | None = runner
        self.pose: PoseSample | None = None
        self.active = False

    # -- helpers ------------------------------------------------------------------------
    def _lead_floor(self) -> float:
        """[N] the least thrust the motor-lag lead sends: the z design's least, ``m (g +
        u_lo)`` (docs/plants.md#motor-lag-compensation); 0 with ``z_authority = "paper"``."""
        if self.mission.vehicle.z_authority is ZAuthority.PAPER:
            return 0.0
        u_lo = axis_model(Axis.Z, input_bounds=self.z_input_bounds).u_lo
        return max(0.0, self.mission.limits.mass_kg * (GRAVITY + u_lo))

    def _t(self) -> float:
        return self.clock.now() - self.t0

    def _event(self, level: str, text: str) -> None:
        logger.info("%s: %s", level, text)
        self.log.event(self._t(), level, text)

    def _enter(self, phase: str) -> None:
        if not self.phases_reached or self.phases_reached[-1] != phase:
            self.phases_reached.append(phase)
            self._event("info", f"phase {phase}")

    def thrust_limit_n(self) -> float:
        """[N] the thrust limit of every command: ``limits.max_thrust_n`` or the vehicle's
        ceiling through the (calibrated) map, whichever is lower."""
        if self._limit_of is not self.thrust_map:  # computed once per map (the ceiling's
            self._limit_of = self.thrust_map  # fit costs microseconds a tick otherwise)
            self._limit_n = min(self.mission.limits.max_thrust_n, self.thrust_map.ceiling_n)
        return self._limit_n

    def _tell_ceiling(self) -> None:
        self._ceiling_told = True
        lim = self.mission.limits.max_thrust_n
        ceiling = self.thrust_map.ceiling_n
        if lim > CEILING_TOLERANCE * ceiling:  # not for a limit that is the ceiling rounded
            self._event(
                "warning",
                f"limits.max_thrust_n = {lim:g} N is above the {ceiling:.3f} N the vehicle "
                f"gives at the firmware's thrust cap (thrust map "
                f"{self.mission.vehicle.thrust_map.value}, scale {self.thrust_map.scale:.3f}): "
                f"thrust commands are limited to {ceiling:.3f} N",
            )

    def _send(self, command: Command | None) -> bool:
        """Send (None = stop motors); False if the link is lost."""
        try:
            if command is None:
                if self.motor_lag is not None:
                    self.motor_lag.stopped()
                self.driver.stop_motors()
            else:
                self.driver.send(command)
        except LinkLostError:
            return False
        return True

    def _command(
        self,
        outputs: dict[Axis, ControlOutput],
        pose: PoseSample,
        ref_z: float,
        *,
        track: bool = False,
    ) -> Command:
        lim = self.mission.limits
        a = [outputs[ax].u if ax in outputs else 0.0 for ax in AXES]
        yaw = yaw_from_quaternion(*pose.quaternion)
        f_max = self.thrust_limit_n()
        att = spatial_attitude_thrust(
            a[0],
            a[1],
            a[2],
            yaw=yaw,
            mass=lim.mass_kg,
            max_tilt=lim.max_tilt_rad,
            f_max=f_max,
        )
        yaw_rate = max(-YAW_RATE_MAX, min(YAW_RATE_MAX, -YAW_GAIN * yaw))
        if self.mission.command_mode is CommandMode.THRUST:
            thrust = att.thrust
            if self.motor_lag is not None:
                # not below the z design's least thrust (unless the cascade asks for less)
                thrust = self.motor_lag.command(thrust, f_max, min(self._lead_floor_n, thrust))
            if track and thrust >= f_max:
                self.stats.thrust_limited += 1
            return Command(CommandMode.THRUST, att.roll, att.pitch, yaw_rate, thrust, math.nan)
        return Command(CommandMode.ZDISTANCE, att.roll, att.pitch, yaw_rate, math.nan, ref_z)

    def _hold_records(self) -> list[StepRecord]:
        """The hold before the track: the trailing transit ticks with a zero reference
        velocity that sent a command and saw a velocity (kept as they are recorded)."""
        return list(self._hold)

    def _keep_hold(self, r: StepRecord) -> None:
        """Follow the trailing run of transit ticks with a zero reference velocity (the
        thrust map check and the calibration read it at the first track tick: walking the
        records back then cost 0.4 ms a vehicle, all vehicles on the same tick)."""
        if r.phase != Mode.TRANSIT.value or np.any(r.reference_velocity != 0.0):
            self._hold.clear()
        elif r.command is not None and np.all(np.isfinite(r.velocity)):
            self._hold.append(r)

    def _note_motor_report(self) -> None:
        """Before the track (thrust mode): keep each new motor report as its thrust."""
        rep = self.driver.motor_report()
        if rep is None or (self._motor_thrust and self._motor_thrust[-1][0] == rep.t):
            return
        kind = self.mission.vehicle.thrust_map
        self._motor_thrust.append((rep.t - self.t0, reported_thrust(kind, rep.pwm, rep.vbat)))

    def _check_thrust_map(self) -> None:
        """At the first track tick: the map against the vehicle's motor reports over the
        hold (docs/plants.md#thrust-map-check)."""
        self._map_check_pending = False
        hold = self._hold_records()
        if not hold:
            return
        t0 = hold[0].t
        check = check_thrust_map(
            [f for t, f in self._motor_thrust if t >= t0],
            [r.command.thrust for r in hold],  # type: ignore[union-attr]
        )
        self._motor_thrust.clear()
        if check is None:
            return
        self.thrust_map_check = check
        verdict = (
            "the firmware reads the commands as the map does"
            if check.ok
            else f"the map does not match the firmware: check [vehicle] thrust_map "
            f"(now {self.mission.vehicle.thrust_map.value}) and the propellers"
        )
        self._event(
            "info" if check.ok else "warning",
            f"thrust map check: the vehicle's motors report {check.ratio:.3f} x the mapped "
            f"thrust over the hold ({check.samples} reports); {verdict}",
        )

    def _calibrate_thrust(self) -> None:
        """At the first track tick: the thrust scale from the hold before it (the trailing
        transit ticks with a zero reference velocity), applied to the driver's map."""
        self._calibrate = False
        hold = self._hold_records()
        q = np.array([r.quaternion for r in hold]).reshape(-1, 4)
        cal = estimate_thrust_scale(
            [r.t for r in hold],
            [r.command.thrust for r in hold],  # type: ignore[union-attr]
            [r.velocity[2] for r in hold],
            1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2),
            self.mission.limits.mass_kg,
            motor_tau_s=self.mission.vehicle.motor_lag_s,
        )
        self.thrust_calibration = cal
        if cal.status is CalibrationStatus.INSUFFICIENT:
            self._event(
                "warning",
                f"thrust calibration: {cal.samples} hold samples over "
                f"{cal.window_s:.2f} s are too few; the thrust map is unchanged",
            )
            return
        self.driver.scale_thrust_map(cal.scale)
        self.thrust_map = self.thrust_map.with_scale(cal.scale)
        self._ceiling_told = False  # the ceiling moved with the scale
        level = "info" if cal.status is CalibrationStatus.OK else "warning"
        self._event(
            level,
            f"thrust calibration: the vehicle gives {cal.raw_scale:.3f} x the "
            f"mapped thrust over a {cal.window_s:.2f} s hold; map scaled by "
            f"{cal.scale:.3f} ({cal.status.value})",
        )
        self._select_z_design(cal.scale)

    def _select_z_design(self, scale: float) -> None:
        """After the calibration: the z design (designed before the flight) whose input box
        the calibrated vehicle can realise (groundstation.flight.z_authority)."""
        choices = getattr(self.runner, "choices", None)
        if Axis.Z not in self.controlled or choices is None or len(choices(Axis.Z)) < 2:
            return
        index, chosen, wanted = selection(choices(Axis.Z), self.mission, scale)
        self.runner.select(Axis.Z, index)  # type: ignore[attr-defined]
        self.safety[Axis.Z].bound(wanted)
        self.z_input_bounds = chosen
        self._lead_floor_n = self._lead_floor()
        self._event(
            "info",
            f"z design for the calibrated thrust: input box {_box(chosen)} m/s² "
            f"(the vehicle gives {_box(wanted)})",
        )

    def _apply(self, action: Action) -> None:
        """Log what the machine decided (events; the first failsafe is the flight's)."""
        for ev in action.failsafes:
            if self.failsafe is None:
                self.failsafe = ev
        for level, text in action.events:
            self._event(level, text)

    # -- one vehicle's part of a tick ---------------------------------------------------
    # The timed loop (run_ticks) calls these for every vehicle it flies, one vehicle or
    # several: this is the one place that decides what a vehicle does on a tick.
    def prepare(self, state: FlightState, plan: ReferencePlan, *, pooled: bool = False) -> None:
        """Ready to fly ``plan`` from ``state`` (armed); ``pooled``: a vehicle pool steps the
        nominal plan's controllers (:meth:`control` is given their outputs)."""
        self.state = start(state, plan)
        self.current = None if pooled else self.runner
        self.active = True
        self.pose = None
        if not pooled and tuple(self.runner.axes) != tuple(self.controlled):
            raise ValueError(
                f"runner axes {self.runner.axes} differ from the controlled axes {self.controlled}"
            )

    def decide(self, t_run: float, ticks: int, swarm: str | None = None) -> tuple[Tick, Action]:
        """Read this vehicle's inputs (pose: :attr:`pose`, read at the tick's start) and step
        its machine; ``ticks``: periods since the previous tick; ``swarm``: why all land."""
        d = self.driver
        if self.delegate is not None:
            ticks = self.delegate.ticks(self.state, ticks)
        inputs = Tick(
            t=t_run,
            now=self.clock.now(),
            ticks=ticks,
            pose=self.pose,
            battery_v=self.battery.update(d.battery_v()),
            link_lost=d.link_lost(),
            interrupts=self.interrupt.count if self.interrupt.is_set() else 0,
            interrupt_source=self.interrupt.source,
            vehicle=d.vehicle_status(),
            swarm=swarm,
        )
        self.state, action = step(self.state, inputs)
        self._apply(action)
        if self.delegate is not None and action.kind is not ActionKind.FLY:
            self.delegate.release()
        if action.kind is ActionKind.FLY and action.new_plan:
            self.current = SafetyAxes(self.controlled, action.plan, self.safety)
        return inputs, action

    def wants_pool(self, action: Action) -> bool:
        """This flying tick's nominal controllers run in the vehicle pool."""
        return action.kind is ActionKind.FLY and self.current is None

    def axis_states(self) -> np.ndarray:
        """(n_axes, 2) [m, m/s] of the controlled axes from this tick's pose."""
        assert self.pose is not None  # a flying tick has a pose
        return _axis_states(self.pose, self.controlled)

    def control(
        self,
        inputs: Tick,
        action: Action,
        states: np.ndarray | None = None,
        pooled: tuple[ControlOutput, ...] | str | None = None,
    ) -> tuple[Action, Command | None, tuple[AxisStep, ...]]:
        """The command of this tick and what each axis did (a flying tick: the controllers
        on ``action.plan`` at ``action.k``, the cascade; any other: the machine's command).
        ``states``: :meth:`axis_states` if already taken; ``pooled``: the pool's outputs (or
        its error) for a pooled vehicle. A controller that raises or gives a non-finite
        input is the controller failsafe: the machine lands with the safety LQRs, now."""
        if action.kind is not ActionKind.FLY:
            return action, action.command, ()
        if states is None:
            states = self.axis_states()
        pose = self.pose
        assert pose is not None
        if self._calibrate and action.mode is Mode.TRACK:
            self._calibrate_thrust()  # before the step: it may select the z design
        try:
            if self.current is None:
                if isinstance(pooled, str) or pooled is None:
                    raise RuntimeError(pooled or "vehicle pool: no outputs for this vehicle")
                outputs = pooled
            else:
                delegated = None
                if self.delegate is not None:
                    delegated = self.delegate.outputs(action)
                outputs = (
                    delegated
                    if delegated is not None
                    else self.current.step(states, action.plan.row(action.k))
                )
            bad = [
                a.value
                for a, o in zip(self.controlled, outputs, strict=True)
                if not math.isfinite(o.u)
            ]
            if bad:
                raise FloatingPointError(f"non-finite input on axis {', '.join(bad)}")
        except Exception as exc:  # noqa: BLE001 - any controller failure lands
            failed = replace(inputs, ticks=0, controller_error=f"{type(exc).__name__}: {exc}")
            self.state, action = step(self.state, failed)
            self._apply(action)
            self.current = SafetyAxes(self.controlled, action.plan, self.safety)
            outputs = self.current.step(states, action.plan.row(action.k))
        if self._map_check_pending:
            if action.mode is Mode.TRACK:
                self._check_thrust_map()
            else:
                self._note_motor_report()
        if not self._ceiling_told:
            self._tell_ceiling()
        plan, k = action.plan, action.k
        command = self._command(
            dict(zip(self.controlled, outputs, strict=True)),
            pose,
            float(plan.positions[k, 2]),
            track=action.mode is Mode.TRACK,
        )
        axes_steps = tuple(
            AxisStep(
                axis=a,
                state=states[i],
                reference=np.array(plan.buffers[AXES.index(a)][plan.row(k)]),
                output=outputs[i],
            )
            for i, a in enumerate(self.controlled)
        )
        return action, command, axes_steps

    def stop(self) -> None:
        """The machine stopped the motors: send the stop, no more ticks."""
        self._send(None)
        self.active = False

    def send(self, inputs: Tick, action: Action, command: Command | None) -> bool:
        """Send this tick's command and count it; False: the link was lost while sending
        (the machine stopped the motors, no more ticks)."""
        self._enter(action.mode.value)
        if not self._send(command):
            lost = replace(inputs, ticks=0, link_lost="link lost while sending a setpoint")
            self.state, action = step(self.state, lost)
            self._apply(action)
            self.active = False
            return False
        if command is not None:
            self.stats.control_actions += 1
            if action.mode is Mode.TRACK:
                self.stats.track_actions += 1
        return True

    def record(
        self,
        inputs: Tick,
        action: Action,
        command: Command | None,
        axes_steps: tuple[AxisStep, ...],
        *,
        compute_s: float,
        period_s: float,
        overrun: bool,
    ) -> None:
        """Log this tick's step (and show it); a stopping action was this vehicle's last."""
        shown = self.state.last_pose
        kr = min(action.k, action.plan.length - 1)
        ref_p = action.plan.positions[kr]
        record = StepRecord(
            t=inputs.t,
            phase=action.mode.value,
            position=np.array(shown.position) if shown is not None else np.full(3, np.nan),
            velocity=np.array(shown.velocity) if shown is not None else np.full(3, np.nan),
            quaternion=np.array(shown.quaternion)
            if shown is not None
            else np.array([0.0, 0.0, 0.0, 1.0]),
            reference_position=np.array(ref_p),
            reference_velocity=np.array(action.plan.velocities[kr]),
            axes=axes_steps,
            command=command,
            compute_s=compute_s,
            period_s=period_s,
            overrun=overrun,
        )
        self.records.append(record)
        if self._map_check_pending or self._calibrate:
            self._keep_hold(record)
        self.log.write_step(record)
        if self.status is not None:
            err = float(np.linalg.norm(shown.position - ref_p)) if shown is not None else math.nan
            self.status(
                StatusSnapshot(
                    t=inputs.t,
                    phase=action.mode.value,
                    position_error_m=err,
                    interpolation={s.axis.value: s.output.c for s in axes_steps},
                    compute_ms=compute_s * 1e3,
                    battery_v=inputs.battery_v,
                    control_actions=self.stats.control_actions,
                    overruns=self.stats.overruns,
                )
            )
        if action.kind is ActionKind.STOP:
            self.active = False

    # -- the loop -----------------------------------------------------------------------
    def run(self, plan: ReferencePlan, state: FlightState | None = None) -> FlightState:
        """Fly ``plan`` (take off → … → land) tick by tick; returns once the motors are off.

        ``state``: the machine's state after arming (default: a fresh one, armed).
        The timed loop is :func:`fly_loops` with this one vehicle.
        """
        if state is None:
            state = replace(initial_state(self.mission, self.Ts), mode=Mode.TAKEOFF)
        self.prepare(state, plan)
        try:
            fly_loops([self], self.clock, self.t0, TickStats(), Ts=self.Ts)
        finally:
            if self.delegate is not None:
                self.delegate.release()
        return self.state


@dataclass
class TickStats:
    """The timed loop's own timing (a tick covers every vehicle flown in it)."""

    ticks: int = 0
    overruns: int = 0
    skipped_deadlines: int = 0
    compute_s: list[float] = field(default_factory=list)  # [s] per tick, all vehicles
    period_errors_s: list[float] = field(default_factory=list)  # (t_k - t_{k-1}) - Ts

    def compute(self) -> TimingStats:
        return TimingStats.from_seconds(self.compute_s)

    def jitter(self) -> TimingStats:
        return TimingStats.from_seconds(np.abs(np.asarray(self.period_errors_s, dtype=float)))


class VehiclesPool(Protocol):
    """Steps the nominal controllers of several vehicles (groundstation.flight.vehicle_pool)."""

    def step(
        self, requests: Sequence[tuple[int, np.ndarray, int]]
    ) -> dict[int, tuple[ControlOutput, ...] | str]: ...


class TickRules(Protocol):
    """What several vehicles add to a tick: why all of them land (groundstation.flight.swarm)."""

    reason: str | None  # why all land, once decided (sticky), None until then

    def before(self, loops: Sequence[FlightLoop]) -> None:
        """At the tick's start, poses read (the separation of every pair)."""
        ...

    def decided(self, loop: FlightLoop, action: Action) -> None:
        """After one vehicle's machine stepped."""
        ...

    def lost(self, loop: FlightLoop) -> None:
        """One vehicle's link was lost while sending."""
        ...


def fly_loops(
    loops: Sequence[FlightLoop],
    clock: Clock,
    t0: float,
    stats: TickStats,
    *,
    pool: VehiclesPool | None = None,
    rules: TickRules | None = None,
    event: Callable[[str, str], None] | None = None,
    Ts: float = TS,
) -> None:
    """Fly every prepared loop (:meth:`FlightLoop.prepare`) until all motors are off.

    Under --realtime the control thread goes above the flight's other threads (they exist
    by now). The cyclic garbage collector is paused for the flight: a full collection over
    everything a flight keeps (records, TOCs, designs) was measured to stall one controller
    step by 63 ms. Objects alive at take-off are frozen (never scanned again; freezing is a
    list splice, no scan) and the young generations are collected every ``GC_EVERY``
    ticks, after the commands went out. The flight's one full collection is before arming
    (:func:`run_mission`): it holds the interpreter lock, so cflib's receive threads stop
    with it (0.14 s measured on a loaded machine over UDP), which inside the take-off made
    the pose look stale. The first tick still waits until every pose is fresh
    (:func:`_await_fresh_poses`), whatever delayed it. ``event(level, text)``: where a
    refused promotion is told (default: the first vehicle's log).
    """
    refused = promote_current_thread()
    if refused is not None:
        (event or loops[0]._event)("warning", refused)
    enabled = gc.isenabled()
    switch_interval = sys.getswitchinterval()
    gc.freeze()
    gc.disable()
    try:
        _await_fresh_poses(loops, clock, loops[0].mission.failsafe.stale_pose_s)
        run_ticks(loops, clock, t0, stats, pool=pool, rules=rules, Ts=Ts)
    finally:
        sys.setswitchinterval(switch_interval)
        gc.unfreeze()
        if enabled:
            gc.enable()


def _await_fresh_poses(loops: Sequence[FlightLoop], clock: Clock, stale_s: float) -> None:
    """Wait (flight clock, at most ``stale_s`` + FRESH_WAIT_S) until every vehicle's pose is
    younger than FRESH_POSE_S (or its link is lost); the first tick then judges staleness as
    usual."""
    end = clock.now() + stale_s + FRESH_WAIT_S
    while True:
        fresh = True
        for loop in loops:
            d = loop.driver
            pose = d.latest_pose()
            if d.link_lost() is None and (pose is None or d.clock.now() - pose.t > FRESH_POSE_S):
                fresh = False
                break
        now = clock.now()
        if fresh or now >= end or loops[0].interrupt.is_set():
            return
        clock.sleep_until(min(end, now + 0.002))


def run_ticks(
    loops: Sequence[FlightLoop],
    clock: Clock,
    t0: float,
    stats: TickStats,
    *,
    pool: VehiclesPool | None = None,
    rules: TickRules | None = None,
    Ts: float = TS,
) -> None:
    """The timed loop: sleep to the deadline, then for every vehicle still flying read its
    pose, step its machine, run its controllers (here, or one round trip to the pool for all
    pooled ones), send, and log; until every vehicle's motors are off.

    ``loops[i]`` is vehicle ``i`` (its index in the pool); ``clock`` is the one the
    deadlines are on (run time ``t = clock.now() - t0``); ``rules``: several vehicles' rules
    of landing all. The tick's compute (all vehicles) and the overrun flag are shared.
    """
    index = {id(loop): i for i, loop in enumerate(loops)}
    deadline = clock.now()
    t_prev = math.nan
    ticks = 0
    between = sys.getswitchinterval()
    while True:
        active = [loop for loop in loops if loop.active]
        if not active:
            sys.setswitchinterval(between)
            return
        sys.setswitchinterval(between)
        clock.sleep_until(deadline)
        # The tick's work keeps the interpreter lock: a thread that wants it meanwhile
        # (cflib's receive threads, the log's sidecar) waits until the control thread lets
        # it go (a socket send, the sleep to the next deadline) instead of forcing a hand-over
        # every ``between`` seconds in the middle of the tick.
        sys.setswitchinterval(TICK_SWITCH_S)
        tick_deadline = deadline
        t_now = clock.now()
        tick_start = time.perf_counter()
        period = t_now - t_prev if math.isfinite(t_prev) else Ts
        if math.isfinite(t_prev):
            stats.period_errors_s.append(period - Ts)
            for loop in active:
                loop.stats.period_errors_s.append(period - Ts)
        t_prev = t_now
        t_run = t_now - t0
        for loop in active:
            loop.pose = loop.driver.latest_pose()
        if rules is not None:
            rules.before(loops)
        # ---- every machine steps -------------------------------------------------------------
        decided: list[tuple[FlightLoop, Tick, Action]] = []
        for loop in active:
            inputs, action = loop.decide(t_run, ticks, rules.reason if rules else None)
            if rules is not None:
                rules.decided(loop, action)
            decided.append((loop, inputs, action))
        # ---- the pool's controllers, one round trip for all pooled vehicles ------------------
        states: dict[int, np.ndarray] = {}
        pooled: dict[int, Any] = {}
        if pool is not None:
            requests = []
            for loop, _, action in decided:
                if loop.wants_pool(action):
                    i = index[id(loop)]
                    states[i] = loop.axis_states()
                    requests.append((i, states[i], action.plan.row(action.k)))
            if requests:
                try:
                    pooled = pool.step(requests)
                except Exception as exc:  # noqa: BLE001 - a broken pool lands its vehicles
                    pooled = {
                        i: f"vehicle pool: {type(exc).__name__}: {exc}" for i, _, _ in requests
                    }
        # ---- every vehicle's command ---------------------------------------------------------
        commands: list[tuple[FlightLoop, Tick, Action, Command | None, tuple[AxisStep, ...]]] = []
        for loop, inputs, action in decided:
            if action.kind is ActionKind.STOP and loop.state.mode is Mode.STOPPED:
                loop.stop()
                continue
            i = index[id(loop)]
            action, command, axes_steps = loop.control(inputs, action, states.get(i), pooled.get(i))
            commands.append((loop, inputs, action, command, axes_steps))
        # ---- send every command, then log ----------------------------------------------------
        sent = []
        for loop, inputs, action, command, axes_steps in commands:
            if loop.send(inputs, action, command):
                sent.append((loop, inputs, action, command, axes_steps))
            elif rules is not None:
                rules.lost(loop)
        compute = time.perf_counter() - tick_start
        stats.compute_s.append(compute)
        stats.ticks += 1
        next_deadline = deadline + Ts
        t_end = clock.now()
        overrun = t_end > next_deadline
        for loop, inputs, action, command, axes_steps in sent:
            loop.record(
                inputs,
                action,
                command,
                axes_steps,
                compute_s=compute,
                period_s=period,
                overrun=overrun,
            )
        if stats.ticks % GC_EVERY == 0:
            gc.collect(1)
        # ---- next deadline ---------------------------------------------------------------
        deadline = next_deadline
        ticks = 1
        if overrun:
            stats.overruns += 1
            skipped = 0
            now = clock.now()
            while deadline <= now:
                deadline += Ts
                skipped += 1
            ticks += skipped
            stats.skipped_deadlines += skipped
            flying = [loop for loop in loops if loop.active]
            for loop in flying:
                loop.stats.overruns += 1
                loop.stats.skipped_deadlines += skipped
            if flying:
                late = t_now - tick_deadline
                flying[0]._event(
                    "warning",
                    f"overrun at t = {t_run:.3f} s: tick started {late * 1e3:.2f} ms after its "
                    f"deadline and took {(t_end - t_now) * 1e3:.2f} ms; "
                    f"{skipped} deadline(s) skipped",
                )


class NotConnectedError(FlightError):
    """The flight ended before the link was up: nothing flew (the caller may drop the log)."""


VEHICLE_POLL_S = 0.02  # [s, flight clock] between looks at supervisor.info while waiting
RECOVER_WAIT_S = 0.3  # [s] longest wait for the crashed bit to clear after a recovery request


def _wait_vehicle(
    driver: Driver, until: Callable[[VehicleStatus], bool], seconds: float
) -> VehicleStatus | None:
    """Poll ``driver.vehicle_status()`` on the flight clock until ``until`` holds or time is up."""
    end = driver.clock.now() + seconds
    v = driver.vehicle_status()
    while v is not None and not until(v) and driver.clock.now() < end - 1e-9:
        driver.clock.sleep_until(min(end, driver.clock.now() + VEHICLE_POLL_S))
        v = driver.vehicle_status()
    return v


def run_mission(
    *,
    mission: Mission,
    driver: Driver,
    horizon: int,
    make_runner: Callable[[dict[Axis, np.ndarray]], AxisRunner],
    log: FlightLog,
    interrupt: Interrupt | None = None,
    status: Callable[[StatusSnapshot], None] | None = None,
    on_phase: Callable[[str], None] | None = None,
    recover_crash: bool = False,
) -> FlightResult:
    """connect → preflight → arm → (take off → go to start → track → land) → disarm → close.

    The phases are the state machine's (groundstation.flight.machine); this
    function does their I/O. ``make_runner(buffers)`` builds the axis
    controllers bound to the plan's reference buffers (axis → (K + N, 2),
    ``horizon`` = N rows of preview), after the preflight so that a silent
    device fails fast; a runner with a ``close()`` (the process pool) is
    closed at the end. ``recover_crash``: a vehicle whose supervisor reports a
    crash gets the crash-recovery request before the checks. The driver is
    always closed; the log is the caller's to close. Raises
    :class:`NotConnectedError` when the link never came up, FlightError for
    preflight and arming refusals (after closing the driver).
    """
    interrupt = interrupt or Interrupt()
    fs = mission.failsafe
    phases: list[str] = []
    state = initial_state(mission)

    # The flight clock is the driver's (a simulated device's clock exists only once it
    # booted, i.e. after the connection); run time 0 is the end of the connection.
    t0 = math.nan

    def now() -> float:
        return 0.0 if not math.isfinite(t0) else driver.clock.now() - t0

    def enter(mode: Mode) -> None:
        phases.append(mode.value)
        log.event(now(), "info", f"phase {mode.value}")
        if on_phase is not None:
            on_phase(mode.value)

    def advance(inputs: Connected | PreflightDone | ArmDone) -> Action:
        nonlocal state
        state, action = step(state, inputs)
        for level, text in action.events:
            log.event(now(), level, text)
        return action

    def interrupted(when: str, error: type[FlightError] = FlightError) -> NoReturn:
        text = (
            f"failsafe {FailsafeReason.INTERRUPT.value}: interrupted ({interrupt.source}) "
            f"{when}; nothing flew → {Response.MOTOR_STOP.value}"
        )
        log.event(now(), "error", text)
        raise error(text)

    loop: FlightLoop | None = None
    runner: AxisRunner | None = None
    info: PreflightInfo | None = None
    armed = False
    try:
        enter(Mode.CONNECT)
        try:
            if interrupt.is_set():
                raise Cancelled("cancelled before connecting")
            driver.connect(fs.connect_timeout_s, cancel=interrupt.is_set)
        except Cancelled:
            interrupted("while connecting", NotConnectedError)
        except FlightError as exc:
            advance(Connected(error=str(exc)))
            raise NotConnectedError(str(exc)) from exc
        clock = driver.clock
        t0 = clock.now()
        if interrupt.is_set():
            interrupted("while connecting")
        advance(Connected())
        enter(Mode.PREFLIGHT)
        try:
            info = driver.preflight(fs.estimator_timeout_s, cancel=interrupt.is_set)
        except Cancelled:
            interrupted("during the preflight")
        vehicle = driver.vehicle_status()
        log.event(
            now(),
            "info",
            f"preflight: battery {info.battery_v:.2f} V, lighthouse status "
            f"{info.lighthouse_status}, estimator converged {info.estimator_converged} "
            f"in {info.estimator_settle_s:.2f} s; parameters set: "
            f"{', '.join(info.parameters) or 'none'}; supervisor: "
            + (
                "not reported"
                if vehicle is None
                else f"0x{vehicle.bits:04x} ({vehicle.describe()})"
            ),
        )
        if recover_crash:
            if vehicle is not None and vehicle.crashed:
                driver.recover_crash()
                vehicle = _wait_vehicle(driver, lambda v: not v.crashed, RECOVER_WAIT_S)
                log.event(
                    now(),
                    "warning",
                    "crash-recovery request sent (--recover-crash); supervisor now "
                    + (
                        "not reported"
                        if vehicle is None
                        else f"0x{vehicle.bits:04x} ({vehicle.describe()})"
                    ),
                )
            else:
                log.event(now(), "info", "--recover-crash: the vehicle is not crashed; not sent")
        pose = driver.latest_pose()
        if interrupt.is_set():
            interrupted("during the preflight")
        action = advance(PreflightDone(preflight_problems(mission, info, pose, vehicle), t=now()))
        if state.mode is Mode.STOPPED:
            raise FlightError(action.events[-1][1])
        assert pose is not None
        plan = mission_plan(mission, pose.position, horizon)
        controlled = controlled_axes(mission.command_mode)
        try:
            runner = make_runner({a: plan.buffers[AXES.index(a)] for a in controlled})
        except DesignCancelled:
            interrupted("while the controllers were designed")
        if interrupt.is_set():
            interrupted("before arming")
        # The flight's one full garbage collection (designs leave cycles), here where no
        # deadline and no pose age is judged: it holds the interpreter lock, cflib's
        # receive threads included (FlightLoop.run freezes what survives, unscanned).
        gc.collect()
        enter(Mode.ARM)
        driver.arm()
        armed = True
        vehicle = _wait_vehicle(driver, lambda v: v.can_fly, ARM_CONFIRM_S)
        action = advance(
            ArmDone(vehicle, interrupted=interrupt.source if interrupt.is_set() else None, t=now())
        )
        if state.mode is Mode.STOPPED:
            raise FlightError(action.events[-1][1])
        loop = FlightLoop(
            mission=mission,
            driver=driver,
            clock=driver.clock,
            runner=runner,
            horizon=horizon,
            log=log,
            t0=t0,
            interrupt=interrupt,
            status=status,
        )
        state = loop.run(plan, state)
        phases.extend(loop.phases_reached)
    finally:
        if armed:
            try:
                driver.stop_motors()
                driver.disarm()
                log.event(now(), "info", "phase disarm")
            except Exception as exc:  # noqa: BLE001 - closing must go on
                log.event(now(), "warning", f"disarm failed: {exc}")
        driver.close()
        if loop is not None:
            note_superseded(loop.stats, driver, lambda level, text: log.event(now(), level, text))
        log.event(now(), "info", "phase close")
        close = getattr(runner, "close", None)
        if close is not None:
            close()
    assert loop is not None
    return FlightResult(
        completed=completed(state),
        failsafe=loop.failsafe,
        records=loop.records,
        stats=loop.stats,
        preflight=info,
        phases_reached=tuple(phases),
        battery_v=loop.battery.value,
        final_mode=state.mode.value,
        thrust_calibration=loop.thrust_calibration,
        thrust_limit_n=loop.thrust_limit_n()
        if mission.command_mode is CommandMode.THRUST
        else math.nan,
        motor_lag_gain=loop.motor_lag.gain if loop.motor_lag is not None else math.nan,
        thrust_map_check=loop.thrust_map_check,
        z_input_bounds=loop.z_input_bounds,
    )
