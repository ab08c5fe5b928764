"""The landing's params, reference start and altitude ramp (a formation follower following a
faster leader down), and the load's share leaving the gravity term once the load rests again
(coop_fc.core.landing)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.force_law import ForceLawParams
from coop_fc.core.landing import (
    LOAD_DOWN_M,
    LandingLeader,
    landing_altitude_m,
    landing_leader,
    landing_params,
    landing_start_reference,
    load_is_down,
    own_landing_axes,
    without_load_share,
)
from coop_fc.core.objective_catalogue import ObjectiveKind, ObjectiveSpec, build_terms
from coop_fc.core.objectives import AltitudeHold, HorizontalOffsetFrom, OffsetFrom
from coop_fc.core.reference import ramp_velocity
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


def test_the_leader_a_formation_follower_follows_down_is_its_offsets_body_and_z():
    assert landing_leader(agent("left")) == LandingLeader("leader", 0.1)
    assert landing_leader(agent("right")) == LandingLeader("leader", 0.0)
    kind: ObjectiveKind
    for name, kind in (("leader", "formation"), ("follower", "leader_follower"),
                       ("follower", "academic")):
        assert landing_leader(agent(name, kind)) is None, (name, kind)


# One tick at 100 Hz of a landing from 1.2 m to a floor 0.3 m below a 0.08 m take-off point, at
# 0.3 m/s, a leader followed at up to 0.7 m/s.
DT_S, FLOOR_Z_M, LAND_MPS, CAP_MPS = 0.01, -0.22, 0.3, 0.7


def step(reference_z_m: float, leader_target_z_m: float | None) -> float:
    return landing_altitude_m(reference_z_m, FLOOR_Z_M, LAND_MPS, DT_S, leader_target_z_m,
                              CAP_MPS)


def test_a_leader_higher_held_or_not_seen_leaves_the_own_ramp():
    own = 1.2 - LAND_MPS * DT_S
    assert step(1.2, None) == pytest.approx(own, abs=1e-12)  # stale or absent
    assert step(1.2, 1.2) == pytest.approx(own, abs=1e-12)  # held where we are
    assert step(1.2, 1.6) == pytest.approx(own, abs=1e-12)  # above us
    assert step(1.2, math.nan) == pytest.approx(own, abs=1e-12)
    assert step(1.2, 1.2 - 0.5 * LAND_MPS * DT_S) == pytest.approx(own, abs=1e-12)
    # Without a leader the own ramp is ramp_toward's: it stops at the floor, climbs to it.
    assert landing_altitude_m(FLOOR_Z_M + 0.001, FLOOR_Z_M, LAND_MPS, DT_S) == FLOOR_Z_M
    assert landing_altitude_m(FLOOR_Z_M - 0.1, FLOOR_Z_M, LAND_MPS, DT_S) == pytest.approx(
        FLOOR_Z_M - 0.1 + LAND_MPS * DT_S, abs=1e-12)


def test_a_leader_descending_faster_is_followed_to_its_height():
    # 4 mm below the last reference: more than the own ramp's 3 mm a tick, within the cap's 7.
    assert step(1.2, 1.196) == pytest.approx(1.196, abs=1e-12)
    z = 1.2
    for k in range(1, 101):  # a leader at 0.55 m/s for a second, followed tick by tick
        z = step(z, 1.2 - 0.55 * k * DT_S)
        assert z == pytest.approx(1.2 - 0.55 * k * DT_S, abs=1e-12)


def test_a_falling_or_jumping_leader_pulls_at_most_at_the_cap():
    capped = 1.2 - CAP_MPS * DT_S
    assert step(1.2, 1.19) == pytest.approx(capped, abs=1e-12)
    assert step(1.2, -5.0) == pytest.approx(capped, abs=1e-12)  # a glitching pose
    z = 1.2
    for _ in range(50):  # a leader dropped to the floor: half a second at the cap
        z = step(z, 0.08)
    assert z == pytest.approx(1.2 - 50 * CAP_MPS * DT_S, abs=1e-9)


def test_never_below_the_floor_target():
    assert step(FLOOR_Z_M + 0.005, FLOOR_Z_M - 1.0) == FLOOR_Z_M
    assert step(FLOOR_Z_M, FLOOR_Z_M - 1.0) == FLOOR_Z_M
    # An offset below the leader's (a follower flying lower) does not take it under the floor.
    assert step(FLOOR_Z_M + 0.002, 0.08 - 0.5) == FLOOR_Z_M


def rate(reference_z_m: float, leader_target_z_m: float | None) -> float:
    """The landing reference's rate over one tick (what the force law damps about)."""
    after = step(reference_z_m, leader_target_z_m)
    return ramp_velocity((0.5, 0.2, reference_z_m), (0.5, 0.2, after), DT_S)[2]


def test_the_landing_references_rate_is_its_ramps_speed_bounded_and_zero_at_the_floor():
    """From the ramp's own two references, not a measurement: the own ramp's speed, the speed of
    a leader followed down, the cap for a leader that falls or jumps, and zero once the floor
    target is reached; the horizontal axes, held, move at none."""
    assert rate(1.2, None) == pytest.approx(-LAND_MPS)
    assert rate(1.2, 1.2 - 0.55 * DT_S) == pytest.approx(-0.55)
    assert rate(1.2, -5.0) == pytest.approx(-CAP_MPS)
    assert rate(FLOOR_Z_M, None) == 0.0 and rate(FLOOR_Z_M, FLOOR_Z_M - 1.0) == 0.0
    assert ramp_velocity((0.5, 0.2, 1.2), (0.5, 0.2, step(1.2, None)), DT_S)[:2] == (0.0, 0.0)
    with pytest.raises(ValueError, match=r"^dt_s must be > 0, got 0\.0$"):
        ramp_velocity((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), 0.0)
