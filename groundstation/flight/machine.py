"""The flight as a pure state machine: ``step(state, inputs) -> (state, action)``.

No clock, driver, controller or simulator lives here: the timed loop
(groundstation.flight.loop) reads the clock, the pose, the battery, the link and
the vehicle's supervisor bits into :class:`Tick` inputs, calls :func:`step`,
and carries out the :class:`Action` it returns (step the controllers on
``action.plan`` at sample ``action.k`` and send, send ``action.command``, or
stop the motors), then logs ``action.events``.

States (:class:`Mode`) and their transitions are the table
:data:`TRANSITIONS`; the docs' state diagram (docs/flight.md) is generated
from it (:func:`mermaid_diagram`) and a test keeps the two equal. Every
transition :func:`step` makes goes through that table, so the code cannot take
one the table does not list.

The failsafes are the one ordered table :data:`PRIORITY`. Each tick the rules
are evaluated top to bottom; the first one that fires *and escalates* the
current response (none < land < blind landing < motor stop) decides the tick.
A landing already under way is not restarted by another "land" rule, a blind
landing is not turned back into a closed-loop landing by one (only by the pose
returning), and nothing overrides a motor stop.

Vehicle checks (the Crazyflie's ``supervisor.info``, DESIGN in docs/flight.md):

- preflight refuses a vehicle that is locked (reboot it), crashed
  (``--recover-crash``) or tumbled (put it upright); after arming, the
  firmware's "can fly" bit must come up within ``ARM_CONFIRM_S``;
- take-off: the vehicle must be above ``CLIMB_FRACTION`` of the take-off
  height within the planned take-off time plus ``CLIMB_MARGIN_S``, otherwise
  the motors are stopped;
- in flight: the tumbled, locked or crashed bit set, or "can fly" lost, stops
  the motors (the firmware has already cut them); the vehicle below
  ``FLOOR_Z_M`` for ``FLOOR_S`` while the reference is above ``FLOOR_REF_Z_M``
  stops them too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from groundstation.control.model import TS
from groundstation.core.command import Command
from groundstation.drivers.base import PoseSample, PreflightInfo, VehicleStatus
from groundstation.flight.failsafe import (
    FailsafeEvent,
    FailsafeReason,
    Response,
    blind_landing_command,
)
from groundstation.flight.phases import Phase, ReferencePlan, build_plan, landing_segments
from groundstation.mission import Mission

RESUME_SAMPLES = 3  # new pose samples, the newest fresh, that end a blind landing
RESUME_HOLD_S = 0.2  # [s] hold before the descent of a landing resumed from a blind one
RESUME_MARGIN_M = 0.03  # [m] above the cutoff height: still in the air
CLIMB_FRACTION = 0.5  # of the take-off height, to be reached within the climb bound
CLIMB_MARGIN_S = 1.0  # [s] after the planned end of the take-off segment
FLOOR_Z_M = 0.05  # [m] "on the floor" below this height
FLOOR_REF_Z_M = 0.3  # [m] ... while the reference is above this height
FLOOR_S = 0.3  # [s] ... for this long
ARM_CONFIRM_S = 0.5  # [s] "can fly" must come up this long after the arming request


class Mode(str, Enum):
    """The flight's state; the value of a flying mode is the StepRecord.phase it logs."""

    CONNECT = "connect"
    PREFLIGHT = "preflight"
    ARM = "arm"
    TAKEOFF = "takeoff"
    TRANSIT = "goto"
    TRACK = "track"
    LAND = "land"
    BLIND_LAND = "blind-land"
    STOPPED = "stopped"  # motors stopped by a failsafe, or refused before take-off
    DONE = "done"  # landed and motors off (after the mission, or after a landing failsafe)


FLYING = frozenset({Mode.TAKEOFF, Mode.TRANSIT, Mode.TRACK, Mode.LAND, Mode.BLIND_LAND})
TERMINAL = frozenset({Mode.STOPPED, Mode.DONE})
_PLAN_MODE = {
    Phase.TAKEOFF: Mode.TAKEOFF,
    Phase.GOTO: Mode.TRANSIT,
    Phase.TRACK: Mode.TRACK,
    Phase.LAND: Mode.LAND,
}


@dataclass(frozen=True)
class Transition:
    """One row of the transition table."""

    source: Mode
    target: Mode
    trigger: str  # what makes it, as the diagram labels it


TRANSITIONS: tuple[Transition, ...] = (
    Transition(Mode.CONNECT, Mode.PREFLIGHT, "connected"),
    Transition(Mode.CONNECT, Mode.STOPPED, "no answer, failed or interrupted"),
    Transition(Mode.PREFLIGHT, Mode.ARM, "checks passed"),
    Transition(Mode.PREFLIGHT, Mode.STOPPED, "refused (battery, estimator, vehicle state)"),
    Transition(Mode.ARM, Mode.TAKEOFF, "can fly"),
    Transition(Mode.ARM, Mode.STOPPED, "cannot fly or interrupted"),
    Transition(Mode.TAKEOFF, Mode.TRANSIT, "plan reaches transit"),
    Transition(Mode.TRANSIT, Mode.TRACK, "plan reaches track"),
    Transition(Mode.TRACK, Mode.LAND, "track flown, or land failsafe"),
    Transition(Mode.TAKEOFF, Mode.LAND, "land failsafe"),
    Transition(Mode.TRANSIT, Mode.LAND, "land failsafe"),
    Transition(Mode.LAND, Mode.LAND, "land failsafe (re-planned)"),
    Transition(Mode.TAKEOFF, Mode.BLIND_LAND, "stale pose"),
    Transition(Mode.TRANSIT, Mode.BLIND_LAND, "stale pose"),
    Transition(Mode.TRACK, Mode.BLIND_LAND, "stale pose"),
    Transition(Mode.LAND, Mode.BLIND_LAND, "stale pose"),
    Transition(Mode.BLIND_LAND, Mode.LAND, "pose back in the air"),
    Transition(Mode.LAND, Mode.DONE, "on the floor"),
    Transition(Mode.BLIND_LAND, Mode.DONE, "blind descent over"),
    Transition(Mode.TAKEOFF, Mode.STOPPED, "motor-stop failsafe"),
    Transition(Mode.TRANSIT, Mode.STOPPED, "motor-stop failsafe"),
    Transition(Mode.TRACK, Mode.STOPPED, "motor-stop failsafe"),
    Transition(Mode.LAND, Mode.STOPPED, "motor-stop failsafe"),
    Transition(Mode.BLIND_LAND, Mode.STOPPED, "motor-stop failsafe"),
)
"""Every state change :func:`step` can make (self-loops only where the state is renewed)."""

_ALLOWED = {(t.source, t.target) for t in TRANSITIONS}


def mermaid_diagram() -> str:
    """The state diagram of :data:`TRANSITIONS` as Mermaid text (docs/flight.md holds it)."""
    lines = ["stateDiagram-v2", f"    [*] --> {Mode.CONNECT.name}"]
    for t in TRANSITIONS:
        lines.append(f"    {t.source.name} --> {t.target.name}: {t.trigger}")
    for m in (Mode.STOPPED, Mode.DONE):
        lines.append(f"    {m.name} --> [*]")
    return "\n".join(lines)


# --- data -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Blind:
    """A blind landing under way."""

    since_t: float  # [s] run time it started
    z0: float  # [m] last known height
    stale_seq: int  # pose seq at the last tick that saw a stale pose (-1: no pose)


@dataclass(frozen=True)
class FlightState:
    """Everything the flight decides on, besides this tick's inputs."""

    mode: Mode
    mission: Mission
    plan: ReferencePlan | None = None  # the plan being flown (nominal, then a landing plan)
    k: int = 0  # sample of ``plan`` this tick flies
    response: Response | None = None  # the failsafe response being carried out
    failsafe: FailsafeEvent | None = None  # the first failsafe of the flight
    airborne: bool = False  # a setpoint that spins the motors was sent
    interrupts: int = 0  # interrupts acted on
    blind: Blind | None = None
    last_pose: PoseSample | None = None
    takeoff_t: float = math.nan  # [s] run time of the first flying tick
    climbed: bool = False  # the take-off reached CLIMB_FRACTION of its height
    floor_since: float = math.nan  # [s] run time the vehicle was first seen on the floor
    can_fly_seen: bool = False  # the supervisor's "can fly" bit was seen set
    track_end: bool = False  # the nominal plan went past the last track sample
    Ts: float = TS


@dataclass(frozen=True)
class Tick:
    """One tick's readings (the loop's job to collect them)."""

    t: float  # [s] run time
    now: float  # [s] flight clock (pose ages are against it)
    ticks: int  # periods since the previous tick (0 at the first, > 1 after an overrun)
    pose: PoseSample | None
    battery_v: float  # [V] filtered
    link_lost: str | None = None
    interrupts: int = 0  # how many interrupts (Ctrl-C, SIGTERM) were raised so far
    interrupt_source: str = "Ctrl-C"
    vehicle: VehicleStatus | None = None  # supervisor bits (None: not reported)
    controller_error: str | None = None  # the controllers failed on this tick's plan sample
    swarm: str | None = None  # several vehicles: why all of them land (separation, a lost link)


@dataclass(frozen=True)
class Connected:
    """The link is up (or ``error``: it is not)."""

    error: str | None = None


@dataclass(frozen=True)
class PreflightDone:
    """The preflight's verdict: the problems found ('' free: none)."""

    problems: tuple[str, ...]
    t: float = 0.0  # [s] run time


@dataclass(frozen=True)
class ArmDone:
    """After the arming request: the vehicle's status (None: not reported) or an interrupt."""

    vehicle: VehicleStatus | None
    interrupted: str | None = None
    t: float = 0.0  # [s] run time


Inputs = Tick | Connected | PreflightDone | ArmDone


class ActionKind(str, Enum):
    NONE = "none"  # nothing to send (before take-off)
    FLY = "fly"  # step the controllers on plan sample k, send the command
    SEND = "send"  # send ``command`` as it is (blind landing)
    STOP = "stop"  # stop the motors; the flight is over


@dataclass(frozen=True)
class Action:
    """What the loop does this tick."""

    kind: ActionKind
    mode: Mode
    plan: ReferencePlan | None = None
    k: int = 0
    new_plan: bool = False  # ``plan`` is a new landing plan: fly it with the safety LQRs
    command: Command | None = None
    events: tuple[tuple[str, str], ...] = ()  # (level, text) for the log
    failsafes: tuple[FailsafeEvent, ...] = ()  # fired on this tick


def initial_state(mission: Mission, Ts: float = TS) -> FlightState:
    return FlightState(mode=Mode.CONNECT, mission=mission, Ts=Ts)


def _evolve(state: FlightState, changes: dict[str, object]) -> FlightState:
    """``dataclasses.replace(state, **changes)`` for the changes of every tick, by copying the
    field dict (FlightState has no ``__post_init__``: the same value). ``changes`` must name
    fields of FlightState."""
    # replace runs __init__ over all 17 fields, each set through object.__setattr__ (frozen):
    # 10 µs against 2 µs for the copy, measured; the loop makes up to five a tick per vehicle.
    new = object.__new__(FlightState)
    fields = new.__dict__
    fields.update(state.__dict__)
    fields.update(changes)
    return new


def _go(state: FlightState, target: Mode, **changes) -> FlightState:
    if (state.mode, target) not in _ALLOWED and state.mode is not target:
        raise AssertionError(f"transition {state.mode.name} → {target.name} is not in the table")
    return replace(state, mode=target, **changes)


# --- the failsafe table ------------------------------------------------------------------------


Detector = Callable[[FlightState, Tick], str | None]


@dataclass(frozen=True)
class Rule:
    """One failsafe: what detects it and how the flight answers, in the air and not."""

    reason: FailsafeReason
    detect: Detector  # the text of the event when it fires, None otherwise
    airborne: Response
    grounded: Response  # before anything spun the motors


def _lost_link(s: FlightState, i: Tick) -> str | None:
    return f"link lost: {i.link_lost}" if i.link_lost is not None else None


def _vehicle(s: FlightState, i: Tick) -> str | None:
    v = i.vehicle
    if v is None:
        return None
    bad = v.problems()
    if bad:
        return f"the vehicle reports {', '.join(bad)} (supervisor.info = 0x{v.bits:04x})"
    if s.can_fly_seen and not v.can_fly:
        return f"the vehicle no longer reports 'can fly' (supervisor.info = 0x{v.bits:04x})"
    return None


def _second_interrupt(s: FlightState, i: Tick) -> str | None:
    if i.interrupts >= 2:
        return f"interrupted again ({i.interrupt_source}): second interrupt, motors stopped"
    return None


def pose_age(pose: PoseSample | None, now: float) -> float:
    """[s] how old the newest pose is at ``now``: since it was sampled on the vehicle when the
    driver knows that (``sampled_t``), else since it arrived; inf without a pose."""
    if pose is None:
        return math.inf
    if math.isnan(pose.sampled_t):
        return now - pose.t
    return now - min(pose.t, pose.sampled_t)


def _stale(s: FlightState, i: Tick) -> str | None:
    if s.blind is not None:
        return None
    limit = s.mission.failsafe.stale_pose_s
    since = math.inf if i.pose is None else i.now - i.pose.t
    if since > limit:
        return f"no pose sample for {since:.3f} s (limit failsafe.stale_pose_s = {limit} s)"
    age = pose_age(i.pose, i.now)
    if age > limit:
        return (
            f"the pose is old, not missing: the newest was sampled {age:.3f} s ago and arrived "
            f"{since:.3f} s ago (limit failsafe.stale_pose_s = {limit} s); the radio link is "
            "likely saturated and poses queue up on it: fly fewer vehicles per Crazyradio "
            "(docs/radio.md)"
        )
    return None


def _ref_z(s: FlightState) -> float:
    assert s.plan is not None
    return float(s.plan.positions[min(s.k, s.plan.length - 1), 2])


def _no_climb(s: FlightState, i: Tick) -> str | None:
    if s.climbed or s.response is not None or i.pose is None:
        return None
    if s.mode not in (Mode.TAKEOFF, Mode.TRANSIT):
        return None
    bound = climb_bound_s(s)
    if i.t - s.takeoff_t >= bound:
        need = CLIMB_FRACTION * s.mission.takeoff.height_m
        return (
            f"the vehicle did not climb: z = {i.pose.position[2]:.3f} m after {bound:.2f} s of "
            f"take-off (needs {need:.2f} m, {CLIMB_FRACTION:g} of takeoff.height_m)"
        )
    return None


def _on_floor(s: FlightState, i: Tick) -> str | None:
    if not s.climbed or i.pose is None or s.blind is not None:
        return None
    if math.isfinite(s.floor_since) and i.t - s.floor_since >= FLOOR_S:
        return (
            f"the vehicle is on the floor (z = {i.pose.position[2]:.3f} m for {FLOOR_S:g} s) "
            f"while the reference is at {_ref_z(s):.2f} m"
        )
    return None


def _interrupt(s: FlightState, i: Tick) -> str | None:
    if i.interrupts > s.interrupts:
        return f"interrupted ({i.interrupt_source})"
    return None


def _geofence(s: FlightState, i: Tick) -> str | None:
    fence = s.mission.geofence
    if i.pose is None or fence.contains(i.pose.position):
        return None
    return (
        f"position {np.round(i.pose.position, 3).tolist()} m outside the geofence "
        f"({fence.violation(i.pose.position)})"
    )


def _low_battery(s: FlightState, i: Tick) -> str | None:
    lim = s.mission.failsafe.low_battery_v
    if math.isfinite(i.battery_v) and i.battery_v < lim:
        return f"battery {i.battery_v:.2f} V below failsafe.low_battery_v = {lim} V"
    return None


def _swarm(s: FlightState, i: Tick) -> str | None:
    return i.swarm


def _controller(s: FlightState, i: Tick) -> str | None:
    if i.controller_error is None:
        return None
    return f"{i.controller_error}; landing with the safety LQR"


R = FailsafeReason
PRIORITY: tuple[Rule, ...] = (
    Rule(R.LOST_LINK, _lost_link, Response.MOTOR_STOP, Response.MOTOR_STOP),
    Rule(R.VEHICLE, _vehicle, Response.MOTOR_STOP, Response.MOTOR_STOP),
    Rule(R.INTERRUPT, _second_interrupt, Response.MOTOR_STOP, Response.MOTOR_STOP),
    Rule(R.NO_CLIMB, _no_climb, Response.MOTOR_STOP, Response.MOTOR_STOP),
    Rule(R.ON_FLOOR, _on_floor, Response.MOTOR_STOP, Response.MOTOR_STOP),
    Rule(R.STALE_POSE, _stale, Response.BLIND_LAND, Response.MOTOR_STOP),
    Rule(R.INTERRUPT, _interrupt, Response.LAND, Response.MOTOR_STOP),
    Rule(R.SWARM, _swarm, Response.LAND, Response.MOTOR_STOP),
    Rule(R.GEOFENCE, _geofence, Response.LAND, Response.LAND),
    Rule(R.LOW_BATTERY, _low_battery, Response.LAND, Response.LAND),
    Rule(R.CONTROLLER_FAILURE, _controller, Response.LAND, Response.LAND),
)
"""The failsafes, highest priority first (the table in docs/flight.md is generated from it)."""

SEVERITY = {None: 0, Response.LAND: 1, Response.BLIND_LAND: 2, Response.MOTOR_STOP: 3}

# Geofence and battery are only judged in the air (on the floor before take-off, the preflight
# has already checked both).
_AIR_ONLY = frozenset({R.GEOFENCE, R.LOW_BATTERY})


def climb_bound_s(s: FlightState) -> float:
    """[s] from the first flying tick: the planned take-off time plus CLIMB_MARGIN_S."""
    assert s.plan is not None
    end = s.plan.phase_start(Phase.GOTO)
    end = s.plan.length if end < 0 else end
    return end * s.Ts + CLIMB_MARGIN_S


def priority_table() -> str:
    """:data:`PRIORITY` as a Markdown table (docs/flight.md holds it)."""
    rows = [
        "| priority | failsafe | fires when | response in the air | before take-off |",
        "|---:|---|---|---|---|",
    ]
    for n, r in enumerate(PRIORITY, 1):
        doc = (r.detect.__doc__ or "").strip()
        rows.append(f"| {n} | {r.reason.value} | {doc} | {r.airborne.value} | {r.grounded.value} |")
    return "\n".join(rows)


_lost_link.__doc__ = "the driver reports the link gone"
_vehicle.__doc__ = "supervisor.info shows tumbled, locked or crashed, or loses 'can fly'"
_second_interrupt.__doc__ = "a second Ctrl-C or SIGTERM"
_no_climb.__doc__ = (
    "below CLIMB_FRACTION of the take-off height after the planned take-off + CLIMB_MARGIN_S"
)
_on_floor.__doc__ = "below FLOOR_Z_M for FLOOR_S while the reference is above FLOOR_REF_Z_M"
_stale.__doc__ = "no new pose sample for failsafe.stale_pose_s, or the newest sampled longer ago"
_interrupt.__doc__ = "Ctrl-C or SIGTERM"
_geofence.__doc__ = "the measured position outside the geofence box"
_low_battery.__doc__ = "filtered battery voltage below failsafe.low_battery_v"
_swarm.__doc__ = (
    "several vehicles: two closer than min_separation_m, or another one's link lost with "
    "swarm.lost_link = 'land-all'"
)
_controller.__doc__ = "a controller step raises or returns a non-finite input"


# --- step ----------------------------------------------------------------------------------


def step(state: FlightState, inputs: Inputs) -> tuple[FlightState, Action]:
    """The next state and what to do, from the state and this step's inputs. Pure."""
    if state.mode in TERMINAL:
        return state, Action(ActionKind.NONE, state.mode)
    if isinstance(inputs, Connected):
        return _connected(state, inputs)
    if isinstance(inputs, PreflightDone):
        return _preflight(state, inputs)
    if isinstance(inputs, ArmDone):
        return _armed(state, inputs)
    return _tick(state, inputs)


def _connected(state: FlightState, i: Connected) -> tuple[FlightState, Action]:
    _expect(state, Mode.CONNECT)
    if i.error is not None:
        s = _go(state, Mode.STOPPED)
        return s, Action(ActionKind.NONE, s.mode, events=(("error", i.error),))
    s = _go(state, Mode.PREFLIGHT)
    return s, Action(ActionKind.NONE, s.mode)


def _preflight(state: FlightState, i: PreflightDone) -> tuple[FlightState, Action]:
    _expect(state, Mode.PREFLIGHT)
    if i.problems:
        text = "preflight failed: " + "; ".join(i.problems)
        ev = FailsafeEvent(i.t, FailsafeReason.PREFLIGHT, Response.MOTOR_STOP, text)
        s = _go(state, Mode.STOPPED, failsafe=ev)
        return s, Action(ActionKind.NONE, s.mode, events=(("error", text),), failsafes=(ev,))
    s = _go(state, Mode.ARM)
    return s, Action(ActionKind.NONE, s.mode)


def _armed(state: FlightState, i: ArmDone) -> tuple[FlightState, Action]:
    _expect(state, Mode.ARM)
    text = None
    if i.interrupted is not None:
        text = f"interrupted ({i.interrupted}) before take-off; nothing flew"
    elif i.vehicle is not None and (i.vehicle.problems() or not i.vehicle.can_fly):
        text = (
            "the vehicle does not report 'can fly' after the arming request "
            f"(supervisor.info = 0x{i.vehicle.bits:04x}: {i.vehicle.describe()}); "
            + i.vehicle.fix()
        )
    if text is not None:
        reason = FailsafeReason.INTERRUPT if i.interrupted else FailsafeReason.PREFLIGHT
        ev = FailsafeEvent(i.t, reason, Response.MOTOR_STOP, text)
        s = _go(state, Mode.STOPPED, failsafe=ev)
        return s, Action(ActionKind.STOP, s.mode, events=(("error", text),), failsafes=(ev,))
    s = _go(state, Mode.TAKEOFF, can_fly_seen=i.vehicle is not None)
    return s, Action(ActionKind.NONE, s.mode)


SATURATED_LOG_SHARE = 0.5
"""Below this share of the variance log's rate during the preflight, the link is saturated."""


def preflight_problems(
    mission: Mission,
    info: PreflightInfo,
    pose: PoseSample | None,
    vehicle: VehicleStatus | None,
) -> tuple[str, ...]:
    """Why the vehicle must not take off, each with its fix (empty: it may)."""
    fs = mission.failsafe
    problems = []
    if vehicle is not None and vehicle.problems():
        problems.append(
            f"the vehicle reports {', '.join(vehicle.problems())} (supervisor.info = "
            f"0x{vehicle.bits:04x}); {vehicle.fix()}"
        )
    if math.isfinite(info.battery_v) and info.battery_v < fs.min_preflight_battery_v:
        problems.append(
            f"battery {info.battery_v:.2f} V is below failsafe.min_preflight_battery_v = "
            f"{fs.min_preflight_battery_v} V; charge or swap it"
        )
    if not info.estimator_converged:
        starved = info.variance_rate_hz < SATURATED_LOG_SHARE * info.variance_rate_expected_hz
        problems.append(
            f"the position estimate did not converge within failsafe.estimator_timeout_s = "
            f"{fs.estimator_timeout_s} s; "
            + (
                f"only {info.variance_rate_hz:.1f} estimator samples/s arrived of the log's "
                f"{info.variance_rate_expected_hz:.0f}: the radio link is saturated and the "
                "vehicle drops log packets (fewer vehicles per Crazyradio, or a radio each: "
                "docs/radio.md)"
                if starved
                else "check the Lighthouse base stations"
            )
        )
    if fs.require_lighthouse and info.lighthouse_status != 2:
        problems.append(
            f"Lighthouse status is {info.lighthouse_status} (2 = data reaching the "
            "estimator); check the deck and the base stations"
        )
    if pose is None:
        problems.append("no pose sample arrived from the stateEstimate log block")
    elif not mission.geofence.contains(pose.position):
        problems.append(
            f"the vehicle is at {np.round(pose.position, 3).tolist()} m, outside the "
            f"geofence ({mission.geofence.violation(pose.position)}); move it inside"
        )
    return tuple(problems)


def _expect(state: FlightState, mode: Mode) -> None:
    if state.mode is not mode:
        raise ValueError(f"input for {mode.name} in state {state.mode.name}")


def start(state: FlightState, plan: ReferencePlan) -> FlightState:
    """The armed state with its nominal plan, ready for the first tick."""
    _expect(state, Mode.TAKEOFF)
    return replace(state, plan=plan, k=0)


def _landing_plan(state: FlightState, position, hold_s: float | None = None) -> ReferencePlan:
    return build_plan(landing_segments(state.mission, position, state.Ts, hold_s), 1, state.Ts)


def _tick(state: FlightState, i: Tick) -> tuple[FlightState, Action]:
    if state.mode not in FLYING or state.plan is None:
        raise ValueError(f"a tick in state {state.mode.name} (no plan to fly)")
    m = state.mission
    events: list[tuple[str, str]] = []
    fired: list[FailsafeEvent] = []

    # ---- bookkeeping the detectors read (one new state for all of it) ----------------------
    k = state.k + i.ticks
    changes: dict[str, object] = {"k": k}
    if not math.isfinite(state.takeoff_t):
        changes["takeoff_t"] = i.t
    pose = i.pose
    climbed = state.climbed
    if pose is not None and not climbed and pose.position[2] >= CLIMB_FRACTION * m.takeoff.height_m:
        changes["climbed"] = climbed = True
    if i.vehicle is not None and i.vehicle.can_fly and not state.can_fly_seen:
        changes["can_fly_seen"] = True
    if pose is not None and climbed and state.blind is None and k < state.plan.length:
        low = (
            pose.position[2] < FLOOR_Z_M
            and float(state.plan.positions[k, 2]) > FLOOR_REF_Z_M  # the reference height
        )
        if not low:
            if not math.isnan(state.floor_since):
                changes["floor_since"] = math.nan
        elif not math.isfinite(state.floor_since):
            changes["floor_since"] = i.t
    s = _evolve(state, changes)

    # ---- failsafes, in priority order ----------------------------------------------------------
    decided: Response | None = None
    for rule in PRIORITY:
        if rule.reason in _AIR_ONLY and not s.airborne:
            continue
        text = rule.detect(s, i)
        if text is None:
            continue
        response = rule.airborne if s.airborne else rule.grounded
        if SEVERITY[response] <= SEVERITY[s.response]:
            continue
        ev = FailsafeEvent(t=i.t, reason=rule.reason, response=response, text=text)
        fired.append(ev)
        events.append(("error", f"failsafe {rule.reason.value}: {text} → {response.value}"))
        if s.failsafe is None:
            s = replace(s, failsafe=ev)
        if rule.reason is R.INTERRUPT:
            s = replace(s, interrupts=i.interrupts)
        decided = response
        break

    if decided is Response.MOTOR_STOP:
        if not s.airborne:
            events.append(("error", "not airborne: motors stopped"))
        s = _go(s, Mode.STOPPED, response=decided)
        action = Action(
            ActionKind.STOP,
            s.mode,
            plan=s.plan,
            k=s.k,
            events=tuple(events),
            failsafes=tuple(fired),
        )
        return s, action
    if decided is Response.BLIND_LAND:
        z0 = s.last_pose.position[2] if s.last_pose is not None else m.takeoff.height_m
        s = _go(s, Mode.BLIND_LAND, response=decided, blind=Blind(i.t, float(z0), -1))
    if pose is not None and s.blind is None and s.last_pose is not pose:
        s = _evolve(s, {"last_pose": pose})

    # ---- blind landing: open loop until the pose returns ------------------------------------
    if s.blind is not None:
        b = s.blind
        stale = pose_age(i.pose, i.now) > m.failsafe.stale_pose_s
        if stale:
            s = replace(s, blind=replace(b, stale_seq=pose.seq if pose is not None else -1))
        elif (
            pose.seq - b.stale_seq >= RESUME_SAMPLES
            and pose.position[2] > m.landing.cutoff_height_m + RESUME_MARGIN_M
        ):
            # The pose is back (RESUME_SAMPLES new samples since it was last stale, the
            # newest fresh) and the vehicle is still in the air: land closed loop from
            # where it is, with the safety LQR.
            events.append(
                (
                    "warning",
                    f"pose back after {i.t - b.since_t:.2f} s of blind landing, at "
                    f"{np.round(pose.position, 3).tolist()} m: landing closed loop "
                    "with the safety LQR",
                )
            )
            plan = _landing_plan(s, pose.position, RESUME_HOLD_S)
            s = _go(s, Mode.LAND, blind=None, response=Response.LAND, plan=plan, k=0)
            s = replace(s, last_pose=pose)
            return _fly(s, events, fired, new_plan=True)
        if pose is not None:
            s = replace(s, last_pose=pose)
        command = blind_landing_command(
            mode=m.command_mode,
            elapsed_s=i.t - b.since_t,
            settle_s=m.failsafe.blind_landing_s,
            mass_kg=m.limits.mass_kg,
            z_start=b.z0,
            descent_speed=m.landing.descent_speed,
        )
        kind = ActionKind.SEND
        if command is None:
            s = _go(s, Mode.DONE)
            events.append(("info", "motors stopped"))
            kind = ActionKind.STOP
        else:
            s = replace(s, airborne=True)
        action = Action(
            kind,
            Mode.BLIND_LAND,
            plan=s.plan,
            k=s.k,
            command=command,
            events=tuple(events),
            failsafes=tuple(fired),
        )
        return s, action

    if decided is Response.LAND:
        assert pose is not None  # a stale pose would have gone blind above
        plan = _landing_plan(s, pose.position)
        s = _go(s, Mode.LAND, response=decided, plan=plan, k=0)
        return _fly(s, events, fired, new_plan=True)

    # ---- the plan --------------------------------------------------------------------------
    plan = s.plan
    if s.k >= plan.length:
        return _finish(s, events, fired, Mode.LAND if s.mode is Mode.LAND else s.mode)
    phase = plan.phases[s.k]
    target = _PLAN_MODE[phase]
    if target is not s.mode:
        if s.mode is Mode.TRACK and target is Mode.LAND and s.response is None:
            s = replace(s, track_end=True)
        s = _go(s, target)
    if (
        s.mode is Mode.LAND
        and plan.positions[s.k, 2] <= m.landing.cutoff_height_m
        and pose.position[2] <= m.landing.cutoff_height_m + RESUME_MARGIN_M
    ):
        return _finish(s, events, fired, Mode.LAND)
    return _fly(s, events, fired)


def _fly(
    s: FlightState, events: list, fired: list, new_plan: bool = False
) -> tuple[FlightState, Action]:
    if not s.airborne:
        s = _evolve(s, {"airborne": True})
    action = Action(
        ActionKind.FLY,
        s.mode,
        plan=s.plan,
        k=s.k,
        new_plan=new_plan,
        events=tuple(events),
        failsafes=tuple(fired),
    )
    return s, action


def _finish(s: FlightState, events: list, fired: list, shown: Mode) -> tuple[FlightState, Action]:
    plan, k = s.plan, s.k
    if s.mode is not Mode.LAND:
        s = _go(s, Mode.LAND)  # a plan always ends in its landing
    s = _go(s, Mode.DONE)
    events.append(("info", "motors stopped"))
    action = Action(
        ActionKind.STOP, shown, plan=plan, k=k, events=tuple(events), failsafes=tuple(fired)
    )
    return s, action


def completed(state: FlightState) -> bool:
    """The mission did its job: the whole track flown, no failsafe, landed."""
    return state.mode is Mode.DONE and state.failsafe is None and state.track_end
