"""The force-law gains and thrust limits a companion config and a scenario both set, and the
`AgentParams` parts built from them.

`check` applies the core's own rules (`ForceLawParams`, `ThrustLimits`) to the settings alone, so
that a configuration refuses at load what building the controller would refuse at start.
"""

from __future__ import annotations

from typing import Protocol

from coop_fc.core.force_law import STANDARD_GRAVITY_M_S2, ForceLawParams
from coop_fc.core.thrust_limits import ThrustLimits, require_thrust_order


class ControllerSettings(Protocol):
    """The fields of a `[control]` / `[controller]` table these parts are built from."""

    @property
    def damping_n_s_per_m(self) -> float: ...

    @property
    def damping_limit_n(self) -> float | None: ...

    @property
    def max_tilt_rad(self) -> float: ...

    @property
    def min_thrust_fraction(self) -> float: ...

    @property
    def max_thrust_fraction(self) -> float: ...


def force_law_params(
    c: ControllerSettings,
    mass_kg: float,
    load_share_kg: float,
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
) -> ForceLawParams:
    """The force law of a vehicle of these masses."""
    return ForceLawParams(
        mass_kg=mass_kg,
        load_share_kg=load_share_kg,
        damping_n_s_per_m=c.damping_n_s_per_m,
        damping_limit_n=c.damping_limit_n,
        gravity_m_s2=gravity_m_s2,
    )


def thrust_limits(c: ControllerSettings, max_thrust_n: float) -> ThrustLimits:
    """The thrust range and tilt limit of a vehicle of maximum thrust `max_thrust_n`."""
    return ThrustLimits(
        min_thrust_n=c.min_thrust_fraction * max_thrust_n,
        max_thrust_n=c.max_thrust_fraction * max_thrust_n,
        max_tilt_rad=c.max_tilt_rad,
    )


def check(c: ControllerSettings) -> None:
    """ValueError naming the first setting the core refuses: the limits in units of the vehicle's
    maximum thrust, the force law of a unit mass (the masses are the vehicle's to check)."""
    require_thrust_order(c.min_thrust_fraction, c.max_thrust_fraction, "_fraction", top=1.0)
    thrust_limits(c, 1.0).validate()
    force_law_params(c, 1.0, 0.0).validate()
