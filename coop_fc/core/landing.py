"""The end of a transport: the landing's objective, and the load's weight leaving the team.

While landing an agent runs `landing_params` of the params it flew with: a formation follower
keeps its offset from the leader horizontally only and holds its altitude on a landing ramp of
its own (`objective_catalogue.landing_terms`), seeded from its own height when the landing
begins (`landing_start_reference`), so a leader that does not descend does not hold it up. The
companion switches to them as it enters its landing phase, the lockstep simulator as its
mission's landing begins.

Each tick the landing's altitude reference is `landing_altitude_m`: every agent's ramps down at
the landing speed to the landing's floor target; a formation follower's goes lower where its
leader does (`landing_leader`: the leader's mocap height plus the follower's offset z), at a
capped speed, so behind a leader landing faster (its autopilot's own landing, say) the load
stays level, and a falling leader or a glitching leader pose cannot drag it down faster.

While the load hangs, each agent's gravity term carries its load share (the force law's
(m_i + w_i) g). Once the load is back on the floor that share is no longer lifted: kept in the
law, it holds the vehicle up against its landing reference (to within w_i g / k of it). The
lockstep simulator and the companion both drop it when mocap sees
the load back at the height it rested at before take-off.
"""

from __future__ import annotations

import dataclasses
import math

from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.objective_catalogue import landing_terms
from coop_fc.core.objectives import OffsetFrom, Term
from coop_fc.core.vec import Vec3

# The load counts as down when mocap sees it this close above its resting height, m.
LOAD_DOWN_M = 0.03


def load_is_down(load_z_m: float, rest_z_m: float) -> bool:
    """The load's mocap height is back within LOAD_DOWN_M of its resting height."""
    return load_z_m < rest_z_m + LOAD_DOWN_M


def without_load_share(params: AgentParams) -> AgentParams:
    """The same agent with no load share in its gravity term (validated)."""
    unloaded = dataclasses.replace(
        params, force_law=dataclasses.replace(params.force_law, load_share_kg=0.0)
    )
    unloaded.validate()
    return unloaded


def landing_params(params: AgentParams) -> AgentParams:
    """The agent's params while landing: its terms made `landing_terms` (validated); `params`
    itself when landing changes none of them (idempotent)."""
    terms = landing_terms(params.terms)
    if terms is params.terms:
        return params
    landing = dataclasses.replace(params, terms=terms)
    landing.validate()
    return landing


def _axes_read(terms: tuple[Term, ...]) -> set[int]:
    return {axis for term in terms for axis in term.reference_axes}


def own_landing_axes(params: AgentParams) -> tuple[int, ...]:
    """The reference axes the agent's landing terms read and the terms of `params` (those it
    flies with) do not: z for a formation follower, none for every other agent."""
    return tuple(sorted(_axes_read(landing_terms(params.terms)) - _axes_read(params.terms)))


def landing_start_reference(reference_enu_m: Vec3, position_enu_m: Vec3,
                            params: AgentParams) -> Vec3:
    """Where the agent's landing reference starts (`params`: those it flew with): its own
    position on its `own_landing_axes` (a formation follower flew at the leader's height plus
    its offset, which its reference never followed), the reference it had on every other."""
    own = own_landing_axes(params)
    r, p = reference_enu_m, position_enu_m
    return (p[0] if 0 in own else r[0], p[1] if 1 in own else r[1], p[2] if 2 in own else r[2])


@dataclasses.dataclass(frozen=True)
class LandingLeader:
    """The leader a formation follower follows down while landing."""

    body: str
    """Its mocap body (`OffsetFrom.body`)."""
    offset_z_m: float
    """The z of the follower's offset from it (ENU, m): the follower flew that far above it."""


def landing_leader(params: AgentParams) -> LandingLeader | None:
    """Whom the agent follows down while landing (`params`: those it flew with): the body and
    offset z of its `OffsetFrom` (the first, a formation follower's one), None for every other
    agent (those land on their own ramp only)."""
    for term in params.terms:
        if isinstance(term, OffsetFrom):
            return LandingLeader(term.body, term.offset_enu_m[2])
    return None


def landing_altitude_m(
    reference_z_m: float,
    floor_z_m: float,
    land_speed_mps: float,
    dt_s: float,
    leader_target_z_m: float | None = None,
    follow_max_speed_mps: float = 0.0,
) -> float:
    """The landing's altitude reference dt_s after `reference_z_m` (ENU z, m).

    Its own ramp: toward `floor_z_m`, the landing's target, at `land_speed_mps`, staying there
    once reached. With `leader_target_z_m` (a formation follower: its leader's mocap height
    plus its offset z; None when that pose is stale or absent) the lower of the own ramp and
    that target approached at most at `follow_max_speed_mps`, never below the floor: it comes
    down no slower than its own ramp, with a leader that descends faster, and no faster than
    the cap whatever the leader's pose does (falls, or jumps).
    """
    dz = floor_z_m - reference_z_m
    step_m = land_speed_mps * dt_s
    own = floor_z_m if abs(dz) <= step_m else reference_z_m + math.copysign(step_m, dz)
    if leader_target_z_m is None or not math.isfinite(leader_target_z_m):
        return own
    follow = max(leader_target_z_m, reference_z_m - follow_max_speed_mps * dt_s)
    return min(own, max(follow, floor_z_m))
