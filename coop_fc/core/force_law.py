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

from dataclasses import dataclass
from math import isfinite

from coop_fc.core.checks import KeyedValueError, require_non_negative, require_positive
from coop_fc.core.saturation import Saturation, SaturationKind, saturation_of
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
        """ValueError naming the first field out of range. Masses, gain and gravity must be
        finite: with an infinite one the law has no force to command (inf or NaN from the first
        tick). The damping limit may be inf: it bounds nothing, the unsaturated law as None."""
        require_positive(self, "mass_kg")
        require_non_negative(self, "load_share_kg", "damping_n_s_per_m")
        if self.damping_limit_n is not None and not self.damping_limit_n > 0.0:
            raise KeyedValueError(
                "damping_limit_n", f"must be positive, got {self.damping_limit_n}"
            )
        require_positive(self, "gravity_m_s2")


@dataclass(frozen=True)
class ForceLawResult:
    force_enu_n: Vec3
    """u_i, desired thrust force, before physical limits."""
    gravity_n: Vec3
    """(m_i + w_i) g e_z."""
    damping_n: Vec3
    """σ_β(k_v v_i), the damping force subtracted from the law."""
    damping_saturated: bool


class ForceLaw:
    """(4.37) for fixed `ForceLawParams`, its constants derived once (the per-tick form).

    Calling it with (v_i, ∂ψ_i/∂p_i) returns (u_i, σ_β(k_v v_i), whether σ_β was active), exactly
    as `force_law` computes them. The params must have been validated.
    """

    __slots__ = ("_damping", "_limit", "_saturation", "lift_n")

    def __init__(self, params: ForceLawParams) -> None:
        self._damping = params.damping_n_s_per_m
        self._limit = params.damping_limit_n
        self._saturation: Saturation | None = (
            None if self._limit is None else saturation_of(params.saturation)
        )
        self.lift_n = (params.mass_kg + params.load_share_kg) * params.gravity_m_s2
        """(m_i + w_i) g, N."""

    def __call__(
        self, velocity_enu_m_s: Vec3, objective_gradient_n: Vec3
    ) -> tuple[Vec3, Vec3, bool]:
        k = self._damping
        v = velocity_enu_m_s
        raw = (k * v[0], k * v[1], k * v[2])
        if self._saturation is None or self._limit is None:
            damping, saturated = raw, False
        else:
            damping, saturated = self._saturation(raw, self._limit)
        g = objective_gradient_n
        fx, fy, fz = -damping[0] - g[0], -damping[1] - g[1], self.lift_n - damping[2] - g[2]
        # A sum of finite values is finite unless it overflows; only then look closer.
        if not isfinite(fx + fy + fz) and not (isfinite(fx) and isfinite(fy) and isfinite(fz)):
            raise ValueError(
                f"force law produced a non-finite force {(fx, fy, fz)} from velocity "
                f"{velocity_enu_m_s} and gradient {objective_gradient_n}"
            )
        return (fx, fy, fz), damping, saturated


def force_law(
    velocity_enu_m_s: Vec3, objective_gradient_n: Vec3, params: ForceLawParams
) -> ForceLawResult:
    """Evaluate (4.37) (or (4.33) when `params.damping_limit_n` is None)."""
    if params.damping_limit_n is not None and not params.damping_limit_n > 0.0:
        raise ValueError(f"saturation limit must be positive, got {params.damping_limit_n}")
    law = ForceLaw(params)
    force, damping, saturated = law(velocity_enu_m_s, objective_gradient_n)
    return ForceLawResult(force, (0.0, 0.0, law.lift_n), damping, saturated)


def planar_to_vec3(p_xz: tuple[float, float]) -> Vec3:
    """Planar (x, z) vector of chapters 3–4 → 3D (x, 0, z)."""
    return (p_xz[0], 0.0, p_xz[1])


def vec3_to_planar(v: Vec3) -> tuple[float, float]:
    """3D (x, y, z) → planar (x, z); y is dropped."""
    return (v[0], v[2])
