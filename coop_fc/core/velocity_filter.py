"""Velocity estimate from mocap positions: a constant-velocity Kalman filter with dt from stamps.

The stamps are the samples' capture times (the companion passes the mocap frame's own time,
`MocapSample.frame_s`, not its receive time: a frame held up on the way would be a short dt
after a long one, and the velocity a dip and a spike).

Raw differences of mocap positions amplify the position noise by 1/dt (at 120 Hz, 1 mm of noise is
0.17 m/s) and break on repeated or dropped frames. This filter models each axis as
(position, velocity) driven by white acceleration of standard deviation `accel_noise_m_s2`
(piecewise constant over a sample interval) and measured with noise `position_noise_m`. The three
axes share one 2×2 covariance (same dt, same noise), so an update costs a few dozen flops.

Robustness: a sample with a stamp not newer than the last one (repeated or out of order) is
ignored and reported; a gap longer than `max_gap_s` restarts the filter at the new position
with zero velocity and a large velocity variance, so a stale velocity is never extrapolated. The
restart's zero is no estimate: `velocity_valid` is False until the next sample is folded in.

A sample farther from the prediction than a vehicle can be (`gate_m`: what the velocity's
uncertainty and an acceleration of `max_accel_m_s2` move it over dt, plus `max_innovation_m`)
is rejected and counted, the estimate kept: a mocap glitch of metres in one frame (a body
mislabelled or flipped for a frame) would otherwise be a velocity of tens of m/s (2 m at 120 Hz:
55 m/s). `max_rejected_in_row` rejections in a row mean the body really is there (its pivot
re-defined, a body re-created): the filter restarts at it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from math import isfinite, sqrt

from coop_fc.core.checks import require_positive
from coop_fc.core.records import record
from coop_fc.core.vec import Vec3


@dataclass(frozen=True)
class VelocityFilterParams:
    position_noise_m: float = 0.001
    accel_noise_m_s2: float = 5.0
    max_gap_s: float = 0.25
    initial_velocity_std_m_s: float = 1.0
    # The innovation gate: a sample farther than this from the prediction is rejected, plus what
    # 3 sigma of the velocity and `max_accel_m_s2` move the vehicle over the sample interval.
    max_innovation_m: float = 0.05
    max_accel_m_s2: float = 30.0
    max_rejected_in_row: int = 5  # then the filter restarts at the new position

    def validate(self) -> None:
        require_positive(
            self, "position_noise_m", "accel_noise_m_s2", "max_gap_s", "initial_velocity_std_m_s",
            "max_innovation_m", "max_accel_m_s2", "max_rejected_in_row",
        )

    def gate_m(self, dt_s: float, p_vel: float) -> float:
        """How far (m) from the constant-velocity prediction a sample `dt_s` later may lie."""
        return (
            self.max_innovation_m
            + 3.0 * sqrt(p_vel) * dt_s
            + 0.5 * self.max_accel_m_s2 * dt_s * dt_s
        )


@dataclass(frozen=True)
class VelocityFilterState:
    stamp_s: float | None = None
    """Stamp of the last accepted sample (None before the first)."""
    position_enu_m: Vec3 = (0.0, 0.0, 0.0)
    velocity_enu_m_s: Vec3 = (0.0, 0.0, 0.0)
    p_pos: float = 0.0
    """Position variance, m² (same on every axis)."""
    p_cross: float = 0.0
    """Position–velocity covariance, m²/s."""
    p_vel: float = 0.0
    """Velocity variance, m²/s²."""
    ignored_samples: int = 0
    """Samples ignored so far because their stamp was not newer."""
    restarts: int = 0
    """Times the filter restarted (first sample, or a gap longer than max_gap_s)."""
    velocity_valid: bool = False
    """Whether `velocity_enu_m_s` is an estimate: False before the first sample and from a
    restart until the next sample (the restart's zero)."""
    rejected_samples: int = 0
    """Samples rejected so far, farther from the prediction than the gate."""
    rejected_in_row: int = 0
    """Samples rejected since the last one accepted."""


def restart(
    state: VelocityFilterState, stamp_s: float, position: Vec3, params: VelocityFilterParams
) -> VelocityFilterState:
    """The filter started again at a sample (counted in `restarts`, the counts kept): what a gap
    or a run of rejections does, and what a pose that continues none before takes (the mocap
    server restarted, the body re-created)."""
    return VelocityFilterState(
        stamp_s,
        position,
        (0.0, 0.0, 0.0),
        params.position_noise_m**2,
        0.0,
        params.initial_velocity_std_m_s**2,
        state.ignored_samples,
        state.restarts + 1,
        False,
        state.rejected_samples,
        0,
    )


def update(
    state: VelocityFilterState,
    stamp_s: float,
    position_enu_m: Vec3,
    params: VelocityFilterParams,
) -> VelocityFilterState:
    """Fold one position sample (stamp in s, position ENU in m) into the estimate."""
    m = position_enu_m
    # A sum of finite values is finite unless it overflows; only then look component-wise.
    if not isfinite(stamp_s + m[0] + m[1] + m[2]) and not (
        isfinite(stamp_s) and all(isfinite(c) for c in m)
    ):
        raise ValueError(f"sample must be finite: stamp {stamp_s}, position {m}")
    last_s = state.stamp_s
    if last_s is None:
        return restart(state, stamp_s, m, params)
    dt = stamp_s - last_s
    if dt <= 0.0:
        return dataclasses.replace(state, ignored_samples=state.ignored_samples + 1)
    if dt > params.max_gap_s:
        return restart(state, stamp_s, m, params)
    # Predict: x ← F x, P ← F P Fᵀ + Q with F = [[1, dt], [0, 1]].
    qa = params.accel_noise_m_s2**2
    p_cross, p_vel = state.p_cross, state.p_vel
    p00 = state.p_pos + 2.0 * dt * p_cross + dt * dt * p_vel + qa * dt**4 / 4.0
    p01 = p_cross + dt * p_vel + qa * dt**3 / 2.0
    p11 = p_vel + qa * dt * dt
    # Update with H = [1, 0], the same gain on every axis.
    s = p00 + params.position_noise_m**2
    k0, k1 = p00 / s, p01 / s
    pos, vel = state.position_enu_m, state.velocity_enu_m_s
    x, y, z = pos[0] + dt * vel[0], pos[1] + dt * vel[1], pos[2] + dt * vel[2]
    ix, iy, iz = m[0] - x, m[1] - y, m[2] - z
    gate = params.gate_m(dt, state.p_vel)
    if ix * ix + iy * iy + iz * iz > gate * gate:
        if state.rejected_in_row + 1 >= params.max_rejected_in_row:
            return restart(dataclasses.replace(
                state, rejected_samples=state.rejected_samples + 1
            ), stamp_s, m, params)
        return dataclasses.replace(
            state,
            rejected_samples=state.rejected_samples + 1,
            rejected_in_row=state.rejected_in_row + 1,
        )
    new_state: VelocityFilterState = record(VelocityFilterState, {
        "stamp_s": stamp_s,
        "position_enu_m": (x + k0 * ix, y + k0 * iy, z + k0 * iz),
        "velocity_enu_m_s": (vel[0] + k1 * ix, vel[1] + k1 * iy, vel[2] + k1 * iz),
        "p_pos": (1.0 - k0) * p00,
        "p_cross": (1.0 - k0) * p01,
        "p_vel": p11 - k1 * p01,
        "ignored_samples": state.ignored_samples,
        "restarts": state.restarts,
        "velocity_valid": True,
        "rejected_samples": state.rejected_samples,
        "rejected_in_row": 0,
    })
    return new_state
