"""Load shares from the anchor geometry: lever rule, exact triangle, min-norm square, errors."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.core.load_share import LoadShareError, load_shares


def balance(anchors, w):
    return (sum(w), sum(wi * a[0] for wi, a in zip(w, anchors, strict=True)),
            sum(wi * a[1] for wi, a in zip(w, anchors, strict=True)))


def test_symmetric_bar_splits_the_mass_in_half():
    assert load_shares([(-0.5, 0.0, 0.0), (0.5, 0.0, 0.0)], 0.87) == pytest.approx((0.435, 0.435))


def test_asymmetric_bar_follows_the_lever_rule():
    # CoM 0.2 m from anchor 0 and 0.6 m from anchor 1: the nearer anchor carries 3/4.
    w = load_shares([(-0.2, 0.0, 0.0), (0.6, 0.0, 0.0)], 1.0)
    assert w == pytest.approx((0.75, 0.25))


def test_triangle_has_the_unique_balancing_solution():
    anchors = [(1.0, 0.0, 0.0), (-0.5, 0.8, 0.0), (-0.5, -0.8, 0.0)]
    w = load_shares(anchors, 3.0)
    assert w == pytest.approx((1.0, 1.0, 1.0))
    anchors = [(1.0, 0.0, 0.0), (-1.0, 1.0, 0.0), (-1.0, -1.0, 0.0)]
    w = load_shares(anchors, 2.0)
    assert balance(anchors, w) == pytest.approx((2.0, 0.0, 0.0), abs=1e-12)
    assert w == pytest.approx((1.0, 0.5, 0.5))


def test_square_takes_the_minimum_norm_split():
    anchors = [(1.0, 1.0, 0.0), (-1.0, 1.0, 0.0), (-1.0, -1.0, 0.0), (1.0, -1.0, 0.0)]
    assert load_shares(anchors, 4.0) == pytest.approx((1.0, 1.0, 1.0, 1.0))


def test_com_on_an_edge_of_the_hull_is_carried_by_that_edge():
    anchors = [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 2.0, 0.0)]
    assert load_shares(anchors, 1.0) == pytest.approx((0.5, 0.5, 0.0), abs=1e-12)


def test_com_outside_the_hull_is_a_readable_error():
    with pytest.raises(LoadShareError, match="outside the convex hull"):
        load_shares([(0.5, 0.0, 0.0), (1.0, 1.0, 0.0), (1.0, -1.0, 0.0)], 1.0)
    with pytest.raises(LoadShareError, match="not on the segment"):
        load_shares([(0.2, 0.0, 0.0), (0.6, 0.0, 0.0)], 1.0)
    with pytest.raises(LoadShareError, match="not on the segment"):
        load_shares([(-0.5, 0.1, 0.0), (0.5, 0.1, 0.0)], 1.0)


@given(
    st.lists(
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=3, max_size=7
    ).map(lambda pts: [(x, y, 0.0) for x, y in pts] + [(3.0, 3.0, 0.0), (-3.0, 3.0, 0.0),
                                                         (0.0, -3.0, 0.0)])
)
def test_any_geometry_containing_the_com_balances_with_non_negative_shares(anchors):
    w = load_shares(anchors, 2.5)
    assert min(w) >= 0.0
    assert balance(anchors, w) == pytest.approx((2.5, 0.0, 0.0), abs=1e-7)


def test_more_than_three_anchors_give_the_minimum_norm_split():
    """Cross-check against a generic constrained optimiser on an irregular pentagon."""
    import numpy as np
    from scipy.optimize import minimize  # type: ignore[import-untyped]

    anchors = [(1.2, 0.1, 0.0), (0.3, 1.0, 0.0), (-0.9, 0.6, 0.0), (-0.7, -0.8, 0.0),
               (0.5, -1.1, 0.0)]
    w = load_shares(anchors, 2.0)
    A = np.array([[1.0] * 5, [a[0] for a in anchors], [a[1] for a in anchors]])
    b = np.array([2.0, 0.0, 0.0])
    ref = minimize(lambda x: 0.5 * x @ x, np.full(5, 0.4), jac=lambda x: x, method="SLSQP",
                   bounds=[(0.0, None)] * 5,
                   constraints=[{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A}],
                   options={"ftol": 1e-14, "maxiter": 500})
    assert ref.success
    assert w == pytest.approx(tuple(ref.x), abs=1e-6)
    # An anchor far out: still balanced, and no larger in norm than a hand-made feasible split.
    anchors = [(1.0, 0.0, 0.0), (-1.0, 1.0, 0.0), (-1.0, -1.0, 0.0), (3.0, 0.0, 0.0)]
    w = load_shares(anchors, 1.0)
    assert min(w) >= 0.0 and balance(anchors, w) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert sum(x * x for x in w) <= sum(x * x for x in (0.5, 0.25, 0.25, 0.0)) + 1e-12
