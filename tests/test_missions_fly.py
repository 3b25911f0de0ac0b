"""Every shipped mission flies on the simulated Crazyflie through the real cflib stack.

Lock-step (``mock://0?lockstep=1``): simulated time follows the ground
station's clock, so each flight is deterministic and runs faster than real
time. The log of every flight must verify and hold every tick of every phase.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner, Result

from groundstation.cli import app
from groundstation.drivers.mock import get_simulated_crazyflie
from groundstation.flightlog.integrity import verify_log
from groundstation.flightlog.reader import read_flight_log
from groundstation.metrics import METRICS_JSON_KEYS
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
# The single-vehicle missions (the [[vehicles]] ones fly in tests/test_swarm_flight.py).
MISSIONS = sorted(
    p for p in (ROOT / "missions").glob("*.toml") if "[[vehicles]]" not in p.read_text()
)
LOCKSTEP = "mock://0?lockstep=1"


@dataclass(frozen=True)
class Flown:
    """One lock-step ``fly`` of a mission: the CLI's result, its log and metrics files, and
    the simulated Crazyflie it flew (looked up right after the flight)."""

    result: Result
    log: Path
    metrics: Path
    sim: Any


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Callable[[Path], Flown]:
    """``flown(path)``: each mission flown once per module (lock-step flights are
    deterministic), so the tests that look at the same flight share it."""
    cache: dict[Path, Flown] = {}

    def fly(path: Path) -> Flown:
        if path not in cache:
            out = tmp_path_factory.mktemp(path.stem)
            log, metrics = out / "flight.mcap", out / "m.json"
            result = CliRunner().invoke(
                app,
                ["fly", str(path), "--uri", LOCKSTEP, "--log", str(log), "--metrics", str(metrics)],
            )
            cache[path] = Flown(result, log, metrics, get_simulated_crazyflie(0))
        return cache[path]

    return fly


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.stem)
def test_shipped_mission_flies(path, flown):
    f = flown(path)
    result, log, metrics = f.result, f.log, f.metrics
    assert result.exit_code == 0, result.output
    assert "completed" in result.stdout and "N_s =" in result.stdout

    mission = load_mission(path)
    doc = json.loads(metrics.read_text())
    assert set(METRICS_JSON_KEYS) <= set(doc)
    assert doc["controller"] == mission.controller.kind.value
    # One control action per 10 ms tick over the track phase, none lost to overruns.
    expected = round(mission.trajectory.duration_s / 0.01)
    assert doc["steps"] == expected
    assert doc["control_actions"] == expected
    assert doc["overruns"] == 0
    if mission.trajectory.duration_s == 30.0:
        assert doc["control_actions"] >= 2950
    assert doc["infeasible_steps"] == 0 and doc["constraint_violations"] == 0
    run = doc["run"]  # which flight: mission, vehicle, log, outcome, versions
    assert (run["mission"], run["uri"], run["log"]) == (mission.name, LOCKSTEP, str(log))
    assert run["completed"] is True and run["failsafe"] is None
    assert {"groundstation", "cflib", "python"} <= set(run["versions"])

    report = verify_log(log)
    assert report.ok and report.complete, report.problems
    flight = read_flight_log(log)
    phases = [s.phase for s in flight.steps]
    for phase in ("takeoff", "goto", "track", "land"):
        assert phase in phases
    assert phases.count("track") == expected
    assert flight.mission_text == path.read_text()
    # The controller design that flew, per controlled axis: for LQR/IC/eIC the key of the
    # AxisDesign the control core built (here loaded from its cache).
    axes = ("x", "y", "z") if mission.command_mode.value == "thrust" else ("x", "y")
    run = flight.run
    assert len(run["design_hash"]) == 64
    assert sorted(k for k in run if k.startswith("design_hash_")) == [
        f"design_hash_{a}" for a in axes
    ]
    if mission.controller.kind.value in ("lqr", "ic", "eic"):
        from groundstation.control.design import design_axis

        for a in axes:
            assert run[f"design_hash_{a}"] == design_axis(a, mission.controller.options).key
    info = CliRunner().invoke(app, ["logs", "info", str(log)])
    assert info.exit_code == 0, info.output
    assert f"design_hash={run['design_hash']}" in info.stdout
    assert any("motors stopped" in e.text for e in flight.events)
    if mission.command_mode.value == "thrust":  # the map against the vehicle's motor reports
        check = [e.text for e in flight.events if e.text.startswith("thrust map check:")]
        assert len(check) == 1 and "the firmware reads the commands as the map does" in check[0]

    # The vehicle ended on the floor with its motors off, near the trajectory's end.
    sim = f.sim
    quad = sim.quad
    assert quad._p[2] < 0.1
    sp = quad.controller.setpoint
    assert sp.kind.value == "stop" or (sp.kind.value == "rpyt" and sp.thrust_pwm == 0.0)
    assert not sim.supervisor.armed
    end = mission.trajectory.sample(mission.trajectory.times()[-1:])[0][0]
    assert np.linalg.norm(np.asarray(quad._p[:2]) - end[:2]) < 0.15


def test_tracking_error_is_small_on_the_lab_lemniscate(flown):
    """eIC in thrust mode: once the initial 0.75 m convergence is over (t >= 3 s into the
    track), the RMS position error stays below 5 cm."""
    f = flown(ROOT / "missions" / "lab_lemniscate_eic.toml")
    assert f.result.exit_code == 0, f.result.output
    track = [s for s in read_flight_log(f.log).steps if s.phase == "track"]
    t0 = track[0].t
    err = np.array([s.position - s.reference_position for s in track if s.t - t0 >= 3.0])
    assert len(err) > 2500
    rms = float(np.sqrt((err**2).sum(axis=1).mean()))
    assert rms < 0.05
    # ... and the convergence itself is flown inside the track phase: it starts 0.75 m off.
    assert np.linalg.norm(track[0].position - track[0].reference_position) > 0.5


def test_parallel_axis_pool_flies_the_same_mission(tmp_path, flown):
    """--parallel: the three axis controllers in worker processes give the same flight."""
    path = ROOT / "missions" / "hover.toml"
    f = flown(path)  # the serial flight
    assert f.result.exit_code == 0, f.result.output
    serial = json.loads(f.metrics.read_text())
    metrics = tmp_path / "m.json"
    result = CliRunner().invoke(
        app,
        [
            "fly",
            str(path),
            "--uri",
            LOCKSTEP,
            "--log",
            str(tmp_path / "parallel.mcap"),
            "--metrics",
            str(metrics),
            "--parallel",
        ],
    )
    assert result.exit_code == 0, result.output
    parallel = json.loads(metrics.read_text())
    assert parallel["control_actions"] == serial["control_actions"] == 1000
    assert parallel["overruns"] == 0
    # Lock-step and seeded: the same controllers on the same states give the same inputs.
    assert parallel["ISE"] == pytest.approx(serial["ISE"], rel=1e-9)
    assert parallel["E"] == pytest.approx(serial["E"], rel=1e-9)


@pytest.mark.slow
def test_main_mission_in_real_time(tmp_path):
    """The README's main job on the default (real-time) simulated Crazyflie: about 45 s.

    Deselected by default (wall-clock bound); the counts depend on the machine's load,
    so only the contract is checked: exit 0, at least 2 950 control actions in 30 s.
    """
    metrics = tmp_path / "m.json"
    result = CliRunner().invoke(
        app,
        [
            "fly",
            str(ROOT / "missions" / "lab_lemniscate_eic.toml"),
            "--log",
            str(tmp_path / "rt.mcap"),
            "--metrics",
            str(metrics),
        ],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(metrics.read_text())
    print(result.stdout)
    assert doc["control_actions"] >= 2950
