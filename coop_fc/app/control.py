"""The companion's control tick: mocap + reference → force → q_enu_flu + normalised thrust.

Pure. Wires the core in the order of DESIGN.md §5: objective gradient (terms whose bodies are
stale are dropped) → force law (4.37) with this agent's load share → physical limits → attitude
and thrust (Theorem D.1.1) → normalised thrust through the vehicle's thrust model. `final_guard`
is the last check before the wire: a setpoint that is not finite, not unit, tilted past the
limit or outside 0..1 is never sent.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

from coop_fc.core import quat
from coop_fc.core.attitude import force_to_attitude
from coop_fc.core.force_law import ForceLawParams, force_law
from coop_fc.core.objectives import Term, evaluate_objective
from coop_fc.core.quat import Quat
from coop_fc.core.thrust_limits import ThrustLimits, limit_thrust_vector
from coop_fc.core.thrust_model import ThrustModel, thrust_n_to_normalized
from coop_fc.core.vec import Vec3


@dataclasses.dataclass(frozen=True)
class ControlParams:
    terms: tuple[Term, ...]
    force_law: ForceLawParams
    limits: ThrustLimits
    thrust_model: ThrustModel
    yaw_rad: float


@dataclasses.dataclass(frozen=True)
class ControlOutput:
    q_enu_flu: Quat
    thrust: float  # normalised 0..1
    force_enu_n: Vec3  # requested by the law, before limits
    limited_force_enu_n: Vec3
    gradient_n: Vec3
    psi: float
    dropped_terms: tuple[str, ...]
    limits_active: tuple[str, ...]


def control_tick(
    position_enu_m: Vec3,
    velocity_enu_mps: Vec3,
    bodies: Mapping[str, Vec3 | None],
    reference_enu_m: Vec3,
    params: ControlParams,
    *,
    objective_on: bool = True,
) -> ControlOutput:
    """One tick of the force law; `objective_on=False` is the fail-safe law ψ = 0."""
    terms = params.terms if objective_on else ()
    objective = evaluate_objective(terms, position_enu_m, bodies, reference_enu_m)
    law = force_law(velocity_enu_mps, objective.gradient_n, params.force_law)
    force, flags = limit_thrust_vector(law.force_enu_n, params.limits)
    att = force_to_attitude(force, params.yaw_rad)
    thrust = thrust_n_to_normalized(att.thrust_n, params.thrust_model)
    dropped = objective.dropped if objective_on else tuple(t.name for t in params.terms)
    return ControlOutput(
        att.q_enu_flu,
        thrust,
        law.force_enu_n,
        force,
        objective.gradient_n,
        objective.psi,
        dropped,
        flags.names(),
    )


def idle_setpoint(yaw_rad: float) -> tuple[Quat, float]:
    """Level at the configured heading, zero thrust: proof of life on the ground."""
    return quat.canonical(quat.from_yaw(yaw_rad)), 0.0


def final_guard(
    q_enu_flu: Quat, thrust: float, max_tilt_rad: float, max_thrust: float
) -> tuple[Quat, float] | None:
    """The setpoint if it is safe to send, else None (the caller sends nothing and says so)."""
    if not (quat.is_finite(q_enu_flu) and math.isfinite(thrust)):
        return None
    if abs(quat.norm(q_enu_flu) - 1.0) > 1e-6:
        return None
    if quat.tilt_rad(q_enu_flu) > max_tilt_rad + 1e-6:
        return None
    if not 0.0 <= thrust <= max_thrust + 1e-9:
        return None
    return q_enu_flu, thrust
