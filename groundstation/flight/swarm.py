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
A vehicle whose machine stopped its motors gets no more ticks. The loop is one vehicle's
(groundstation.flight.loop.run_ticks, each vehicle a FlightLoop); this module adds the
rules of landing all and the together-or-not-at-all start.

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
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.control.interruptible import DesignCancelled
from groundstation.core.clock import Clock
from groundstation.core.command import CommandMode
from groundstation.core.errors import FlightError
from groundstation.drivers.base import Cancelled, Driver, PoseSample, PreflightInfo, VehicleStatus
from groundstation.flight.failsafe import FailsafeReason, Response
from groundstation.flight.loop import (
    ARM_CONFIRM_S,
    AXES,
    RECOVER_WAIT_S,
    AxisRunner,
    FlightLog,
    FlightLoop,
    FlightResult,
    Interrupt,
    NotConnectedError,
    TickStats,
    _wait_vehicle,
    controlled_axes,
    fly_loops,
    note_superseded,
)
from groundstation.flight.machine import (
    Action,
    ArmDone,
    Connected,
    Mode,
    PreflightDone,
    completed,
    initial_state,
    preflight_problems,
    step,
)
from groundstation.flight.phases import swarm_plans
from groundstation.flight.vehicle_pool import VehicleControllers, VehiclePool
from groundstation.mission import Mission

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


@dataclass(frozen=True)
class SwarmResult:
    """How a several-vehicle flight ended: each vehicle's result, and the shared loop's."""

    names: tuple[str, ...]
    results: tuple[FlightResult, ...]  # one per vehicle, in mission order
    stats: TickStats
    executor: str  # "serial" | "pool"
    workers: int  # pool workers (0 serial)
    swarm_failsafe: str | None  # why all were landed (separation, a lost link), if so

    @property
    def completed(self) -> bool:
        """Every vehicle flew its whole track and landed, with no failsafe."""
        return all(r.completed for r in self.results)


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
    loops: list[FlightLoop] = []
    stats = TickStats()
    rules: _SwarmRules | None = None
    try:
        phase(Mode.CONNECT)
        if interrupt.is_set():
            refuse(
                f"failsafe {FailsafeReason.INTERRUPT.value}: interrupted ({interrupt.source}) "
                f"while connecting; nothing flew → {Response.MOTOR_STOP.value}",
                NotConnectedError,
            )
        outcomes = connect_all([v.driver for v in vehicles], fs.connect_timeout_s, interrupt)
        connected.extend(i for i in range(n) if outcomes[i] is None)
        # A vehicle that failed is named before one cancelled because of it (or an interrupt).
        failed = [i for i in range(n) if outcomes[i] is not None]
        failed.sort(key=lambda i: isinstance(outcomes[i], Cancelled))
        if failed:
            i, v, exc = failed[0], vehicles[failed[0]], outcomes[failed[0]]
            if isinstance(exc, Cancelled):
                refuse(
                    f"failsafe {FailsafeReason.INTERRUPT.value}: interrupted ({interrupt.source}) "
                    f"while connecting {v.name}; nothing flew → {Response.MOTOR_STOP.value}",
                    NotConnectedError,
                )
            advance(i, Connected(error=str(exc)))
            refuse(
                f"vehicle {v.name} ({v.uri}) did not connect: {exc}; none of the {n} vehicles flew",
                NotConnectedError,
            )
        for i, v in enumerate(vehicles):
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
            loop.prepare(states[i], plans[i], pooled=pool is not None)
            loops.append(loop)
        rules = _SwarmRules(mission, [v.name for v in vehicles], loops)
        fly_loops(loops, clock, t0, stats, pool=pool, rules=rules, event=event)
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
        for i, loop in enumerate(loops):
            note_superseded(loop.stats, vehicles[i].driver, lambda lv, tx, i=i: event(lv, tx, i))
        event("info", "phase close")
        if pool is not None:
            pool.close()
        for r in runners:
            close = getattr(r, "close", None)
            if close is not None:
                close()
    results = tuple(
        FlightResult(
            completed=completed(loop.state),
            failsafe=loop.failsafe,
            records=loop.records,
            stats=loop.stats,
            preflight=infos[i],
            phases_reached=("connect", "preflight", "arm", *loop.phases_reached),
            battery_v=loop.battery.value,
            final_mode=loop.state.mode.value,
            thrust_calibration=loop.thrust_calibration,
            thrust_limit_n=loop.thrust_limit_n()
            if loop.mission.command_mode is CommandMode.THRUST
            else math.nan,
            motor_lag_gain=loop.motor_lag.gain if loop.motor_lag is not None else math.nan,
            thrust_map_check=loop.thrust_map_check,
            z_input_bounds=loop.z_input_bounds,
        )
        for i, loop in enumerate(loops)
    )
    return SwarmResult(
        names=tuple(v.name for v in vehicles),
        results=results,
        stats=stats,
        executor=executor,
        workers=pool.workers if pool is not None else 0,
        swarm_failsafe=rules.reason if rules is not None else None,
    )


def connect_all(
    drivers: Sequence[Driver], timeout_s: float, interrupt: Interrupt
) -> list[FlightError | None]:
    """Connect every driver at once, one thread each (a link's connect mostly waits on its
    radio: the TOC and parameter downloads of several vehicles share a dongle's air time
    instead of queueing one after another). Vehicle i's outcome: None (connected) or the
    FlightError its connect raised. When one fails the others are cancelled (they end as
    :class:`Cancelled`, their links closed); so is every one on an interrupt."""
    failed = threading.Event()
    outcomes: list[FlightError | None] = [None] * len(drivers)

    def cancel() -> bool:
        return failed.is_set() or interrupt.is_set()

    def connect(i: int) -> None:
        try:
            drivers[i].connect(timeout_s, cancel=cancel)
        except FlightError as exc:
            outcomes[i] = exc
            if not isinstance(exc, Cancelled):
                failed.set()
        except Exception as exc:  # noqa: BLE001 - reported as this vehicle's failure
            outcomes[i] = FlightError(f"{type(exc).__name__}: {exc}")
            failed.set()

    threads = [
        threading.Thread(target=connect, args=(i,), name=f"connect {d.uri}", daemon=True)
        for i, d in enumerate(drivers)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return outcomes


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


class _SwarmRules:
    """Why all vehicles land (:class:`groundstation.flight.loop.TickRules`): two measured
    positions closer than ``min_separation_m`` (at least one vehicle airborne), or a lost
    link with ``swarm.lost_link = "land-all"``. Once decided, it stays."""

    def __init__(self, mission: Mission, names: Sequence[str], loops: Sequence[FlightLoop]) -> None:
        self.names = tuple(names)
        self._loops = list(loops)
        self.d_min = mission.min_separation_m
        self.land_all_on_link = mission.swarm.lost_link == "land-all"
        self.reason: str | None = None

    def before(self, loops: Sequence[FlightLoop]) -> None:
        if self.reason is not None or len(loops) < 2:
            return
        breach = separation_breach(
            self.names,
            [lp.pose.position if lp.pose is not None else None for lp in loops],
            [lp.active and lp.state.mode in _AIRBORNE and lp.state.airborne for lp in loops],
            self.d_min,
        )
        if breach is not None:
            a, b, d = breach
            self.reason = (
                f"vehicles {a} and {b} are {d:.3f} m apart, less than "
                f"min_separation_m = {self.d_min:g} m: all land"
            )

    def decided(self, loop: FlightLoop, action: Action) -> None:
        if any(ev.reason is FailsafeReason.LOST_LINK for ev in action.failsafes):
            self.lost(loop)

    def lost(self, loop: FlightLoop) -> None:
        if self.land_all_on_link and self.reason is None:
            name = self.names[self._index(loop)]
            self.reason = f"vehicle {name}'s link is lost (swarm.lost_link = 'land-all'): all land"

    def _index(self, loop: FlightLoop) -> int:
        return self._loops.index(loop)


__all__ = [
    "POOL_FROM_VEHICLES",
    "SwarmClock",
    "SwarmResult",
    "SwarmVehicle",
    "choose_executor",
    "run_swarm",
    "separation_breach",
]
