"""Sweeps: the spec is validated like missions; local processes and a Dask LocalCluster give
the same table; a killed sweep resumes without redoing finished runs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.core.errors import UserInputError
from groundstation.sweep.executors import pending, run_dask, run_local
from groundstation.sweep.runs import expand
from groundstation.sweep.spec import load_sweep
from groundstation.sweep.table import combine

TINY = """
name = "tiny"
plant = "planar"
controllers = ["lqr", "eic"]
seeds = [0, 1]
duration_s = 1.0
[factors]
latency_ms = [0, 20]
noise = [true]
compensation = [false, true]
"""

# Timing columns differ between any two executions; everything else must not.
TIMING = {"wall_s", "compute_mean_s", "compute_max_s"}


def _spec(tmp_path: Path, text: str = TINY) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


def _deterministic(path: Path) -> list[dict]:
    rows = pq.read_table(path).to_pylist()
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("[factors]\nloss = [0.1]", "factors.loss needs plant = mock"),
        ("[factors]\nwind_gust = [1.0]", "factors.wind_gust is called factors.wind_gust_mps"),
        ("[factors]\nlatency_ms = [-1]", "factors.latency_ms.0"),
        ("[factors]\nmass = [1.0]", "factors.mass"),
    ],
)
def test_bad_spec_names_the_field(tmp_path: Path, extra: str, field: str) -> None:
    base = TINY.split("[factors]")[0]
    p = _spec(tmp_path, base + extra)
    with pytest.raises(UserInputError, match=field.replace(".", r"\.")):
        load_sweep(p)
    result = CliRunner().invoke(app, ["bench", "sweep", str(p), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "Traceback" not in result.output


def test_local_and_dask_give_the_same_table(tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    spec, mission = load_sweep(_spec(tmp_path))
    runs = expand(spec, mission)
    assert len(runs) == 16 and len({r.run_id for r in runs}) == 16
    a, b = tmp_path / "local", tmp_path / "dask"
    assert run_local(runs, a, workers=2) == 16
    combine(a, runs)
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        # submitted in the reverse order: the table must not depend on it
        assert run_dask(list(reversed(runs)), b, scheduler=client) == 16
    combine(b, runs)
    ra, rb = _deterministic(a / "results.parquet"), _deterministic(b / "results.parquet")
    assert ra == rb
    assert all(r["status"] == "ok" for r in ra)
    # the factors do act: compensation and delay change the metrics
    assert len({r["ISE"] for r in ra}) > 4


def test_killed_sweep_resumes_without_redoing_finished_runs(tmp_path: Path) -> None:
    spec_path = _spec(tmp_path)
    out = tmp_path / "out"
    cmd = [str(Path(sys.executable).parent / "groundstation"), "bench", "sweep", str(spec_path)]
    cmd += ["--out", str(out), "--workers", "1", "--no-report"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    runs_dir = out / "runs"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            if runs_dir.is_dir() and len(list(runs_dir.glob("*.json"))) >= 3:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the sweep wrote no rows in time")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finished = {p.name: p.stat().st_mtime_ns for p in runs_dir.glob("*.json")}
    spec, mission = load_sweep(spec_path)
    runs = expand(spec, mission)
    assert 3 <= len(finished) < len(runs)
    left = pending(out, runs)
    assert len(left) == len(runs) - len(finished)
    assert run_local(runs, out, workers=1) == len(left)
    for name, mtime in finished.items():
        assert (runs_dir / name).stat().st_mtime_ns == mtime  # not redone
    table = combine(out, runs)
    assert table.num_rows == len(runs)
    assert run_local(runs, out, workers=1) == 0  # a third run has nothing to do


def test_mock_run_flies_the_mission_with_compensation(tmp_path: Path) -> None:
    """The link plant: the lab mission on the lock-step simulated Crazyflie, in process."""
    mission = Path(__file__).parents[1] / "missions" / "lab_lemniscate_eic.toml"
    text = f"""
name = "mock1"
plant = "mock"
mission = "{mission}"
controllers = ["eic"]
seeds = [3]
duration_s = 2.0
[factors]
latency_ms = [20]
loss = [0.05]
compensation = [true]
"""
    spec, m = load_sweep(_spec(tmp_path, text))
    runs = expand(spec, m)
    assert run_local(runs, tmp_path / "o", workers=1) == 1
    (row,) = combine(tmp_path / "o", runs).to_pylist()
    assert row["status"] == "ok", row["error"]
    assert row["steps"] == 200  # the 2 s track at 100 Hz
    assert row["latency_s"] == pytest.approx(0.04)
    assert row["violations"] == 0 and row["ISE"] > 0


def test_shipped_small_sweep_runs_with_its_report(tmp_path: Path) -> None:
    """CI runs the shipped small sweep end to end through the CLI."""
    spec = Path(__file__).parents[1] / "benchmarks" / "sweeps" / "small.toml"
    out = tmp_path / "small"
    result = CliRunner().invoke(
        app, ["bench", "sweep", str(spec), "--out", str(out), "--workers", "2"]
    )
    assert result.exit_code == 0, result.output
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == 32 and all(r["status"] == "ok" for r in rows)
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "## ISE vs latency_ms" in report and "## ISE vs mass_scale" in report
    assert (out / "fig_ISE_vs_mass_scale.png").stat().st_size > 0
