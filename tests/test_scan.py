"""`groundstation scan`: finds a running sim-cf as a URI ready to paste, and never hangs."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.commands.scan import SIM_CF_PORTS, sim_cf_instances

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

GROUNDSTATION = str(Path(sys.executable).with_name("groundstation"))


def _free_sim_port() -> int:
    taken = {int(u.rsplit(":", 1)[1]) for u in sim_cf_instances()}
    return next(p for p in SIM_CF_PORTS if p not in taken)


def test_scan_lists_a_running_sim_cf_and_the_simulated_crazyflie() -> None:
    port = _free_sim_port()
    server = subprocess.Popen(
        [GROUNDSTATION, "sim-cf", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        end = time.monotonic() + 30
        while f"udp://127.0.0.1:{port}" not in sim_cf_instances() and time.monotonic() < end:
            time.sleep(0.2)
        t0 = time.monotonic()
        res = subprocess.run(
            [GROUNDSTATION, "scan", "--timeout", "20"], capture_output=True, text=True, timeout=90
        )
        took = time.monotonic() - t0
    finally:
        server.terminate()
        server.wait(timeout=20)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert any(ln.startswith(f"udp://127.0.0.1:{port} ") and "sim-cf" in ln for ln in lines), lines
    assert any(ln.startswith("mock://0 ") for ln in lines), lines
    assert lines[0].startswith("radio: ")  # found, none, or why it could not look
    assert "--uri udp://127.0.0.1:" in res.stdout
    print(f"scan took {took:.1f} s")
