"""Parameter tables of the thesis' academic examples (tables 3.1 and 4.1) as typed configuration.

The shipped tables live in `configs/reproduce/<target>.toml`. A user file given with `--params`
is merged over the shipped table key by key, so it need only hold the entries it changes; an
unknown key, a wrong type or a value a check refuses is a `ConfigError` naming the user's file and
the full dotted key (each `validate` raises a `KeyedValueError` naming the key below its table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coop_fc.core.checks import is_whole_multiple, require_non_negative, require_positive
from coop_fc.typed_config import (
    PROJECT_DIR,
    ConfigError,
    KeyedValueError,
    apply_overrides,
    load,
    read_toml,
    shipped_name,
)

SCHEMA_VERSION = 1
CONFIG_DIR = PROJECT_DIR / "configs" / "reproduce"

#: Reproduction targets and the shipped table of each.
TABLE_FILES: dict[str, str] = {
    "pvtol": "pvtol.toml",
    "cooperative": "cooperative.toml",
    "cooperative-pvtol": "cooperative_pvtol.toml",
}


def _schema(version: int) -> None:
    """Refuse a table of another layout than this one reads."""
    if version != SCHEMA_VERSION:
        raise KeyedValueError(
            "schema_version", f"{version} is not supported (this is {SCHEMA_VERSION})"
        )


def _whole_multiple(key: str, value: float, step_key: str, step: float) -> None:
    """Refuse `value` (at `key`) unless it is a whole number of `step` (at `step_key`): the
    fixed-step runs land on every log sample, hold and horizon only then."""
    if not is_whole_multiple(value, step):
        raise KeyedValueError(key, f"must be a whole number of {step_key} ({step}), got {value}")


# ----------------------------------------------------------------------------- chapter 3 (PVTOL)


@dataclass(frozen=True)
class PvtolVehicle:
    mass_kg: float
    inertia_kg_m2: float

    def validate(self) -> None:
        require_positive(self, "mass_kg", "inertia_kg_m2")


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
                raise KeyedValueError(
                    name,
                    f"the closed chain s^4 + K_4 s^3 + K_3 s^2 + K_2 s + K_1 is not "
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
        require_non_negative(self, "force_bound_n", "torque_bound_nm")
        require_positive(self, "hold_s")
        if self.seed < 0:  # numpy's generators take only non-negative seeds
            raise KeyedValueError("seed", f"must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class PvtolSim:
    t_final_s: float
    log_step_s: float  #: output step (table 3.1's Δt)
    integration_step_s: float  #: fixed RK4 step; must divide the crosswind hold

    def validate(self) -> None:
        require_positive(self, "t_final_s", "log_step_s", "integration_step_s")
        if self.integration_step_s > self.log_step_s:
            raise KeyedValueError(
                "integration_step_s",
                f"must not exceed log_step_s ({self.log_step_s}), got {self.integration_step_s}",
            )
        _whole_multiple("log_step_s", self.log_step_s, "integration_step_s",
                        self.integration_step_s)
        _whole_multiple("t_final_s", self.t_final_s, "log_step_s", self.log_step_s)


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
        require_positive(self, "gravity_m_s2")
        if self.initial.thrust_n <= 0.0:
            raise KeyedValueError("initial.thrust_n", f"must be positive (u = 0 is the law's "
                                  f"singularity), got {self.initial.thrust_n}")
        _whole_multiple("crosswind.hold_s", self.crosswind.hold_s, "sim.integration_step_s",
                        self.sim.integration_step_s)


# ------------------------------------------------------------------- chapter 4 (bar and cables)


@dataclass(frozen=True)
class LoadParams:
    mass_kg: float
    inertia_kg_m2: float
    half_length_m: float  #: l: centre of mass to each anchor

    def validate(self) -> None:
        require_positive(self, "mass_kg", "inertia_kg_m2", "half_length_m")


@dataclass(frozen=True)
class AgentParams:
    mass_kg: float
    cable_length_m: float

    def validate(self) -> None:
        require_positive(self, "mass_kg", "cable_length_m")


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
        require_positive(self, "k_p_1", "k_p_2", "k_v_1", "k_v_2")


@dataclass(frozen=True)
class BarSim:
    t_final_s: float
    log_step_s: float  #: output step (table 4.1's Δt)
    rtol: float  #: solve_ivp relative tolerance
    atol: float  #: solve_ivp absolute tolerance
    baumgarte_alpha_per_s: float  #: constraint stabilisation rate

    def validate(self) -> None:
        require_positive(self, "t_final_s", "log_step_s", "rtol", "atol", "baumgarte_alpha_per_s")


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
        require_positive(self, "inertia_1_kg_m2", "inertia_2_kg_m2", "k_13", "k_14")


@dataclass(frozen=True)
class ImpedanceParams:
    """The impedance law's cable-force estimator (a first-order lag), for `cooperative`."""

    force_estimate_time_constant_s: float

    def validate(self) -> None:
        require_positive(self, "force_estimate_time_constant_s")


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

    def anchor_rise_m(self) -> float:
        """How far anchor 2 sits above anchor 1 at the objective's rest, cables vertical:
        (y_2,d − l_2) − (y_1,d − l_1). The bar spans the anchors only if it is below 2l."""
        y_1 = self.objective.p_1_d_m[1] - self.agent_1.cable_length_m
        return (self.objective.y_2_d_m - self.agent_2.cable_length_m) - y_1

    def validate(self) -> None:
        """The table's own layout and gravity, an initial state on both cables, and an objective
        the bar can rest at; each refusal names the key to change."""
        _schema(self.schema_version)
        require_positive(self, "gravity_m_s2")
        self._check_initial_on_cables()
        bar_m = 2.0 * self.load.half_length_m
        rise = self.anchor_rise_m()
        if abs(rise) >= bar_m:
            raise KeyedValueError(
                "objective.y_2_d_m",
                f"{self.objective.y_2_d_m} puts the cables' anchors {abs(rise):.3f} m apart "
                f"vertically at rest, more than the bar's length 2l = {bar_m} m: no equilibrium "
                "with vertical cables (each anchor hangs agent_i.cable_length_m below its "
                "agent's objective)",
            )

    def _check_initial_on_cables(self) -> None:
        """Refuse an initial state whose agent i is not its cable's length from its anchor on
        the bar, naming that agent's position initial.p_i_m."""
        half = self.load.half_length_m
        l_1, l_2 = self.agent_1.cable_length_m, self.agent_2.cable_length_m
        ini = self.initial
        c, s = math.cos(ini.theta_l_rad), math.sin(ini.theta_l_rad)
        for i, (p_i, sign, l_i) in enumerate(((ini.p_1_m, -1.0, l_1), (ini.p_2_m, 1.0, l_2)), 1):
            ex = ini.p_l_m[0] + sign * half * c - p_i[0]
            ey = ini.p_l_m[1] + sign * half * s - p_i[1]
            length = math.hypot(ex, ey)
            if abs(length - l_i) > 1e-6:
                raise KeyedValueError(
                    f"initial.p_{i}_m",
                    f"violates cable {i}: {length:.6f} m from its anchor (initial.p_l_m, "
                    f"initial.theta_l_rad) but agent_{i}.cable_length_m = {l_i} m",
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
    source = shipped_name(shipped)  # configs/reproduce/<table>.toml, from any working folder
    data = read_toml(shipped, name=source)
    if params_file is not None:
        data = _merge(data, read_toml(params_file))
        source = str(params_file)
    if overrides:
        data = apply_overrides(data, overrides)
        source = f"{source} (with --set)"
    return load(TARGET_TYPES[target], data, source=source)
