"""`replay --save` writes an .rrd that Rerun verifies and that holds one row per step per entity."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.flightlog.synthetic import synthetic_flight, write_synthetic_log

runner = CliRunner()


def _rerun_cli() -> str | None:
    candidate = Path(sys.executable).with_name("rerun")
    return str(candidate) if candidate.exists() else shutil.which("rerun")


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    steps, events = synthetic_flight(4.0, seed=2)
    d = tmp_path_factory.mktemp("replay")
    log = d / "flight.mcap"
    write_synthetic_log(log, steps, events)
    rrd = d / "flight.rrd"
    result = runner.invoke(app, ["replay", str(log), "--save", str(rrd)])
    assert result.exit_code == 0, result.output
    return steps, events, rrd


def test_the_rrd_passes_rerun_rrd_verify(saved):
    _, _, rrd = saved
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("the `rerun` CLI of rerun-sdk is not on PATH next to this Python")
    done = subprocess.run(
        [cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert "verified without error" in done.stderr + done.stdout


def test_the_rrd_holds_the_expected_entities_and_rows(saved):
    from rerun.chunk import RrdReader

    steps, events, rrd = saved
    reader = RrdReader(rrd)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    rows: Counter[str] = Counter()
    static: set[str] = set()
    for chunk in reader.stream().to_chunks():
        if chunk.is_static:
            static.add(chunk.entity_path)
        else:
            rows[chunk.entity_path] += chunk.num_rows
    k = len(steps)
    n_cmd = sum(s.command is not None for s in steps)
    for entity in (
        "/world/cf",
        "/world/trail",
        "/world/reference_point",
        "/position/x/flown",
        "/position/z/reference",
        "/interpolation/y",
        "/input/z",
        "/timing/compute_ms",
        "/timing/solve_ms/x",
    ):
        assert rows[entity] == k, entity
    for entity in ("/command/roll", "/command/pitch", "/command/yaw_rate", "/command/thrust"):
        assert rows[entity] == n_cmd, entity
    assert "/command/z" not in rows  # thrust mode: z is NaN throughout, not plotted
    assert rows["/events"] == len(events)
    assert {"/world/reference_path", "/world/geofence", "/world/cf/body", "/run"} <= static


def test_the_trail_in_the_rrd_is_the_flown_path(saved):
    from rerun.chunk import RrdReader

    steps, _, rrd = saved
    positions = []
    times = []
    for chunk in RrdReader(rrd).stream().to_chunks():
        if chunk.entity_path == "/world/trail" and not chunk.is_static:
            batch = chunk.to_record_batch()
            times += batch.column("time").cast("int64").to_pylist()
            positions += [p[0] for p in batch.column("Points3D:positions").to_pylist()]
    order = np.argsort(times)
    got = np.array(positions)[order]
    want = np.array([s.position for s in steps], dtype=np.float32)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.array(times)[order], [round(s.t * 1e9) for s in steps])


def test_replay_option_errors_are_user_errors(saved, tmp_path):
    _, _, rrd = saved
    log = rrd.with_suffix(".mcap")
    none = runner.invoke(app, ["replay", str(log)])
    assert none.exit_code == 2 and "exactly one of" in none.output
    both = runner.invoke(app, ["replay", str(log), "--save", str(tmp_path / "a.rrd"), "--spawn"])
    assert both.exit_code == 2
    suffix = runner.invoke(app, ["replay", str(log), "--save", str(tmp_path / "a.png")])
    assert suffix.exit_code == 2 and ".rrd" in suffix.output
    missing = runner.invoke(app, ["replay", str(tmp_path / "x.mcap"), "--save", "a.rrd"])
    assert missing.exit_code == 2 and "does not exist" in missing.output


def test_a_log_without_steps_replays_to_a_valid_rrd(tmp_path):
    from rerun.chunk import RrdReader

    from groundstation.flightlog import FlightLogWriter

    log = tmp_path / "empty.mcap"
    with FlightLogWriter.open(log, metadata={"mission": "none"}) as w:
        w.event(0.0, "error", "connect timeout")
    rrd = tmp_path / "empty.rrd"
    result = runner.invoke(app, ["replay", str(log), "--save", str(rrd)])
    assert result.exit_code == 0, result.output
    chunks = RrdReader(rrd).stream().to_chunks()
    assert sum(c.num_rows for c in chunks if c.entity_path == "/events" and not c.is_static) == 1
    assert not any(c.entity_path == "/world/trail" for c in chunks)
