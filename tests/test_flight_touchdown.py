"""The landing's descent ends at half the cutoff height, inside the z axis's state box.

A descent to the floor itself puts the reference on the box's lower edge (height 0): the
MPC's unconstrained plan then overshoots below it and every preview window that sees the
touchdown (the last seconds of the track, the whole landing) needs the full
state-constrained QP. Checked in closed loop on the z axis model along the hover
mission's plan, with the cutoff as shipped and, as the contrast, with a cutoff of 0 (the
descent then does end on the floor).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from groundstation.control.controller import ControllerKind, ControllerOptions, ControlStatus
from groundstation.control.diagnostics import QpStage
from groundstation.control.factory import make_axis_controller
from groundstation.control.model import Axis, axis_model
from groundstation.flight.phases import Phase, mission_plan, touchdown_height
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
HOVER = load_mission(ROOT / "missions" / "hover.toml")


def _stages_from_track_to_touchdown(mission) -> tuple[list[QpStage], float]:
    """QP stages of the z MPC in closed loop on the axis model, from the track's first
    sample to the end of the plan, and the plan's last height."""
    ctrl = make_axis_controller(ControllerKind.MPC, Axis.Z, ControllerOptions())
    plan = mission_plan(mission, np.zeros(3), ctrl.window_rows)
    model = axis_model(Axis.Z)
    k0 = plan.phase_start(Phase.TRACK)
    x = np.array(plan.window(2, k0)[0])
    stages = []
    for k in range(k0, plan.length):
        out = ctrl.step(x, plan.window(2, k))
        assert out.status is ControlStatus.OK
        stages.append(out.qp.stage)
        x = model.A @ x + model.B[:, 0] * out.u
    return stages, float(plan.positions[-1, 2])


def test_touchdown_is_half_the_cutoff_and_the_mpc_needs_no_qp_on_the_way() -> None:
    stages, last = _stages_from_track_to_touchdown(HOVER)
    assert last == pytest.approx(touchdown_height(HOVER)) == pytest.approx(0.025)
    assert set(stages) == {QpStage.UNCONSTRAINED}


def test_a_descent_to_the_floor_wakes_the_state_box() -> None:
    floor = dataclasses.replace(
        HOVER, landing=dataclasses.replace(HOVER.landing, cutoff_height_m=0.0)
    )
    stages, last = _stages_from_track_to_touchdown(floor)
    assert last == 0.0
    full = sum(s is QpStage.FULL for s in stages)
    assert full > len(stages) // 4  # the touchdown's preview: several seconds of steps
