"""Configuration of one companion process (`coop-fc companion --config FILE.toml`).

Loaded with `coop_fc.typed_config`: unknown or missing keys and bad values stop the process at
start with the file, the dotted key and the reason. Sections: [vehicle] identity and airframe,
[link] MAVLink, [mocap] NatNet or libmotioncapture, [control] force law and objective,
[mission] take-off and landing, [supervisor] timeouts and bands, [checks] autopilot fail-safe
profile, [team] who flies with us, [bus] Zenoh, [commands] limits on leader commands, [log] the
flight log.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path
from typing import Literal, get_args

from coop_fc import typed_config
from coop_fc.adapters import mavlink_signing
from coop_fc.adapters.autopilot import SafetyProfile
from coop_fc.adapters.motioncapture_source import MotioncaptureType
from coop_fc.addresses import check_ipv4, check_multicast, check_port
from coop_fc.app.supervisor import SupervisorParams
from coop_fc.bus.command_check import CommandLimits, Geofence
from coop_fc.bus.keys import check_chunk
from coop_fc.bus.schema import SETTINGS_DIGEST_CHARS
from coop_fc.bus.session import BusSettings, check_files
from coop_fc.core import controller_settings
from coop_fc.core.checks import require_non_negative, require_positive, require_positive_at_most
from coop_fc.core.force_law import STANDARD_GRAVITY_M_S2
from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from coop_fc.core.thrust_model import ThrustModel
from coop_fc.typed_config import ConfigError, KeyedValueError

SCHEMA_VERSION = 1
# Longest wait a setting may ask for (connect, command and identity timeouts): ten minutes is a
# typo already.
MAX_WAIT_S = 600.0
MAX_COMMAND_RETRIES = 20
Vec3T = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class VehicleSection:
    id: str  # agent id: the mocap body name, the Zenoh agent id and the objective's name
    sysid: int  # MAVLink system id of the autopilot (the companion uses it too)
    mass_kg: float
    thrust_model: ThrustModel
    load_share_kg: float  # w_i, this agent's share of the load's weight
    yaw_rad: float = 0.0  # commanded heading, ENU (from east, counter-clockwise)

    def validate(self) -> None:
        # The id names the vehicle's Zenoh keys and its flight log's file.
        check_chunk("id", self.id)
        if not 1 <= self.sysid <= 250:
            raise KeyedValueError("sysid", f"must be in 1..250, got {self.sysid}")
        require_positive(self, "mass_kg")
        require_non_negative(self, "load_share_kg")


@dataclasses.dataclass(frozen=True)
class LinkSection:
    url: str  # udpin:HOST:PORT (PX4 SITL sends to 14540+i) or udpout:HOST:PORT
    backend: Literal["pymavlink", "mavsdk"] = "pymavlink"
    autopilot: Literal["px4", "ardupilot"] = "px4"
    # The message the mocap pose is forwarded in; None: the autopilot's (PX4
    # VISION_POSITION_ESTIMATE, ArduPilot ODOMETRY in LOCAL_FRD / BODY_FRD, the only frames it
    # accepts). ODOMETRY is for PX4 with the pymavlink backend only.
    mocap_message: Literal["vision_position_estimate", "odometry"] | None = None
    mocap_forward_rate_hz: float = 50.0
    connect_timeout_s: float = 10.0
    command_timeout_s: float = 0.5
    command_retries: int = 3
    identity_window_s: float = 1.5
    timesync_rate_hz: float = 2.0  # MAVLink TIMESYNC requests (pymavlink backend); 0 = off
    # The board this companion belongs to: AUTOPILOT_VERSION's uid as the companion prints it
    # at connect ("0x…"); another board on the link is refused. None: not checked.
    autopilot_uid: str | None = None
    # MAVLink 2 signing (pymavlink backend): a file holding the autopilot's 32-byte key as 64
    # hex digits (`coop_fc.adapters.mavlink_signing`). None: frames go unsigned.
    signing_key_file: str | None = None

    @property
    def forwarded_mocap_message(self) -> str:
        """`mocap_message`, or the autopilot's when it is not set."""
        if self.mocap_message is not None:
            return self.mocap_message
        return "odometry" if self.autopilot == "ardupilot" else "vision_position_estimate"

    @property
    def expected_uid(self) -> int | None:
        return None if self.autopilot_uid is None else int(self.autopilot_uid, 16)

    def validate(self) -> None:
        from coop_fc.adapters.mavlink_link import UdpUrl

        UdpUrl.parse(self.url)
        require_positive_at_most(
            self, MAX_WAIT_S, "connect_timeout_s", "command_timeout_s", "identity_window_s"
        )
        if not 0 <= self.command_retries <= MAX_COMMAND_RETRIES:
            raise KeyedValueError(
                "command_retries",
                f"must be in 0..{MAX_COMMAND_RETRIES}, got {self.command_retries}",
            )
        if self.autopilot_uid is not None:
            try:
                uid = self.expected_uid or 0
            except ValueError:
                uid = 0
            if not (self.autopilot_uid.lower().startswith("0x") and 0 < uid < 1 << 64):
                raise KeyedValueError(
                    "autopilot_uid",
                    f"must be the board's uid in hex as the companion prints it "
                    f"(0x followed by up to 16 hex digits, not 0), got {self.autopilot_uid!r}"
                )
        if self.backend == "mavsdk" and self.autopilot != "px4":
            raise KeyedValueError(
                "backend",
                "'mavsdk' flies PX4 only (its offboard plugin stops after 3 s in "
                "ArduCopter's GUIDED_NOGPS): use backend = 'pymavlink' for autopilot = "
                f"{self.autopilot!r}"
            )
        if self.autopilot == "ardupilot" and self.mocap_message == "vision_position_estimate":
            raise KeyedValueError(
                "mocap_message",
                "ArduPilot is sent the mocap as ODOMETRY (LOCAL_FRD / BODY_FRD, the only frames "
                "it accepts, with the velocity), not VISION_POSITION_ESTIMATE: set 'odometry' "
                "or leave it out",
            )
        if self.backend == "mavsdk" and self.mocap_message == "odometry":
            raise KeyedValueError(
                "mocap_message",
                "the MAVSDK backend forwards the mocap as VISION_POSITION_ESTIMATE only: set "
                "'vision_position_estimate' or leave it out, or use backend = 'pymavlink'",
            )
        if self.backend == "mavsdk" and self.signing_key_file is not None:
            raise KeyedValueError(
                "signing_key_file",
                "the MAVSDK backend cannot sign its frames (mavsdk 4.1's Python API has no "
                "MAVLink 2 signing): use backend = 'pymavlink' to sign, or leave "
                "signing_key_file out",
            )
        if not 1.0 <= self.mocap_forward_rate_hz <= 250.0:
            raise KeyedValueError(
                "mocap_forward_rate_hz", f"must be in 1..250, got {self.mocap_forward_rate_hz}"
            )
        if self.timesync_rate_hz != 0.0 and not 0.1 <= self.timesync_rate_hz <= 50.0:
            raise KeyedValueError(
                "timesync_rate_hz", f"must be 0 (off) or in 0.1..50, got {self.timesync_rate_hz}"
            )


@dataclasses.dataclass(frozen=True)
class MocapSection:
    neighbours: tuple[str, ...] = ()  # bodies besides our own that the objective needs
    # The load's rigid body, if the mocap tracks it: once it rests back at its take-off height
    # during the landing, the load share leaves the gravity term (coop_fc.core.landing).
    load_body: str | None = None
    server_ip: str = "127.0.0.1"
    local_ip: str = "127.0.0.1"
    command_port: int = 1510
    data_port: int = 1511
    multicast: bool = False
    multicast_address: str = "239.255.42.99"
    up_axis: Literal["y", "z"] = "z"
    connect_timeout_s: float = 5.0
    # Where the poses come from: "natnet", this package's NatNet client (the keys above, from
    # server_ip to multicast_address); "motioncapture", libmotioncapture (the optional
    # `motioncapture` package) for Vicon, Qualisys, VRPN or OptiTrack: the three keys below.
    source: Literal["natnet", "motioncapture"] = "natnet"
    motioncapture_type: MotioncaptureType | None = None
    motioncapture_host: str | None = None  # the server's host name or address
    motioncapture_port: int | None = None  # None: the system's (`DEFAULT_PORTS`)

    @property
    def server(self) -> str:
        """The mocap server, as the companion names it when it connects."""
        if self.source == "natnet":
            return self.server_ip
        return f"{self.motioncapture_host} ({self.motioncapture_type}, through libmotioncapture)"

    def validate(self) -> None:
        self._check_source_keys()
        check_ipv4("server_ip", self.server_ip)
        check_ipv4("local_ip", self.local_ip)
        check_multicast("multicast_address", self.multicast_address)
        for key in ("command_port", "data_port"):
            check_port(key, getattr(self, key))
        if self.command_port == self.data_port:
            raise KeyedValueError(
                "data_port", f"must differ from command_port, both are {self.data_port}"
            )
        if len(set(self.neighbours)) != len(self.neighbours):
            raise KeyedValueError("neighbours", f"lists a body twice: {list(self.neighbours)}")
        require_positive_at_most(self, MAX_WAIT_S, "connect_timeout_s")

    def _check_source_keys(self) -> None:
        """A key of the source not chosen is a mistake (a NatNet key set other than its default
        with source = "motioncapture", a motioncapture one with "natnet"): refused, naming it."""
        if self.source == "natnet":
            for key in _MOTIONCAPTURE_KEYS:
                if getattr(self, key) is not None:
                    raise KeyedValueError(
                        key, "a libmotioncapture setting, but source = 'natnet': set source "
                        "= 'motioncapture' to read the mocap through libmotioncapture, or leave "
                        "it out"
                    )
            return
        defaults = MocapSection()
        for key in _NATNET_KEYS:
            if getattr(self, key) != getattr(defaults, key):
                raise KeyedValueError(
                    key, "a NatNet setting, but source = 'motioncapture' (which reads "
                    "motioncapture_host and motioncapture_port): leave it out"
                )
        if self.motioncapture_type is None:
            raise KeyedValueError(
                "motioncapture_type", "missing: source = 'motioncapture' needs the system's type, "
                f"one of {', '.join(map(repr, get_args(MotioncaptureType)))}"
            )
        if not self.motioncapture_host:
            raise KeyedValueError(
                "motioncapture_host", "missing: source = 'motioncapture' needs the mocap "
                "server's host name or address"
            )
        if self.motioncapture_port is not None:
            check_port("motioncapture_port", self.motioncapture_port)
        if self.motioncapture_type != "optitrack" and self.local_ip != defaults.local_ip:
            raise KeyedValueError(
                "local_ip", "libmotioncapture reads it for OptiTrack only (the interface that "
                f"joins the multicast group), not {self.motioncapture_type!r}: leave it out"
            )
        if self.motioncapture_type == "vicon" and self.up_axis != "z":
            raise KeyedValueError(
                "up_axis", "libmotioncapture streams Vicon Z-up (it sets the DataStream's axes "
                "forward, left, up): set 'z' or leave it out"
            )


# The keys only one source reads (`MocapSection._check_source_keys`).
_NATNET_KEYS = ("server_ip", "command_port", "data_port", "multicast", "multicast_address")
_MOTIONCAPTURE_KEYS = ("motioncapture_type", "motioncapture_host", "motioncapture_port")


@dataclasses.dataclass(frozen=True)
class ControlSection:
    objective: ObjectiveSpec
    rate_hz: float = 100.0
    # periodic: tick at rate_hz. mocap: tick as each mocap frame arrives (lowest latency: the
    # loop's thread reads the frames itself), with rate_hz as the watchdog rate when frames stop.
    trigger: Literal["periodic", "mocap"] = "periodic"
    damping_n_s_per_m: float = 3.0
    damping_limit_n: float | None = 6.0
    max_tilt_rad: float = 0.5
    min_thrust_fraction: float = 0.05
    max_thrust_fraction: float = 0.9
    reference_speed_mps: float = 0.4  # how fast the reference may move (rate limiter)
    # Periodic loop: sleep to this long before each deadline, then poll the clock (the kernel
    # wakes a sleeper up to ~1 ms late on a loaded machine). 0 = plain sleep.
    spin_s: float = 0.0003
    # Poll the sockets and the clock the whole period instead of sleeping, the loop's thread
    # reading the mocap and the autopilot link itself (no receive threads): the tightest period
    # (what 500 Hz within 0.2 ms needs) and the lowest latency, for a whole core; for a vehicle
    # computer that reserves a core for the companion (isolcpus, taskset).
    spin_whole_period: bool = False

    def validate(self) -> None:
        if not 20.0 <= self.rate_hz <= 1000.0:
            raise KeyedValueError("rate_hz", f"must be in 20..1000, got {self.rate_hz}")
        if not 0.0 <= self.spin_s <= 0.25 / self.rate_hz:
            raise KeyedValueError(
                "spin_s",
                f"must be in 0..a quarter of the period at rate_hz = {self.rate_hz:g} "
                f"({0.25 / self.rate_hz:g} s), got {self.spin_s}"
            )
        controller_settings.check(self)
        # The core allows none (the thesis' undamped examples); in flight the fail-safe law is
        # the damping alone.
        require_positive(self, "damping_n_s_per_m", "reference_speed_mps")


@dataclasses.dataclass(frozen=True)
class MissionSection:
    """Take-off and landing; the leader's horizontal reference comes from leader commands."""

    # This agent's altitude reference after take-off (ENU z, m); the command gates take it as
    # every agent's, so the team's companions configure the same (`team_settings`).
    takeoff_altitude_m: float
    climb_speed_mps: float = 0.3
    land_speed_mps: float = 0.3  # common descent rate of the team (match MPC_LAND_SPEED)
    # A formation follower's landing follows a leader that descends faster than land_speed_mps
    # down to this speed, no faster: PX4's own landing's MPC_LAND_SPEED default (0.7 m/s; above
    # ArduCopter's LAND_SPEED, 0.5 m/s), at which an autopilot lands a leader it took back.
    land_follow_max_speed_mps: float = 0.7
    blind_descent_speed_mps: float = 0.3  # descent without own mocap (damping about it)
    takeoff_tolerance_m: float = 0.15

    def validate(self) -> None:
        require_positive(
            self,
            "takeoff_altitude_m",
            "climb_speed_mps",
            "land_speed_mps",
            "land_follow_max_speed_mps",
            "blind_descent_speed_mps",
            "takeoff_tolerance_m",
        )
        if not self.land_follow_max_speed_mps > self.land_speed_mps:
            raise KeyedValueError(
                "land_follow_max_speed_mps",
                f"must exceed land_speed_mps ({self.land_speed_mps:g} m/s), got "
                f"{self.land_follow_max_speed_mps:g}: a follower lands no slower than its own "
                "ramp"
            )


@dataclasses.dataclass(frozen=True)
class TeamSection:
    teammates: tuple[str, ...] = ()  # agent ids of the other companions carrying the load
    state_rate_hz: float = 20.0

    def validate(self) -> None:
        require_positive(self, "state_rate_hz")
        for i, name in enumerate(self.teammates):
            check_chunk(f"teammates[{i}]", name)
        if len(set(self.teammates)) != len(self.teammates):
            raise KeyedValueError("teammates", f"lists an agent twice: {list(self.teammates)}")


@dataclasses.dataclass(frozen=True)
class LogSection:
    folder: str = "runs/flight-logs"
    enabled: bool = True
    flush_interval_s: float = 0.5
    raw_mavlink: bool = True

    def validate(self) -> None:
        require_positive(self, "flush_interval_s")


@dataclasses.dataclass(frozen=True)
class CompanionConfig:
    schema_version: int
    vehicle: VehicleSection
    link: LinkSection
    control: ControlSection
    mission: MissionSection
    mocap: MocapSection = dataclasses.field(default_factory=MocapSection)
    supervisor: SupervisorParams = dataclasses.field(default_factory=SupervisorParams)
    checks: SafetyProfile = dataclasses.field(default_factory=SafetyProfile)
    team: TeamSection = dataclasses.field(default_factory=TeamSection)
    bus: BusSettings = dataclasses.field(default_factory=BusSettings)
    commands: CommandLimits = dataclasses.field(
        default_factory=lambda: CommandLimits(Geofence((-5.0, -5.0, 0.0), (5.0, 5.0, 3.0)))
    )
    log: LogSection = dataclasses.field(default_factory=LogSection)

    def validate(self) -> None:
        """The checks across sections; each names the key to change."""
        if self.schema_version != SCHEMA_VERSION:
            raise KeyedValueError(
                "schema_version", f"must be {SCHEMA_VERSION}, got {self.schema_version}"
            )
        v, c = self.vehicle, self.control
        hover_n = (v.mass_kg + v.load_share_kg) * STANDARD_GRAVITY_M_S2
        top_n = c.max_thrust_fraction * v.thrust_model.max_thrust_n
        if hover_n >= top_n:
            raise KeyedValueError(
                "vehicle.mass_kg",
                f"the vehicle cannot hover with its load share: (mass_kg + load_share_kg) g = "
                f"{hover_n:.1f} N, but control.max_thrust_fraction x thrust_model.max_thrust_n "
                f"= {top_n:.1f} N",
            )
        s = self.supervisor
        frame_s = 1.0 / s.mocap_rate_band_hz[0]  # the longest gap between frames of a stream
        for key, value in (("own_mocap_stale_s", s.own_mocap_stale_s),
                           ("neighbour_stale_s", s.neighbour_stale_s)):
            if value <= frame_s:
                raise KeyedValueError(
                    f"supervisor.{key}",
                    f"{value:g} s must exceed the frame period of the slowest mocap stream "
                    f"mocap_rate_band_hz accepts ({frame_s:g} s): a stream in the band would "
                    "read as stale between its frames",
                )
        if s.max_mocap_latency_s >= s.own_mocap_stale_s:
            raise KeyedValueError(
                "supervisor.max_mocap_latency_s",
                f"{s.max_mocap_latency_s:g} s must be below own_mocap_stale_s "
                f"({s.own_mocap_stale_s:g} s): a pose taken that long before it arrives is "
                "already older than own_mocap_stale_s allows",
            )
        _require_two_periods("supervisor.teammate_state_timeout_s", s.teammate_state_timeout_s,
                             "team.state_rate_hz", self.team.state_rate_hz,
                             "one late state would lose the teammate")
        bound_key, bound_s = (
            ("checks.offboard_loss_timeout_max_s", self.checks.offboard_loss_timeout_max_s)
            if self.link.autopilot == "px4"
            else ("checks.guided_timeout_max_s", self.checks.guided_timeout_max_s)
        )
        if s.max_loop_gap_s > bound_s:
            raise KeyedValueError(
                "supervisor.max_loop_gap_s",
                f"{s.max_loop_gap_s:g} s must be at most {bound_key} ({bound_s:g} s), the "
                "longest the autopilot goes without setpoints before its fail-safe takes the "
                "vehicle: a longer pause of the loop would pass unseen",
            )
        _require_two_periods("supervisor.max_loop_gap_s", s.max_loop_gap_s, "control.rate_hz",
                             self.control.rate_hz, "one late tick would hand the vehicle back")
        if s.teammate_state_timeout_s < s.max_loop_gap_s:
            raise KeyedValueError(
                "supervisor.teammate_state_timeout_s",
                f"{s.teammate_state_timeout_s:g} s must be at least max_loop_gap_s "
                f"({s.max_loop_gap_s:g} s): a pause of our own loop between the two would read "
                "every teammate as silent, and land the team on them",
            )
        if s.team_ready_timeout_s <= s.stream_before_engage_s:
            raise KeyedValueError(
                "supervisor.team_ready_timeout_s",
                f"{s.team_ready_timeout_s:g} s must exceed stream_before_engage_s "
                f"({s.stream_before_engage_s:g} s), when the wait for the team begins",
            )
        fence = self.commands.geofence
        if not fence.min_enu_m[2] <= self.mission.takeoff_altitude_m <= fence.max_enu_m[2]:
            raise KeyedValueError(
                "mission.takeoff_altitude_m",
                f"{self.mission.takeoff_altitude_m:g} m must be inside the geofence's heights "
                f"({fence.min_enu_m[2]:g}..{fence.max_enu_m[2]:g} m, [commands.geofence]): "
                "above it every take-off ends in a geofence landing",
            )
        if self.vehicle.id in self.team.teammates:
            raise KeyedValueError(
                "team.teammates", f"must not list this vehicle ({self.vehicle.id})"
            )
        if self.vehicle.id in self.mocap.neighbours:
            raise KeyedValueError("mocap.neighbours", "must not list this vehicle's own body")
        load = self.mocap.load_body
        if load is not None and (load == self.vehicle.id or load in self.mocap.neighbours):
            raise KeyedValueError(
                "mocap.load_body",
                f"{load!r} must be a body of its own, not this vehicle's or a neighbour's",
            )
        objective = self.control.objective
        follower = (
            objective.kind in ("leader_follower", "formation", "academic")
            and self.vehicle.id != objective.leader
        )
        if follower and objective.leader not in self.mocap.neighbours:
            raise KeyedValueError(
                "mocap.neighbours",
                f"must list control.objective.leader {objective.leader!r}: a follower's "
                "objective needs the leader's pose",
            )
        if follower and objective.leader not in self.team.teammates:
            raise KeyedValueError(
                "team.teammates",
                f"must list control.objective.leader {objective.leader!r}: a follower's "
                "objective follows the leader, and the team takes off, descends and lands "
                "together",
            )
        self._check_objective_bodies()
        limits = self.commands
        if objective.kind == "leader_follower" and not (
            limits.min_spacing_m <= objective.spacing_m <= limits.max_spacing_m
        ):
            raise KeyedValueError(
                "control.objective.spacing_m",
                f"{objective.spacing_m:g} m must be inside the spacing the commands accept "
                f"({limits.min_spacing_m:g}..{limits.max_spacing_m:g} m, [commands])",
            )

    def _check_objective_bodies(self) -> None:
        """This vehicle's objective terms must be buildable, and every body they need must be
        read: a term whose body is not in `mocap.neighbours` never gets its pose and is dropped
        on every tick, without a word (a formation's separation barriers, so nothing keeps the
        vehicles apart). The formation's other members are agents of the team: not in
        `team.teammates`, the team would take off, descend and land without them."""
        objective = self.control.objective
        try:
            terms = build_terms(objective, self.vehicle.id)
        except KeyedValueError as e:
            raise e.below("control.objective") from None
        needed = sorted({n for t in terms for n in t.needs} - {self.vehicle.id})
        missing = [n for n in needed if n not in self.mocap.neighbours]
        if missing:
            raise KeyedValueError(
                "mocap.neighbours",
                f"must list {', '.join(map(repr, missing))}: the {objective.kind} objective's "
                f"terms for {self.vehicle.id!r} need their poses (without them those terms "
                "are dropped on every tick)",
            )
        if objective.kind == "formation":
            members = {objective.leader, *objective.offsets_enu_m} - {self.vehicle.id}
            absent = sorted(members - set(self.team.teammates))
            if absent:
                raise KeyedValueError(
                    "team.teammates",
                    f"must list the formation's members {', '.join(map(repr, absent))}: the "
                    "team takes off, descends and lands together",
                )

    @property
    def bodies(self) -> tuple[str, ...]:
        """Every mocap body this companion reads (each checked before take-off)."""
        load = (self.mocap.load_body,) if self.mocap.load_body is not None else ()
        return (self.vehicle.id, *self.mocap.neighbours, *load)

    @property
    def is_leader(self) -> bool:
        return self.vehicle.id == self.control.objective.leader


def _require_two_periods(key: str, value_s: float, rate_key: str, rate_hz: float,
                         why: str) -> None:
    """The timeout `key` must exceed two periods of the rate `rate_key`: `why`, said if not."""
    two_periods_s = 2.0 / rate_hz
    if value_s <= two_periods_s:
        raise KeyedValueError(
            key, f"{value_s:g} s must exceed two periods of {rate_key} ({two_periods_s:g} s): {why}"
        )


def team_settings(cfg: CompanionConfig) -> dict[str, object]:
    """The settings every companion of a team must configure alike, by dotted key: what the
    command gates measure from (take-off altitude, spacing but in a formation, leader, every
    `[commands]` limit, the operators' lease timeout) and what the team coordinates on (team
    and members, objective kind, common descent rate, and a formation's shape: its offsets and
    separation radius, and how fast its followers may follow the leader down).
    The one list of them (docs/operator.md); per-agent settings (airframe, gains) are not in it.
    """
    objective = cfg.control.objective
    shared: dict[str, object] = {
        "bus.team": cfg.bus.team,
        "bus.lease_timeout_s": cfg.bus.lease_timeout_s,  # when the gates take a lease as gone
        "team.members": sorted({cfg.vehicle.id, *cfg.team.teammates}),
        "control.objective.kind": objective.kind,
        "control.objective.leader": objective.leader,
        "mission.takeoff_altitude_m": cfg.mission.takeoff_altitude_m,
        "mission.land_speed_mps": cfg.mission.land_speed_mps,
        "commands": typed_config.to_dict(cfg.commands),  # the whole section, geofence too
    }
    if objective.kind == "formation":  # its shape: each member's offset and the barriers' radius
        shared["control.objective.offsets_enu_m"] = {
            name: list(offset) for name, offset in sorted(objective.offsets_enu_m.items())
        }
        shared["control.objective.separation_radius_m"] = objective.separation_radius_m
        # how fast the followers go down with a leader landing faster: alike, or the load tilts
        shared["mission.land_follow_max_speed_mps"] = cfg.mission.land_follow_max_speed_mps
    else:  # a formation flies no spacing: its fence and commands go by the offsets
        shared["control.objective.spacing_m"] = objective.spacing_m
    return shared


def settings_digest(cfg: CompanionConfig) -> str:
    """A short, stable digest of `team_settings(cfg)`, published in every agent state."""
    text = json.dumps(team_settings(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:SETTINGS_DIGEST_CHARS]


def describe_team_settings(cfg: CompanionConfig) -> str:
    """`team_settings(cfg)` as one line, `key=value; …` (values as JSON)."""
    return "; ".join(f"{k}={json.dumps(v)}" for k, v in sorted(team_settings(cfg).items()))


def load_config(path: str | Path, overrides: tuple[str, ...] = (), *,
                name: str | None = None) -> CompanionConfig:
    """Read a companion TOML file with `--set KEY=VALUE` overrides; ConfigError on any fault,
    also a file its bus settings name that cannot be read. Errors name the file `name` when
    given (a shipped file's `shipped_name`), else by `path`."""
    cfg = typed_config.load_file(CompanionConfig, path, overrides, name=name)
    source = typed_config.source_of(path if name is None else name, overrides)
    check_files(cfg.bus, source=source, prefix="bus.")
    signing_key(cfg.link, source=source)
    return cfg


def signing_key(link: LinkSection, *, source: str = "", warn: bool = True) -> bytes | None:
    """The key `link.signing_key_file` holds (None without one): ConfigError naming `source`
    and the key when the file cannot be read or holds no key, and with `warn` a warning (never
    the key) when other users may read it."""
    path = link.signing_key_file
    if path is None:
        return None
    try:
        key = mavlink_signing.read_key_file(path)
    except ValueError as e:
        raise ConfigError(source, "link.signing_key_file", str(e)) from None
    if warn and mavlink_signing.readable_by_others(path):
        logging.getLogger("coop_fc.config").warning(
            "link.signing_key_file %s can be read by every user of this computer (the MAVLink "
            "signing key: whoever reads it can command the vehicle): chmod 600 %s", path, path
        )
    return key
