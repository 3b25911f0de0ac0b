"""The vehicle's own state in the flight's decisions, end to end on the simulated Crazyflie.

Lock-step flights through cflib and the mock firmware's supervisor
(``supervisor.info``): a crashed, locked or tumbled vehicle is refused before anything
is armed; ``recover_crash`` sends the crash-recovery request and a crashed one flies; a
vehicle that cannot climb is stopped within the climb bound; a vehicle that tumbles in
flight ends the flight with a motor stop.
"""

from __future__ import annotations

import dataclasses
import io
import os
from pathlib import Path

import pytest

from groundstation.axis_pool import make_axis_set
from groundstation.control.factory import window_rows
from groundstation.core.errors import FlightError
from groundstation.drivers.cflib_driver import CflibDriver
from groundstation.drivers.mock import get_simulated_crazyflie
from groundstation.flight import machine
from groundstation.flight.failsafe import FailsafeReason, Response
from groundstation.flight.loop import run_mission
from groundstation.flight.phases import mission_plan
from groundstation.flightlog import FlightLogWriter
from groundstation.flightlog.integrity import verify_log
from groundstation.flightlog.reader import read_flight_log
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
HOVER = load_mission(ROOT / "missions" / "hover.toml")
LOCKSTEP = "mock://0?lockstep=1"


class Recording(CflibDriver):
    """The real driver, counting the crash-recovery requests it sends."""

    def __init__(self, uri: str) -> None:
        super().__init__(uri)
        self.recoveries = 0

    def recover_crash(self):
        self.recoveries += 1
        super().recover_crash()


class AfterConnect(Recording):
    """``hook(sim)`` changes the simulated Crazyflie once it booted."""

    def __init__(self, uri: str, hook) -> None:
        super().__init__(uri)
        self.hook = hook

    def connect(self, timeout_s, cancel=None):
        super().connect(timeout_s, cancel)
        self.hook(get_simulated_crazyflie(0))


def _fly(driver, mission=HOVER, **kw):
    horizon = window_rows(mission.controller.kind, mission.controller.options)

    def make_runner(buffers):
        return make_axis_set(
            mission.controller.kind, tuple(buffers), mission.controller.options, buffers
        )

    stream = io.BytesIO()
    log = FlightLogWriter.open(stream, metadata={"mission": mission.name})
    error = None
    result = None
    try:
        result = run_mission(
            mission=mission, driver=driver, horizon=horizon, make_runner=make_runner, log=log, **kw
        )
    except FlightError as exc:
        error = exc
    finally:
        log.close()
    assert verify_log(stream.getvalue()).ok
    return result, error, read_flight_log(stream.getvalue())


@pytest.mark.parametrize(
    ("fault", "bit", "fix"),
    [
        ("crashed=1", "crashed", "--recover-crash"),
        ("locked=1", "locked", "restart"),
        ("tumble_after_s=0", "tumbled", "upright"),
    ],
)
def test_a_vehicle_that_cannot_fly_is_refused_before_arming(fault, bit, fix):
    result, error, flight = _fly(Recording(f"{LOCKSTEP}&{fault}"))
    assert result is None and error is not None
    text = str(error)
    assert text.startswith("preflight failed") and bit in text and fix in text
    sim = get_simulated_crazyflie(0)
    # nothing commanded: no thrust ever, only close_link's zero setpoint may have arrived
    assert sim.setpoints_received <= 1
    assert sim.quad.controller.setpoint.thrust_pwm == 0.0
    assert not flight.steps
    assert "phase arm" not in [e.text for e in flight.events]


def test_recover_crash_makes_a_crashed_vehicle_fly():
    driver = Recording(f"{LOCKSTEP}&crashed=1")
    result, error, flight = _fly(driver, recover_crash=True)
    assert error is None, error
    assert driver.recoveries == 1
    assert result.completed and result.failsafe is None
    texts = [e.text for e in flight.events]
    assert any("crash-recovery request sent" in t for t in texts)


def test_recover_crash_on_a_healthy_vehicle_sends_nothing():
    driver = Recording(LOCKSTEP)
    result, error, _ = _fly(driver, recover_crash=True)
    assert error is None and result.completed and driver.recoveries == 0


def heavy(sim):
    # four times the mass: the motors cannot lift it (thrust-to-weight about 2)
    sim.quad.params = dataclasses.replace(sim.quad.params, mass=4 * sim.quad.params.mass)


@pytest.mark.parametrize("mode", ["thrust", "zdistance"])
def test_a_vehicle_that_cannot_climb_is_stopped_within_the_bound(mode):
    from groundstation.core.command import CommandMode

    mission = dataclasses.replace(HOVER, command_mode=CommandMode(mode))
    result, error, flight = _fly(AfterConnect(LOCKSTEP, heavy), mission=mission)
    assert result is not None and not result.completed
    fs = result.failsafe
    assert fs.reason is FailsafeReason.NO_CLIMB and fs.response is Response.MOTOR_STOP
    takeoff = [r for r in result.records if r.phase == "takeoff"]
    t_first = takeoff[0].t
    plan = mission_plan(mission, takeoff[0].position, 1)
    state = machine.FlightState(mode=machine.Mode.TAKEOFF, mission=mission, plan=plan)
    bound = machine.climb_bound_s(state)
    # stopped at the first tick past the bound, not later
    assert fs.t - t_first == pytest.approx(bound, abs=0.011)
    assert result.records[-1].t <= fs.t
    assert max(r.position[2] for r in result.records) < machine.CLIMB_FRACTION * 0.8
    sim = get_simulated_crazyflie(0)
    assert sim.quad.controller.setpoint.thrust_pwm == 0.0 or sim.quad.setpoint.kind.name in (
        "STOP",
        "NONE",
    )


# --- the same over UDP: sim-cf with the vehicle faults ----------------------------------------


def _fault_available(name: str) -> bool:
    from groundstation.drivers.mock.faults import parse_mock_uri

    try:
        parse_mock_uri(f"mock://0?{name}=1")
    except ValueError:
        return False
    return True


def _sim_cf(faults: str, *, realtime: bool = False):
    """A sim-cf server with ``faults``; ``realtime``: at SCHED_FIFO where permitted (root and
    chrt), so that a loaded machine does not starve the simulated vehicle's own process."""
    import shutil
    import socket
    import subprocess
    import sys

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exe = Path(sys.executable).with_name("groundstation")
    chrt = shutil.which("chrt") if realtime and os.geteuid() == 0 else None
    server = subprocess.Popen(
        [*([chrt, "-f", "30"] if chrt else []), str(exe), "sim-cf", "--port", str(port)]
        + ["--faults", faults],
        stderr=subprocess.PIPE,
        text=True,
    )
    assert "simulated Crazyflie on" in server.stderr.readline()
    return server, f"udp://127.0.0.1:{port}"


def _fly_cli(uri: str, tmp_path: Path, *options: str):
    import subprocess
    import sys

    text = (
        (ROOT / "missions" / "hover.toml")
        .read_text()
        .replace("duration_s = 10.0", "duration_s = 2.0")
    )
    mission = tmp_path / "hover.toml"
    mission.write_text(text)
    log = tmp_path / "flight.mcap"
    exe = Path(sys.executable).with_name("groundstation")
    proc = subprocess.run(
        [str(exe), "fly", str(mission), "--uri", uri, "--log", str(log), *options],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc, log


@pytest.mark.serial  # real time over UDP (tests/conftest.py)
@pytest.mark.parametrize(
    ("query", "fault", "fix"),
    [
        ("crashed=1", "crashed", "--recover-crash"),
        ("locked=1", "locked", "restart"),
        ("tumble_after_s=0", "tumbled", "upright"),
    ],
)
def test_sim_cf_refuses_a_vehicle_that_cannot_fly(tmp_path, query, fault, fix):
    if not _fault_available(query.split("=")[0]):
        pytest.skip(f"the simulated Crazyflie has no {fault} fault yet")
    server, uri = _sim_cf(query)
    try:
        proc, log = _fly_cli(uri, tmp_path)
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert fault in proc.stderr and fix in proc.stderr
    flight = read_flight_log(log)
    assert not flight.steps  # nothing was commanded, not even a take-off
    assert "phase takeoff" not in [e.text for e in flight.events]


@pytest.mark.serial  # real time over UDP (tests/conftest.py)
def test_sim_cf_recover_crash_flies(tmp_path):
    """The recovered vehicle takes off and flies its track over UDP.

    In real time on a shared machine the simulator's process can be starved long enough
    for a stale pose (docs/flight.md); that ending is told apart, not hidden: the flight
    must still have been recovered, climbed and reached its track. The whole flight to
    `completed` is checked deterministically on mock:// in lock-step above.
    """
    if not _fault_available("crashed"):
        pytest.skip("the simulated Crazyflie has no crashed fault yet")
    server, uri = _sim_cf("crashed=1")
    try:
        # real time over UDP: --realtime keeps this flight's deadlines on a busy machine
        proc, log = _fly_cli(uri, tmp_path, "--recover-crash", "--realtime")
    finally:
        server.terminate()
        server.wait(timeout=30)
    flight = read_flight_log(log)
    texts = [e.text for e in flight.events]
    assert any("crash-recovery request sent" in t for t in texts)
    assert "phase track" in texts, proc.stderr
    assert max(s.position[2] for s in flight.steps) > 0.6  # it flew (take-off height 0.8 m)
    failsafes = [t for t in texts if t.startswith("failsafe ")]
    if proc.returncode != 0:
        assert proc.returncode == 1 and failsafes[0].startswith("failsafe stale-pose"), proc.stderr


@pytest.mark.serial  # real time over UDP (tests/conftest.py)
def test_sim_cf_a_vehicle_that_cannot_climb_is_stopped_within_the_bound(tmp_path):
    """Over UDP in real time: twice the mass on half the thrust (thrust-to-weight about 0.5),
    the motors stopped at the climb bound."""
    server, uri = _sim_cf("mass_scale=2&thrust_scale=0.5", realtime=True)
    try:
        proc, log = _fly_cli(uri, tmp_path, "--realtime")
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    flight = read_flight_log(log)
    failsafes = [e for e in flight.events if e.text.startswith("failsafe ")]
    assert failsafes, proc.stderr
    first = failsafes[0]
    if os.geteuid() != 0 and first.text.startswith("failsafe stale-pose"):
        pytest.skip("the simulator's process was starved (no real-time priority without root)")
    assert first.text.startswith("failsafe no-climb") and "motor-stop" in first.text, first.text
    takeoff = [s for s in flight.steps if s.phase == "takeoff"]
    assert takeoff and "track" not in {s.phase for s in flight.steps}
    mission = load_mission(tmp_path / "hover.toml")
    plan = mission_plan(mission, takeoff[0].position, 1)
    state = machine.FlightState(mode=machine.Mode.TAKEOFF, mission=mission, plan=plan)
    bound = machine.climb_bound_s(state)
    # real time: the first tick past the bound, give or take a period or two of jitter; the
    # bound counts ticks from the first take-off tick, whose logged wall time carries the
    # same jitter (a late first tick makes the measured span up to a period short)
    assert bound - 0.01 <= first.t - takeoff[0].t <= bound + 0.05
    assert max(s.position[2] for s in flight.steps) < machine.CLIMB_FRACTION * 0.8
