"""Force law (4.33)/(4.37) and the passivity-preserving saturations."""

import itertools
import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.core import vec
from coop_fc.core.force_law import ForceLawParams, force_law, planar_to_vec3, vec3_to_planar
from coop_fc.core.saturation import saturate

finite = st.floats(-1e3, 1e3, allow_nan=False)
vectors = st.tuples(finite, finite, finite)


def params(**kw):
    base: dict[str, Any] = dict(mass_kg=1.5, load_share_kg=0.4, damping_n_s_per_m=2.0)
    base.update(kw)
    p = ForceLawParams(**base)
    p.validate()
    return p


def test_hover_force_compensates_own_mass_and_load_share_upwards():
    out = force_law((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), params())
    assert out.force_enu_n == pytest.approx((0.0, 0.0, (1.5 + 0.4) * 9.81))
    assert not out.damping_saturated


def test_unsaturated_law_is_gravity_minus_damping_minus_gradient():
    out = force_law((1.0, -2.0, 0.5), (0.3, 0.0, -1.0), params())
    assert out.force_enu_n == pytest.approx((-2.0 - 0.3, 4.0, 1.9 * 9.81 - 1.0 + 1.0))


def test_saturated_damping_is_bounded_but_gravity_is_not_saturated():
    p = params(damping_limit_n=1.0)
    out = force_law((100.0, 0.0, 0.0), (0.0, 0.0, 0.0), p)
    assert out.damping_saturated
    assert out.damping_n == pytest.approx((1.0, 0.0, 0.0))
    assert out.force_enu_n == pytest.approx((-1.0, 0.0, 1.9 * 9.81))


@given(vectors, st.floats(0.01, 100.0), st.sampled_from(["norm", "per_axis"]))
def test_saturations_are_passive_and_bounded(v, beta, kind):
    s, _ = saturate(v, beta, kind)
    assert vec.dot(v, s) >= 0.0
    limit = beta * (1.0 + 1e-12) if kind == "norm" else beta * math.sqrt(3.0) * (1.0 + 1e-12)
    assert vec.norm(s) <= limit


def test_norm_saturation_keeps_direction_and_per_axis_clamps_components():
    s, active = saturate((3.0, 4.0, 0.0), 1.0, "norm")
    assert active and s == pytest.approx((0.6, 0.8, 0.0))
    s, active = saturate((3.0, -0.5, 0.0), 1.0, "per_axis")
    assert active and s == (1.0, -0.5, 0.0)
    assert saturate((0.1, 0.1, 0.1), 1.0, "norm") == ((0.1, 0.1, 0.1), False)


def test_bad_parameters_are_rejected_with_their_name():
    with pytest.raises(ValueError, match="damping_limit_n"):
        params(damping_limit_n=0.0)
    with pytest.raises(ValueError, match="mass_kg"):
        params(mass_kg=-1.0)
    with pytest.raises(ValueError, match="positive"):
        saturate((1.0, 0.0, 0.0), 0.0, "norm")


@pytest.mark.parametrize("field", ["mass_kg", "load_share_kg", "damping_n_s_per_m",
                                   "gravity_m_s2"])
@pytest.mark.parametrize("bad", [math.inf, math.nan])
def test_a_mass_gain_or_gravity_that_is_not_finite_is_refused_by_name(field, bad):
    """With any of them infinite the law has no force to command (inf or NaN on the first
    tick), so the params are refused before a tick runs."""
    with pytest.raises(ValueError, match=rf"^{field}: must be .* and finite, got {bad}$"):
        params(**{field: bad})


def test_an_infinite_damping_limit_is_the_unsaturated_law():
    fast = (100.0, -40.0, 3.0)
    bounded_by_nothing = force_law(fast, (0.0, 0.0, 0.0), params(damping_limit_n=math.inf))
    assert bounded_by_nothing == force_law(fast, (0.0, 0.0, 0.0), params(damping_limit_n=None))
    assert not bounded_by_nothing.damping_saturated


def test_non_finite_inputs_are_an_error_not_a_setpoint():
    with pytest.raises(ValueError, match="non-finite"):
        force_law((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), params())


def test_planar_embedding_round_trips():
    assert planar_to_vec3((1.0, 2.0)) == (1.0, 0.0, 2.0)
    assert vec3_to_planar((1.0, 5.0, 2.0)) == (1.0, 2.0)


@pytest.mark.parametrize("kind", ["norm", "per_axis"])
def test_closed_loop_storage_never_increases(kind):
    """Passivity: for a free agent, E = ½ m ‖v‖² + ψ decays under the saturated law, since
    dE/dt = −vᵀ σ_β(k_v v) ≤ 0 once gravity is compensated."""
    from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
    from coop_fc.core.objectives import evaluate_objective

    p_law = params(load_share_kg=0.0, damping_limit_n=0.8, saturation=kind)
    terms = build_terms(ObjectiveSpec("leader_follower", spacing_m=1.0), "follower")
    leader, ref = {"leader": (0.0, 0.0, 1.0)}, (0.0, 0.0, 1.5)
    m, dt = p_law.mass_kg, 1e-3
    p, v = (1.0, 0.3, 0.2), (0.5, -1.0, 0.8)

    def storage(p, v):
        return 0.5 * m * vec.dot(v, v) + evaluate_objective(terms, p, leader, ref).psi

    energies = [storage(p, v)]
    for _ in range(6000):
        grad = evaluate_objective(terms, p, leader, ref).gradient_n
        force = force_law(v, grad, p_law).force_enu_n
        accel = vec.scale(1.0 / m, vec.sub(force, (0.0, 0.0, m * p_law.gravity_m_s2)))
        v = vec.add(v, vec.scale(dt, accel))
        p = vec.add(p, vec.scale(dt, v))
        energies.append(storage(p, v))
    rises = [b - a for a, b in itertools.pairwise(energies)]
    assert max(rises) < 1e-3 * energies[0]  # only integration error, no energy injected
    assert energies[-1] < 0.3 * energies[0]
