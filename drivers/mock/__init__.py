"""The simulated Crazyflie: a mock CRTP link below cflib, and the same device over UDP.

Use ``register_mock_driver()`` once, then any cflib code can open ``mock://N?…``
(URI parameters in :mod:`groundstation.drivers.mock.faults`). Each connect boots a fresh
simulated Crazyflie; after connecting, ``get_simulated_crazyflie(N)`` is it
(``.true_state()``, ``.quad``, ``.battery``, ``.supervisor``) and
``get_clock(N)`` its clock (``now()``, ``sleep_until(t)``; lock-step with
``lockstep=1``). In lock-step nothing moves between ``sleep_until`` calls: wait
for anything simulated (estimator convergence, log data) through that clock,
e.g. with :func:`groundstation.drivers.connect.wait_for_estimator`;
``sleep_until_together(clocks, t)`` steps several lock-step vehicles at once.
``groundstation sim-cf`` serves the same device over UDP
(:mod:`groundstation.drivers.mock.udp_server`); ``python -m benchmarks mock_link`` prints
its speed.
"""

from groundstation.drivers.mock.clock import sleep_until_together
from groundstation.drivers.mock.link import (
    MockDriver,
    clock_for_uri,
    get_clock,
    get_device,
    get_simulated_crazyflie,
    register_mock_driver,
)

__all__ = [
    "MockDriver",
    "clock_for_uri",
    "get_clock",
    "get_device",
    "get_simulated_crazyflie",
    "register_mock_driver",
    "sleep_until_together",
]
