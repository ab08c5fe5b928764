"""Collective thrust in newtons ↔ the autopilot's normalised thrust command u ∈ [0, 1].

    thrust_n = max_thrust_n · ((1 − f) u + f u²)

f = 0 is linear; f ∈ (0, 1] is PX4's THR_MDL_FAC model (rotor thrust ∝ command² for f = 1).
The inverse is solved in the cancellation-free form u = 2t / ((1 − f) + √((1 − f)² + 4 f t)),
t = thrust_n / max_thrust_n. Values outside the model's range are errors, not clamps: the
controller limits thrust before converting (`thrust_limits`).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import sqrt

from coop_fc.core.checks import KeyedValueError, require_positive

_RANGE_TOL = 1e-9


@dataclass(frozen=True)
class ThrustModel:
    max_thrust_n: float
    """Collective thrust at command 1.0, N (all rotors)."""
    quadratic_factor: float = 0.0
    """f, PX4 THR_MDL_FAC: 0 linear, 1 purely quadratic."""

    def validate(self) -> None:
        require_positive(self, "max_thrust_n")
        if not 0.0 <= self.quadratic_factor <= 1.0:
            raise KeyedValueError("quadratic_factor",
                                  f"must be in [0, 1], got {self.quadratic_factor}")


def normalized_to_thrust_n(u: float, model: ThrustModel) -> float:
    """Thrust in N produced by normalised command u ∈ [0, 1]."""
    if not -_RANGE_TOL <= u <= 1.0 + _RANGE_TOL:
        raise ValueError(f"normalised thrust must be in [0, 1], got {u}")
    u = min(1.0, max(0.0, u))
    f = model.quadratic_factor
    return model.max_thrust_n * ((1.0 - f) * u + f * u * u)


def thrust_n_to_normalized(thrust_n: float, model: ThrustModel) -> float:
    """Normalised command u ∈ [0, 1] that produces thrust_n ∈ [0, max_thrust_n]."""
    t = thrust_n / model.max_thrust_n
    if not -_RANGE_TOL <= t <= 1.0 + _RANGE_TOL:
        raise ValueError(
            f"thrust {thrust_n} N is outside the model's range [0, {model.max_thrust_n}] N"
        )
    if not t > 0.0:
        return 0.0
    if t > 1.0:
        t = 1.0
    f = model.quadratic_factor
    a = 1.0 - f
    u = 2.0 * t / (a + sqrt(a * a + 4.0 * f * t))
    return u if u < 1.0 else 1.0
