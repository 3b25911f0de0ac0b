"""Which controller design flew: a hash per axis, one for the whole controller, and the
MPC's per-step QP limits.

Every axis controller is built from a design addressed in the design cache by its key
(:func:`~groundstation.control.factory.design_key`): a SHA-256 of everything the design
depends on (model matrices, bounds, weights, N, for MPC/MPCMB the stage problem, every
controller option and the per-step QP limits with the caps they give) and of the versions of
groundstation, numpy, scipy and daqp. The flight log records exactly that key per axis; the
controller hash combines the kind and the per-axis keys of the controlled axes.
"""

from __future__ import annotations

import hashlib
import json
import logging

from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.control.factory import design_key, step_limits
from groundstation.control.model import Axis

logger = logging.getLogger(__name__)


def axis_design_hash(
    kind: ControllerKind | str, axis: Axis | str, options: ControllerOptions
) -> str:
    """Hex SHA-256 identifying the offline design of ``kind`` on ``axis`` (its cache key,
    computed from the inputs; no design is run)."""
    return design_key(kind, axis, options)


def design_metadata(
    kind: ControllerKind | str,
    axes: tuple[Axis, ...],
    options: ControllerOptions,
    *,
    latency_s: float | str = 0.0,
    latency_auto: bool = False,
    motor_lag: tuple[float, float] | None = None,
) -> dict[str, str]:
    """Log metadata: ``design_hash`` (the controller), ``design_hash_<axis>`` per axis,
    ``latency_s`` (the compensated input delay [s]) and, for MPC/MPCMB, ``qp_limits_<axis>``
    (JSON: budget, explicit limit, cost model, caps). A nonzero ``latency_s`` enters the
    controller hash (the offline designs do not depend on it); 0 leaves the hash as without
    compensation. ``latency_s = "auto"`` (not estimated yet) enters as ``auto``; an estimated
    value (``latency_auto``) as ``auto`` and the value used, and ``latency_mode`` is
    ``auto``. ``motor_lag`` = (τ_m, τ_d) [s], the thrust mode's motor-lag compensation when
    it is on, enters the hash and ``motor_lag_compensation``
    (docs/plants.md#motor-lag-compensation)."""
    k = ControllerKind(kind)
    per_axis = {a.value: axis_design_hash(k, a, options) for a in axes}
    h = hashlib.sha256(k.value.encode())
    for name, key in per_axis.items():
        h.update(f"|{name}:{key}".encode())
    if latency_s == "auto":
        h.update(b"|latency_s:auto")
        out = {"latency_s": "auto", "latency_mode": "auto"}
    elif latency_auto:
        h.update(f"|latency_s:auto:{float(latency_s)!r}".encode())
        out = {"latency_s": f"{float(latency_s):g}", "latency_mode": "auto"}
    else:
        if latency_s:
            h.update(f"|latency_s:{float(latency_s)!r}".encode())
        out = {"latency_s": f"{float(latency_s):g}"}
    if motor_lag is not None:
        tau, target = (float(v) for v in motor_lag)
        h.update(f"|motor_lag:{tau!r}:{target!r}".encode())
        out["motor_lag_compensation"] = f"{tau:g} s -> {target:g} s"
    out = {"design_hash": h.hexdigest(), **out}
    out.update({f"design_hash_{name}": key for name, key in per_axis.items()})
    for a in axes:
        limits = step_limits(k, a, options)
        if limits is not None:
            out[f"qp_limits_{a.value}"] = json.dumps(limits, sort_keys=True)
    return out
