"""The load's share leaves the gravity term once the load rests again (coop_fc.core.landing)."""

from __future__ import annotations

import dataclasses

from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.force_law import ForceLawParams
from coop_fc.core.landing import LOAD_DOWN_M, load_is_down, without_load_share
from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from coop_fc.core.thrust_limits import ThrustLimits
from coop_fc.core.thrust_model import ThrustModel


def test_the_load_is_down_only_within_the_band_above_its_resting_height():
    assert load_is_down(0.05 + LOAD_DOWN_M - 1e-6, 0.05)
    assert not load_is_down(0.05 + LOAD_DOWN_M, 0.05)
    assert not load_is_down(1.2, 0.05)


def test_without_load_share_changes_the_share_and_nothing_else():
    params = AgentParams(
        agent="follower",
        force_law=ForceLawParams(mass_kg=1.5, load_share_kg=0.435, damping_n_s_per_m=2.7),
        terms=build_terms(ObjectiveSpec("leader_follower"), "follower"),
        limits=ThrustLimits(min_thrust_n=2.0, max_thrust_n=38.0, max_tilt_rad=0.6),
        thrust_model=ThrustModel(max_thrust_n=40.0),
    )
    unloaded = without_load_share(params)
    assert unloaded.force_law.load_share_kg == 0.0
    restored = dataclasses.replace(
        unloaded, force_law=dataclasses.replace(unloaded.force_law, load_share_kg=0.435)
    )
    assert restored == params
