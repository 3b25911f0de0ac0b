"""Several simulated vehicles in one world, flown by cflib's own Swarm."""

from __future__ import annotations

import threading
import time

import pytest
from cflib.crazyflie.swarm import Swarm

from groundstation.drivers.mock import get_simulated_crazyflie, register_mock_driver

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

register_mock_driver()

URIS = ["mock://60?x=0&y=0", "mock://61?x=1&y=-0.5"]
TARGETS = {60: 0.5, 61: 0.8}


def _hop(scf, z: float) -> None:  # noqa: ANN001
    """Take off to z, hold, land (z-distance setpoints at 100 Hz, real time)."""
    cmd = scf.cf.commander
    for zz, seconds in ((z, 2.5), (0.05, 1.5)):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            cmd.send_zdistance_setpoint(0.0, 0.0, 0.0, zz)
            time.sleep(0.01)
    cmd.send_stop_setpoint()


def test_two_vehicle_swarm_flight():
    with Swarm(URIS) as swarm:
        sims = {n: get_simulated_crazyflie(n) for n in TARGETS}
        assert sims[60] is not sims[61]
        starts = {n: sims[n].true_state().position.copy() for n in TARGETS}
        peaks = dict.fromkeys(TARGETS, 0.0)
        done = threading.Event()

        def sample() -> None:  # the true heights while the swarm flies
            while not done.wait(0.02):
                for n, sim in sims.items():
                    peaks[n] = max(peaks[n], float(sim.true_state().position[2]))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        swarm.parallel_safe(_hop, args_dict={URIS[0]: [0.5], URIS[1]: [0.8]})
        done.set()
        sampler.join(1.0)
        ends = {n: sims[n].true_state() for n in TARGETS}
    assert starts[60][:2] == pytest.approx([0.0, 0.0])
    assert starts[61][:2] == pytest.approx([1.0, -0.5])
    for n, z in TARGETS.items():
        # each to its own height (0.3 m apart): the firmware's z loop overshoots a climb by
        # up to 0.1 m with the identified 0.13 s motor lag (docs/plants.md)
        assert peaks[n] == pytest.approx(z, abs=0.12)
        assert ends[n].position[:2] == pytest.approx(starts[n][:2], abs=0.15)
        assert ends[n].position[2] < 0.1


def _lockstep_pair_hover(together: bool) -> tuple[list, list[int]]:
    """Two lock-step vehicles hovering 1 s (z-distance, 100 Hz, a 10 ms pose block each):
    their true states and the pose samples cflib delivered."""
    from contextlib import ExitStack

    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    from mock_helpers import pose_config

    from groundstation.drivers.mock import get_clock, sleep_until_together

    numbers = (70, 71)
    with ExitStack() as stack:
        links, counts = [], [0, 0]
        for i, n in enumerate(numbers):
            scf = stack.enter_context(
                SyncCrazyflie(f"mock://{n}?lockstep=1&seed={n}&x={i}", cf=Crazyflie())
            )
            lc = pose_config()
            lc.data_received_cb.add_callback(lambda *_, i=i: counts.__setitem__(i, counts[i] + 1))
            scf.cf.log.add_config(lc)
            lc.start()
            links.append((scf.cf.commander, get_clock(n)))
        clocks = [c for _, c in links]
        for _ in range(100):
            for commander, _ in links:
                commander.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.4)
            if together:
                sleep_until_together(clocks, clocks[0].now() + 0.01)
            else:
                for clock in clocks:
                    clock.sleep_until(clock.now() + 0.01)
        states = [get_simulated_crazyflie(n).true_state() for n in numbers]
        return states, list(counts)


def test_sleep_until_together_steps_each_vehicle_as_its_own_clock_would():
    one_by_one, counts_1 = _lockstep_pair_hover(together=False)
    together, counts_2 = _lockstep_pair_hover(together=True)
    for a, b in zip(one_by_one, together, strict=True):
        assert a.t == b.t
        assert list(a.position) == list(b.position)  # bit-identical
        assert list(a.quaternion) == list(b.quaternion)
    assert together[0].position[2] > 0.1 and together[1].position[0] == pytest.approx(1.0, abs=0.1)
    assert counts_1 == counts_2 and min(counts_2) >= 95  # every sample consumed
