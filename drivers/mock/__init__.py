"""The simulated Crazyflie: a mock CRTP link below cflib, and the same device over UDP.

Use ``register_mock_driver()`` once, then any cflib code can open ``mock://N?…``.
"""

from drivers.mock.link import (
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
]
