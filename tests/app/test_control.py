"""The companion's controller set-up: AgentParams from the config, the fail-safe variant, and
the final guard before the wire."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from coop_fc.app.config import load_config
from coop_fc.app.control import agent_params, failsafe_params, final_guard, idle_setpoint
from coop_fc.core import agent_controller, quat
from coop_fc.core.agent_controller import ControllerState, Reference, TickInputs

FOLLOWER = Path(__file__).resolve().parents[2] / "configs" / "companions" / "thesis-follower.toml"


def test_params_follow_the_config():
    overrides = ("control.damping_n_s_per_m=5.5", "supervisor.own_mocap_stale_s=0.15")
    cfg = load_config(FOLLOWER, overrides)
    p = agent_params(cfg, 1.2)
    assert p.agent == "follower"
    assert p.force_law.damping_n_s_per_m == 5.5
    assert p.force_law.mass_kg == 1.5 and p.force_law.load_share_kg == 0.15
    assert p.limits.max_thrust_n == pytest.approx(0.9 * 29.44)
    assert p.limits.max_tilt_rad == 0.5
    assert p.max_own_pose_age_s == 0.15  # the core and the supervisor agree on staleness
    spacing = [t for t in p.terms if type(t).__name__ == "SpacingBarrier"]
    assert len(spacing) == 1 and 1.2 in vars(spacing[0]).values()


def _inputs(bodies):
    return TickInputs(
        time_s=1.0,
        position_enu_m=(0.0, 1.0, 1.5),
        velocity_enu_m_s=(0.2, 0.0, 0.0),
        pose_age_s=0.01,
        reference=Reference((0.0, 1.0, 1.6), 0.0),
        bodies=bodies,
    )


def test_failsafe_params_keep_damping_and_gravity_and_drop_the_objective():
    p = agent_params(load_config(FOLLOWER), 1.0)
    _, nominal = agent_controller.step(ControllerState(), _inputs({"leader": (0.3, 0.0, 1.6)}), p)
    _, failsafe = agent_controller.step(
        ControllerState(), _inputs({"leader": (0.3, 0.0, 1.6)}), failsafe_params(p)
    )
    assert nominal.psi > 0.0 and nominal.objective_gradient_n != (0.0, 0.0, 0.0)
    assert failsafe.psi == 0.0 and failsafe.objective_gradient_n == (0.0, 0.0, 0.0)
    assert failsafe.damping_n == nominal.damping_n == pytest.approx((0.8, 0.0, 0.0))
    lift = (1.5 + 0.15) * p.force_law.gravity_m_s2
    assert failsafe.force_request_enu_n == pytest.approx((-0.8, 0.0, lift))


def test_a_stale_neighbour_drops_exactly_its_terms():
    p = agent_params(load_config(FOLLOWER), 1.0)
    _, out = agent_controller.step(ControllerState(), _inputs({"leader": None}), p)
    assert out.dropped_terms and set(out.dropped_terms) | set(out.active_terms) == {
        t.name for t in p.terms}
    assert out.active_terms  # the altitude hold needs no neighbour


def test_final_guard_passes_safe_setpoints_and_withholds_the_rest():
    q_level, zero = idle_setpoint(0.3)
    assert final_guard(q_level, zero, 0.5) == (q_level, 0.0)
    tilted = quat.from_axis_angle((1.0, 0.0, 0.0), 0.4)
    assert final_guard(tilted, 0.6, 0.5) == (tilted, 0.6)
    assert final_guard(quat.from_axis_angle((1.0, 0.0, 0.0), 0.6), 0.6, 0.5) is None
    assert final_guard((math.nan, 0.0, 0.0, 1.0), 0.5, 0.5) is None
    assert final_guard((1.0, 0.0, 0.0, 0.1), 0.5, 0.5) is None  # not unit
    assert final_guard(q_level, 1.01, 0.5) is None
    assert final_guard(q_level, -0.01, 0.5) is None
    assert final_guard(q_level, math.inf, 0.5) is None
