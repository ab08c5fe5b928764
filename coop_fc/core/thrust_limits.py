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
from math import hypot, isfinite, sqrt

from coop_fc.core.checks import KeyedValueError
from coop_fc.core.vec import Vec3

_NO_DIRECTION_N = 1e-9
"""A requested force shorter than this has no usable direction: minimum thrust goes straight up."""


def require_thrust_order(
    min_thrust: float, max_thrust: float, unit: str, top: float = math.inf
) -> None:
    """Refuse unless 0 <= min_thrust < max_thrust <= top (finite), the range named
    `min_thrust{unit}`, `max_thrust{unit}` (`_n`: newtons; `_fraction`: of the maximum, top 1),
    at the key of the end out of place (the maximum's when it is above `top`)."""
    if not (0.0 <= min_thrust < max_thrust <= top and math.isfinite(max_thrust)):
        bound = f"<= {top:g}" if math.isfinite(top) else "(finite)"
        end = "max" if not (max_thrust <= top and math.isfinite(max_thrust)) else "min"
        raise KeyedValueError(
            f"{end}_thrust{unit}",
            f"thrust limits need 0 <= min_thrust{unit} < max_thrust{unit} {bound}, got "
            f"{min_thrust}, {max_thrust}",
        )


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
        require_thrust_order(self.min_thrust_n, self.max_thrust_n, "_n")
        if not 0.0 < self.max_tilt_rad < 0.5 * math.pi:
            raise KeyedValueError("max_tilt_rad", f"must be in (0, π/2), got {self.max_tilt_rad}")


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
        return limit_names(self.tilt, self.max_thrust, self.min_thrust)


_LIMIT_NAMES: tuple[tuple[str, ...], ...] = tuple(
    tuple(name for bit, name in enumerate(("tilt", "max_thrust", "min_thrust")) if i >> bit & 1)
    for i in range(8)
)


def limit_names(tilt: bool, max_thrust: bool, min_thrust: bool) -> tuple[str, ...]:
    """("tilt", "max_thrust", "min_thrust"), in that order, restricted to the active ones."""
    return _LIMIT_NAMES[tilt | max_thrust << 1 | min_thrust << 2]


class ThrustLimiter:
    """`limit_thrust_vector` for fixed `ThrustLimits`, constants derived once (the per-tick form).

    Calling it with a finite (f_x, f_y, f_z) returns the feasible force's components and the
    tilt, max_thrust and min_thrust flags, exactly as `limit_thrust_vector` computes them.
    """

    __slots__ = ("_t_max", "_t_max_sq", "_t_min", "_tan_tilt")

    def __init__(self, limits: ThrustLimits) -> None:
        self._t_max, self._t_min = limits.max_thrust_n, limits.min_thrust_n
        self._t_max_sq = self._t_max * self._t_max
        self._tan_tilt = math.tan(limits.max_tilt_rad)

    def __call__(
        self, fx: float, fy: float, fz: float
    ) -> tuple[float, float, float, bool, bool, bool]:
        t_max = self._t_max
        tilt = max_hit = min_hit = False
        if fz > t_max:
            fz, max_hit = t_max, True
        elif fz < 0.0:
            fz, min_hit = 0.0, True
        h = hypot(fx, fy)
        h_tilt = fz * self._tan_tilt
        rest = self._t_max_sq - fz * fz
        h_thrust = sqrt(rest) if rest > 0.0 else 0.0
        h_allowed = h_thrust if h_thrust < h_tilt else h_tilt  # min(h_tilt, h_thrust)
        if h > h_allowed:
            if h_tilt <= h_thrust:
                tilt = True
            else:
                max_hit = True
            k = h_allowed / h
            fx, fy = k * fx, k * fy
        n = hypot(fx, fy, fz)
        t_min = self._t_min
        if n < t_min:
            min_hit = True
            if n > _NO_DIRECTION_N:
                k = t_min / n
                fx, fy, fz = k * fx, k * fy, k * fz
            else:
                fx, fy, fz = 0.0, 0.0, t_min
        return fx, fy, fz, tilt, max_hit, min_hit


def limit_thrust_vector(force_enu_n: Vec3, limits: ThrustLimits) -> tuple[Vec3, LimitFlags]:
    """The feasible force nearest in intent to `force_enu_n` (vertical priority), and the flags."""
    fx, fy, fz = force_enu_n
    if not (isfinite(fx) and isfinite(fy) and isfinite(fz)):
        raise ValueError(f"requested force must be finite, got {force_enu_n}")
    fx, fy, fz, tilt, max_hit, min_hit = ThrustLimiter(limits)(fx, fy, fz)
    return (fx, fy, fz), LimitFlags(tilt=tilt, max_thrust=max_hit, min_thrust=min_hit)
