"""Which controller design flew: a hash per axis, and one for the whole controller.

IC, eIC and the LQR tracker are built from an
:class:`~groundstation.control.design.AxisDesign`, whose ``key`` is the
SHA-256 of everything the design depends on
(:func:`~groundstation.control.design.design_key`: model matrices, bounds,
weights of every gain level, N, the design version); the flight log records
exactly that key. MPC and MPCMB have no stored design object; their key is
the SHA-256 of ``(kind, axis model, ControllerOptions)``, the inputs their
offline design is built from. The controller hash combines the kind and the
per-axis keys of the controlled axes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from enum import Enum

import numpy as np

from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.model import Axis, axis_model

logger = logging.getLogger(__name__)

OPTIONS_HASH_VERSION = "controller-options-1"
"""Bump when the MPC/MPCMB key below changes what it hashes."""


def _options_json(options: ControllerOptions) -> str:
    def plain(v: object) -> object:
        if isinstance(v, Enum):
            return v.value
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        return v

    fields = {f.name: plain(getattr(options, f.name)) for f in dataclasses.fields(options)}
    return json.dumps(fields, sort_keys=True)


def axis_design_hash(
    kind: ControllerKind | str, axis: Axis | str, options: ControllerOptions
) -> str:
    """Hex SHA-256 identifying the offline design of ``kind`` on ``axis``.

    LQR/IC/eIC: ``AxisDesign.key`` (computed from the inputs, no design is run).
    MPC/MPCMB: SHA-256 of the kind, the axis model (A, B, bounds, Ts) and every
    ControllerOptions field.
    """
    k = ControllerKind(kind)
    model = axis_model(Axis(axis))
    if k in (ControllerKind.LQR, ControllerKind.IC, ControllerKind.EIC):
        from groundstation.control.design import design_key

        return design_key(model, options)
    h = hashlib.sha256()
    h.update(OPTIONS_HASH_VERSION.encode())
    h.update(k.value.encode())
    h.update(model.axis.value.encode())
    for arr in (model.A, model.B, model.x_max, np.array([model.u_max, model.Ts])):
        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    h.update(_options_json(options).encode())
    return h.hexdigest()


def design_metadata(
    kind: ControllerKind | str, axes: tuple[Axis, ...], options: ControllerOptions
) -> dict[str, str]:
    """Log metadata: ``design_hash`` (the controller) and ``design_hash_<axis>`` per axis."""
    k = ControllerKind(kind)
    per_axis = {a.value: axis_design_hash(k, a, options) for a in axes}
    h = hashlib.sha256(k.value.encode())
    for name, key in per_axis.items():
        h.update(f"|{name}:{key}".encode())
    out = {"design_hash": h.hexdigest()}
    out.update({f"design_hash_{name}": key for name, key in per_axis.items()})
    return out
