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
