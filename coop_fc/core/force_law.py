"""Decentralised passivity-based force law of chapter 4, in 3D for any number of agents.

    u_i = (m_i + w_i) g e_z − σ_β(k_v v_i) − ∂ψ_i/∂p_i                  (4.37)

with (4.33) the unsaturated case (β = None). World frame ENU, forces in newtons. The gravity
compensation points **up** (+z): the thesis' ḡ = (0, −g) in (4.29) would make it point down. It
stays outside the saturation (the argument after (4.37)): it is a constant, so the law stays
bounded. w_i is the agent's static share of the load mass (`load_share`). Physical limits
(thrust range, tilt) are not applied here but afterwards (`thrust_limits`).

The planar laws of chapters 3–4 use (x, z) vectors; `planar_to_vec3` / `vec3_to_planar` embed
them as (x, 0, z) so the same code serves both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coop_fc.core.saturation import SaturationKind, saturate
from coop_fc.core.vec import Vec3

STANDARD_GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class ForceLawParams:
    """Gains and masses of one agent's force law."""

    mass_kg: float
    """m_i, the vehicle's own mass."""
    load_share_kg: float
    """w_i, the part of the load's mass this agent carries at the hanging equilibrium."""
    damping_n_s_per_m: float
    """k_v,i, Rayleigh dissipation gain."""
    damping_limit_n: float | None = None
    """β_i, bound on the damping force; None gives the unsaturated law (4.33)."""
    saturation: SaturationKind = "norm"
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2

    def validate(self) -> None:
        if not self.mass_kg > 0.0:
            raise ValueError(f"mass_kg must be positive, got {self.mass_kg}")
        if not self.load_share_kg >= 0.0:
            raise ValueError(f"load_share_kg must be >= 0, got {self.load_share_kg}")
        if not self.damping_n_s_per_m >= 0.0:
            raise ValueError(f"damping_n_s_per_m must be >= 0, got {self.damping_n_s_per_m}")
        if self.damping_limit_n is not None and not self.damping_limit_n > 0.0:
            raise ValueError(f"damping_limit_n must be positive, got {self.damping_limit_n}")
        if not self.gravity_m_s2 > 0.0:
            raise ValueError(f"gravity_m_s2 must be positive, got {self.gravity_m_s2}")


@dataclass(frozen=True)
class ForceLawResult:
    force_enu_n: Vec3
    """u_i, desired thrust force, before physical limits."""
    gravity_n: Vec3
    """(m_i + w_i) g e_z."""
    damping_n: Vec3
    """σ_β(k_v v_i), the damping force subtracted from the law."""
    damping_saturated: bool


def force_law(
    velocity_enu_m_s: Vec3, objective_gradient_n: Vec3, params: ForceLawParams
) -> ForceLawResult:
    """Evaluate (4.37) (or (4.33) when `params.damping_limit_n` is None)."""
    k = params.damping_n_s_per_m
    raw = (k * velocity_enu_m_s[0], k * velocity_enu_m_s[1], k * velocity_enu_m_s[2])
    if params.damping_limit_n is None:
        damping, saturated = raw, False
    else:
        damping, saturated = saturate(raw, params.damping_limit_n, params.saturation)
    lift = (params.mass_kg + params.load_share_kg) * params.gravity_m_s2
    g = objective_gradient_n
    force = (-damping[0] - g[0], -damping[1] - g[1], lift - damping[2] - g[2])
    if not (math.isfinite(force[0]) and math.isfinite(force[1]) and math.isfinite(force[2])):
        raise ValueError(
            f"force law produced a non-finite force {force} from velocity {velocity_enu_m_s} "
            f"and gradient {objective_gradient_n}"
        )
    return ForceLawResult(force, (0.0, 0.0, lift), damping, saturated)


def planar_to_vec3(p_xz: tuple[float, float]) -> Vec3:
    """Planar (x, z) vector of chapters 3–4 → 3D (x, 0, z)."""
    return (p_xz[0], 0.0, p_xz[1])


def vec3_to_planar(v: Vec3) -> tuple[float, float]:
    """3D (x, y, z) → planar (x, z); y is dropped."""
    return (v[0], v[2])
