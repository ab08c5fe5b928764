"""One control tick of one agent: the function the companion, the lockstep SITL and replay call.

    step(state, inputs, params) → (state, outputs)

Pure and deterministic, float tuples in and out, no clock (time comes in `inputs`). Per tick:

1. objective: evaluate the agent's terms whose bodies have positions; drop exactly the others
   and report them. If the agent's own position is missing or older than `max_own_pose_age_s`,
   every term is dropped: ψ = 0, the fail-safe law of §4.2.4 (damping and gravity only);
2. force law (4.37) with the agent's load share (`force_law`), its damping on the velocity
   relative to the reference's own (`Reference.velocity_enu_m_s`: zero but for a landing
   reference, which moves) while an objective term runs;
3. physical limits (thrust range, tilt; `thrust_limits`), reported when active;
4. force → attitude with the reference yaw (Theorem D.1.1, `attitude`);
5. newtons → normalised thrust (`thrust_model`).

Outputs are always finite and within limits; inputs that are not finite raise ValueError, since no
meaningful setpoint can be made from them (the caller owns fail-safe behaviour on top). Frames:
ENU world, FLU body, SI units.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from math import isfinite

from coop_fc.core.attitude import ZERO_FORCE_N, attitude_thrust
from coop_fc.core.checks import KeyedValueError, require_positive
from coop_fc.core.force_law import ForceLaw, ForceLawParams
from coop_fc.core.objectives import Objective, ObjectiveSum, Term
from coop_fc.core.quat import Quat
from coop_fc.core.records import record, since_schema
from coop_fc.core.thrust_limits import ThrustLimiter, ThrustLimits, limit_names
from coop_fc.core.thrust_model import ThrustModel, thrust_n_to_normalized
from coop_fc.core.vec import ZERO, Vec3, is_finite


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
        """KeyedValueError naming the first field `step` cannot command with (it assumes these
        params were validated) by its attribute path: a part's refusal names the part (limits
        and thrust model both have a max_thrust_n), a term's its entry (`terms[0].gain_n_per_m`)."""
        parts: dict[str, ForceLawParams | ThrustLimits | ThrustModel] = {
            "force_law": self.force_law, "limits": self.limits, "thrust_model": self.thrust_model,
        }
        for name, part in parts.items():
            try:
                part.validate()
            except KeyedValueError as e:
                raise e.below(name) from None
        for i, term in enumerate(self.terms):
            try:
                term.validate()
            except KeyedValueError as e:
                raise e.below(f"terms[{i}]") from None
        if self.limits.max_thrust_n > self.thrust_model.max_thrust_n:
            raise KeyedValueError(
                "limits.max_thrust_n",
                f"{self.limits.max_thrust_n} N exceeds the thrust model's "
                f"max_thrust_n = {self.thrust_model.max_thrust_n} N",
            )
        # An infinite zero_force_n would take every force for zero (level, minimum thrust).
        require_positive(self, "max_own_pose_age_s", "zero_force_n")

    @cached_property
    def _tick(self) -> _TickConstants:
        """What `step` derives from these params, computed on the first tick and kept."""
        return _TickConstants(self)


class _TickConstants:
    """The per-tick forms of an agent's params: constants derived, names and methods looked up."""

    __slots__ = (
        "force_law",
        "limiter",
        "max_own_pose_age_s",
        "objective",
        "thrust_model",
        "zero_force_n",
    )

    def __init__(self, params: AgentParams) -> None:
        self.objective = Objective(params.terms)
        self.force_law = ForceLaw(params.force_law)
        self.limiter = ThrustLimiter(params.limits)
        self.thrust_model = params.thrust_model
        self.max_own_pose_age_s = params.max_own_pose_age_s
        self.zero_force_n = params.zero_force_n


@dataclass(frozen=True)
class Reference:
    """The agent's current reference (already ramped: see `reference.ramp_toward`)."""

    position_enu_m: Vec3
    yaw_rad: float = 0.0
    """Desired heading of body x, ENU (from east, counter-clockwise), rad."""
    velocity_enu_m_s: Vec3 = since_schema(3, ZERO)
    """The reference's own velocity, m/s: the rate its ramp moves it at this tick. While an
    objective term runs, the damping acts on the velocity relative to it, σ(k_v (v − v_ref)):
    the rate of the tracking error, so that a vehicle keeps up with a moving reference instead
    of lagging it by k_v v_ref / k. Zero (the thesis' law, damping on v) but while landing
    (`reference.ramp_velocity`); records of older logs read zero."""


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
    """σ_β(k_v (v − v_ref)), the damping force subtracted in the law, N."""


_NO_GRADIENT: Vec3 = (0.0, 0.0, 0.0)


def step(
    state: ControllerState, inputs: TickInputs, params: AgentParams
) -> tuple[ControllerState, TickOutputs]:
    """Run one tick; see the module docstring. `params` must have been validated."""
    time_s = inputs.time_s
    last_time_s = state.last_time_s
    v = inputs.velocity_enu_m_s
    ref = inputs.reference
    p_ref, yaw_rad, v_ref = ref.position_enu_m, ref.yaw_rad, ref.velocity_enu_m_s
    moving = v_ref != ZERO  # a NaN too: it is checked below
    p = inputs.position_enu_m
    # A sum of finite values is finite unless it overflows, so one isfinite call checks every
    # input in the usual case; `_check_finite` names the first one that is not.
    total = time_s + v[0] + v[1] + v[2] + p_ref[0] + p_ref[1] + p_ref[2] + yaw_rad
    if p is not None:
        total += p[0] + p[1] + p[2]
    if moving:
        total += v_ref[0] + v_ref[1] + v_ref[2]
    if not isfinite(total):
        _check_finite(inputs, last_time_s)
    if last_time_s is not None and time_s < last_time_s:
        raise ValueError(f"tick time went backwards: {time_s} s after {last_time_s} s")
    c: _TickConstants = params._tick
    stale = p is None or not inputs.pose_age_s <= c.max_own_pose_age_s
    objective: ObjectiveSum
    if stale or p is None:
        objective = _NO_GRADIENT, 0.0, (), (), c.objective.names
    else:
        bodies = inputs.bodies
        for name, pos in bodies.items():
            if pos is not None and not isfinite(pos[0] + pos[1] + pos[2]) and not is_finite(pos):
                raise ValueError(f"position of body {name!r} must be finite or None, got {pos}")
        objective = c.objective(p, bodies, p_ref)
    gradient, psi, psi_terms, active, dropped = objective
    if moving and active:
        # Damping on the tracking error's rate. With no term running (own pose stale, or the
        # fail-safe's params) ψ = 0 and the law is the thesis' fail-safe: damping on v alone.
        v = (v[0] - v_ref[0], v[1] - v_ref[1], v[2] - v_ref[2])

    force_request, damping, saturated = c.force_law(v, gradient)
    fx, fy, fz, tilt, max_thrust, min_thrust = c.limiter(*force_request)
    q, thrust_n, zero_force = attitude_thrust(fx, fy, fz, yaw_rad, c.zero_force_n)
    thrust_norm = thrust_n_to_normalized(thrust_n, c.thrust_model)

    limits: tuple[str, ...] = ()
    if saturated or tilt or max_thrust or min_thrust or zero_force:
        limits = (("damping_saturation",) if saturated else ()) + limit_names(
            tilt, max_thrust, min_thrust
        ) + (("zero_force",) if zero_force else ())
    ticks = state.ticks
    outputs: TickOutputs = record(TickOutputs, {
        "force_request_enu_n": force_request,
        "force_enu_n": (fx, fy, fz),
        "q_enu_flu": q,
        "thrust_n": thrust_n,
        "thrust_norm": thrust_norm,
        "psi": psi,
        "psi_terms": psi_terms,
        "active_terms": active,
        "dropped_terms": dropped,
        "terms_changed": ticks > 0 and dropped != state.dropped_terms,
        "limits_active": limits,
        "own_position_stale": stale,
        "objective_gradient_n": gradient,
        "damping_n": damping,
    })
    new_state: ControllerState = record(ControllerState, {
        "last_time_s": time_s, "ticks": ticks + 1, "dropped_terms": dropped,
    })
    return new_state, outputs


def _check_finite(inputs: TickInputs, last_time_s: float | None) -> None:
    """Raise ValueError naming the first input of `step` that is not finite, in `step`'s order
    of checks: the time, its order (left to `step`), velocity, reference, position. None: the sum
    of finite values overflowed, which is fine."""
    time_s = inputs.time_s
    if not isfinite(time_s):
        raise ValueError(f"tick time must be finite, got {time_s}")
    if last_time_s is not None and time_s < last_time_s:
        return  # `step` says the time went backwards
    if not is_finite(inputs.velocity_enu_m_s):
        raise ValueError(f"own velocity must be finite, got {inputs.velocity_enu_m_s}")
    ref = inputs.reference
    if not (is_finite(ref.position_enu_m) and isfinite(ref.yaw_rad)
            and is_finite(ref.velocity_enu_m_s)):
        raise ValueError(f"reference must be finite, got {ref}")
    p = inputs.position_enu_m
    if p is not None and not is_finite(p):
        raise ValueError(f"own position must be finite or None, got {p}")
