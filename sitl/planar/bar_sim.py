"""Closed-loop integration of the two-agent bar DAE under a controller, logged at a fixed step.

The state is (q, q̇, z): the DAE coordinates and the controller's own states z (a force
estimator, or the PVTOL agents' attitude and thrust). Integration is scipy's DOP853 with tight
tolerances, restarted at every log step so that the log is exact at the thesis' Δt and a tqdm bar
can show progress; λ is recomputed at each logged sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.integrate import solve_ivp  # type: ignore[import-untyped]  # scipy ships no types
from tqdm import tqdm

from sitl import SimulationDivergedError
from sitl.planar.bar_cables import (
    Array,
    BarCableParams,
    Stabilisation,
    accelerations,
    cable_forces_on_agents,
    cable_vectors,
    compensated_potential,
    compensated_potential_min,
    constraints,
    kinetic_energy,
    tensions,
)

#: Length of the start [s] re-integrated on a 501-point grid to resolve a pushing cable.
FINE_START_S = 0.5


class BarController(Protocol):
    """What drives the agents of the bar DAE."""

    @property
    def n_states(self) -> int:
        """Number of controller states z."""
        ...

    def initial_states(self) -> Array: ...

    def agent_forces(self, t_s: float, q: Array, qd: Array, z: Array) -> Array:
        """Forces (u_1x, u_1y, u_2x, u_2y) [N] acting on the agents besides gravity and cables."""
        ...

    def state_derivative(
        self, t_s: float, q: Array, qd: Array, z: Array, cable_on_agents_n: Array
    ) -> Array:
        """ż, given the cable forces on the agents (f_1x, f_1y, f_2x, f_2y) [N]."""
        ...

    def objective(self, q: Array) -> float:
        """ψ(p_1, p_2) [J] for the storage function (C.22); 0 if the law has none."""
        ...


@dataclass(frozen=True)
class BarLog:
    """A logged run; arrays have one row per logged instant."""

    t_s: Array  #: (N,)
    q: Array  #: (N, 7) coordinates
    qd: Array  #: (N, 7) velocities
    z: Array  #: (N, n_states) controller states
    lam: Array  #: (N, 2) multipliers [N/m]
    tension_n: Array  #: (N, 2) cable tensions [N]; negative is compression
    u_n: Array  #: (N, 4) agent forces [N]
    drift_m2: Array  #: (N,) max |φ_i| [m²]
    storage_j: Array  #: (N,) V of (C.22) = ½ q̇ᵀMq̇ + U' − U'_min + ψ [J]
    compression_window_s: tuple[float, float] | None  #: first/last instant a cable pushes
    min_tension_n: float  #: over the run (including the refined start)
    compression_max_sag_deg: float | None  #: flatter cable's angle below horizontal, worst case


def closed_loop_rhs(
    p: BarCableParams, stab: Stabilisation, controller: BarController
) -> Callable[[float, Array], Array]:
    """ẋ(t, x) of the closed loop, x = (q, q̇, z)."""

    def rhs(t: float, x: Array) -> Array:
        q, qd, z = x[:7], x[7:14], x[14:]
        u = controller.agent_forces(t, q, qd, z)
        qdd, lam = accelerations(q, qd, u, p, stab)
        f1, f2 = cable_forces_on_agents(q, lam, p)
        zd = controller.state_derivative(t, q, qd, z, np.concatenate([f1, f2]))
        return np.concatenate([qd, qdd, zd])

    return rhs


def simulate_bar(
    p: BarCableParams,
    stab: Stabilisation,
    controller: BarController,
    q0: Array,
    qd0: Array,
    *,
    t_final_s: float,
    log_step_s: float,
    rtol: float,
    atol: float,
    progress: bool = False,
    label: str = "bar",
) -> BarLog:
    """Integrate from (q0, q̇0) to t_final_s and log every log_step_s."""
    n_z = controller.n_states
    x = np.concatenate([q0, qd0, controller.initial_states()])

    rhs = closed_loop_rhs(p, stab, controller)
    n_steps = max(1, math.ceil(t_final_s / log_step_s - 1e-9))
    times = np.minimum(np.arange(n_steps + 1) * log_step_s, t_final_s)
    states = np.empty((n_steps + 1, x.size))
    states[0] = x
    bar = tqdm(total=n_steps, desc=label, unit="step", disable=not progress, leave=False)
    with bar:
        for k in range(n_steps):
            sol = solve_ivp(
                rhs, (times[k], times[k + 1]), x, method="DOP853", rtol=rtol, atol=atol
            )
            if not sol.success:
                raise SimulationDivergedError(
                    f"{label}: integration failed at t = {times[k]:.3f} s: {sol.message}")
            x = sol.y[:, -1]
            if not np.all(np.isfinite(x)):
                raise SimulationDivergedError(
                    f"{label}: non-finite state at t = {times[k + 1]:.3f} s")
            states[k + 1] = x
            bar.update()
    return _log(p, stab, controller, times, states, n_z, rtol, atol)


def _log(
    p: BarCableParams,
    stab: Stabilisation,
    controller: BarController,
    times: Array,
    states: Array,
    n_z: int,
    rtol: float,
    atol: float,
) -> BarLog:
    n = len(times)
    lam = np.empty((n, 2))
    u = np.empty((n, 4))
    drift = np.empty(n)
    storage = np.empty(n)
    u_min = compensated_potential_min(p)
    for k in range(n):
        q, qd, z = states[k, :7], states[k, 7:14], states[k, 14:]
        u[k] = controller.agent_forces(float(times[k]), q, qd, z)
        _, lam[k] = accelerations(q, qd, u[k], p, stab)
        drift[k] = float(np.max(np.abs(constraints(q, p))))
        storage[k] = (kinetic_energy(qd, p) + compensated_potential(q, p) - u_min
                      + controller.objective(q))
    tension = np.array([tensions(row, p) for row in lam])
    window = _compression(p, stab, controller, times, states, tension, rtol, atol)
    return BarLog(
        t_s=times,
        q=states[:, :7],
        qd=states[:, 7:14],
        z=states[:, 14:14 + n_z],
        lam=lam,
        tension_n=tension,
        u_n=u,
        drift_m2=drift,
        storage_j=storage,
        compression_window_s=window[0],
        min_tension_n=window[1],
        compression_max_sag_deg=window[2],
    )


def sag_deg(q: Array, p: BarCableParams) -> float:
    """The flatter cable's angle below the horizontal [deg] (0: a horizontal cable)."""
    return min(float(np.degrees(np.arctan2(-e[1], abs(e[0])))) for e in cable_vectors(q, p))


def _compression(
    p: BarCableParams,
    stab: Stabilisation,
    controller: BarController,
    times: Array,
    states: Array,
    tension: Array,
    rtol: float,
    atol: float,
) -> tuple[tuple[float, float] | None, float, float | None]:
    """Where either cable pushes: (window, min tension, worst sag angle while pushing).

    Resolved on a fine grid over the first `FINE_START_S` (at least one log step), where table
    4.1's horizontal-cable start makes the rigid model push for about a tenth of a second, and at
    every logged sample.
    """
    samples: list[tuple[float, Array, Array]] = []  # (t, tensions, q)
    t0 = float(times[0])
    t1 = min(float(times[-1]), t0 + max(FINE_START_S, float(times[min(1, len(times) - 1)]) - t0))
    if t1 > t0:
        rhs = closed_loop_rhs(p, stab, controller)
        sol = solve_ivp(rhs, (t0, t1), states[0], method="DOP853", rtol=rtol, atol=atol,
                        t_eval=np.linspace(t0, t1, 501))
        for k in range(sol.y.shape[1]):
            q, qd, z = sol.y[:7, k], sol.y[7:14, k], sol.y[14:, k]
            u = controller.agent_forces(float(sol.t[k]), q, qd, z)
            _, lam = accelerations(q, qd, u, p, stab)
            samples.append((float(sol.t[k]), tensions(lam, p), q))
    samples += [(float(t), tn, states[k + 1, :7])
                for k, (t, tn) in enumerate(zip(times[1:], tension[1:], strict=True))]
    minimum = min(float(tn.min()) for _, tn, _ in samples) if samples else float(tension.min())
    pushing = [(t, sag_deg(q, p)) for t, tn, q in samples if tn.min() < 0.0]
    if not pushing:
        return None, minimum, None
    ts = [t for t, _ in pushing]
    return (min(ts), max(ts)), minimum, max(sag for _, sag in pushing)
