"""The end of a transport: when the load rests on the floor again, its weight leaves the team.

While the load hangs, each agent's gravity term carries its load share (the force law's
(m_i + w_i) g). Once the load is back on the floor that share is no longer lifted: kept in the
law, it holds the vehicle up against its landing reference (a follower tracks the landed leader
only to within w_i g / k). The lockstep simulator and the companion both drop it when mocap sees
the load back at the height it rested at before take-off.
"""

from __future__ import annotations

import dataclasses

from coop_fc.core.agent_controller import AgentParams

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
