"""AxisDesign: everything IC, eIC and the LQR tracker need for one axis, computed once.

For each gain level ``j ∈ {h, m, l}`` (weights from the preset, docs/control.md#weight-presets):
the DARE design ``K_j, P_j, A_Kj, G_j``; the preview gains
``L_j,i = G_j (A_Kjᵀ)ⁱ Q_j`` (i = 0..N-1) and the setpoint gain
``L_j,sp = G_j (I - A_Kjᵀ)⁻¹ Q_j``; and the maximal positively invariant set
``Ω_j`` of ``e⁺ = A_Kj e`` under the state box and ``u_lo ≤ -K_j e ≤ u_hi``
(Gilbert & Tan, minimal H-representation).

Designs are kept in the design cache (``groundstation.control.design_cache``: arrays and
JSON, verified against their content hash, never code), keyed by a SHA-256 of the model
matrices, bounds, weights, N, ``DESIGN_VERSION`` and the library versions.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from groundstation.control import design_cache
from groundstation.control.controller import ControllerOptions
from groundstation.control.interruptible import checkpoint
from groundstation.control.invariant import closed_loop_constraints, max_positively_invariant_set
from groundstation.control.lqr import LqrDesign, lqr, preview_gains, setpoint_gain
from groundstation.control.model import Axis, AxisModel, GainLevel, Weights, axis_model, weights
from groundstation.control.polytope import Polytope
from groundstation.core.errors import UserInputError

logger = logging.getLogger(__name__)

DESIGN_VERSION = "axis-design-3"
"""Bump when anything computed here changes: it invalidates every cached design."""


@dataclass(frozen=True)
class LevelDesign:
    """One gain level: LQR, its invariant set and its tracking gains."""

    level: GainLevel
    weights: Weights
    lqr: LqrDesign
    omega: Polytope  # Ω_j in error coordinates e = x - x̄ [m, m/s], minimal H-rep
    preview: NDArray[np.float64] = field(repr=False)  # (N, 2) L_i, row i multiplies x̄_{k+i}
    setpoint: NDArray[np.float64] = field(repr=False)  # (2,) L_sp
    lqr_time_s: float  # DARE + preview + setpoint gains [s]
    set_time_s: float  # Gilbert–Tan [s]

    @property
    def K(self) -> NDArray[np.float64]:
        """(2,) u = -K x."""
        return self.lqr.gain


@dataclass(frozen=True)
class AxisDesign:
    """The offline design of one axis for the interpolating controllers and the tracker."""

    axis: Axis
    model: AxisModel
    options: ControllerOptions
    levels: dict[GainLevel, LevelDesign]
    key: str  # cache key (hex SHA-256)
    total_time_s: float  # [s] to compute (not to load)
    from_cache: bool = False

    def __getitem__(self, level: GainLevel | str) -> LevelDesign:
        return self.levels[GainLevel(level)]

    @property
    def high(self) -> LevelDesign:
        return self.levels[GainLevel.HIGH]

    @property
    def medium(self) -> LevelDesign:
        return self.levels[GainLevel.MEDIUM]

    @property
    def low(self) -> LevelDesign:
        return self.levels[GainLevel.LOW]


def design_inputs(model: AxisModel, options: ControllerOptions) -> dict[str, object]:
    """Everything the design depends on (the preview window convention does not)."""
    return {
        "version": DESIGN_VERSION,
        "axis": model.axis.value,
        "A": model.A,
        "B": model.B,
        "x_max": model.x_max,
        "u_max": model.u_max,
        # only an asymmetric box adds a key: the paper's designs keep their hashes
        **({} if model.symmetric else {"u_min": model.u_lo}),
        "Ts": model.Ts,
        "weights": {
            level.value: {"Q": w.Q, "R": w.R}
            for level in GainLevel
            for w in (weights(options.preset, model.axis, level),)
        },
        "horizon": int(options.horizon),
    }


def design_key(model: AxisModel, options: ControllerOptions) -> str:
    """The design cache key (hex SHA-256) of everything the design depends on."""
    return design_cache.content_key(f"design-{model.axis.value}", design_inputs(model, options))


_LEVEL_ARRAYS = ("K", "P", "A_K", "G", "Q", "R")


def _to_entry(
    design: AxisDesign,
) -> tuple[dict[str, NDArray[np.float64]], dict[str, design_cache.JsonValue]]:
    arrays: dict[str, NDArray[np.float64]] = {}
    meta: dict[str, design_cache.JsonValue] = {"total_time_s": design.total_time_s}
    for level, lv in design.levels.items():
        p = level.value
        for name in _LEVEL_ARRAYS:
            arrays[f"{p}.{name}"] = getattr(lv.lqr, name)
        arrays[f"{p}.omega.F"] = lv.omega.F
        arrays[f"{p}.omega.g"] = lv.omega.g
        arrays[f"{p}.omega.vertices"] = lv.omega.vertices()
        arrays[f"{p}.preview"] = lv.preview
        arrays[f"{p}.setpoint"] = lv.setpoint
        meta[f"{p}.lqr_time_s"] = lv.lqr_time_s
        meta[f"{p}.set_time_s"] = lv.set_time_s
    return arrays, meta


def _from_entry(
    model: AxisModel, options: ControllerOptions, key: str, entry: design_cache.CachedDesign
) -> AxisDesign:
    a = entry.arrays

    def seconds(name: str) -> float:
        value = entry.meta[name]
        if not isinstance(value, float | int):
            raise TypeError(f"{name} is not a number")
        return float(value)

    levels = {}
    for level in GainLevel:
        p = level.value
        lqr_design = LqrDesign(**{name: a[f"{p}.{name}"] for name in _LEVEL_ARRAYS})
        omega = Polytope._with_vertices(
            a[f"{p}.omega.F"], a[f"{p}.omega.g"], a[f"{p}.omega.vertices"]
        )
        levels[level] = LevelDesign(
            level=level,
            weights=weights(options.preset, model.axis, level),
            lqr=lqr_design,
            omega=omega,
            preview=a[f"{p}.preview"],
            setpoint=a[f"{p}.setpoint"],
            lqr_time_s=seconds(f"{p}.lqr_time_s"),
            set_time_s=seconds(f"{p}.set_time_s"),
        )
    return AxisDesign(
        axis=model.axis,
        model=model,
        options=options,
        levels=levels,
        key=key,
        total_time_s=seconds("total_time_s"),
        from_cache=True,
    )


def compute_level(model: AxisModel, w: Weights, level: GainLevel, horizon: int) -> LevelDesign:
    """LQR, gains and Ω for one level (no cache)."""
    checkpoint()
    t0 = time.perf_counter()
    d = lqr(model.A, model.B, w.Q, w.R)
    L = preview_gains(d, horizon)
    Lsp = setpoint_gain(d)
    t1 = time.perf_counter()
    checkpoint()
    X = closed_loop_constraints(K=d.K, x_max=model.x_max, u_max=model.u_hi, u_min=model.u_lo)
    omega = max_positively_invariant_set(d.A_K, X)
    omega.vertices()  # computed now so that the cached design carries them
    t2 = time.perf_counter()
    for arr in (L, Lsp):
        arr.setflags(write=False)
    return LevelDesign(
        level=level,
        weights=w,
        lqr=d,
        omega=omega,
        preview=L,
        setpoint=Lsp,
        lqr_time_s=t1 - t0,
        set_time_s=t2 - t1,
    )


def compute_axis_design(model: AxisModel, options: ControllerOptions) -> AxisDesign:
    """The three levels of one axis (no cache)."""
    import scipy.linalg  # noqa: F401  imported here so that no set's time includes the import
    import scipy.optimize  # noqa: F401

    t0 = time.perf_counter()
    levels = {
        level: compute_level(
            model, weights(options.preset, model.axis, level), level, options.horizon
        )
        for level in GainLevel
    }
    return AxisDesign(
        axis=model.axis,
        model=model,
        options=options,
        levels=levels,
        key=design_key(model, options),
        total_time_s=time.perf_counter() - t0,
    )


def design_axis(
    axis: Axis | str,
    options: ControllerOptions | None = None,
    *,
    model: AxisModel | None = None,
    use_cache: bool = True,
    directory: Path | None = None,
) -> AxisDesign:
    """The design of one axis: loaded from the design cache if present, else computed and
    stored (``directory`` overrides ``$GROUNDSTATION_CACHE_DIR``). ``model`` defaults to
    the paper's, with ``options.z_input_bounds`` as the z axis' input box when set.

    A cache entry that is missing, untrusted, corrupt or tampered with is recomputed
    (logged as a warning; ``groundstation.control.design_cache``).
    """
    opts = options if options is not None else ControllerOptions()
    if int(opts.horizon) < 1:
        raise UserInputError(
            f"controller horizon {opts.horizon} is not a positive number of samples; "
            "use e.g. 800 (8 s at Ts = 0.01 s)"
        )
    a = Axis(axis)
    bounds = opts.z_input_bounds if a is Axis.Z else None
    m = model if model is not None else axis_model(a, input_bounds=bounds)
    key = design_key(m, opts)
    if not use_cache:
        return compute_axis_design(m, opts)
    kind = f"design-{m.axis.value}"
    entry = design_cache.load(kind, key, directory)
    if entry is not None:
        try:
            design = _from_entry(m, opts, key, entry)
            logger.debug("design %s loaded from the cache", m.axis.value)
            return design
        except (KeyError, TypeError, ValueError) as exc:  # a well-formed entry of another layout
            logger.warning("design cache entry %s incomplete (%s); recomputing", key[:32], exc)
    design = compute_axis_design(m, opts)
    arrays, meta = _to_entry(design)
    design_cache.store(kind, key, arrays, meta, directory)
    return design
