"""Force → attitude (Theorem D.1.1 with yaw), thrust limits and thrust models."""

import math

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from coop_fc.core import frames, quat, vec
from coop_fc.core.attitude import force_to_attitude, tilt_quaternion
from coop_fc.core.thrust_limits import ThrustLimits, limit_thrust_vector
from coop_fc.core.thrust_model import ThrustModel, normalized_to_thrust_n, thrust_n_to_normalized

comp = st.floats(-50.0, 50.0, allow_nan=False)
yaws = st.floats(-math.pi, math.pi)


def body_z(q):
    return quat.rotate(q, (0.0, 0.0, 1.0))


def test_force_straight_up_gives_level_attitude_at_the_requested_yaw():
    out = force_to_attitude((0.0, 0.0, 20.0), 0.7)
    assert out.thrust_n == pytest.approx(20.0)
    roll, pitch, yaw = quat.to_euler_zyx(out.q_enu_flu)
    assert (roll, pitch, yaw) == pytest.approx((0.0, 0.0, 0.7), abs=1e-12)
    assert not out.zero_force


def test_force_tilted_east_with_nose_east_is_nose_down_in_frd():
    theta = math.radians(20.0)
    out = force_to_attitude((math.sin(theta), 0.0, math.cos(theta)), 0.0)
    roll, pitch, yaw = quat.to_euler_zyx(frames.q_enu_flu_to_ned_frd(out.q_enu_flu))
    # NED/FRD: nose east is yaw +90°, tilting the thrust forward is a negative pitch.
    assert (roll, pitch, yaw) == pytest.approx((0.0, -theta, math.pi / 2), abs=1e-12)


def test_force_tilted_east_with_nose_north_is_right_roll_in_frd():
    theta = math.radians(15.0)
    out = force_to_attitude((math.sin(theta), 0.0, math.cos(theta)), math.pi / 2)
    roll, pitch, yaw = quat.to_euler_zyx(frames.q_enu_flu_to_ned_frd(out.q_enu_flu))
    # Facing north, east is to the right: thrust tilted right is a positive (right-wing-down) roll.
    assert (roll, pitch, yaw) == pytest.approx((theta, 0.0, 0.0), abs=1e-12)


@given(st.tuples(comp, comp, comp), yaws)
def test_body_z_is_along_the_force_and_heading_equals_the_yaw(force, yaw):
    f = vec.norm(force)
    assume(f > 1e-3)
    out = force_to_attitude(force, yaw)
    q = out.q_enu_flu
    assert quat.norm(q) == pytest.approx(1.0)
    assert body_z(q) == pytest.approx(vec.scale(1.0 / f, force), abs=1e-9)
    assert out.thrust_n == pytest.approx(f)
    x_b = quat.rotate(q, (1.0, 0.0, 0.0))
    horizontal = math.hypot(x_b[0], x_b[1])
    if horizontal > 1e-6:
        heading = math.atan2(x_b[1], x_b[0])
        assert math.cos(heading - yaw) == pytest.approx(1.0, abs=1e-9)


@given(st.tuples(comp, comp, comp), yaws)
def test_q_and_minus_q_are_the_same_output(force, yaw):
    assume(vec.norm(force) > 1e-3)
    q = force_to_attitude(force, yaw).q_enu_flu
    assert q[0] >= 0.0
    neg = (-q[0], -q[1], -q[2], -q[3])
    assert quat.rotate(neg, (0.3, -0.2, 0.9)) == pytest.approx(quat.rotate(q, (0.3, -0.2, 0.9)))
    if q[0] > 0.0:  # at w = 0 (a half turn) both signs have w >= 0: the rotation is what counts
        assert quat.canonical(neg) == q


def test_zero_and_tiny_forces_give_the_flagged_safe_output_never_nan():
    for force in [(0.0, 0.0, 0.0), (1e-9, -1e-9, 0.0), (0.0, 0.0, -1e-12)]:
        out = force_to_attitude(force, 1.0)
        assert out.zero_force and out.thrust_n == 0.0
        assert out.q_enu_flu == pytest.approx(quat.from_yaw(1.0))
    out = force_to_attitude((1e-5, 0.0, 0.0), 0.0)
    assert not out.zero_force and all(math.isfinite(c) for c in out.q_enu_flu)


def test_antiparallel_force_does_not_divide_by_zero():
    out = force_to_attitude((0.0, 0.0, -5.0), 0.4)
    assert body_z(out.q_enu_flu) == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)
    x_b = quat.rotate(out.q_enu_flu, (1.0, 0.0, 0.0))
    assert x_b == pytest.approx((math.cos(0.4), math.sin(0.4), 0.0), abs=1e-12)
    near = force_to_attitude((1e-12, 0.0, -5.0), 0.0)
    assert all(math.isfinite(c) for c in near.q_enu_flu)
    assert tilt_quaternion((0.0, 0.0, -1.0)) == (0.0, 1.0, 0.0, 0.0)


LIMITS = ThrustLimits(min_thrust_n=2.0, max_thrust_n=40.0, max_tilt_rad=math.radians(30.0))


def test_feasible_force_is_unchanged():
    f, flags = limit_thrust_vector((3.0, -2.0, 20.0), LIMITS)
    assert f == (3.0, -2.0, 20.0) and not flags.any


def test_tilt_limit_keeps_vertical_force_and_heading_of_the_horizontal_part():
    f, flags = limit_thrust_vector((30.0, 40.0, 10.0), LIMITS)
    assert flags.names() == ("tilt",)
    assert f[2] == 10.0
    assert math.hypot(f[0], f[1]) == pytest.approx(10.0 * math.tan(math.radians(30.0)))
    assert f[1] / f[0] == pytest.approx(40.0 / 30.0)


def test_max_thrust_clips_vertical_first_then_horizontal():
    f, flags = limit_thrust_vector((0.0, 0.0, 100.0), LIMITS)
    assert f == (0.0, 0.0, 40.0) and flags.names() == ("max_thrust",)
    f, flags = limit_thrust_vector((30.0, 0.0, 38.0), LIMITS)
    assert flags.max_thrust and vec.norm(f) == pytest.approx(40.0) and f[2] == 38.0


def test_downward_or_zero_force_becomes_minimum_thrust_upright():
    for force in [(0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (5.0, 0.0, -1.0)]:
        f, flags = limit_thrust_vector(force, LIMITS)
        assert flags.min_thrust
        assert f == pytest.approx((0.0, 0.0, 2.0))


@given(st.tuples(comp, comp, st.floats(-100.0, 100.0)))
def test_limited_force_is_always_within_every_limit(force):
    f, _ = limit_thrust_vector(force, LIMITS)
    n = vec.norm(f)
    assert 2.0 - 1e-9 <= n <= 40.0 + 1e-9
    assert math.acos(min(1.0, f[2] / n)) <= math.radians(30.0) + 1e-9


def test_bad_limits_are_rejected():
    with pytest.raises(ValueError, match="max_tilt_rad"):
        ThrustLimits(1.0, 10.0, 2.0).validate()
    with pytest.raises(ValueError, match="min_thrust_n < max_thrust_n"):
        ThrustLimits(10.0, 5.0, 0.5).validate()


@pytest.mark.parametrize("factor", [0.0, 0.3, 1.0])
@given(u=st.floats(0.0, 1.0))
def test_thrust_model_round_trips(factor, u):
    model = ThrustModel(max_thrust_n=36.0, quadratic_factor=factor)
    thrust = normalized_to_thrust_n(u, model)
    assert thrust_n_to_normalized(thrust, model) == pytest.approx(u, abs=1e-9)


def test_thrust_models_hand_worked_values():
    linear = ThrustModel(max_thrust_n=40.0)
    assert thrust_n_to_normalized(10.0, linear) == pytest.approx(0.25)
    quadratic = ThrustModel(max_thrust_n=40.0, quadratic_factor=1.0)
    assert thrust_n_to_normalized(10.0, quadratic) == pytest.approx(0.5)
    px4 = ThrustModel(max_thrust_n=40.0, quadratic_factor=0.5)
    # 40 (0.5 u + 0.5 u²) = 12  →  u² + u − 0.6 = 0  →  u = (−1 + √3.4)/2
    assert thrust_n_to_normalized(12.0, px4) == pytest.approx((-1 + math.sqrt(3.4)) / 2)
    assert thrust_n_to_normalized(0.0, quadratic) == 0.0


def test_thrust_outside_the_model_range_is_an_error():
    model = ThrustModel(max_thrust_n=40.0)
    with pytest.raises(ValueError, match="outside the model's range"):
        thrust_n_to_normalized(41.0, model)
    with pytest.raises(ValueError, match="quadratic_factor"):
        ThrustModel(max_thrust_n=40.0, quadratic_factor=1.5).validate()


def test_near_antiparallel_and_subnormal_forces_stay_exact_and_finite():
    force = (0.0, 1e-4, -3.0)
    out = force_to_attitude(force, 0.0)
    assert body_z(out.q_enu_flu) == pytest.approx(vec.scale(1.0 / vec.norm(force), force),
                                                  abs=1e-12)
    for tiny in (6.5e-160, 2.2e-311):
        f, flags = limit_thrust_vector((0.0, 0.0, tiny), LIMITS)
        assert f == (0.0, 0.0, 2.0) and flags.min_thrust
