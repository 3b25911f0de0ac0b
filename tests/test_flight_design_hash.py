"""The controller design hash a flight log records (groundstation.flight.design_hash)."""

from __future__ import annotations

import dataclasses

from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.design import design_axis
from groundstation.control.model import Axis, WeightPreset
from groundstation.flight.design_hash import axis_design_hash, design_metadata

XYZ = (Axis.X, Axis.Y, Axis.Z)


def test_interpolating_controllers_record_the_axis_design_key():
    opts = ControllerOptions(horizon=50)
    for kind in (ControllerKind.LQR, ControllerKind.IC, ControllerKind.EIC):
        for a in XYZ:
            assert axis_design_hash(kind, a, opts) == design_axis(a, opts).key


def test_mpc_hashes_follow_every_option_and_the_kind():
    base = ControllerOptions()
    for kind in (ControllerKind.MPC, ControllerKind.MPCMB):
        h = axis_design_hash(kind, Axis.X, base)
        assert h == axis_design_hash(kind, Axis.X, ControllerOptions())  # deterministic
        assert h != axis_design_hash(kind, Axis.Z, base)
        for change in (
            {"preset": WeightPreset.PRINTED},
            {"horizon": 400},
            {"mpcmb_blocking": (1, 1, 5, 5)},
            {"mpcmb_coarse_ts": 0.1},
            {"mpcmb_tied": True},
        ):
            assert axis_design_hash(kind, Axis.X, dataclasses.replace(base, **change)) != h
    assert axis_design_hash(ControllerKind.MPC, Axis.X, base) != axis_design_hash(
        ControllerKind.MPCMB, Axis.X, base
    )


def test_controller_hash_covers_the_kind_and_the_controlled_axes():
    opts = ControllerOptions(horizon=50)
    eic = design_metadata(ControllerKind.EIC, XYZ, opts)
    ic = design_metadata(ControllerKind.IC, XYZ, opts)
    # IC and eIC share the AxisDesign (same per-axis keys) but not the controller hash.
    assert eic["design_hash_x"] == ic["design_hash_x"]
    assert eic["design_hash"] != ic["design_hash"]
    xy = design_metadata(ControllerKind.EIC, (Axis.X, Axis.Y), opts)
    assert "design_hash_z" not in xy and xy["design_hash"] != eic["design_hash"]
    # The motor-lag compensation is part of what flew: in the hash and named.
    lead = design_metadata(ControllerKind.EIC, XYZ, opts, motor_lag=(0.1259, 0.02))
    assert lead["design_hash"] != eic["design_hash"]
    assert lead["design_hash_z"] == eic["design_hash_z"]
    assert lead["motor_lag_compensation"] == "0.1259 s -> 0.02 s"
    assert design_metadata(ControllerKind.EIC, XYZ, opts, motor_lag=(0.1259, 0.01)) != lead
