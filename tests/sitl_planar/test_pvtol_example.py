"""Chapter-3 example: thrust stays positive, crosswind error bounded, calm run converges."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.planar.pvtol_body import U, X, Z
from sitl.thesis.params import load_params
from sitl.thesis.pvtol_example import (
    crosswind_error_sigma_m,
    crosswind_for,
    position_error_m,
    region_of_attraction,
    simulate_pvtol,
)


def test_crosswind_run_keeps_thrust_positive_and_error_bounded() -> None:
    ex = load_params("pvtol")
    log = simulate_pvtol(ex, crosswind_for(ex))
    assert log.min_thrust_n > 0.0 and log.singular_guard_steps == 0
    err = position_error_m(ex, log)
    second_half = err[len(err) // 2:]
    sigma = crosswind_error_sigma_m(ex)
    assert 0.05 < sigma < 1.0
    assert second_half.max() < 4.0 * sigma
    assert second_half.mean() > 0.01, "the wind is felt: the error does not vanish"


def test_calm_run_converges_to_the_reference() -> None:
    ex = load_params("pvtol", overrides=("crosswind.enabled=false",))
    assert crosswind_for(ex) is None
    log = simulate_pvtol(ex, None)
    assert log.s[-1, X] == pytest.approx(-1.0, abs=1e-3)
    assert log.s[-1, Z] == pytest.approx(1.5, abs=1e-3)
    assert log.s[-1, U] == pytest.approx(1.8 * 9.81, rel=1e-3)
    assert np.all(log.s[:, U] > 0.0)
    # the thesis' drop: gravity wins while the thrust ramps up from 0.01 m
    assert log.s[:, Z].min() < -5.0


def test_table_3_1_starts_outside_the_ball_of_3_45() -> None:
    """ε_0 = (0 − 1.5, 0, 0.01 − g, 0): ‖ε_0‖ = √(1.5² + 9.8²) = 9.9141 > g = 9.81, the radius
    |u_d cos θ_d/m| of (3.45) read without its "+ g" (which would be 2g, not the |g| of (3.53)).
    The thesis' 9.8 of (3.54) drops the 1.5 m altitude error."""
    roa = region_of_attraction(load_params("pvtol"))
    assert roa["xi_alt_0_error_norm"] == pytest.approx((1.5**2 + 9.8**2) ** 0.5, abs=1e-9)
    assert roa["xi_alt_0_error_norm"] == pytest.approx(9.914131, abs=1e-6)
    assert roa["radius_3_45"] == 9.81
    assert roa["inside_3_45"] is False
    assert roa["thesis_reported_xi_alt_0_norm"] == 9.8
    # at the reference altitude the same start is inside: only the altitude error puts it out
    level = region_of_attraction(load_params("pvtol", overrides=("initial.z_m=1.5",)))
    assert level["xi_alt_0_error_norm"] == pytest.approx(9.8) and level["inside_3_45"] is True
