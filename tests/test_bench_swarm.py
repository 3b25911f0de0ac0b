"""``bench swarm``: the per-vehicle pool computes what the serial loop computes, and the CLI
runs end to end and writes its JSON (timing is printed there, never asserted here)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from groundstation.bench.swarm import VehiclePool, _Vehicle, measure_kind
from groundstation.cli import app
from groundstation.control.controller import ControllerKind, ControllerOptions


def test_pool_workers_hold_whole_vehicles():
    pool = VehiclePool(5, 2, ControllerKind.LQR, ControllerOptions())
    try:
        assert pool.groups == [[0, 2, 4], [1, 3]]
        # the first three vehicles only: worker 0 steps 0 and 2, worker 1 steps 1
        vehicles = [_Vehicle(i, ControllerKind.LQR, ControllerOptions()) for i in range(3)]
        states = np.array([v.state for v in vehicles])
        expected = np.array([v.step(states[i], 0) for i, v in enumerate(vehicles)])
        np.testing.assert_array_equal(pool.step(states, 0), expected)
    finally:
        pool.close()


def test_pool_inputs_equal_the_serial_inputs_in_closed_loop():
    rows = measure_kind(ControllerKind.EIC, [1, 3], 10, 2, ControllerOptions())
    assert [(r.vehicles, r.mode, r.workers) for r in rows] == [
        (1, "serial", 1),
        (1, "pool", 1),
        (3, "serial", 1),
        (3, "pool", 2),
    ]
    assert all(r.ticks == 10 and r.matches_serial for r in rows)


def test_bench_swarm_cli_writes_the_json(tmp_path: Path) -> None:
    out = tmp_path / "swarm.json"
    result = CliRunner().invoke(
        app,
        [
            "bench",
            "swarm",
            "--ticks",
            "3",
            "--vehicles",
            "2,1",
            "--kinds",
            "lqr,eic",
            "--json",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["ticks"] == 3 and doc["tick_ms"] == 10.0 and doc["cores"] >= 1
    rows = doc["rows"]
    assert [(r["kind"], r["vehicles"], r["mode"]) for r in rows] == [
        (k, n, m) for k in ("lqr", "eic") for n in (1, 2) for m in ("serial", "pool")
    ]
    for r in rows:
        assert r["matches_serial"] is True
        assert 0 < r["median_ms"] <= r["p99_ms"] <= r["max_ms"]
        assert r["workers"] == (1 if r["mode"] == "serial" else min(doc["cores"], r["vehicles"]))
    for budget in ("p99<=10ms", "p99<=2ms"):
        for k in ("lqr", "eic"):
            for mode in ("serial", "pool"):
                n = doc["largest_n"][budget][k][mode]
                within = [
                    r["vehicles"]
                    for r in rows
                    if r["kind"] == k and r["mode"] == mode and r["p99_ms"] <= float(budget[5:-2])
                ]
                assert n == max(within, default=0)
    assert "largest N" in result.output


def test_bad_kind_and_counts_are_user_errors():
    result = CliRunner().invoke(app, ["bench", "swarm", "--kinds", "lqr,pid"])
    assert result.exit_code == 2 and "pid" in result.output
    result = CliRunner().invoke(app, ["bench", "swarm", "--vehicles", "1,x"])
    assert result.exit_code == 2 and "--vehicles" in result.output
    result = CliRunner().invoke(app, ["bench", "swarm", "--vehicles", "0"])
    assert result.exit_code == 2 and "between 1" in result.output


def test_a_flight_with_superseded_setpoints_is_not_clean():
    from groundstation.bench.swarm_flight import FlightRow, largest_clean

    row = FlightRow(8, "eic", "serial", True, "", "", 900, 0, 0, 4000, 4000, 1, 2, 3, 0.3, 1.0, 9)
    assert row.clean and largest_clean([row], "eic") == 8
    late = dataclasses.replace(row, superseded=3)
    assert not late.clean and largest_clean([late], "eic") == 0
