"""The sweep file (TOML): plant, factors and levels, controllers, reference, seeds.

Validated like missions: unknown keys refused, every number bounded, a factor the chosen
plant cannot vary refused naming the field (docs/sweeps.md#sweep-file).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from groundstation.control.controller import ControllerKind
from groundstation.core.errors import UserInputError

MAX_RUNS = 100_000
"""Largest number of runs one sweep file may expand to."""

PLANT_FACTORS: dict[str, tuple[str, ...]] = {
    "latency_ms": ("planar", "3d", "mock"),
    "loss": ("mock",),
    "mass_scale": ("planar", "3d", "mock"),
    "thrust_scale": ("3d", "mock"),
    "motor_tau_s": ("3d",),
    "noise": ("planar", "3d"),
    "lighthouse_bias_m": ("planar", "3d"),
    "wind_gust_mps": ("3d", "mock"),
    "battery_r_ohm": ("mock",),
}
"""Which plant can vary which factor (docs/sweeps.md#sweep-file)."""

RENAMED = {
    "lighthouse_bias": "lighthouse_bias_m",
    "wind_gust": "wind_gust_mps",
    "battery_sag": "battery_r_ohm",
}
"""The issue's names of factors and the sweep file's (with their unit)."""


def _levels(item: Any, lo: float, hi: float) -> Any:
    return Annotated[
        list[Annotated[item, Field(strict=True, ge=lo, le=hi, allow_inf_nan=False)]],
        Field(min_length=1, max_length=100),
    ]


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Factors(_Table):
    """Levels of each factor (each a list; the sweep is their full cross product)."""

    latency_ms: _levels(float, 0.0, 200.0) = Field(  # type: ignore[valid-type]
        default=[0.0],
        description="[ms] one-way link delay (mock: latency_ms each direction; planar/3d: "
        "the plant applies each command 2·latency_ms later)",
    )
    loss: _levels(float, 0.0, 0.9) = Field(  # type: ignore[valid-type]
        default=[0.0], description="mock: probability a streaming packet is lost"
    )
    mass_scale: _levels(float, 0.5, 2.0) = Field(  # type: ignore[valid-type]
        default=[1.0],
        description="true mass / the mass the cascade assumes (mock: URI mass_scale)",
    )
    thrust_scale: _levels(float, 0.5, 1.5) = Field(  # type: ignore[valid-type]
        default=[1.0],
        description="3d/mock: true thrust / the propellers' fit the thrust map assumes",
    )
    lighthouse_bias_m: _levels(float, -0.5, 0.5) = Field(  # type: ignore[valid-type]
        default=[0.0],
        description="planar/3d: [m] constant offset of the measured position on every axis",
    )
    wind_gust_mps: _levels(float, 0.0, 20.0) = Field(  # type: ignore[valid-type]
        default=[0.0], description="3d/mock: [m/s] peak speed of the wind gusts"
    )
    battery_r_ohm: _levels(float, 0.0, 2.0) = Field(  # type: ignore[valid-type]
        default=[0.12],
        description="mock: [ohm] the battery's internal resistance (its sag under load)",
    )
    motor_tau_s: list[Annotated[float, Field(strict=True, gt=0.0, le=0.5)]] = Field(
        default=[], max_length=100, description="3d: first-order motor lag [s]; [] = default"
    )
    noise: list[bool] = Field(
        default=[False], min_length=1, max_length=2, description="planar/3d: pose noise"
    )
    compensation: list[Annotated[bool, Field(strict=True)] | Literal["auto"]] = Field(
        default=[False],
        min_length=1,
        max_length=3,
        description="controller.options.latency_s = the link's loop delay (2·latency_ms) when "
        'true, 0 when false, "auto" (estimated from the link, docs/sweeps.md)',
    )


class SweepSpec(_Table):
    """One sweep file."""

    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    plant: Literal["planar", "3d", "mock"] = Field(
        description="planar/3d: groundstation.sim; mock: the simulated Crazyflie in lock-step "
        "under cflib (the `fly --uri mock://0?lockstep=1&…` path)"
    )
    controllers: list[ControllerKind] = Field(min_length=1, max_length=5)
    seeds: list[Annotated[int, Field(strict=True, ge=0, lt=2**31)]] = Field(
        min_length=1, max_length=10_000
    )
    duration_s: Annotated[float, Field(strict=True, gt=0.0, le=600.0)] = Field(
        description="[s] the tracked reference's duration"
    )
    reference: str = Field(
        default="lemniscate",
        description="planar/3d: a `groundstation sim --trajectory` name; mock: ignored "
        "(the mission's)",
    )
    omega: Annotated[float, Field(strict=True, ge=0.0, le=10.0)] = 0.6
    mission: str | None = Field(
        default=None,
        description="mock: the mission file (relative to the sweep file); its controller and "
        "duration are replaced per run",
    )
    factors: Factors = Factors()

    @model_validator(mode="before")
    @classmethod
    def _refuse_unsupported(cls, data: Any) -> Any:
        if isinstance(data, dict):
            f = data.get("factors")
            if isinstance(f, dict):
                for old, new in RENAMED.items():
                    if old in f:
                        raise ValueError(f"factors.{old} is called factors.{new} (with its unit)")
        return data

    @model_validator(mode="after")
    def _factors_fit_plant(self) -> SweepSpec:
        defaults = Factors()
        for name, plants in PLANT_FACTORS.items():
            if getattr(self.factors, name) != getattr(defaults, name) and self.plant not in plants:
                raise ValueError(
                    f"factors.{name} needs plant = {' or '.join(plants)} (this sweep's plant is "
                    f"{self.plant!r}); remove it or change the plant"
                )
        if self.plant == "mock" and self.mission is None:
            raise ValueError("plant = 'mock' needs mission = 'path/to/mission.toml'")
        if self.n_runs > MAX_RUNS:
            raise ValueError(f"the sweep expands to {self.n_runs} runs, more than {MAX_RUNS}")
        return self

    @property
    def n_runs(self) -> int:
        f = self.factors
        n = len(self.controllers) * len(self.seeds)
        for levels in (
            f.latency_ms,
            f.loss,
            f.mass_scale,
            f.thrust_scale,
            f.lighthouse_bias_m,
            f.wind_gust_mps,
            f.battery_r_ohm,
            f.noise,
            f.compensation,
        ):
            n *= len(levels)
        return n * max(1, len(f.motor_tau_s))


def _where(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc if not str(p).startswith("function-")) or "(file)"


def load_sweep(path: Path) -> tuple[SweepSpec, Path | None]:
    """Parse and validate ``path``; returns the spec and the mission file (resolved), if any.

    Raises UserInputError naming the field (exit 2)."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserInputError(f"sweep file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"sweep file {path} cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserInputError(f"sweep file {path} is not valid TOML: {exc}") from None
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        msg = str(first["msg"]).removeprefix("Value error, ")
        raise UserInputError(f"sweep file {path}: field '{_where(first['loc'])}': {msg}") from None
    mission = None
    if spec.mission is not None:
        mission = (path.parent / spec.mission).resolve()
        if not mission.is_file():
            raise UserInputError(
                f"sweep file {path}: field 'mission': {spec.mission} does not exist "
                f"(resolved to {mission})"
            )
    return spec, mission
