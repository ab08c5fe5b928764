"""Objective terms: gradients vs finite differences, ψ ≥ 0, ψ = 0 on Ω_d, Hessian, barriers."""

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.core.objective_catalogue import (
    ObjectiveKind,
    ObjectiveSpec,
    build_terms,
    landing_terms,
)
from coop_fc.core.objectives import (
    AlignWith,
    AltitudeHold,
    BoundedAltitude,
    HorizontalOffsetFrom,
    OffsetFrom,
    PositionHold,
    SeparationBarrier,
    SpacingBarrier,
    Term,
    evaluate_objective,
)

coord = st.floats(-5.0, 5.0, allow_nan=False)
point = st.tuples(coord, coord, coord)
B = "leader"

TERMS: list[Term] = [
    PositionHold(2.7),
    AltitudeHold(1.3),
    BoundedAltitude(2.0, 0.5),
    AlignWith(B, 1.7, "x"),
    OffsetFrom(B, (1.0, -0.5, 0.2), 0.9),
    HorizontalOffsetFrom(B, (1.0, -0.5), 0.9),
    SpacingBarrier(B, 2.0, 1.0, 8.0, "y"),
    SeparationBarrier(B, 1.5, 0.8, 6.0, (0.0, 1.0, 0.0)),
]


def value(term, p, b, ref):
    return term.evaluate(p, {B: b}, ref)[0]


def numeric_gradient(term, p, b, ref, h=1e-6):
    out = []
    for i in range(3):
        hi = list(p)
        lo = list(p)
        hi[i] += h
        lo[i] -= h
        out.append((value(term, tuple(hi), b, ref) - value(term, tuple(lo), b, ref)) / (2 * h))
    return tuple(out)


def away_from_kinks(term, p, b):
    """Finite differences are meaningless across a kink (|Δ| = 0, barrier clamp radius)."""
    if isinstance(term, SpacingBarrier):
        return abs(p[1] - b[1]) > 1e-3
    if isinstance(term, SeparationBarrier):
        return math.dist(p, b) > 1e-3
    return True


@pytest.mark.parametrize("term", TERMS, ids=lambda t: t.name)
@given(p=point, b=point, ref=point)
def test_gradient_equals_finite_differences(term, p, b, ref):
    if not away_from_kinks(term, p, b):
        return
    _, grad = term.evaluate(p, {B: b}, ref)
    assert grad == pytest.approx(numeric_gradient(term, p, b, ref), rel=1e-4, abs=1e-4)


@pytest.mark.parametrize("term", TERMS, ids=lambda t: t.name)
@given(p=point, b=point, ref=point)
def test_value_is_non_negative_and_finite(term, p, b, ref):
    psi, grad = term.evaluate(p, {B: b}, ref)
    assert psi >= 0.0 and math.isfinite(psi)
    assert all(math.isfinite(g) for g in grad)


@pytest.mark.parametrize("term", TERMS, ids=lambda t: t.name)
def test_reference_axes_are_exactly_the_reference_coordinates_the_term_reads(term):
    p, b, ref = (0.3, -0.4, 1.1), (1.2, 0.5, 0.9), (-0.7, 0.6, 1.6)
    base = term.evaluate(p, {B: b}, ref)
    read = []
    for i in range(3):
        moved = list(ref)
        moved[i] += 0.25
        if term.evaluate(p, {B: b}, tuple(moved)) != base:
            read.append(i)
    assert tuple(read) == term.reference_axes


def test_psi_is_exactly_zero_on_the_desired_set():
    ref = (1.0, 2.0, 1.5)
    leader = (0.3, -0.4, 1.2)
    assert PositionHold(2.0).evaluate(ref, {}, ref) == (0.0, (0.0, 0.0, 0.0))
    assert AltitudeHold(2.0).evaluate((9.0, 9.0, 1.5), {}, ref) == (0.0, (0.0, 0.0, 0.0))
    assert BoundedAltitude(2.0).evaluate((9.0, 9.0, 1.5), {}, ref) == (0.0, (0.0, 0.0, 0.0))
    follower = (leader[0], leader[1] + 1.0, 1.5)
    for term in build_terms(ObjectiveSpec("leader_follower", spacing_m=1.0), "follower"):
        psi, grad = term.evaluate(follower, {"leader": leader}, ref)
        assert psi == pytest.approx(0.0, abs=1e-15)
        assert grad == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)


def test_spacing_barrier_matches_theorem_5_2_1_and_is_bounded_near_contact():
    k, d, g_max = 2.0, 1.0, 8.0
    term = SpacingBarrier(B, k, d, g_max, "y")
    b = (0.0, 0.0, 0.0)
    for dy in (0.5, 2.0, -0.5, -3.0):
        _, grad = term.evaluate((0.0, dy, 0.0), {B: b}, b)
        assert grad[1] == pytest.approx(k * (dy / (d * abs(dy)) - 1.0 / dy))
    for dy in (1e-3, 1e-9, -1e-9, 0.0):
        psi, grad = term.evaluate((0.0, dy, 0.0), {B: b}, b)
        assert math.isfinite(psi) and abs(grad[1]) == pytest.approx(g_max)
    # At Δy = 0 exactly it pushes toward the configured side (+y): force = −gradient > 0.
    assert term.evaluate((0.0, 0.0, 0.0), {B: b}, b)[1][1] < 0.0
    # Potential k(|Δ|/d − ln|Δ| + ln d − 1) outside the clamp region.
    assert term.evaluate((0.0, 0.4, 0.0), {B: b}, b)[0] == pytest.approx(
        k * (0.4 - math.log(0.4) - 1.0)
    )


def test_spacing_barrier_is_zero_at_minus_d_as_well():
    """(5.6)'s gradient k (Δ/(d|Δ|) − 1/Δ) vanishes at Δ = ±d: ψ has a second zero at −d, outside
    the Ω_d of (5.2) (y_2 − y_1 = +d); the term follows (5.6) as printed."""
    k, d = 2.0, 1.3
    term = SpacingBarrier(B, k, d, 8.0, "y")
    b = (0.4, -0.2, 1.0)
    for side in (1.0, -1.0):
        psi, grad = term.evaluate((0.4, -0.2 + side * d, 1.0), {B: b}, b)
        assert psi == pytest.approx(0.0, abs=1e-15)
        assert grad == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    # between −d and 0 the force −∂ψ/∂Δ pushes toward −d, away from the leader: no crossing
    _, grad = term.evaluate((0.4, -0.2 - 0.5 * d, 1.0), {B: b}, b)
    assert grad[1] > 0.0


def test_separation_barrier_is_one_sided_and_defined_at_contact():
    term = SeparationBarrier(B, 1.5, 0.8, 6.0, (0.0, 2.0, 0.0))
    b = (1.0, 1.0, 1.0)
    assert term.evaluate((1.0, 1.9, 1.0), {B: b}, b) == (0.0, (0.0, 0.0, 0.0))
    psi, grad = term.evaluate(b, {B: b}, b)
    assert math.isfinite(psi) and grad == pytest.approx((0.0, -6.0, 0.0))


def hessian_diagonal(term, p, b, ref, h=1e-5):
    out = []
    for i in range(3):
        hi = list(p)
        lo = list(p)
        hi[i] += h
        lo[i] -= h
        g_hi = term.evaluate(tuple(hi), {B: b}, ref)[1][i]
        g_lo = term.evaluate(tuple(lo), {B: b}, ref)[1][i]
        out.append((g_hi - g_lo) / (2 * h))
    return out


@given(p=point, b=point, ref=point)
def test_leader_follower_hessian_diagonal_is_positive_as_corollary_5_2_1_claims(p, b, ref):
    k1, k2, d, g_max = 2.7, 1.9, 1.0, 50.0
    spec = ObjectiveSpec("leader_follower", leader_gain_n_per_m=k1, follower_gain_n_per_m=k2,
                         spacing_m=d, barrier_max_gradient_n=g_max)
    (lead,) = build_terms(spec, "leader")
    assert hessian_diagonal(lead, p, b, ref) == pytest.approx([k1, k1, k1], rel=1e-5)
    dy = p[1] - b[1]
    r_clamp = 1.0 / (g_max / k2 + 1.0 / d)
    if abs(dy) < r_clamp + 1e-3:
        return  # inside the documented clamp region the barrier is linear (zero curvature)
    diag = [0.0, 0.0, 0.0]
    for term in build_terms(spec, "follower"):
        diag = [a + c for a, c in zip(diag, hessian_diagonal(term, p, b, ref), strict=True)]
    # (E.3), (E.7), (E.8): k_p2, k_p2 / Δy², k_p2.
    assert diag == pytest.approx([k2, k2 / dy**2, k2], rel=1e-3)


def test_terms_whose_bodies_are_stale_are_dropped_and_reported():
    terms = build_terms(ObjectiveSpec("leader_follower"), "follower")
    p, ref = (0.0, 1.0, 1.0), (0.0, 0.0, 2.0)
    out = evaluate_objective(terms, p, {"leader": None}, ref)
    assert out.dropped == ("align_x:leader", "spacing_y:leader")
    assert [name for name, _ in out.terms] == ["altitude_hold"]
    assert out.gradient_n == pytest.approx((0.0, 0.0, -2.0))
    full = evaluate_objective(terms, p, {"leader": (0.5, 0.0, 1.0)}, ref)
    assert full.dropped == ()
    assert full.gradient_n[0] == pytest.approx(2.0 * (0.0 - 0.5))


def test_catalogue_roles():
    assert build_terms(ObjectiveSpec("failsafe"), "leader") == ()
    assert build_terms(ObjectiveSpec("passive_formation"), "follower") == ()
    assert [t.name for t in build_terms(ObjectiveSpec("academic"), "follower")] == [
        "altitude_hold"
    ]
    spec = ObjectiveSpec("formation", offsets_enu_m={"a": (0.0, 1.0, 0.0), "b": (0.0, -1.0, 0.0)})
    assert [t.name for t in build_terms(spec, "a")] == [
        "offset_from:leader", "separation:b", "separation:leader"]
    assert [t.name for t in build_terms(spec, "leader")] == [
        "position_hold", "separation:a", "separation:b"]


def test_formation_zero_on_its_desired_set():
    spec = ObjectiveSpec("formation", offsets_enu_m={"a": (0.0, 1.0, 0.0), "b": (1.0, 0.0, 0.0)})
    leader = (2.0, 3.0, 1.0)
    bodies = {"leader": leader, "a": (2.0, 4.0, 1.0), "b": (3.0, 3.0, 1.0)}
    for agent in ("leader", "a", "b"):
        out = evaluate_objective(build_terms(spec, agent), bodies[agent], bodies, leader)
        assert out.psi == 0.0 and out.gradient_n == (0.0, 0.0, 0.0)


def test_a_horizontal_offset_pulls_on_x_and_y_only():
    term = HorizontalOffsetFrom(B, (1.0, -0.5), 2.0)
    psi, grad = term.evaluate((1.5, -0.25, 0.2), {B: (0.0, 0.0, 1.6)}, (9.0, 9.0, 9.0))
    assert grad == (1.0, 0.5, 0.0)
    assert psi == pytest.approx(0.5 * 2.0 * (0.25 + 0.0625))


def test_landing_terms_make_a_formation_followers_offset_horizontal_plus_its_own_altitude():
    spec = ObjectiveSpec("formation", follower_gain_n_per_m=4.0,
                         offsets_enu_m={"a": (-0.9, 0.5, 0.2), "b": (-0.9, -0.5, 0.0)})
    flying = build_terms(spec, "a")
    assert flying[0] == OffsetFrom("leader", (-0.9, 0.5, 0.2), 4.0)
    landing = landing_terms(flying)
    assert landing == (HorizontalOffsetFrom("leader", (-0.9, 0.5), 4.0), AltitudeHold(4.0),
                       *flying[1:])
    assert landing_terms(landing) is landing
    # The leader, the thesis follower and every other kind land on the terms they fly with.
    kind: ObjectiveKind
    for kind, agent in (("formation", "leader"), ("leader_follower", "follower"),
                        ("leader_follower", "leader"), ("academic", "follower"),
                        ("bounded_altitude", "follower"), ("passive_formation", "follower")):
        terms = build_terms(dataclasses.replace(spec, kind=kind), agent)
        assert landing_terms(terms) is terms


def test_formation_that_violates_its_own_barrier_is_rejected():
    spec = ObjectiveSpec("formation", offsets_enu_m={"a": (0.0, 0.5, 0.0)},
                         separation_radius_m=0.8)
    with pytest.raises(ValueError, match="inside separation_radius_m"):
        build_terms(spec, "a")
    with pytest.raises(ValueError, match="not in the formation"):
        build_terms(ObjectiveSpec("formation", offsets_enu_m={"a": (0.0, 1.0, 0.0)}), "zz")


def test_separation_barrier_without_an_escape_direction_is_rejected():
    with pytest.raises(ValueError, match="non-zero escape direction"):
        SeparationBarrier(B, 1.0, 0.8, 5.0, (0.0, 0.0, 0.0))


@pytest.mark.parametrize(("term", "why"), [
    (PositionHold(0.0), "gain_n_per_m: must be positive and finite, got 0.0"),
    (AltitudeHold(math.nan), "gain_n_per_m: must be positive and finite, got nan"),
    (BoundedAltitude(2.0, -1.0), "length_scale_m: must be positive and finite, got -1.0"),
    (AlignWith("", 1.0), "body: must name a mocap body, got ''"),
    (OffsetFrom(B, (0.0, math.inf, 0.0), 1.0), "offset_enu_m: must be finite"),
    (HorizontalOffsetFrom(B, (math.nan, 0.0), 1.0), "offset_xy_m: must be finite"),
    (SpacingBarrier(B, 1.0, 0.6, -5.0), "max_gradient_n: must be positive and finite, got -5.0"),
])
def test_a_term_out_of_its_range_is_refused_by_its_validate(term, why):
    with pytest.raises(ValueError) as e:
        term.validate()
    assert str(e.value).startswith(why)


def test_every_catalogue_term_passes_its_validate():
    for term in TERMS:
        term.validate()
