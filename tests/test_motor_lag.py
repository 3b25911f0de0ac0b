"""The motor-lag compensation is exact on its model: lead + first-order lag = the desired
thrust through the target lag (dead-beat for a zero target), and it never winds up."""

import math

import numpy as np
import pytest

from groundstation.control.motor_lag import MotorLagCompensator, lead_gain

TS = 0.01
TAU = 0.1259  # the stock plant's identified lag


def _fly(comp: MotorLagCompensator, desired, f_max: float):
    """The lag plant sampled exactly (zero-order hold): F_{k+1} = a F_k + (1 − a) u_k."""
    a = math.exp(-TS / comp.tau_s)
    f, out, sent = 0.0, [], []
    for T in desired:
        u = comp.command(T, f_max)
        assert comp.thrust_n == pytest.approx(a * f + (1.0 - a) * u, abs=1e-15)
        f = a * f + (1.0 - a) * u
        out.append(f)
        sent.append(u)
    return np.array(out), np.array(sent)


@pytest.mark.parametrize("target", [0.0, 0.02, 0.05])
def test_lead_and_lag_give_the_desired_thrust_through_the_target_lag(target):
    k = np.arange(200)
    desired = 0.2 + 0.5 * k * TS  # a ramp from 0.2 N at 0.5 N/s
    thrust, _ = _fly(MotorLagCompensator(TAU, target, TS), desired, f_max=10.0)
    b = math.exp(-TS / target) if target > 0.0 else 0.0
    expected, f = [], 0.0
    for T in desired:
        f = b * f + (1.0 - b) * T
        expected.append(f)
    np.testing.assert_allclose(thrust, expected, rtol=0, atol=1e-12)
    if target == 0.0:  # dead-beat: each command's thrust is reached one period later
        np.testing.assert_allclose(thrust, desired, rtol=0, atol=1e-12)


def test_clipped_commands_stay_within_the_limits_and_do_not_wind_up():
    comp = MotorLagCompensator(TAU, 0.02, TS)
    desired = np.r_[np.full(50, 0.6), np.full(100, 0.3)]  # a step above the 0.44 N ceiling
    thrust, sent = _fly(comp, desired, f_max=0.44)
    assert sent.min() >= 0.0 and sent.max() <= 0.44
    assert thrust.max() < 0.44
    # once the desired thrust is reachable again the model is the plant: no windup, it settles
    assert thrust[-1] == pytest.approx(0.3, abs=1e-6)
    assert lead_gain(TAU, TAU, TS) == pytest.approx(1.0)  # target = lag: commands unchanged
    with pytest.raises(ValueError):
        lead_gain(0.05, 0.1, TS)
