"""The end of a transport: the landing's objective, and the load's weight leaving the team.

While landing an agent runs `landing_params` of the params it flew with: a formation follower
keeps its offset from the leader horizontally only and holds its altitude on a landing ramp of
its own (`objective_catalogue.landing_terms`), seeded from its own height when the landing
begins (`landing_start_reference`), so a leader that does not descend does not hold it up. The
companion switches to them as it enters its landing phase, the lockstep simulator as its
mission's landing begins.

While the load hangs, each agent's gravity term carries its load share (the force law's
(m_i + w_i) g). Once the load is back on the floor that share is no longer lifted: kept in the
law, it holds the vehicle up against its landing reference (to within w_i g / k of it). The
lockstep simulator and the companion both drop it when mocap sees
the load back at the height it rested at before take-off.
"""

from __future__ import annotations

import dataclasses

from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.objective_catalogue import landing_terms
from coop_fc.core.objectives import Term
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
