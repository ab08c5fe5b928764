"""Planar rigid-cable model of two agents carrying a bar (thesis §4.1) as an index-reduced DAE.

Generalised coordinates q = (x_l, y_l, θ_l, x_1, y_1, x_2, y_2) [m, m, rad, m, m, m, m] in the
vertical plane (x horizontal, y up, as in chapter 4). The bar of half-length l has its anchors at
p_l ∓ l·r(θ_l), r = (cos θ, sin θ); agent i hangs the anchor on a massless rigid cable of length
l_i. Cable vectors from agent to anchor, (4.8):

    e_1 = p_l − p_1 − l r(θ_l),   e_2 = p_l − p_2 + l r(θ_l)

Constraints φ_i = e_iᵀe_i − l_i² = 0, Jacobian A = ∂φ/∂q (the exact one: it carries the factor 2
that the thesis' (4.25) drops). Dynamics

    M q̈ + Aᵀ λ + G = E u,   M = diag(m_l, m_l, J_l, m_1, m_1, m_2, m_2)

with u = (u_1, u_2) the non-potential forces on the agents [N]. The constraint is reduced to
acceleration level with Baumgarte stabilisation φ̈ + 2α φ̇ + α² φ = 0, which gives λ in closed
form. With this A, the force of cable i on agent i is 2 λ_i e_i, so λ_i > 0 is tension and
λ_i < 0 is a cable pushing (compression), which a real cable cannot do. The cable tension is
T_i = 2 λ_i l_i [N].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from coop_fc.core.checks import require_positive

Array = NDArray[np.float64]

#: Index of each coordinate in q.
X_L, Y_L, TH_L, X_1, Y_1, X_2, Y_2 = range(7)


@dataclass(frozen=True)
class BarCableParams:
    """Physical parameters of the two-agent bar system (SI units)."""

    m_l: float  #: load (bar) mass [kg]
    J_l: float  #: bar inertia about its centre of mass [kg m²]
    l_bar: float  #: l, half-length of the bar: centre of mass to each anchor [m]
    m_1: float  #: agent 1 mass [kg]
    m_2: float  #: agent 2 mass [kg]
    l_1: float  #: cable 1 length [m]
    l_2: float  #: cable 2 length [m]
    g: float  #: gravity [m/s²]

    def __post_init__(self) -> None:
        require_positive(self, "m_l", "J_l", "l_bar", "m_1", "m_2", "l_1", "l_2", "g")

    @property
    def mass_diag(self) -> Array:
        """Diagonal of M, in the order of q."""
        return np.array([self.m_l, self.m_l, self.J_l, self.m_1, self.m_1, self.m_2, self.m_2])

    @property
    def gravity_vector(self) -> Array:
        """G of (4.24): gravity's generalised force, moved to the left-hand side."""
        g = self.g
        return np.array([0.0, self.m_l * g, 0.0, 0.0, self.m_1 * g, 0.0, self.m_2 * g])


@dataclass(frozen=True)
class Stabilisation:
    """Baumgarte constraint stabilisation rate α [1/s] (critically damped drift decay)."""

    alpha_per_s: float = 20.0


def bar_direction(theta_l: float) -> tuple[Array, Array]:
    """r(θ) = (cos θ, sin θ) and its derivative r'(θ) = (−sin θ, cos θ)."""
    c, s = math.cos(theta_l), math.sin(theta_l)
    return np.array([c, s]), np.array([-s, c])


def anchors(q: Array, p: BarCableParams) -> tuple[Array, Array]:
    """World positions of the bar's anchor points 1 and 2 [m]."""
    r, _ = bar_direction(q[TH_L])
    p_l = q[X_L:TH_L]
    return p_l - p.l_bar * r, p_l + p.l_bar * r


def cable_vectors(q: Array, p: BarCableParams) -> tuple[Array, Array]:
    """e_1, e_2 of (4.8): from each agent to its anchor [m]; e_y < 0 when the cable hangs below."""
    a1, a2 = anchors(q, p)
    return a1 - q[X_1:Y_1 + 1], a2 - q[X_2:Y_2 + 1]


def constraints(q: Array, p: BarCableParams) -> Array:
    """φ(q) = (e_1ᵀe_1 − l_1², e_2ᵀe_2 − l_2²) [m²]."""
    e1, e2 = cable_vectors(q, p)
    return np.array([e1 @ e1 - p.l_1**2, e2 @ e2 - p.l_2**2])


def constraint_jacobian(q: Array, p: BarCableParams) -> Array:
    """A(q) = ∂φ/∂q, shape (2, 7)."""
    e1, e2 = cable_vectors(q, p)
    _, rp = bar_direction(q[TH_L])
    A = np.zeros((2, 7))
    A[0, X_L:TH_L] = 2.0 * e1
    A[0, TH_L] = -2.0 * p.l_bar * (e1 @ rp)
    A[0, X_1:Y_1 + 1] = -2.0 * e1
    A[1, X_L:TH_L] = 2.0 * e2
    A[1, TH_L] = 2.0 * p.l_bar * (e2 @ rp)
    A[1, X_2:Y_2 + 1] = -2.0 * e2
    return A


def _velocity_terms(q: Array, qd: Array, p: BarCableParams) -> Array:
    """The part of φ̈ not linear in q̈ (that is, Ȧ q̇), per constraint [m²/s²]."""
    e1, e2 = cable_vectors(q, p)
    r, rp = bar_direction(q[TH_L])
    thd = qd[TH_L]
    v_l = qd[X_L:TH_L]
    ed1 = v_l - qd[X_1:Y_1 + 1] - p.l_bar * rp * thd
    ed2 = v_l - qd[X_2:Y_2 + 1] + p.l_bar * rp * thd
    return np.array([
        2.0 * (ed1 @ ed1) + 2.0 * p.l_bar * thd**2 * (e1 @ r),
        2.0 * (ed2 @ ed2) - 2.0 * p.l_bar * thd**2 * (e2 @ r),
    ])


def accelerations(
    q: Array,
    qd: Array,
    u: Array,
    p: BarCableParams,
    stab: Stabilisation,
    cable_feedthrough: float = 0.0,
) -> tuple[Array, Array]:
    """q̈ [SI] and λ [N/m] for agent forces u = (u_1x, u_1y, u_2x, u_2y) [N].

    Solves M q̈ + Aᵀλ = E u − G together with A q̈ = −Ȧq̇ − 2α Aq̇ − α² φ. M is diagonal, so
    with f = E u − G the multiplier is λ = (A M⁻¹ Aᵀ)⁻¹ (A M⁻¹ f + Ȧq̇ + 2α Aq̇ + α² φ).

    `cable_feedthrough` c makes each agent add c times the cable force it feels (2 λ_i e_i) to
    its command in the same instant, as a law fed by an ideal force sensor does (the impedance
    law (4.52) uses c = −1, cancelling it). The algebraic loop is solved exactly: the agents'
    columns of Aᵀ are scaled by (1 + c).
    """
    m_inv = 1.0 / p.mass_diag
    f = -p.gravity_vector
    f[X_1:] += u
    A = constraint_jacobian(q, p)
    alpha = stab.alpha_per_s
    rhs = A @ (m_inv * f) + _velocity_terms(q, qd, p) + 2.0 * alpha * (A @ qd)
    rhs += alpha**2 * constraints(q, p)
    C = A.copy()
    C[:, X_1:] *= 1.0 + cable_feedthrough
    # float64 in, float64 out: numpy's stubs type solve's result only as `floating`.
    lam = cast(Array, np.linalg.solve((A * m_inv) @ C.T, rhs))
    qdd = m_inv * (f - C.T @ lam)
    return qdd, lam


def cable_forces_on_agents(q: Array, lam: Array, p: BarCableParams) -> tuple[Array, Array]:
    """Force each cable exerts on its agent [N]: 2 λ_i e_i (points at the anchor in tension)."""
    e1, e2 = cable_vectors(q, p)
    return 2.0 * lam[0] * e1, 2.0 * lam[1] * e2


def tensions(lam: Array, p: BarCableParams) -> Array:
    """Cable tensions T_i = 2 λ_i l_i [N]; negative means the rigid cable is pushing."""
    return 2.0 * lam * np.array([p.l_1, p.l_2], dtype=np.float64)


def compensated_potential(q: Array, p: BarCableParams) -> float:
    """U' of (C.3): gravity plus the (m_i + m_l/2) g gravity compensation, [J].

    U' = m_l g (y_l − (y_1 + y_2)/2); its minimum over the constraint set, with both cables hanging
    straight down, is −m_l g (l_1 + l_2)/2 (see `compensated_potential_min`).
    """
    return p.m_l * p.g * float(q[Y_L] - 0.5 * (q[Y_1] + q[Y_2]))


def compensated_potential_min(p: BarCableParams) -> float:
    """U'_min [J]: attained with both cables vertical below their agents."""
    return -p.m_l * p.g * 0.5 * (p.l_1 + p.l_2)


def kinetic_energy(qd: Array, p: BarCableParams) -> float:
    """½ q̇ᵀ M q̇ [J]."""
    return 0.5 * float(qd @ (p.mass_diag * qd))
