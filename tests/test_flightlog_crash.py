"""A writer killed with SIGKILL mid-flight: `logs recover` gives a valid log missing ≤ ~1 s."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.flightlog.integrity import verify_log
from groundstation.flightlog.reader import read_flight_log
from groundstation.flightlog.synthetic import synthetic_flight

pytestmark = [
    pytest.mark.serial,  # depends on the wall clock (tests/conftest.py)
    pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX SIGKILL"),
]

# The child writes the synthetic flight at 100 Hz in real time (deadline scheduling, as the
# flight loop does) and, after every step, the number of steps written so far into a side
# file: the count the writer had reached when it was killed.
CHILD = textwrap.dedent(
    """
    import os, sys, time
    from groundstation.flightlog import FlightLogWriter
    from groundstation.flightlog.synthetic import synthetic_flight

    log_path, count_path = sys.argv[1], sys.argv[2]
    steps, _ = synthetic_flight(30.0, seed=11, with_events=False)
    fd = os.open(count_path, os.O_RDWR | os.O_CREAT, 0o644)
    log = FlightLogWriter.open(log_path, metadata={"mission": "crash"}, flush_interval_s=0.5)
    log.event(0.0, "info", "started")
    next_t = time.monotonic()
    for s in steps:
        log.write_step(s)
        os.pwrite(fd, f"{log.steps_written:>12}".encode(), 0)
        next_t += 0.01
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    log.close()
    """
)


def _count(path: Path) -> int:
    text = path.read_bytes().strip()
    return int(text) if text else 0


def test_sigkill_mid_flight_then_recover_loses_at_most_about_a_second(tmp_path):
    log_path = tmp_path / "killed.mcap"
    count_path = tmp_path / "count.txt"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(log_path), str(count_path)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60.0
        # Run about 2.3 s of flight (the kill lands between two flushes, 0.5 s apart).
        while time.monotonic() < deadline:
            if child.poll() is not None:
                pytest.fail(f"writer exited early: {child.stderr.read().decode()}")
            if count_path.exists() and _count(count_path) >= 230:
                break
            time.sleep(0.01)
        else:
            pytest.fail("the writer did not reach 230 steps within 60 s")
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    written = _count(count_path)
    assert written >= 230

    runner = CliRunner()
    raw = runner.invoke(app, ["logs", "verify", str(log_path)])
    assert raw.exit_code == 1  # cut off: no summary, no footer
    out = tmp_path / "recovered.mcap"
    result = runner.invoke(app, ["logs", "recover", str(log_path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert verify_log(out).ok

    log = read_flight_log(out)
    kept = len(log.steps)
    lost = written - kept
    # Flushes every 0.5 s of the writer's clock: at most 0.5 s + one step is lost; the
    # contract is "about a second" (100 steps at 100 Hz).
    assert 0 <= lost <= 100, f"wrote {written}, recovered {kept}"
    assert kept >= 1 and log.events[0].text == "started"
    expected, _ = synthetic_flight(30.0, seed=11, with_events=False)
    for a, b in zip(log.steps, expected, strict=False):
        assert a.t == b.t
        np.testing.assert_array_equal(a.position, b.position)
    print(f"SIGKILL after {written} steps; recovered {kept}; lost {lost} ({lost * 10} ms)")
