"""Design cost before building (memory, time; absurd requests refused with exit 2) and
designs that Ctrl-C / SIGTERM end (groundstation.control.design_estimate, .interruptible)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.design import design_axis
from groundstation.control.design_estimate import (
    check_design_size,
    estimate_design,
    largest_mpc_horizon,
)
from groundstation.control.interruptible import DesignCancelled, checkpoint, interruptible
from groundstation.control.model import Axis
from groundstation.core.errors import UserInputError

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def test_estimates_grow_with_the_problem() -> None:
    mpc = [estimate_design(ControllerKind.MPC, n) for n in (100, 800, 5000)]
    assert mpc[0].memory_bytes < mpc[1].memory_bytes < mpc[2].memory_bytes
    assert mpc[0].build_time_s < mpc[1].build_time_s < mpc[2].build_time_s
    small = estimate_design(ControllerKind.MPCMB, 800, (1, 1, 5, 10))
    huge = estimate_design(ControllerKind.MPCMB, 800, (10**9,))
    assert huge.memory_bytes > 1e3 * small.memory_bytes
    eic = [estimate_design(ControllerKind.EIC, n) for n in (800, 5000)]
    assert eic[0].build_time_s <= eic[1].build_time_s < mpc[2].build_time_s


def test_the_mpc_estimate_bounds_a_real_build_from_above(tmp_path: Path) -> None:
    """Peak resident memory of an N = 600 MPC build from scratch (a fresh process, an empty
    design cache) is below the estimate: the model is pessimistic, as a limit must be."""
    import os

    # The child's own peak (VmHWM belongs to its address space, new at exec); getrusage's
    # ru_maxrss would carry over the forking pytest process's peak and hide the build's.
    code = (
        "from dataclasses import replace\n"
        "from groundstation.control.controller import ControllerOptions\n"
        "from groundstation.control.model import axis_model\n"
        "from groundstation.control.mpc import build_mpc\n"
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM:'):\n"
        "            return int(line.split()[1]) * 1024\n"
        "base = hwm()\n"
        "build_mpc(axis_model('y'), replace(ControllerOptions(), horizon=600))\n"
        "print(hwm() - base)\n"
    )
    env = dict(os.environ, GROUNDSTATION_CACHE_DIR=str(tmp_path / "empty"))
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
        env=env,
    )
    grown = float(out.stdout.split()[-1])
    est = estimate_design(ControllerKind.MPC, 600)
    assert 0 < grown <= est.memory_bytes


def test_absurd_designs_are_refused_naming_the_field() -> None:
    opts = ControllerOptions()
    assert check_design_size(ControllerKind.MPC, opts, axes=3).build_time_s > 0
    with pytest.raises(UserInputError, match=r"controller\.options\.horizon = 5000 with mpc"):
        check_design_size(ControllerKind.MPC, replace(opts, horizon=5000), axes=3)
    n_max = largest_mpc_horizon(2 * 2**30, 40.0)
    check_design_size(ControllerKind.MPC, replace(opts, horizon=n_max), axes=1)
    with pytest.raises(UserInputError):
        check_design_size(
            ControllerKind.MPC, replace(opts, horizon=n_max + 10), axes=1, time_limit_s=40.0
        )
    with pytest.raises(UserInputError, match=r"controller\.options\.mpcmb_blocking"):
        check_design_size(ControllerKind.MPCMB, replace(opts, mpcmb_blocking=(10**9,)))
    check_design_size(ControllerKind.EIC, replace(opts, horizon=5000), axes=3)


def test_a_cancelled_design_stops_at_its_next_checkpoint() -> None:
    started, stopped = threading.Event(), threading.Event()

    def build() -> int:
        started.set()
        try:
            while True:
                checkpoint()
        finally:
            stopped.set()

    with pytest.raises(DesignCancelled):
        interruptible(build, started.is_set)
    assert stopped.wait(30.0)  # the worker left its loop, not only the caller


def test_errors_and_results_come_back_to_the_caller() -> None:
    assert interruptible(lambda: 42, lambda: False) == 42

    def fails() -> None:
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        interruptible(fails, lambda: False)
    with pytest.raises(DesignCancelled):
        interruptible(lambda: 1, lambda: True)


def test_sigint_ends_a_real_design_in_progress() -> None:
    """SIGINT to this process while IC designs (invariant sets: LPs) are computed: the
    handler sets the flag, the caller raises at once, the design thread stops.

    A warm design takes tens of ms, shorter than the signal's way to the handler on a busy
    machine, so the build designs up to ``rounds`` times in a row (seconds): the signal
    always lands inside one of them, and the thread must stop long before the last."""
    rounds = 200
    flag = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: flag.set())
    in_design = threading.Event()
    stopped = threading.Event()
    done: list[int] = []

    def build() -> object:
        in_design.set()
        try:
            for i in range(rounds):
                design_axis(Axis.Y, ControllerOptions(horizon=400), use_cache=False)
                done.append(i)
        finally:
            stopped.set()
        return done

    timer = threading.Thread(
        target=lambda: in_design.wait(30) and signal.raise_signal(signal.SIGINT)
    )
    try:
        timer.start()
        with pytest.raises(DesignCancelled):
            interruptible(build, flag.is_set)
    finally:
        timer.join(30)
        signal.signal(signal.SIGINT, previous)
    assert flag.is_set()
    assert stopped.wait(30) and len(done) < rounds  # ended at a checkpoint, not completed


def test_sigterm_during_the_design_of_a_flight_ends_it_with_exit_1(tmp_path: Path) -> None:
    """``fly`` with MPC at N = 1000 (seconds of design per axis, after the preflight):
    SIGTERM two seconds into the preflight ends the design, nothing flies, exit 1, the
    log is closed. Bounded: the flight is killed after 120 s in any case."""
    import os
    import time

    text = (MISSIONS / "hover.toml").read_text().replace('kind = "eic"', 'kind = "mpc"', 1)
    text = re.sub(r"(?m)^horizon = \d+", "horizon = 1000", text, count=1)
    mission = tmp_path / "hover_mpc1000.toml"
    mission.write_text(text.replace("#:schema ./mission.schema.json", ""))
    log = tmp_path / "f.mcap"
    env = dict(os.environ, GROUNDSTATION_CACHE_DIR=str(tmp_path / "cache"))
    cmd = [sys.executable, "-c", "from groundstation.cli import app; app()", "fly", str(mission)]
    cmd += ["--uri", "mock://0?lockstep=1", "--log", str(log)]
    out_path = tmp_path / "out.txt"
    with out_path.open("w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
        try:
            deadline = time.monotonic() + 60
            while "phase preflight" not in out_path.read_text() and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(2.0)
            proc.send_signal(signal.SIGTERM)
            rc = proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    output = out_path.read_text()
    assert rc == 1, output
    assert "interrupted (SIGTERM) while the controllers were designed" in output
    res = CliRunner().invoke(app, ["logs", "verify", str(log)])
    assert res.exit_code == 0, res.output
