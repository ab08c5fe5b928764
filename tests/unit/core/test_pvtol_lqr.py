"""LQR gains (3.52), (4.48)–(4.50); PVTOL linearisation (3.19)–(3.23), laws (3.46), (3.48)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.core.force_law import ForceLawParams, force_law
from coop_fc.core.impedance import impedance_force
from coop_fc.core.lqr import chain_lqr_gain
from coop_fc.core.objectives import PositionHold
from coop_fc.core.pvtol import (
    AxisTrajectory,
    PvtolControl,
    PvtolParams,
    PvtolState,
    decouple,
    force_regulation_control,
    state_transform,
    tracking_control,
)


def dynamics(s: PvtolState, control: PvtolControl, p: PvtolParams) -> PvtolState:
    """Test-local plant (3.3)–(3.5) with the thrust extension: derivatives of every state."""
    u = s.thrust_n
    return PvtolState(
        s.x_dot, -u * math.sin(s.theta) / p.mass_kg,
        s.z_dot, u * math.cos(s.theta) / p.mass_kg - p.gravity_m_s2,
        s.theta_dot, control.torque_n_m / p.inertia_kg_m2,
        s.thrust_rate_n_s, control.thrust_accel_n_s2,
    )


K_352 = (1.0, 2.91712925, 3.75482154, 2.74219676)
TABLE_3_1 = PvtolParams(mass_kg=1.8, inertia_kg_m2=0.79, gravity_m_s2=9.81)


def test_lqr_reproduces_the_chapter_3_gain():
    assert chain_lqr_gain((1.0, 1.0, 0.1, 0.01), 1.0) == pytest.approx(K_352, abs=1e-6)


def test_lqr_reproduces_the_chapter_4_pair_position_gain_first():
    k_position, k_velocity = chain_lqr_gain((10.0, 1.0), 1.0)
    assert k_position == pytest.approx(3.16227766, abs=1e-8)
    assert k_velocity == pytest.approx(2.70639157, abs=1e-8)
    assert k_position == pytest.approx(math.sqrt(10.0))


def add(s, d, h):
    return PvtolState(*(a + h * b for a, b in zip(vars(s).values(), vars(d).values(), strict=True)))


angle = st.floats(-1.2, 1.2)
small = st.floats(-3.0, 3.0)


@given(small, small, angle, small, st.floats(1.0, 40.0), small, small, small)
def test_decoupling_turns_the_pvtol_into_two_integrator_chains(xd, zd, th, dth, u, du, ut, ua):
    """dξ/dt along the true dynamics must equal (ẋ, ż, ξ5, ξ6 − g, ξ7, ξ8, u_tra, u_alt)."""
    p = TABLE_3_1
    s = PvtolState(0.3, xd, -0.2, zd, th, dth, u, du)
    control = decouple(s, ut, ua, p)
    f = dynamics(s, control, p)
    h = 1e-6
    hi, lo = state_transform(add(s, f, h), p), state_transform(add(s, f, -h), p)
    rate = [(a - b) / (2 * h) for a, b in zip(hi, lo, strict=True)]
    xi = state_transform(s, p)
    expected = [xi[2], xi[3], xi[4], xi[5] - p.gravity_m_s2, xi[6], xi[7], ut, ua]
    assert rate == pytest.approx(expected, rel=1e-5, abs=1e-5)


def test_state_transform_is_accelerations_and_jerks():
    s = PvtolState(1.0, 2.0, 3.0, 4.0, 0.0, 0.5, 18.0, 1.0)
    xi = state_transform(s, TABLE_3_1)
    # θ = 0: ẍ = 0, z̈ + g = u/m, x⁽³⁾ = −u θ̇/m, z⁽³⁾ = u̇/m.
    assert xi == pytest.approx((1.0, 3.0, 2.0, 4.0, 0.0, 10.0, -5.0, 1.0 / 1.8))


def test_guard_near_zero_thrust_is_finite_and_flagged():
    s = PvtolState(0.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.0, 0.0)
    out = decouple(s, 1.0, 1.0, TABLE_3_1)
    assert out.singular_guard and math.isfinite(out.torque_n_m)
    # The guarded τ is the one of |u| = singular_thrust_n; above the threshold no flag.
    at_threshold = PvtolState(0.0, 0.0, 0.0, 0.0, 0.1, 0.2, TABLE_3_1.singular_thrust_n, 0.0)
    reference = decouple(at_threshold, 1.0, 1.0, TABLE_3_1)
    assert not reference.singular_guard
    assert out.torque_n_m == pytest.approx(reference.torque_n_m, rel=1e-3)


def rk4(s, control_of, p, dt):
    def f(state):
        return dynamics(state, control_of(state), p)

    k1 = f(s)
    k2 = f(add(s, k1, dt / 2))
    k3 = f(add(s, k2, dt / 2))
    k4 = f(add(s, k3, dt))
    mix = PvtolState(*(
        (a + 2 * b + 2 * c + d) / 6.0 for a, b, c, d in zip(
            vars(k1).values(), vars(k2).values(), vars(k3).values(), vars(k4).values(),
            strict=True)
    ))
    return add(s, mix, dt)


def test_table_3_1_tracking_reaches_the_target_without_crossing_zero_thrust():
    p = TABLE_3_1
    s = PvtolState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01 * p.mass_kg, 0.0)
    x_d, z_d = AxisTrajectory(-1.0), AxisTrajectory(1.5)

    def law(state: PvtolState) -> PvtolControl:
        return tracking_control(state, x_d, z_d, K_352, K_352, p)

    min_thrust = s.thrust_n
    for _ in range(3000):
        s = rk4(s, law, p, 0.01)
        min_thrust = min(min_thrust, s.thrust_n)
    assert s.x == pytest.approx(-1.0, abs=1e-2)
    assert s.z == pytest.approx(1.5, abs=1e-2)
    assert s.thrust_n == pytest.approx(p.mass_kg * p.gravity_m_s2, rel=1e-3)
    assert min_thrust > 0.0


def test_force_regulation_drives_the_thrust_vector_to_the_requested_force():
    p = TABLE_3_1
    s = PvtolState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p.mass_kg * p.gravity_m_s2, 0.0)
    target = (-2.0, 20.0)

    def law(state: PvtolState) -> PvtolControl:
        return force_regulation_control(state, target, K_352, K_352, p)

    for _ in range(2000):
        s = rk4(s, law, p, 0.01)
    xi = state_transform(s, p)
    assert (p.mass_kg * xi[4], p.mass_kg * xi[5]) == pytest.approx(target, abs=1e-3)


def test_impedance_law_cancels_the_cable_and_matches_the_cooperative_law_when_ideal():
    m, w, g, k, kd = 1.7, 0.435, 9.81, 3.16227766, 2.70639157
    p, v, target = (0.2, -0.1, 1.4), (0.3, 0.0, -0.2), (0.0, 0.0, 1.5)
    cable = (0.0, 0.0, -w * g)  # vertical cable carrying the load share
    imp = impedance_force(p, v, target, cable, m, k, kd, g)
    params = ForceLawParams(mass_kg=m, load_share_kg=w, damping_n_s_per_m=kd, gravity_m_s2=g)
    _, grad = PositionHold(k).evaluate(p, {}, target)
    assert imp == pytest.approx(force_law(v, grad, params).force_enu_n)
    hover = impedance_force(target, (0.0, 0.0, 0.0), target, cable, m, k, kd, g)
    assert hover == pytest.approx((0.0, 0.0, (m + w) * g))
