"""Several vehicles in one mission, flown lock-step on the simulated Crazyflies (mock://i).

The shipped [[vehicles]] missions fly with a short track phase (the CI budget); the rest
are two vehicles hovering side by side: a separation breach lands both, one vehicle's
failsafe lands only that one, and the serial and pooled controllers give the same log.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from swarm_missions import PAIR, fly_text
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.core.errors import UserInputError
from groundstation.drivers.mock import get_simulated_crazyflie
from groundstation.flightlog.integrity import verify_log
from groundstation.flightlog.reader import read_flight_log
from groundstation.mission import load_mission, parse_mission

ROOT = Path(__file__).resolve().parent.parent


def _lockstep_uris(text: str, extra: dict[str, str] | None = None) -> list[str]:
    """Each vehicle's own mock:// URI (booted at its ground point), lock-step, plus faults."""
    m = parse_mission(text)
    out = []
    for v in m.vehicles:
        u = v.uri + ("&" if "?" in v.uri else "?") + "lockstep=1"
        if extra and v.name in extra:
            u += "&" + extra[v.name]
        out.append(u)
    return out


def _fly(tmp_path: Path, text: str, *options: str, uris: list[str] | None = None, tag="f"):
    """Lock-step, each vehicle booted at its ground point unless ``uris`` say otherwise."""
    return fly_text(
        tmp_path, text, *options, uris=uris if uris is not None else _lockstep_uris(text), tag=tag
    )


def _content(step) -> np.ndarray:
    """Everything of a logged step but its timing (compute and solve times)."""
    c = step.command
    cmd = [] if c is None else [c.roll, c.pitch, c.yaw_rate, c.thrust, c.z]
    return np.array(
        [
            step.t,
            *step.position,
            *step.velocity,
            *step.quaternion,
            *step.reference_position,
            *step.reference_velocity,
            *cmd,
            *[a.output.u for a in step.axes],
            *[a.output.c for a in step.axes],
            *[x for a in step.axes for x in a.state],
        ]
    )


def test_two_vehicles_give_the_same_log_serial_and_pooled(tmp_path):
    results = []
    for executor in ("--serial", "--pool"):
        result, log, doc = _fly(tmp_path, PAIR, executor, tag=executor[2:])
        assert result.exit_code == 0, result.output
        assert doc["mission"]["executor"] == executor[2:]
        assert doc["mission"]["completed"] is True
        results.append((log, doc))
    (log_s, doc_s), (log_p, doc_p) = results
    assert doc_p["mission"]["workers"] >= 1
    for name in ("a", "b"):
        s = read_flight_log(log_s, vehicle=name).steps
        p = read_flight_log(log_p, vehicle=name).steps
        assert len(s) == len(p) > 300
        assert [x.phase for x in s] == [x.phase for x in p]
        for x, y in zip(s, p, strict=True):
            assert np.array_equal(_content(x), _content(y), equal_nan=True), x.t
        # 150 track ticks each, every action sent
        assert doc_s["vehicles"][name]["control_actions"] == 150
        assert doc_s["vehicles"][name]["overruns"] == 0


def _seed_of_a_gust_toward(direction_deg: float, peak_mps: float) -> int:
    """A plant seed whose first gust (the plant's own draw, at its peak) blows within 10°
    of ``direction_deg`` [deg, world, from +x]."""
    from groundstation.sim.quadrotor import Quadrotor, QuadrotorParams

    prm = QuadrotorParams(gust_peak=peak_mps)
    peak_t = prm.gust_period + 0.5 * prm.gust_duration
    for seed in range(200):
        wx, wy = Quadrotor(prm, seed).wind(peak_t)
        off = (np.degrees(np.arctan2(wy, wx)) - direction_deg + 180.0) % 360.0 - 180.0
        if abs(off) < 10.0:
            return seed
    raise AssertionError(f"no seed below 200 gusts toward {direction_deg}°")


def test_a_separation_breach_in_flight_lands_all(tmp_path):
    # Both stand at their planned ground points (0.8 m apart: the plans pass the check); a
    # 10 m/s gust blows b (its first, 4-6 s after boot, while it takes off) toward a (-x):
    # in the air their measured positions come closer than 0.5 m.
    seed = _seed_of_a_gust_toward(180.0, 10.0)
    uris = _lockstep_uris(PAIR, {"b": f"wind_gust_mps=10&seed={seed}"})
    result, log, doc = _fly(tmp_path, PAIR, uris=uris)
    assert result.exit_code == 1, result.output
    assert "2 of 2 vehicles ended early" in result.output
    assert doc["mission"]["failsafes"] == {"a": "swarm", "b": "swarm"}
    assert "vehicles a and b are" in doc["mission"]["swarm_failsafe"]
    b = read_flight_log(log, vehicle="b").steps
    moved = [s for s in b if s.position[0] < 0.4 - 0.3]  # blown 0.3 m toward a
    assert moved and moved[0].phase in ("takeoff", "transit", "land")
    for i, name in enumerate(("a", "b")):
        steps = read_flight_log(log, vehicle=name).steps
        assert "track" not in {s.phase for s in steps}  # landed before reaching the track
        assert steps[-1].phase == "land"
        quad = get_simulated_crazyflie(i).quad
        assert quad._p[2] < 0.1  # on the floor
    assert verify_log(log).ok


def test_one_vehicles_failsafe_lands_only_that_one(tmp_path):
    # b loses its pose stream for 1 s in its track phase: it lands blind; a flies on.
    uris = _lockstep_uris(PAIR, {"b": "dropout_after_s=6.5&dropout_s=1"})
    result, log, doc = _fly(tmp_path, PAIR, uris=uris)
    assert result.exit_code == 1, result.output
    assert "1 of 2 vehicles ended early" in result.output and "b: failsafe stale-pose" in (
        result.output
    )
    assert doc["mission"]["failsafes"] == {"a": None, "b": "stale-pose"}
    assert doc["mission"]["swarm_failsafe"] is None
    assert doc["vehicles"]["a"]["run"]["completed"] is True
    assert doc["vehicles"]["a"]["control_actions"] == 150
    assert doc["vehicles"]["b"]["run"]["completed"] is False
    a = read_flight_log(log, vehicle="a").steps
    assert [s.phase for s in a].count("track") == 150
    b = [s.phase for s in read_flight_log(log, vehicle="b").steps]
    assert 0 < b.count("track") < 150 and b[b.index("track") :].count("blind-land") > 0
    for i in (0, 1):
        assert get_simulated_crazyflie(i).quad._p[2] < 0.1


def _short(path: Path, duration_s: float) -> str:
    text = path.read_text()
    old = "duration_s = 30.0"
    assert old in text
    return text.replace(old, f"duration_s = {duration_s}", 1)


@pytest.mark.parametrize("name", ["swarm_lemniscate2", "swarm_ellipse4"])
def test_shipped_swarm_mission_flies(tmp_path, name):
    """The shipped mission with a 2 s track: every vehicle flies its track and lands at
    its trajectory's end; the log verifies and holds each vehicle's steps."""
    path = ROOT / "missions" / f"{name}.toml"
    text = _short(path, 2.0)
    result, log, doc = _fly(tmp_path, text, tag=name)
    assert result.exit_code == 0, result.output
    mission = load_mission(path)
    short = parse_mission(text)
    assert doc["mission"]["completed"] is True
    assert doc["mission"]["vehicles"] == len(mission.vehicles)
    flight = read_flight_log(log)
    assert flight.vehicles == tuple(v.name for v in mission.vehicles)
    report = verify_log(log)
    assert report.ok and report.complete, report.problems
    for i, v in enumerate(short.vehicles):
        m = doc["vehicles"][v.name]
        assert m["control_actions"] == 200 and m["overruns"] == 0
        steps = read_flight_log(log, vehicle=v.name).steps
        track = [s for s in steps if s.phase == "track"]
        assert len(track) == 200
        err = np.array([s.position - s.reference_position for s in track[50:]])
        assert float(np.sqrt((err**2).sum(axis=1).mean())) < 0.1
        # the true vehicle: on the floor, motors off, below its trajectory's end
        sim = get_simulated_crazyflie(i)
        assert sim.quad._p[2] < 0.1 and not sim.supervisor.armed
        traj = v.mission.trajectory
        end = traj.sample(traj.times()[-1:])[0][0]
        assert np.linalg.norm(np.asarray(sim.quad._p[:2]) - end[:2]) < 0.15

    # logs info: each vehicle's metrics recomputed from its topics equal the recorded ones
    info = CliRunner().invoke(app, ["logs", "info", str(log), "--json"])
    assert info.exit_code == 0, info.output
    per_vehicle = json.loads(info.stdout)["vehicles"]
    assert set(per_vehicle) == {v.name for v in mission.vehicles}
    for entry in per_vehicle.values():
        assert entry["recorded_metrics_match"] is True
        assert entry["metrics"]["control_actions"] == 200
    # replay: one scene, every vehicle with its pose, trail and reference
    import rerun as rr

    from groundstation import replay

    vehicles = {v.name: read_flight_log(log, vehicle=v.name) for v in mission.vehicles}
    rec = rr.RecordingStream("test", recording_id="swarm")
    rec.memory_recording()
    stats = replay.send_log(flight, rec, vehicles)
    rec.disconnect()
    for v in mission.vehicles:
        for entity in ("cf", "trail", "reference_point"):
            assert stats.rows[f"world/{v.name}/{entity}"] == len(vehicles[v.name].steps)
        assert f"position/x/{v.name}/flown" in stats.rows
    # the live view (fly --view) streams the same per-vehicle entities, batch by batch
    from groundstation.live.rerun_view import RerunLive
    from groundstation.live.stream import LiveStream

    live_rec = rr.RecordingStream("test", recording_id="swarm-live")
    live_rec.memory_recording()
    sink = RerunLive(
        live_rec,
        document="",
        reference_path=None,
        fence=None,
        vehicles={name: None for name in vehicles},
    )
    total = sum(len(v.steps) + 1 for v in vehicles.values())
    stream = LiveStream(sink, view="test", where="memory", capacity=total, batch_s=0.01)
    for name, vlog in vehicles.items():
        vehicle_stream = stream.vehicle(name)
        for step in vlog.steps:
            vehicle_stream.write_step(step)
        vehicle_stream.event(0.0, "info", "phase track")
    live = stream.close()
    live_rec.disconnect()
    assert live.error is None and live.steps_dropped == 0
    assert live.steps_sent == sum(len(v.steps) for v in vehicles.values())
    for key, n in stats.rows.items():
        if key.startswith("world/") or key.startswith("position/"):
            assert sink.rows.get(key) == n, key


def test_the_real_time_bench_missions_are_valid_for_up_to_16_vehicles():
    """bench swarm --flights: its missions pass the checks before anything connects
    (the vehicles on sim-cf's 4-wide grid, inside the controllers' box, apart)."""
    from groundstation.bench.swarm_flight import bench_mission
    from groundstation.flight.separation import check_separation

    for n in (1, 2, 4, 8, 16):
        m = parse_mission(bench_mission(n, "eic", track_s=5.0, port=19900))
        check_separation(m)
        assert [v.uri for v in m.vehicles] == [f"udp://127.0.0.1:{19900 + k}" for k in range(n)]


def test_bench_swarm_refuses_bad_flight_counts():
    result = CliRunner().invoke(app, ["bench", "swarm", "--flights", "0,2"])
    assert result.exit_code == 2
    assert "--flights '0,2'" in result.output


def test_auto_executor_takes_the_pool_only_where_the_bench_found_it_pays(monkeypatch):
    """swarm.executor = "auto": serial for eIC at any N; MPC pooled from 8 vehicles (on 2+
    cores); the mission's choice and the CLI's override win."""
    import os

    from groundstation.flight.swarm import choose_executor

    monkeypatch.setattr(os, "cpu_count", lambda: 2)

    def mission(n: int, kind: str, executor: str = "auto"):
        entries = "".join(
            f'[[vehicles]]\nname = "v{i}"\noffset = [{-1.4 + 0.4 * i:.1f}, 0.0, 0.0]\n'
            for i in range(n)
        )
        text = PAIR.split("[[vehicles]]")[0].replace('kind = "eic"', f'kind = "{kind}"')
        text = text.replace("min_separation_m = 0.5", "min_separation_m = 0.3")
        return parse_mission(text + f'[swarm]\nexecutor = "{executor}"\n' + entries)

    assert choose_executor(mission(8, "eic")) == "serial"
    assert choose_executor(mission(4, "mpc")) == "serial"
    assert choose_executor(mission(8, "mpc")) == "pool"
    assert choose_executor(mission(8, "mpc", "serial")) == "serial"
    assert choose_executor(mission(2, "eic", "pool")) == "pool"
    assert choose_executor(mission(8, "mpc"), "serial") == "serial"
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert choose_executor(mission(8, "mpc")) == "serial"


@pytest.mark.parametrize("setting", ["land-all", "continue"])
def test_a_lost_link_lands_the_others_or_not_by_swarm_lost_link(tmp_path, setting):
    """b goes out of reach in its track phase (mock ``link_lost_after_s``: cflib's link
    reports the loss): b's motors are stopped (lost-link); a lands too with
    ``swarm.lost_link = "land-all"`` (failsafe swarm) and flies its whole track with
    ``"continue"``; either way exit 1, one log, closed, that verifies."""
    text = PAIR.replace("[[vehicles]]", f'[swarm]\nlost_link = "{setting}"\n[[vehicles]]', 1)
    uris = _lockstep_uris(text, {"b": "link_lost_after_s=6.5"})
    result, log, doc = _fly(tmp_path, text, uris=uris)
    assert result.exit_code == 1, result.output
    out = " ".join(result.output.split())
    assert "b: failsafe lost-link" in out and "Too many packets lost" in out
    a_track = [s.phase for s in read_flight_log(log, vehicle="a").steps].count("track")
    if setting == "land-all":
        assert "2 of 2 vehicles ended early" in out
        assert doc["mission"]["failsafes"] == {"a": "swarm", "b": "lost-link"}
        assert "vehicle b's link is lost" in doc["mission"]["swarm_failsafe"]
        assert 0 < a_track < 150
        assert read_flight_log(log, vehicle="a").steps[-1].phase == "land"
    else:
        assert "1 of 2 vehicles ended early" in out
        assert doc["mission"]["failsafes"] == {"a": None, "b": "lost-link"}
        assert doc["mission"]["swarm_failsafe"] is None
        assert doc["vehicles"]["a"]["run"]["completed"] is True
        assert a_track == 150
    assert get_simulated_crazyflie(0).quad._p[2] < 0.1  # a on the floor
    b = read_flight_log(log, vehicle="b").steps
    assert 0 < [s.phase for s in b].count("track") < 150
    assert doc["vehicles"]["b"]["run"]["completed"] is False
    report = verify_log(log)
    assert report.ok and report.complete, report.problems
    verified = CliRunner().invoke(app, ["logs", "verify", str(log)])
    assert verified.exit_code == 0, verified.output


def test_a_simulated_vehicle_booted_away_from_its_ground_point_is_refused(tmp_path):
    """``--uri mock://0`` without the mission's boot point would put cf0 where the planned
    separation check does not have it: exit 2 before anything connects, no log."""
    path = ROOT / "missions" / "swarm_lemniscate2.toml"
    uris = ["mock://0?lockstep=1", "mock://1?lockstep=1"]
    result, log, doc = _fly(tmp_path, path.read_text(), uris=uris)
    assert result.exit_code == 2, result.output
    assert "vehicle cf0" in result.output and "x=1.5&y=0" in result.output
    assert not log.exists() and doc is None
    # with the boot point given (cf1's default boot point is its ground point) it passes
    from groundstation.flight.mission_run import prepare_flight

    good = ["mock://0?x=1.5&y=0&lockstep=1", "mock://1?lockstep=1"]
    assert prepare_flight(path, good, log_path=tmp_path / "good.mcap").uris == tuple(good)
    # within BOOT_TOLERANCE_M (5 cm) of it too; 8 cm off is refused
    near = ["mock://0?x=1.46&y=0.02&lockstep=1", "mock://1?lockstep=1"]
    prepare_flight(path, near, log_path=tmp_path / "near.mcap")
    far = ["mock://0?x=1.5&y=0&lockstep=1", "mock://1?x=0.1&lockstep=1"]
    with pytest.raises(UserInputError, match="vehicle cf1 at"):
        prepare_flight(path, far, log_path=tmp_path / "far.mcap")


@pytest.fixture(scope="module")
def crashed_and_delayed(tmp_path_factory):
    """PAIR with latency_s = "auto": a on a plain link, b booted crashed on a link that
    delays every packet 20 ms each way; flown with --recover-crash."""
    tmp_path = tmp_path_factory.mktemp("auto")
    auto = 'kind = "eic"\n[controller.options]\nlatency_s = "auto"\n'
    text = PAIR.replace('kind = "eic"\n', auto)
    uris = _lockstep_uris(text, {"b": "crashed=1&latency_ms=20"})
    return (*_fly(tmp_path, text, "--recover-crash", uris=uris), uris, text, tmp_path)


def test_recover_crash_recovers_each_crashed_vehicle_in_its_preflight(crashed_and_delayed):
    result, log, doc, uris, text, tmp_path = crashed_and_delayed
    assert result.exit_code == 0, result.output
    assert doc["mission"]["completed"] is True
    events = read_flight_log(log).events
    a = [e.text for e in events if e.source == "a"]
    b = [e.text for e in events if e.source == "b"]
    assert "--recover-crash: the vehicle is not crashed; not sent" in a
    assert any(t.startswith("crash-recovery request sent") for t in b)
    assert not any(t.startswith("crash-recovery request sent") for t in a)
    # without --recover-crash the crashed b refuses the preflight of both: nothing flies
    result, log, doc = _fly(tmp_path, text, uris=uris, tag="refused")
    assert result.exit_code == 1, result.output
    assert "preflight failed, none of the 2 vehicles takes off" in " ".join(result.output.split())
    assert not read_flight_log(log, vehicle="a").steps


def test_auto_latency_is_estimated_and_used_per_vehicle(crashed_and_delayed):
    """Each vehicle's controllers are designed for its own link's measured delay (a's
    plain link none, b's 20 ms each way 40 ms more), both in the log (latency.<name>, with
    the hash of the design flown), and b's design differs from a's."""
    result, log, doc, *_ = crashed_and_delayed
    assert result.exit_code == 0, result.output
    meta = read_flight_log(log).metadata
    la, lb = (float(meta[f"latency.{n}"]["latency_s"]) for n in ("a", "b"))
    assert lb - la == pytest.approx(0.04, abs=0.002)
    assert meta["latency.a"]["design_hash"] != meta["latency.b"]["design_hash"]
    assert "a: latency_s = auto" in result.output and "b: latency_s = auto" in result.output


@pytest.mark.parametrize(
    ("option", "named"),
    [(["--parallel"], "use --pool"), (["--onboard"], "--onboard")],
)
def test_single_vehicle_options_are_refused_before_connecting(tmp_path, option, named):
    result, log, doc = _fly(tmp_path, PAIR, *option)
    assert result.exit_code == 2, result.output
    out = " ".join(result.output.split())
    assert named in out and "'pair' flies 2 vehicles" in out
    assert not log.exists() and doc is None
