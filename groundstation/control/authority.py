"""The z axis' input box from the vehicle's thrust (docs/control.md#vehicle-input-bounds).

In thrust mode the z input ``u`` (desired vertical acceleration [m/s²]) becomes the
collective thrust ``F = m (g + u)`` (level flight), and the vehicle gives thrust only in
``[F_min, F_max]``: its floor (0, motors idle) and its ceiling (the firmware's thrust cap
through the calibrated map, or the mission's ``limits.max_thrust_n`` if lower). So the
input the vehicle can realise is

    F_min/m − g ≤ u ≤ F_max/m − g,

which for the stock Crazyflie 2.1+ (ceiling 0.44 N, 32 g) is ``u ≤ 3.94 m/s²`` and for a
vehicle giving 90 % of the mapped thrust, once calibrated, ``u ≤ 2.56 m/s²``: both below
the paper's ``|u| ≤ 5 m/s²``, so commands of a design on the paper's box clip at the
ceiling and the design's guarantees (invariance, constraint satisfaction) are lost. The
design box is the intersection with the paper's:

- ``symmetric`` (the missions' default): ``±min(u_max, F_max/m − g, g − F_min/m)``;
- ``asymmetric``: ``[max(−u_max, F_min/m − g), min(u_max, F_max/m − g)]``;
- ``paper``: ``±u_max`` as in the paper.

Both narrowed boxes keep the designs exact (invariant sets, LQR inside the inner set,
QPs); on the lab missions the symmetric one flies the better J, since it also bounds how
fast a design descends to what the vehicle can then brake (docs/control.md).

The calibration's scale ``ŝ`` is known only at the end of the take-off hold, and an
IC/eIC design takes a few hundred milliseconds (its invariant sets), more than a tick. The
flight therefore designs, before it arms, the candidates of :func:`candidate_bounds`: the
upper bound quantised *down* to ``GRID_STEP`` over every ``ŝ`` the calibration may return,
and at the calibration picks the largest candidate the vehicle can realise
(:func:`pick_bounds`), so that a design never assumes more authority than there is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from enum import Enum

from groundstation.control.model import Axis, axis_model
from groundstation.core.constants import GRAVITY

GRID_STEP = 0.25
"""[m/s²] quantisation of the candidates' upper bound (each is rounded down to it)."""

MIN_UP = GRID_STEP
"""[m/s²] the smallest upward bound designed for: a vehicle with less cannot climb off its
hover and flies into the no-climb failsafe whatever the design."""


class ZAuthority(str, Enum):
    """How the z designs' input box follows the vehicle's thrust (``[vehicle] z_authority``)."""

    ASYMMETRIC = "asymmetric"
    """``[u_lo, u_hi]``: up to what the ceiling gives, down to what the floor allows."""
    SYMMETRIC = "symmetric"
    """``±min(u_hi, −u_lo)``: the paper's symmetric box narrowed to the weaker side."""
    PAPER = "paper"
    """The paper's ``±u_max``, whatever the vehicle can give."""


Bounds = tuple[float, float]


def z_input_bounds(
    f_max_n: float,
    mass_kg: float,
    authority: ZAuthority | str = ZAuthority.SYMMETRIC,
    *,
    f_min_n: float = 0.0,
    g: float = GRAVITY,
) -> Bounds | None:
    """``(u_lo, u_hi)`` [m/s²] of the module docstring for the thrust range ``[f_min_n,
    f_max_n]`` [N] of a vehicle of ``mass_kg`` [kg]; None when it is the paper's box
    (``paper``, or a vehicle with more authority than ``±u_max``). The upper bound is at
    least ``MIN_UP``."""
    mode = ZAuthority(authority)
    u_max = axis_model(Axis.Z).u_max
    if mode is ZAuthority.PAPER:
        return None
    if not (mass_kg > 0.0 and math.isfinite(f_max_n) and 0.0 <= f_min_n < f_max_n):
        raise ValueError(
            f"need mass > 0 and 0 <= f_min < f_max, got {mass_kg}, {f_min_n}, {f_max_n}"
        )
    hi = max(MIN_UP, min(u_max, f_max_n / mass_kg - g))
    lo = min(-MIN_UP, max(-u_max, f_min_n / mass_kg - g))
    if mode is ZAuthority.SYMMETRIC:
        lo, hi = -min(hi, -lo), min(hi, -lo)
    if (lo, hi) == (-u_max, u_max):
        return None
    return (lo, hi)


def quantised(bounds: Bounds | None) -> Bounds | None:
    """The upper bound rounded down to ``GRID_STEP`` (the lower as well for a symmetric box);
    None (the paper's box) stays None."""
    if bounds is None:
        return None
    lo, hi = bounds
    q = max(MIN_UP, math.floor(hi / GRID_STEP + 1e-9) * GRID_STEP)
    return (-q, q) if lo == -hi else (lo, q)


def candidate_bounds(
    ceiling_n: float,
    mass_kg: float,
    authority: ZAuthority | str,
    scales: tuple[float, float],
    *,
    limit_n: float = math.inf,
    f_min_n: float = 0.0,
) -> tuple[Bounds | None, ...]:
    """The quantised boxes of every calibration scale ŝ in ``scales = (lo, hi)`` for a
    vehicle whose uncalibrated ceiling is ``ceiling_n`` [N]: the ceiling scales with ŝ, the
    thrust limit ``limit_n`` [N] and the floor do not, ``F_max = min(limit_n, ŝ ceiling_n)``.
    None stands for the paper's box. Lowest upper bound first."""

    def box(scale: float) -> Bounds | None:
        f_max = min(limit_n, scale * ceiling_n)
        return quantised(z_input_bounds(f_max, mass_kg, authority, f_min_n=f_min_n))

    first, last = box(scales[0]), box(scales[1])
    if first is None:
        return (None,)
    u_max = axis_model(Axis.Z).u_max
    top = u_max if last is None else last[1]
    out: list[Bounds | None] = []
    for i in range(round((top - first[1]) / GRID_STEP) + 1):
        hi = first[1] + i * GRID_STEP
        if hi >= u_max:
            break
        out.append((-hi, hi) if first[0] == -first[1] else (first[0], hi))
    if last is None:
        out.append(None)
    return tuple(out)


def pick_bounds(candidates: Iterable[Bounds | None], bounds: Bounds | None) -> Bounds | None:
    """The candidate box with the largest upper bound inside ``bounds`` (None: the paper's
    box, which holds every candidate); the lowest candidate if none is inside."""
    cands = list(candidates)
    if not cands:
        raise ValueError("no candidate input boxes")
    u_max = axis_model(Axis.Z).u_max
    lo, hi = (-u_max, u_max) if bounds is None else bounds

    def box(c: Bounds | None) -> Bounds:
        return (-u_max, u_max) if c is None else c

    inside = [c for c in cands if box(c)[1] <= hi + 1e-9 and box(c)[0] >= lo - 1e-9]
    pool = inside or [min(cands, key=lambda c: box(c)[1])]
    return max(pool, key=lambda c: box(c)[1])
