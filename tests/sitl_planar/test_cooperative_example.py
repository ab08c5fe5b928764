"""Chapter-4 academic example: both laws reach the exact equilibrium of the geometry, the cables
hold together, no cable pushes once hanging, and (C.22) never increases under (4.51)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sitl.thesis.cooperative_example import (
    STATE_INDEX,
    final_state,
    laws_for_target,
    run_example,
    run_law,
)
from sitl.thesis.cooperative_laws import ImpedanceLaw
from sitl.thesis.equilibrium import bar_equilibrium
from sitl.thesis.params import load_params

OVERRIDE = """
[load]
mass_kg = 1.2
half_length_m = 0.6
inertia_kg_m2 = 0.5
[agent_1]
mass_kg = 1.9
cable_length_m = 1.0
[agent_2]
mass_kg = 1.5
cable_length_m = 0.8
[initial]
p_1_m = [-1.6, 0.0]
p_2_m = [1.4, 0.0]
"""


@pytest.fixture(scope="module")
def table_run() -> tuple[dict[str, Any], list[Any]]:
    return run_example(load_params("cooperative"), laws_for_target("cooperative"), None,
                       target="cooperative")


def test_exact_equilibrium_of_table_4_1() -> None:
    eq = bar_equilibrium(load_params("cooperative"))
    assert eq.x_2 == pytest.approx(0.916515139, abs=1e-9)
    assert (eq.x_l, eq.y_l) == pytest.approx((0.458257569, -0.9), abs=1e-9)
    assert eq.theta_l == pytest.approx(math.asin(0.4), abs=1e-12)
    assert (eq.x_1, eq.y_1, eq.y_2) == (0.0, 0.0, 0.0)


def test_both_laws_converge_to_the_exact_equilibrium(table_run: Any) -> None:
    summary, checks = table_run
    exact = summary["exact"]
    for law in ("proposed", "impedance"):
        final = summary["laws"][law]["final"]
        assert set(final) == set(STATE_INDEX)
        for name in STATE_INDEX:
            assert final[name] == pytest.approx(exact[name], abs=1e-3), (law, name)
    failed = [c.name for c in checks if not c.passed]
    assert failed == []


def test_transients_of_figures_4_3_to_4_6(table_run: Any) -> None:
    """Settling and extremes on the 0.1 s log, as computed apart in minimal coordinates
    (x_1, y_1, cable angles, θ_l: no multipliers, no Baumgarte): the impedance law settles
    first, the proposed law overshoots the bar's angle most."""
    summary, _ = table_run
    proposed, impedance = summary["laws"]["proposed"], summary["laws"]["impedance"]
    assert proposed["settled_s"] == pytest.approx({"0.01": 17.4, "0.001": 30.7})
    assert impedance["settled_s"] == pytest.approx({"0.01": 9.9, "0.001": 17.3})
    assert proposed["theta_l_max_rad"] == pytest.approx(0.812, abs=1e-3)
    assert impedance["theta_l_max_rad"] == pytest.approx(0.445, abs=1e-3)
    assert proposed["y_l_min_m"] == pytest.approx(-0.931, abs=1e-3)
    assert impedance["y_l_min_m"] == pytest.approx(-1.084, abs=1e-3)
    assert proposed["y_2_min_m"] == pytest.approx(-0.042, abs=1e-3)
    assert impedance["y_2_min_m"] == pytest.approx(-0.239, abs=1e-3)


def test_constraint_drift_and_no_compression_once_hanging(table_run: Any) -> None:
    summary, _ = table_run
    for law in ("proposed", "impedance"):
        entry = summary["laws"][law]
        assert entry["max_constraint_drift_m2"] < 1e-6
        # the horizontal start pushes briefly; never once the cables sag 10 degrees
        start, end = entry["compression_window_s"]
        assert start == 0.0 and end <= 0.15
        assert entry["compression_max_sag_deg"] < 10.0
        assert min(entry["final_tension_n"]) == pytest.approx(0.87 * 9.81 / 2, rel=1e-4)


def test_storage_function_never_increases_under_the_proposed_law() -> None:
    ex = load_params("cooperative", overrides=("sim.t_final_s=20.0",))
    log = run_law(ex, laws_for_target("cooperative")["proposed"], progress=False, label="t")
    rises = np.diff(log.storage_j)
    tol = 100.0 * ex.sim.rtol * log.storage_j[0]
    assert rises.max() <= tol
    assert log.storage_j[-1] < 0.01 * log.storage_j[0], "energy is dissipated"


def test_convergence_holds_with_other_geometry_and_masses(tmp_path: Path) -> None:
    path = tmp_path / "other.toml"
    path.write_text(OVERRIDE)
    ex = load_params("cooperative", path)
    eq = bar_equilibrium(ex)
    assert eq.x_2 == pytest.approx(math.sqrt(1.2**2 - 0.2**2))
    summary, checks = run_example(ex, laws_for_target("cooperative"), None, target="cooperative")
    for law in ("proposed", "impedance"):
        final = summary["laws"][law]["final"]
        for name, value in eq.as_dict().items():
            assert final[name] == pytest.approx(value, abs=1e-3), (law, name)
    assert [c.name for c in checks if not c.passed] == []


def test_pvtol_agents_converge_with_positive_thrust() -> None:
    ex = load_params("cooperative-pvtol", overrides=("sim.t_final_s=40.0",))
    log = run_law(ex, laws_for_target("cooperative-pvtol")["proposed"], progress=False, label="t")
    final = final_state(log)
    for name, value in bar_equilibrium(ex).as_dict().items():
        assert final[name] == pytest.approx(value, abs=1e-3), name
    assert log.z[:, [2, 6]].min() > 0.0
    assert log.drift_m2.max() < 1e-6


def test_impedance_law_acts_on_agent_2s_error_and_cancels_its_cable() -> None:
    """(4.52) as printed gives agent 2 −k_p,2 (x_d,2, y_1): a constant push −k_p,2 x_d,2 on x and
    agent 1's altitude. What reaches the equilibrium is −k_p,2 (x_2 − x_d,2, y_2 − y_2,d), and
    the cable's force on the agent (+e_i λ_i in (4.19)) subtracted, not added."""
    ex = load_params("cooperative")
    x_2d = bar_equilibrium(ex).x_2
    law = ImpedanceLaw(ex, x_2d)
    k_p, k_v, g = ex.gains.k_p_2, ex.gains.k_v_2, ex.gravity_m_s2
    m_2, half_load = ex.agent_2.mass_kg, 0.5 * ex.load.mass_kg
    # q = (x_l, y_l, θ_l, x_1, y_1, x_2, y_2); agent 1 away from its reference, agent 2 on its own
    q = np.array([0.4, -0.9, 0.4, 0.3, 0.2, x_2d, 0.0])
    qd = np.zeros(7)
    cable = np.array([0.0, -half_load * g, 0.0, -half_load * g])  # both cables vertical, m_l g/2
    u = law.agent_forces(0.0, q, qd, cable)
    assert u[2:] == pytest.approx((0.0, (m_2 + half_load) * g), abs=1e-12)
    # off its target by (δx, δy), moving at (vx, vy): spring and damper on its own error only
    q2 = q.copy()
    q2[5:] += (0.05, -0.02)
    qd2 = qd.copy()
    qd2[5:] = (0.1, 0.3)
    u2 = law.agent_forces(0.0, q2, qd2, cable)
    assert u2[2:] == pytest.approx(
        (-k_p * 0.05 - k_v * 0.1, -k_p * -0.02 - k_v * 0.3 + (m_2 + half_load) * g), abs=1e-12
    )


def test_a_faster_force_estimate_leaves_the_bar_swinging_longer() -> None:
    """With τ_f = 0.05 s instead of 0.2 s the impedance run is still 2.3e-4 m off at 60 s, in the
    bar's x_l; the agents are within 3.4e-5 m (the figures docs/reproduction.md gives)."""
    ex = load_params("cooperative", overrides=("impedance.force_estimate_time_constant_s=0.05",))
    log = run_law(ex, laws_for_target("cooperative")["impedance"], progress=False, label="t")
    final, exact = final_state(log), bar_equilibrium(ex).as_dict()
    error = {name: abs(final[name] - value) for name, value in exact.items()}
    assert max(error, key=error.__getitem__) == "x_l"
    assert error["x_l"] == pytest.approx(2.30e-4, rel=0.02)
    assert max(error[n] for n in ("x_1", "y_1", "x_2", "y_2")) == pytest.approx(3.4e-5, rel=0.03)
