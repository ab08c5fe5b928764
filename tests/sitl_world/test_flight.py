"""The lockstep companion: agent_controller.step on the filtered mocap state, landing and fail-safe
parameters, and flights on noisy, delayed mocap with the core's reference ramp."""

import math

import numpy as np
import pytest

from coop_fc.core.objectives import OffsetFrom
from sitl.flight import AgentSetup, CompanionAgent
from sitl.lockstep import run
from sitl.outcome import summarize
from sitl.scenario import load_scenario

MOCAP_PERIOD_S = 1.0 / 120.0


def follower() -> CompanionAgent:
    return CompanionAgent(AgentSetup.from_scenario(load_scenario("thesis-experiment"), 1))


def fly_past(agent: CompanionAgent, speed_m_s: float, samples: int) -> float:
    """Feed mocap samples of the agent moving along +x at speed_m_s; the last stamp, s."""
    t = 0.0
    for k in range(samples):
        t = k * MOCAP_PERIOD_S
        agent.observe(t, (speed_m_s * t, 0.5, 1.6))
    return t


def test_damping_uses_the_velocity_filtered_from_mocap_positions():
    agent = follower()
    t = fly_past(agent, 1.0, 60)
    out = agent.step(t, {"leader": (0.5, -0.5, 1.6)}, (0.5, 0.5, 1.6))
    assert agent.filter.velocity_enu_m_s[0] == pytest.approx(1.0, abs=0.02)
    # σ(c v) with c = 4 N s/m on 1 m/s along x, below the 6 N damping limit (subtracted).
    assert out.tick.damping_n[0] == pytest.approx(4.0, abs=0.1)
    assert abs(out.tick.damping_n[1]) < 0.05 and abs(out.tick.damping_n[2]) < 0.05
    assert not out.tick.own_position_stale


def test_before_the_first_mocap_sample_every_term_is_dropped_and_the_setpoint_is_finite():
    agent = follower()
    out = agent.step(0.0, {"leader": None}, (0.0, 0.5, 0.0))
    assert out.tick.own_position_stale
    assert out.dropped_terms == tuple(t.name for t in agent.setup.params.terms)
    assert all(math.isfinite(c) for c in out.tick.q_enu_flu)
    assert 0.0 <= out.tick.thrust_norm <= 1.0


def test_a_landed_load_drops_exactly_its_share_of_the_gravity_term():
    carrying, landed = follower(), follower()
    args = ({"leader": (0.0, -0.5, 1.6)}, (0.0, 0.5, 1.6))
    for agent in (carrying, landed):
        fly_past(agent, 0.0, 10)
    up = carrying.step(0.1, *args).tick.force_enu_n[2]
    down = landed.step(0.1, *args, load_landed=True).tick.force_enu_n[2]
    share_kg = carrying.setup.params.force_law.load_share_kg
    assert share_kg == pytest.approx(0.15)  # half the 0.3 kg bar
    assert up - down == pytest.approx(share_kg * 9.81, rel=1e-6)


def test_failsafe_runs_no_objective_term_and_reports_them_all_dropped():
    agent = follower()
    fly_past(agent, 0.0, 10)
    out = agent.step(0.1, {"leader": (3.0, -0.5, 1.6)}, (0.0, 0.5, 1.6), failsafe=True)
    assert out.tick.objective_gradient_n == (0.0, 0.0, 0.0)
    assert out.tick.active_terms == ()
    assert set(out.dropped_terms) == {t.name for t in agent.setup.params.terms}


def plate(name: str) -> CompanionAgent:
    loaded = load_scenario("three-agents-plate")
    names = [v.name for v in loaded.scenario.vehicles]
    return CompanionAgent(AgentSetup.from_scenario(loaded, names.index(name)))


def test_a_landing_formation_follower_pulls_on_its_own_altitude_not_the_leaders():
    """The leader 0.5 m below the follower, the follower on its reference: flying, the 3D
    offset pulls it down to the leader's height; landing, only its own reference counts."""
    agent = plate("left")
    assert agent.own_landing_reference and not plate("leader").own_landing_reference
    t = 0.0
    for i in range(10):
        t = i * MOCAP_PERIOD_S
        agent.observe(t, (-0.2887, 0.5, 1.6))
    bodies = {"leader": (0.5774, 0.0, 1.1), "right": (-0.2887, -0.5, 1.6)}
    ref = agent.landing_reference((0.5774, 0.0, 1.1))
    assert ref == (0.5774, 0.0, 1.6)  # its own height, the leader's x and y (read by no term)
    offset = agent.setup.params.terms[0]
    assert isinstance(offset, OffsetFrom)
    k = offset.gain_n_per_m
    fly = agent.step(t, bodies, ref).tick.objective_gradient_n
    land = agent.step(t, bodies, ref, landing=True).tick.objective_gradient_n
    assert fly[2] == pytest.approx(k * 0.5) and land[2] == pytest.approx(0.0, abs=1e-12)
    low = agent.step(t, bodies, (*ref[:2], 1.4), landing=True).tick.objective_gradient_n
    assert low[2] == pytest.approx(k * 0.2)
    # Horizontally the offset from the leader pulls alike, flying or landing.
    assert land[:2] == pytest.approx(fly[:2], abs=1e-12)


def test_noisy_delayed_mocap_flight_succeeds_with_the_reference_ramped_at_its_limits():
    loaded = load_scenario("thesis-experiment",
                           ("sim.mocap_noise_m=0.001", "sim.mocap_latency_s=0.01"))
    result = run(loaded)
    summary = summarize(result)
    assert summary["success"], summary["criteria"]
    a = result.trace.arrays()
    step = np.diff(a["reference_p"][:, 0, :], axis=0)
    dt = np.diff(a["t_s"])
    horizontal = np.hypot(step[:, 0], step[:, 1]) / dt
    vertical = np.abs(step[:, 2]) / dt
    sc = loaded.scenario
    assert horizontal.max() <= sc.controller.reference_speed_m_s * (1 + 1e-6)
    assert horizontal.max() >= 0.99 * sc.controller.reference_speed_m_s
    takeoff = a["phase"][1:] == "takeoff"
    land = a["phase"][1:] == "land"
    assert vertical[takeoff].max() == pytest.approx(sc.mission.climb_speed_m_s, rel=1e-6)
    assert vertical[land].max() == pytest.approx(sc.mission.land_speed_m_s, rel=1e-6)
