"""The per-tick forms behind `agent_controller.step` compute exactly what the public functions do.

`step` runs on constants derived once per `AgentParams` and on inlined arithmetic; replay needs
its outputs to stay bit for bit what composing the documented functions gives, so these tests
compare bit patterns (signed zeros included), not approximations.
"""

import dataclasses
import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.core import quat
from coop_fc.core.agent_controller import (
    AgentParams,
    ControllerState,
    Reference,
    TickInputs,
    TickOutputs,
    step,
)
from coop_fc.core.attitude import attitude_thrust, tilt_quaternion
from coop_fc.core.force_law import ForceLawParams, force_law
from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from coop_fc.core.objectives import evaluate_objective
from coop_fc.core.saturation import saturation_of
from coop_fc.core.thrust_limits import ThrustLimits, limit_thrust_vector
from coop_fc.core.thrust_model import ThrustModel, thrust_n_to_normalized
from coop_fc.core.velocity_filter import VelocityFilterParams, VelocityFilterState, update

SPEC = ObjectiveSpec("leader_follower", spacing_m=1.0)


def make_params(agent="follower", kind="norm", beta=5.0, quadratic=0.3):
    params = AgentParams(
        agent=agent,
        force_law=ForceLawParams(1.5, 0.435, 2.7, damping_limit_n=beta, saturation=kind),
        terms=build_terms(SPEC, agent),
        limits=ThrustLimits(min_thrust_n=2.0, max_thrust_n=38.0, max_tilt_rad=0.6),
        thrust_model=ThrustModel(max_thrust_n=40.0, quadratic_factor=quadratic),
    )
    params.validate()
    return params


def bits(x):
    """Bit pattern of a float, or of every float inside nested tuples."""
    if isinstance(x, float):
        return struct.pack("<d", x)
    if isinstance(x, tuple):
        return tuple(bits(c) for c in x)
    return x


def composed_attitude(force, yaw_rad):
    """Theorem D.1.1 with yaw as a composition of the `quat` functions (the reference form)."""
    f = math.hypot(*force)
    if f < 1e-6:
        return quat.canonical(quat.from_yaw(yaw_rad)), 0.0, True
    n = (force[0] / f, force[1] / f, force[2] / f)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    xb = (c * n[2], s * n[2], -s * n[1] - c * n[0])
    xn = math.sqrt(xb[0] * xb[0] + xb[1] * xb[1] + xb[2] * xb[2])
    if xn < 1e-9:
        xb = (c, s, 0.0)
    else:
        k = (-1.0 if n[2] < 0.0 else 1.0) / xn
        xb = (k * xb[0], k * xb[1], k * xb[2])
    q_tilt = tilt_quaternion(n)
    v = quat.rotate(quat.conj(q_tilt), xb)
    q = quat.mul(q_tilt, quat.from_yaw(math.atan2(v[1], v[0])))
    return quat.canonical(quat.normalize(q)), f, False


component = st.one_of(st.sampled_from([0.0, -0.0, 1e-12, -1e-12]), st.floats(-60.0, 60.0))
forces = st.tuples(component, component, component)
yaws = st.one_of(st.sampled_from([0.0, -0.0, math.pi, -math.pi / 2]), st.floats(-7.0, 7.0))


@given(forces, yaws)
def test_attitude_is_bit_identical_to_composing_the_quaternion_functions(
    force: tuple[float, float, float], yaw: float
):
    assert bits(attitude_thrust(*force, yaw, 1e-6)) == bits(composed_attitude(force, yaw))


def test_level_hover_keeps_its_signed_zeros():
    # Hover is the common case, and its quaternion holds zeros whose sign reaches the log.
    for yaw in (0.0, -0.0, 0.3, -2.0):
        force = (0.0, -0.0, 20.0)
        assert bits(attitude_thrust(*force, yaw, 1e-6)) == bits(composed_attitude(force, yaw))


big = st.floats(-1e3, 1e3)
vectors = st.tuples(big, big, big)
params_cases = st.sampled_from([
    make_params(), make_params("leader"), make_params(kind="per_axis", beta=3.0),
    make_params(beta=None, quadratic=0.0), make_params(quadratic=1.0),
])


@given(params_cases, vectors, vectors, vectors, st.one_of(st.none(), vectors), yaws)
def test_step_equals_the_public_functions_composed(params, p, v, ref, leader, yaw):
    _, out = step(ControllerState(), TickInputs(1.0, p, v, 0.01, Reference(ref, yaw),
                                                {"leader": leader}), params)
    objective = evaluate_objective(params.terms, p, {"leader": leader}, ref)
    law = force_law(v, objective.gradient_n, params.force_law)
    force, flags = limit_thrust_vector(law.force_enu_n, params.limits)
    q, thrust_n, zero = composed_attitude(force, yaw)
    assert bits(out.objective_gradient_n) == bits(objective.gradient_n)
    assert bits(out.psi_terms) == bits(objective.terms)
    assert out.dropped_terms == objective.dropped
    assert bits(out.force_request_enu_n) == bits(law.force_enu_n)
    assert bits(out.damping_n) == bits(law.damping_n)
    assert bits(out.force_enu_n) == bits(force)
    assert bits(out.q_enu_flu) == bits(q) and bits(out.thrust_n) == bits(thrust_n)
    assert bits(out.thrust_norm) == bits(thrust_n_to_normalized(thrust_n, params.thrust_model))
    expected = (("damping_saturation",) if law.damping_saturated else ()) + flags.names()
    assert out.limits_active == expected + (("zero_force",) if zero else ())


def test_step_records_are_those_their_constructors_make():
    params = make_params()
    inputs = TickInputs(2.0, (0.1, 0.9, 1.4), (0.2, -0.1, 0.05), 0.01,
                        Reference((0.0, 0.0, 1.5), 0.3), {"leader": (0.0, 0.0, 1.5)})
    state, out = step(ControllerState(), inputs, params)
    for record in (state, out):
        cls = type(record)
        names = [f.name for f in dataclasses.fields(cls)]
        assert list(vars(record)) == names  # the flight-log codec encodes in this order
        rebuilt = cls(**vars(record))
        assert rebuilt == record and repr(rebuilt) == repr(record)
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(record, names[0], 5)  # a field of each record (TickOutputs has no `ticks`)
    assert state == ControllerState(2.0, 1, ())
    assert isinstance(out, TickOutputs) and out.active_terms == tuple(n for n, _ in out.psi_terms)


def test_changed_params_take_effect_on_the_next_tick():
    params = make_params("leader")
    inputs = TickInputs(1.0, (-30.0, 0.0, 1.5), (0.0, 0.0, 0.0), 0.01,
                        Reference((0.0, 0.0, 1.5)))
    _, out = step(ControllerState(), inputs, params)
    assert quat.tilt_rad(out.q_enu_flu) == pytest.approx(0.6)
    steeper = dataclasses.replace(params, limits=dataclasses.replace(params.limits,
                                                                     max_tilt_rad=0.3))
    _, out = step(ControllerState(), inputs, steeper)
    assert quat.tilt_rad(out.q_enu_flu) == pytest.approx(0.3)
    lighter = dataclasses.replace(params, force_law=dataclasses.replace(params.force_law,
                                                                        load_share_kg=0.0))
    _, out = step(ControllerState(), dataclasses.replace(inputs, position_enu_m=(0.0, 0.0, 1.5)),
                  lighter)
    assert out.force_enu_n[2] == pytest.approx(1.5 * 9.81)


def test_ticks_leave_the_terms_holding_only_their_fields():
    # The flight-log codec encodes a term from its instance dict: nothing may be cached there.
    params = make_params()
    step(ControllerState(), TickInputs(1.0, (0.0, 1.0, 1.5), (0.0, 0.0, 0.0), 0.01,
                                       Reference((0.0, 0.0, 1.5)), {"leader": (0.0, 0.0, 1.5)}),
         params)
    for term in params.terms:
        assert list(vars(term)) == [f.name for f in dataclasses.fields(term)]


def test_unknown_saturation_kind_is_an_error_naming_the_known_ones():
    with pytest.raises(ValueError, match="known: norm, per_axis"):
        saturation_of("cubic")  # type: ignore[arg-type]
    params = dataclasses.replace(make_params(), force_law=dataclasses.replace(
        make_params().force_law, saturation="cubic"))
    with pytest.raises(ValueError, match="unknown saturation kind 'cubic'"):
        step(ControllerState(), TickInputs(1.0, None, (0.0, 0.0, 0.0), 0.0,
                                           Reference((0.0, 0.0, 1.5))), params)


def test_velocity_filter_states_are_those_their_constructor_makes():
    params = VelocityFilterParams()
    state = update(VelocityFilterState(), 0.0, (0.0, 0.0, 1.0), params)
    state = update(state, 0.01, (0.01, -0.0, 1.0), params)
    assert list(vars(state)) == [f.name for f in dataclasses.fields(VelocityFilterState)]
    assert VelocityFilterState(**vars(state)) == state and state.restarts == 1
    assert state.velocity_enu_m_s[0] > 0.0 and state.stamp_s == 0.01
    with pytest.raises(ValueError, match="sample must be finite"):
        update(state, 0.02, (math.inf, 0.0, 0.0), params)
