"""The chapter-4 academic example (§4.3, table 4.1): runs, done-criteria, figures 4-3…4-10.

Each law runs on the same table; its final state is compared with the exact equilibrium of
`equilibrium.bar_equilibrium`. Criteria: final values within `FINAL_TOLERANCE` of it, constraint
drift below `DRIFT_LIMIT_M2`, no cable pushing once the cables hang more than `START_SAG_DEG` below
the horizontal (the table's horizontal cables make the rigid model push for about a tenth of a
second at the start; that window is reported), and, for force-input agents under the unsaturated
law, the storage function (C.22) never increasing by more than the integration tolerance.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sitl.planar.bar_cables import TH_L, X_1, X_2, X_L, Y_1, Y_2, Y_L, Stabilisation
from sitl.planar.bar_sim import BarController, BarLog, simulate_bar
from sitl.thesis.checks import Check
from sitl.thesis.cooperative_laws import (
    ImpedanceLaw,
    ProposedLaw,
    PvtolAgentsLaw,
    bar_params,
    initial_coordinates,
)
from sitl.thesis.equilibrium import THESIS_REPORTED_CH4, BarEquilibrium, bar_equilibrium
from sitl.thesis.figures import Curve, Panel, save_figure
from sitl.thesis.params import CooperativeExample

FINAL_TOLERANCE = 1e-3  #: [m, rad] final state vs exact equilibrium
DRIFT_LIMIT_M2 = 1e-6  #: max |φ_i| over the run
#: A cable may push only while it is within this angle of horizontal (table 4.1's start).
START_SAG_DEG = 10.0

#: q index of each of the thesis' names.
STATE_INDEX = {"x_1": X_1, "y_1": Y_1, "x_2": X_2, "y_2": Y_2, "x_l": X_L, "y_l": Y_L,
               "theta_l": TH_L}


@dataclass(frozen=True)
class LawSpec:
    """A law to run: display name, controller factory, and whether (C.22) must not increase."""

    title: str
    make: Callable[[CooperativeExample], BarController]
    storage_is_lyapunov: bool
    thrust_states: tuple[int, int] | None = None  #: indices of the agents' thrust [N] in z


def laws_for_target(target: str) -> dict[str, LawSpec]:
    """The laws a chapter-4 target runs, keyed by their summary name."""
    if target == "cooperative":
        return {
            "proposed": LawSpec("proposed (4.51)", ProposedLaw, storage_is_lyapunov=True),
            "impedance": LawSpec(
                "impedance (4.52)",
                lambda ex: ImpedanceLaw(ex, bar_equilibrium(ex).x_2),
                storage_is_lyapunov=False,
            ),
        }
    if target == "cooperative-pvtol":
        return {
            "proposed": LawSpec("proposed (4.51), PVTOL agents (3.48)", PvtolAgentsLaw,
                                storage_is_lyapunov=False, thrust_states=(2, 6)),
        }
    raise ValueError(f"{target!r} is not a chapter-4 target")


def run_law(ex: CooperativeExample, spec: LawSpec, *, progress: bool, label: str) -> BarLog:
    q0, qd0 = initial_coordinates(ex)
    return simulate_bar(
        bar_params(ex),
        Stabilisation(ex.sim.baumgarte_alpha_per_s),
        spec.make(ex),
        q0,
        qd0,
        t_final_s=ex.sim.t_final_s,
        log_step_s=ex.sim.log_step_s,
        rtol=ex.sim.rtol,
        atol=ex.sim.atol,
        progress=progress,
        label=label,
    )


def final_state(log: BarLog) -> dict[str, float]:
    return {name: float(log.q[-1, i]) for name, i in STATE_INDEX.items()}


#: Tolerances [m, rad] for the settling instants in the summary (`settled_s`).
SETTLE_TOLERANCES = (1e-2, 1e-3)


def settled_s(log: BarLog, eq: BarEquilibrium, tolerance: float) -> float | None:
    """First logged instant from which all seven coordinates stay within `tolerance` of the
    equilibrium to the end of the run [s]; None if the last sample is not within it."""
    exact = eq.as_dict()
    err = np.max([np.abs(log.q[:, i] - exact[name]) for name, i in STATE_INDEX.items()], axis=0)
    outside = np.flatnonzero(err > tolerance)
    if len(outside) == 0:
        return float(log.t_s[0])
    if outside[-1] == len(err) - 1:
        return None
    return round(float(log.t_s[outside[-1] + 1]), 9)  # a log instant, without the float tail


def storage_tolerance_j(ex: CooperativeExample, v0_j: float) -> float:
    """Allowed numerical increase of V between log samples: 100 local tolerances at V's scale."""
    return 100.0 * max(ex.sim.rtol * max(v0_j, 1.0), ex.sim.atol)


def law_checks(
    ex: CooperativeExample, name: str, spec: LawSpec, log: BarLog, eq: BarEquilibrium
) -> tuple[list[Check], dict[str, Any]]:
    """Done-criteria of one law's run, and its summary entry."""
    final = final_state(log)
    exact = eq.as_dict()
    errors = {k: final[k] - exact[k] for k in exact}
    worst = max(errors, key=lambda k: abs(errors[k]))
    checks = [
        Check(
            f"{name}: final state at the exact equilibrium",
            abs(errors[worst]) <= FINAL_TOLERANCE,
            f"largest error {worst} = {errors[worst]:+.2e} (limit {FINAL_TOLERANCE:g})",
        ),
        Check(
            f"{name}: constraint drift",
            float(log.drift_m2.max()) < DRIFT_LIMIT_M2,
            f"max |phi| = {log.drift_m2.max():.2e} m^2 (limit {DRIFT_LIMIT_M2:g})",
        ),
    ]
    window, sag = log.compression_window_s, log.compression_max_sag_deg
    only_at_start = sag is None or sag < START_SAG_DEG
    checks.append(Check(
        f"{name}: no cable pushing once the cables hang",
        only_at_start,
        "never pushes" if window is None or sag is None else
        f"pushes {'only at the horizontal-cable start' if only_at_start else 'with hanging cables'}"
        f", during [{window[0]:.3f}, {window[1]:.3f}] s (cables within {sag:.1f} deg of "
        f"horizontal, limit {START_SAG_DEG:g}), min tension {log.min_tension_n:.3f} N",
    ))
    rise = float(np.max(np.diff(log.storage_j))) if len(log.storage_j) > 1 else 0.0
    tol = storage_tolerance_j(ex, float(log.storage_j[0]))
    if spec.storage_is_lyapunov:
        checks.append(Check(
            f"{name}: storage function (C.22) non-increasing",
            rise <= tol,
            f"largest step increase {rise:+.2e} J (tolerance {tol:.1e} J)",
        ))
    thrust_min = None
    if spec.thrust_states is not None:
        thrust_min = float(log.z[:, list(spec.thrust_states)].min())
        checks.append(Check(
            f"{name}: PVTOL thrust stays positive (away from the singularity u = 0)",
            thrust_min > 0.0,
            f"min thrust {thrust_min:.3f} N",
        ))
    entry = {
        "law": spec.title,
        "min_thrust_n": thrust_min,
        "final": final,
        "error_vs_exact": errors,
        "max_constraint_drift_m2": float(log.drift_m2.max()),
        "min_tension_n": log.min_tension_n,
        "final_tension_n": [float(v) for v in log.tension_n[-1]],
        "compression_window_s": list(window) if window is not None else None,
        "compression_max_sag_deg": sag,
        "storage_initial_j": float(log.storage_j[0]),
        "storage_final_j": float(log.storage_j[-1]),
        "storage_max_step_increase_j": rise,
        "storage_tolerance_j": tol if spec.storage_is_lyapunov else None,
        "settled_s": {f"{t:g}": settled_s(log, eq, t) for t in SETTLE_TOLERANCES},
        "theta_l_max_rad": float(log.q[:, TH_L].max()),
        "y_l_min_m": float(log.q[:, Y_L].min()),
        "y_2_min_m": float(log.q[:, Y_2].min()),
    }
    return checks, entry


def run_example(
    ex: CooperativeExample,
    laws: dict[str, LawSpec],
    out_dir: Path | None,
    *,
    target: str,
    progress: bool = False,
) -> tuple[dict[str, Any], list[Check]]:
    """Run every law, check the done-criteria, write figures into out_dir (if given)."""
    eq = bar_equilibrium(ex)
    logs = {name: run_law(ex, spec, progress=progress, label=f"{target}:{name}")
            for name, spec in laws.items()}
    checks: list[Check] = []
    entries: dict[str, Any] = {}
    for name, spec in laws.items():
        c, entries[name] = law_checks(ex, name, spec, logs[name], eq)
        checks += c
    figures = [] if out_dir is None else write_figures(out_dir, target, laws, logs, eq)
    summary = {
        "target": target,
        "exact": {**eq.as_dict(), "tension_n": eq.tension_n},
        "thesis_reported": THESIS_REPORTED_CH4,
        "laws": entries,
        "figures": [p.name for p in figures],
    }
    return summary, checks


def write_figures(
    out_dir: Path,
    target: str,
    laws: dict[str, LawSpec],
    logs: dict[str, BarLog],
    eq: BarEquilibrium,
) -> list[Path]:
    """Figures 4-3…4-10 (one PNG each, the laws side by side) plus cable tensions."""

    def panels(fn: Callable[[BarLog], list[Curve]]) -> list[Panel]:
        return [Panel(laws[n].title, logs[n].t_s, fn(logs[n])) for n in laws]

    def q(i: int, label: str, vel: bool = False) -> Callable[[BarLog], Curve]:
        return lambda log: Curve(label, (log.qd if vel else log.q)[:, i])

    def with_ref(curve: Callable[[BarLog], Curve], value: float, label: str
                 ) -> Callable[[BarLog], list[Curve]]:
        return lambda log: [curve(log), Curve(label, np.full(len(log.t_s), value))]

    def agents_z(col: int, name: str) -> Callable[[BarLog], list[Curve]]:
        """The two PVTOL agents' thrust-state column `col` (agent 2's four columns on)."""
        return lambda log: [Curve(f"{name}_1", log.z[:, col]),
                            Curve(f"{name}_2", log.z[:, col + 4])]

    specs: list[tuple[str, str, str, Callable[[BarLog], list[Curve]]]] = [
        ("fig4-3_lateral_position", "Agents' lateral position", "x [m]",
         lambda log: [q(X_1, "x_1")(log), q(X_2, "x_2")(log),
                      Curve("x_2 exact", np.full(len(log.t_s), eq.x_2))]),
        ("fig4-4_altitude", "Agents' altitude", "y [m]",
         lambda log: [q(Y_1, "y_1")(log), q(Y_2, "y_2")(log)]),
        ("fig4-5_load_position", "The load's position", "[m]",
         lambda log: [q(X_L, "x_l")(log), q(Y_L, "y_l")(log)]),
        ("fig4-6_load_attitude", "The load's attitude", "theta_l [rad]",
         with_ref(q(TH_L, "theta_l"), eq.theta_l, "theta_l exact")),
        ("fig4-7_lateral_velocity", "Agents' lateral velocity", "[m/s]",
         lambda log: [q(X_1, "dx_1/dt", True)(log), q(X_2, "dx_2/dt", True)(log)]),
        ("fig4-8_vertical_velocity", "Agents' vertical velocity", "[m/s]",
         lambda log: [q(Y_1, "dy_1/dt", True)(log), q(Y_2, "dy_2/dt", True)(log)]),
        ("fig4-9_load_velocity", "The load's velocity", "[m/s]",
         lambda log: [q(X_L, "dx_l/dt", True)(log), q(Y_L, "dy_l/dt", True)(log)]),
        ("fig4-10_load_angular_velocity", "The load's angular velocity", "[rad/s]",
         lambda log: [q(TH_L, "dtheta_l/dt", True)(log)]),
        ("cable_tension", "Cable tensions (negative: the rigid cable pushes)", "T [N]",
         lambda log: [Curve("T_1", log.tension_n[:, 0]), Curve("T_2", log.tension_n[:, 1])]),
    ]
    for col, name in ((0, "theta"), (2, "u")):
        if all(laws[n].thrust_states is not None for n in laws):
            specs.append((
                f"agents_{name}", f"PVTOL agents' {'attitude' if col == 0 else 'thrust'}",
                "[rad]" if col == 0 else "[N]",
                agents_z(col, name),
            ))
    return [
        save_figure(out_dir / f"{target}_{stem}.png", caption, ylabel, panels(fn))
        for stem, caption, ylabel, fn in specs
    ]
