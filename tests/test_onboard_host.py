"""The generated C, built for the host, against the Python controllers (issue 16, item 3).

- 10 000 random states and windows per axis: inputs within the stated float32 bound
  (groundstation.onboard.accuracy), eIC and IC;
- the reference window generated onboard from the poly4d pieces equals the Python
  buffer sample by sample within its bound, and its preview terms equal the Python
  window's;
- the cascade and the thrust command equal the Python ones;
- planar and 3D closed loops with the C controller in the loop: the paper's planar
  IC/eIC ISE and E within 0.5 %, and the Python closed loop's numbers within 10⁻⁵.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from groundstation.bench.paper import PAPER
from groundstation.control.cascade import spatial_attitude_thrust
from groundstation.control.controller import ControllerKind
from groundstation.control.factory import make_axis_controller
from groundstation.control.lqr_tracker import flat_preview_gain
from groundstation.control.model import Axis, axis_model
from groundstation.core.thrust_map import ThrustCommandMap
from groundstation.mission import parse_mission
from groundstation.onboard.accuracy import (
    U32,
    WINDOW_KAPPA,
    interpolation_tie_term,
    step_bound,
)
from groundstation.onboard.export import export_mission, export_options
from groundstation.onboard.host import BRANCHES, HostLibrary, build_host_library, host_factory
from groundstation.sim.runner import SimConfig, simulate
from groundstation.trajectory import lemniscate

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a host gcc")

AXES = (Axis.X, Axis.Y, Axis.Z)


BUILDS = ("eic", "ic", "eic-analytic")
"""The lab missions (v̄ = 0) and the eIC one with analytic velocity references."""


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = {}
    for name in BUILDS:
        kind, _, variant = name.partition("-")
        text = Path(f"missions/lab_lemniscate_{kind}.toml").read_text()
        if variant == "analytic":
            text = text.replace('velocity = "zero"', 'velocity = "analytic"')
        mission = parse_mission(text, source=name)
        d = tmp_path_factory.mktemp(f"onboard-{name}")
        export = export_mission(mission, d)
        out[name] = (mission, export, HostLibrary(build_host_library(d / "src")))
    return out


def _random_case(rng, axis: Axis, N: int, analytic: bool):
    """A sinusoidal window (velocity zero or its derivative, as the export was made for;
    sometimes held before its end) and a state around its first row, from inside Ω_h to far
    outside Ω_l, inside the state box."""
    a, w, ph = rng.uniform(0, 1.5), rng.uniform(0, 1.5), rng.uniform(0, 2 * np.pi)
    c0 = rng.uniform(-0.5, 0.5)
    t = (rng.integers(0, 3000) + np.arange(N)) * 0.01
    if rng.random() < 0.2:
        end = int(rng.integers(1, N + 1))
        t[end:] = t[end - 1]
    win = np.empty((N, 2))
    win[:, 0] = c0 + a * np.sin(w * t + ph)
    win[:, 1] = a * w * np.cos(w * t + ph) if analytic else 0.0
    box = axis_model(axis).x_max
    x = win[0] + rng.normal(size=2) * 10 ** rng.uniform(-3, 0.5) * np.array([1.0, 2.0])
    return np.clip(x, -box, box), win


@pytest.mark.parametrize(
    "name", ["eic", "ic", pytest.param("eic-analytic", marks=pytest.mark.slow)]
)
def test_host_build_equals_python_on_10000_states_per_axis(built, name) -> None:
    mission, export, lib = built[name]
    kind = mission.controller.kind.value
    analytic = mission.trajectory.velocity.value == "analytic"
    opts = export_options(mission)
    rng = np.random.default_rng(16)
    for i, axis in enumerate(AXES):
        py = make_axis_controller(kind, axis, opts)
        design = export.designs["z" if axis is Axis.Z else "xy"]
        worst, branches, ties = 0.0, set(), 0
        for _ in range(10_000):
            x, win = _random_case(rng, axis, py.window_rows, analytic)
            ref = py.step(x, win)
            p_h, p_l = lib.preview_window(i, win.astype(np.float32))
            u, c, branch, status = lib.axis_step(i, x, win[0], p_h, p_l)
            bound = step_bound(ControllerKind(kind), design, x, win)
            if abs(u - ref.u) > bound:  # (the tie term is costly; it is 0 off the ties)
                ties += 1
                bound += interpolation_tie_term(py, x, win[0])
            assert abs(u - ref.u) <= bound, (axis, x, win[0], u, ref.u, bound)
            worst = max(worst, abs(u - ref.u) / bound)
            branches.add(BRANCHES[branch])
            assert 0.0 <= c <= 1.0
            assert (status == 1) == (BRANCHES[branch].value == "outside")
        # The cases reach every branch of the law, so the bound was tested on each.
        assert len(branches) == (4 if kind == "eic" else 3), branches
        assert worst < 1.0
        assert ties <= 10  # the ill-conditioned ties are rare (docs/onboard.md)


@pytest.mark.parametrize("name", BUILDS)
def test_onboard_window_equals_the_python_window(built, name) -> None:
    mission, export, lib = built[name]
    analytic = mission.trajectory.velocity.value == "analytic"
    t = export.trajectory
    lib.bind_trajectory(t.to_bytes(), t.pieces, t.steps)
    N = mission.controller.options.horizon
    buf = mission.trajectory.trajectory.sample(horizon=N)
    K = buf.steps
    j = np.arange(K + N - 1)
    for i, axis in enumerate(AXES):
        design = export.designs["z" if axis is Axis.Z else "xy"]
        ours = np.array([lib.reference(i, int(jj)) for jj in j])
        theirs = buf.states[axis]
        # Horner bound: Σ|c_j| τ^j ≤ Σ|c_j| (τ ≤ 1 s pieces) plus the origin.
        coeff = np.abs(t.coefficients[:, i, :].astype(float)).sum(axis=1).max()
        bound = t.fit_error_m + WINDOW_KAPPA * U32 * (coeff + 1.25)
        assert np.max(np.abs(ours[:, 0] - theirs[:, 0])) <= bound
        if analytic:
            # The pieces' derivative against the analytic one: its float64 fit error plus the
            # Horner bound of the derivative.
            vcoeff = np.abs(t.coefficients[:, i, 1:].astype(float) * np.arange(1, 8)).sum(axis=1)
            vbound = t.fit_error_velocity + WINDOW_KAPPA * U32 * vcoeff.max()
            assert np.max(np.abs(ours[:, 1] - theirs[:, 1])) <= vbound
        else:
            assert np.all(ours[:, 1] == 0.0)
        gain = flat_preview_gain(design.high.preview, mission.controller.options.preview_window)
        for k in range(0, K, 11):
            window = buf.window(axis, k, N)
            xbar, p_h, _ = lib.preview_trajectory(i, k)
            assert xbar == lib.reference(i, k)
            exact = float(gain @ window.ravel())
            budget = float(np.abs(gain) @ np.full(2 * N, vbound if analytic else bound))
            budget += 256 * U32 * float(np.abs(gain) @ (np.abs(window.ravel()) + 1.25))
            assert abs(p_h - exact) <= budget, (axis, k, p_h, exact, budget)


def test_cascade_and_thrust_command_equal_python(built) -> None:
    mission, _, lib = built["eic"]
    lim = mission.limits
    rng = np.random.default_rng(3)
    for _ in range(2000):
        a = rng.uniform(-8, 8, size=3)
        yaw = rng.uniform(-math.pi, math.pi)
        ref = spatial_attitude_thrust(
            *a, yaw=yaw, mass=lim.mass_kg, max_tilt=lim.max_tilt_rad, f_max=lim.max_thrust_n
        )
        roll, pitch, thrust = lib.cascade(tuple(float(v) for v in a), yaw)
        assert roll == pytest.approx(ref.roll, abs=32 * U32)
        assert pitch == pytest.approx(ref.pitch, abs=32 * U32)
        assert thrust == pytest.approx(ref.thrust, abs=32 * U32)
        cmd = lib.lib.gsic_thrust_command(thrust)
        # the generated C maps with the mission's thrust map, as the driver does
        expected = ThrustCommandMap(mission.vehicle.thrust_map).command(float(np.float32(thrust)))
        assert abs(cmd - expected) <= 1.0


@pytest.mark.parametrize("kind", ["eic", "ic"])
@pytest.mark.parametrize("model", ["planar", pytest.param("3d", marks=pytest.mark.slow)])
def test_closed_loop_with_the_c_controller(built, kind, model) -> None:
    _, _, lib = built[kind]
    cfg = SimConfig(
        controller=kind, model=model, trajectory=lemniscate(omega=0.6, duration=60.0, model=model)
    )
    c_loop = simulate(cfg, factory=host_factory(lib, 800)).metrics
    py_loop = simulate(cfg).metrics
    assert c_loop.ISE == pytest.approx(py_loop.ISE, rel=1e-5)
    assert c_loop.E == pytest.approx(py_loop.E, rel=1e-5)
    assert c_loop.constraint_violations == py_loop.constraint_violations
    if model == "planar":
        paper = PAPER["planar-0.6"][kind]
        assert c_loop.ISE == pytest.approx(paper.ISE, rel=0.005)
        assert c_loop.E == pytest.approx(paper.E, rel=0.005)


@pytest.mark.slow
def test_lab_closed_loop_with_the_onboard_window_equals_python(built) -> None:
    """The lab trajectory in 3D with the window generated from the poly4d pieces (the
    onboard path: pieces → window → preview → step) against the Python controller."""
    mission, export, lib = built["eic"]
    t = export.trajectory
    lib.bind_trajectory(t.to_bytes(), t.pieces, t.steps)
    cfg = SimConfig(controller="eic", model="3d", trajectory=mission.trajectory.trajectory)
    onboard = simulate(cfg, factory=host_factory(lib, 800, onboard_reference=True)).metrics
    python = simulate(cfg).metrics
    assert onboard.ISE == pytest.approx(python.ISE, rel=1e-5)
    assert onboard.E == pytest.approx(python.E, rel=1e-5)
    for axis in ("x", "y", "z"):
        assert onboard.per_axis[axis].ISE == pytest.approx(python.per_axis[axis].ISE, rel=1e-4)
