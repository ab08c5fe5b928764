"""PVTOL feedback linearisation (chapter 3): state transform, tracking (3.46), force law (3.48).

Planar model (3.3)–(3.5): m ẍ = −u sin θ, m z̈ = u cos θ − m g, J θ̈ = τ. With the thrust extended
dynamically (u, u̇ states, ü input), the fourth derivatives are affine in (ü, τ) (3.17):

    m (x⁽⁴⁾, z⁽⁴⁾) = E(u, θ) (ü, τ) + F(u, u̇, θ, θ̇),   det E = u/J  (singular at u = 0)

and (ü, τ) = E⁻¹ (m (u_tra, u_alt) − F) (3.19) leaves two 4-integrator chains (3.21) on

    ξ = T(ξ̂, u, u̇) = (x, z, ẋ, ż, −u sin θ/m, u cos θ/m,
                       −(u̇ sin θ + u θ̇ cos θ)/m, (u̇ cos θ − u θ̇ sin θ)/m)

i.e. (x, z, ẋ, ż, ẍ, z̈ + g, x⁽³⁾, z⁽³⁾). Departures from the printed (3.23): its fourth entry ż/2
is ż, and its seventh entry's sign slip (−(u̇ sin θ − u θ̇ cos θ)/m) is corrected to (3.8).
Near u = 0 the inverse is guarded: |u| below `singular_thrust_n` is replaced by that value (with
u's sign, + at 0) inside E⁻¹ and the output is flagged, so τ stays finite. The plant itself
(3.3)–(3.5) is simulated in `sitl.planar`, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coop_fc.core.checks import require_positive

Gains4 = tuple[float, float, float, float]
State8 = tuple[float, float, float, float, float, float, float, float]
"""ξ = (x, z, ẋ, ż, ẍ, z̈ + g, x⁽³⁾, z⁽³⁾)."""


@dataclass(frozen=True)
class PvtolParams:
    mass_kg: float
    inertia_kg_m2: float
    gravity_m_s2: float = 9.81
    singular_thrust_n: float = 1e-3
    """|u| below this is treated as ±singular_thrust_n inside E⁻¹ (guard of det E = u/J)."""

    def validate(self) -> None:
        require_positive(self, "mass_kg", "inertia_kg_m2", "gravity_m_s2", "singular_thrust_n")


@dataclass(frozen=True)
class PvtolState:
    """ξ̂ of (3.6) plus the extended thrust states. x horizontal, z up (m); θ (rad) as in (3.3)."""

    x: float
    x_dot: float
    z: float
    z_dot: float
    theta: float
    theta_dot: float
    thrust_n: float
    """u, N."""
    thrust_rate_n_s: float
    """u̇, N/s."""


@dataclass(frozen=True)
class PvtolControl:
    thrust_accel_n_s2: float
    """ü, N/s² (integrate twice for u)."""
    torque_n_m: float
    """τ, N·m."""
    singular_guard: bool
    """True when |u| < singular_thrust_n and the guarded inverse was used."""


@dataclass(frozen=True)
class AxisTrajectory:
    """Desired position and its first three derivatives on one axis, (3.38)/(3.39)."""

    position_m: float
    velocity_m_s: float = 0.0
    acceleration_m_s2: float = 0.0
    jerk_m_s3: float = 0.0


def state_transform(s: PvtolState, params: PvtolParams) -> State8:
    """ξ = T(ξ̂, u, u̇) of Corollary 3.2.1 (with the corrections in the module docstring)."""
    m, u, du = params.mass_kg, s.thrust_n, s.thrust_rate_n_s
    sn, cs = math.sin(s.theta), math.cos(s.theta)
    return (
        s.x,
        s.z,
        s.x_dot,
        s.z_dot,
        -u * sn / m,
        u * cs / m,
        -(du * sn + u * s.theta_dot * cs) / m,
        (du * cs - u * s.theta_dot * sn) / m,
    )


def decouple(s: PvtolState, u_tra: float, u_alt: float, params: PvtolParams) -> PvtolControl:
    """(ü, τ) = E⁻¹(u, θ) (m (u_tra, u_alt) − F(u, u̇, θ, θ̇)), (3.19)–(3.20), guarded at u ≈ 0."""
    m, J = params.mass_kg, params.inertia_kg_m2
    u, du, th, dth = s.thrust_n, s.thrust_rate_n_s, s.theta, s.theta_dot
    sn, cs = math.sin(th), math.cos(th)
    f1 = -2.0 * dth * cs * du + u * dth * dth * sn
    f2 = -2.0 * dth * sn * du - u * dth * dth * cs
    r1, r2 = m * u_tra - f1, m * u_alt - f2
    guard = abs(u) < params.singular_thrust_n
    u_inv = math.copysign(params.singular_thrust_n, u) if guard else u
    u_ddot = -sn * r1 + cs * r2
    tau = -(J / u_inv) * (cs * r1 + sn * r2)
    return PvtolControl(u_ddot, tau, guard)


def tracking_control(
    s: PvtolState,
    x_d: AxisTrajectory,
    z_d: AxisTrajectory,
    k_tra: Gains4,
    k_alt: Gains4,
    params: PvtolParams,
) -> PvtolControl:
    """The tracking law (3.42)/(3.46): each chain driven to its desired state, +g on z̈."""
    xi = state_transform(s, params)
    e_tra = (xi[0] - x_d.position_m, xi[2] - x_d.velocity_m_s,
             xi[4] - x_d.acceleration_m_s2, xi[6] - x_d.jerk_m_s3)
    e_alt = (xi[1] - z_d.position_m, xi[3] - z_d.velocity_m_s,
             xi[5] - z_d.acceleration_m_s2 - params.gravity_m_s2, xi[7] - z_d.jerk_m_s3)
    u_tra = -sum(k * e for k, e in zip(k_tra, e_tra, strict=True))
    u_alt = -sum(k * e for k, e in zip(k_alt, e_alt, strict=True))
    return decouple(s, u_tra, u_alt, params)


def force_regulation_control(
    s: PvtolState,
    force_xz_n: tuple[float, float],
    k_tra: Gains4,
    k_alt: Gains4,
    params: PvtolParams,
) -> PvtolControl:
    """The force-regulation law (3.48): drive the thrust vector (−u sin θ, u cos θ) to force_xz_n.

    force_xz_n is the desired thrust force (x, z) in N, e.g. the cooperative law's u_i, which
    already contains the gravity compensation; only the third and fourth gains (K_13, K_14) act:
    u_tra = −K_13 (ẍ − F_x/m) − K_14 x⁽³⁾, u_alt = −K_13 (z̈ + g − F_z/m) − K_14 z⁽³⁾.
    """
    m = params.mass_kg
    xi = state_transform(s, params)
    u_tra = -k_tra[2] * (xi[4] - force_xz_n[0] / m) - k_tra[3] * xi[6]
    u_alt = -k_alt[2] * (xi[5] - force_xz_n[1] / m) - k_alt[3] * xi[7]
    return decouple(s, u_tra, u_alt, params)
