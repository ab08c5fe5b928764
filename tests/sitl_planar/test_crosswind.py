"""Seeded, bounded, piecewise-constant crosswind."""

from __future__ import annotations

import numpy as np

from sitl.planar.crosswind import make_crosswind


def test_same_seed_same_wind_and_bounds_hold() -> None:
    a = make_crosswind(force_bound_n=5.0, torque_bound_nm=0.01, hold_s=0.01, horizon_s=30.0,
                       seed=7)
    b = make_crosswind(force_bound_n=5.0, torque_bound_nm=0.01, hold_s=0.01, horizon_s=30.0,
                       seed=7)
    np.testing.assert_array_equal(a.force_n, b.force_n)
    assert np.abs(a.force_n).max() <= 5.0 and np.abs(a.torque_nm).max() <= 0.01
    assert np.abs(a.force_n).max() > 4.5, "draws cover the range"
    assert a.at(0.0151) == a.at(0.0199) != a.at(0.0201)
    assert a.at(1e6) == (float(a.force_n[-1]), float(a.torque_nm[-1]))
