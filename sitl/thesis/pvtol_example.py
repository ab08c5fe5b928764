"""The chapter-3 academic example (§3.3, table 3.1): the tracking law (3.46) under crosswind.

The plant is `sitl.planar.pvtol_body` (thrust dynamically extended), the controller the core's
`tracking_control`, evaluated at every stage of a fixed-step RK4 (the law is continuous in
time). The crosswind is held constant over whole integration steps. Two runs: with the crosswind
(figures 3-2…3-11, left) and without it (right), from the same table.

Criteria: the thrust u stays positive at every integration step (it never reaches the law's
singularity u = 0); under the crosswind the position error over the second half of the run stays
within `WIND_ERROR_SIGMAS` standard deviations of the stationary error the linearised closed loop
predicts for that wind (`crosswind_error_sigma_m`); without it the final state is the reference
within `CALM_TOLERANCE`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import linalg  # type: ignore[import-untyped]  # scipy ships no types
from tqdm import tqdm

from coop_fc.core.lqr import chain_lqr_gain, integrator_chain
from coop_fc.core.pvtol import AxisTrajectory, PvtolControl, PvtolParams, PvtolState
from coop_fc.core.pvtol import tracking_control as core_tracking_control
from sitl import SimulationDivergedError
from sitl.planar import pvtol_body
from sitl.planar.crosswind import Crosswind, make_crosswind
from sitl.planar.pvtol_body import TH, THD, UD, XD, ZD, Array, U, X, Z
from sitl.thesis.checks import Check
from sitl.thesis.figures import Curve, Panel, save_figure
from sitl.thesis.params import PvtolExample

#: Under crosswind the position error over the second half must stay within this many standard
#: deviations of the linear closed loop's stationary lateral response to the wind.
WIND_ERROR_SIGMAS = 4.0
CALM_TOLERANCE = 1e-3  #: final position [m], velocity [m/s] and attitude [rad] error, no wind
LQR_Q_CH3 = (1.0, 1.0, 0.1, 0.01)  #: (3.50), with R = 1 (3.51)


@dataclass(frozen=True)
class PvtolLog:
    """A logged run; one row per logged instant."""

    t_s: Array  #: (N,)
    s: Array  #: (N, 8) state (x, ẋ, z, ż, θ, θ̇, u, u̇)
    udd_n_s2: Array  #: (N,) ü
    tau_nm: Array  #: (N,) τ
    min_thrust_n: float  #: over every integration step
    singular_guard_steps: int  #: controller evaluations that hit the u ≈ 0 guard


def _core_state(s: Array) -> PvtolState:
    return PvtolState(*(float(v) for v in s[[X, XD, Z, ZD, TH, THD, U, UD]]))


def simulate_pvtol(
    ex: PvtolExample, wind: Crosswind | None, *, progress: bool = False, label: str = "pvtol"
) -> PvtolLog:
    """RK4 with step `sim.integration_step_s`, logged every `sim.log_step_s` (whole numbers of
    each other and of `sim.t_final_s`, as `PvtolSim.validate` checks)."""
    v, ini, ref, sim = ex.vehicle, ex.initial, ex.reference, ex.sim
    plant = pvtol_body.PvtolParams(m=v.mass_kg, J=v.inertia_kg_m2, g=ex.gravity_m_s2)
    params = PvtolParams(mass_kg=v.mass_kg, inertia_kg_m2=v.inertia_kg_m2,
                         gravity_m_s2=ex.gravity_m_s2)
    x_d = AxisTrajectory(ref.x_m, ref.vx_m_s)
    z_d = AxisTrajectory(ref.z_m, ref.vz_m_s)
    h = sim.integration_step_s
    per_log = round(sim.log_step_s / h)
    n_log = round(sim.t_final_s / sim.log_step_s)
    guard_hits = 0

    def control(s: Array) -> PvtolControl:
        nonlocal guard_hits
        c = core_tracking_control(_core_state(s), x_d, z_d, ex.gains.k_tra, ex.gains.k_alt,
                                  params)
        guard_hits += c.singular_guard
        return c

    def f(s: Array, w: tuple[float, float]) -> Array:
        c = control(s)
        return pvtol_body.derivative(s, c.thrust_accel_n_s2, c.torque_n_m, w[0], w[1], plant)

    s = np.array([ini.x_m, ini.vx_m_s, ini.z_m, ini.vz_m_s, ini.theta_rad, ini.omega_rad_s,
                  ini.thrust_n, ini.thrust_rate_n_s], dtype=float)
    states = np.empty((n_log + 1, 8))
    states[0] = s
    min_thrust = float(s[U])
    t = 0.0
    with tqdm(total=n_log, desc=label, unit="step", disable=not progress, leave=False) as bar:
        for k in range(n_log):
            for j in range(per_log):
                t = (k * per_log + j) * h
                w = wind.at(t) if wind is not None else (0.0, 0.0)
                k1 = f(s, w)
                k2 = f(s + 0.5 * h * k1, w)
                k3 = f(s + 0.5 * h * k2, w)
                k4 = f(s + h * k3, w)
                s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                min_thrust = min(min_thrust, float(s[U]))
            if not np.all(np.isfinite(s)):
                raise SimulationDivergedError(f"{label}: non-finite state at t = {t:.3f} s")
            states[k + 1] = s
            bar.update()
    controls = [control(row) for row in states]
    return PvtolLog(
        t_s=np.arange(n_log + 1, dtype=np.float64) * sim.log_step_s,
        s=states,
        udd_n_s2=np.array([c.thrust_accel_n_s2 for c in controls]),
        tau_nm=np.array([c.torque_n_m for c in controls]),
        min_thrust_n=min_thrust,
        singular_guard_steps=guard_hits,
    )


def crosswind_for(ex: PvtolExample) -> Crosswind | None:
    cw = ex.crosswind
    if not cw.enabled:
        return None
    return make_crosswind(force_bound_n=cw.force_bound_n, torque_bound_nm=cw.torque_bound_nm,
                          hold_s=cw.hold_s, horizon_s=ex.sim.t_final_s, seed=cw.seed)


def crosswind_error_sigma_m(ex: PvtolExample) -> float:
    """Stationary std of x under the crosswind force, for the feedback-linearised loop [m].

    On the chain (x, ẋ, ξ_5, ξ̇_5) closed by K_tra the wind adds w_1/m to ẍ; w_1 held over `hold_s`
    with variance a²/3 acts as white noise of intensity a² hold / 3 [N² s]. The covariance P
    solves A_cl P + P A_clᵀ + B_w S B_wᵀ = 0.
    """
    A, B = integrator_chain(4)
    A_cl = A - B @ np.array([ex.gains.k_tra])
    B_w = np.array([[0.0], [1.0 / ex.vehicle.mass_kg], [0.0], [0.0]])
    intensity = ex.crosswind.force_bound_n**2 * ex.crosswind.hold_s / 3.0
    P = linalg.solve_continuous_lyapunov(A_cl, -intensity * (B_w @ B_w.T))
    return float(math.sqrt(P[0, 0]))


def region_of_attraction(ex: PvtolExample) -> dict[str, Any]:
    """The start against the ball (3.45) of Theorem 3.2.4, on the altitude chain's error.

    The error is ε = ξ_alt − ξ_alt,d − γ_u
    = (z − z_d, ż − ż_d, u cos θ/m − (z̈_d + g), z⁽³⁾ − z_d⁽³⁾).
    The law is singular at u = 0, where ξ_6 = u cos θ/m is 0 too, i.e. ε_3 = −(z̈_d + g): a ball
    ‖ε‖ < |z̈_d + g| = |u_d cos θ_d/m| excludes it. That is (3.45) without the "+ g" it prints,
    which would give 2g at hover where (3.53) writes |g|. The reference here is at rest, so the
    radius is g. (3.54) finds the start inside (9.8 < g) by leaving out the altitude error; with
    it the norm is 9.914 > g: table 3.1 starts outside the ball, and the run's thrust staying
    positive is shown by the simulation, not by (3.45).
    """
    ini, ref, m, g = ex.initial, ex.reference, ex.vehicle.mass_kg, ex.gravity_m_s2
    err = (ini.z_m - ref.z_m, ini.vz_m_s - ref.vz_m_s,
           ini.thrust_n * math.cos(ini.theta_rad) / m - g,
           (ini.thrust_rate_n_s * math.cos(ini.theta_rad)
            - ini.thrust_n * ini.omega_rad_s * math.sin(ini.theta_rad)) / m)
    norm = math.sqrt(sum(v * v for v in err))
    return {
        "xi_alt_0_error_norm": norm,
        "radius_3_45": g,
        "inside_3_45": norm < g,
        "thesis_reported_xi_alt_0_norm": 9.8,
        "thesis_printed_radius_3_45": 2.0 * g,
        "g": g,
    }


def position_error_m(ex: PvtolExample, log: PvtolLog) -> Array:
    return np.hypot(log.s[:, X] - ex.reference.x_m, log.s[:, Z] - ex.reference.z_m)


def velocity_error_m_s(ex: PvtolExample, log: PvtolLog) -> Array:
    return np.hypot(log.s[:, XD] - ex.reference.vx_m_s, log.s[:, ZD] - ex.reference.vz_m_s)


def final_state(log: PvtolLog) -> dict[str, float]:
    names = ("x", "x_dot", "z", "z_dot", "theta", "theta_dot", "u", "u_dot")
    return {n: float(v) for n, v in zip(names, log.s[-1], strict=True)}


def run_example(
    ex: PvtolExample, out_dir: Path | None, *, target: str, progress: bool = False
) -> tuple[dict[str, Any], list[Check]]:
    """Both runs, the criteria, figures 3-2…3-11 and the summary entries."""
    wind = crosswind_for(ex)
    logs: dict[str, PvtolLog] = {}
    if wind is not None:
        logs["crosswind"] = simulate_pvtol(ex, wind, progress=progress, label=f"{target}:wind")
    logs["calm"] = simulate_pvtol(ex, None, progress=progress, label=f"{target}:calm")
    m, g = ex.vehicle.mass_kg, ex.gravity_m_s2
    exact = {"x": ex.reference.x_m, "x_dot": ex.reference.vx_m_s, "z": ex.reference.z_m,
             "z_dot": ex.reference.vz_m_s, "theta": 0.0, "theta_dot": 0.0, "u": m * g,
             "u_dot": 0.0}
    checks: list[Check] = []
    runs: dict[str, Any] = {}
    for name, log in logs.items():
        err = position_error_m(ex, log)
        half = err[len(err) // 2:]
        checks.append(Check(
            f"{name}: thrust never crosses zero",
            log.min_thrust_n > 0.0 and log.singular_guard_steps == 0,
            f"min u = {log.min_thrust_n:.4f} N, singular-guard evaluations "
            f"{log.singular_guard_steps}",
        ))
        runs[name] = {
            "final": final_state(log),
            "min_thrust_n": log.min_thrust_n,
            "max_position_error_second_half_m": float(half.max()),
            "final_position_error_m": float(err[-1]),
            "final_velocity_error_m_s": float(velocity_error_m_s(ex, log)[-1]),
        }
        if name == "crosswind":
            sigma = crosswind_error_sigma_m(ex)
            runs[name]["predicted_lateral_error_std_m"] = sigma
            checks.append(Check(
                "crosswind: position error stays bounded",
                float(half.max()) < WIND_ERROR_SIGMAS * sigma,
                f"max error over the second half {half.max():.3f} m (bound "
                f"{WIND_ERROR_SIGMAS:g} x {sigma:.3f} m, the predicted stationary std)",
            ))
        else:
            fin = final_state(log)
            worst = max(abs(fin[k] - exact[k]) for k in ("x", "z", "x_dot", "z_dot", "theta"))
            checks.append(Check(
                "calm: converges to the reference",
                worst < CALM_TOLERANCE,
                f"largest final error {worst:.2e} (limit {CALM_TOLERANCE:g})",
            ))
    figures = [] if out_dir is None else write_figures(out_dir, target, ex, logs)
    summary = {
        "target": target,
        "exact": exact,
        "runs": runs,
        "region_of_attraction": region_of_attraction(ex),
        "gains": {
            "table": list(ex.gains.k_tra),
            "lqr_3_50": list(chain_lqr_gain(LQR_Q_CH3, 1.0)),
            "thesis_reported_3_52": [1.0, 2.91712925, 3.75482154, 2.74219676],
        },
        "thesis_reported": {
            "thrust_crosses_zero": False,
            "error_bounded_under_crosswind": True,
            "reference": {"x": -1.0, "z": 1.5},
        },
        "figures": [p.name for p in figures],
    }
    return summary, checks


def write_figures(
    out_dir: Path, target: str, ex: PvtolExample, logs: dict[str, PvtolLog]
) -> list[Path]:
    """Figures 3-2…3-11, one PNG each, the runs side by side."""
    titles = {"crosswind": "with crosswind", "calm": "without crosswind"}

    def col(i: int, label: str) -> Any:
        return lambda log: [Curve(label, log.s[:, i])]

    specs: list[tuple[str, str, str, Any]] = [
        ("fig3-2_position", "PVTOL position", "[m]",
         lambda log: [Curve("x", log.s[:, X]), Curve("z", log.s[:, Z])]),
        ("fig3-3_velocity", "PVTOL velocity", "[m/s]",
         lambda log: [Curve("dx/dt", log.s[:, XD]), Curve("dz/dt", log.s[:, ZD])]),
        ("fig3-4_position_error", "PVTOL absolute position error", "[m]",
         lambda log: [Curve("|x - x_d|", np.abs(log.s[:, X] - ex.reference.x_m)),
                      Curve("|z - z_d|", np.abs(log.s[:, Z] - ex.reference.z_m))]),
        ("fig3-5_velocity_error", "PVTOL absolute velocity error", "[m/s]",
         lambda log: [Curve("|dx/dt|", np.abs(log.s[:, XD] - ex.reference.vx_m_s)),
                      Curve("|dz/dt|", np.abs(log.s[:, ZD] - ex.reference.vz_m_s))]),
        ("fig3-6_attitude", "PVTOL attitude", "theta [rad]", col(TH, "theta")),
        ("fig3-7_angular_velocity", "PVTOL angular velocity", "[rad/s]", col(THD, "dtheta/dt")),
        ("fig3-8_torque", "PVTOL input torque", "tau [N m]",
         lambda log: [Curve("tau", log.tau_nm)]),
        ("fig3-9_thrust", "PVTOL thrust", "u [N]", col(U, "u")),
        ("fig3-10_thrust_rate", "PVTOL thrust rate", "du/dt [N/s]", col(UD, "du/dt")),
        ("fig3-11_thrust_accel", "PVTOL thrust second derivative", "[N/s^2]",
         lambda log: [Curve("d2u/dt2", log.udd_n_s2)]),
    ]
    return [
        save_figure(out_dir / f"{target}_{stem}.png", caption, ylabel,
                    [Panel(titles[n], logs[n].t_s, fn(logs[n])) for n in logs])
        for stem, caption, ylabel, fn in specs
    ]
