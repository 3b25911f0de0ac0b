"""The timed loop and its failsafes, driven directly (run_mission) on the simulated Crazyflie.

Faults the simulator does not model (a controller that raises, a link that
drops, a battery that sags, a tick that takes too long) are injected by thin
wrappers around the real driver and controllers.
"""

from __future__ import annotations

import dataclasses
import gc
import io
import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.axis_pool import make_axis_set
from groundstation.control.factory import window_rows
from groundstation.core.command import CommandMode
from groundstation.drivers.cflib_driver import CflibDriver
from groundstation.drivers.mock import get_simulated_crazyflie
from groundstation.flight.failsafe import FailsafeReason, Response, blind_landing_command
from groundstation.flight.loop import run_mission
from groundstation.flight.phases import Phase, min_jerk, mission_plan
from groundstation.flightlog import FlightLogWriter
from groundstation.flightlog.integrity import verify_log
from groundstation.flightlog.reader import read_flight_log
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
HOVER = load_mission(ROOT / "missions" / "hover.toml")
LOCKSTEP = "mock://0?lockstep=1"


class WrappedDriver:
    """Delegates to a real driver; ``hook(t)`` may change what it reports."""

    def __init__(self, inner: CflibDriver) -> None:
        self.inner = inner
        self.lost_after = math.inf
        self.battery_after = (math.inf, math.nan)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _t(self) -> float:
        return self.inner.clock.now()

    def link_lost(self):
        if self._t() >= self.lost_after:
            return "radio unplugged (injected)"
        return self.inner.link_lost()

    def battery_v(self) -> float:
        t, v = self.battery_after
        return v if self._t() >= t else self.inner.battery_v()


class FaultyRunner:
    """Wraps an axis set; at tick ``k_fault`` raises, or sleeps ``stall_s`` on the clock."""

    def __init__(self, inner, *, k_fault: int, clock_of, raise_error: bool, stall_s: float = 0.0):
        self.inner = inner
        self.axes = inner.axes
        self.k_fault = k_fault
        self.clock_of = clock_of
        self.raise_error = raise_error
        self.stall_s = stall_s
        self.calls = 0

    def step(self, states, k):
        self.calls += 1
        if self.calls == self.k_fault:
            if self.raise_error:
                raise RuntimeError("injected controller fault")
            clock = self.clock_of()
            clock.sleep_until(clock.now() + self.stall_s)
        return self.inner.step(states, k)


def _fly(mission, *, driver_wrap=None, runner_wrap=None, interrupt=None):
    driver = CflibDriver(LOCKSTEP)
    d = driver_wrap(driver) if driver_wrap else driver
    horizon = window_rows(mission.controller.kind, mission.controller.options)

    def make_runner(buffers):
        inner = make_axis_set(
            mission.controller.kind, tuple(buffers), mission.controller.options, buffers
        )
        return runner_wrap(inner, driver) if runner_wrap else inner

    stream = io.BytesIO()
    log = FlightLogWriter.open(stream, metadata={"mission": mission.name})
    try:
        result = run_mission(
            mission=mission,
            driver=d,
            horizon=horizon,
            make_runner=make_runner,
            log=log,
            interrupt=interrupt,
        )
    finally:
        log.close()
    assert verify_log(stream.getvalue()).ok
    return result


def test_nominal_hover_completes_with_one_action_per_tick():
    result = _fly(HOVER)
    assert result.completed and result.failsafe is None
    track = result.track_records()
    assert len(track) == 1000 and result.stats.track_actions == 1000
    assert result.stats.overruns == 0
    assert result.phases_reached[:3] == ("connect", "preflight", "arm")
    # Lock-step: every period is exactly Ts.
    assert result.stats.jitter().max_ms == pytest.approx(0.0, abs=1e-6)
    err = np.array([np.linalg.norm(r.position - r.reference_position) for r in track])
    assert err.max() < 0.05


def test_overrun_is_counted_and_deadlines_skipped():
    """A tick that takes 35 ms misses the next 3 deadlines: counted once, 3 skipped, no burst."""
    stall_at = 700
    result = _fly(
        HOVER,
        runner_wrap=lambda inner, drv: FaultyRunner(
            inner, k_fault=stall_at, clock_of=lambda: drv.clock, raise_error=False, stall_s=0.035
        ),
    )
    assert result.completed
    assert result.stats.overruns == 1
    assert result.stats.skipped_deadlines == 3
    overrun = [r for r in result.records if r.overrun]
    assert len(overrun) == 1
    i = result.records.index(overrun[0])
    after = result.records[i + 1]
    # the next tick starts at the next free deadline: 40 ms after the stalled one
    assert after.period_s == pytest.approx(0.04, abs=1e-6)
    assert after.t - overrun[0].t == pytest.approx(0.04, abs=1e-6)


def test_controller_failure_lands_with_the_safety_lqr():
    result = _fly(
        HOVER,
        runner_wrap=lambda inner, drv: FaultyRunner(
            inner, k_fault=600, clock_of=lambda: drv.clock, raise_error=True
        ),
    )
    assert not result.completed
    assert result.failsafe.reason is FailsafeReason.CONTROLLER_FAILURE
    assert result.failsafe.response is Response.LAND
    assert "injected controller fault" in result.failsafe.text
    assert result.records[-1].phase == Phase.LAND.value
    assert get_simulated_crazyflie(0).quad._p[2] < 0.1


def test_lost_link_stops_at_once():
    def wrap(d):
        w = WrappedDriver(d)
        w.lost_after = 8.0
        return w

    result = _fly(HOVER, driver_wrap=wrap)
    assert result.failsafe.reason is FailsafeReason.LOST_LINK
    assert result.failsafe.response is Response.MOTOR_STOP
    # nothing is sent after the link is gone
    assert result.records[-1].t < result.failsafe.t + 1e-9


def test_low_battery_in_flight_lands():
    def wrap(d):
        w = WrappedDriver(d)
        w.battery_after = (8.0, 2.9)
        return w

    result = _fly(HOVER, driver_wrap=wrap)
    assert result.failsafe.reason is FailsafeReason.LOW_BATTERY
    assert "below failsafe.low_battery_v" in result.failsafe.text
    assert result.records[-1].phase == Phase.LAND.value
    assert get_simulated_crazyflie(0).quad._p[2] < 0.1


def test_low_battery_before_take_off_is_refused():
    from groundstation.core.errors import FlightError

    driver = CflibDriver("mock://0?lockstep=1&vbat=3.4")
    stream = io.BytesIO()
    log = FlightLogWriter.open(stream, metadata={})
    with pytest.raises(FlightError, match="min_preflight_battery_v"):
        try:
            run_mission(mission=HOVER, driver=driver, horizon=1, make_runner=None, log=log)
        finally:
            log.close()
    assert verify_log(stream.getvalue()).ok
    sim = get_simulated_crazyflie(0)
    # never armed by us, never given thrust: only close_link's zero setpoint arrived
    assert sim.setpoints_received <= 1
    assert sim.quad.controller.setpoint.thrust_pwm == 0.0


# -- pure parts ------------------------------------------------------------------------------


def test_min_jerk_starts_and_ends_at_rest():
    p0, p1 = np.zeros(3), np.array([1.0, -2.0, 0.5])
    pos, vel = min_jerk(p0, p1, 2.0)
    np.testing.assert_allclose(pos[0], p0)
    np.testing.assert_allclose(vel[0], 0.0, atol=1e-12)
    # the sample after the last (t = T) would be p1; the last is within one step of it
    assert np.linalg.norm(pos[-1] - p1) < np.linalg.norm(p1) * 1e-4
    # the peak speed of a minimum-jerk move is 15/8 of the mean speed
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() == pytest.approx(15 / 8 * np.linalg.norm(p1) / 2.0, rel=1e-3)


def test_plan_windows_are_views_of_the_buffer():
    plan = mission_plan(HOVER, np.array([0.1, -0.1, 0.0]), horizon=800)
    w = plan.window(2, 17)
    assert w.base is plan.buffers[2] or np.shares_memory(w, plan.buffers[2])
    assert w.shape == (800, 2)
    # z buffer in axis coordinates: height - 1.25 m
    assert plan.buffers[2][0, 0] == pytest.approx(0.0 - 1.25)
    k = plan.phase_start(Phase.TRACK)
    np.testing.assert_allclose(plan.positions[k], [0.0, 0.0, 0.8])
    # past the end the window holds the final state
    np.testing.assert_allclose(
        plan.window(0, plan.length - 1)[-1], plan.buffers[0][plan.length - 1] * [1, 0]
    )


@pytest.mark.parametrize("mode", [CommandMode.THRUST, CommandMode.ZDISTANCE])
def test_blind_landing_ends_with_motors_off(mode):
    kw = dict(mode=mode, settle_s=1.0, mass_kg=0.032, z_start=0.8, descent_speed=0.3)
    cmds = [blind_landing_command(elapsed_s=t, **kw) for t in np.arange(0.0, 10.0, 0.01)]
    first_none = next(i for i, c in enumerate(cmds) if c is None)
    assert all(c is None for c in cmds[first_none:])
    assert all(c.roll == 0.0 and c.pitch == 0.0 for c in cmds[:first_none])
    if mode is CommandMode.THRUST:
        assert all(c.thrust < 0.032 * 9.81 + 1e-12 for c in cmds[:first_none])
    else:
        z = [c.z for c in cmds[:first_none]]
        assert z[0] == pytest.approx(0.8) and z[-1] == 0.0 and np.all(np.diff(z) <= 0)


class InterruptingDriver(WrappedDriver):
    """Raises the interrupt flag (as the SIGINT handler does) at the given clock times."""

    def __init__(self, inner, interrupt, at: tuple[float, ...]) -> None:
        super().__init__(inner)
        self.interrupt, self.pending = interrupt, list(at)

    def latest_pose(self):
        if self.pending and self._t() >= self.pending[0]:
            self.pending.pop(0)
            self.interrupt.set()
        return self.inner.latest_pose()


def test_interrupt_lands_and_a_second_one_stops_the_motors(monkeypatch):
    from groundstation.flight import failsafe
    from groundstation.flight.loop import Interrupt

    designs = []  # flight-clock times of the safety LQRs' Riccati solutions
    clocks = []
    dare = failsafe.solve_discrete_are

    def counted_dare(*args, **kwargs):
        designs.append(clocks[0].clock.now() if clocks else math.nan)
        return dare(*args, **kwargs)

    monkeypatch.setattr(failsafe, "solve_discrete_are", counted_dare)
    once = Interrupt()

    def wrap(d):
        clocks.append(d)
        return InterruptingDriver(d, once, (9.0,))

    result = _fly(HOVER, interrupt=once, driver_wrap=wrap)
    # the landing's controllers were designed before take-off, not in the tick that
    # started the landing
    assert len(designs) == 3 and max(designs) < 9.0 - 1.0
    assert result.failsafe.reason is FailsafeReason.INTERRUPT
    assert result.records[-1].phase == Phase.LAND.value
    assert result.records[-1].position[2] < 0.1
    landed_after = len(result.records)

    twice = Interrupt()
    result = _fly(
        HOVER, interrupt=twice, driver_wrap=lambda d: InterruptingDriver(d, twice, (9.0, 10.0))
    )
    assert result.failsafe.reason is FailsafeReason.INTERRUPT
    assert twice.count == 2
    # the landing was cut short by the second interrupt: motors stopped mid-air
    assert len(result.records) < landed_after
    assert result.records[-1].position[2] > 0.3


class InterruptAtClock:
    """The flight clock, raising ``interrupt`` (as a signal handler would) once it passes ``at``."""

    def __init__(self, inner, interrupt, at: float) -> None:
        self.inner, self.interrupt, self.at = inner, interrupt, at
        self.fired_at = math.nan

    def now(self) -> float:
        t = self.inner.now()
        if not self.interrupt.is_set() and t >= self.at:
            self.fired_at = t
            self.interrupt.set("SIGTERM")
        return t

    def sleep_until(self, t: float) -> None:
        self.inner.sleep_until(t)


def test_interrupt_during_the_preflight_ends_it_at_once():
    """Raised 0.3 s into the preflight (the estimator needs ≥ 1 s of variance samples to
    converge): the preflight stops within a cancel poll, nothing is armed, the log says so."""
    from groundstation.core.errors import FlightError
    from groundstation.flight.loop import Interrupt

    interrupt = Interrupt()
    driver = CflibDriver(LOCKSTEP)
    connect = driver.connect
    clocks = []

    def connect_then_watch(timeout_s, cancel=None):
        connect(timeout_s, cancel)
        clocks.append(InterruptAtClock(driver.clock, interrupt, driver.clock.now() + 0.3))
        driver.clock = clocks[0]

    driver.connect = connect_then_watch
    stream = io.BytesIO()
    log = FlightLogWriter.open(stream, metadata={})
    with pytest.raises(FlightError, match=r"interrupted \(SIGTERM\) during the preflight"):
        try:
            run_mission(
                mission=HOVER,
                driver=driver,
                horizon=1,
                make_runner=None,
                log=log,
                interrupt=interrupt,
            )
        finally:
            end = clocks[0].inner.now()
            log.close()
    assert verify_log(stream.getvalue()).ok
    # Simulated time from the interrupt to the end: one cancel poll (10 ms waits), not the
    # rest of the convergence.
    assert end - clocks[0].fired_at < 0.05
    flight = read_flight_log(stream.getvalue())
    texts = [e.text for e in flight.events]
    assert any("interrupted (SIGTERM) during the preflight" in t for t in texts)
    assert not any(t.startswith("preflight:") for t in texts)  # it never finished
    assert "phase arm" not in texts
    assert get_simulated_crazyflie(0).quad.controller.setpoint.thrust_pwm == 0.0


class BacklogAtTakeoff(WrappedDriver):
    """After arming, the first pose reads are ``age_s`` old, as when a pause of this process
    (the full garbage collection before take-off) kept cflib from reading its socket."""

    def __init__(self, inner, age_s: float, reads: int) -> None:
        super().__init__(inner)
        self.age_s, self.reads, self.armed = age_s, reads, False

    def arm(self):
        self.inner.arm()
        self.armed = True

    def latest_pose(self):
        p = self.inner.latest_pose()
        if self.armed and self.reads > 0 and p is not None:
            self.reads -= 1
            return dataclasses.replace(p, t=p.t - self.age_s)
        return p


def test_a_pause_before_the_first_tick_is_not_a_stale_pose():
    """The take-off waits for the backlog of pose samples instead of failing on it."""
    age = HOVER.failsafe.stale_pose_s + 0.05
    result = _fly(HOVER, driver_wrap=lambda d: BacklogAtTakeoff(d, age, reads=3))
    assert result.failsafe is None and result.completed
    assert result.records[0].phase == "takeoff"


class ArmSpy(WrappedDriver):
    """Knows whether the vehicle is armed (from arm() to disarm())."""

    armed = False

    def arm(self):
        self.inner.arm()
        self.armed = True

    def disarm(self):
        self.armed = False
        self.inner.disarm()


def test_no_full_garbage_collection_from_arming_to_disarming():
    """The stop-the-world collection (it stops cflib's receive threads too) runs before the
    arm, never while armed, where it would age the pose or stall a tick."""
    seen: list[tuple[int, bool]] = []
    spies: list[ArmSpy] = []

    def wrap(d):
        spies.append(ArmSpy(d))
        return spies[0]

    def record(phase, info):
        if phase == "start" and spies:
            seen.append((info["generation"], spies[0].armed))

    gc.callbacks.append(record)
    try:
        result = _fly(HOVER, driver_wrap=wrap)
    finally:
        gc.callbacks.remove(record)
    assert result.completed
    assert (2, False) in seen  # the one before arming
    assert (2, True) not in seen
    assert (1, True) in seen  # the young generations are still collected in flight
