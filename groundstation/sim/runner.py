"""Closed-loop simulation: reference → axis controllers → cascade → plant, at 100 Hz.

For ``k = 0 … K-1`` (``t_k = k Ts``, ``K = duration / Ts``):

1. the plant is measured: per axis ``x_k = [p, v]`` (z in axis coordinates,
   height - 1.25 m; optional seeded noise);
2. the whole cascade step is timed: each axis controller maps ``x_k`` and
   its preview window ``R_k`` (row 0 = ``x̄_k``) to ``u_k``, then the cascade
   turns the accelerations into attitude and thrust (planar:
   ``φ̄ = -a_y/g``, ``F_T = m (a_z + g)``; 3D: with the measured yaw);
3. the plant runs for ``Ts`` holding that setpoint.

The run starts at the state-space origin (y = 0, height 1.25 m, at rest),
so the initial convergence to the reference is part of the run, as in the
paper. Results are arrays (``SimResult``), convertible to StepRecords for
the log; metrics use the fast array path of groundstation.metrics.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from groundstation.axis_pool import ControllerFactory, make_axis_set
from groundstation.control.cascade import planar_attitude_thrust, spatial_attitude_thrust
from groundstation.control.controller import (
    ControllerKind,
    ControllerOptions,
    ControlOutput,
    ControlStatus,
    EicBranch,
)
from groundstation.control.model import TS, Axis
from groundstation.core.command import Command, CommandMode
from groundstation.core.constants import MAX_TILT, Z_ORIGIN_HEIGHT
from groundstation.core.errors import UserInputError
from groundstation.metrics import AxisSeries, RunMetrics, metrics_from_arrays
from groundstation.records import AxisStep, StepRecord
from groundstation.sim import planar as planar_plant
from groundstation.trajectory import PLANAR_AXES, SPATIAL_AXES, Trajectory

logger = logging.getLogger(__name__)

ProgressCallback = Callable[[int, int], None]
"""Called as ``progress(steps_done, steps_total)`` every few steps."""

_STATUSES = tuple(ControlStatus)
_BRANCHES = tuple(EicBranch)
_ST_INDEX = {s: i for i, s in enumerate(_STATUSES)}
_BR_INDEX = {b: i for i, b in enumerate(_BRANCHES)}


@dataclass(frozen=True)
class SimConfig:
    """One simulation run."""

    controller: ControllerKind
    model: str  # "planar" | "3d"
    trajectory: Trajectory
    options: ControllerOptions = ControllerOptions()
    seed: int = 0
    noise: bool = False
    parallel: bool = False
    Ts: float = TS  # [s] outer loop period
    planar_params: planar_plant.PlanarParams = planar_plant.PlanarParams()
    noise_model: planar_plant.NoiseModel = planar_plant.NoiseModel()
    latency_s: float | str = 0.0  # [s] input delay compensated (0 = off); "auto": plant_delay_s
    plant_delay_s: float = 0.0  # [s] the plant applies each command this much later (a link)
    mass_scale: float = 1.0  # true mass / the mass the cascade assumes (model mismatch)
    motor_tau_s: float | None = None  # [s] 3D plant's motor lag; None: the plant's default
    thrust_scale: float = 1.0  # 3D: true thrust / the propellers' fit the cascade assumes
    lighthouse_bias_m: float = 0.0  # [m] constant offset of the measured position, each axis
    wind_gust_mps: float = 0.0  # [m/s] 3D: peak speed of the wind gusts (quadrotor.py)

    def __post_init__(self) -> None:
        object.__setattr__(self, "controller", ControllerKind(self.controller))
        if self.model not in ("planar", "3d"):
            raise UserInputError(f"--model must be 'planar' or '3d', got {self.model!r}")
        want = PLANAR_AXES if self.model == "planar" else SPATIAL_AXES
        if tuple(self.trajectory.axes) != want:
            raise UserInputError(
                f"trajectory {self.trajectory.name!r} controls axes "
                f"{[a.value for a in self.trajectory.axes]}, the {self.model} model needs "
                f"{[a.value for a in want]}; build it with model={self.model!r}"
            )


@dataclass(frozen=True)
class SimResult:
    """A finished run, as arrays; K steps, n controlled axes."""

    config: SimConfig
    axes: tuple[Axis, ...]
    t: NDArray[np.float64]  # (K,) [s]
    state: NDArray[np.float64]  # (K, n, 2) [m, m/s] measured axis states x_k
    reference: NDArray[np.float64]  # (K, n, 2) [m, m/s] x̄_k
    u: NDArray[np.float64]  # (K, n) [m/s²]
    c: NDArray[np.float64]  # (K, n) interpolation coefficients
    status: NDArray[np.int8]  # (K, n) index into ControlStatus
    branch: NDArray[np.int8]  # (K, n) index into EicBranch
    solve_time_s: NDArray[np.float64]  # (K, n) [s] per axis, as the controllers measured it
    compute_s: NDArray[np.float64]  # (K,) [s] the whole cascade step
    position: NDArray[np.float64]  # (K, 3) [m, world] true position
    velocity: NDArray[np.float64]  # (K, 3) [m/s, world] true velocity
    quaternion: NDArray[np.float64]  # (K, 4) x, y, z, w true attitude
    reference_position: NDArray[np.float64]  # (K, 3) [m, world]
    reference_velocity: NDArray[np.float64]  # (K, 3) [m/s, world]
    command: NDArray[np.float64]  # (K, 3) roll [rad], pitch [rad], thrust [N]
    wall_s: float  # [s] wall time of the loop (excluding controller design)
    setup_s: float  # [s] controller design / pool start
    metrics: RunMetrics = field(repr=False)

    @property
    def steps(self) -> int:
        return int(self.t.shape[0])

    def records(self) -> Iterator[StepRecord]:
        """The run as StepRecords (what the log writer and the metrics from logs take)."""
        Ts = self.config.Ts
        for k in range(self.steps):
            axes = tuple(
                AxisStep(
                    axis=a,
                    state=self.state[k, i],
                    reference=self.reference[k, i],
                    output=ControlOutput(
                        u=float(self.u[k, i]),
                        status=_STATUSES[self.status[k, i]],
                        c=float(self.c[k, i]),
                        branch=_BRANCHES[self.branch[k, i]],
                        solve_time_s=float(self.solve_time_s[k, i]),
                    ),
                )
                for i, a in enumerate(self.axes)
            )
            roll, pitch, thrust = self.command[k]
            yield StepRecord(
                t=float(self.t[k]),
                phase="track",
                position=self.position[k],
                velocity=self.velocity[k],
                quaternion=self.quaternion[k],
                reference_position=self.reference_position[k],
                reference_velocity=self.reference_velocity[k],
                axes=axes,
                command=Command(
                    CommandMode.THRUST, float(roll), float(pitch), 0.0, float(thrust), float("nan")
                ),
                compute_s=float(self.compute_s[k]),
                period_s=Ts,
                overrun=bool(self.compute_s[k] > Ts),
            )


def _quat_roll(phi: float) -> tuple[float, float, float, float]:
    return (math.sin(phi / 2.0), 0.0, 0.0, math.cos(phi / 2.0))


class _PlanarAdapter:
    """The planar plant behind the runner's small plant interface."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        self.mass = cfg.planar_params.mass  # the cascade's; the plant's is mass_scale times it
        self.params = replace(cfg.planar_params, mass=self.mass * cfg.mass_scale)
        self.state = planar_plant.PlanarState.at_axis_origin()
        self.noise = cfg.noise_model if cfg.noise else None
        self.rng = rng
        self.bias = cfg.lighthouse_bias_m

    def measure(self, out: NDArray[np.float64]) -> float:
        m = planar_plant.measure(self.state, noise=self.noise, rng=self.rng)
        out[0] = m[0:2]
        out[1] = m[2:4]
        out[0, 0] += self.bias
        out[1, 0] += self.bias
        return 0.0

    def true_axes(self, out: NDArray[np.float64]) -> None:
        m = planar_plant.measure(self.state, noise=None, rng=None)
        out[0] = m[0:2]
        out[1] = m[2:4]

    def truth(
        self,
    ) -> tuple[
        tuple[float, float, float], tuple[float, float, float], tuple[float, float, float, float]
    ]:
        s = self.state
        return (0.0, s.y, s.z), (0.0, s.vy, s.vz), _quat_roll(s.phi)

    def cascade(self, u: list[float], yaw: float) -> tuple[float, float, float]:
        sp = planar_attitude_thrust(
            u[0], u[1], mass=self.mass, g=self.params.g, max_tilt=MAX_TILT, f_max=self.params.f_max
        )
        return sp.roll, sp.pitch, sp.thrust

    def advance(self, roll: float, pitch: float, thrust: float, dt: float) -> None:
        self.state = planar_plant.advance(
            self.state, roll_ref=roll, thrust=thrust, params=self.params, duration=dt
        )


SPATIAL_PREROLL_S = 3.0
"""[s] the 3D Crazyflie first hovers at the axis origin under its on-board position
controller, so that the run starts there with the motors spun up (after 3 s the firmware
z loop leaves it within about 2 mm and 1.5 cm/s of rest)."""


class _SpatialAdapter:
    """The 3D Crazyflie plant (groundstation.sim.quadrotor) in RPYT mode.

    Our cascade gives (φ̄, θ̄, F_T); F_T becomes the base motor command of the stock
    firmware's thrust map (groundstation.core.thrust_map, the map the real link uses by
    default; the plant is the stock one, battery compensation on); yaw rate 0. The
    controllers see the on-board estimate (Lighthouse-like noise with
    ``--noise``, the true state without).
    """

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        from groundstation.core.thrust_map import ThrustCommandMap
        from groundstation.sim.quadrotor import Quadrotor, QuadrotorParams

        seed = int(rng.integers(0, 2**31 - 1))
        nominal = QuadrotorParams()
        b = cfg.lighthouse_bias_m
        params = replace(
            nominal,
            mass=nominal.mass * cfg.mass_scale,
            thrust_scale=nominal.thrust_scale * cfg.thrust_scale,
            position_bias=(b, b, b),
            gust_peak=cfg.wind_gust_mps,
        )
        if cfg.motor_tau_s is not None:
            params = replace(params, motor_tau=cfg.motor_tau_s)
        self.quad = Quadrotor(
            params, seed=seed, position=(0.0, 0.0, Z_ORIGIN_HEIGHT), noise=cfg.noise
        )
        self.mass = nominal.mass  # the cascade's; the plant's is mass_scale times it
        self.thrust_map = ThrustCommandMap()
        self.g = self.quad.params.gravity
        self.quad.set_position(0.0, 0.0, Z_ORIGIN_HEIGHT, 0.0)
        self.quad.advance(SPATIAL_PREROLL_S)

    def measure(self, out: NDArray[np.float64]) -> float:
        est = self.quad.estimate
        p, v = est.position, est.velocity
        out[0] = (p[0], v[0])
        out[1] = (p[1], v[1])
        out[2] = (p[2] - Z_ORIGIN_HEIGHT, v[2])
        return float(est.rpy[2])

    def true_axes(self, out: NDArray[np.float64]) -> None:
        s = self.quad.state
        p, v = s.position, s.velocity
        out[0] = (p[0], v[0])
        out[1] = (p[1], v[1])
        out[2] = (p[2] - Z_ORIGIN_HEIGHT, v[2])

    def truth(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        s = self.quad.state
        return s.position, s.velocity, s.quaternion

    def cascade(self, u: list[float], yaw: float) -> tuple[float, float, float]:
        sp = spatial_attitude_thrust(u[0], u[1], u[2], yaw=yaw, mass=self.mass, g=self.g)
        return sp.roll, sp.pitch, sp.thrust

    def advance(self, roll: float, pitch: float, thrust: float, dt: float) -> None:
        self.quad.set_rpyt(roll, pitch, 0.0, self.thrust_map.command_float(thrust))
        self.quad.advance(dt)


def _make_plant(cfg: SimConfig, rng: np.random.Generator) -> _PlanarAdapter | _SpatialAdapter:
    if cfg.model == "planar":
        return _PlanarAdapter(cfg, rng)
    return _SpatialAdapter(cfg, rng)


def simulate(
    cfg: SimConfig,
    *,
    factory: ControllerFactory | None = None,
    progress: ProgressCallback | None = None,
    progress_every: int = 50,
) -> SimResult:
    """Run ``cfg`` in closed loop and compute its metrics."""
    traj = cfg.trajectory
    rng = np.random.default_rng(cfg.seed)
    axes = tuple(traj.axes)
    n = len(axes)
    t_setup = time.perf_counter()
    # Sample with a generous horizon first: controllers report the rows they need.
    rows_needed = cfg.options.horizon + 64  # N, N+1 (terminal) or a coarse grid
    buf = traj.sample(Ts=cfg.Ts, horizon=rows_needed)
    # "auto": the simulated link is known exactly (the plant's command delay)
    latency_s = cfg.plant_delay_s if cfg.latency_s == "auto" else float(cfg.latency_s)
    ctrl = make_axis_set(
        cfg.controller,
        axes,
        cfg.options,
        buf.states,
        parallel=cfg.parallel,
        factory=factory,
        latency_s=latency_s,
    )
    setup_s = time.perf_counter() - t_setup
    try:
        plant = _make_plant(cfg, rng)
        K = buf.steps
        state = np.zeros((K, n, 2))
        u_arr = np.zeros((K, n))
        c_arr = np.zeros((K, n))
        st_arr = np.zeros((K, n), dtype=np.int8)
        br_arr = np.zeros((K, n), dtype=np.int8)
        solve = np.zeros((K, n))
        compute = np.zeros(K)
        pos = np.zeros((K, 3))
        vel = np.zeros((K, 3))
        quat = np.zeros((K, 4))
        cmd = np.zeros((K, 3))
        x = np.zeros((n, 2))
        true_state = np.zeros((K, n, 2))
        # A link delay of round(plant_delay_s / Ts) ticks: hover commands fill it at start.
        delay = round(cfg.plant_delay_s / cfg.Ts)
        pending = deque([plant.cascade([0.0] * n, 0.0)] * delay)
        step = ctrl.step
        perf = time.perf_counter
        t_wall = perf()
        for k in range(K):
            yaw = plant.measure(x)
            plant.true_axes(true_state[k])
            p, v, q = plant.truth()
            pos[k], vel[k], quat[k] = p, v, q
            state[k] = x
            t0 = perf()
            outs = step(x, k)
            roll, pitch, thrust = plant.cascade([o.u for o in outs], yaw)
            compute[k] = perf() - t0
            cmd[k] = (roll, pitch, thrust)
            for i, o in enumerate(outs):
                u_arr[k, i] = o.u
                c_arr[k, i] = o.c
                st_arr[k, i] = _ST_INDEX[o.status]
                br_arr[k, i] = _BR_INDEX[o.branch]
                solve[k, i] = o.solve_time_s
            if delay:
                pending.append((roll, pitch, thrust))
                roll, pitch, thrust = pending.popleft()
            plant.advance(roll, pitch, thrust, cfg.Ts)
            if progress is not None and (k + 1) % progress_every == 0:
                progress(k + 1, K)
        wall_s = perf() - t_wall
        if progress is not None:
            progress(K, K)
    finally:
        ctrl.close()
    ref = np.stack([buf.states[a][:K] for a in axes], axis=1)
    series = [
        AxisSeries(
            axis=a,
            state=state[:, i],
            reference=ref[:, i],
            u=u_arr[:, i],
            ok=st_arr[:, i] == _ST_INDEX[ControlStatus.OK],
        )
        for i, a in enumerate(axes)
    ]
    metrics = metrics_from_arrays(
        controller=cfg.controller.value,
        model=cfg.model,
        trajectory=traj.name,
        omega=traj.omega,
        series=series,
        w=cfg.Ts,
        compute_s=compute,
        preset=cfg.options.preset,
        overruns=int(np.count_nonzero(compute > cfg.Ts)),
        extra={
            "preset": cfg.options.preset.value,
            "velocity_reference": traj.velocity_reference.value,
            "parallel": cfg.parallel,
            "noise": cfg.noise,
            "seed": cfg.seed,
            "latency_s": latency_s,
            "latency_mode": "auto" if cfg.latency_s == "auto" else "set",
            "plant_delay_s": cfg.plant_delay_s,
            # ISE of the true state (the metrics above judge the measured one, as a flight
            # log does): what a position bias or noise costs in the world
            "ISE_true": float(cfg.Ts * np.sum((true_state[:, :, 0] - ref[:, :, 0]) ** 2)),
            "wall_s": wall_s,
            "setup_s": setup_s,
        },
    )
    return SimResult(
        config=cfg,
        axes=axes,
        t=buf.t.copy(),
        state=state,
        reference=ref,
        u=u_arr,
        c=c_arr,
        status=st_arr,
        branch=br_arr,
        solve_time_s=solve,
        compute_s=compute,
        position=pos,
        velocity=vel,
        quaternion=quat,
        reference_position=np.array(buf.position),
        reference_velocity=np.array(buf.velocity),
        command=cmd,
        wall_s=wall_s,
        setup_s=setup_s,
        metrics=metrics,
    )


__all__ = ["SimConfig", "SimResult", "simulate", "Z_ORIGIN_HEIGHT"]
