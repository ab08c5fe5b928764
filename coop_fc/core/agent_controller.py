"""One control tick of one agent: the function the companion, the lockstep SITL and replay call.

    step(state, inputs, params) → (state, outputs)

Pure and deterministic, float tuples in and out, no clock (time comes in `inputs`). Per tick:

1. objective: evaluate the agent's terms whose bodies have positions; drop exactly the others
   and report them. If the agent's own position is missing or older than `max_own_pose_age_s`,
   every term is dropped: ψ = 0, the fail-safe law of §4.2.4 (damping and gravity only);
2. force law (4.37) with the agent's load share (`force_law`);
3. physical limits (thrust range, tilt; `thrust_limits`), reported when active;
4. force → attitude with the reference yaw (Theorem D.1.1, `attitude`);
5. newtons → normalised thrust (`thrust_model`).

Outputs are always finite and within limits; inputs that are not finite raise ValueError, since no
meaningful setpoint can be made from them (the caller owns fail-safe behaviour on top). Frames:
ENU world, FLU body, SI units.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from coop_fc.core.attitude import ZERO_FORCE_N, force_to_attitude
from coop_fc.core.force_law import ForceLawParams, force_law
from coop_fc.core.objectives import Term, evaluate_objective
from coop_fc.core.quat import Quat
from coop_fc.core.thrust_limits import ThrustLimits, limit_thrust_vector
from coop_fc.core.thrust_model import ThrustModel, thrust_n_to_normalized
from coop_fc.core.vec import Vec3


@dataclass(frozen=True)
class AgentParams:
    """Everything fixed about one agent's controller (from configuration)."""

    agent: str
    """This agent's body name (as other agents' objectives refer to it)."""
    force_law: ForceLawParams
    terms: tuple[Term, ...]
    """The agent's objective terms (`objective_catalogue.build_terms`)."""
    limits: ThrustLimits
    thrust_model: ThrustModel
    max_own_pose_age_s: float = 0.1
    """Own position older than this counts as missing (objective dropped, damping kept)."""
    zero_force_n: float = ZERO_FORCE_N

    def validate(self) -> None:
        self.force_law.validate()
        self.limits.validate()
        self.thrust_model.validate()
        if self.limits.max_thrust_n > self.thrust_model.max_thrust_n:
            raise ValueError(
                f"limits.max_thrust_n = {self.limits.max_thrust_n} N exceeds the thrust model's "
                f"max_thrust_n = {self.thrust_model.max_thrust_n} N"
            )
        if not (self.max_own_pose_age_s > 0.0 and math.isfinite(self.max_own_pose_age_s)):
            raise ValueError(f"max_own_pose_age_s must be positive, got {self.max_own_pose_age_s}")
        if not self.zero_force_n > 0.0:
            raise ValueError(f"zero_force_n must be positive, got {self.zero_force_n}")


@dataclass(frozen=True)
class Reference:
    """The agent's current reference (already ramped: see `reference.ramp_toward`)."""

    position_enu_m: Vec3
    yaw_rad: float = 0.0
    """Desired heading of body x, ENU (from east, counter-clockwise), rad."""


@dataclass(frozen=True)
class TickInputs:
    time_s: float
    """Time of this tick, s (any monotonic clock; used for ordering only)."""
    position_enu_m: Vec3 | None
    """Own position estimate, or None when there is none."""
    velocity_enu_m_s: Vec3
    """Own velocity estimate (mocap filter, or the autopilot's when mocap is lost)."""
    pose_age_s: float
    """Age of the own position estimate at time_s, s."""
    reference: Reference
    bodies: Mapping[str, Vec3 | None] = field(default_factory=dict)
    """Positions (ENU, m) of the bodies the objective needs; None or absent when stale."""


@dataclass(frozen=True)
class ControllerState:
    last_time_s: float | None = None
    ticks: int = 0
    dropped_terms: tuple[str, ...] = ()
    """Terms dropped on the previous tick (to report transitions)."""


@dataclass(frozen=True)
class TickOutputs:
    force_request_enu_n: Vec3
    """Force law output before physical limits, N."""
    force_enu_n: Vec3
    """Force after limits: what the setpoint produces, N."""
    q_enu_flu: Quat
    """Attitude setpoint, body FLU → world ENU, canonical (w ≥ 0)."""
    thrust_n: float
    thrust_norm: float
    """Collective thrust command in [0, 1] for the autopilot."""
    psi: float
    """Σ ψ_i of the terms evaluated, J."""
    psi_terms: tuple[tuple[str, float], ...]
    active_terms: tuple[str, ...]
    dropped_terms: tuple[str, ...]
    terms_changed: bool
    """The set of dropped terms differs from the previous tick's."""
    limits_active: tuple[str, ...]
    """Any of "damping_saturation", "tilt", "max_thrust", "min_thrust", "zero_force"."""
    own_position_stale: bool
    objective_gradient_n: Vec3
    damping_n: Vec3


def _finite(v: Vec3) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


def step(
    state: ControllerState, inputs: TickInputs, params: AgentParams
) -> tuple[ControllerState, TickOutputs]:
    """Run one tick; see the module docstring. `params` must have been validated."""
    if not math.isfinite(inputs.time_s):
        raise ValueError(f"tick time must be finite, got {inputs.time_s}")
    if state.last_time_s is not None and inputs.time_s < state.last_time_s:
        raise ValueError(
            f"tick time went backwards: {inputs.time_s} s after {state.last_time_s} s"
        )
    if not _finite(inputs.velocity_enu_m_s):
        raise ValueError(f"own velocity must be finite, got {inputs.velocity_enu_m_s}")
    ref = inputs.reference
    if not (_finite(ref.position_enu_m) and math.isfinite(ref.yaw_rad)):
        raise ValueError(f"reference must be finite, got {ref}")

    p = inputs.position_enu_m
    stale = p is None or not inputs.pose_age_s <= params.max_own_pose_age_s
    if p is not None and not _finite(p):
        raise ValueError(f"own position must be finite or None, got {p}")
    gradient: Vec3 = (0.0, 0.0, 0.0)
    psi = 0.0
    psi_terms: tuple[tuple[str, float], ...] = ()
    if stale or p is None:
        dropped = tuple(t.name for t in params.terms)
    else:
        bodies = inputs.bodies
        for name, pos in bodies.items():
            if pos is not None and not _finite(pos):
                raise ValueError(f"position of body {name!r} must be finite or None, got {pos}")
        objective = evaluate_objective(params.terms, p, bodies, ref.position_enu_m)
        gradient, psi = objective.gradient_n, objective.psi
        psi_terms, dropped = objective.terms, objective.dropped

    law = force_law(inputs.velocity_enu_m_s, gradient, params.force_law)
    force, flags = limit_thrust_vector(law.force_enu_n, params.limits)
    att = force_to_attitude(force, ref.yaw_rad, params.zero_force_n)
    thrust_norm = thrust_n_to_normalized(att.thrust_n, params.thrust_model)

    limits = (("damping_saturation",) if law.damping_saturated else ()) + flags.names()
    if att.zero_force:
        limits += ("zero_force",)
    outputs = TickOutputs(
        force_request_enu_n=law.force_enu_n,
        force_enu_n=force,
        q_enu_flu=att.q_enu_flu,
        thrust_n=att.thrust_n,
        thrust_norm=thrust_norm,
        psi=psi,
        psi_terms=psi_terms,
        active_terms=tuple(name for name, _ in psi_terms),
        dropped_terms=dropped,
        terms_changed=state.ticks > 0 and dropped != state.dropped_terms,
        limits_active=limits,
        own_position_stale=stale,
        objective_gradient_n=gradient,
        damping_n=law.damping_n,
    )
    return ControllerState(inputs.time_s, state.ticks + 1, dropped), outputs
