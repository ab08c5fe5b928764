"""Scenarios: a typed TOML description of one lockstep mission (world, vehicles, control, mission,
success criteria), loaded from `configs/scenarios/<name>.toml` or any path.

Vehicles name a type from `configs/vehicle_types/<type>.toml` (a `VehicleSpec`); everything starts
resting on the floor, cables slack. Positions ENU in metres, yaws in rad (ENU, from east).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from coop_fc import typed_config
from coop_fc.adapters import mavlink_signing
from coop_fc.core import controller_settings
from coop_fc.core.checks import is_whole_multiple, require_non_negative, require_positive
from coop_fc.core.load_share import LoadShareError, load_shares
from coop_fc.core.objective_catalogue import ObjectiveSpec
from coop_fc.typed_config import ConfigError, KeyedValueError
from sitl.autopilot import ardu_params, px4_params
from sitl.autopilot.attitude_control import AttitudeGains
from sitl.physics.spec import (
    CableSpec,
    GroundSpec,
    LoadSpec,
    VehicleSpec,
    WindSpec,
    WorldSpec,
)

SCHEMA_VERSION = 1
CONFIGS_DIR = typed_config.PROJECT_DIR / "configs"
SCENARIOS_DIR = CONFIGS_DIR / "scenarios"
VEHICLE_TYPES_DIR = CONFIGS_DIR / "vehicle_types"

Vec3T = tuple[float, float, float]


@dataclass(frozen=True)
class SimSection:
    step_s: float = 0.001
    control_rate_hz: float = 100.0
    mocap_rate_hz: float = 120.0
    # Mocap the controllers see: truth sampled at mocap_rate_hz, delayed and with white noise.
    mocap_latency_s: float = 0.0
    mocap_noise_m: float = 0.0
    inner_loop: AttitudeGains = field(default_factory=AttitudeGains)

    def validate(self) -> None:
        if not 0.0 < self.step_s <= 0.002:
            raise KeyedValueError("step_s", f"must be in (0, 0.002], got {self.step_s}")
        for name in ("control_rate_hz", "mocap_rate_hz"):
            rate = getattr(self, name)
            if not 1.0 <= rate <= 1.0 / self.step_s:
                raise KeyedValueError(name, f"must be in [1, 1/step_s], got {rate}")
        if self.inner_loop.rate_hz > 1.0 / self.step_s:
            raise KeyedValueError("inner_loop.rate_hz",
                                  "must not exceed the physics rate 1/step_s")
        # The lockstep runs control and the inner loop every k-th physics step.
        for name, rate in (("control_rate_hz", self.control_rate_hz),
                           ("inner_loop.rate_hz", self.inner_loop.rate_hz)):
            if not is_whole_multiple(1.0 / rate, self.step_s):
                steps = 1.0 / (rate * self.step_s)
                raise KeyedValueError(
                    name,
                    f"{rate} Hz is not a whole number of physics steps "
                    f"(1/(rate step_s) = {steps:.4g} with step_s = {self.step_s} s)"
                )
        require_non_negative(self, "mocap_latency_s", "mocap_noise_m")


@dataclass(frozen=True)
class VehicleEntry:
    name: str
    type: str
    start_xy_m: tuple[float, float]
    yaw_rad: float = 0.0
    # This agent's reference = the mission reference + offset (its own altitude, spacing ...).
    reference_offset_m: Vec3T = (0.0, 0.0, 0.0)
    # The autopilot's belief of its motors' thrust curve (PX4 THR_MDL_FAC); None = the truth.
    autopilot_thr_mdl_fac: float | None = None
    # The companion's thrust model (ThrustModel.quadratic_factor); None = calibrated to match.
    companion_quadratic_factor: float | None = None
    # Which autopilot the real-time SITL emulates for this vehicle, and parameters its
    # parameter file sets (names of that autopilot's table, e.g. ATC_ANGLE_BOOST = 0).
    autopilot: Literal["px4", "ardupilot"] = "px4"
    autopilot_params: dict[str, float] = field(default_factory=dict)
    # The emulated autopilot's battery (`sitl.autopilot.battery`): its charge at start (%) and
    # how fast it drains while armed (% per minute; 0: it does not).
    battery_start_pct: float = 90.0
    battery_drain_pct_per_min: float = 0.0
    # A fault of the emulated autopilot's fused estimate: off the mocap pose it is sent, as an EKF
    # fusing another vehicle's pose (its position shifted by this, ENU m) or aligned to its
    # compass (its heading turned by this, rad, counter-clockwise seen from above). It flies on
    # that estimate; the companion's pre-flight check refuses it.
    autopilot_estimate_offset_m: Vec3T = (0.0, 0.0, 0.0)
    autopilot_heading_offset_rad: float = 0.0
    # The emulated autopilot's MAVLink 2 signing key, a file of 64 hex digits as the companion's
    # link.signing_key_file: with it the autopilot signs all it sends and, as PX4's
    # MAV_SIGN_CFG (autopilot_params; ArduPilot: always) says, drops unsigned frames.
    autopilot_signing_key_file: str | None = None

    def validate(self) -> None:
        q = self.companion_quadratic_factor
        if q is not None and not 0.0 <= q <= 1.0:  # the range of ThrustModel.quadratic_factor
            raise KeyedValueError("companion_quadratic_factor", f"must be in [0, 1], got {q}")
        for key in ("battery_start_pct", "battery_drain_pct_per_min"):
            if not 0.0 <= getattr(self, key) <= 100.0:
                raise KeyedValueError(key, f"must be in 0..100, got {getattr(self, key)}")
        if not all(math.isfinite(v) for v in self.autopilot_estimate_offset_m):
            raise KeyedValueError("autopilot_estimate_offset_m",
                                  f"must be finite, got {self.autopilot_estimate_offset_m}")
        if not math.isfinite(self.autopilot_heading_offset_rad):
            raise KeyedValueError("autopilot_heading_offset_rad",
                                  f"must be finite, got {self.autopilot_heading_offset_rad}")


@dataclass(frozen=True)
class LoadEntry:
    spec: LoadSpec = field(default_factory=LoadSpec)
    start_xy_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class ControllerSection:
    """The companion's force law, objective and limits (one team-wide setting)."""

    objective: ObjectiveSpec
    damping_n_s_per_m: float = 3.0
    damping_limit_n: float | None = 6.0
    max_tilt_rad: float = 0.5
    min_thrust_fraction: float = 0.05
    max_thrust_fraction: float = 0.9
    # The operator reference moves at most this fast (the core's reference rate limiter).
    reference_speed_m_s: float = 0.4

    def validate(self) -> None:
        controller_settings.check(self)
        if not self.reference_speed_m_s > 0.0:
            raise KeyedValueError("reference_speed_m_s",
                                  f"must be > 0, got {self.reference_speed_m_s}")


@dataclass(frozen=True)
class Waypoint:
    """A mission reference (the leader's, ENU m) held for `hold_s` after it is reached."""

    position_enu_m: Vec3T
    hold_s: float = 3.0

    def validate(self) -> None:
        require_non_negative(self, "hold_s")
        if not self.position_enu_m[2] > 0.0:
            raise KeyedValueError("position_enu_m[2]", f"the height must be > 0 (above the "
                                  f"floor), got {self.position_enu_m[2]}")


@dataclass(frozen=True)
class Fault:
    """A fault injected during the mission, relative to the start of the transport phase.

    `leader_pose_lost`: the followers' mocap loses the leader's body for `duration_s`.
    `all_failsafe`: every agent switches to the fail-safe objective ψ = 0 from `start_s` on.
    `leader_reference_held`: the leader's reference stays where it is from `start_s` on, through
    the landing too: a leader that does not descend (taken by its pilot, or hovering on its
    autopilot after its companion was lost).
    `leader_lands_fast`: a landing that begins from `start_s` on brings the leader's reference
    down at `speed_m_s`, not at the mission's `land_speed_m_s`: a leader landed by its autopilot
    (PX4's offboard-loss fail-safe lands at MPC_LAND_SPEED).
    """

    kind: str
    start_s: float
    duration_s: float = 0.0
    speed_m_s: float = 0.0  # `leader_lands_fast` only

    def validate(self) -> None:
        kinds = ("leader_pose_lost", "all_failsafe", "leader_reference_held", "leader_lands_fast")
        if self.kind not in kinds:
            raise KeyedValueError("kind", f"unknown fault kind {self.kind!r}")
        require_non_negative(self, "start_s", "duration_s", "speed_m_s")
        if self.kind == "leader_lands_fast":
            require_positive(self, "speed_m_s")


@dataclass(frozen=True)
class MissionSection:
    takeoff_altitude_m: float
    waypoints: tuple[Waypoint, ...]
    climb_speed_m_s: float = 0.3
    land_speed_m_s: float = 0.25
    # A formation follower follows a leader descending faster down to this speed, no faster
    # (the companion's `mission.land_follow_max_speed_mps`, PX4's MPC_LAND_SPEED default).
    land_follow_max_speed_m_s: float = 0.7
    # Hold after take-off before the transport starts (the load settles).
    hover_s: float = 4.0
    land: bool = True
    faults: tuple[Fault, ...] = ()

    def validate(self) -> None:
        require_positive(self, "takeoff_altitude_m", "climb_speed_m_s", "land_speed_m_s")
        if not self.land_follow_max_speed_m_s > self.land_speed_m_s:
            raise KeyedValueError(
                "land_follow_max_speed_m_s",
                f"must exceed land_speed_m_s ({self.land_speed_m_s:g} m/s), got "
                f"{self.land_follow_max_speed_m_s:g}: a follower lands no slower than its own "
                "ramp"
            )
        if not self.waypoints:
            raise KeyedValueError("waypoints", "at least one waypoint is needed")
        require_non_negative(self, "hover_s")


@dataclass(frozen=True)
class SuccessSection:
    """Pass/fail criteria; `load_target_xy_m` is where the load must come to rest."""

    load_target_xy_m: tuple[float, float]
    load_position_tol_m: float = 0.10
    # Pairs (leader, follower) whose |Δy| must be `spacing_m` ± `spacing_tol_m` at the end.
    spacing_pairs: tuple[tuple[str, str], ...] = ()
    spacing_m: float = 1.0
    spacing_tol_m: float = 0.05
    # A `formation`'s followers: each this close to its place (the leader plus its offset) at the
    # end.
    offset_tol_m: float = 0.05
    safety_distance_m: float = 0.6
    max_slack_time_s: float = 0.0
    max_tilt_rad: float = 0.6
    max_tension_n: float = 30.0
    # Also required: the load at rest (speed below this) when judged.
    rest_speed_m_s: float = 0.05

    def validate(self) -> None:
        require_positive(self, "load_position_tol_m", "spacing_m", "spacing_tol_m",
                         "offset_tol_m", "max_tilt_rad", "max_tension_n", "rest_speed_m_s")
        require_non_negative(self, "safety_distance_m", "max_slack_time_s")


@dataclass(frozen=True)
class Scenario:
    schema_version: int
    name: str
    description: str
    vehicles: tuple[VehicleEntry, ...]
    load: LoadEntry
    cables: tuple[CableSpec, ...]
    controller: ControllerSection
    mission: MissionSection
    success: SuccessSection
    seed: int = 0
    sim: SimSection = field(default_factory=SimSection)
    ground: GroundSpec = field(default_factory=GroundSpec)
    wind: WindSpec = field(default_factory=WindSpec)

    def validate(self) -> None:
        """Checks across sections, each refusal naming the key to change."""
        bad = KeyedValueError
        if self.schema_version != SCHEMA_VERSION:
            raise bad("schema_version", f"{self.schema_version} is not supported (this is "
                      f"{SCHEMA_VERSION})")
        if self.seed < 0:
            raise bad("seed", f"must be >= 0, got {self.seed}")
        names = [v.name for v in self.vehicles]
        i = _first_repeat(names)
        if i is not None:
            raise bad(f"vehicles[{i}].name", f"vehicle names must be unique, got {names}")
        if self.controller.objective.leader not in names:
            raise bad("controller.objective.leader", f"{self.controller.objective.leader!r} is "
                      f"not a vehicle (vehicles: {', '.join(names)})")
        objective = self.controller.objective
        if objective.kind == "formation":
            # Each vehicle flies its own place in the formation: without one it has no terms
            # (the run would stop on it); an offset for a body that is no vehicle is not flown.
            members = {objective.leader, *objective.offsets_enu_m}
            faults = [f"{n!r} has none" for n in names if n not in members]
            faults += [f"{n!r} is not a vehicle" for n in sorted(members - set(names))]
            if faults:
                raise bad("controller.objective.offsets_enu_m", (
                    f"must give every vehicle but the leader an offset, and name only vehicles: "
                    f"{', '.join(faults)} (vehicles: {', '.join(names)})"))
        longest = max((c.length_m for c in self.cables), default=0.0)
        if self.mission.takeoff_altitude_m < longest + 0.2:
            raise bad("mission.takeoff_altitude_m", f"{self.mission.takeoff_altitude_m} m cannot "
                      f"lift the load off the floor on {longest} m cables (needs > cable + 0.2 m)")
        for j, (a, b) in enumerate(self.success.spacing_pairs):
            if a not in names or b not in names:
                raise bad(f"success.spacing_pairs[{j}]", f"names an unknown vehicle in ({a}, {b}) "
                          f"(vehicles: {', '.join(names)})")
        starts = [v.start_xy_m for v in self.vehicles]
        i = _first_repeat(starts)
        if i is not None:
            raise bad(f"vehicles[{i}].start_xy_m", f"vehicles must start at distinct "
                      f"start_xy_m, got {starts}")
        carried = [c.vehicle for c in self.cables]
        i = _first_repeat(carried)
        if i is not None:
            raise bad(f"cables[{i}].vehicle", f"each vehicle carries at most one cable, got "
                      f"cables on vehicles {carried}")


def _first_repeat(values: Sequence[object]) -> int | None:
    """The index of the first value equal to an earlier one (None: all distinct)."""
    seen: list[object] = []
    for i, v in enumerate(values):
        if v in seen:
            return i
        seen.append(v)
    return None


@dataclass(frozen=True)
class LoadedScenario:
    """A scenario with its vehicle types resolved and the physics spec built."""

    scenario: Scenario
    source: str
    vehicle_specs: tuple[VehicleSpec, ...]
    world: WorldSpec


def scenario_path(name_or_path: str) -> Path:
    """`thesis-experiment` → configs/scenarios/thesis-experiment.toml; a path is used as is."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    candidate = SCENARIOS_DIR / f"{name_or_path}.toml"
    if not candidate.exists():
        known = ", ".join(available())
        raise ConfigError(name_or_path, "", f"no such scenario (known: {known})")
    return candidate


def available() -> list[str]:
    return _names_in(SCENARIOS_DIR)


def _names_in(folder: Path) -> list[str]:
    """The names of the TOML files in `folder`, as a scenario names them."""
    return sorted(p.stem for p in folder.glob("*.toml"))


def load_scenario(name_or_path: str, overrides: tuple[str, ...] = ()) -> LoadedScenario:
    """The scenario `name_or_path` names (`scenario_path`); its errors name a shipped one from
    the project's folder (configs/scenarios/<name>.toml), a path as given."""
    path = scenario_path(name_or_path)
    name = str(path) if path == Path(name_or_path) else typed_config.shipped_name(path)
    scenario = typed_config.load_file(Scenario, path, overrides, name=name)
    source = typed_config.source_of(name, overrides)  # as the checks after the load name it
    types: dict[str, VehicleSpec] = {}
    for k, v in enumerate(scenario.vehicles):
        if v.type not in types:
            type_path = VEHICLE_TYPES_DIR / f"{v.type}.toml"
            if not type_path.exists():
                known = ", ".join(_names_in(VEHICLE_TYPES_DIR))
                raise ConfigError(source, f"vehicles[{k}].type",
                                  f"no vehicle type {v.type!r} in configs/vehicle_types/ "
                                  f"(known: {known})")
            types[v.type] = typed_config.load_file(
                VehicleSpec, type_path, name=typed_config.shipped_name(type_path))
    specs = tuple(types[v.type] for v in scenario.vehicles)
    for k, (v, s) in enumerate(zip(scenario.vehicles, specs, strict=True)):
        try:
            autopilot_param_table(v)
        except px4_params.ParamError as e:
            raise ConfigError(source, f"vehicles[{k}].autopilot_params", str(e)) from None
        if v.autopilot_signing_key_file is not None:
            try:
                mavlink_signing.read_key_file(v.autopilot_signing_key_file)
            except ValueError as e:
                raise ConfigError(
                    source, f"vehicles[{k}].autopilot_signing_key_file", str(e)
                ) from None
        try:
            companion_quadratic_factor(v, s)
        except ValueError as e:
            raise ConfigError(source, f"vehicles[{k}].autopilot_thr_mdl_fac", str(e)) from None
    world = build_world_spec(scenario, specs, source)
    try:
        load_shares([world.load.anchors[c.anchor] for c in world.cables], world.load.mass_kg)
    except LoadShareError as e:
        raise ConfigError(source, "cables", str(e)) from None
    return LoadedScenario(scenario, name, specs, world)


def companion_quadratic_factor(entry: VehicleEntry, spec: VehicleSpec) -> float:
    """The companion's thrust model (`ThrustModel.quadratic_factor`): the scenario's, else the one
    that matches motors + autopilot: linear when the autopilot knows the motors' curve, the
    motors' own curve when it assumes linear motors; ValueError for any other belief."""
    if entry.companion_quadratic_factor is not None:
        return entry.companion_quadratic_factor
    truth = spec.thrust_curve_factor
    belief = entry.autopilot_thr_mdl_fac if entry.autopilot_thr_mdl_fac is not None else truth
    if belief == truth:
        return 0.0
    if belief == 0.0:
        return truth
    raise ValueError(
        f"no calibrated companion model for motors with THR_MDL_FAC {truth} flown with "
        f"{belief}; set companion_quadratic_factor explicitly"
    )


def autopilot_param_table(
    entry: VehicleEntry, defaults: dict[str, float] | None = None
) -> px4_params.ParamTable:
    """The vehicle's autopilot parameters: `defaults` (set by the SITL per vehicle), then the
    scenario's `autopilot_params`, in the table of the autopilot it names."""
    values = {**(defaults or {}), **entry.autopilot_params}
    if entry.autopilot == "ardupilot":
        return px4_params.ParamTable(values, ardu_params.SPECS, bytewise=False)
    return px4_params.ParamTable(values)


def build_world_spec(
    scenario: Scenario, specs: tuple[VehicleSpec, ...], source: str
) -> WorldSpec:
    """Everything resting on the floor: feet on the ground, the load lying under its cables."""
    h = scenario.ground.height_m if scenario.ground.enabled else 0.0
    load = scenario.load
    starts = tuple((v.start_xy_m[0], v.start_xy_m[1], h + s.leg_height_m)
                   for v, s in zip(scenario.vehicles, specs, strict=True))
    try:
        world = WorldSpec(
            vehicles=specs,
            start_enu_m=starts,
            start_yaw_rad=tuple(v.yaw_rad for v in scenario.vehicles),
            load=load.spec,
            load_start_enu_m=(load.start_xy_m[0], load.start_xy_m[1],
                              h - min(p[2] for p in load.spec.contact_points)),
            load_start_yaw_rad=load.yaw_rad,
            cables=scenario.cables,
            ground=scenario.ground,
            wind=scenario.wind,
            seed=scenario.seed,
        )
        world.validate()
    except KeyedValueError as e:
        raise ConfigError(source, e.key, e.reason) from None
    return world
