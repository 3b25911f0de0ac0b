"""Clocks for the simulated Crazyflie, each with exactly ``now()`` and ``sleep_until(t)``.

Both count simulated seconds since the simulated Crazyflie booted (at connect).

- :class:`LockstepClock` (``lockstep=1``): ``sleep_until(t)`` advances the
  simulation to ``t``, emits the log packets due, and returns once cflib's
  incoming thread has consumed them (the driver's ``receive_packet`` is
  waiting again on an empty queue): deterministic and faster than real time.
- :func:`sleep_until_together` steps several lock-step vehicles of one world to the
  same time (each as its own ``sleep_until`` would).
- :class:`SimWallClock` (real time): ``now()`` is the simulation's wall-clock
  time base and ``sleep_until`` sleeps until then.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from groundstation.drivers.mock.engine import SimEngine

logger = logging.getLogger(__name__)


class LockstepClock:
    """Simulated time that moves only when the ground station sleeps."""

    def __init__(self, engine: SimEngine) -> None:
        self._engine = engine

    def now(self) -> float:
        """Simulated time [s] since boot."""
        return self._engine.sim.t

    def sleep_until(self, t: float) -> None:
        """Advance the simulation to ``t`` [s] and wait until cflib has processed its packets."""
        if t > self._engine.sim.t:
            self._engine.advance(t)


def sleep_until_together(clocks: Sequence[LockstepClock], t: float) -> None:
    """``sleep_until(t)`` on several lock-step vehicles at once: every simulation advances
    first, then the call waits until cflib has consumed each one's packets. The same as
    calling each clock's ``sleep_until(t)`` in turn, but cflib's threads of all vehicles
    work meanwhile instead of one after another."""
    engines = [c._engine for c in clocks if t > c._engine.sim.t]
    for engine in engines:
        engine.advance(t, wait=False)
    for engine in engines:
        engine.wait_drained()


class SimWallClock:
    """Real-time clock aligned with the simulation's time base."""

    def __init__(self, engine: SimEngine) -> None:
        self._engine = engine

    def now(self) -> float:
        return self._engine.wall_sim_time()

    def sleep_until(self, t: float) -> None:
        dt = t - self.now()
        if dt > 0.0:
            time.sleep(dt)
