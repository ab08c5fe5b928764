"""The chapter-4 laws as controllers of the planar bar DAE, calling the pure core.

The core works in 3D ENU; a planar vector (x, y) of chapter 4 (y up) is the 3D (x, 0, z)
(`planar_to_vec3`). Agent 1 is the objective's leader, agent 2 the follower.
"""

from __future__ import annotations

import math

import numpy as np

from coop_fc.core.force_law import ForceLawParams, force_law, planar_to_vec3, vec3_to_planar
from coop_fc.core.impedance import impedance_force
from coop_fc.core.load_share import load_shares
from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from coop_fc.core.objectives import Term, evaluate_objective
from coop_fc.core.pvtol import Gains4, PvtolParams, PvtolState, force_regulation_control
from sitl.planar.bar_cables import X_1, X_2, Y_1, Y_2, Array, BarCableParams
from sitl.planar.pvtol_body import thrust_vector
from sitl.thesis.params import CooperativeExample

AGENTS = ("agent_1", "agent_2")


def bar_params(ex: CooperativeExample) -> BarCableParams:
    """The DAE's physical parameters from a chapter-4 table."""
    return BarCableParams(
        m_l=ex.load.mass_kg,
        J_l=ex.load.inertia_kg_m2,
        l_bar=ex.load.half_length_m,
        m_1=ex.agent_1.mass_kg,
        m_2=ex.agent_2.mass_kg,
        l_1=ex.agent_1.cable_length_m,
        l_2=ex.agent_2.cable_length_m,
        g=ex.gravity_m_s2,
    )


def initial_coordinates(ex: CooperativeExample) -> tuple[Array, Array]:
    """(q0, q̇0) of the table."""
    i = ex.initial
    q0 = np.array([*i.p_l_m, i.theta_l_rad, *i.p_1_m, *i.p_2_m], dtype=float)
    qd0 = np.array([*i.v_l_m_s, i.omega_l_rad_s, *i.v_1_m_s, *i.v_2_m_s], dtype=float)
    return q0, qd0


def agent_positions(q: Array) -> tuple[tuple[float, float], tuple[float, float]]:
    return (float(q[X_1]), float(q[Y_1])), (float(q[X_2]), float(q[Y_2]))


def agent_velocities(qd: Array) -> tuple[tuple[float, float], tuple[float, float]]:
    return (float(qd[X_1]), float(qd[Y_1])), (float(qd[X_2]), float(qd[Y_2]))


class AcademicObjective:
    """The objective (4.46) through the core's catalogue: per-agent ψ_i and ∂ψ_i/∂p_i."""

    def __init__(self, ex: CooperativeExample) -> None:
        spec = ObjectiveSpec(
            kind="academic",
            leader=AGENTS[0],
            leader_gain_n_per_m=ex.gains.k_p_1,
            follower_gain_n_per_m=ex.gains.k_p_2,
        )
        self._terms: tuple[tuple[Term, ...], ...] = tuple(build_terms(spec, a) for a in AGENTS)
        p1d = ex.objective.p_1_d_m
        self._refs = (planar_to_vec3(p1d), planar_to_vec3((0.0, ex.objective.y_2_d_m)))

    def evaluate(self, q: Array) -> tuple[float, tuple[tuple[float, float], ...]]:
        """(ψ_1 + ψ_2 [J], (∂ψ_1/∂p_1, ∂ψ_2/∂p_2) [N])."""
        psi = 0.0
        grads = []
        for terms, p, ref in zip(self._terms, agent_positions(q), self._refs, strict=True):
            value = evaluate_objective(terms, planar_to_vec3(p), {}, ref)
            psi += value.psi
            grads.append(vec3_to_planar(value.gradient_n))
        return psi, tuple(grads)


class ProposedLaw:
    """The passivity-based law (4.51) = (4.33) with (4.46): force-input agents, no own states."""

    n_states = 0

    def __init__(self, ex: CooperativeExample) -> None:
        half = ex.load.half_length_m
        shares = load_shares(((-half, 0.0, 0.0), (half, 0.0, 0.0)), ex.load.mass_kg)
        self._laws = tuple(
            ForceLawParams(
                mass_kg=m,
                load_share_kg=w,
                damping_n_s_per_m=k_v,
                gravity_m_s2=ex.gravity_m_s2,
            )
            for m, w, k_v in zip(
                (ex.agent_1.mass_kg, ex.agent_2.mass_kg),
                shares,
                (ex.gains.k_v_1, ex.gains.k_v_2),
                strict=True,
            )
        )
        self._objective = AcademicObjective(ex)

    def desired_forces(self, q: Array, qd: Array) -> Array:
        """u_1, u_2 of (4.51) [N], planar, stacked."""
        _, grads = self._objective.evaluate(q)
        out: list[float] = []
        for law, v, grad in zip(self._laws, agent_velocities(qd), grads, strict=True):
            r = force_law(planar_to_vec3(v), planar_to_vec3(grad), law)
            out.extend(vec3_to_planar(r.force_enu_n))
        return np.array(out)

    def initial_states(self) -> Array:
        return np.zeros(0)

    def agent_forces(self, t_s: float, q: Array, qd: Array, z: Array) -> Array:
        return self.desired_forces(q, qd)

    def state_derivative(
        self, t_s: float, q: Array, qd: Array, z: Array, cable_on_agents_n: Array
    ) -> Array:
        return np.zeros(0)

    def objective(self, q: Array) -> float:
        return self._objective.evaluate(q)[0]


class ImpedanceLaw:
    """The impedance comparison law (4.52) through the core, fed by a cable-force estimate.

    The law cancels the cable force on each agent; the thesis assumes it "measured or estimated".
    With an instantaneous ideal measurement the closed loop is ill-posed at table 4.1's start (the
    agents become position-driven and the collinear horizontal cables lock), and once the agents
    settle nothing damps the bar's swing. So the force comes from an estimator modelled as a
    first-order lag with time constant τ_f: ḟ̂ = (f − f̂)/τ_f, started at zero. The controller
    states z are f̂ = (f̂_1x, f̂_1y, f̂_2x, f̂_2y) [N]. Agent 2's target x_2,d is the equilibrium
    spacing (4.52) takes from the geometry.
    """

    n_states = 4

    def __init__(self, ex: CooperativeExample, x_2_d_m: float) -> None:
        if ex.impedance is None:
            raise ValueError("the impedance law needs the [impedance] table")
        self._tau_s = ex.impedance.force_estimate_time_constant_s
        self._masses = (ex.agent_1.mass_kg, ex.agent_2.mass_kg)
        self._kp = (ex.gains.k_p_1, ex.gains.k_p_2)
        self._kv = (ex.gains.k_v_1, ex.gains.k_v_2)
        p1d = ex.objective.p_1_d_m
        self._targets = (planar_to_vec3(p1d), planar_to_vec3((x_2_d_m, ex.objective.y_2_d_m)))
        self._g = ex.gravity_m_s2

    def initial_states(self) -> Array:
        return np.zeros(4)

    def agent_forces(self, t_s: float, q: Array, qd: Array, z: Array) -> Array:
        out: list[float] = []
        for i, (p, v) in enumerate(zip(agent_positions(q), agent_velocities(qd), strict=True)):
            f = impedance_force(
                planar_to_vec3(p),
                planar_to_vec3(v),
                self._targets[i],
                planar_to_vec3((float(z[2 * i]), float(z[2 * i + 1]))),
                self._masses[i],
                self._kp[i],
                self._kv[i],
                self._g,
            )
            out.extend(vec3_to_planar(f))
        return np.array(out)

    def state_derivative(
        self, t_s: float, q: Array, qd: Array, z: Array, cable_on_agents_n: Array
    ) -> Array:
        return (cable_on_agents_n - z) / self._tau_s

    def objective(self, q: Array) -> float:
        return 0.0


class PvtolAgentsLaw:
    """Theorem 4.2.6: PVTOL agents whose thrust vector tracks (4.51) by force regulation (3.48).

    Controller states z = (θ_1, θ̇_1, u_1, u̇_1, θ_2, θ̇_2, u_2, u̇_2) [rad, rad/s, N, N/s]; the
    force on agent i in the DAE is its thrust vector u_i (−sin θ_i, cos θ_i). The agents start
    level in attitude rate and thrust rate, with their thrust vector equal to the law's force at
    the initial state (the thesis gives no PVTOL initial state for this example).
    """

    n_states = 8

    def __init__(self, ex: CooperativeExample) -> None:
        if ex.pvtol_agents is None:
            raise ValueError("the PVTOL-agent example needs the [pvtol_agents] table")
        pa = ex.pvtol_agents
        self._law = ProposedLaw(ex)
        self._ex = ex
        self._params = tuple(
            PvtolParams(mass_kg=m, inertia_kg_m2=J, gravity_m_s2=ex.gravity_m_s2)
            for m, J in ((ex.agent_1.mass_kg, pa.inertia_1_kg_m2),
                         (ex.agent_2.mass_kg, pa.inertia_2_kg_m2))
        )
        self._gains: Gains4 = (0.0, 0.0, pa.k_13, pa.k_14)

    def initial_states(self) -> Array:
        q0, qd0 = initial_coordinates(self._ex)
        f = self._law.desired_forces(q0, qd0)
        z = []
        for i in range(2):
            fx, fy = float(f[2 * i]), float(f[2 * i + 1])
            z.extend([math.atan2(-fx, fy), 0.0, math.hypot(fx, fy), 0.0])
        return np.array(z)

    def agent_forces(self, t_s: float, q: Array, qd: Array, z: Array) -> Array:
        out: list[float] = []
        for i in range(2):
            out.extend(thrust_vector(float(z[4 * i]), float(z[4 * i + 2])))
        return np.array(out)

    def state_derivative(
        self, t_s: float, q: Array, qd: Array, z: Array, cable_on_agents_n: Array
    ) -> Array:
        desired = self._law.desired_forces(q, qd)
        zd = np.empty(8)
        for i, ((x, y), (vx, vy)) in enumerate(
            zip(agent_positions(q), agent_velocities(qd), strict=True)
        ):
            th, thd, u, ud = (float(v) for v in z[4 * i:4 * i + 4])
            state = PvtolState(x, vx, y, vy, th, thd, u, ud)
            c = force_regulation_control(
                state,
                (float(desired[2 * i]), float(desired[2 * i + 1])),
                self._gains,
                self._gains,
                self._params[i],
            )
            zd[4 * i:4 * i + 4] = (thd, c.torque_n_m / self._params[i].inertia_kg_m2, ud,
                                   c.thrust_accel_n_s2)
        return zd

    def objective(self, q: Array) -> float:
        return self._law.objective(q)

    def thrust_n(self, z: Array) -> Array:
        """Thrust magnitudes (u_1, u_2) [N] of logged controller states (N, 8)."""
        return z[:, [2, 6]]
