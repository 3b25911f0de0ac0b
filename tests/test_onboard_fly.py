"""``groundstation fly --onboard``: the generated controller flies the track as the simulated
firmware's out-of-tree controller (issue 16, item 5).

Through the CLI on ``mock://…?lockstep=1``: the export's host build loaded into the
simulated firmware, the trajectory uploaded through cflib's trajectory-memory API, the
controller selected and started with cflib's parameter API, the flight watched through
the log. Compared with the ground-station eIC flight of the same mission (no latency),
and the inputs that exit 2 before anything connects.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.drivers.mock.link import get_simulated_crazyflie
from groundstation.flightlog.reader import read_flight_log

MISSION = Path("missions/lab_lemniscate_eic.toml")
runner = CliRunner()


def _fly(tmp_path: Path, name: str, uri: str, *extra: str, mission: Path = MISSION):
    metrics, log = tmp_path / f"{name}.json", tmp_path / f"{name}.mcap"
    res = runner.invoke(
        app, ["fly", str(mission), "--uri", uri, "--metrics", str(metrics), "--log", str(log),
              *extra],
    )  # fmt: skip
    return res, metrics, log


def test_fly_onboard_matches_the_ground_station_eic_flight(tmp_path) -> None:
    res, metrics, log = _fly(tmp_path, "onboard", "mock://11?lockstep=1", "--onboard")
    assert res.exit_code == 0, res.output
    onboard = json.loads(metrics.read_text())
    # The vehicle flew every sample of the track itself (the app counted them).
    assert get_simulated_crazyflie(11).out_of_tree.k >= 3000
    flight = read_flight_log(log)
    assert flight.complete and flight.metadata["onboard"]["steps"] == "3000"
    texts = [e.text for e in flight.events]
    assert any(t.startswith("onboard: the vehicle flies the track") for t in texts)
    assert any(t.startswith("onboard: gsic.run = 0 after") for t in texts)
    # The track's recorded inputs are the vehicle's: c arrives as FP16 in the app's log.
    c = np.array([[a.output.c for a in r.axes] for r in flight.steps if r.phase == "track"])
    assert len(c) == 3000 and np.all(np.float16(c) == c) and np.any(c > 0.0)
    assert runner.invoke(app, ["logs", "verify", str(log)]).exit_code == 0

    # The same law on the ground: the export has no motor-lag lead (docs/onboard.md).
    same_law = tmp_path / "gs.toml"
    same_law.write_text(
        MISSION.read_text().replace(
            "[trajectory]",
            '[vehicle]\ncompensate_motor_lag = false\nz_authority = "paper"\n\n[trajectory]',
            1,
        )
    )
    res, metrics, _ = _fly(tmp_path, "gs", "mock://12?lockstep=1", mission=same_law)
    assert res.exit_code == 0, res.output
    gs = json.loads(metrics.read_text())
    print(
        f"onboard ISE {onboard['ISE']:.4f} E {onboard['E']:.3f}; "
        f"ground station ISE {gs['ISE']:.4f} E {gs['E']:.3f}"
    )
    assert onboard["infeasible_steps"] == 0 and onboard["constraint_violations"] == 0
    assert abs(onboard["ISE"] / gs["ISE"] - 1.0) <= 0.02
    assert abs(onboard["E"] / gs["E"] - 1.0) <= 0.02


def test_a_stale_pose_during_the_onboard_track_hands_back_and_lands(tmp_path) -> None:
    # The pose stops for 0.5 s in the middle of the track: the ground station takes the
    # vehicle back (gsic.run = 0), lands blind, then closed loop once the pose is back.
    uri = "mock://13?lockstep=1&dropout_after_s=20&dropout_s=0.5"
    res, metrics, log = _fly(tmp_path, "stale", uri, "--onboard")
    assert res.exit_code == 1, res.output
    assert "failsafe stale-pose" in res.output
    flight = read_flight_log(log)
    assert flight.complete
    texts = [e.text for e in flight.events]
    released = next(i for i, t in enumerate(texts) if t.startswith("onboard: gsic.run = 0"))
    assert "stale-pose" in texts[released - 1]
    assert not get_simulated_crazyflie(13).out_of_tree.tracking
    assert flight.steps[-1].position[2] < 0.1  # on the floor


@pytest.mark.parametrize(
    ("change", "uri", "reason"),
    [
        (('kind = "eic"', 'kind = "mpc"'), "mock://14", "'mpc' cannot run onboard"),
        (("duration_s = 30.0", "duration_s = 120.0"), "mock://14",
         "does not fit the firmware's trajectory memory"),
        (None, "udp://127.0.0.1:19850", "cannot load the generated controller"),
    ],
)  # fmt: skip
def test_bad_onboard_flights_exit_2_before_connecting(tmp_path, change, uri, reason) -> None:
    mission = MISSION
    if change is not None:
        mission = tmp_path / "m.toml"
        mission.write_text(MISSION.read_text().replace(*change))
    log = tmp_path / "x.mcap"
    res = runner.invoke(app, ["fly", str(mission), "--uri", uri, "--onboard", "--log", str(log)])
    assert res.exit_code == 2, res.output
    assert reason in res.output and "Traceback" not in res.output
    assert not log.exists()  # nothing connected, no log


def test_a_firmware_without_the_app_is_refused_with_the_fix() -> None:
    from groundstation.core.errors import UserInputError
    from groundstation.drivers.onboard_app import OnboardApp

    class Toc:
        def __init__(self, names: set[str]) -> None:
            self.names = names

        def get_element_by_complete_name(self, name: str):
            return name if name in self.names else None

    class Cf:  # a stock firmware: its own parameters and logs, no gsic group
        param = type("P", (), {"toc": Toc({"stabilizer.controller"})})()
        log = type("L", (), {"toc": Toc({"stateEstimate.x"})})()

    class Driver:
        uri = "radio://0/80/2M/E7E7E7E7E7"
        crazyflie = Cf()

    with pytest.raises(UserInputError) as err:
        OnboardApp(Driver()).check()  # type: ignore[arg-type]
    text = str(err.value)
    assert "gsic.run" in text and "gsic.k" in text
    assert "groundstation onboard export" in text and "flash" in text


class _App:
    """The app as OnboardTrack sees it: the last logged step, and gsic.run writes."""

    def __init__(self) -> None:
        self.sample = None
        self.writes: list[int] = []
        self.seq = 0

    def log(self, t: float, k: int) -> None:
        from groundstation.drivers.onboard_app import OnboardSample

        self.seq += 1
        self.sample = OnboardSample(t, k, (1.0, 2.0, 3.0), (0.5, 0.0, 0.25), 0b100, self.seq)

    def latest(self):
        return self.sample

    def start(self, *, confirm: bool = False) -> None:
        self.writes.append(1)

    def stop(self) -> None:
        self.writes.append(0)


def test_the_track_delegate_waits_for_the_vehicle_follows_it_and_lets_go() -> None:
    from groundstation.control.controller import ControlStatus
    from groundstation.flight.machine import Action, ActionKind, FlightState, Mode
    from groundstation.flight.onboard import OnboardError, OnboardTrack
    from groundstation.flight.phases import Phase, build_plan

    def seg(phase, n):
        return (phase, np.zeros((n, 3)), np.zeros((n, 3)))

    plan = build_plan([seg(Phase.GOTO, 10), seg(Phase.TRACK, 20), seg(Phase.LAND, 5)], 3)
    clock = type("C", (), {"t": 0.0, "now": lambda self: self.t})()
    app = _App()
    app.log(0.0, 3000)  # k left from an earlier track: not a start
    track = OnboardTrack(type("R", (), {"axes": ()})(), app, clock, stall_s=0.25)
    events: list[str] = []
    track.bind(lambda level, text: events.append(text))

    def fly(mode, k, new_plan=False, p=plan):
        return Action(ActionKind.FLY, mode, plan=p, k=k, new_plan=new_plan)

    def state(mode, k):
        return FlightState(mode=mode, mission=None, plan=plan, k=k)  # type: ignore[arg-type]

    assert track.outputs(fly(Mode.TRANSIT, 8)) is None and app.writes == []
    assert track.outputs(fly(Mode.TRANSIT, 9)) is None and app.writes == [1]  # last hold sample
    clock.t = 0.01
    assert track.ticks(state(Mode.TRANSIT, 9), 1) == 0  # holds until the vehicle flies
    app.log(0.02, 3000)
    assert track.ticks(state(Mode.TRANSIT, 9), 1) == 0  # a new packet, the same old k
    app.log(0.03, 2)  # the vehicle flew samples 0 and 1
    assert track.ticks(state(Mode.TRANSIT, 9), 1) == 2  # to track sample 1 (plan sample 11)
    assert track.ticks(state(Mode.TRACK, 11), 1) == 1  # then the clock paces the machine
    out = track.outputs(fly(Mode.TRACK, 11))
    assert [o.u for o in out] == [1.0, 2.0, 3.0] and [o.c for o in out] == [0.5, 0.0, 0.25]
    assert [o.status for o in out][2] is ControlStatus.FALLBACK
    clock.t = 0.2
    track.outputs(fly(Mode.TRACK, 12))  # no new step for 0.17 s: still within 0.25 s
    clock.t = 0.3
    with pytest.raises(OnboardError, match="no new step"):
        track.outputs(fly(Mode.TRACK, 13))
    assert app.writes == [1, 0]  # let go before the controller failure lands it
    landing = build_plan([seg(Phase.LAND, 5)], 1)
    assert track.outputs(fly(Mode.LAND, 0, new_plan=True, p=landing)) is None
    assert track.outputs(fly(Mode.TRANSIT, 9)) is None and app.writes == [1, 0]  # once only
    assert any("flies the track, sample 1" in e for e in events)


def test_the_track_delegate_lets_go_when_the_vehicle_never_starts() -> None:
    from groundstation.flight.machine import Action, ActionKind, Mode
    from groundstation.flight.onboard import OnboardError, OnboardTrack
    from groundstation.flight.phases import Phase, build_plan

    plan = build_plan(
        [(Phase.GOTO, np.zeros((10, 3)), np.zeros((10, 3))),
         (Phase.TRACK, np.zeros((20, 3)), np.zeros((20, 3)))], 3,
    )  # fmt: skip
    clock = type("C", (), {"t": 0.0, "now": lambda self: self.t})()
    app = _App()
    track = OnboardTrack(type("R", (), {"axes": ()})(), app, clock, stall_s=0.25)
    track.outputs(Action(ActionKind.FLY, Mode.TRANSIT, plan=plan, k=9))
    clock.t = 1.01
    with pytest.raises(OnboardError, match="did not start"):
        track.outputs(Action(ActionKind.FLY, Mode.TRANSIT, plan=plan, k=9))
    assert app.writes == [1, 0]
