"""The firmware's thrust meaning (groundstation.core.thrust_map) and its emulation.

The reference for the battery compensation is the closed form the firmware evaluates
(``motors.c``: the real root of the cubic fit by the formula for one real root,
``v = ∛(q + s) + ∛(q − s) + p`` with ``p = −k2/(3k3)``, ``r = k1/(3k3)``,
``q = p³ + (k2 k1 − 3 k3 (k0 − f))/(6 k3²)``, ``s = √(q² + (r − p²)³)``), written out
here independently of the module's bracketed Newton solver.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.core.command import ThrustMap
from groundstation.core.constants import PROPELLERS
from groundstation.core.thrust_map import (
    THRUST_CMD_MAX,
    THRUST_CMD_MIN,
    ThrustCommandMap,
    compensated_ratio,
    reported_thrust,
    thrust_from_voltage,
    voltage_for_thrust,
)
from groundstation.sim.onboard import MotorStage, Pid, PidGains, power_distribution
from groundstation.sim.quadrotor import Quadrotor, QuadrotorParams


def firmware_closed_form(fit, command: float, supply_v: float) -> float:
    """The firmware's compensated PWM ratio (uncapped), by its own closed form."""
    if supply_v < 2.0:
        return 0.0
    f = command / 65535.0 * fit.thrust_max
    if f < fit.thrust_min:
        return 0.0
    k0, k1, k2, k3 = fit.vmotor2thrust
    p = -k2 / (3.0 * k3)
    q = p**3 + (k2 * k1 - 3.0 * k3 * (k0 - f)) / (6.0 * k3 * k3)
    r = k1 / (3.0 * k3)
    s = math.sqrt(q * q + (r - p * p) ** 3)
    v = np.cbrt(q + s) + np.cbrt(q - s) + p
    return 65535.0 * v / supply_v


@pytest.mark.parametrize("name", sorted(PROPELLERS))
def test_compensation_equals_the_firmware_formula_on_a_grid(name):
    fit = PROPELLERS[name]
    for command in np.linspace(0.0, 65535.0, 41):
        for v in np.linspace(1.8, 4.3, 26):
            ours = compensated_ratio(fit, float(command), float(v))
            ref = firmware_closed_form(fit, float(command), float(v))
            assert ours == pytest.approx(ref, rel=1e-9, abs=1e-6), (command, v)


@pytest.mark.parametrize("name", sorted(PROPELLERS))
def test_compensation_inverts_the_plant_thrust(name):
    """Driven at the compensated ratio, a motor on the same fit gives c/65535 · f_max."""
    fit = PROPELLERS[name]
    for command in (12000.0, 30000.0, 42870.0, 60000.0):
        for v in (3.3, 3.7, 4.2):
            u = compensated_ratio(fit, command, v)
            assert thrust_from_voltage(fit, u / 65535.0 * v) == pytest.approx(
                command / 65535.0 * fit.thrust_max, rel=1e-10
            )


def test_voltage_inverse_round_trips():
    for fit in PROPELLERS.values():
        for v in np.linspace(0.8, 4.2, 35):
            f = thrust_from_voltage(fit, float(v))
            if f > 0.0:
                assert voltage_for_thrust(fit, f) == pytest.approx(v, abs=1e-9)


def test_below_the_minimum_thrust_or_two_volts_the_motor_stops():
    fit = PROPELLERS["2.1+"]
    c_min = fit.thrust_min / fit.thrust_max * 65535.0
    assert compensated_ratio(fit, c_min * 0.99, 3.7) == 0.0
    assert compensated_ratio(fit, c_min * 1.01, 3.7) > 0.0
    assert compensated_ratio(fit, 40000.0, 1.99) == 0.0


@pytest.mark.parametrize("kind", list(ThrustMap))
@pytest.mark.parametrize("scale", [1.0, 0.9, 1.1])
def test_map_inverse_round_trips(kind, scale):
    m = ThrustCommandMap(kind).with_scale(scale)
    for f in np.linspace(0.05, 0.45, 17):
        assert m.newtons_float(m.command_float(float(f))) == pytest.approx(f, rel=1e-12)
    for cmd in range(THRUST_CMD_MIN, THRUST_CMD_MAX + 1, 997):
        assert m.command(m.newtons(cmd)) == cmd


def test_calibration_scale_divides_the_expected_thrust_out():
    nominal, scaled = ThrustCommandMap(), ThrustCommandMap().with_scale(0.9)
    assert scaled.command_float(0.3) == pytest.approx(nominal.command_float(0.3 / 0.9))


def test_stock_maps_are_linear_in_thrust_with_the_firmware_thrust_max():
    assert ThrustCommandMap().command_float(0.48) == pytest.approx(65535.0)
    assert ThrustCommandMap(ThrustMap.COMPENSATED_UPGRADE).command_float(0.72) == pytest.approx(
        65535.0
    )


def _hover_motor_thrust(params: QuadrotorParams, vbat: float, command: float) -> float:
    """Steady thrust per motor of a level vehicle at battery ``vbat`` for a base ``command``."""
    stage = params.motor_stage()
    stage.supply_v = vbat
    u = stage.ratios(power_distribution(command, 0.0, 0.0, 0.0))
    return params.motor_thrust(u[0], vbat)


def test_battery_sag_matters_only_without_compensation():
    comp = QuadrotorParams()
    raw = QuadrotorParams(compensation=False)
    c = 42000.0
    f_full, f_sagged = (_hover_motor_thrust(comp, v, c) for v in (4.1, 3.5))
    assert f_full == pytest.approx(f_sagged, rel=1e-4)
    assert f_full == pytest.approx(c / 65535.0 * 0.12, rel=1e-4)  # truncation to integers
    r_full, r_sagged = (_hover_motor_thrust(raw, v, c) for v in (4.1, 3.5))
    assert r_sagged < 0.85 * r_full
    # an empty battery cannot deliver a large compensated command: the ratio is capped
    assert _hover_motor_thrust(comp, 3.0, 65535.0) < 0.95 * 0.12  # needs 3.08 V at full


def test_firmware_voltage_filter_is_the_stabilizer_low_pass():
    stage = MotorStage(PROPELLERS["2.1+"])
    assert stage.supply_v == 4.2
    for _ in range(100):
        stage.filter_voltage(3.7)
    assert stage.supply_v == pytest.approx(3.7 + 0.5 * 0.99**100, rel=1e-12)


def test_emulated_vehicle_hovers_on_the_stock_map_at_any_battery_voltage():
    """Plant and firmware together: the stock map's hover command holds height at 4.1 V and
    at 3.5 V (compensated), and sinks at 3.5 V when the firmware does not compensate."""
    p = QuadrotorParams()
    cmd = ThrustCommandMap().command_float(p.mass * p.gravity)
    drift = {}
    for comp in (True, False):
        for v in (4.1, 3.5):
            params = QuadrotorParams(compensation=comp, supply_voltage=v)
            q = Quadrotor(
                params, position=(0.0, 0.0, 1.0), noise=False, motor_thrust=p.hover_thrust()
            )
            q.set_rpyt(0.0, 0.0, 0.0, cmd)
            q.advance(1.0)
            drift[comp, v] = q.state.position[2] - 1.0
    assert abs(drift[True, 4.1]) < 2e-3 and abs(drift[True, 3.5]) < 2e-3
    assert drift[False, 3.5] < -0.1


def test_rate_pid_takes_its_derivative_on_the_measurement():
    """pid.c: a setpoint step gives no derivative kick; a measurement change does."""
    pid = Pid(PidGains(kp=0.0, ki=0.0, kd=2.0), dt=0.002)
    assert pid.update_measured(100.0, 0.0) == 0.0
    assert pid.update_measured(100.0, 1.0) == pytest.approx(-2.0 * 1.0 / 0.002)
    pid.reset(5.0)
    assert pid.update_measured(0.0, 5.0) == 0.0


@pytest.mark.parametrize("kind", [ThrustMap.COMPENSATED_21P, ThrustMap.COMPENSATED_UPGRADE])
def test_reported_pwm_gives_the_mapped_thrust_on_compensated_firmware(kind):
    """The map check's premise: the PWM a compensated firmware drives for the map's command,
    read back through the propellers' fit, is the thrust the map expected (to the PWM's
    integer rounding), at any battery voltage."""
    cmap = ThrustCommandMap(kind)
    fit = PROPELLERS["upgrade" if kind is ThrustMap.COMPENSATED_UPGRADE else "2.1+"]
    for thrust in (0.1, 0.3, 0.4):
        c = cmap.command(thrust)
        for v in (3.5, 3.9, 4.2):
            pwm = round(compensated_ratio(fit, c, v))
            assert reported_thrust(kind, (pwm,) * 4, v) == pytest.approx(cmap.newtons(c), rel=2e-4)
    # Firmware without compensation drives the command itself: off by more than 5 % except
    # near hover at a rested battery, where the two meanings cross.
    c = cmap.command(0.1)
    assert abs(reported_thrust(kind, (c,) * 4, 3.7) / cmap.newtons(c) - 1.0) > 0.05
