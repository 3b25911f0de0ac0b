"""The generated C built for the host (a shared library) and stepped from Python (ctypes).

``build_host_library(src_dir)`` compiles ``gsic.c``, ``gsic_data.c`` and
``gsic_mission.c`` with the host ``gcc`` (C99, ``-O2 -ffp-contract=off
-fno-math-errno``: IEEE single precision, nothing fused but the explicit
``fmaf``), the flags the MCU build uses too, so both give the same bits.
``HostController`` wraps the library behind the AxisController protocol (a
closed loop can run it through ``simulate(factory=…)``).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from groundstation.control.controller import (
    ControllerKind,
    ControllerOptions,
    ControlOutput,
    ControlStatus,
    EicBranch,
)
from groundstation.control.model import Axis
from groundstation.core.errors import UserInputError

C_FLAGS = (
    "-std=c99",
    "-O2",
    "-ffp-contract=off",
    "-fno-math-errno",
    "-Wall",
    "-Wextra",
    "-Wdouble-promotion",
    "-Werror",
)
"""Flags shared by the host and the MCU builds (besides the target's own)."""
SOURCES = ("gsic.c", "gsic_data.c", "gsic_mission.c")

BRANCHES = {
    1: EicBranch.HIGH,
    2: EicBranch.MEDIUM_HIGH,
    3: EicBranch.LOW_MEDIUM,
    4: EicBranch.LOW_HIGH,
    5: EicBranch.OUTSIDE,
}
_AXIS_INDEX = {Axis.X: 0, Axis.Y: 1, Axis.Z: 2}


class Output(ctypes.Structure):
    _fields_ = [
        ("u", ctypes.c_float),
        ("c", ctypes.c_float),
        ("branch", ctypes.c_uint8),
        ("status", ctypes.c_uint8),
    ]


class AttitudeThrust(ctypes.Structure):
    _fields_ = [("roll", ctypes.c_float), ("pitch", ctypes.c_float), ("thrust", ctypes.c_float)]


class Trajectory(ctypes.Structure):
    _fields_ = [
        ("pieces", ctypes.c_void_p),
        ("n_pieces", ctypes.c_int32),
        ("samples_per_piece", ctypes.c_int32),
        ("steps", ctypes.c_int32),
    ]


def build_host_library(src_dir: Path, out: Path | None = None) -> Path:
    """Compile the export's C into a shared library; returns its path."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise UserInputError("no host C compiler (gcc) found; install gcc to build the check")
    lib = out if out is not None else src_dir / "libgsic.so"
    cmd = [cc, *C_FLAGS, "-fPIC", "-shared", "-o", str(lib)]
    cmd += [str(src_dir / s) for s in SOURCES] + ["-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if res.returncode != 0:
        raise RuntimeError(f"host build failed:\n{' '.join(cmd)}\n{res.stderr}")
    return lib


@dataclass
class HostLibrary:
    """ctypes bindings of one built library."""

    path: Path

    def __post_init__(self) -> None:
        lib = ctypes.CDLL(str(self.path))
        f = ctypes.POINTER(ctypes.c_float)
        lib.gsic_preview_window.argtypes = [ctypes.c_int, f, f, f]
        lib.gsic_axis_step.argtypes = [
            ctypes.c_int,
            f,
            f,
            ctypes.c_float,
            ctypes.c_float,
            ctypes.POINTER(Output),
        ]
        lib.gsic_trajectory_init.argtypes = [
            ctypes.POINTER(Trajectory),
            ctypes.c_void_p,
            ctypes.c_int32,
            ctypes.c_int32,
        ]
        lib.gsic_trajectory_init.restype = ctypes.c_int
        lib.gsic_reference.argtypes = [ctypes.POINTER(Trajectory), ctypes.c_int, ctypes.c_int32, f]
        lib.gsic_preview_trajectory.argtypes = [
            ctypes.POINTER(Trajectory),
            ctypes.c_int,
            ctypes.c_int32,
            f,
            f,
            f,
        ]
        lib.gsic_cascade.argtypes = [f, ctypes.c_float, ctypes.POINTER(AttitudeThrust)]
        lib.gsic_thrust_command.argtypes = [ctypes.c_float]
        lib.gsic_thrust_command.restype = ctypes.c_float
        lib.gsic_step.argtypes = [
            ctypes.POINTER(Trajectory),
            ctypes.c_int32,
            f,
            ctypes.c_float,
            ctypes.POINTER(Output * 3),
            ctypes.POINTER(AttitudeThrust),
        ]
        self.lib = lib
        self._out = Output()
        self._f2a = (ctypes.c_float * 2)()
        self._f2b = (ctypes.c_float * 2)()
        self._ph = ctypes.c_float()
        self._pl = ctypes.c_float()
        self._traj: Trajectory | None = None

    # -- the control core ------------------------------------------------------------
    def preview_window(self, axis: int, window: NDArray[np.float32]) -> tuple[float, float]:
        w = np.ascontiguousarray(window, dtype=np.float32)
        self.lib.gsic_preview_window(
            axis,
            w.ctypes.data_as(ctypes.POINTER(ctypes.c_float)),
            ctypes.byref(self._ph),
            ctypes.byref(self._pl),
        )
        return self._ph.value, self._pl.value

    def axis_step(
        self, axis: int, x: NDArray[np.float64], xbar: NDArray[np.float64], p_h: float, p_l: float
    ) -> tuple[float, float, int, int]:
        """(u, c, branch, status) of one axis step, inputs rounded to float32."""
        self._f2a[0], self._f2a[1] = float(np.float32(x[0])), float(np.float32(x[1]))
        self._f2b[0], self._f2b[1] = float(np.float32(xbar[0])), float(np.float32(xbar[1]))
        o = self._out
        self.lib.gsic_axis_step(axis, self._f2a, self._f2b, p_h, p_l, ctypes.byref(o))
        return o.u, o.c, o.branch, o.status

    # -- the onboard reference ---------------------------------------------------------
    def bind_trajectory(self, pieces: bytes, n_pieces: int, steps: int) -> None:
        """Give the library pieces (the trajectory memory's bytes) to generate windows from."""
        self._pieces = ctypes.create_string_buffer(pieces, len(pieces))
        t = Trajectory()
        rc = self.lib.gsic_trajectory_init(ctypes.byref(t), self._pieces, n_pieces, steps)
        if rc != 0:
            raise UserInputError(f"the pieces were refused by gsic_trajectory_init ({rc})")
        self._traj = t

    def reference(self, axis: int, j: int) -> tuple[float, float]:
        assert self._traj is not None
        self.lib.gsic_reference(ctypes.byref(self._traj), axis, j, self._f2a)
        return self._f2a[0], self._f2a[1]

    def preview_trajectory(self, axis: int, k: int) -> tuple[tuple[float, float], float, float]:
        assert self._traj is not None
        self.lib.gsic_preview_trajectory(
            ctypes.byref(self._traj),
            axis,
            k,
            self._f2a,
            ctypes.byref(self._ph),
            ctypes.byref(self._pl),
        )
        return (self._f2a[0], self._f2a[1]), self._ph.value, self._pl.value

    def _gsic_step(
        self, k: int, x: NDArray[np.float32], yaw: float
    ) -> tuple[ctypes.Array[Output], AttitudeThrust]:
        """gsic_step at sample k: its three per-axis outputs and the attitude-thrust command."""
        assert self._traj is not None
        xs = np.ascontiguousarray(x, dtype=np.float32)
        outs = (Output * 3)()
        cmd = AttitudeThrust()
        self.lib.gsic_step(
            ctypes.byref(self._traj),
            k,
            xs.ctypes.data_as(ctypes.POINTER(ctypes.c_float)),
            float(np.float32(yaw)),
            ctypes.byref(outs),
            ctypes.byref(cmd),
        )
        return outs, cmd

    def step_bits(self, k: int, x: NDArray[np.float32], yaw: float) -> list[int]:
        """gsic_step at sample k: the 13 outputs the MCU harness prints, as bit patterns
        (u×3, c×3, branch | status << 8 ×3, roll, pitch, thrust, thrust command)."""
        outs, cmd = self._gsic_step(k, x, yaw)
        pwm = self.lib.gsic_thrust_command(cmd.thrust)
        floats = [o.u for o in outs] + [o.c for o in outs]
        tail = [cmd.roll, cmd.pitch, cmd.thrust, pwm]
        bits = [int(np.float32(v).view(np.uint32)) for v in floats]
        bits += [int(o.branch) | (int(o.status) << 8) for o in outs]
        bits += [int(np.float32(v).view(np.uint32)) for v in tail]
        return bits

    def step(
        self, k: int, x: NDArray[np.float32], yaw: float
    ) -> tuple[list[tuple[float, float, int, int]], float, float, float]:
        """gsic_step at sample k of the bound pieces, x (3, 2) in axis coordinates, yaw
        [rad]: per axis (u, c, branch, status), then roll, pitch [rad] and the thrust
        command [PWM]."""
        outs, cmd = self._gsic_step(k, x, yaw)
        per_axis = [(o.u, o.c, int(o.branch), int(o.status)) for o in outs]
        return per_axis, cmd.roll, cmd.pitch, float(self.lib.gsic_thrust_command(cmd.thrust))

    def cascade(self, a: tuple[float, float, float], yaw: float) -> tuple[float, float, float]:
        arr = (ctypes.c_float * 3)(*a)
        out = AttitudeThrust()
        self.lib.gsic_cascade(arr, yaw, ctypes.byref(out))
        return out.roll, out.pitch, out.thrust


class HostController:
    """One axis of the C controller behind the AxisController protocol (explicit windows).

    The window comes from the caller (the Python reference buffer, rounded to float32):
    the control core alone, as the closed-loop checks run it.
    """

    def __init__(self, library: HostLibrary, kind: ControllerKind, axis: Axis, rows: int) -> None:
        self.kind = kind
        self.axis = axis
        self.window_rows = rows
        self._lib = library
        self._index = _AXIS_INDEX[axis]

    def reset(self) -> None:
        """Stateless."""

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        p_h, p_l = self._lib.preview_window(self._index, window)
        u, c, branch, status = self._lib.axis_step(self._index, x, window[0], p_h, p_l)
        return ControlOutput(
            u=u,
            status=ControlStatus.OK if status == 0 else ControlStatus.FALLBACK,
            c=c,
            branch=BRANCHES[branch],
            solve_time_s=time.perf_counter() - t0,
        )


class OnboardReferenceController(HostController):
    """One axis of the C controller with the window generated onboard from the pieces
    bound to the library (``bind_trajectory``): the caller's window is ignored, the step
    counts its own sample index k = 0, 1, … as the firmware glue does."""

    def __init__(self, library: HostLibrary, kind: ControllerKind, axis: Axis, rows: int) -> None:
        super().__init__(library, kind, axis, rows)
        self._k = 0

    def reset(self) -> None:
        self._k = 0

    def step(self, x: NDArray[np.float64], window: NDArray[np.float64]) -> ControlOutput:
        t0 = time.perf_counter()
        xbar, p_h, p_l = self._lib.preview_trajectory(self._index, self._k)
        self._k += 1
        u, c, branch, status = self._lib.axis_step(self._index, x, np.asarray(xbar), p_h, p_l)
        return ControlOutput(
            u=u,
            status=ControlStatus.OK if status == 0 else ControlStatus.FALLBACK,
            c=c,
            branch=BRANCHES[branch],
            solve_time_s=time.perf_counter() - t0,
        )


def host_factory(library: HostLibrary, rows: int, *, onboard_reference: bool = False):  # noqa: ANN201  (a ControllerFactory)
    """A ControllerFactory of ``library``'s axes: explicit windows (HostController), or the
    window generated from the bound pieces (OnboardReferenceController)."""
    cls = OnboardReferenceController if onboard_reference else HostController

    def make(kind: ControllerKind, axis: Axis, options: ControllerOptions) -> HostController:
        return cls(library, ControllerKind(kind), Axis(axis), rows)

    return make
