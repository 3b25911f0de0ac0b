"""The runs of a sweep: one independent, seeded task per combination of levels.

``expand(spec)`` lists the runs (their ids are hashes of their parameters, so the same
combination has the same id in every sweep and order); ``execute(run)`` performs one in
this process and returns its result row (factors, metrics, compute statistics, provenance).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tempfile
import time
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from groundstation.control.controller import ControllerKind, ControllerOptions
from groundstation.sweep.spec import SweepSpec

LIBRARIES = ("groundstation", "numpy", "scipy", "daqp", "pyarrow", "cflib")
"""Libraries whose versions each row records."""


@dataclass(frozen=True)
class Run:
    """One run: a plant, a controller and one level of every factor."""

    plant: str  # "planar" | "3d" | "mock"
    controller: str  # ControllerKind value
    reference: str
    omega: float  # [rad/s]
    duration_s: float  # [s]
    seed: int
    latency_ms: float  # [ms] one way
    loss: float  # [probability]
    mass_scale: float  # [-] true / assumed
    motor_tau_s: float | None  # [s]; None: the plant's default
    noise: bool
    compensation: bool
    mission: str  # mock: the mission file as the sweep file names it ("" otherwise)
    mission_toml: str = field(default="", repr=False)  # its text: workers need no shared disk

    @property
    def run_id(self) -> str:
        """16 hex digits of SHA-256 over the run's parameters (stable across sweeps)."""
        text = json.dumps(asdict(self), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def latency_s(self) -> float:
        """[s] the compensated delay: the loop's, ``2 · latency_ms`` (pose down, setpoint up)."""
        return 2.0 * self.latency_ms / 1000.0 if self.compensation else 0.0


def expand(spec: SweepSpec, mission: Path | None = None) -> list[Run]:
    """Every combination of the spec's levels, controllers and seeds, in a fixed order
    (``mission``: the resolved mission file of a mock sweep; its text goes with each run)."""
    f = spec.factors
    mission_toml = mission.read_text(encoding="utf-8") if mission is not None else ""
    taus: list[float | None] = list(f.motor_tau_s) or [None]
    runs = []
    for ctrl, lat, loss, mass, tau, noise, comp, seed in itertools.product(
        spec.controllers,
        f.latency_ms,
        f.loss,
        f.mass_scale,
        taus,
        f.noise,
        f.compensation,
        spec.seeds,
    ):
        runs.append(
            Run(
                plant=spec.plant,
                controller=ControllerKind(ctrl).value,
                reference=spec.reference if spec.plant != "mock" else "mission",
                omega=spec.omega,
                duration_s=spec.duration_s,
                seed=seed,
                latency_ms=float(lat),
                loss=float(loss),
                mass_scale=float(mass),
                motor_tau_s=tau,
                noise=bool(noise),
                compensation=bool(comp),
                mission=spec.mission or "",
                mission_toml=mission_toml,
            )
        )
    return runs


def provenance() -> dict[str, str]:
    """``version_<library>`` of every library in LIBRARIES ("" when not installed)."""
    out = {}
    for lib in LIBRARIES:
        try:
            out[f"version_{lib}"] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[f"version_{lib}"] = ""
    return out


def execute(run: Run) -> dict[str, Any]:
    """Perform ``run`` here; the row: the run's fields, ``run_id``, ``status`` ("ok" or
    "failed"), ``failsafe`` (the flight did not finish its job), ``error``, the metrics,
    ``compute_*`` [s], ``wall_s`` [s], ``design_hash`` and the library versions."""
    from groundstation.flight.design_hash import design_metadata

    row: dict[str, Any] = {"run_id": run.run_id, **asdict(run)}
    row["mission_sha256"] = hashlib.sha256(row.pop("mission_toml").encode()).hexdigest()
    t0 = time.perf_counter()
    metrics: dict[str, Any] | None = None
    error = ""
    try:
        metrics = _simulate(run) if run.plant != "mock" else _fly(run)
    except Exception as exc:  # a failed run is a result, not a crash of the sweep
        error = f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    axes = ("y", "z") if run.plant == "planar" else ("x", "y", "z")
    from groundstation.control.model import Axis

    design = design_metadata(
        run.controller, tuple(Axis(a) for a in axes), ControllerOptions(), latency_s=run.latency_s
    )
    m = metrics or {}
    comp = m.get("compute", {})
    row.update(
        status="ok" if metrics is not None else "failed",
        failsafe=metrics is None,
        error=error,
        ISE=float(m.get("ISE", math.nan)),
        E=float(m.get("E", math.nan)),
        J=float(m.get("J", math.nan)),
        violations=int(m.get("constraint_violations", -1)),
        infeasible_steps=int(m.get("infeasible_steps", -1)),
        steps=int(m.get("steps", 0)),
        compute_mean_s=float(comp.get("mean_ms", math.nan)) / 1e3,
        compute_max_s=float(comp.get("max_ms", math.nan)) / 1e3,
        wall_s=wall,
        latency_s=run.latency_s,
        design_hash=design["design_hash"],
        **provenance(),
    )
    return row


def _simulate(run: Run) -> dict[str, Any]:
    from groundstation.sim.runner import SimConfig, simulate
    from groundstation.trajectory import named_trajectory

    traj = named_trajectory(
        run.reference, omega=run.omega, duration=run.duration_s, model=run.plant
    )
    cfg = SimConfig(
        controller=ControllerKind(run.controller),
        model=run.plant,
        trajectory=traj,
        seed=run.seed,
        noise=run.noise,
        plant_delay_s=2.0 * run.latency_ms / 1000.0,
        latency_s=run.latency_s,
        mass_scale=run.mass_scale,
        motor_tau_s=run.motor_tau_s,
    )
    return simulate(cfg).metrics.to_json()


def _toml(table: dict[str, Any], prefix: str = "") -> str:
    """A mission dict back to TOML (scalars, lists of scalars, nested tables)."""
    lines, subs = [], []
    for key, value in table.items():
        if isinstance(value, dict):
            subs.append((key, value))
        else:
            lines.append(f"{key} = {json.dumps(value)}")
    out = "\n".join(lines) + "\n"
    for key, value in subs:
        name = f"{prefix}{key}"
        out += f"\n[{name}]\n" + _toml(value, prefix=f"{name}.")
    return out


def _fly(run: Run) -> dict[str, Any]:
    """``groundstation fly MISSION --uri 'mock://0?lockstep=1&latency_ms=..&loss=..&seed=..'``
    in this process, with the run's controller, duration and compensation."""
    from groundstation.flight.mission_run import fly_mission, prepare_flight

    data = tomllib.loads(run.mission_toml)
    ctrl = data.setdefault("controller", {})
    ctrl["kind"] = run.controller
    ctrl.setdefault("options", {})["latency_s"] = run.latency_s
    data.setdefault("trajectory", {})["duration_s"] = run.duration_s
    uri = f"mock://0?lockstep=1&latency_ms={run.latency_ms:g}&loss={run.loss:g}&seed={run.seed}"
    with tempfile.TemporaryDirectory(prefix="sweep-") as tmp:
        mission = Path(tmp) / "mission.toml"
        mission.write_text(_toml(data), encoding="utf-8")
        setup = prepare_flight(mission, [uri], log_path=Path(tmp) / "flight.mcap")
        run = fly_mission(setup)
        run.raise_for_outcome()
        return run.document
