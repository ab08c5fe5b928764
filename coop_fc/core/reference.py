"""Reference rate limiter: move a position reference toward a target at bounded speed.

Used for take-off and landing ramps and for waypoint steps, so that a step in the operator's
target never becomes a step in the objective's error. Horizontal and vertical speeds are bounded
separately (the horizontal step keeps its direction). Pure: the caller passes dt from its clock.

`ramp_velocity` is the rate a ramp moved its reference at over one step, from the two references
the ramp itself gave (no measurement in it): the velocity a moving reference tells the force law
(`agent_controller.Reference.velocity_enu_m_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coop_fc.core.checks import require_positive
from coop_fc.core.vec import Vec3, is_finite


@dataclass(frozen=True)
class RampLimits:
    max_horizontal_speed_m_s: float
    max_vertical_speed_m_s: float

    def validate(self) -> None:
        require_positive(self, "max_horizontal_speed_m_s", "max_vertical_speed_m_s")


def ramp_toward(
    current_enu_m: Vec3, target_enu_m: Vec3, limits: RampLimits, dt_s: float
) -> tuple[Vec3, bool]:
    """The reference after dt_s seconds of motion toward target, and whether it arrived."""
    if not (dt_s >= 0.0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
    dx, dy = target_enu_m[0] - current_enu_m[0], target_enu_m[1] - current_enu_m[1]
    dz = target_enu_m[2] - current_enu_m[2]
    # One sum is finite when every coordinate is (it runs every tick); `is_finite` decides
    # otherwise (a sum of huge finite values can overflow).
    total = current_enu_m[0] + current_enu_m[1] + current_enu_m[2] + dx + dy + dz
    if not math.isfinite(total) and not (is_finite(current_enu_m) and is_finite(target_enu_m)):
        raise ValueError(f"reference and target must be finite: {current_enu_m}, {target_enu_m}")
    h = math.hypot(dx, dy)
    h_step = limits.max_horizontal_speed_m_s * dt_s
    z_step = limits.max_vertical_speed_m_s * dt_s
    if h > h_step:
        k = h_step / h
        x, y = current_enu_m[0] + k * dx, current_enu_m[1] + k * dy
    else:
        x, y = target_enu_m[0], target_enu_m[1]
    z = target_enu_m[2] if abs(dz) <= z_step else current_enu_m[2] + math.copysign(z_step, dz)
    arrived = h <= h_step and abs(dz) <= z_step
    return (x, y, z), arrived


def ramp_velocity(before_enu_m: Vec3, after_enu_m: Vec3, dt_s: float) -> Vec3:
    """The reference's velocity over the step of dt_s seconds its ramp made from `before_enu_m`
    to `after_enu_m` (m/s): the ramp's speed while it moves (bounded as the step is), zero on
    an axis it holds and once the ramp has arrived."""
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    return ((after_enu_m[0] - before_enu_m[0]) / dt_s, (after_enu_m[1] - before_enu_m[1]) / dt_s,
            (after_enu_m[2] - before_enu_m[2]) / dt_s)
