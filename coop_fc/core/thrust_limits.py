"""Physical limits on the thrust vector: collective thrust range and tilt, altitude first.

The force law may ask for a force the vehicle cannot produce (too much, too little, too tilted,
or pointing down). `limit_thrust_vector` returns the feasible force chosen with vertical
priority, as multicopter position controllers do: keep the vertical component (clipped to
[0, max]), then give the horizontal part what the tilt limit and the remaining thrust allow, then
raise a too-small vector to the minimum thrust along its direction (straight up when it is zero).
Every limit that acted is reported. World frame ENU, newtons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coop_fc.core.vec import Vec3

_NO_DIRECTION_N = 1e-9
"""A requested force shorter than this has no usable direction: minimum thrust goes straight up."""


@dataclass(frozen=True)
class ThrustLimits:
    """Feasible thrust vectors of one vehicle."""

    min_thrust_n: float
    """Smallest collective thrust commanded in flight (keeps the props spinning, ≥ 0)."""
    max_thrust_n: float
    """Largest collective thrust commanded (≤ the thrust model's maximum)."""
    max_tilt_rad: float
    """Largest angle between body z and world z, in (0, π/2)."""

    def validate(self) -> None:
        if not (0.0 <= self.min_thrust_n < self.max_thrust_n and math.isfinite(self.max_thrust_n)):
            raise ValueError(
                "thrust limits need 0 <= min_thrust_n < max_thrust_n (finite), got "
                f"{self.min_thrust_n}, {self.max_thrust_n}"
            )
        if not 0.0 < self.max_tilt_rad < 0.5 * math.pi:
            raise ValueError(f"max_tilt_rad must be in (0, π/2), got {self.max_tilt_rad}")


@dataclass(frozen=True)
class LimitFlags:
    """Which physical limits changed the requested force."""

    tilt: bool = False
    max_thrust: bool = False
    min_thrust: bool = False

    @property
    def any(self) -> bool:
        return self.tilt or self.max_thrust or self.min_thrust

    def names(self) -> tuple[str, ...]:
        """Names of the active limits, for logs and status."""
        pairs = (("tilt", self.tilt), ("max_thrust", self.max_thrust),
                 ("min_thrust", self.min_thrust))
        return tuple(name for name, active in pairs if active)


def limit_thrust_vector(force_enu_n: Vec3, limits: ThrustLimits) -> tuple[Vec3, LimitFlags]:
    """The feasible force nearest in intent to `force_enu_n` (vertical priority), and the flags."""
    fx, fy, fz = force_enu_n
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        raise ValueError(f"requested force must be finite, got {force_enu_n}")
    t_max, t_min = limits.max_thrust_n, limits.min_thrust_n
    tilt = max_hit = min_hit = False
    if fz > t_max:
        fz, max_hit = t_max, True
    elif fz < 0.0:
        fz, min_hit = 0.0, True
    h = math.hypot(fx, fy)
    h_tilt = fz * math.tan(limits.max_tilt_rad)
    h_thrust = math.sqrt(max(0.0, t_max * t_max - fz * fz))
    h_allowed = min(h_tilt, h_thrust)
    if h > h_allowed:
        if h_tilt <= h_thrust:
            tilt = True
        else:
            max_hit = True
        k = h_allowed / h
        fx, fy = k * fx, k * fy
    n = math.hypot(fx, fy, fz)
    if n < t_min:
        min_hit = True
        if n > _NO_DIRECTION_N:
            k = t_min / n
            fx, fy, fz = k * fx, k * fy, k * fz
        else:
            fx, fy, fz = 0.0, 0.0, t_min
    return (fx, fy, fz), LimitFlags(tilt=tilt, max_thrust=max_hit, min_thrust=min_hit)
