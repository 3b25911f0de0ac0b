"""The fault matrix: every mock:// fault and sensible combinations, in both command modes.

Each row of :data:`MATRIX` flies a short mission (hover 2 s) through ``groundstation fly``
on the lock-step simulated Crazyflie with that fault in the URI, and checks the outcome
(completes, lands, stops, refused, no connection), the exit code, the first failsafe and
that the log passes ``logs verify`` (or that no log was left when nothing connected). The
README's fault table is generated from :data:`MATRIX` (:func:`markdown_table`) and
:func:`test_readme_shows_the_matrix` keeps the two equal.

Times in the URIs are simulated seconds since the vehicle booted (= run time of the
flight): the short mission's track runs from 7.5 s to 9.5 s, so 8.0 s is mid-track.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.drivers.mock import get_simulated_crazyflie
from groundstation.drivers.mock.faults import parse_mock_uri
from groundstation.flightlog.integrity import verify_log
from groundstation.flightlog.reader import read_flight_log

ROOT = Path(__file__).resolve().parent.parent
MID_TRACK_S = 8.0


@dataclass(frozen=True)
class Case:
    """One row: a fault, what must happen, and why."""

    name: str
    query: str  # the mock:// query besides lockstep=1
    outcome: str  # completes | lands | stops | stops before the track | refused | no connection
    exit: int
    failsafe: str = ""  # the first failsafe's reason ("" none)
    options: tuple[str, ...] = ()  # extra fly options
    signals: tuple[float, ...] = ()  # simulated times of Ctrl-C / SIGTERM
    needs: tuple[str, ...] = ()  # mock fault parameters this row relies on
    says: str = ""  # words the first failsafe's text must hold


MATRIX: tuple[Case, ...] = (
    Case("none", "", "completes", 0),
    Case("loss 5 %", "loss=0.05", "completes", 0),
    Case("loss 20 %", "loss=0.2", "completes", 0),
    Case("latency 20 ms", "latency_ms=20", "completes", 0),
    Case("latency 50 ms", "latency_ms=50", "completes", 0),
    Case("loss 20 % + latency 50 ms", "loss=0.2&latency_ms=50", "completes", 0),
    Case(
        "dropout 0.3 s in track",
        f"dropout_after_s={MID_TRACK_S}&dropout_s=0.3",
        "lands",
        1,
        "stale-pose",
    ),
    Case(
        "dropout 3 s in track",
        f"dropout_after_s={MID_TRACK_S}&dropout_s=3",
        "lands",
        1,
        "stale-pose",
    ),
    Case(
        "dropout 0.3 s + loss 20 %",
        f"dropout_after_s={MID_TRACK_S}&dropout_s=0.3&loss=0.2",
        "lands",
        1,
        "stale-pose",
    ),
    Case(
        "poses ever older in track (log delay grows 0.5 s/s)",
        f"log_delay_after_s={MID_TRACK_S}&log_delay_growth=0.5",
        "lands",
        1,
        "stale-pose",
        needs=("log_delay_growth",),
        says="the pose is old, not missing",
    ),
    Case("low battery (3.5 V)", "vbat=3.5", "refused", 1, "preflight"),
    Case("silent", "silent=1", "no connection", 1),
    Case("crashed at start", "crashed=1", "refused", 1, "preflight", needs=("crashed",)),
    Case(
        "crashed at start, --recover-crash",
        "crashed=1",
        "completes",
        0,
        options=("--recover-crash",),
        needs=("crashed",),
    ),
    Case("locked at start", "locked=1", "refused", 1, "preflight", needs=("locked",)),
    Case(
        "tumbled at start",
        "tumble_after_s=0",
        "refused",
        1,
        "preflight",
        needs=("tumble_after_s",),
    ),
    Case(
        "too heavy to climb (thrust/weight 0.5)",
        "mass_scale=2&thrust_scale=0.5",
        "stops before the track",
        1,
        "no-climb",
        needs=("mass_scale", "thrust_scale"),
    ),
    Case(
        "locked mid-flight",
        f"lock_after_s={MID_TRACK_S}",
        "stops",
        1,
        "vehicle-state",
        needs=("lock_after_s",),
    ),
    Case(
        "tumbled mid-flight",
        f"tumble_after_s={MID_TRACK_S}",
        "stops",
        1,
        "vehicle-state",
        needs=("tumble_after_s",),
    ),
    Case(
        "link lost mid-flight",
        f"link_lost_after_s={MID_TRACK_S}",
        "stops",
        1,
        "lost-link",
        needs=("link_lost_after_s",),
    ),
    Case("a signal in track", "", "lands", 1, "interrupt", signals=(MID_TRACK_S,)),
    Case(
        "a second signal while landing",
        "",
        "stops",
        1,
        "interrupt",
        signals=(MID_TRACK_S, MID_TRACK_S + 0.5),
    ),
)
MODES = ("thrust", "zdistance")


def markdown_table() -> str:
    """:data:`MATRIX` as the README shows it."""
    rows = [
        "| fault | `mock://0?…` | `fly` options | outcome | exit | first failsafe |",
        "|---|---|---|---|---:|---|",
    ]
    for c in MATRIX:
        query = f"`{c.query}`" if c.query else "–"
        opts = " ".join(f"`{o}`" for o in c.options)
        if c.signals:
            opts = (opts + " " if opts else "") + ", ".join(f"signal at {t:g} s" for t in c.signals)
        rows.append(
            f"| {c.name} | {query} | {opts or '–'} | {c.outcome} | {c.exit} | {c.failsafe or '–'} |"
        )
    return "\n".join(rows)


def _short_mission(tmp_path: Path, mode: str) -> Path:
    text = (ROOT / "missions" / "hover.toml").read_text()
    for old, new in (
        ('name = "hover"', 'name = "fault-matrix"'),
        ("duration_s = 10.0", "duration_s = 2.0"),
        ("hold_s = 1.0", "hold_s = 0.5"),
        ("connect_timeout_s = 10.0", "connect_timeout_s = 1.0"),
        ('command_mode = "thrust"', f'command_mode = "{mode}"'),
    ):
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / f"fault-matrix-{mode}.toml"
    path.write_text(text)
    return path


def _available(case: Case) -> bool:
    try:
        parse_mock_uri("mock://0?" + "&".join(f"{n}=1" for n in case.needs))
    except ValueError:
        return False
    return True


def _signals(monkeypatch, times: tuple[float, ...]) -> None:
    """Raise the fly command's interrupt (as its SIGINT handler does) at simulated times."""
    if not times:
        return
    from groundstation.drivers.cflib_driver import CflibDriver
    from groundstation.flight import loop

    clocks = []  # the flight clock of this flight, once it connected
    connect = CflibDriver.connect

    def connect_and_keep(self, *args, **kwargs):
        connect(self, *args, **kwargs)
        clocks.append(self.clock)

    class Timed(loop.Interrupt):
        def __init__(self) -> None:
            super().__init__()
            self.pending = list(times)

        def is_set(self) -> bool:
            while clocks and self.pending and clocks[0].now() >= self.pending[0]:
                self.pending.pop(0)
                self.set("SIGTERM")
            return super().is_set()

    monkeypatch.setattr(CflibDriver, "connect", connect_and_keep)
    monkeypatch.setattr(loop, "Interrupt", Timed)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("case", MATRIX, ids=[c.name for c in MATRIX])
def test_fault(tmp_path, monkeypatch, case, mode):
    if not _available(case):
        pytest.skip(f"the simulated Crazyflie has no {', '.join(case.needs)} fault yet")
    _signals(monkeypatch, case.signals)
    mission = _short_mission(tmp_path, mode)
    log = tmp_path / "flight.mcap"
    uri = "mock://0?lockstep=1" + (f"&{case.query}" if case.query else "")
    result = CliRunner().invoke(
        app, ["fly", str(mission), "--uri", uri, "--log", str(log), *case.options]
    )
    out = result.stdout + result.stderr
    assert result.exit_code == case.exit, out
    assert "Traceback" not in out
    if case.outcome == "no connection":
        assert not log.exists() and "no log written" in out
        return
    report = verify_log(log)
    assert report.ok and report.complete, report.problems
    flight = read_flight_log(log)
    failsafes = [e.text for e in flight.events if e.text.startswith("failsafe ")]
    first = failsafes[0].split()[1].rstrip(":") if failsafes else ""
    if case.failsafe == "preflight":
        assert any(e.text.startswith("preflight failed") for e in flight.events)
    else:
        assert first == case.failsafe, failsafes
    if case.says:
        assert case.says in failsafes[0], failsafes
    sim = get_simulated_crazyflie(0)
    phases = [s.phase for s in flight.steps]
    if case.outcome == "refused":
        assert not flight.steps and sim.quad.controller.setpoint.thrust_pwm == 0.0
    elif case.outcome == "completes":
        assert "track" in phases and "failsafe" not in out
        assert sim.quad.state.position[2] < 0.1
    elif case.outcome == "lands":
        assert phases[-1] in ("land", "blind-land")
        assert sim.quad.state.position[2] < 0.1  # on the floor at the end
    elif case.outcome == "stops before the track":
        assert flight.steps and "motor-stop" in failsafes[-1]
        assert phases[0] == "takeoff" and "track" not in phases
    elif case.outcome == "stops":
        assert flight.steps and "motor-stop" in failsafes[-1]
        if len(case.signals) >= 2:  # the operator is told what the second signal did
            assert "the motors were stopped" in " ".join(out.split())
        assert phases[-1] not in ("takeoff",)  # it flew before it was stopped
    else:
        raise AssertionError(f"unknown outcome {case.outcome}")


def test_readme_shows_the_matrix():
    readme = (ROOT / "README.md").read_text()
    m = re.search(
        r"<!-- fault matrix: generated from tests/test_fault_matrix\.py -->\n(.*?)\n<!-- end -->",
        readme,
        re.S,
    )
    assert m, "README.md lacks the generated fault matrix block"
    assert m.group(1) == markdown_table(), (
        "README's fault matrix differs from tests/test_fault_matrix.py: paste markdown_table()"
    )
