"""The landing's params and reference start, and the load's share leaving the gravity term once
the load rests again (coop_fc.core.landing)."""

from __future__ import annotations

import dataclasses

from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.force_law import ForceLawParams
from coop_fc.core.landing import (
    LOAD_DOWN_M,
    landing_params,
    landing_start_reference,
    load_is_down,
    own_landing_axes,
    without_load_share,
)
from coop_fc.core.objective_catalogue import ObjectiveKind, ObjectiveSpec, build_terms
from coop_fc.core.objectives import AltitudeHold, HorizontalOffsetFrom, OffsetFrom
from coop_fc.core.thrust_limits import ThrustLimits
from coop_fc.core.thrust_model import ThrustModel


def test_the_load_is_down_only_within_the_band_above_its_resting_height():
    assert load_is_down(0.05 + LOAD_DOWN_M - 1e-6, 0.05)
    assert not load_is_down(0.05 + LOAD_DOWN_M, 0.05)
    assert not load_is_down(1.2, 0.05)


FORMATION = ObjectiveSpec("formation", follower_gain_n_per_m=4.0,
                          offsets_enu_m={"left": (-0.87, 0.5, 0.1), "right": (-0.87, -0.5, 0.0)})


def agent(name: str, kind: ObjectiveKind = "formation") -> AgentParams:
    return AgentParams(
        agent=name,
        force_law=ForceLawParams(mass_kg=1.5, load_share_kg=0.435, damping_n_s_per_m=2.7),
        terms=build_terms(dataclasses.replace(FORMATION, kind=kind), name),
        limits=ThrustLimits(min_thrust_n=2.0, max_thrust_n=38.0, max_tilt_rad=0.6),
        thrust_model=ThrustModel(max_thrust_n=40.0),
    )


def test_a_formation_follower_lands_on_a_horizontal_offset_and_an_altitude_of_its_own():
    flying = agent("left")
    landing = landing_params(flying)
    assert flying.terms[0] == OffsetFrom("leader", (-0.87, 0.5, 0.1), 4.0)
    assert landing.terms[:2] == (HorizontalOffsetFrom("leader", (-0.87, 0.5), 4.0),
                                 AltitudeHold(4.0))
    assert landing.terms[2:] == flying.terms[1:]  # the separation barriers, as they were
    assert dataclasses.replace(landing, terms=flying.terms) == flying  # only the terms change
    assert landing_params(landing) is landing
    assert own_landing_axes(flying) == (2,) and own_landing_axes(landing) == ()
    # Its landing starts from its own height; x and y stay (no term of its reads them).
    start = landing_start_reference((0.3, 1.0, 1.6), (0.2, 0.9, 1.35), flying)
    assert start == (0.3, 1.0, 1.35)


def test_every_other_agent_lands_on_the_params_and_reference_it_flew_with():
    kind: ObjectiveKind
    for name, kind in (("leader", "formation"), ("follower", "leader_follower"),
                       ("leader", "leader_follower"), ("follower", "bounded_altitude")):
        flying = agent(name, kind)
        assert landing_params(flying) is flying, (name, kind)
        assert own_landing_axes(flying) == ()
        assert landing_start_reference((0.3, 1.0, 1.6), (0.2, 0.9, 1.35), flying) == (
            0.3, 1.0, 1.6)


def test_without_load_share_changes_the_share_and_nothing_else():
    params = agent("follower", "leader_follower")
    unloaded = without_load_share(params)
    assert unloaded.force_law.load_share_kg == 0.0
    restored = dataclasses.replace(
        unloaded, force_law=dataclasses.replace(unloaded.force_law, load_share_kg=0.435)
    )
    assert restored == params
