"""Steady hover in a flight, and the thrust model that hover fits: arrays in, values out.

The force law owns the vertical axis, so a `vehicle.thrust_model` that misstates the vehicle
shows only as a take-off stall or as a steady height error the objective makes up for. In a
steady hover the thrust the vehicle makes carries its weight, (m + w) g with w its load share
(the load hanging at its share), whatever the model said: so the commanded normalised thrust
there tells the `max_thrust_n` (the logged `quadratic_factor` kept) whose model's thrust at that
command is that weight.

A tick is steady when its speed, its acceleration (the velocity's change over `ACCEL_WINDOW_S`
about it) and its commanded tilt are small (`SPEED_MAX_M_S`, `ACCEL_MAX_M_S2`, `TILT_MAX_RAD`);
a stretch of steady hover is a run of eligible steady ticks (the caller's: the active phase, own
pose fresh) `MIN_STRETCH_S` long at least, no two `MAX_TICK_GAP_S` apart. Over all stretches,

    max_thrust_n ≈ Σ (m + w) g / Σ ((1 − f) u + f u²)

the sums over their ticks: the thrust is the weight on average (the acceleration small), and
each tick's model thrust is taken at its own command, which for f > 0 is not the thrust at the
mean command.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from coop_fc.core.thrust_model import ThrustModel, normalized_to_thrust_n, thrust_n_to_normalized

SPEED_MAX_M_S = 0.1
"""A steady tick's speed at most (the velocity estimate's noise in a SITL hover: ~0.05 m/s)."""
ACCEL_MAX_M_S2 = 0.2
"""A steady tick's acceleration at most, 2 % of g: a vehicle speeding up or slowing down is not
hovering, even slowly."""
ACCEL_WINDOW_S = 0.5
"""The acceleration is the velocity's change from half this before the tick to half after."""
TILT_MAX_RAD = math.radians(3.0)
"""A steady tick's commanded tilt at most: the thrust's vertical part is then within 0.14 % of
it."""
MIN_STRETCH_S = 2.0
"""A stretch of steady hover lasts this long at least: its mean acceleration, its velocity's
change over its length, is then within 2 SPEED_MAX_M_S / MIN_STRETCH_S = 0.1 m/s² (1 % of g)."""
MAX_TICK_GAP_S = 0.1
"""Two ticks further apart end a stretch."""


@dataclasses.dataclass(frozen=True)
class HoverFit:
    """The steady hover of a flight and the thrust model it fits."""

    thrust_norm: float
    """The mean commanded normalised thrust over the stretches."""
    duration_s: float
    """The stretches' total length."""
    stretches: int
    weight_n: float
    """The mean weight carried, (m + w) g."""
    model: ThrustModel
    """The thrust model flown."""
    model_hover: float
    """The model's command for that weight: what it took for hover."""
    fitted_max_thrust_n: float
    """The `max_thrust_n` whose model (with `model.quadratic_factor`) makes the weight at the
    commands flown."""


def steady_stretches(
    t_s: np.ndarray, velocity_enu_m_s: np.ndarray, tilt_rad: np.ndarray, eligible: np.ndarray
) -> list[tuple[int, int]]:
    """The stretches of steady hover, as [start, end) tick indices: `t_s` (n,) the ticks' times,
    increasing, `velocity_enu_m_s` (n, 3), `tilt_rad` (n,) the commanded tilt, `eligible` (n,)
    the ticks that may count."""
    n = len(t_s)
    if n < 2:
        return []
    half = 0.5 * ACCEL_WINDOW_S
    before = np.maximum(t_s - half, t_s[0])
    after = np.minimum(t_s + half, t_s[-1])
    dv = np.stack([np.interp(after, t_s, velocity_enu_m_s[:, k])
                   - np.interp(before, t_s, velocity_enu_m_s[:, k]) for k in range(3)], axis=1)
    accel = np.linalg.norm(dv, axis=1) / np.maximum(after - before, 1e-9)
    steady = (eligible.astype(bool)
              & (np.linalg.norm(velocity_enu_m_s, axis=1) <= SPEED_MAX_M_S)
              & (accel <= ACCEL_MAX_M_S2) & (tilt_rad <= TILT_MAX_RAD))
    # Runs start at every tick that is not steady, after one, and after a gap: those of
    # steady ticks are the candidates.
    starts = np.flatnonzero(np.concatenate(
        ([True], ~steady[1:] | ~steady[:-1] | (np.diff(t_s) > MAX_TICK_GAP_S))))
    ends = np.append(starts[1:], n)
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)
            if steady[a] and t_s[b - 1] - t_s[a] >= MIN_STRETCH_S]


def hover_fit(
    t_s: np.ndarray,
    velocity_enu_m_s: np.ndarray,
    tilt_rad: np.ndarray,
    eligible: np.ndarray,
    thrust_norm: np.ndarray,
    weight_n: np.ndarray,
    model: ThrustModel,
) -> HoverFit | None:
    """The thrust model a flight's steady hover fits (see the module's docstring), or None for
    a flight without a stretch of it: per tick (n,) `thrust_norm` the command, `weight_n` the
    weight carried, (m + w) g; `model` the thrust model flown; the rest as `steady_stretches`."""
    stretches = steady_stretches(t_s, velocity_enu_m_s, tilt_rad, eligible)
    if not stretches:
        return None
    ticks = np.concatenate([np.arange(a, b) for a, b in stretches])
    u = thrust_norm[ticks]
    weight = weight_n[ticks]
    model_thrust = sum(normalized_to_thrust_n(float(c), model) for c in u)
    mean_weight = float(weight.mean())
    return HoverFit(
        thrust_norm=float(u.mean()),
        duration_s=float(sum(t_s[b - 1] - t_s[a] for a, b in stretches)),
        stretches=len(stretches),
        weight_n=mean_weight,
        model=model,
        # a model that cannot make the weight would need full thrust for it, and more
        model_hover=thrust_n_to_normalized(min(mean_weight, model.max_thrust_n), model),
        fitted_max_thrust_n=model.max_thrust_n * float(weight.sum()) / model_thrust,
    )
