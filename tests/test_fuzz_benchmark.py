"""``python -m benchmarks fuzz``: its bounded runner counts what it says it counts."""

from __future__ import annotations

import json
import subprocess
import sys

from benchmarks.fuzz import run_bounded


def test_runner_tells_exits_tracebacks_hangs_and_memory_apart(tmp_path):
    py = sys.executable
    ok = run_bounded(
        [py, "-c", "import time; time.sleep(0.5); print('hi')"],
        timeout_s=60,
        rss_cap_kb=1 << 30,
        cwd=tmp_path,
    )
    assert (ok.code, ok.traceback, ok.hang, ok.over_rss) == (0, False, False, False)
    assert 0 < ok.peak_rss_kb < 100 * 1024  # its own, not the pytest process it forked from
    tb = run_bounded([py, "-c", "1 / 0"], timeout_s=60, rss_cap_kb=1 << 30, cwd=tmp_path)
    assert tb.code == 1 and tb.traceback and tb.last_line.startswith("ZeroDivisionError")
    hang = run_bounded(
        [py, "-c", "import time; time.sleep(60)"], timeout_s=1, rss_cap_kb=1 << 30, cwd=tmp_path
    )
    assert hang.hang and hang.code is None
    big = run_bounded(
        [py, "-c", "import time; b = bytearray(400 << 20); time.sleep(60)"],
        timeout_s=50,
        rss_cap_kb=100 * 1024,
        cwd=tmp_path,
    )
    assert big.over_rss and not big.hang and big.peak_rss_kb > 100 * 1024


def test_fuzz_run_prints_its_table(tmp_path):
    out = tmp_path / "counts.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "benchmarks",
            "fuzz",
            "--only",
            "logs-verify",
            # the crafted logs: test_fuzz_flightlog.py and test_flightlog_limits.py; here the
            # runner and its table (one process per input)
            "--skip-crafted",
            "--inputs",
            "1",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "logs-verify" in done.stdout and "peak RSS MB" in done.stdout
    assert json.loads(out.read_text())["logs-verify"]["inputs"] == 1
