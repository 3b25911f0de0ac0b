"""The flight state machine, table-driven: every transition and the failsafe priority.

Pure: no clock, driver, controller or simulator — states and inputs are built by hand and
``step`` is called directly.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from groundstation.drivers.base import SUPERVISOR_BITS, PoseSample, PreflightInfo, VehicleStatus
from groundstation.flight import machine as M
from groundstation.flight.failsafe import FailsafeReason, Response
from groundstation.flight.machine import (
    PRIORITY,
    TRANSITIONS,
    ActionKind,
    ArmDone,
    Connected,
    Mode,
    PreflightDone,
    Tick,
    step,
)
from groundstation.flight.phases import Phase, mission_plan
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
HOVER = load_mission(ROOT / "missions" / "hover.toml")
PLAN = mission_plan(HOVER, np.array([0.0, 0.0, 0.0]), horizon=1)
K_GOTO = PLAN.phase_start(Phase.GOTO)
K_TRACK = PLAN.phase_start(Phase.TRACK)
K_LAND = PLAN.phase_start(Phase.LAND)
T_STALE = HOVER.failsafe.stale_pose_s


def bits(*names: str) -> int:
    return sum(1 << SUPERVISOR_BITS.index(n) for n in names)


OK_VEHICLE = VehicleStatus(bits=bits("can be armed", "armed", "can fly"), t=0.0)


def vehicle(*names: str) -> VehicleStatus:
    return VehicleStatus(bits=bits(*names), t=0.0)


def pose(p, t: float, seq: int = 100) -> PoseSample:
    return PoseSample(
        t=t,
        position=np.asarray(p, float),
        velocity=np.zeros(3),
        quaternion=np.array([0.0, 0.0, 0.0, 1.0]),
        seq=seq,
    )


def at(mode: Mode, k: int, **changes) -> M.FlightState:
    """A flying state at plan sample k (airborne, climbed unless told otherwise)."""
    base = dict(airborne=True, climbed=True, takeoff_t=0.0, can_fly_seen=True)
    return M.FlightState(mode=mode, mission=HOVER, plan=PLAN, k=k, **{**base, **changes})


def tick(s: M.FlightState, p=None, **kw) -> Tick:
    """A healthy tick on the reference of sample s.k (fresh pose, full battery)."""
    t = kw.pop("t", 5.0)
    if p is None:
        p = PLAN.positions[min(s.k, PLAN.length - 1)]
    args = dict(t=t, now=t, ticks=0, pose=pose(p, t), battery_v=4.0, vehicle=OK_VEHICLE)
    args.update(kw)
    return Tick(**args)


OUTSIDE = np.array([5.0, 0.0, 0.8])  # outside the hover mission's geofence in x
BLIND = M.Blind(since_t=4.0, z0=0.8, stale_seq=90)


# --- every transition of the table ------------------------------------------------------------

CASES = [
    # (name, state, inputs, expected mode, expected action kind)
    ("connected", M.initial_state(HOVER), Connected(), Mode.PREFLIGHT, ActionKind.NONE),
    ("connect failed", M.initial_state(HOVER), Connected("no answer"), Mode.STOPPED, None),
    (
        "checks pass",
        replace(M.initial_state(HOVER), mode=Mode.PREFLIGHT),
        PreflightDone(()),
        Mode.ARM,
        ActionKind.NONE,
    ),
    (
        "refused",
        replace(M.initial_state(HOVER), mode=Mode.PREFLIGHT),
        PreflightDone(("battery low",)),
        Mode.STOPPED,
        ActionKind.NONE,
    ),
    (
        "can fly",
        replace(M.initial_state(HOVER), mode=Mode.ARM),
        ArmDone(OK_VEHICLE),
        Mode.TAKEOFF,
        ActionKind.NONE,
    ),
    (
        "firmware without supervisor",
        replace(M.initial_state(HOVER), mode=Mode.ARM),
        ArmDone(None),
        Mode.TAKEOFF,
        ActionKind.NONE,
    ),
    (
        "cannot fly after arming",
        replace(M.initial_state(HOVER), mode=Mode.ARM),
        ArmDone(vehicle("can be armed", "armed")),
        Mode.STOPPED,
        ActionKind.STOP,
    ),
    (
        "interrupted while arming",
        replace(M.initial_state(HOVER), mode=Mode.ARM),
        ArmDone(OK_VEHICLE, interrupted="Ctrl-C"),
        Mode.STOPPED,
        ActionKind.STOP,
    ),
    ("plan reaches transit", at(Mode.TAKEOFF, K_GOTO - 1), "ticks=1", Mode.TRANSIT, ActionKind.FLY),
    ("plan reaches track", at(Mode.TRANSIT, K_TRACK - 1), "ticks=1", Mode.TRACK, ActionKind.FLY),
    ("track flown", at(Mode.TRACK, K_LAND - 1), "ticks=1", Mode.LAND, ActionKind.FLY),
    ("geofence in track", at(Mode.TRACK, K_TRACK + 10), {"p": OUTSIDE}, Mode.LAND, ActionKind.FLY),
    (
        "low battery in take-off",
        at(Mode.TAKEOFF, 50, climbed=False),
        {"battery_v": 3.0, "t": 0.5},
        Mode.LAND,
        ActionKind.FLY,
    ),
    (
        "interrupt in transit",
        at(Mode.TRANSIT, K_GOTO + 5),
        {"interrupts": 1},
        Mode.LAND,
        ActionKind.FLY,
    ),
    (
        "geofence in the nominal landing",
        at(Mode.LAND, K_LAND + 5),
        {"p": OUTSIDE},
        Mode.LAND,
        ActionKind.FLY,
    ),
    (
        "stale in take-off",
        at(Mode.TAKEOFF, 50, climbed=False),
        {"stale": True, "t": 0.5},
        Mode.BLIND_LAND,
        ActionKind.SEND,
    ),
    (
        "stale in transit",
        at(Mode.TRANSIT, K_GOTO + 5),
        {"stale": True},
        Mode.BLIND_LAND,
        ActionKind.SEND,
    ),
    (
        "stale in track",
        at(Mode.TRACK, K_TRACK + 5),
        {"stale": True},
        Mode.BLIND_LAND,
        ActionKind.SEND,
    ),
    (
        "stale in landing",
        at(Mode.LAND, K_LAND + 5),
        {"stale": True},
        Mode.BLIND_LAND,
        ActionKind.SEND,
    ),
    (
        "pose back in the air",
        at(Mode.BLIND_LAND, K_TRACK, blind=BLIND, response=Response.BLIND_LAND),
        {"p": [0.0, 0.0, 0.5]},
        Mode.LAND,
        ActionKind.FLY,
    ),
    ("landed", at(Mode.LAND, PLAN.length - 2), {"p": [0.0, 0.0, 0.01]}, Mode.DONE, ActionKind.STOP),
    ("plan ended", at(Mode.LAND, PLAN.length - 1), "ticks=1", Mode.DONE, ActionKind.STOP),
    (
        "blind descent over",
        at(
            Mode.BLIND_LAND,
            K_TRACK,
            blind=replace(BLIND, since_t=-60.0),
            response=Response.BLIND_LAND,
        ),
        {"stale": True},
        Mode.DONE,
        ActionKind.STOP,
    ),
    (
        "lost link in take-off",
        at(Mode.TAKEOFF, 50),
        {"link_lost": "gone"},
        Mode.STOPPED,
        ActionKind.STOP,
    ),
    (
        "lost link in transit",
        at(Mode.TRANSIT, K_GOTO + 5),
        {"link_lost": "gone"},
        Mode.STOPPED,
        ActionKind.STOP,
    ),
    (
        "tumbled in track",
        at(Mode.TRACK, K_TRACK + 5),
        {"vehicle": vehicle("tumbled")},
        Mode.STOPPED,
        ActionKind.STOP,
    ),
    (
        "second interrupt in landing",
        at(Mode.LAND, K_LAND + 5, response=Response.LAND, interrupts=1),
        {"interrupts": 2},
        Mode.STOPPED,
        ActionKind.STOP,
    ),
    (
        "locked in blind landing",
        at(Mode.BLIND_LAND, K_TRACK, blind=BLIND, response=Response.BLIND_LAND),
        {"stale": True, "vehicle": vehicle("locked")},
        Mode.STOPPED,
        ActionKind.STOP,
    ),
]


def _inputs(state: M.FlightState, spec):
    if not isinstance(spec, (dict, str)):
        return spec
    if spec == "ticks=1":
        return tick(state, PLAN.positions[min(state.k + 1, PLAN.length - 1)], ticks=1)
    spec = dict(spec)
    p = spec.pop("p", None)
    stale = spec.pop("stale", False)
    i = tick(state, p, **spec)
    if stale:
        i = replace(i, pose=replace(i.pose, t=i.now - 2 * T_STALE))
    return i


@pytest.mark.parametrize(
    ("state", "inputs", "mode", "kind"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_transition(state, inputs, mode, kind):
    new, action = step(state, _inputs(state, inputs))
    assert new.mode is mode
    if kind is not None:
        assert action.kind is kind


def test_every_row_of_the_table_is_exercised():
    seen = set()
    for _, state, inputs, mode, _ in CASES:
        new, _ = step(state, _inputs(state, inputs))
        assert new.mode is mode
        seen.add((state.mode, new.mode))
    table = {(t.source, t.target) for t in TRANSITIONS}
    assert table == seen, f"not exercised: {table - seen}; not in the table: {seen - table}"


def test_a_change_outside_the_table_is_refused():
    with pytest.raises(AssertionError, match="not in the table"):
        M._go(M.initial_state(HOVER), Mode.TRACK)


def test_terminal_states_stay():
    for mode in (Mode.STOPPED, Mode.DONE):
        s = at(mode, 10)
        new, action = step(s, tick(s))
        assert new is s and action.kind is ActionKind.NONE


# --- the failsafe priority -----------------------------------------------------------------------

# What makes each rule fire on the base state (TRACK, airborne, climbed): a change of state
# and of the tick's inputs.
FIRE = {
    "lost-link": ({}, {"link_lost": "radio gone"}),
    "vehicle-state": ({}, {"vehicle": vehicle("crashed")}),
    "interrupt-2": ({"interrupts": 1}, {"interrupts": 2}),
    "no-climb": (
        {"mode": Mode.TAKEOFF, "k": 50, "climbed": False, "takeoff_t": -60.0},
        {"p": [0.0, 0.0, 0.0]},
    ),
    "on-floor": ({"floor_since": 0.0}, {"p": [0.0, 0.0, 0.0]}),
    "stale-pose": ({}, {"stale": True}),
    "interrupt": ({}, {"interrupts": 1}),
    "swarm": ({}, {"swarm": "vehicles a and b are 0.3 m apart"}),
    "geofence": ({}, {"p": OUTSIDE}),
    "low-battery": ({}, {"battery_v": 3.0}),
    "controller-failure": ({}, {"controller_error": "RuntimeError: boom"}),
}
RULE_KEYS = [
    "lost-link",
    "vehicle-state",
    "interrupt-2",
    "no-climb",
    "on-floor",
    "stale-pose",
    "interrupt",
    "swarm",
    "geofence",
    "low-battery",
    "controller-failure",
]


def _fire(keys):
    s_changes, i_changes = {}, {}
    for key in keys:
        s_c, i_c = FIRE[key]
        s_changes.update(s_c)
        for name, v in i_c.items():
            if name == "p" and "p" in i_changes:
                # a position that makes both fire: outside the fence in x, at the floor in z
                v = [max(i_changes["p"][0], v[0]), 0.0, min(i_changes["p"][2], v[2])]
            i_changes[name] = v
    s_changes = {"mode": Mode.TRACK, "k": K_TRACK + 20, **s_changes}
    state = at(**s_changes)
    return state, _inputs(state, i_changes)


def test_the_table_is_in_the_documented_order():
    assert [r.reason.value for r in PRIORITY] == [k.removesuffix("-2") for k in RULE_KEYS]


@pytest.mark.parametrize("key", RULE_KEYS)
def test_each_rule_fires_alone_with_its_response(key):
    state, inputs = _fire([key])
    new, action = step(state, inputs)
    rule = PRIORITY[RULE_KEYS.index(key)]
    assert [f.reason for f in action.failsafes] == [rule.reason]
    assert action.failsafes[0].response is rule.airborne
    assert new.failsafe == action.failsafes[0]
    expected = {
        Response.MOTOR_STOP: Mode.STOPPED,
        Response.BLIND_LAND: Mode.BLIND_LAND,
        Response.LAND: Mode.LAND,
    }[rule.airborne]
    assert new.mode is expected


PAIRS = [
    (a, b)
    for i, a in enumerate(RULE_KEYS)
    for b in RULE_KEYS[i + 1 :]
    if {a, b} != {"no-climb", "on-floor"}  # one needs a climbed vehicle, the other not
    and {a, b} != {"interrupt-2", "interrupt"}  # the same input
]


@pytest.mark.parametrize(("high", "low"), PAIRS, ids=[f"{a}>{b}" for a, b in PAIRS])
def test_the_higher_rule_wins(high, low):
    state, inputs = _fire([high, low])
    _, action = step(state, inputs)
    assert [f.reason for f in action.failsafes] == [PRIORITY[RULE_KEYS.index(high)].reason]


def test_no_rule_fires_on_a_healthy_tick():
    state, inputs = _fire([])
    new, action = step(state, inputs)
    assert action.failsafes == () and new.mode is Mode.TRACK and action.kind is ActionKind.FLY


@pytest.mark.parametrize(
    ("key", "response", "fires"),
    [
        ("geofence", Response.LAND, False),  # a landing under way is not restarted
        ("low-battery", Response.LAND, False),
        ("interrupt", Response.LAND, False),
        ("stale-pose", Response.LAND, True),  # escalates to blind
        ("lost-link", Response.LAND, True),
        ("interrupt", Response.BLIND_LAND, False),
        ("geofence", Response.BLIND_LAND, False),
        ("vehicle-state", Response.BLIND_LAND, True),
    ],
)
def test_only_an_escalation_fires(key, response, fires):
    state, inputs = _fire([key])
    if response is Response.BLIND_LAND:
        state = replace(state, mode=Mode.BLIND_LAND, blind=BLIND, response=response)
        inputs = replace(inputs, pose=replace(inputs.pose, t=inputs.now - 2 * T_STALE))
    else:
        state = replace(state, mode=Mode.LAND, response=response, k=K_LAND + 5)
        if inputs.pose.position[0] < 1.0:  # on the landing's reference, unless outside
            inputs = replace(inputs, pose=replace(inputs.pose, position=PLAN.positions[K_LAND + 5]))
    _, action = step(state, inputs)
    assert bool(action.failsafes) is fires


@pytest.mark.parametrize(
    ("key", "mode"),
    [
        ("stale-pose", Mode.STOPPED),  # cannot land blind what never flew
        ("interrupt", Mode.STOPPED),
        ("geofence", Mode.TAKEOFF),  # judged only in the air
        ("low-battery", Mode.TAKEOFF),
    ],
)
def test_before_take_off(key, mode):
    state, inputs = _fire([key])
    state = replace(state, mode=Mode.TAKEOFF, k=0, airborne=False, climbed=False)
    inputs = replace(inputs, t=0.0)
    new, _ = step(state, inputs)
    assert new.mode is mode


# --- the vehicle checks ------------------------------------------------------------------------


def test_climb_bound_stops_a_vehicle_that_stays_down():
    s = at(Mode.TAKEOFF, 0, climbed=False, airborne=False, takeoff_t=math.nan)
    bound = M.climb_bound_s(s)
    assert bound == pytest.approx(K_GOTO * 0.01 + M.CLIMB_MARGIN_S)
    t = 0.0
    for k in range(int(round(bound / 0.01)) + 2):
        s, action = step(s, tick(s, [0.0, 0.0, 0.0], t=t, ticks=0 if k == 0 else 1))
        if s.mode is Mode.STOPPED:
            break
        t += 0.01
    assert s.mode is Mode.STOPPED and s.failsafe.reason is FailsafeReason.NO_CLIMB
    assert t == pytest.approx(bound, abs=0.011)


def test_a_climbing_vehicle_is_not_stopped():
    s = at(Mode.TAKEOFF, 0, climbed=False, airborne=False, takeoff_t=math.nan)
    for k in range(K_GOTO + 200):
        ref = PLAN.positions[min(k, PLAN.length - 1)]
        s, action = step(s, tick(s, ref, t=k * 0.01, ticks=0 if k == 0 else 1))
    assert s.failsafe is None and s.mode in (Mode.TRANSIT, Mode.TRACK) and s.climbed


def test_on_the_floor_needs_the_whole_floor_time():
    s = at(Mode.TRACK, K_TRACK + 20)
    t = 5.0
    n = 0
    while s.mode is Mode.TRACK:
        s, _ = step(s, tick(s, [0.0, 0.0, 0.0], t=t, ticks=1))
        t += 0.01
        n += 1
    assert s.failsafe.reason is FailsafeReason.ON_FLOOR
    assert (n - 1) * 0.01 == pytest.approx(M.FLOOR_S, abs=0.011)


def test_losing_can_fly_in_flight_stops():
    s = at(Mode.TRACK, K_TRACK + 20)
    new, action = step(s, tick(s, vehicle=vehicle("can be armed")))
    assert new.mode is Mode.STOPPED and "can fly" in new.failsafe.text


INFO = PreflightInfo(
    battery_v=4.1,
    lighthouse_status=2,
    lighthouse_deck=True,
    estimator_converged=True,
    estimator_settle_s=1.0,
    firmware_protocol=12,
    name="mock://0",
)


@pytest.mark.parametrize(
    ("names", "fix"),
    [
        (("locked",), "restarted"),
        (("crashed",), "--recover-crash"),
        (("tumbled",), "upright"),
        (("crashed", "locked"), "restarted"),
    ],
)
def test_preflight_refuses_a_vehicle_that_cannot_fly(names, fix):
    problems = M.preflight_problems(HOVER, INFO, pose([0, 0, 0], 0.0), vehicle(*names))
    assert len(problems) == 1
    assert all(n in problems[0] for n in names) and fix in problems[0]


def test_preflight_passes_a_healthy_vehicle():
    assert M.preflight_problems(HOVER, INFO, pose([0, 0, 0], 0.0), OK_VEHICLE) == ()
    assert M.preflight_problems(HOVER, INFO, pose([0, 0, 0], 0.0), None) == ()


@pytest.mark.parametrize(
    ("rate", "cause"),
    [
        (0.5, "the radio link is saturated"),
        (9.8, "Lighthouse base stations"),
        (float("nan"), "Lighthouse base stations"),
    ],
)
def test_an_unconverged_estimate_names_a_starved_link_or_the_base_stations(rate, cause):
    info = replace(
        INFO, estimator_converged=False, variance_rate_hz=rate, variance_rate_expected_hz=10.0
    )
    (problem,) = M.preflight_problems(HOVER, info, pose([0, 0, 0], 0.0), OK_VEHICLE)
    assert "did not converge" in problem and cause in problem
    assert ("only 0.5 estimator samples/s arrived of the log's 10" in problem) == (rate == 0.5)


def test_completed_needs_the_track():
    landed = replace(at(Mode.DONE, 0), track_end=True)
    assert M.completed(landed)
    assert not M.completed(replace(landed, track_end=False))
    assert not M.completed(replace(at(Mode.STOPPED, 0), track_end=True))


# --- the docs --------------------------------------------------------------------------------

DOC = ROOT / "docs" / "flight.md"


def _generated(text: str, name: str) -> str:
    m = re.search(
        rf"<!-- generated: machine\.{name}\(\) -->\n(.*?)\n<!-- end generated -->", text, re.S
    )
    assert m, f"docs/flight.md lacks the generated block of {name}"
    return m.group(1)


def test_docs_diagram_is_the_transition_table():
    block = _generated(DOC.read_text(), "mermaid_diagram")
    assert block == f"```mermaid\n{M.mermaid_diagram()}\n```", (
        "docs/flight.md is out of date: paste machine.mermaid_diagram() into its block"
    )
    # and the diagram says the same as the table (parsed back)
    edges = re.findall(r"^\s+(\w+) --> (\w+): (.+)$", block, re.M)
    assert [(Mode[a], Mode[b], c) for a, b, c in edges] == [
        (t.source, t.target, t.trigger) for t in TRANSITIONS
    ]


def test_docs_priority_is_the_table():
    block = _generated(DOC.read_text(), "priority_table")
    assert block == M.priority_table()


def test_an_old_pose_that_arrives_on_time_is_stale():
    """A pose that arrived 10 ms ago but was sampled beyond stale_pose_s ago (a saturated
    link's queue) fires stale-pose, saying it is old rather than missing; a pose sampled
    just within the limit does not."""
    s = at(Mode.TRACK, K_TRACK + 10)
    t = 5.0
    p = PLAN.positions[s.k]
    old = replace(pose(p, t - 0.01), sampled_t=t - T_STALE - 0.01)
    s2, action = M.step(s, tick(s, pose=old, t=t))
    assert s2.mode is Mode.BLIND_LAND
    (fired,) = action.failsafes
    assert fired.reason is FailsafeReason.STALE_POSE
    assert "old, not missing" in fired.text and "docs/radio.md" in fired.text
    recent = replace(pose(p, t - 0.01), sampled_t=t - T_STALE + 0.01)
    s3, action = M.step(s, tick(s, pose=recent, t=t))
    assert s3.mode is Mode.TRACK and not action.failsafes
    assert M.pose_age(recent, t) == pytest.approx(T_STALE - 0.01)
    assert M.pose_age(pose(p, t - 0.01), t) == pytest.approx(0.01)  # sampled_t unknown
