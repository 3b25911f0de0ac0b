"""A 10 % weak vehicle (``mock://0?thrust_scale=0.9``) on the lab eIC mission, thrust mode,
lock-step, a 3 s track (the initial 0.36 m descent to the track's start and its braking,
where the floor was hit): the z design follows the vehicle's thrust
(docs/control.md#vehicle-input-bounds)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.control.authority import z_input_bounds
from groundstation.core.constants import GRAVITY
from groundstation.core.thrust_map import ThrustCommandMap
from groundstation.flightlog.reader import read_flight_log
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
WEAK = "mock://0?lockstep=1&thrust_scale=0.9"


def _fly(tmp: Path, *, calibrate: bool):
    text = (ROOT / "missions" / "lab_lemniscate_eic.toml").read_text()
    text = text.replace("duration_s = 30.0", "duration_s = 3.0")
    text = text.replace(
        "[trajectory]",
        f"[vehicle]\ncalibrate_thrust = {str(calibrate).lower()}\n\n[trajectory]",
        1,
    )
    mission = tmp / "weak.toml"
    mission.write_text(text)
    log = tmp / "weak.mcap"
    result = CliRunner().invoke(app, ["fly", str(mission), "--uri", WEAK, "--log", str(log)])
    return result, read_flight_log(log), load_mission(mission)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    return _fly(tmp_path_factory.mktemp("cal"), calibrate=True)


def test_without_calibration_the_weak_vehicle_completes(tmp_path):
    """With the paper's ±5 m/s² the motor-lag lead dived into the floor (on-floor failsafe);
    on the vehicle's box, with the lead kept above the design's least thrust, it completes."""
    result, flight, mission = _fly(tmp_path, calibrate=False)
    assert result.exit_code == 0, result.output
    assert "completed" in result.stdout
    assert not any(e.text.startswith("failsafe") for e in flight.events)
    assert not any("z design for the calibrated thrust" in e.text for e in flight.events)
    track = [s for s in flight.steps if s.phase == "track"]
    assert min(s.position[2] for s in track) > 0.02  # never down on the floor
    lo, hi = mission.controller.options.z_input_bounds
    assert all(lo - 1e-12 <= s.axes[2].output.u <= hi + 1e-12 for s in track)


def test_the_calibration_selects_the_z_design_the_weak_vehicle_can_realise(calibrated):
    result, flight, mission = calibrated
    assert result.exit_code == 0, result.output
    texts = [e.text for e in flight.events]
    cal = next(t for t in texts if t.startswith("thrust calibration:"))
    scale = float(re.search(r"map scaled by ([0-9.]+)", cal).group(1))
    assert scale == pytest.approx(0.9, abs=0.01)
    sel = next(t for t in texts if t.startswith("z design for the calibrated thrust"))
    lo, hi = (float(v) for v in re.search(r"input box \[([-0-9.]+), ([-0-9.]+)\]", sel).groups())
    # what the 10 % weak vehicle gives: the ceiling through the calibrated map, 32 g
    ceiling = ThrustCommandMap(mission.vehicle.thrust_map).with_scale(scale).ceiling_n
    f_max = min(mission.limits.max_thrust_n, ceiling)
    _, up = z_input_bounds(f_max, mission.limits.mass_kg)
    assert hi <= up and up - hi < 0.25 + 1e-9 and lo == -hi  # the designs' symmetric default
    assert hi < mission.controller.options.z_input_bounds[1]  # narrower than uncalibrated
    # from the first track tick the z design's output and the commanded thrust keep to it
    track = [s for s in flight.steps if s.phase == "track"]
    assert all(lo - 1e-9 <= s.axes[2].output.u <= hi + 1e-9 for s in track)
    m = mission.limits.mass_kg
    thrust = [s.command.thrust for s in track]
    # (the event's scale has three decimals: the limit flown is within half a unit of it)
    assert max(thrust) <= f_max * (scale + 0.0005) / scale + 1e-9
    assert min(thrust) >= m * (GRAVITY + lo) - 1e-9  # the lead stays above the least
    assert min(s.position[2] for s in track) > 0.02
