"""The agent controller tick: terms present/dropped, fail-safe, limits, finite outputs."""

import dataclasses
import math
import re
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.core import quat, vec
from coop_fc.core.agent_controller import (
    AgentParams,
    ControllerState,
    Reference,
    TickInputs,
    step,
)
from coop_fc.core.force_law import ForceLawParams
from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from coop_fc.core.thrust_limits import ThrustLimits
from coop_fc.core.thrust_model import ThrustModel

G = 9.81
M, W = 1.5, 0.435
SPEC = ObjectiveSpec("leader_follower", leader_gain_n_per_m=3.16, follower_gain_n_per_m=3.16,
                     spacing_m=1.0)


def make_params(agent="leader", **law):
    base: dict[str, Any] = dict(mass_kg=M, load_share_kg=W, damping_n_s_per_m=2.7,
                                damping_limit_n=5.0)
    base.update(law)
    params = AgentParams(
        agent=agent,
        force_law=ForceLawParams(**base),
        terms=build_terms(SPEC, agent),
        limits=ThrustLimits(min_thrust_n=2.0, max_thrust_n=38.0, max_tilt_rad=math.radians(35)),
        thrust_model=ThrustModel(max_thrust_n=40.0),
    )
    params.validate()
    return params


LEADER = make_params()
FOLLOWER = make_params("follower")


def tick(params, p, v=(0.0, 0.0, 0.0), ref=(0.0, 0.0, 1.5), yaw=0.0, bodies=None, age=0.01,
         state=None, t=1.0, ref_v=vec.ZERO):
    inputs = TickInputs(t, p, v, age, Reference(ref, yaw, ref_v), bodies or {})
    return step(state or ControllerState(), inputs, params)


def test_hover_at_the_reference_is_level_with_weight_and_share_compensated():
    _, out = tick(LEADER, (0.0, 0.0, 1.5), yaw=0.5)
    assert out.force_enu_n == pytest.approx((0.0, 0.0, (M + W) * G))
    assert quat.to_euler_zyx(out.q_enu_flu) == pytest.approx((0.0, 0.0, 0.5), abs=1e-12)
    assert out.thrust_norm == pytest.approx((M + W) * G / 40.0)
    assert out.psi == 0.0 and out.active_terms == ("position_hold",)
    assert out.limits_active == () and not out.own_position_stale


def test_leader_east_of_its_reference_tilts_its_thrust_west():
    _, out = tick(LEADER, (0.5, 0.0, 1.5))
    assert out.force_enu_n[0] == pytest.approx(-3.16 * 0.5)
    assert quat.rotate(out.q_enu_flu, (0.0, 0.0, 1.0))[0] < 0.0
    assert out.psi == pytest.approx(0.5 * 3.16 * 0.25)


def test_follower_drops_exactly_the_terms_that_need_a_stale_leader_and_reports_it():
    bodies = {"leader": (0.0, 0.0, 1.5)}
    state, out = tick(FOLLOWER, (0.0, 1.0, 1.5), bodies=bodies)
    assert out.dropped_terms == () and not out.terms_changed
    assert set(out.active_terms) == {"align_x:leader", "spacing_y:leader", "altitude_hold"}
    state, out = tick(FOLLOWER, (0.2, 1.0, 1.2), bodies={"leader": None}, state=state, t=1.01)
    assert out.dropped_terms == ("align_x:leader", "spacing_y:leader")
    assert out.active_terms == ("altitude_hold",) and out.terms_changed
    assert out.objective_gradient_n == pytest.approx((0.0, 0.0, 3.16 * (1.2 - 1.5)))
    _, out = tick(FOLLOWER, (0.2, 1.0, 1.2), bodies={}, state=state, t=1.02)
    assert not out.terms_changed  # still dropped: no new transition


def test_stale_own_pose_falls_back_to_damping_only():
    v = (1.0, 0.0, -0.5)
    for p, age in (((3.0, 0.0, 1.5), 0.5), (None, 0.0), ((3.0, 0.0, 1.5), math.nan)):
        _, out = tick(LEADER, p, v=v, age=age)
        assert out.own_position_stale and out.dropped_terms == ("position_hold",)
        assert out.objective_gradient_n == (0.0, 0.0, 0.0)
        assert out.force_request_enu_n == pytest.approx((-2.7, 0.0, (M + W) * G + 1.35))


def test_the_damping_acts_on_the_velocity_relative_to_a_moving_reference():
    """A reference moving at v_ref (a landing's): σ(k_v (v − v_ref)), so a vehicle at its
    reference moving with it is damped by nothing; a still one (v_ref zero) is the thesis' law,
    the same setpoint to the bit as a reference given no velocity."""
    p, ref_v = (0.0, 0.0, 1.5), (0.0, 0.0, -0.6)
    _, along = tick(LEADER, p, v=ref_v, ref_v=ref_v)
    assert along.damping_n == (0.0, 0.0, 0.0)
    assert along.force_request_enu_n == pytest.approx((0.0, 0.0, (M + W) * G))
    _, slower = tick(LEADER, p, v=(0.1, 0.0, -0.4), ref_v=ref_v)
    assert slower.damping_n == pytest.approx((2.7 * 0.1, 0.0, 2.7 * 0.2))
    assert slower.force_request_enu_n == pytest.approx((-0.27, 0.0, (M + W) * G - 0.54))
    v = (0.1, 0.0, -0.4)
    inputs = TickInputs(1.0, p, v, 0.01, Reference((0.0, 0.0, 1.5)), {})
    assert tick(LEADER, p, v=v, ref_v=(0.0, 0.0, 0.0)) == step(ControllerState(), inputs, LEADER)
    assert tick(LEADER, p, v=v)[1].damping_n == pytest.approx((0.27, 0.0, -1.08))


def test_with_no_term_running_the_damping_ignores_the_references_velocity():
    """Own pose stale, or params with no terms (a companion's fail-safe law): ψ = 0 and the
    damping is on the vehicle's own velocity, the thesis' fail-safe law, wherever the reference
    goes."""
    v, ref_v = (1.0, 0.0, -0.5), (0.0, 0.0, -0.6)
    no_terms = dataclasses.replace(LEADER, terms=())
    for params, p, age in ((LEADER, (3.0, 0.0, 1.5), 0.5), (LEADER, None, 0.0),
                           (no_terms, (0.0, 0.0, 1.5), 0.01)):
        _, out = tick(params, p, v=v, age=age, ref_v=ref_v)
        assert out.active_terms == ()
        assert out.damping_n == pytest.approx((2.7, 0.0, -1.35))


def test_large_errors_are_limited_and_reported():
    _, out = tick(LEADER, (-30.0, 0.0, 1.5), v=(0.0, 0.0, 0.0))
    assert "tilt" in out.limits_active
    tilt = quat.tilt_rad(out.q_enu_flu)
    assert tilt == pytest.approx(math.radians(35))
    _, out = tick(LEADER, (0.0, 0.0, 100.0), v=(0.0, 0.0, 50.0))
    assert out.limits_active == ("damping_saturation", "min_thrust")
    assert out.thrust_n == pytest.approx(2.0)


def test_time_going_backwards_and_non_finite_inputs_are_errors():
    state, _ = tick(LEADER, (0.0, 0.0, 1.5), t=2.0)
    with pytest.raises(ValueError, match="backwards"):
        tick(LEADER, (0.0, 0.0, 1.5), state=state, t=1.0)
    with pytest.raises(ValueError, match="velocity"):
        tick(LEADER, (0.0, 0.0, 1.5), v=(math.inf, 0.0, 0.0))
    with pytest.raises(ValueError, match="body 'leader'"):
        tick(FOLLOWER, (0.0, 1.0, 1.5), bodies={"leader": (math.nan, 0.0, 0.0)})



@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_each_non_finite_input_is_named_and_huge_finite_inputs_pass(bad):
    """One sum checks every input on the usual path; a non-finite one is still named, in the
    order time, its order, velocity, reference, own position, and finite values whose sum
    overflows are no error."""
    state, _ = tick(LEADER, (0.0, 0.0, 1.5), t=2.0)
    p0 = (0.0, 0.0, 1.5)
    cases = [
        (dict(t=bad), "tick time must be finite"),
        (dict(v=(0.0, bad, 0.0)), "own velocity must be finite"),
        (dict(ref=(0.0, 0.0, bad)), "reference must be finite"),
        (dict(ref_v=(0.0, 0.0, bad)), "reference must be finite"),
        (dict(yaw=bad), "reference must be finite"),
        (dict(p=(bad, 0.0, 1.5)), "own position must be finite"),
        (dict(t=1.0, v=(bad, 0.0, 0.0)), "backwards"),  # the order comes before the velocity
    ]
    for kwargs, message in cases:
        kwargs.setdefault("p", p0)
        kwargs.setdefault("t", 3.0)
        with pytest.raises(ValueError, match=message):
            tick(LEADER, state=state, **kwargs)
    huge = 1.7e308  # time + yaw overflows; each is finite, and the law takes either
    _, out = tick(LEADER, p0, yaw=huge, t=huge)
    assert all(math.isfinite(c) for c in out.q_enu_flu)

@pytest.mark.parametrize(("change", "message"), [
    (dict(force_law=ForceLawParams(M, W, math.inf)),
     "force_law.damping_n_s_per_m: must be >= 0 and finite, got inf"),
    (dict(limits=ThrustLimits(2.0, math.inf, 0.5)),
     "limits.max_thrust_n: thrust limits need 0 <= min_thrust_n < max_thrust_n (finite), got "
     "2.0, inf"),
    (dict(thrust_model=ThrustModel(math.inf)),
     "thrust_model.max_thrust_n: must be positive and finite, got inf"),
    (dict(zero_force_n=math.inf), "zero_force_n: must be positive and finite, got inf"),
    (dict(max_own_pose_age_s=math.inf),
     "max_own_pose_age_s: must be positive and finite, got inf"),
])
def test_a_value_that_is_not_finite_is_refused_naming_its_part_and_field(change, message):
    """Refused before any tick: an infinite gain or mass would make a NaN force mid-flight, an
    infinite zero-force threshold would take every force for zero."""
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        dataclasses.replace(LEADER, **change).validate()


def test_limits_above_the_thrust_model_are_rejected():
    params = AgentParams("a", LEADER.force_law, (), ThrustLimits(1.0, 50.0, 0.5),
                         ThrustModel(max_thrust_n=40.0))
    with pytest.raises(ValueError, match="exceeds the thrust model"):
        params.validate()


big = st.floats(-1e4, 1e4, allow_nan=False)
vectors = st.tuples(big, big, big)


@given(vectors, vectors, vectors, st.one_of(st.none(), vectors), st.floats(-10, 10))
def test_outputs_are_always_finite_and_within_limits(p, v, ref, leader, yaw):
    _, out = tick(FOLLOWER, p, v=v, ref=ref, yaw=yaw, bodies={"leader": leader})
    assert all(math.isfinite(c) for c in out.q_enu_flu)
    assert quat.norm(out.q_enu_flu) == pytest.approx(1.0)
    assert 0.0 <= out.thrust_norm <= 1.0
    assert 2.0 - 1e-9 <= out.thrust_n <= 38.0 + 1e-9
    assert quat.tilt_rad(out.q_enu_flu) <= math.radians(35) + 1e-9


def test_closed_loop_point_mass_settles_at_the_reference():
    """Lockstep check: a point mass carrying its share of the load reaches a 2 m step."""
    dt, p, v = 0.01, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    state = ControllerState()
    ref = (2.0, -1.0, 1.5)
    for i in range(3000):
        state, out = tick(LEADER, p, v=v, ref=ref, yaw=0.3, state=state, t=i * dt)
        thrust = vec.scale(out.thrust_n, quat.rotate(out.q_enu_flu, (0.0, 0.0, 1.0)))
        accel = vec.sub(vec.scale(1.0 / M, thrust), (0.0, 0.0, (M + W) * G / M))
        v = vec.add(v, vec.scale(dt, accel))
        p = vec.add(p, vec.scale(dt, v))
    assert p == pytest.approx(ref, abs=1e-2)
    assert vec.norm(v) < 1e-2


def test_a_point_mass_keeps_up_with_a_descending_reference():
    """A reference ramping down at 0.5 m/s, its rate given: the point mass flies at it, where on
    the thesis' law (damping on its own velocity) it lags it by k_v v / k = 0.43 m."""
    dt, speed = 0.01, 0.5

    def fly(with_rate: bool) -> float:
        p, v = (0.0, 0.0, 3.0), (0.0, 0.0, 0.0)
        state = ControllerState()
        for i in range(500):
            ref = (0.0, 0.0, 3.0 - speed * i * dt)
            ref_v = (0.0, 0.0, -speed) if with_rate else vec.ZERO
            state, out = tick(LEADER, p, v=v, ref=ref, ref_v=ref_v, state=state, t=i * dt)
            thrust = vec.scale(out.thrust_n, quat.rotate(out.q_enu_flu, (0.0, 0.0, 1.0)))
            accel = vec.sub(vec.scale(1.0 / M, thrust), (0.0, 0.0, (M + W) * G / M))
            v = vec.add(v, vec.scale(dt, accel))
            p = vec.add(p, vec.scale(dt, v))
        return p[2] - ref[2]

    assert fly(with_rate=False) == pytest.approx(2.7 * speed / 3.16, abs=0.02)
    assert abs(fly(with_rate=True)) < 0.01
