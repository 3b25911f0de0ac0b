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
    thrust_scale: float = 1.0  # [-] true thrust / the fit's
    lighthouse_bias_m: float = 0.0  # [m] measured position offset, every axis
    wind_gust_mps: float = 0.0  # [m/s] peak gust speed
    battery_r_ohm: float = 0.12  # [Ω] mock battery's internal resistance
    latency_auto: bool = False  # compensation with the delay estimated ("auto")

    @property
    def run_id(self) -> str:
        """16 hex digits of SHA-256 over the run's parameters (stable across sweeps).

        The factors added after the first sweeps (ADDED) enter only away from their
        nominal level, so a run that existed before has the id it had."""
        params = {k: v for k, v in asdict(self).items() if not (k in ADDED and v == ADDED[k])}
        text = json.dumps(params, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def latency_s(self) -> float | str:
        """[s] the compensated delay: the loop's, ``2 · latency_ms`` (pose down, setpoint
        up); ``"auto"``: estimated by the run (sim: the plant's delay; mock: from the link)."""
        if self.latency_auto:
            return "auto"
        return 2.0 * self.latency_ms / 1000.0 if self.compensation else 0.0


NOMINAL_URI = {"mass_scale": 1.0, "thrust_scale": 1.0, "wind_gust_mps": 0.0, "battery_r_ohm": 0.12}
"""The mock URI's defaults of the plant factors (left out of the URI at these levels)."""

ADDED: dict[str, Any] = {
    "thrust_scale": 1.0,
    "lighthouse_bias_m": 0.0,
    "wind_gust_mps": 0.0,
    "battery_r_ohm": 0.12,
    "latency_auto": False,
}
"""Run fields added after the first sweeps, with their nominal level."""


def expand(spec: SweepSpec, mission: Path | None = None) -> list[Run]:
    """Every combination of the spec's levels, controllers and seeds, in a fixed order
    (``mission``: the resolved mission file of a mock sweep; its text goes with each run)."""
    f = spec.factors
    mission_toml = mission.read_text(encoding="utf-8") if mission is not None else ""
    taus: list[float | None] = list(f.motor_tau_s) or [None]
    runs = []
    for (
        ctrl,
        lat,
        loss,
        mass,
        thrust,
        bias,
        gust,
        r_bat,
        tau,
        noise,
        comp,
        seed,
    ) in itertools.product(
        spec.controllers,
        f.latency_ms,
        f.loss,
        f.mass_scale,
        f.thrust_scale,
        f.lighthouse_bias_m,
        f.wind_gust_mps,
        f.battery_r_ohm,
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
                compensation=comp is not False,
                mission=spec.mission or "",
                mission_toml=mission_toml,
                thrust_scale=float(thrust),
                lighthouse_bias_m=float(bias),
                wind_gust_mps=float(gust),
                battery_r_ohm=float(r_bat),
                latency_auto=comp == "auto",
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

    # the delay compensated: the run's, or what "auto" estimated (NaN: the run failed first)
    latency = run.latency_s
    if run.latency_auto:
        latency = float((metrics or {}).get("latency_s", math.nan))
    design = design_metadata(
        run.controller,
        tuple(Axis(a) for a in axes),
        ControllerOptions(),
        latency_s=latency,
        latency_auto=run.latency_auto,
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
        ISE_true=float(m.get("ISE_true", math.nan)),
        violations=int(m.get("constraint_violations", -1)),
        infeasible_steps=int(m.get("infeasible_steps", -1)),
        steps=int(m.get("steps", 0)),
        compute_mean_s=float(comp.get("mean_ms", math.nan)) / 1e3,
        compute_max_s=float(comp.get("max_ms", math.nan)) / 1e3,
        wall_s=wall,
        latency_s=float(latency),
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
        thrust_scale=run.thrust_scale,
        lighthouse_bias_m=run.lighthouse_bias_m,
        wind_gust_mps=run.wind_gust_mps,
    )
    metrics = simulate(cfg).metrics
    extra = metrics.extra
    return {
        **metrics.to_json(),
        "ISE_true": extra["ISE_true"],
        "latency_s": extra["latency_s"],
    }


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
    for name in ("mass_scale", "thrust_scale", "wind_gust_mps", "battery_r_ohm"):
        value = getattr(run, name)
        if value != NOMINAL_URI[name]:
            uri += f"&{name}={value:g}"
    with tempfile.TemporaryDirectory(prefix="sweep-") as tmp:
        mission = Path(tmp) / "mission.toml"
        mission.write_text(_toml(data), encoding="utf-8")
        log = Path(tmp) / "flight.mcap"
        setup = prepare_flight(mission, [uri], log_path=log)
        run_ = fly_mission(setup)
        run_.raise_for_outcome()
        metrics: dict[str, Any] = dict(run_.document)
        if run.latency_auto:
            from groundstation.flightlog.reader import read_flight_log

            metrics["latency_s"] = float(read_flight_log(log).metadata["latency"]["latency_s"])
        return metrics
