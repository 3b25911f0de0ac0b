"""Failure cases of ``groundstation fly``: each ends with the right exit code and a valid log.

All flights use the simulated Crazyflie through the real cflib stack,
lock-step where timing matters (deterministic, faster than real time).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.commands import status as status_module
from groundstation.drivers.mock import get_simulated_crazyflie
from groundstation.flightlog.integrity import verify_log
from groundstation.flightlog.reader import read_flight_log

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

ROOT = Path(__file__).resolve().parent.parent
HOVER = ROOT / "missions" / "hover.toml"
LAB = ROOT / "missions" / "lab_lemniscate_eic.toml"


def _mission(tmp_path: Path, base: Path, extra: str = "", replace: tuple[str, str] | None = None):
    text = base.read_text()
    if replace is not None:
        assert replace[0] in text
        text = text.replace(*replace)
    path = tmp_path / base.name
    path.write_text(text + extra)
    return path


def _fly(args: list[str]):
    return CliRunner().invoke(app, ["fly", *args])


def _valid_closed_log(path: Path):
    report = verify_log(path)
    assert report.ok and report.complete, report.problems
    return read_flight_log(path)


def test_silent_device_times_out(tmp_path):
    mission = _mission(
        tmp_path, HOVER, replace=("connect_timeout_s = 10.0", "connect_timeout_s = 1.0")
    )
    log = tmp_path / "silent.mcap"
    started = time.monotonic()
    result = _fly([str(mission), "--uri", "mock://0?silent=1", "--log", str(log)])
    elapsed = time.monotonic() - started
    print(f"silent device: exit {result.exit_code} after {elapsed:.2f} s (timeout 1.0 s)")
    assert result.exit_code == 1
    assert "no answer from mock://0?silent=1 within 1 s" in result.stderr
    assert "Traceback" not in result.output
    # nothing connected, nothing flew: no log is left behind, and the message says so
    assert "no log written" in result.stderr
    assert not log.exists() and list(tmp_path.glob("*.mcap")) == []


def test_trajectory_outside_the_geofence_is_refused_before_flying(tmp_path):
    mission = _mission(tmp_path, LAB, replace=("max = [2.0, 1.5, 1.8]", "max = [1.2, 1.5, 1.8]"))
    log = tmp_path / "never.mcap"
    result = _fly([str(mission), "--uri", "mock://0?lockstep=1", "--log", str(log)])
    assert result.exit_code == 2
    assert "mission field 'trajectory'" in result.stderr and "geofence" in result.stderr
    assert not log.exists()  # nothing connected, nothing flew, no log to close
    result = CliRunner().invoke(app, ["missions", "validate", str(mission)])
    assert result.exit_code == 2


@pytest.mark.parametrize(
    "replace, field",
    [
        (('kind = "eic"', 'kind = "lqg"'), "controller.kind"),
        (("height_m = 0.5", 'height_m = "high"'), "takeoff.height_m"),
        (("[limits]", "[limits]\nmax_speed = 2.0"), "limits.max_speed"),
    ],
)
def test_malformed_mission_file_names_the_field(tmp_path, replace, field):
    mission = _mission(tmp_path, LAB, replace=replace)
    for args in (
        ["fly", str(mission), "--uri", "mock://0?lockstep=1"],
        ["missions", "validate", str(mission)],
    ):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2
        assert field in result.stderr
        assert "Traceback" not in result.output


def test_bad_mock_uri_is_a_user_error(tmp_path):
    result = _fly([str(HOVER), "--uri", "mock://0?loss=2", "--log", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2
    assert "loss" in result.stderr


def test_geofence_breach_in_flight_lands(tmp_path, monkeypatch):
    """A 5 m/s gust towards +y mid-hover: stopping takes ≥ v²/(2 g tan 30°) ≈ 2.2 m > 1 m."""
    original = status_module.LiveStatus.update
    kicked = {}

    def update(self, snap):
        original(self, snap)
        if snap.phase == "track" and "t" not in kicked:
            kicked.setdefault("t0", snap.t)
            if snap.t - kicked["t0"] >= 2.0:
                kicked["t"] = snap.t
                get_simulated_crazyflie(0).quad._v[1] = 5.0  # the fault: a gust

    monkeypatch.setattr(status_module.LiveStatus, "update", update)
    log = tmp_path / "breach.mcap"
    result = _fly([str(HOVER), "--uri", "mock://0?lockstep=1", "--log", str(log)])
    assert "t" in kicked
    assert result.exit_code == 1
    assert "failsafe geofence" in result.stderr
    flight = _valid_closed_log(log)
    assert any("failsafe geofence" in e.text for e in flight.events)
    phases = [s.phase for s in flight.steps]
    assert phases[-1] == "land" and "track" in phases
    # It left the fence, came back inside and landed there.
    lo, hi = flight.geofence()
    ys = np.array([s.position[1] for s in flight.steps])
    assert ys.max() > hi[1]
    quad = get_simulated_crazyflie(0).quad
    assert quad._p[2] < 0.1
    assert lo[1] <= quad._p[1] <= hi[1]


def test_pose_dropout_beyond_the_limit_lands_blind(tmp_path):
    uri = "mock://0?lockstep=1&dropout_after_s=9&dropout_s=30"
    log = tmp_path / "dropout.mcap"
    result = _fly([str(HOVER), "--uri", uri, "--log", str(log)])
    assert result.exit_code == 1
    assert "failsafe stale-pose" in result.stderr
    flight = _valid_closed_log(log)
    assert any("failsafe stale-pose" in e.text for e in flight.events)
    assert flight.steps[-1].phase == "blind-land"
    quad = get_simulated_crazyflie(0).quad
    assert quad._p[2] < 0.05 and not quad.crashed


@pytest.mark.parametrize("base", [HOVER, ROOT / "missions" / "lab_lemniscate_eic_zdistance.toml"])
def test_pose_back_during_the_blind_landing_lands_closed_loop(tmp_path, base):
    """A 0.6 s dropout: blind after 0.25 s, the pose returns 0.35 s later mid-air; the rest
    of the landing is flown closed loop again (safety LQR on the pose), logged as an event."""
    uri = "mock://0?lockstep=1&dropout_after_s=9&dropout_s=0.6"
    log = tmp_path / "back.mcap"
    result = _fly([str(base), "--uri", uri, "--log", str(log)])
    assert result.exit_code == 1
    assert "failsafe stale-pose" in result.stderr
    flight = _valid_closed_log(log)
    assert any("pose back after" in e.text for e in flight.events)
    phases = [s.phase for s in flight.steps]
    first_blind = phases.index("blind-land")
    after = flight.steps[first_blind:]
    resumed = next(i for i, s in enumerate(after) if s.phase == "land")
    assert all(s.phase == "blind-land" for s in after[:resumed])
    # blind for the rest of the dropout only: 0.6 - 0.25 s, plus the samples that resume it
    assert 0.3 < after[resumed].t - after[0].t < 0.45
    # from then on closed loop: every tick has controller outputs computed from the pose,
    # the last one stops the motors
    tail = after[resumed:]
    assert all(s.phase == "land" for s in tail) and tail[-1].command is None
    assert all(s.axes and np.isfinite(s.axes[0].state).all() for s in tail[:-1])
    quad = get_simulated_crazyflie(0).quad
    assert quad._p[2] < 0.1 and not quad.crashed
    # landed under the point where the pose came back (closed loop holds x, y)
    back = after[resumed].position
    assert np.linalg.norm(np.asarray(quad._p[:2]) - back[:2]) < 0.1


def test_short_pose_dropout_within_the_limit_is_ridden_out(tmp_path):
    """A 0.1 s gap is below failsafe.stale_pose_s = 0.25 s: the flight completes."""
    uri = "mock://0?lockstep=1&dropout_after_s=9&dropout_s=0.1"
    result = _fly([str(HOVER), "--uri", uri, "--log", str(tmp_path / "ok.mcap")])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize(
    "signum, source", [(signal.SIGINT, "Ctrl-C"), (signal.SIGTERM, "SIGTERM")], ids=["INT", "TERM"]
)
def test_signal_mid_track_lands(tmp_path, signum, source):
    """SIGINT and SIGTERM alike: a controlled landing, the event, a closed log, exit 1."""
    log = tmp_path / "signal.mcap"
    exe = Path(sys.executable).parent / "groundstation"
    proc = subprocess.Popen(
        [str(exe), "fly", str(LAB), "--uri", "mock://0?lockstep=1", "--log", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "COLUMNS": "120"},
    )
    seen = []
    try:
        for line in proc.stderr:
            seen.append(line)
            if "phase track" in line:
                proc.send_signal(signum)
                break
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = "".join(seen) + err
    assert proc.returncode == 1, err
    assert "failsafe interrupt" in err and f"interrupted ({source})" in err
    assert "Traceback" not in err
    assert "interrupt" in out  # the summary table says how it ended
    flight = _valid_closed_log(log)
    phases = [s.phase for s in flight.steps]
    assert "track" in phases and phases[-1] == "land"
    assert phases.count("track") < 3000
    assert any("failsafe interrupt" in e.text for e in flight.events)


@pytest.mark.parametrize("signum, source", [(signal.SIGTERM, "SIGTERM")], ids=["TERM"])
def test_signal_while_connecting_to_a_silent_device_ends_the_wait(tmp_path, signum, source):
    """The connect wait (timeout 60 s) ends on the signal, not on the timeout; log closed."""
    mission = _mission(
        tmp_path, HOVER, replace=("connect_timeout_s = 10.0", "connect_timeout_s = 60.0")
    )
    log = tmp_path / "connect.mcap"
    exe = Path(sys.executable).parent / "groundstation"
    proc = subprocess.Popen(
        [str(exe), "fly", str(mission), "--uri", "mock://0?silent=1", "--log", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    seen = []
    try:
        for line in proc.stderr:
            seen.append(line)
            if "phase connect" in line:
                time.sleep(0.3)  # well inside the connect wait
                sent = time.monotonic()
                proc.send_signal(signum)
                break
        out, err = proc.communicate(timeout=120)
        print(f"exit {proc.returncode} {time.monotonic() - sent:.2f} s after the signal")
    finally:
        if proc.poll() is None:
            proc.kill()
    err = "".join(seen) + err
    assert proc.returncode == 1, err
    assert f"interrupted ({source}) while connecting" in err
    assert "no answer" not in err  # it did not sit out the timeout
    assert "Traceback" not in err
    assert "no log written" in err and not log.exists()


def test_unknown_uri_scheme_is_a_user_error(tmp_path):
    result = _fly([str(HOVER), "--uri", "serial://ttyUSB0", "--log", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2
    assert "unknown scheme 'serial'" in result.stderr


def test_no_crazyradio_is_a_clear_runtime_error(tmp_path):
    """No dongle on this machine: cflib's radio driver fails at once; one line, exit 1."""
    log = tmp_path / "radio.mcap"
    result = _fly([str(HOVER), "--uri", "radio://0/80/2M/E7E7E7E7E7", "--log", str(log)])
    assert result.exit_code == 1
    assert "could not connect to radio://0/80/2M/E7E7E7E7E7" in result.stderr
    assert "Traceback" not in result.output
    assert "no log written" in result.stderr and not log.exists()
