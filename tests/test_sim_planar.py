"""Planar plant: what it must conserve, and its attitude autopilot."""

from __future__ import annotations

import math

import pytest

from groundstation.sim.planar import PlanarParams, PlanarState, advance

P = PlanarParams()


def test_hover_is_an_equilibrium() -> None:
    s = PlanarState.at_axis_origin()
    for _ in range(500):  # 5 s
        s = advance(s, roll_ref=0.0, thrust=P.mass * P.g, params=P)
    assert s.y == 0.0 and s.phi == 0.0
    assert s.z == pytest.approx(1.25, abs=1e-12)
    assert s.vz == pytest.approx(0.0, abs=1e-12)


def test_free_fall_is_exact() -> None:
    # RK4 integrates polynomial trajectories of degree <= 4 exactly: z = z0 + v0 t - g t²/2.
    s = PlanarState(y=0.3, z=2.0, phi=0.0, vy=0.5, vz=1.0, phi_rate=0.0)
    for _ in range(50):  # 0.5 s
        s = advance(s, roll_ref=0.0, thrust=0.0, params=P)
    t = 0.5
    assert s.z == pytest.approx(2.0 + 1.0 * t - 0.5 * P.g * t * t, abs=1e-12)
    assert s.vz == pytest.approx(1.0 - P.g * t, abs=1e-12)
    assert s.y == pytest.approx(0.3 + 0.5 * t, abs=1e-12)


def test_constant_tilt_with_compensated_thrust_gives_the_cascade_acceleration() -> None:
    # Hold φ = φ̄ exactly (start there, at rest): ÿ = -(F/m) sin φ, z̈ = (F/m) cos φ - g.
    phi = 0.2
    s = PlanarState(y=0.0, z=1.25, phi=phi, vy=0.0, vz=0.0, phi_rate=0.0)
    F = P.mass * P.g / math.cos(phi)
    s1 = advance(s, roll_ref=phi, thrust=F, params=P)
    assert s1.phi == pytest.approx(phi, abs=1e-12)
    assert s1.vy == pytest.approx(-P.g * math.tan(phi) * 0.01, rel=1e-9)
    assert s1.vz == pytest.approx(0.0, abs=1e-12)


def test_autopilot_tracks_a_roll_step_within_torque_limit() -> None:
    s = PlanarState.at_axis_origin()
    ref = math.radians(10.0)
    peak = 0.0
    for _ in range(30):  # 0.3 s
        s = advance(s, roll_ref=ref, thrust=P.mass * P.g, params=P)
        peak = max(peak, s.phi)
        assert abs(s.torque) <= P.torque_max + 1e-15
    # Linearised loop: ω_n = sqrt(Kp/J) ≈ 112 rad/s, ζ ≈ 0.56: settles in ~0.1 s.
    assert s.phi == pytest.approx(ref, abs=math.radians(0.2))
    assert peak < 1.3 * ref
