"""A short closed-loop run per controller stays inside the constraints (real designs)."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.control.controller import ControllerKind, ControlStatus
from groundstation.control.model import axis_model
from groundstation.sim.runner import SimConfig, simulate
from groundstation.trajectory import lemniscate


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_planar_run_stays_inside_the_constraints(kind) -> None:
    res = simulate(
        SimConfig(controller=kind, model="planar", trajectory=lemniscate(omega=0.6, duration=3.0))
    )
    m = res.metrics
    assert m.constraint_violations == 0
    for i, axis in enumerate(res.axes):
        model = axis_model(axis)
        assert np.all(np.abs(res.u[:, i]) <= model.u_max + 1e-9)
        assert np.all(np.abs(res.state[:, i]) <= model.x_max + 1e-9)
    assert np.all((res.c >= 0.0) & (res.c <= 1.0))
    assert np.all(res.status == list(ControlStatus).index(ControlStatus.OK))
    # The run starts at the origin and moves towards the reference (y starts 1.8 m away).
    e0 = abs(res.state[0, 0, 0] - res.reference[0, 0, 0])
    e_end = abs(res.state[-1, 0, 0] - res.reference[-1, 0, 0])
    assert e0 == pytest.approx(1.8) and e_end < 0.5 * e0


@pytest.mark.parametrize("kind", [ControllerKind.EIC, ControllerKind.MPCMB])
def test_3d_run_stays_inside_the_constraints(kind) -> None:
    res = simulate(
        SimConfig(
            controller=kind, model="3d", trajectory=lemniscate(omega=0.6, duration=3.0, model="3d")
        )
    )
    assert res.metrics.constraint_violations == 0
    assert np.all(np.abs(res.command[:, :2]) <= np.radians(30) + 1e-12)
    assert res.axes[0].value == "x"
    e0 = abs(res.state[0, 0, 0] - res.reference[0, 0, 0])
    e_end = abs(res.state[-1, 0, 0] - res.reference[-1, 0, 0])
    assert e_end < 0.5 * e0
