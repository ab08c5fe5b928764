"""The impedance comparison law (4.52) of the chapter-4 academic example, in 3D.

    u_i = −k_p (p_i − p_i,d) − k_d v_i + m_i g e_z − f_cable,i

Unlike the cooperative law it needs the cable force f_cable,i acting on the vehicle (measured or
estimated), and it compensates that force. The thesis prints "+ e_i λ_i"; with its own model
(4.19), m_i p̈_i = u_i + m_i ḡ + e_i λ_i, the cable's force on the vehicle is +e_i λ_i, so a law that
cancels it, as the text intends (both vehicles settle at their references in figure 4-4), must
subtract it. Here the input is that force directly, ENU, N.
"""

from __future__ import annotations

from coop_fc.core.force_law import STANDARD_GRAVITY_M_S2
from coop_fc.core.vec import Vec3


def impedance_force(
    position_enu_m: Vec3,
    velocity_enu_m_s: Vec3,
    target_enu_m: Vec3,
    cable_force_enu_n: Vec3,
    mass_kg: float,
    stiffness_n_per_m: float,
    damping_n_s_per_m: float,
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
) -> Vec3:
    """Desired thrust force of (4.52) for one vehicle, ENU, N."""
    kp, kd = stiffness_n_per_m, damping_n_s_per_m
    p, v, t, c = position_enu_m, velocity_enu_m_s, target_enu_m, cable_force_enu_n
    return (
        -kp * (p[0] - t[0]) - kd * v[0] - c[0],
        -kp * (p[1] - t[1]) - kd * v[1] - c[1],
        -kp * (p[2] - t[2]) - kd * v[2] + mass_kg * gravity_m_s2 - c[2],
    )
