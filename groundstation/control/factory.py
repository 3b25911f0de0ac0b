"""One entry point from a ControllerKind to a ready AxisController.

``make_axis_controller(kind, axis, options)`` designs (or loads from the disk
cache) what the controller needs and returns an object satisfying
``groundstation.control.controller.AxisController``.
"""

from __future__ import annotations

import logging

from groundstation.control.controller import AxisController, ControllerKind, ControllerOptions
from groundstation.control.lqr_tracker import window_rows_for
from groundstation.control.model import Axis, AxisModel, axis_model

logger = logging.getLogger(__name__)


def controller_model(axis: Axis | str, options: ControllerOptions) -> AxisModel:
    """The model a controller of ``axis`` is designed on: the paper's, with
    ``options.z_input_bounds`` as the z axis' input box when set."""
    a = Axis(axis)
    bounds = options.z_input_bounds if a is Axis.Z else None
    return axis_model(a, input_bounds=bounds)


def make_axis_controller(
    kind: ControllerKind | str,
    axis: Axis | str,
    options: ControllerOptions | None = None,
    *,
    lp_method: str = "auto",
) -> AxisController:
    """The controller ``kind`` for ``axis`` (x uses y's constraints and weights).

    ``lp_method`` selects the interpolation LP solver of IC/eIC: ``auto`` /
    ``exact-2d`` (closed form) or ``highs`` (general LP on a reused HiGHS model).
    """
    opts = options if options is not None else ControllerOptions()
    k = ControllerKind(kind)
    a = Axis(axis)
    model = controller_model(a, opts)
    match k:
        case ControllerKind.LQR:
            from groundstation.control.design import design_axis
            from groundstation.control.lqr_tracker import LqrTracker

            return LqrTracker(design_axis(a, opts, model=model))
        case ControllerKind.IC:
            from groundstation.control.design import design_axis
            from groundstation.control.ic import IcController

            return IcController(design_axis(a, opts, model=model), lp_method=lp_method)
        case ControllerKind.EIC:
            from groundstation.control.design import design_axis
            from groundstation.control.eic import EicController

            return EicController(design_axis(a, opts, model=model), lp_method=lp_method)
        case ControllerKind.MPC:
            from groundstation.control.mpc import build_mpc

            return build_mpc(model, opts)
        case ControllerKind.MPCMB:
            from groundstation.control.mpcmb import build_mpcmb

            return build_mpcmb(model, opts)
    raise ValueError(f"unknown controller kind {kind!r}")  # unreachable for a ControllerKind


def design_key(
    kind: ControllerKind | str, axis: Axis | str, options: ControllerOptions | None = None
) -> str:
    """The design cache key of ``kind`` on ``axis`` (hex SHA-256), without building anything:
    ``AxisDesign.key`` for LQR/IC/eIC, ``ExactBoxMpc.design_key`` for MPC/MPCMB."""
    opts = options if options is not None else ControllerOptions()
    k = ControllerKind(kind)
    model = controller_model(axis, opts)
    if k is ControllerKind.MPC:
        from groundstation.control.mpc import design_key as mpc_key

        return mpc_key(model, opts)
    if k is ControllerKind.MPCMB:
        from groundstation.control.mpcmb import design_key as mpcmb_key

        return mpcmb_key(model, opts)
    from groundstation.control.design import design_key as axis_key

    return axis_key(model, opts)


def step_limits(
    kind: ControllerKind | str, axis: Axis | str, options: ControllerOptions | None = None
) -> dict[str, float | int | str | None] | None:
    """The per-step QP limits of an MPC/MPCMB design (``StepLimits.describe``), else None."""
    opts = options if options is not None else ControllerOptions()
    k = ControllerKind(kind)
    if k not in (ControllerKind.MPC, ControllerKind.MPCMB):
        return None
    from groundstation.control.exact_mpc import step_limits as limits_of
    from groundstation.control.mpc import mpc_problem
    from groundstation.control.mpcmb import mpcmb_problem

    problem = (mpc_problem if k is ControllerKind.MPC else mpcmb_problem)(
        controller_model(axis, opts), opts
    )
    return limits_of(opts, problem).describe()


def window_rows(kind: ControllerKind | str, options: ControllerOptions | None = None) -> int:
    """Rows of the reference window ``step`` expects (row 0 = x̄_k).

    LQR, IC, eIC: ``N`` (``N + 1`` with ``PreviewWindow.NEXT``). MPC/MPCMB: the
    value their module's ``window_rows(options)`` reports if it has one, else the
    same rule.
    """
    opts = options if options is not None else ControllerOptions()
    k = ControllerKind(kind)
    if k in (ControllerKind.MPC, ControllerKind.MPCMB):
        import importlib

        module = importlib.import_module(f"groundstation.control.{k.value}")
        fn = getattr(module, "window_rows", None)
        if fn is not None:
            return int(fn(opts))
    return window_rows_for(opts.horizon, opts.preview_window)
