"""The flight's phases as one sampled reference: take off → go to start → track → land.

A :class:`ReferencePlan` is the whole reference, sampled at ``Ts``, with a
phase label per sample and, per axis, a contiguous buffer of reference states
``[p, v]`` in axis coordinates (z: height - 1.25 m), padded with the final
state so that the preview window ``buffer[row(k) : row(k) + N]`` is a
zero-copy view for every ``k < K``. The samples before the track phase do not
preview the track: N copies of the last pre-track sample sit between them
(``row(k) = k`` before the track, ``k + N`` from it on), so the hold at the
start point is a hold and the track begins from rest, as a simulation does.

Segments between fixed points follow the minimum-jerk profile
``s(τ) = 10τ³ - 15τ⁴ + 6τ⁵`` (τ = t/T; zero velocity and acceleration at both
ends), with analytic reference velocities; the track segment is the
mission's trajectory, with its own velocity convention.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from groundstation.control.model import TS
from groundstation.core.constants import Z_ORIGIN_HEIGHT
from groundstation.mission import Mission

logger = logging.getLogger(__name__)


class Phase(str, Enum):
    """The label of a plan sample (the flight's states are groundstation.flight.machine.Mode)."""

    TAKEOFF = "takeoff"
    GOTO = "goto"
    TRACK = "track"
    LAND = "land"


@dataclass(frozen=True)
class ReferencePlan:
    """A sampled reference with phase labels and per-axis preview buffers."""

    Ts: float  # [s]
    positions: NDArray[np.float64]  # (K, 3) [m, world]
    velocities: NDArray[np.float64]  # (K, 3) [m/s, world]
    phases: tuple[Phase, ...]  # (K,) the phase of each sample
    buffers: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    # x, y, z: each (K + N, 2) [m, m/s] in axis coordinates (K + 2N with a preview stop),
    # the last N rows repeat the last state
    horizon: int  # N
    preview_stop: int = -1  # first sample the earlier samples' windows must not see (-1: none)

    def row(self, k: int) -> int:
        """The buffer row of sample k (``k``, or ``k + N`` from ``preview_stop`` on)."""
        return k + self.horizon if 0 <= self.preview_stop <= k else k

    @property
    def length(self) -> int:
        """K, the number of samples (ticks) in the plan."""
        return self.positions.shape[0]

    def window(self, axis: int, k: int) -> NDArray[np.float64]:
        """(N, 2) the preview window of axis 0/1/2 at sample k: a view, row 0 = x̄_k."""
        r = self.row(k)
        return self.buffers[axis][r : r + self.horizon]

    def phase_start(self, phase: Phase) -> int:
        """The first sample of ``phase`` (−1 if the plan has none)."""
        try:
            return self.phases.index(phase)
        except ValueError:
            return -1


def min_jerk(p0: NDArray[np.float64], p1: NDArray[np.float64], duration: float, Ts: float = TS):
    """Samples t = 0, Ts, … < duration of the minimum-jerk path p0 → p1: (pos, vel), each (K, 3)."""
    K = max(1, round(duration / Ts))
    T = K * Ts
    tau = (np.arange(K) * Ts / T)[:, None]
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    d = (np.asarray(p1, float) - np.asarray(p0, float))[None, :]
    return p0[None, :] + s * d, ds * d


def _hold(p: NDArray[np.float64], duration: float, Ts: float):
    K = round(duration / Ts)
    return np.repeat(np.asarray(p, float)[None, :], K, axis=0), np.zeros((K, 3))


def _duration(distance: float, speed: float, minimum: float = 0.5) -> float:
    # Mean speed of a minimum-jerk move is distance / T.
    return max(minimum, distance / speed)


def build_plan(
    segments: list[tuple[Phase, NDArray[np.float64], NDArray[np.float64]]],
    horizon: int,
    Ts: float = TS,
    preview_stop: Phase | None = None,
) -> ReferencePlan:
    """Concatenate (phase, positions (K_i, 3), velocities (K_i, 3)) segments into a plan.

    With ``preview_stop``, the windows of samples before that phase's first sample
    hold the sample before it instead of seeing into the phase (module docstring).
    """
    segs = [s for s in segments if s[1].shape[0] > 0]
    if not segs:
        raise ValueError("a reference plan needs at least one sample")
    pos = np.concatenate([s[1] for s in segs], axis=0)
    vel = np.concatenate([s[2] for s in segs], axis=0)
    phases: list[Phase] = []
    for ph, p, _ in segs:
        phases.extend([ph] * p.shape[0])
    stop = phases.index(preview_stop) if preview_stop in phases else -1
    if stop == 0:
        stop = -1  # nothing before it
    offset = np.array([0.0, 0.0, Z_ORIGIN_HEIGHT])
    # Buffer rows: samples [0, stop), N copies of sample stop - 1, samples [stop, K), N pads.
    gap = horizon if stop > 0 else 0
    rows = np.arange(pos.shape[0]) + np.where(np.arange(pos.shape[0]) >= max(stop, 0), gap, 0)
    buffers = []
    for i in range(3):
        b = np.empty((pos.shape[0] + gap + horizon, 2))
        b[rows, 0] = pos[:, i] - offset[i]
        b[rows, 1] = vel[:, i]
        if gap:
            b[stop : stop + gap] = b[stop - 1]
        b[rows[-1] + 1 :, 0] = pos[-1, i] - offset[i]
        b[rows[-1] + 1 :, 1] = 0.0
        buffers.append(b)
    return ReferencePlan(
        Ts=Ts,
        positions=pos,
        velocities=vel,
        phases=tuple(phases),
        buffers=(buffers[0], buffers[1], buffers[2]),
        horizon=horizon,
        preview_stop=stop,
    )


def touchdown_height(mission: Mission) -> float:
    """[m] Where the landing's descent ends: half the cutoff height, ``h_c / 2``.

    Below ``h_c`` on the reference (and near it in the pose) the motors stop, so the
    descent need not reach the floor. Ending it on the floor would put the reference on
    the lower edge of the z axis's state box (height 0, ``groundstation.control.model``):
    the MPC's unconstrained plan then dips below the floor by its tracking overshoot
    (mm to about 2 cm, growing with the descent speed) and every preview window that
    sees the touchdown needs the full state-constrained QP. Half the cutoff keeps the
    plan inside the box; ``h_c = 0`` still lands on the floor.
    """
    return 0.5 * mission.landing.cutoff_height_m


def landing_segments(
    mission: Mission, p_from: NDArray[np.float64], Ts: float = TS, hold_s: float | None = None
) -> list[tuple[Phase, NDArray[np.float64], NDArray[np.float64]]]:
    """Land from p_from: back inside the geofence if needed, hold, descend to the floor.

    The horizontal target is p_from clamped into the geofence shrunk by its
    margin (a breach lands inside); the descent, at the mission's descent speed, ends at
    :func:`touchdown_height` (the motors stop when the reference has passed the cutoff
    height and the vehicle is near it).
    """
    fence = mission.geofence
    m = mission.failsafe.geofence_margin_m
    target = np.clip(np.asarray(p_from, float), fence.lo + m, fence.hi - m)
    target[2] = max(min(float(p_from[2]), fence.hi[2] - m), mission.landing.cutoff_height_m)
    segs = []
    dist = float(np.linalg.norm(target - p_from))
    if dist > 1e-3:
        p, v = min_jerk(p_from, target, _duration(dist, mission.takeoff.transit_speed), Ts)
        segs.append((Phase.LAND, p, v))
    p, v = _hold(target, mission.landing.hold_s if hold_s is None else hold_s, Ts)
    segs.append((Phase.LAND, p, v))
    floor = target.copy()
    floor[2] = touchdown_height(mission)
    descent = float(target[2] - floor[2])
    p, v = min_jerk(target, floor, _duration(descent, mission.landing.descent_speed), Ts)
    segs.append((Phase.LAND, p, v))
    # A short settle on the final reference before the motors are stopped.
    p, v = _hold(floor, 0.5, Ts)
    segs.append((Phase.LAND, p, v))
    return segs


def mission_plan(
    mission: Mission, p_ground: NDArray[np.float64], horizon: int, Ts: float = TS
) -> ReferencePlan:
    """The nominal plan from the vehicle's position on the floor p_ground (3,) [m]."""
    tk = mission.takeoff
    p0 = np.asarray(p_ground, float)
    up = p0.copy()
    up[2] = tk.height_m
    segs = []
    p, v = min_jerk(p0, up, _duration(abs(tk.height_m - p0[2]), tk.climb_speed, 1.0), Ts)
    segs.append((Phase.TAKEOFF, p, v))
    p, v = min_jerk(
        up, tk.start, _duration(float(np.linalg.norm(tk.start - up)), tk.transit_speed), Ts
    )
    segs.append((Phase.GOTO, p, v))
    p, v = _hold(tk.start, tk.hold_s, Ts)
    segs.append((Phase.GOTO, p, v))
    traj = mission.trajectory
    # A start away from the trajectory's t = 0 point is deliberate: the track phase then
    # begins with a step in the reference, and the initial convergence is part of the test.
    p, v = traj.sample(traj.times(Ts))
    segs.append((Phase.TRACK, p, v))
    segs.extend(landing_segments(mission, p[-1], Ts))
    return build_plan(segs, horizon, Ts, preview_stop=Phase.TRACK)


def swarm_plans(
    mission: Mission,
    horizon: int | Sequence[int],
    Ts: float = TS,
    grounds: Sequence[NDArray[np.float64]] | None = None,
) -> tuple[ReferencePlan, ...]:
    """The nominal plans of a ``[[vehicles]]`` mission, each from its ground position.

    All vehicles take off at sample 0; each one's hold at its start point is lengthened
    by whole samples so that every track phase begins at the same sample (the latest one's
    ``phase_start(TRACK)``): the time shifts of the trajectories are then what separates them.
    ``horizon``: one N for all, or each vehicle's; ``grounds``: where each vehicle stands
    (measured before take-off), default the planned ``ground`` points.
    """
    n = len(mission.vehicles)
    horizons = [horizon] * n if isinstance(horizon, int) else list(horizon)
    points = [v.ground for v in mission.vehicles] if grounds is None else list(grounds)
    plans = [
        mission_plan(v.mission, g, h, Ts)
        for v, g, h in zip(mission.vehicles, points, horizons, strict=True)
    ]
    first = max(p.phase_start(Phase.TRACK) for p in plans)
    out = []
    for v, g, h, plan in zip(mission.vehicles, points, horizons, plans, strict=True):
        wait = first - plan.phase_start(Phase.TRACK)
        if wait:
            tk = v.mission.takeoff
            held = replace(v.mission, takeoff=replace(tk, hold_s=tk.hold_s + wait * Ts))
            plan = mission_plan(held, g, h, Ts)
        out.append(plan)
    return tuple(out)
