"""Parameter tables of the thesis' academic examples (tables 3.1 and 4.1) as typed configuration.

The shipped tables live in `configs/reproduce/<target>.toml`. A user file given with `--params`
is merged over the shipped table key by key, so it need only hold the entries it changes; an
unknown key or a wrong type is a `ConfigError` naming the user's file and the dotted key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coop_fc.core.checks import is_whole_multiple
from coop_fc.typed_config import ConfigError, KeyedValueError, apply_overrides, load, read_toml

SCHEMA_VERSION = 1
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "reproduce"

#: Reproduction targets and the shipped table of each.
TABLE_FILES: dict[str, str] = {
    "pvtol": "pvtol.toml",
    "cooperative": "cooperative.toml",
    "cooperative-pvtol": "cooperative_pvtol.toml",
}


def _positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not value > 0.0:
            raise ValueError(f"{owner}.{name} must be positive, got {value}")


def _schema(version: int) -> None:
    if version != SCHEMA_VERSION:
        raise ValueError(
            f"schema_version {version} is not supported (this is {SCHEMA_VERSION})"
        )


# ----------------------------------------------------------------------------- chapter 3 (PVTOL)


@dataclass(frozen=True)
class PvtolVehicle:
    mass_kg: float
    inertia_kg_m2: float

    def validate(self) -> None:
        _positive("vehicle", mass_kg=self.mass_kg, inertia_kg_m2=self.inertia_kg_m2)


@dataclass(frozen=True)
class PvtolPose:
    """A PVTOL state (x, z horizontal/vertical; θ roll in the plane; u thrust)."""

    x_m: float
    z_m: float
    vx_m_s: float
    vz_m_s: float
    theta_rad: float
    omega_rad_s: float


@dataclass(frozen=True)
class PvtolInitial(PvtolPose):
    thrust_n: float  #: u_0 (table 3.1: 0.01 m N)
    thrust_rate_n_s: float  #: u̇_0


@dataclass(frozen=True)
class LinearGains:
    """State-feedback gains of the x⁽⁴⁾ / z⁽⁴⁾ integrator chains, (3.52)."""

    k_tra: tuple[float, float, float, float]
    k_alt: tuple[float, float, float, float]

    def validate(self) -> None:
        """Each closed chain s⁴ + K_4 s³ + K_3 s² + K_2 s + K_1 must be Hurwitz (positive gains
        are necessary, not sufficient: 10, 1, 1, 1 is unstable)."""
        for name in ("k_tra", "k_alt"):
            k = getattr(self, name)
            roots = np.roots([1.0, k[3], k[2], k[1], k[0]])
            worst = roots[np.argmax(roots.real)]
            if any(g <= 0.0 for g in k) or worst.real >= 0.0:
                raise ValueError(
                    f"{name}: the closed chain s^4 + K_4 s^3 + K_3 s^2 + K_2 s + K_1 is not "
                    f"Hurwitz (a root at {worst:.4g} 1/s); every gain must be positive and "
                    "the Routh conditions hold"
                )


@dataclass(frozen=True)
class CrosswindParams:
    enabled: bool
    force_bound_n: float  #: w_1 ~ U(−bound, bound), (3.55)
    torque_bound_nm: float  #: w_2 ~ U(−bound, bound), (3.56)
    hold_s: float  #: each draw is held this long
    seed: int

    def validate(self) -> None:
        if self.force_bound_n < 0.0 or self.torque_bound_nm < 0.0:
            raise ValueError("crosswind bounds must be non-negative")
        _positive("crosswind", hold_s=self.hold_s)
        if self.seed < 0:  # numpy's generators take only non-negative seeds
            raise KeyedValueError("seed", f"must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class PvtolSim:
    t_final_s: float
    log_step_s: float  #: output step (table 3.1's Δt)
    integration_step_s: float  #: fixed RK4 step; must divide the crosswind hold

    def validate(self) -> None:
        _positive(
            "sim",
            t_final_s=self.t_final_s,
            log_step_s=self.log_step_s,
            integration_step_s=self.integration_step_s,
        )
        if self.integration_step_s > self.log_step_s:
            raise ValueError("sim.integration_step_s must not exceed sim.log_step_s")
        if not is_whole_multiple(self.log_step_s, self.integration_step_s):
            raise ValueError("sim.log_step_s must be a whole number of sim.integration_step_s")
        if not is_whole_multiple(self.t_final_s, self.log_step_s):
            raise ValueError("sim.t_final_s must be a whole number of sim.log_step_s")


@dataclass(frozen=True)
class PvtolExample:
    """Table 3.1 and the crosswind of (3.55)–(3.56)."""

    schema_version: int
    gravity_m_s2: float
    vehicle: PvtolVehicle
    reference: PvtolPose
    initial: PvtolInitial
    gains: LinearGains
    crosswind: CrosswindParams
    sim: PvtolSim

    def validate(self) -> None:
        _schema(self.schema_version)
        _positive("<root>", gravity_m_s2=self.gravity_m_s2)
        if self.initial.thrust_n <= 0.0:
            raise ValueError("initial.thrust_n must be positive: u = 0 is the law's singularity")
        if not is_whole_multiple(self.crosswind.hold_s, self.sim.integration_step_s):
            raise ValueError("crosswind.hold_s must be a whole number of sim.integration_step_s")


# ------------------------------------------------------------------- chapter 4 (bar and cables)


@dataclass(frozen=True)
class LoadParams:
    mass_kg: float
    inertia_kg_m2: float
    half_length_m: float  #: l: centre of mass to each anchor

    def validate(self) -> None:
        _positive(
            "load",
            mass_kg=self.mass_kg,
            inertia_kg_m2=self.inertia_kg_m2,
            half_length_m=self.half_length_m,
        )


@dataclass(frozen=True)
class AgentParams:
    mass_kg: float
    cable_length_m: float

    def validate(self) -> None:
        _positive("agent", mass_kg=self.mass_kg, cable_length_m=self.cable_length_m)


@dataclass(frozen=True)
class BarInitial:
    """Initial configuration and velocities; it must satisfy both cable constraints."""

    p_1_m: tuple[float, float]
    p_2_m: tuple[float, float]
    p_l_m: tuple[float, float]
    theta_l_rad: float
    v_1_m_s: tuple[float, float]
    v_2_m_s: tuple[float, float]
    v_l_m_s: tuple[float, float]
    omega_l_rad_s: float


@dataclass(frozen=True)
class ObjectiveParams:
    """The academic objective (4.46): leader to p_1,d, follower's altitude to y_2,d."""

    p_1_d_m: tuple[float, float]
    y_2_d_m: float


@dataclass(frozen=True)
class CooperativeGains:
    """Objective gains k_p,i and Rayleigh damping k_v,i of (4.51).

    LQR on p̈ = u with Q = diag(10, 1), R = 1 gives k_p = √10 and k_v = √(1 + 2√10); the thesis'
    (4.48) prints the same two numbers under swapped labels.
    """

    k_p_1: float
    k_p_2: float
    k_v_1: float
    k_v_2: float

    def validate(self) -> None:
        _positive("gains", k_p_1=self.k_p_1, k_p_2=self.k_p_2, k_v_1=self.k_v_1, k_v_2=self.k_v_2)


@dataclass(frozen=True)
class BarSim:
    t_final_s: float
    log_step_s: float  #: output step (table 4.1's Δt)
    rtol: float  #: solve_ivp relative tolerance
    atol: float  #: solve_ivp absolute tolerance
    baumgarte_alpha_per_s: float  #: constraint stabilisation rate

    def validate(self) -> None:
        _positive(
            "sim",
            t_final_s=self.t_final_s,
            log_step_s=self.log_step_s,
            rtol=self.rtol,
            atol=self.atol,
            baumgarte_alpha_per_s=self.baumgarte_alpha_per_s,
        )


@dataclass(frozen=True)
class PvtolAgents:
    """PVTOL agents under force regulation (3.48), for the `cooperative-pvtol` target.

    (3.48) uses only the third and fourth gains of each chain: K_13 on the thrust-acceleration
    error and K_14 on the jerk. They set how fast the thrust vector follows the cooperative
    law's force, and that loop must be fast enough for Theorem 4.2.6's condition (4.39).
    """

    inertia_1_kg_m2: float
    inertia_2_kg_m2: float
    k_13: float  #: [1/s²] gain on (F/m − u/m)
    k_14: float  #: [1/s] gain on d(F/m)/dt

    def validate(self) -> None:
        _positive(
            "pvtol_agents",
            inertia_1_kg_m2=self.inertia_1_kg_m2,
            inertia_2_kg_m2=self.inertia_2_kg_m2,
            k_13=self.k_13,
            k_14=self.k_14,
        )


@dataclass(frozen=True)
class ImpedanceParams:
    """The impedance law's cable-force estimator (a first-order lag), for `cooperative`."""

    force_estimate_time_constant_s: float

    def validate(self) -> None:
        _positive("impedance", force_estimate_time_constant_s=self.force_estimate_time_constant_s)


@dataclass(frozen=True)
class CooperativeExample:
    """Table 4.1, the gains (4.48) and the simulation settings."""

    schema_version: int
    gravity_m_s2: float
    load: LoadParams
    agent_1: AgentParams
    agent_2: AgentParams
    initial: BarInitial
    objective: ObjectiveParams
    gains: CooperativeGains
    sim: BarSim
    impedance: ImpedanceParams | None = None
    pvtol_agents: PvtolAgents | None = None

    def validate(self) -> None:
        _schema(self.schema_version)
        _positive("<root>", gravity_m_s2=self.gravity_m_s2)
        half = self.load.half_length_m
        l_1, l_2 = self.agent_1.cable_length_m, self.agent_2.cable_length_m
        if abs(l_1 - l_2) >= 2.0 * half:
            raise ValueError(
                f"|l_1 − l_2| = {abs(l_1 - l_2)} must be below the bar length 2l = {2 * half}: "
                "otherwise no configuration has both cables vertical"
            )
        ini = self.initial
        c, s = math.cos(ini.theta_l_rad), math.sin(ini.theta_l_rad)
        for i, (p_i, sign, l_i) in enumerate(((ini.p_1_m, -1.0, l_1), (ini.p_2_m, 1.0, l_2)), 1):
            ex = ini.p_l_m[0] + sign * half * c - p_i[0]
            ey = ini.p_l_m[1] + sign * half * s - p_i[1]
            length = math.hypot(ex, ey)
            if abs(length - l_i) > 1e-6:
                raise ValueError(
                    f"initial state violates cable {i}: |e_{i}| = {length:.6f} m but "
                    f"l_{i} = {l_i} m (initial.p_{i}_m, initial.p_l_m, initial.theta_l_rad)"
                )


TARGET_TYPES: dict[str, type[Any]] = {
    "pvtol": PvtolExample,
    "cooperative": CooperativeExample,
    "cooperative-pvtol": CooperativeExample,
}


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_params(
    target: str, params_file: str | Path | None = None, overrides: tuple[str, ...] = ()
) -> Any:
    """The shipped table of `target`, with a user TOML file and `KEY=VALUE` overrides over it."""
    if target not in TABLE_FILES:
        raise ConfigError("target", target, f"unknown target (known: {', '.join(TABLE_FILES)})")
    shipped = CONFIG_DIR / TABLE_FILES[target]
    data = read_toml(shipped)
    source = str(shipped)
    if params_file is not None:
        data = _merge(data, read_toml(params_file))
        source = str(params_file)
    if overrides:
        data = apply_overrides(data, overrides)
        source = f"{source} (with --set)"
    return load(TARGET_TYPES[target], data, source=source)
