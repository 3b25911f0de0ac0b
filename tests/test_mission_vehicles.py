"""Missions with several vehicles ([[vehicles]]): the schema, the values, the pairwise
separation check of the planned paths (docs/contracts.md#vehicles)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.core.errors import MissionError
from groundstation.flight.phases import Phase, swarm_plans
from groundstation.flight.separation import check_separation
from groundstation.mission import Mission
from groundstation.mission import parse_mission as _parse


def parse_mission(text: str) -> Mission:
    """The mission as ``missions validate`` and ``fly`` check it before anything connects."""
    m = _parse(text)
    check_separation(m)
    return m


BASE = """\
format_version = 1
name = "pair"
min_separation_m = 0.5
[trajectory]
kind = "lab"
duration_s = 20.0
[controller]
kind = "eic"
[geofence]
min = [-2.0, -2.0, -0.2]
max = [2.0, 2.0, 2.0]
"""

# A quarter of the lab lemniscate's x period (2π/0.6 s) apart: at least 1.3 m at all times.
GOOD = (
    BASE
    + """
[[vehicles]]
name = "cf0"
[[vehicles]]
name = "cf1"
time_shift_s = 2.6
[vehicles.controller]
kind = "ic"
"""
)


def _write(tmp_path, text: str):
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


def test_a_good_two_vehicle_mission_validates(tmp_path):
    result = CliRunner().invoke(app, ["missions", "validate", str(_write(tmp_path, GOOD))])
    assert result.exit_code == 0, result.output
    assert "2 vehicles" in result.output and "cf1 mock://1" in result.output


def test_vehicle_values_shift_move_and_default_uris():
    m = parse_mission(
        BASE
        + """
[[vehicles]]
name = "a"
[[vehicles]]
name = "b"
offset = [0.0, 0.0, 0.3]
time_shift_s = 2.6
ground = [-1.0, 1.0]
"""
    )
    a, b = m.vehicles
    assert (a.uri, b.uri) == ("mock://0?x=1.5&y=0", "mock://1?x=-1&y=1")
    assert b.ground.tolist() == [-1.0, 1.0, 0.0]
    t = np.array([0.0, 1.3, 7.0])
    shared = m.trajectory.trajectory
    np.testing.assert_allclose(
        b.mission.trajectory.trajectory.position(t),
        shared.position(t + 2.6) + [0.0, 0.0, 0.3],
        atol=1e-12,
    )
    np.testing.assert_allclose(b.mission.takeoff.start, shared.position(2.6) + [0, 0, 0.3])
    assert a.mission.controller == m.controller
    assert m.min_separation_m == 0.5


def test_tracks_begin_together():
    m = parse_mission(GOOD.replace("time_shift_s = 2.6", "time_shift_s = 2.6\nground = [0.0, 1.5]"))
    plans = swarm_plans(m, horizon=1)
    starts = {p.phase_start(Phase.TRACK) for p in plans}
    assert len(starts) == 1
    # vehicle 1 walks further from its ground point: its hold is the longer one
    np.testing.assert_allclose(plans[1].positions[0], [0.0, 1.5, 0.0])


def test_crossing_paths_exit_2_naming_the_vehicles_and_the_time(tmp_path):
    # half the x period apart: the lemniscates cross near the centre during the track
    bad = GOOD.replace("time_shift_s = 2.6", "time_shift_s = 5.2")
    with pytest.raises(MissionError) as exc:
        parse_mission(bad)
    msg = str(exc.value)
    assert "'cf0' and 'cf1'" in msg and "min_separation_m = 0.5" in msg and "in track" in msg
    t = float(msg.split("at t = ")[1].split(" s")[0])
    m = parse_mission(bad.replace("min_separation_m = 0.5", "min_separation_m = 0.01"))
    p0, p1 = swarm_plans(m, horizon=1)
    k = round(t / 0.01)
    d = np.linalg.norm(p0.positions[: k + 1] - p1.positions[: k + 1], axis=1)
    assert d[k] < 0.5 and np.all(d[:k] >= 0.5)  # the first time, not just any time
    result = CliRunner().invoke(app, ["missions", "validate", str(_write(tmp_path, bad))])
    assert result.exit_code == 2
    assert "'cf0' and 'cf1'" in result.output and f"t = {t:.2f} s" in result.output


def test_vehicles_on_one_spot_are_refused_at_take_off():
    two = BASE + '[[vehicles]]\nname = "a"\n[[vehicles]]\nname = "b"\n'
    with pytest.raises(MissionError, match=r"'a' and 'b'.*0\.000 m apart at t = 0\.00 s .*takeoff"):
        parse_mission(two)


def test_a_landed_vehicle_still_counts():
    # b hovers briefly over the origin and lands there; a passes over it 0.4 m high later
    text = (
        BASE
        + """
[[vehicles]]
name = "a"
[vehicles.trajectory]
kind = "sinusoid"
duration_s = 20.0
centre = [0.0, 0.0, 0.4]
amplitude = [1.2, 0.0, 0.0]
angular_rate = [0.15, 0.0, 0.0]
phase = [1.5707963, 0.0, 0.0]
[[vehicles]]
name = "b"
[vehicles.trajectory]
kind = "hover"
duration_s = 1.0
position = [0.0, 0.0, 1.0]
"""
    )
    with pytest.raises(MissionError, match=r"'a' and 'b'.* \(a in track, b in landed\)"):
        parse_mission(text)


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ('[[vehicles]]\nname = "a"\n[[vehicles]]\nname = "a"\n', "name a is used twice"),
        ('[[vehicles]]\nname = "a"\nuri = "mock://1"\n[[vehicles]]\nname = "b"\n', "uri mock://1"),
        ('[vehicle]\ncalibrate_thrust = false\n[[vehicles]]\nname = "a"\n', "'vehicle' and"),
        ('[[vehicles]]\nname = "a"\nuri = "x"\n', "'vehicles[0].uri' = 'x'"),
        ('[[vehicles]]\nname = "a"\n[[vehicles]]\nname = "b"\nfoo = 1\n', "'vehicles[1].foo'"),
        ('[[vehicles]]\nname = "a"\ntime_shift_s = "1"\n', "'vehicles[0].time_shift_s'"),
        (
            '[[vehicles]]\nname = "a"\n[vehicles.trajectory]\nkind = "hover"\nduration_s = 2.0\n',
            "'vehicles[0].trajectory.position': missing",
        ),
        ('[[vehicles]]\nname = "a"\noffset = [5.0, 0.0, 0.0]\n', "vehicle 'a': mission field"),
    ],
)
def test_bad_vehicles_exit_2_naming_the_field(tmp_path, extra, field):
    result = CliRunner().invoke(app, ["missions", "validate", str(_write(tmp_path, BASE + extra))])
    assert result.exit_code == 2
    assert field in result.output


def test_fly_wants_one_uri_per_vehicle_or_none(tmp_path):
    log = tmp_path / "f.mcap"
    result = CliRunner().invoke(
        app, ["fly", str(_write(tmp_path, GOOD)), "--uri", "mock://0", "--log", str(log)]
    )
    assert result.exit_code == 2
    assert "--uri given 1 times for the 2 vehicles" in result.output
    assert not log.exists()


def test_fly_checks_separation_before_connecting(tmp_path):
    bad = GOOD.replace("time_shift_s = 2.6", "time_shift_s = 5.2")
    result = CliRunner().invoke(app, ["fly", str(_write(tmp_path, bad))])
    assert result.exit_code == 2
    assert "'cf0' and 'cf1'" in result.output
