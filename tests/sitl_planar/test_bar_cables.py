"""The rigid-cable bar DAE: constraint Jacobian, multipliers and the sign of cable forces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.planar.bar_cables import (
    BarCableParams,
    Stabilisation,
    accelerations,
    cable_forces_on_agents,
    cable_vectors,
    constraint_jacobian,
    constraints,
    tensions,
)

P = BarCableParams(m_l=0.87, J_l=0.71, l_bar=0.5, m_1=1.7, m_2=1.62, l_1=1.1, l_2=0.7, g=9.81)


def hanging_state() -> np.ndarray:
    """Table 4.1's equilibrium: agents at altitude 0, cables vertical."""
    x_2 = math.sqrt(1.0 - 0.4**2)
    return np.array([x_2 / 2, -0.9, math.asin(0.4), 0.0, 0.0, x_2, 0.0])


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=7)
    A = constraint_jacobian(q, P)
    h = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        fd = (constraints(q + dq, P) - constraints(q - dq, P)) / (2 * h)
        np.testing.assert_allclose(A[:, j], fd, rtol=1e-6, atol=1e-8)


def test_hanging_equilibrium_has_both_cables_in_tension_carrying_half_the_load() -> None:
    q = hanging_state()
    np.testing.assert_allclose(constraints(q, P), 0.0, atol=1e-12)
    e1, e2 = cable_vectors(q, P)
    assert e1[1] < 0 and e2[1] < 0, "cables hang below the agents"
    # agents held by gravity compensation (m_i + m_l/2) g: nothing moves
    u = np.array([0.0, (P.m_1 + P.m_l / 2) * P.g, 0.0, (P.m_2 + P.m_l / 2) * P.g])
    qdd, lam = accelerations(q, np.zeros(7), u, P, Stabilisation())
    np.testing.assert_allclose(qdd, 0.0, atol=1e-12)
    np.testing.assert_allclose(tensions(lam, P), P.m_l * P.g / 2, rtol=1e-12)
    f1, f2 = cable_forces_on_agents(q, lam, P)
    np.testing.assert_allclose(f1, (0.0, -P.m_l * P.g / 2), atol=1e-12)
    np.testing.assert_allclose(f2, (0.0, -P.m_l * P.g / 2), atol=1e-12)


def test_agents_pushed_together_make_a_negative_multiplier() -> None:
    """Horizontal cables at rest with agent 1 driven toward the bar: the rigid cable pushes."""
    q = np.array([0.0, 0.0, 0.0, -1.6, 0.0, 1.2, 0.0])
    u = np.array([4.0, 0.0, 0.0, 0.0])
    _, lam = accelerations(q, np.zeros(7), u, P, Stabilisation())
    assert lam[0] < 0.0 and lam[1] < 0.0


def test_rejects_non_positive_parameters() -> None:
    with pytest.raises(ValueError, match="l_1: must be positive and finite"):
        BarCableParams(m_l=1, J_l=1, l_bar=0.5, m_1=1, m_2=1, l_1=0.0, l_2=1, g=9.81)
