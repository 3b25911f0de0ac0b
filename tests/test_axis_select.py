"""Alternative designs of an axis (groundstation.axis_pool): designed before the flight,
selected between steps without designing, serial and in the process pool."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from groundstation.axis_pool import make_axis_set
from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.model import Axis

OPTS = replace(ControllerOptions(), horizon=40)
NARROW = replace(OPTS, z_input_bounds=(-1.0, 1.0))


@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "pool"])
def test_select_switches_the_z_design_from_the_next_step(parallel):
    axes = (Axis.X, Axis.Z)
    refs = {a: np.zeros((200, 2)) for a in axes}
    states = np.array([[0.5, 0.0], [0.8, 0.0]])  # far from the reference: both saturate
    with make_axis_set(
        ControllerKind.LQR,
        axes,
        OPTS,
        refs,
        parallel=parallel,
        alternatives={Axis.Z: (NARROW,)},
    ) as aset:
        assert aset.choices(Axis.Z) == (OPTS, NARROW) and aset.choices(Axis.X) == (OPTS,)
        before = aset.step(states, 0)
        assert before[1].u == pytest.approx(-5.0)
        aset.select(Axis.Z, 1)
        after = aset.step(states, 0)
        assert after[1].u == pytest.approx(-1.0) and after[0].u == before[0].u
        aset.select(Axis.Z, 0)
        assert aset.step(states, 0)[1].u == pytest.approx(-5.0)
