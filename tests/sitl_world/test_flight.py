"""The lockstep companion: agent_controller.step on the filtered mocap state, landing and fail-safe
parameters, and flights on noisy, delayed mocap with the core's reference ramp."""

import math

import numpy as np
import pytest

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
