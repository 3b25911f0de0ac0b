"""Several vehicles in one timed 100 Hz loop: a state machine each, one deadline for all.

Before take-off, all together or not at all: every vehicle connects (one failure closes
all, nothing flew), passes its preflight (a crashed one first gets the crash-recovery
request with ``recover_crash``; one refusal stops all: the others are refused with
"vehicle X did not pass its preflight"), gets its controllers, designed for its own loop
delay (``latency_s = "auto"``: its own link's), and is armed (one that cannot fly stops
all). The nominal plans start from the measured ground positions
with every track phase starting at the same sample
(:func:`groundstation.flight.phases.swarm_plans`).

Each tick ``k`` at the shared deadline ``d_k``: read every vehicle's pose, battery, link
and supervisor bits; measure the separation of every pair in the air; step each
vehicle's own :class:`FlightState` (groundstation.flight.machine, as one vehicle flies);
step the controllers of the vehicles that fly their nominal plan, serially or in the
vehicle pool (groundstation.flight.vehicle_pool), and the safety LQRs of those landing
after a failsafe here; send every command; log each vehicle's step on its own topics.
A vehicle whose machine stopped its motors gets no more ticks.

Failsafes: a vehicle's own failsafe (geofence, stale pose, controller, battery, its
supervisor) lands or stops that vehicle only. Two vehicles closer than
``min_separation_m`` (measured positions, at least one of them airborne), or a signal
(every machine sees the shared interrupt), land all; a vehicle's lost link lands the
others too with ``swarm.lost_link = "land-all"`` (the default). These reach the
machines as the ``swarm`` input of their :class:`Tick` (failsafe ``swarm``).

Clocks: each vehicle keeps its own flight clock (a simulated Crazyflie's starts at its
boot); :class:`SwarmClock` sleeps all of them to the same run time, so lock-step
simulated vehicles advance together, and the run time ``t`` is the same for all.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from groundstation.control.interruptible import DesignCancelled
from groundstation.control.model import TS
from groundstation.core.clock import Clock
from groundstation.core.command import Command
from groundstation.core.errors import FlightError
from groundstation.drivers.base import Cancelled, Driver, PoseSample, PreflightInfo, VehicleStatus
from groundstation.flight.failsafe import FailsafeReason, Response
from groundstation.flight.loop import (
    ARM_CONFIRM_S,
    AXES,
    FRESH_POSE_S,
    FRESH_WAIT_S,
    GC_EVERY,
    RECOVER_WAIT_S,
    AxisRunner,
    FlightLog,
    FlightLoop,
    FlightResult,
    Interrupt,
    NotConnectedError,
    SafetyAxes,
    _axis_states,
    _wait_vehicle,
    controlled_axes,
)
from groundstation.flight.machine import (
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
from groundstation.flight.phases import swarm_plans
from groundstation.flight.realtime import promote_current_thread
from groundstation.flight.vehicle_pool import VehicleControllers, VehiclePool
from groundstation.metrics import TimingStats
from groundstation.mission import Mission
from groundstation.records import AxisStep, StepRecord

POOL_FROM_VEHICLES: dict[str, int] = {"mpc": 8, "mpcmb": 16}
"""``executor = "auto"``: the pool from this many vehicles on when every vehicle flies this
controller kind (the largest of their numbers), serial otherwise and for the other kinds.

From ``groundstation bench swarm --realtime`` (benchmarks/results/swarm.md, 2 cores, ticks
paced at 10 ms as in flight): the pool's median tick was below serial only for MPC from 8
vehicles (0.78 x at 8, 0.65 x at 16) and MPCMB at 16 (0.78 x); for LQR, IC and eIC it was
1.4-4.3 x slower up to 8 vehicles and about even at 16."""


def choose_executor(mission: Mission, override: str | None = None) -> str:
    """``"serial"`` or ``"pool"``: ``override`` (CLI), else ``swarm.executor``; "auto" by
    :data:`POOL_FROM_VEHICLES` (and never a pool on a single core)."""
    import os

    choice = override or mission.swarm.executor
    if choice != "auto":
        return choice
    n = len(mission.vehicles)
    need = max(
        POOL_FROM_VEHICLES.get(v.mission.controller.kind.value, math.inf) for v in mission.vehicles
    )
    cores = os.cpu_count() or 1
    return "pool" if n >= need and cores >= 2 else "serial"


class SwarmClock:
    """The vehicles' flight clocks held to one run time: ``now()`` is the first one's,
    ``sleep_until(t)`` sleeps (or advances, lock-step) each to ``t`` plus its offset."""

    def __init__(self, clocks: Sequence[Clock]) -> None:
        self.clocks = tuple(clocks)
        base = self.clocks[0].now()
        self.offsets = tuple(c.now() - base for c in self.clocks)  # [s] clock_i - clock_0

    def now(self) -> float:
        return self.clocks[0].now()

    def sleep_until(self, t: float) -> None:
        for c, off in zip(self.clocks, self.offsets, strict=True):
            c.sleep_until(t + off)


@dataclass(frozen=True)
class SwarmVehicle:
    """One vehicle to fly: its name, its own single-vehicle mission, its driver."""

    name: str
    mission: Mission
    driver: Driver
    uri: str


@dataclass
class SwarmStats:
    """The shared loop's timing (a tick covers every vehicle)."""

    ticks: int = 0
    overruns: int = 0
    skipped_deadlines: int = 0
    compute_s: list[float] = field(default_factory=list)  # [s] per tick, all vehicles
    period_errors_s: list[float] = field(default_factory=list)  # (t_k - t_{k-1}) - Ts

    def compute(self) -> TimingStats:
        return TimingStats.from_seconds(self.compute_s)

    def jitter(self) -> TimingStats:
        return TimingStats.from_seconds(np.abs(np.asarray(self.period_errors_s, dtype=float)))


@dataclass(frozen=True)
class SwarmResult:
    """How a several-vehicle flight ended: each vehicle's result, and the shared loop's."""

    names: tuple[str, ...]
    results: tuple[FlightResult, ...]  # one per vehicle, in mission order
    stats: SwarmStats
    executor: str  # "serial" | "pool"
    workers: int  # pool workers (0 serial)
    swarm_failsafe: str | None  # why all were landed (separation, a lost link), if so

    @property
    def completed(self) -> bool:
        """Every vehicle flew its whole track and landed, with no failsafe."""
        return all(r.completed for r in self.results)


class _Flyer:
    """One vehicle in the loop: its FlightLoop's helpers (commands, calibration, events,
    counters, records), its machine state and its current controllers."""

    def __init__(self, v: SwarmVehicle, loop: FlightLoop, state: FlightState) -> None:
        self.v = v
        self.loop = loop
        self.state = state
        self.local: AxisRunner | None = loop.runner  # None: the pool steps it
        self.active = True
        self.pose: PoseSample | None = None


def run_swarm(
    *,
    mission: Mission,
    vehicles: Sequence[SwarmVehicle],
    horizons: Sequence[int],
    make_runner: Callable[[int, dict, float], AxisRunner],
    executor: str,
    log: FlightLog,
    vehicle_logs: Sequence[FlightLog],
    interrupt: Interrupt | None = None,
    on_phase: Callable[[str], None] | None = None,
    recover_crash: bool = False,
    design_latency: Callable[[int], float] | None = None,
) -> SwarmResult:
    """connect all → preflight all → arm all → fly all (one loop) → disarm → close all.

    ``make_runner(i, buffers, latency_s)``: vehicle i's serial controllers on its reference
    buffers, designed for the loop delay ``latency_s`` [s] (``executor = "serial"``); with
    ``"pool"`` the vehicle pool builds them instead. ``design_latency(i)``: vehicle i's
    delay [s], asked once the preflight passed (``latency_s = "auto"`` measures its link
    then; a :class:`FlightError` refuses all); default the mission's number.
    ``recover_crash``: each vehicle whose supervisor reports a crash gets the crash-recovery
    request before its preflight checks (``fly --recover-crash``).
    ``log``: the mission's events; ``vehicle_logs[i]``: vehicle i's steps and events. The
    drivers are always closed; raises :class:`NotConnectedError` when a link never came up
    (all closed, nothing flew), :class:`FlightError` for a refusal before take-off.
    """
    interrupt = interrupt or Interrupt()
    fs = mission.failsafe
    n = len(vehicles)
    states = [initial_state(v.mission) for v in vehicles]
    clock0: Clock | None = None
    t0 = math.nan

    def now() -> float:
        return 0.0 if clock0 is None or not math.isfinite(t0) else clock0.now() - t0

    def event(level: str, text: str, i: int | None = None) -> None:
        (log if i is None else vehicle_logs[i]).event(now(), level, text)

    def phase(mode: Mode) -> None:
        event("info", f"phase {mode.value}")
        if on_phase is not None:
            on_phase(mode.value)

    def advance(i: int, inputs: Connected | PreflightDone | ArmDone) -> None:
        states[i], action = step(states[i], inputs)
        for level, text in action.events:
            event(level, text, i)

    def refuse(text: str, error: type[FlightError] = FlightError) -> Any:
        event("error", text)
        raise error(text)

    connected: list[int] = []
    armed: list[int] = []
    pool: VehiclePool | None = None
    runners: list[AxisRunner | None] = [None] * n
    flyers: list[_Flyer] = []
    stats = SwarmStats()
    swarm_reason: str | None = None
    try:
        phase(Mode.CONNECT)
        for i, v in enumerate(vehicles):
            if interrupt.is_set():
                refuse(
                    f"failsafe {FailsafeReason.INTERRUPT.value}: interrupted ({interrupt.source}) "
                    f"while connecting; nothing flew → {Response.MOTOR_STOP.value}",
                    NotConnectedError,
                )
            try:
                v.driver.connect(fs.connect_timeout_s, cancel=interrupt.is_set)
            except Cancelled:
                refuse(
                    f"failsafe {FailsafeReason.INTERRUPT.value}: interrupted ({interrupt.source}) "
                    f"while connecting {v.name}; nothing flew → {Response.MOTOR_STOP.value}",
                    NotConnectedError,
                )
            except FlightError as exc:
                advance(i, Connected(error=str(exc)))
                refuse(
                    f"vehicle {v.name} ({v.uri}) did not connect: {exc}; none of the "
                    f"{n} vehicles flew",
                    NotConnectedError,
                )
            connected.append(i)
            if clock0 is None:
                clock0 = v.driver.clock
            advance(i, Connected())
        t0 = clock0.now() if clock0 is not None else 0.0
        phase(Mode.PREFLIGHT)
        infos: list[PreflightInfo] = []
        problems: list[tuple[str, ...]] = []
        poses: list[PoseSample | None] = []
        for i, v in enumerate(vehicles):
            try:
                info = v.driver.preflight(fs.estimator_timeout_s, cancel=interrupt.is_set)
            except Cancelled:
                refuse(f"interrupted ({interrupt.source}) during the preflight; nothing flew")
            infos.append(info)
            vehicle = v.driver.vehicle_status()
            event(
                "info",
                f"preflight: battery {info.battery_v:.2f} V, lighthouse status "
                f"{info.lighthouse_status}, estimator converged {info.estimator_converged} "
                f"in {info.estimator_settle_s:.2f} s; supervisor: "
                + ("not reported" if vehicle is None else f"0x{vehicle.bits:04x}"),
                i,
            )
            if recover_crash:
                vehicle = _recover(v.driver, vehicle, lambda lv, text, i=i: event(lv, text, i))
            pose = v.driver.latest_pose()
            poses.append(pose)
            problems.append(preflight_problems(v.mission, info, pose, vehicle))
        if interrupt.is_set():
            refuse(f"interrupted ({interrupt.source}) during the preflight; nothing flew")
        refused = [vehicles[i].name for i in range(n) if problems[i]]
        for i in range(n):
            own = problems[i]
            if not own and refused:
                own = (
                    f"vehicle(s) {', '.join(refused)} did not pass the preflight; "
                    "the vehicles take off together or not at all",
                )
            advance(i, PreflightDone(own, t=now()))
        if refused:
            text = "; ".join(
                f"{vehicles[i].name}: {'; '.join(problems[i])}" for i in range(n) if problems[i]
            )
            refuse(f"preflight failed, none of the {n} vehicles takes off: {text}")
        latencies: list[float] = []
        for i, v in enumerate(vehicles):
            try:
                latencies.append(
                    float(v.mission.controller.latency_s)
                    if design_latency is None
                    else design_latency(i)
                )
            except FlightError as exc:
                refuse(f"vehicle {v.name}: {exc}; none of the {n} vehicles takes off")
        plans = swarm_plans(mission, horizons, grounds=[p.position for p in poses if p is not None])
        buffers = [
            {a: plans[i].buffers[AXES.index(a)] for a in controlled_axes(v.mission.command_mode)}
            for i, v in enumerate(vehicles)
        ]
        try:
            if executor == "pool":
                pool = VehiclePool(
                    [
                        VehicleControllers(
                            index=i,
                            kind=v.mission.controller.kind,
                            axes=tuple(buffers[i]),
                            options=v.mission.controller.options,
                            buffers=buffers[i],
                            latency_s=latencies[i],
                        )
                        for i, v in enumerate(vehicles)
                    ]
                )
            else:
                for i in range(n):
                    runners[i] = make_runner(i, buffers[i], latencies[i])
        except DesignCancelled:
            refuse(f"interrupted ({interrupt.source}) while the controllers were designed")
        if interrupt.is_set():
            refuse(f"interrupted ({interrupt.source}) before arming; nothing flew")
        # The flight's one full garbage collection, before arming (as run_mission: it holds
        # the interpreter lock, cflib's receive threads included); the loop only freezes.
        gc.collect()
        phase(Mode.ARM)
        for i, v in enumerate(vehicles):
            v.driver.arm()
            armed.append(i)
        for i, v in enumerate(vehicles):
            status = _wait_vehicle(v.driver, lambda s: s.can_fly, ARM_CONFIRM_S)
            advance(
                i,
                ArmDone(
                    status, interrupted=interrupt.source if interrupt.is_set() else None, t=now()
                ),
            )
        stopped = [vehicles[i].name for i in range(n) if states[i].mode is Mode.STOPPED]
        if stopped:
            refuse(
                f"vehicle(s) {', '.join(stopped)} cannot fly after arming; none of the {n} "
                "vehicles takes off"
            )
        clock = SwarmClock([v.driver.clock for v in vehicles])
        for i, v in enumerate(vehicles):
            loop = FlightLoop(
                mission=v.mission,
                driver=v.driver,
                clock=v.driver.clock,
                runner=runners[i] if runners[i] is not None else _NoRunner(),
                horizon=horizons[i],
                log=vehicle_logs[i],
                t0=t0 + clock.offsets[i],
                interrupt=interrupt,
            )
            f = _Flyer(v, loop, start(states[i], plans[i]))
            if pool is not None:
                f.local = None
            flyers.append(f)
        refused_rt = promote_current_thread()
        if refused_rt is not None:
            event("warning", refused_rt)
        enabled = gc.isenabled()
        gc.freeze()
        gc.disable()
        try:
            _await_fresh_poses(flyers, clock, fs.stale_pose_s, interrupt)
            swarm_reason = _fly(mission, flyers, clock, t0, pool, interrupt, stats)
        finally:
            gc.unfreeze()
            if enabled:
                gc.enable()
    finally:
        for i in armed:
            d = vehicles[i].driver
            try:
                d.stop_motors()
                d.disarm()
                event("info", "phase disarm", i)
            except Exception as exc:  # noqa: BLE001 - closing must go on
                event("warning", f"disarm failed: {exc}", i)
        for i in connected:
            vehicles[i].driver.close()
        event("info", "phase close")
        if pool is not None:
            pool.close()
        for r in runners:
            close = getattr(r, "close", None)
            if close is not None:
                close()
    results = tuple(
        FlightResult(
            completed=completed(f.state),
            failsafe=f.loop.failsafe,
            records=f.loop.records,
            stats=f.loop.stats,
            preflight=infos[i],
            phases_reached=("connect", "preflight", "arm", *f.loop.phases_reached),
            battery_v=f.loop.battery.value,
            final_mode=f.state.mode.value,
            thrust_calibration=f.loop.thrust_calibration,
        )
        for i, f in enumerate(flyers)
    )
    return SwarmResult(
        names=tuple(v.name for v in vehicles),
        results=results,
        stats=stats,
        executor=executor,
        workers=pool.workers if pool is not None else 0,
        swarm_failsafe=swarm_reason,
    )


def _recover(
    driver: Driver, vehicle: VehicleStatus | None, event: Callable[[str, str], None]
) -> VehicleStatus | None:
    """``--recover-crash`` for one vehicle, as for a single one: the crash-recovery request
    if its supervisor reports a crash, then its status once the crashed bit cleared (or after
    RECOVER_WAIT_S); ``event(level, text)`` logs it on the vehicle's topic."""
    if vehicle is None or not vehicle.crashed:
        event("info", "--recover-crash: the vehicle is not crashed; not sent")
        return vehicle
    driver.recover_crash()
    vehicle = _wait_vehicle(driver, lambda s: not s.crashed, RECOVER_WAIT_S)
    event(
        "warning",
        "crash-recovery request sent (--recover-crash); supervisor now "
        + ("not reported" if vehicle is None else f"0x{vehicle.bits:04x} ({vehicle.describe()})"),
    )
    return vehicle


class _NoRunner:
    """The FlightLoop of a pooled vehicle holds no controllers of its own."""

    axes: tuple = ()

    def step(self, states: np.ndarray, k: int) -> tuple:
        raise RuntimeError("a pooled vehicle's controllers run in the vehicle pool")


def _await_fresh_poses(
    flyers: list[_Flyer], clock: SwarmClock, stale_s: float, interrupt: Interrupt
) -> None:
    """As one vehicle's first tick does, for all: wait until every pose is fresh (bounded)."""
    end = clock.now() + stale_s + FRESH_WAIT_S
    while clock.now() < end and not interrupt.is_set():
        fresh = True
        for f in flyers:
            d = f.v.driver
            pose = d.latest_pose()
            if d.link_lost() is None and (pose is None or d.clock.now() - pose.t > FRESH_POSE_S):
                fresh = False
        if fresh:
            return
        clock.sleep_until(min(end, clock.now() + 0.002))


def separation_breach(
    names: Sequence[str],
    positions: Sequence[np.ndarray | None],
    airborne: Sequence[bool],
    d_min: float,
) -> tuple[str, str, float] | None:
    """The closest pair below ``d_min`` [m] among vehicles with a pose, one of them airborne."""
    worst: tuple[str, str, float] | None = None
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            pi, pj = positions[i], positions[j]
            if pi is None or pj is None or not (airborne[i] or airborne[j]):
                continue
            d = float(np.linalg.norm(pi - pj))
            if d < d_min and (worst is None or d < worst[2]):
                worst = (names[i], names[j], d)
    return worst


_AIRBORNE = frozenset({Mode.TAKEOFF, Mode.TRANSIT, Mode.TRACK, Mode.LAND, Mode.BLIND_LAND})


def _fly(
    mission: Mission,
    flyers: list[_Flyer],
    clock: SwarmClock,
    t0: float,
    pool: VehiclePool | None,
    interrupt: Interrupt,
    stats: SwarmStats,
) -> str | None:
    """The shared loop; returns why all vehicles were landed (None: not for that)."""
    Ts = TS
    d_min = mission.min_separation_m
    land_all_on_link = mission.swarm.lost_link == "land-all"
    names = [f.v.name for f in flyers]
    swarm: str | None = None
    deadline = clock.now()
    t_prev = math.nan
    ticks = 0
    while any(f.active for f in flyers):
        clock.sleep_until(deadline)
        tick_deadline = deadline
        t_now = clock.now()
        tick_start = time.perf_counter()
        period = t_now - t_prev if math.isfinite(t_prev) else Ts
        if math.isfinite(t_prev):
            stats.period_errors_s.append(period - Ts)
            for f in flyers:
                if f.active:
                    f.loop.stats.period_errors_s.append(period - Ts)
        t_prev = t_now
        t_run = t_now - t0
        active = [f for f in flyers if f.active]
        for f in active:
            f.pose = f.v.driver.latest_pose()
        if swarm is None and len(flyers) > 1:
            breach = separation_breach(
                names,
                [f.pose.position if f.pose is not None else None for f in flyers],
                [f.active and f.state.mode in _AIRBORNE and f.state.airborne for f in flyers],
                d_min,
            )
            if breach is not None:
                a, b, d = breach
                swarm = (
                    f"vehicles {a} and {b} are {d:.3f} m apart, less than "
                    f"min_separation_m = {d_min:g} m: all land"
                )
        # ---- every machine steps -------------------------------------------------------------
        decided: list[tuple[_Flyer, Tick, Any]] = []
        for f in active:
            d = f.v.driver
            loop = f.loop
            inputs = Tick(
                t=t_run,
                now=d.clock.now(),
                ticks=ticks,
                pose=f.pose,
                battery_v=loop.battery.update(d.battery_v()),
                link_lost=d.link_lost(),
                interrupts=interrupt.count if interrupt.is_set() else 0,
                interrupt_source=interrupt.source,
                vehicle=d.vehicle_status(),
                swarm=swarm,
            )
            f.state, action = step(f.state, inputs)
            loop._apply(action)
            if (
                land_all_on_link
                and swarm is None
                and any(ev.reason is FailsafeReason.LOST_LINK for ev in action.failsafes)
            ):
                swarm = (
                    f"vehicle {f.v.name}'s link is lost (swarm.lost_link = 'land-all'): all land"
                )
            decided.append((f, inputs, action))
        # ---- controllers: the pool for nominal plans, here for the rest ----------------------
        requests = []
        for f, _, action in decided:
            if action.kind is not ActionKind.FLY:
                continue
            if action.new_plan:
                f.local = SafetyAxes(tuple(f.loop.controlled), action.plan, f.loop.safety)
            if f.local is None:
                states = _axis_states(f.pose, f.loop.controlled)
                requests.append((flyers.index(f), states, action.plan.row(action.k)))
        pooled: dict[int, Any] = {}
        if requests and pool is not None:
            try:
                pooled = pool.step(requests)
            except Exception as exc:  # noqa: BLE001 - a broken pool lands its vehicles
                pooled = {i: f"vehicle pool: {type(exc).__name__}: {exc}" for i, _, _ in requests}
        commands: list[tuple[_Flyer, Tick, Any, Command | None, tuple[AxisStep, ...]]] = []
        for f, inputs, action in decided:
            if action.kind is ActionKind.STOP and f.state.mode is Mode.STOPPED:
                f.loop._send(None)
                f.active = False
                continue
            axes_steps: tuple[AxisStep, ...] = ()
            command: Command | None = action.command
            if action.kind is ActionKind.FLY:
                loop = f.loop
                states = _axis_states(f.pose, loop.controlled)
                outputs: Any
                try:
                    if f.local is None:
                        outputs = pooled[flyers.index(f)]
                        if isinstance(outputs, str):
                            raise RuntimeError(outputs)
                    else:
                        outputs = f.local.step(states, action.plan.row(action.k))
                    bad = [
                        a.value
                        for a, o in zip(loop.controlled, outputs, strict=True)
                        if not math.isfinite(o.u)
                    ]
                    if bad:
                        raise FloatingPointError(f"non-finite input on axis {', '.join(bad)}")
                except Exception as exc:  # noqa: BLE001 - any controller failure lands it
                    failed = replace(
                        inputs, ticks=0, controller_error=f"{type(exc).__name__}: {exc}"
                    )
                    f.state, action = step(f.state, failed)
                    loop._apply(action)
                    f.local = SafetyAxes(tuple(loop.controlled), action.plan, loop.safety)
                    outputs = f.local.step(states, action.plan.row(action.k))
                if loop._calibrate and action.mode is Mode.TRACK:
                    loop._calibrate_thrust()
                plan, k = action.plan, action.k
                command = loop._command(
                    dict(zip(loop.controlled, outputs, strict=True)),
                    f.pose,
                    float(plan.positions[k, 2]),
                )
                axes_steps = tuple(
                    AxisStep(
                        axis=a,
                        state=states[j],
                        reference=np.array(plan.buffers[AXES.index(a)][plan.row(k)]),
                        output=outputs[j],
                    )
                    for j, a in enumerate(loop.controlled)
                )
            commands.append((f, inputs, action, command, axes_steps))
        # ---- send every command, then log ----------------------------------------------------
        sent: list[tuple[_Flyer, Any, Command | None, tuple[AxisStep, ...]]] = []
        for f, inputs, action, command, axes_steps in commands:
            loop = f.loop
            loop._enter(action.mode.value)
            if not loop._send(command):
                lost = replace(inputs, ticks=0, link_lost="link lost while sending a setpoint")
                f.state, action = step(f.state, lost)
                loop._apply(action)
                f.active = False
                if land_all_on_link and swarm is None:
                    swarm = (
                        f"vehicle {f.v.name}'s link is lost (swarm.lost_link = 'land-all'): "
                        "all land"
                    )
                continue
            if command is not None:
                loop.stats.control_actions += 1
                if action.mode is Mode.TRACK:
                    loop.stats.track_actions += 1
            sent.append((f, action, command, axes_steps))
        compute = time.perf_counter() - tick_start
        stats.compute_s.append(compute)
        stats.ticks += 1
        next_deadline = deadline + Ts
        overrun = clock.now() > next_deadline
        for f, action, command, axes_steps in sent:
            shown = f.state.last_pose
            kr = min(action.k, action.plan.length - 1)
            record = StepRecord(
                t=t_run,
                phase=action.mode.value,
                position=np.array(shown.position) if shown is not None else np.full(3, np.nan),
                velocity=np.array(shown.velocity) if shown is not None else np.full(3, np.nan),
                quaternion=np.array(shown.quaternion)
                if shown is not None
                else np.array([0.0, 0.0, 0.0, 1.0]),
                reference_position=np.array(action.plan.positions[kr]),
                reference_velocity=np.array(action.plan.velocities[kr]),
                axes=axes_steps,
                command=command,
                compute_s=compute,
                period_s=period,
                overrun=overrun,
            )
            f.loop.records.append(record)
            f.loop.log.write_step(record)
            if action.kind is ActionKind.STOP:
                f.active = False
        if stats.ticks % GC_EVERY == 0:
            gc.collect(1)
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
            for f in flyers:
                if f.active:
                    f.loop.stats.overruns += 1
                    f.loop.stats.skipped_deadlines += skipped
            late = t_now - tick_deadline
            if flyers:
                flyers[0].loop.log.event(
                    t_run,
                    "warning",
                    f"overrun at t = {t_run:.3f} s: tick started {late * 1e3:.2f} ms after its "
                    f"deadline; {skipped} deadline(s) skipped",
                )
    return swarm


__all__ = [
    "POOL_FROM_VEHICLES",
    "SwarmClock",
    "SwarmResult",
    "SwarmStats",
    "SwarmVehicle",
    "choose_executor",
    "run_swarm",
    "separation_breach",
]
