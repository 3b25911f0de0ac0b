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
"""

from __future__ import annotations

import gc
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NoReturn, Protocol, runtime_checkable

import numpy as np

from groundstation.control.cascade import spatial_attitude_thrust
from groundstation.control.controller import ControlOutput
from groundstation.control.interruptible import DesignCancelled
from groundstation.control.model import TS, Axis
from groundstation.control.motor_lag import MotorLagCompensator
from groundstation.core.clock import Clock
from groundstation.core.command import Command, CommandMode
from groundstation.core.constants import Z_ORIGIN_HEIGHT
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
    period_errors_s: list[float] = field(default_factory=list)  # (t_k - t_{k-1}) - Ts

    def jitter(self) -> TimingStats:
        """Statistics of |period error| (``count``: the periods measured)."""
        return TimingStats.from_seconds(np.abs(np.asarray(self.period_errors_s, dtype=float)))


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
        self.failsafe: FailsafeEvent | None = None
        self.battery = BatteryFilter(Ts=Ts)
        self.phases_reached: list[str] = []
        self.controlled = controlled_axes(mission.command_mode)
        self.delegate = runner if isinstance(runner, TrackDelegate) else None
        if self.delegate is not None:
            self.delegate.bind(self._event)
        self.thrust_calibration: ThrustCalibration | None = None
        self._calibrate = (
            mission.vehicle.calibrate_thrust and mission.command_mode is CommandMode.THRUST
        )
        veh = mission.vehicle
        thrust_mode = mission.command_mode is CommandMode.THRUST
        # The driver's map, mirrored for its ceiling (the firmware's 60 000 counts in newtons,
        # times the calibration scale): no command asks for more than the vehicle can give.
        self.thrust_map = ThrustCommandMap(veh.thrust_map)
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
        self.safety = {a: SafetyController(a.value, preset) for a in self.controlled}

    # -- helpers ------------------------------------------------------------------------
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
        return min(self.mission.limits.max_thrust_n, self.thrust_map.ceiling_n)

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
                thrust = self.motor_lag.command(thrust, f_max)
            if track and thrust >= f_max:
                self.stats.thrust_limited += 1
            return Command(CommandMode.THRUST, att.roll, att.pitch, yaw_rate, thrust, math.nan)
        return Command(CommandMode.ZDISTANCE, att.roll, att.pitch, yaw_rate, math.nan, ref_z)

    def _hold_records(self) -> list[StepRecord]:
        """The hold before the track: the trailing transit ticks with a zero reference
        velocity that sent a command and saw a velocity."""
        hold = []
        for r in reversed(self.records):
            if r.phase != Mode.TRANSIT.value or np.any(r.reference_velocity != 0.0):
                break
            if r.command is not None and np.all(np.isfinite(r.velocity)):
                hold.append(r)
        hold.reverse()
        return hold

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

    def _apply(self, action: Action) -> None:
        """Log what the machine decided (events; the first failsafe is the flight's)."""
        for ev in action.failsafes:
            if self.failsafe is None:
                self.failsafe = ev
        for level, text in action.events:
            self._event(level, text)

    # -- the loop -----------------------------------------------------------------------
    def run(self, plan: ReferencePlan, state: FlightState | None = None) -> FlightState:
        """Fly ``plan`` (take off → … → land) tick by tick; returns once the motors are off.

        ``state``: the machine's state after arming (default: a fresh one, armed).
        The cyclic garbage collector is paused for the flight: a full collection
        over everything a flight keeps (records, TOCs, designs) was measured to
        stall one controller step by 63 ms. Objects alive at take-off are frozen
        (never scanned again; freezing is a list splice, no scan) and the young
        generations are collected every ``GC_EVERY`` ticks, right after the command
        went out. The flight's one full collection is :func:`run_mission`'s, before
        arming: it holds the interpreter lock, so cflib's receive threads stop with
        it (0.14 s measured on a loaded machine over UDP), which inside the take-off
        made the pose look stale. The first tick still waits until a fresh pose is
        in (:meth:`_await_fresh_pose`), whatever delayed it.
        """
        if state is None:
            state = replace(initial_state(self.mission, self.Ts), mode=Mode.TAKEOFF)
        state = start(state, plan)
        # Under --realtime: above the flight's other threads (they exist by now).
        refused = promote_current_thread()
        if refused is not None:
            self._event("warning", refused)
        enabled = gc.isenabled()
        gc.freeze()
        gc.disable()
        try:
            self._await_fresh_pose()
            self.state = self._run(state)
        finally:
            if self.delegate is not None:
                self.delegate.release()
            gc.unfreeze()
            if enabled:
                gc.enable()
        return self.state

    def _await_fresh_pose(self) -> None:
        """Wait (flight clock, at most ``stale_pose_s`` + FRESH_WAIT_S) for a pose younger
        than FRESH_POSE_S; the first tick then judges staleness as usual."""
        end = self.clock.now() + self.mission.failsafe.stale_pose_s + FRESH_WAIT_S
        while True:
            pose = self.driver.latest_pose()
            now = self.clock.now()
            if pose is not None and now - pose.t <= FRESH_POSE_S:
                return
            if now >= end or self.interrupt.is_set() or self.driver.link_lost() is not None:
                return
            self.clock.sleep_until(min(end, now + 0.002))

    def _run(self, state: FlightState) -> FlightState:
        """Sleep to the deadline, read, step the machine, carry out its action, log."""
        Ts = self.Ts
        runner: AxisRunner = self.runner
        if tuple(runner.axes) != tuple(self.controlled):
            raise ValueError(
                f"runner axes {runner.axes} differ from the controlled axes {self.controlled}"
            )
        deadline = self.clock.now()
        t_prev = math.nan
        ticks = 0
        while True:
            self.clock.sleep_until(deadline)
            tick_deadline = deadline
            t_now = self.clock.now()
            tick_start = time.perf_counter()
            period = t_now - t_prev if math.isfinite(t_prev) else Ts
            if math.isfinite(t_prev):
                self.stats.period_errors_s.append(period - Ts)
            t_prev = t_now
            t_run = t_now - self.t0

            pose = self.driver.latest_pose()
            if self.delegate is not None:
                ticks = self.delegate.ticks(state, ticks)
            inputs = Tick(
                t=t_run,
                now=t_now,
                ticks=ticks,
                pose=pose,
                battery_v=self.battery.update(self.driver.battery_v()),
                link_lost=self.driver.link_lost(),
                interrupts=self.interrupt.count if self.interrupt.is_set() else 0,
                interrupt_source=self.interrupt.source,
                vehicle=self.driver.vehicle_status(),
            )
            state, action = step(state, inputs)
            self._apply(action)
            if self.delegate is not None and action.kind is not ActionKind.FLY:
                self.delegate.release()
            if action.kind is ActionKind.STOP and state.mode is Mode.STOPPED:
                self._send(None)
                break

            axes_steps: tuple[AxisStep, ...] = ()
            command: Command | None = action.command
            if action.kind is ActionKind.FLY:
                if action.new_plan:
                    runner = SafetyAxes(tuple(self.controlled), action.plan, self.safety)
                states = _axis_states(pose, self.controlled)
                try:
                    delegated = None
                    if self.delegate is not None:
                        delegated = self.delegate.outputs(action)
                    outputs = (
                        delegated
                        if delegated is not None
                        else runner.step(states, action.plan.row(action.k))
                    )
                    bad = [
                        a.value
                        for a, o in zip(self.controlled, outputs, strict=True)
                        if not math.isfinite(o.u)
                    ]
                    if bad:
                        raise FloatingPointError(f"non-finite input on axis {', '.join(bad)}")
                except Exception as exc:  # noqa: BLE001 - any controller failure lands
                    failed = replace(
                        inputs, ticks=0, controller_error=f"{type(exc).__name__}: {exc}"
                    )
                    state, action = step(state, failed)
                    self._apply(action)
                    runner = SafetyAxes(tuple(self.controlled), action.plan, self.safety)
                    outputs = runner.step(states, action.plan.row(action.k))
                if self._map_check_pending:
                    if action.mode is Mode.TRACK:
                        self._check_thrust_map()
                    else:
                        self._note_motor_report()
                if self._calibrate and action.mode is Mode.TRACK:
                    self._calibrate_thrust()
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
            phase = action.mode.value
            self._enter(phase)
            if not self._send(command):
                lost = replace(inputs, ticks=0, link_lost="link lost while sending a setpoint")
                state, action = step(state, lost)
                self._apply(action)
                break
            if command is not None:
                self.stats.control_actions += 1
                if action.mode is Mode.TRACK:
                    self.stats.track_actions += 1
            compute = time.perf_counter() - tick_start
            next_deadline = deadline + Ts
            t_end = self.clock.now()
            overrun = t_end > next_deadline
            shown = state.last_pose
            kr = min(action.k, action.plan.length - 1)
            ref_p = action.plan.positions[kr]
            ref_v = action.plan.velocities[kr]
            record = StepRecord(
                t=t_run,
                phase=phase,
                position=np.array(shown.position) if shown is not None else np.full(3, np.nan),
                velocity=np.array(shown.velocity) if shown is not None else np.full(3, np.nan),
                quaternion=np.array(shown.quaternion)
                if shown is not None
                else np.array([0.0, 0.0, 0.0, 1.0]),
                reference_position=np.array(ref_p),
                reference_velocity=np.array(ref_v),
                axes=axes_steps,
                command=command,
                compute_s=compute,
                period_s=period,
                overrun=overrun,
            )
            self.records.append(record)
            self.log.write_step(record)
            if self.status is not None:
                err = (
                    float(np.linalg.norm(shown.position - ref_p)) if shown is not None else math.nan
                )
                self.status(
                    StatusSnapshot(
                        t=t_run,
                        phase=phase,
                        position_error_m=err,
                        interpolation={s.axis.value: s.output.c for s in axes_steps},
                        compute_ms=compute * 1e3,
                        battery_v=inputs.battery_v,
                        control_actions=self.stats.control_actions,
                        overruns=self.stats.overruns,
                    )
                )
            if action.kind is ActionKind.STOP:
                break
            if self.stats.control_actions % GC_EVERY == 0:
                gc.collect(1)
            # ---- next deadline ---------------------------------------------------------------
            deadline = next_deadline
            ticks = 1
            if overrun:
                self.stats.overruns += 1
                skipped = 0
                now = self.clock.now()
                while deadline <= now:
                    deadline += Ts
                    skipped += 1
                ticks += skipped
                self.stats.skipped_deadlines += skipped
                late = t_now - tick_deadline
                self._event(
                    "warning",
                    f"overrun at t = {t_run:.3f} s: tick started {late * 1e3:.2f} ms after its "
                    f"deadline and took {(t_end - t_now) * 1e3:.2f} ms; "
                    f"{skipped} deadline(s) skipped",
                )
        return state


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
    )
