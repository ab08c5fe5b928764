"""How messages word signed values: a value that shows as zero shows no sign."""

from __future__ import annotations

import math

import pytest

from coop_fc.bus.text import number, point


@pytest.mark.parametrize(("value", "spec", "shown"), [
    (-0.001, ".2f", "0.00"),  # mocap noise west of the origin
    (-0.0, ".2f", "0.00"),
    (-0.0049, ".2f", "0.00"),
    (-0.006, ".2f", "-0.01"),  # a sign with a digit to carry it stays
    (0.004, ".2f", "0.00"),
    (-1.5, ".2f", "-1.50"),
    (-0.4, ".0f", "0"),  # a heading of -0.4° in whole degrees
    (-0.6, ".0f", "-1"),
    (-1e-9, "+.6f", "+0.000000"),  # an explicit sign: the zero's is +
    (-0.0, ">8.5g", "       0"),  # the width kept
    (-1e-7, ">8.5g", "  -1e-07"),  # not zero at that precision
    (-math.inf, ".2f", "-inf"),
    (math.nan, ".2f", "nan"),
])
def test_a_value_shown_as_zero_has_no_sign(value, spec, shown):
    assert number(value, spec) == shown


def test_a_point_shows_each_coordinate_as_a_number():
    assert point((-0.001, -0.5, 1.0)) == "(0.00, -0.50, 1.00)"
    assert point((-0.0004, 2.0), ".3f") == "(0.000, 2.000)"
