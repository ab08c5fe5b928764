"""PVTOL rigid body (3.3)–(3.5) with the thrust dynamically extended, plus crosswind inputs.

State s = (x, ẋ, z, ż, θ, θ̇, u, u̇) [m, m/s, m, m/s, rad, rad/s, N, N/s] in the vertical plane
(x horizontal, z up; chapter 4 calls the vertical axis y). Inputs: ü [N/s²] and torque τ [N m]
from the controller, and the crosswind (w_1 lateral force [N], w_2 torque [N m]). The thrust u
acts along the body axis (−sin θ, cos θ):

    m ẍ = −u sin θ + w_1,   m z̈ = u cos θ − m g,   J θ̈ = τ + w_2

The thesis takes the crosswind from [Munoz et al., 2010] without writing how it enters; a lateral
force and a torque is the model chosen here (see docs/reproduction.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coop_fc.core.checks import require_positive

Array = NDArray[np.float64]

#: Index of each entry of the PVTOL state.
X, XD, Z, ZD, TH, THD, U, UD = range(8)


@dataclass(frozen=True)
class PvtolParams:
    """Mass [kg], inertia [kg m²] and gravity [m/s²] of one PVTOL."""

    m: float
    J: float
    g: float

    def __post_init__(self) -> None:
        require_positive(self, "m", "J", "g")


def thrust_vector(theta_rad: float, thrust_n: float) -> tuple[float, float]:
    """Thrust force in the plane [N]: u (−sin θ, cos θ)."""
    return (-thrust_n * math.sin(theta_rad), thrust_n * math.cos(theta_rad))


def derivative(
    s: Array, udd: float, tau: float, w_force_n: float, w_torque_nm: float, p: PvtolParams
) -> Array:
    """ṡ for the extended PVTOL state under the given inputs."""
    th, u = s[TH], s[U]
    return np.array([
        s[XD],
        (-u * math.sin(th) + w_force_n) / p.m,
        s[ZD],
        u * math.cos(th) / p.m - p.g,
        s[THD],
        (tau + w_torque_nm) / p.J,
        s[UD],
        udd,
    ])
