"""Exact static equilibrium of the chapter-4 academic example, from the geometry alone.

At rest under (4.51) with the objective (4.46), summing the agents' and the load's force balances
leaves −k_p,1 (p_1 − p_1,d) − k_p,2 (y_2 − y_2,d) ŷ = 0, so p_1 = p_1,d and y_2 = y_2,d. Each
agent's horizontal balance 2 λ_i e_i,x = 0 makes both cables vertical; the bar's moment balance
then splits its weight evenly (tension m_l g / 2 in each cable, for any bar angle with
cos θ_l ≠ 0), which the agents' (m_i + m_l/2) g compensation exactly cancels. With the cables
hanging below (e_y < 0), anchor 1 is at p_1,d − l_1 ŷ and anchor 2 at (x_2, y_2,d − l_2); the bar
of length 2l between them fixes

    x_2 = x_1,d + √((2l)² − (l_1 − l_2 + y_1,d − y_2,d)²)
    p_l = midpoint of the anchors,   θ_l = atan2(a_2,y − a_1,y, a_2,x − a_1,x)

For table 4.1 (p_1,d = 0, y_2,d = 0): x_2 = √((2l)² − (l_1 − l_2)²), θ_l = asin((l_1 − l_2)/(2l)),
p_l = (x_2/2, −(l_1 + l_2)/2). With (4.8), anchor 2 sits at p_l + l r(θ_l), so θ_l > 0 when the
shorter cable is agent 2's; the thesis' arccos in (4.55) would put the bar at 1.159 rad.
Agent 2 sits on the +x side (x_2 > x_1), as the table's initial state has it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.thesis.params import CooperativeExample


@dataclass(frozen=True)
class BarEquilibrium:
    """The equilibrium under the thesis' names [m, rad], and each cable's tension [N]."""

    x_1: float
    y_1: float
    x_2: float
    y_2: float
    x_l: float
    y_l: float
    theta_l: float
    tension_n: float

    def as_dict(self) -> dict[str, float]:
        return {
            "x_1": self.x_1,
            "y_1": self.y_1,
            "x_2": self.x_2,
            "y_2": self.y_2,
            "x_l": self.x_l,
            "y_l": self.y_l,
            "theta_l": self.theta_l,
        }


def bar_equilibrium(ex: CooperativeExample) -> BarEquilibrium:
    """The exact equilibrium of `ex`, whose bar spans the anchors (its `validate` checks it)."""
    half, l_1, l_2 = ex.load.half_length_m, ex.agent_1.cable_length_m, ex.agent_2.cable_length_m
    x_1, y_1 = ex.objective.p_1_d_m
    y_2 = ex.objective.y_2_d_m
    a1 = (x_1, y_1 - l_1)
    x_2 = x_1 + math.sqrt((2.0 * half) ** 2 - ex.anchor_rise_m() ** 2)
    a2 = (x_2, y_2 - l_2)
    return BarEquilibrium(
        x_1=x_1,
        y_1=y_1,
        x_2=x_2,
        y_2=y_2,
        x_l=0.5 * (a1[0] + a2[0]),
        y_l=0.5 * (a1[1] + a2[1]),
        theta_l=math.atan2(a2[1] - a1[1], a2[0] - a1[0]),
        tension_n=0.5 * ex.load.mass_kg * ex.gravity_m_s2,
    )


#: What the thesis reports for table 4.1, (4.53)–(4.55) and figure 4-4.
THESIS_REPORTED_CH4: dict[str, float] = {
    "x_1": 0.0,
    "y_1": 0.0,
    "x_2": 0.9177,
    "y_2": 0.0,
    "x_l": 0.4588,
    "y_l": -0.9018,
    "theta_l": 0.40825,
}
