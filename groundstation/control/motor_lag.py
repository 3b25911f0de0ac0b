"""Motor-lag compensation of the collective thrust command (pure numerics).

The vehicle's collective thrust follows the command ``u`` through a first-order lag,
``τ Ḟ = u − F`` (the motors' identified thrust lag, docs/plants.md). Sampled with the
command held for ``Ts`` (zero-order hold), exactly

    F_{k+1} = a F_k + (1 − a) u_k,        a = exp(−Ts/τ).

The compensator keeps that model's thrust ``F̂`` (driven by the commands actually sent) and
sends, for the desired thrust ``T_k`` of the cascade,

    u_k = F̂_k + κ (T_k − F̂_k),           κ = (1 − b)/(1 − a),   b = exp(−Ts/τ_d),

clipped to the thrust the vehicle can give, ``[0, F_max]``. Unclipped, the motors' thrust
then obeys ``F_{k+1} = b F_k + (1 − b) T_k``: the desired thrust through a lag ``τ_d``
(the target, ``τ_d < τ``) instead of ``τ``, exactly at the samples. ``τ_d = 0`` is the
dead-beat inverse, ``F_{k+1} = T_k``. In continuous time it is the lead–lag
``(τ s + 1)/(τ_d s + 1)``, i.e. ``u = T + τ dT/dt`` filtered by ``τ_d``. A clipped step
updates ``F̂`` with the command sent, so the model never winds up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

MOTOR_LAG_TARGET_S = 0.02
"""[s] default target lag τ_d (docs/plants.md#motor-lag-compensation: chosen by measurement)."""


def lead_gain(tau_s: float, target_s: float, Ts: float) -> float:
    """κ = (1 − e^{−Ts/τ_d}) / (1 − e^{−Ts/τ}) [−]; 1 (no compensation) when τ = 0.

    ``tau_s`` τ [s] ≥ 0 the motors' lag, ``target_s`` τ_d [s] in [0, τ] the lag wanted,
    ``Ts`` [s] > 0 the command period.
    """
    if not Ts > 0.0:
        raise ValueError(f"Ts must be positive, got {Ts}")
    if not 0.0 <= target_s <= tau_s or not math.isfinite(tau_s):
        raise ValueError(f"need 0 <= target_s <= tau_s, got {target_s}, {tau_s}")
    if tau_s == 0.0:
        return 1.0
    b = math.exp(-Ts / target_s) if target_s > 0.0 else 0.0
    return (1.0 - b) / (1.0 - math.exp(-Ts / tau_s))


@dataclass
class MotorLagCompensator:
    """``u_k = F̂_k + κ (T_k − F̂_k)`` on the lag model of the module docstring.

    ``tau_s`` τ [s] the motors' thrust lag, ``target_s`` τ_d [s] the lag the compensated
    thrust shows, ``Ts`` [s] the command period. ``F̂`` starts at 0 (motors off).
    """

    tau_s: float
    target_s: float
    Ts: float
    gain: float = field(init=False)  # κ [−]
    _a: float = field(init=False, repr=False)
    thrust_n: float = field(init=False, default=0.0)  # F̂ [N], the model's motor thrust

    def __post_init__(self) -> None:
        self.gain = lead_gain(self.tau_s, self.target_s, self.Ts)
        self._a = math.exp(-self.Ts / self.tau_s) if self.tau_s > 0.0 else 0.0

    def command(self, desired_n: float, f_max: float, f_min: float = 0.0) -> float:
        """The thrust command [N] in ``[f_min, f_max]`` for the desired ``desired_n`` [N]; the
        model then advances one period on that command."""
        u = self.thrust_n + self.gain * (desired_n - self.thrust_n)
        u = f_min if u < f_min else f_max if u > f_max else u
        self.thrust_n = self._a * self.thrust_n + (1.0 - self._a) * u
        return u

    def stopped(self) -> None:
        """The motors were stopped: the model's thrust is 0 again."""
        self.thrust_n = 0.0
