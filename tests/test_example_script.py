"""tests/scripts/hl_position_params_memories.py, a script in the style of Bitcraze's
examples, flown in real time against mock://0 and against the sim-cf UDP server; the
plant's true path must pass every waypoint and end on the floor, and the persistent
parameter it stored and cleared must be back at its default with nothing stored."""

from __future__ import annotations

import importlib.util
import threading
import time
from pathlib import Path

import cflib.crtp
import numpy as np
import pytest
from mock_helpers import free_udp_port

from groundstation.drivers.mock import get_simulated_crazyflie, register_mock_driver
from groundstation.drivers.mock.udp_server import UdpCrazyflieServer

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

SCRIPT = Path(__file__).parent / "scripts" / "hl_position_params_memories.py"


def _load():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("hl_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module", autouse=True)
def _drivers():
    if not any(c.__name__ == "UdpDriver" for c in cflib.crtp.CLASSES):
        cflib.crtp.init_drivers()
    register_mock_driver()


class TruePath:
    """Samples a plant's true position every 10 ms of wall time while the script flies."""

    def __init__(self, state) -> None:  # noqa: ANN001
        self.state = state
        self.points: list[np.ndarray] = []
        self.crashed = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t_end = time.monotonic() + 120.0  # bounded
        while not self._stop.is_set() and time.monotonic() < t_end:
            try:
                st = self.state()
            except KeyError:  # mock://0 not connected yet
                st = None
            if st is not None:
                self.points.append(st.position.copy())
                self.crashed |= st.crashed
            time.sleep(0.01)

    def stop(self) -> np.ndarray:
        self._stop.set()
        self._thread.join(2.0)
        return np.array(self.points)


def _check(script, path: np.ndarray, crashed: bool, sim) -> None:  # noqa: ANN001
    assert sim.param_value(script.PERSISTENT) == 50.0
    assert not any(script.PERSISTENT in key for key in sim.storage)
    g = script.GOTO
    after_leg = (g[0] + script.LEG[0], g[1] + script.LEG[1], g[2])
    waypoints = [(0.0, 0.0, script.TAKEOFF_Z), g, after_leg, *script.PHC_POINTS]
    for w in waypoints:
        assert np.linalg.norm(path - np.array(w), axis=1).min() < 0.08, f"never near {w}"
    assert path[:, 2].max() < 0.75  # no climb beyond the plan
    assert path[-1][2] == 0.0 and not crashed
    assert np.linalg.norm(path[-1][:2] - np.array(script.PHC_POINTS[-1][:2])) < 0.1


def test_script_against_mock():
    script = _load()
    try:  # a mock://0 left by an earlier test is not this flight's vehicle
        stale = get_simulated_crazyflie(0)
    except KeyError:
        stale = None

    def state():  # noqa: ANN202
        sim = get_simulated_crazyflie(0)
        if sim is stale:
            raise KeyError("not booted yet")
        return sim.true_state()

    sampler = TruePath(state)
    missed = script.run("mock://0")
    path = sampler.stop()
    assert missed == []
    _check(script, path, sampler.crashed, get_simulated_crazyflie(0))


def test_script_against_sim_cf_over_udp():
    script = _load()
    server = UdpCrazyflieServer(free_udp_port())
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        sampler = TruePath(server.sim.true_state)
        missed = script.run(server.uri)
        path = sampler.stop()
    finally:
        server.close()
        thread.join(2.0)
    assert missed == []
    _check(script, path, sampler.crashed, server.sim)
