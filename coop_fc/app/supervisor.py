"""Lifecycle and fail-safe decisions of one companion, as a pure function of time and inputs.

`step(state, obs, params) -> (state, decision)` holds every lifecycle and fail-safe rule:
pre-flight checks gate the take-off, and so do every teammate's team-settings digest (one
that differs from ours is a refusal, one not yet published a teammate not ready) and its
autopilot identity (ours: its companion and we would fly one autopilot, a refusal; none yet: a
teammate not ready); the mode
change and the arm wait until every teammate is on the bus past its own pre-flight checks (no
propellers armed beside a teammate that may not fly), the take-off until every one is armed;
each phase has a timeout and a log line; stale neighbours drop their objective terms; stale
own mocap means damping on the autopilot's velocity (as does an own velocity estimate that has
just restarted; with that stale too, the autopilot's land mode), then a landing (stale data is
fresh again once within its threshold for `fresh_again_after_s`); a mocap body received at a rate
outside the band in flight is a warning (degraded health, logged and published), and so are an
ATTITUDE_TARGET echo that goes on differing from the setpoints sent and the battery at its
warning charge in flight (said once, degraded for the rest of the flight); a mocap body that
jumped at a new pose epoch (`PoseJumps`, measured by the runtime) lands the team in flight, its
terms dropped for good when a neighbour's, and is no take-off on the ground; a lost teammate means
every survivor descends at the same rate; a lost autopilot link means stop commanding. An autopilot
armed before we engage is refused untouched, one that disarms on its own or leaves the control
mode in the air is handed back; an own body not standing level on the floor is no take-off (a
wrong mocap up axis), nor one whose autopilot's fused position or heading is not our mocap's
(another vehicle's pose on its link, an EKF heading from the compass), and one outside the
geofence (by a margin) in the air a landing. No I/O:
the runtime feeds observations and carries out the decision.

Phases, in order: preflight → streaming → engaging → arming → waiting_team → takeoff → active →
landing → disarming → landed. Terminal: landed (`cut_short` says why, when the landing was a
fail-safe's or ended a take-off, not the one asked for), refused (a check failed, never took off;
through disarming when armed; or the take-off timed out, through its landing), link_lost,
handed_back
(the autopilot has the vehicle: a disarm of its own in take-off or flight; the control mode left
while armed, in any airborne phase; or, with its land mode commanded, a landing that timed out
in the air, own mocap lost with the autopilot's velocity estimate stale too, or a pause of the
control loop longer than the autopilot's offboard-loss bound).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from functools import cached_property
from typing import Literal

from coop_fc.bus.command_check import Geofence
from coop_fc.bus.text import agree, named, number, point
from coop_fc.core import quat
from coop_fc.core.checks import KeyedValueError
from coop_fc.core.quat import Quat
from coop_fc.core.records import record
from coop_fc.core.vec import Vec3


class Phase(enum.StrEnum):
    PREFLIGHT = "preflight"
    STREAMING = "streaming"
    ENGAGING = "engaging"
    ARMING = "arming"
    WAITING_TEAM = "waiting_team"
    TAKEOFF = "takeoff"
    ACTIVE = "active"
    LANDING = "landing"
    DISARMING = "disarming"
    LANDED = "landed"
    REFUSED = "refused"
    LINK_LOST = "link_lost"
    HANDED_BACK = "handed_back"


TERMINAL = frozenset({Phase.LANDED, Phase.REFUSED, Phase.LINK_LOST, Phase.HANDED_BACK})
AIRBORNE = frozenset({Phase.TAKEOFF, Phase.ACTIVE, Phase.LANDING})
# Phases a teammate reports when it is armed and ready for a common take-off (or beyond).
READY_PHASES = frozenset({Phase.WAITING_TEAM, Phase.TAKEOFF, Phase.ACTIVE})
# Groups tested every tick: a set lookup, where each `Phase.X` costs a class attribute lookup
# through the enum's metaclass (~0.1-0.2 µs, unspecialised).
_CLIMBING_OR_ACTIVE = frozenset({Phase.TAKEOFF, Phase.ACTIVE})
ECHO_HOLD_MIN_S = 0.5  # ATTITUDE_TARGET comes at 10 Hz: five echoes
# After the arm is taken, how long a disarmed heartbeat is still read as one sent before it
# (PX4's heartbeat comes at 1 Hz; the arm's ACK sets the armed state at once).
ARM_SETTLE_S = 1.5
_ARMING_STEPS = frozenset({Phase.STREAMING, Phase.ENGAGING, Phase.ARMING, Phase.WAITING_TEAM})
# Phases a teammate reports once its pre-flight checks have passed, on its way up or flying:
# what our mode change and arm wait for. `streaming` is among them, and every companion reaches
# it before it waits, so companions started together cannot wait for each other for ever.
CHECKED_PHASES = _ARMING_STEPS | _CLIMBING_OR_ACTIVE
_BEFORE_TAKEOFF = _ARMING_STEPS | {Phase.PREFLIGHT}
_BEFORE_OUR_ARM = frozenset({Phase.PREFLIGHT, Phase.STREAMING, Phase.ENGAGING})
# Phases in which a pause of the loop (`max_loop_gap_s`) ends the flight: from streaming on, the
# autopilot may be in the control mode on our setpoints and its offboard-loss fail-safe have had
# it meanwhile (and streaming, the team would wait for a companion that cannot keep its loop).
_ENGAGED = frozenset({Phase.STREAMING, Phase.ENGAGING, Phase.ARMING, Phase.WAITING_TEAM}) | AIRBORNE
_NO_NAMES: frozenset[str] = frozenset()
# A teammate's phase in `Observation.teammate_phases` before its first published state.
NO_STATE = "unknown"

# Longest hysteresis dwell accepted (`SupervisorParams.fresh_again_after_s`), s.
MAX_FRESH_AGAIN_AFTER_S = 5.0
# Hysteresis of the in-flight rate watch: a body outside `mocap_rate_band_hz` is back inside
# only once its rate is inside by this fraction of each edge (the default band's 80..400 Hz:
# back within 88..360 Hz), at most a quarter of the band's width, so that a narrow band keeps
# an inner one. A one-second count under heavy dropout near 80 Hz spreads by a few
# Hz from one measurement to the next (binomial: ~4 Hz at 20 % of 100 Hz lost), which this
# margin takes up; leaving the band is said at once.
RATE_BAND_REENTRY_FRACTION = 0.1

Command = Literal["engage", "arm", "disarm", "land"]
# idle: level attitude at idle thrust (proof of life, motors at minimum); fly: the force law;
# none: send nothing (hand the vehicle back to its own fail-safe).
Control = Literal["idle", "fly", "none"]
# mission: altitude from the mission reference; ground: descend to the ground at the landing
# rate; blind_descent: no own position, damping about a slow descent velocity.
Vertical = Literal["mission", "ground", "blind_descent"]


@dataclasses.dataclass(frozen=True)
class SupervisorParams:
    """Timeouts (s), rates (Hz) and thresholds of the lifecycle; see docs/companion.md."""

    preflight_timeout_s: float = 10.0
    stream_before_engage_s: float = 1.2
    engage_timeout_s: float = 5.0
    arm_timeout_s: float = 5.0
    command_retry_s: float = 1.0
    # Streaming, disarmed and not yet engaged: how long to wait for every teammate to be on the
    # bus past its pre-flight checks (its companion may still be connecting: up to its link's
    # connect_timeout_s, then its own preflight_timeout_s). Nothing is armed meanwhile.
    team_ready_timeout_s: float = 30.0
    # Armed at idle thrust: how long to wait for every teammate to be armed too.
    team_timeout_s: float = 8.0
    # A teammate's view of the team lags ours by its state period and the bus: how long it may
    # still report waiting_team once our take-off began.
    takeoff_sync_s: float = 1.0
    takeoff_timeout_s: float = 20.0
    land_timeout_s: float = 30.0
    landed_height_m: float = 0.08
    landed_confirm_s: float = 1.0
    disarm_timeout_s: float = 5.0
    heartbeat_timeout_s: float = 3.0
    # The autopilot's LOCAL_POSITION_NED older than this: no take-off; in flight, with own
    # mocap fresh, its telemetry has stopped (the link, or its estimator): landing. At most
    # COM_OF_LOSS_T's bound, the time after which PX4 may have the vehicle already.
    fused_estimate_timeout_s: float = 1.0
    mocap_rate_band_hz: tuple[float, float] = (80.0, 400.0)
    own_mocap_stale_s: float = 0.1
    # The mocap server's own latency figure for our body (NatNet: mid-exposure → sent) above
    # this: no take-off (every pose would be flown that late; Motive reports a few ms).
    max_mocap_latency_s: float = 0.05
    own_mocap_land_after_s: float = 2.0
    # Own mocap stale: the autopilot's velocity (LOCAL_POSITION_NED) older than this, for
    # `autopilot_velocity_confirm_s` on end (not one late tick), leaves nothing to damp on, and
    # the vehicle goes to the autopilot's own land mode. Before take-off the estimate must be
    # this fresh too.
    autopilot_velocity_stale_s: float = 0.5
    autopilot_velocity_confirm_s: float = 0.3
    neighbour_stale_s: float = 0.2
    # Hysteresis of both staleness thresholds: stale data counts as fresh again once its age
    # has stayed within the threshold this long (an age jittering about it: one drop, one
    # restore).
    fresh_again_after_s: float = 0.5
    # Before take-off, a pre-flight check failing this long in a row refuses (shorter: held).
    check_grace_s: float = 0.5
    # In the air, a teammate whose state (published at team.state_rate_hz) has not come for this
    # long is lost like one gone from the bus: a frozen companion keeps its liveliness token for
    # the bus's lease (10 s) while its autopilot may already have it on the ground.
    teammate_state_timeout_s: float = 1.0
    # A pause of the control loop longer than this (the process stopped, starved of the CPU)
    # has stopped the setpoint stream for longer than the autopilot's offboard-loss bound
    # (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT, each checked at connect to be at most
    # checks.offboard_loss_timeout_max_s / guided_timeout_max_s): its fail-safe has had the
    # vehicle meanwhile. In the air: hand back; before take-off, from streaming on: refuse.
    # Above two tick periods, and at most teammate_state_timeout_s (checked at load): a shorter
    # pause of ours would read every teammate as silent. The companion lowers it at connect to
    # the autopilot's own timeout when that is shorter (`Companion._bound_loop_gap`).
    max_loop_gap_s: float = 1.0
    # Health stays degraded this long after the latest ATTITUDE_TARGET that persistently
    # differed from the setpoints sent (PX4 and ArduCopter echo at 10 Hz: a disagreement that
    # goes on keeps it degraded).
    echo_mismatch_hold_s: float = 2.0
    # In the air, the own mocap position this far outside `[commands] geofence` means landing.
    geofence_margin_m: float = 0.5
    # Before take-off the vehicle stands level on the floor (mocap z = 0): an own body tilted
    # more, or further from the floor, is a wrong mocap.up_axis (or body), and no take-off.
    max_ground_tilt_rad: float = 0.35
    max_ground_height_m: float = 0.3
    # Before take-off the autopilot's fused estimate must be the mocap pose we forward: its
    # position (LOCAL_POSITION_NED) at most this far from our own mocap position horizontally,
    # and vertically when its height comes from the mocap (PX4 EKF2_HGT_REF 3, ArduPilot
    # EK3_SRC1_POSZ 6), its heading (ATTITUDE_QUATERNION) at most this far from our mocap
    # heading (15°).
    max_estimate_offset_m: float = 0.3
    max_estimate_heading_rad: float = 0.26
    # The battery's charge (SYS_STATUS battery_remaining, %): below `battery_takeoff_min_pct`
    # no take-off; in the air, at or below `battery_warn_pct` a warning (once a flight, health
    # degraded from then on), at or below `battery_land_pct` the team lands together, before
    # the autopilot's own low-battery fail-safe takes this vehicle out of the formation alone
    # (PX4 warns at BAT_LOW_THR 15 % and acts at BAT_CRIT_THR 7 %). 0 turns a check off.
    battery_takeoff_min_pct: float = 30.0
    battery_warn_pct: float = 25.0
    battery_land_pct: float = 20.0
    # A mocap body (own, neighbour) whose pose, at a new pose epoch (the server restarted, the
    # body described anew), lies farther than this from where its last one and velocity put it
    # (`coop_fc.core.pose_jump`): the frame it is seen in moved. In the air the team lands,
    # a neighbour's terms dropped, our own reference shifted by the jump; before take-off, no
    # take-off.
    max_pose_jump_m: float = 0.15

    @cached_property
    def mocap_rate_reentry_hz(self) -> tuple[float, float]:
        """The band a body's rate must be back in, once outside `mocap_rate_band_hz`, to be
        inside again (`RATE_BAND_REENTRY_FRACTION`); computed once, not per tick."""
        lo, hi = self.mocap_rate_band_hz
        quarter_hz = (hi - lo) / 4.0
        return (lo + min(RATE_BAND_REENTRY_FRACTION * lo, quarter_hz),
                hi - min(RATE_BAND_REENTRY_FRACTION * hi, quarter_hz))

    def validate(self) -> None:
        lo, hi = self.mocap_rate_band_hz
        if not 0.0 < lo < hi:
            raise KeyedValueError("mocap_rate_band_hz", f"must be 0 < low < high, got {lo}, {hi}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_s") and not value > 0.0:
                raise KeyedValueError(f.name, f"must be > 0, got {value}")
        if self.own_mocap_land_after_s <= self.own_mocap_stale_s:
            raise KeyedValueError("own_mocap_land_after_s", "must exceed own_mocap_stale_s")
        if self.echo_mismatch_hold_s < ECHO_HOLD_MIN_S:
            raise KeyedValueError(
                "echo_mismatch_hold_s",
                f"must be at least {ECHO_HOLD_MIN_S:g} s (a few echo "
                f"periods: shorter, health would flip at every echo), got "
                f"{self.echo_mismatch_hold_s}"
            )
        if not 0.0 <= self.geofence_margin_m < math.inf:
            raise KeyedValueError("geofence_margin_m", f"must be finite and >= 0, got "
                                  f"{self.geofence_margin_m}")
        if not 0.0 < self.max_ground_tilt_rad < math.pi / 2:
            raise KeyedValueError("max_ground_tilt_rad", f"must be > 0 and < pi/2, got "
                                  f"{self.max_ground_tilt_rad}")
        if not 0.0 < self.max_ground_height_m < math.inf:
            raise KeyedValueError("max_ground_height_m", f"must be finite and > 0, got "
                                  f"{self.max_ground_height_m}")
        if not 0.0 < self.max_pose_jump_m < math.inf:
            raise KeyedValueError("max_pose_jump_m", f"must be finite and > 0, got "
                                  f"{self.max_pose_jump_m}")
        if not 0.0 < self.max_estimate_offset_m < math.inf:
            raise KeyedValueError("max_estimate_offset_m", f"must be finite and > 0, got "
                                  f"{self.max_estimate_offset_m}")
        if not 0.0 < self.max_estimate_heading_rad < math.pi:
            raise KeyedValueError("max_estimate_heading_rad", f"must be > 0 and < pi, got "
                                  f"{self.max_estimate_heading_rad}")
        if not 0.0 < self.landed_height_m <= self.max_ground_height_m:
            raise KeyedValueError(
                "landed_height_m",
                f"must be > 0 and at most max_ground_height_m "
                f"({self.max_ground_height_m:g} m, the height a vehicle may stand at): a "
                f"touchdown seen higher disarms in the air, got {self.landed_height_m}"
            )
        for key in ("battery_takeoff_min_pct", "battery_warn_pct", "battery_land_pct"):
            if not 0.0 <= getattr(self, key) <= 100.0:
                raise KeyedValueError(key, f"must be in 0..100 %, got {getattr(self, key)}")
        if 0.0 < self.battery_takeoff_min_pct <= self.battery_land_pct:
            raise KeyedValueError(
                "battery_takeoff_min_pct",
                f"must be above battery_land_pct ({self.battery_land_pct:g} %; or 0, no check): "
                "a take-off at that charge would land at once, got "
                f"{self.battery_takeoff_min_pct}"
            )
        warn, land, takeoff = (
            self.battery_warn_pct, self.battery_land_pct, self.battery_takeoff_min_pct
        )
        if 0.0 < warn <= land:
            raise KeyedValueError(
                "battery_warn_pct",
                f"must be above battery_land_pct ({land:g} %; or 0, no warning): the landing "
                f"would come before the warning, got {warn}"
            )
        if 0.0 < takeoff < warn:
            raise KeyedValueError(
                "battery_warn_pct",
                f"must be at most battery_takeoff_min_pct ({takeoff:g} %; or 0, no warning): a "
                f"take-off that charge allows would be warned of at once, got {warn}"
            )
        if self.fresh_again_after_s > MAX_FRESH_AGAIN_AFTER_S:
            raise KeyedValueError(
                "fresh_again_after_s",
                f"must be at most {MAX_FRESH_AGAIN_AFTER_S:g} s (a longer "
                "dwell keeps inputs that came back out of the objective), got "
                f"{self.fresh_again_after_s}"
            )


@dataclasses.dataclass(frozen=True)
class TeamAutopilots:
    """The autopilot identities compared before take-off (`AutopilotIdentity.autopilot_id`):
    ours ("": not connected) and each teammate's last published one (None: none yet)."""

    ours: str
    teammates: tuple[tuple[str, str | None], ...]


@dataclasses.dataclass(frozen=True)
class EstimateComparison:
    """Before take-off, with own mocap fresh: our mocap pose and the autopilot's fused estimate
    (ENU/FLU), which must agree (`_estimate_problems`)."""

    own_position_enu_m: Vec3
    own_q_enu_flu: Quat
    # LOCAL_POSITION_NED's position while fresh (None: the estimate's own age check says why).
    fused_position_enu_m: Vec3 | None
    # ATTITUDE_QUATERNION's attitude while fresh, and its age (None: never received).
    fused_q_enu_flu: Quat | None
    fused_attitude_age_s: float | None
    # The autopilot's height parameter as read at connect ("EKF2_HGT_REF 3 (vision)") when it
    # says the estimate's height is the mocap we forward: the heights are compared too. None:
    # horizontally only (its height follows another reference, which need not be the mocap's).
    height_source: str | None = None


@dataclasses.dataclass(frozen=True)
class PoseJumps:
    """The mocap bodies (own, neighbours) seen jumping at a new pose epoch: what was said of
    them (`describe_pose_jump`, joined) and the neighbours among them, whose
    objective terms are dropped as a stale neighbour's."""

    text: str
    neighbours: frozenset[str]


def describe_pose_jump(body: str, jump_enu_m: Vec3, cause: str) -> str:
    """What `PoseJumps.text` says of one body's jump (ENU m) and its cause ("at a mocap server
    restart")."""
    return (f"mocap body {body} jumped {number(math.hypot(*jump_enu_m))} m {point(jump_enu_m)} "
            f"{cause}: the frame it is seen in moved")


@dataclasses.dataclass(frozen=True)
class Observation:
    """What the runtime saw at `now_s` (monotonic s). Ages are s; None means never seen."""

    now_s: float
    heartbeat_age_s: float | None
    armed: bool
    in_control_mode: bool  # the autopilot reports OFFBOARD / GUIDED_NOGPS
    landed_state_on_ground: bool  # EXTENDED_SYS_STATE says ON_GROUND
    fused_estimate_age_s: float | None  # LOCAL_POSITION_NED
    own_mocap_age_s: float | None
    # Own height above the take-off point: mocap, else the autopilot's estimate while fresh.
    height_m: float | None
    # The mocap server's latency figure for the own pose (s; None: not reported).
    own_mocap_latency_s: float | None = None
    # The server stamps its frames but their clock rate is not measured yet (its first second of
    # frames): the latency is unknown, not absent.
    own_mocap_latency_unmeasured: bool = False
    # The take-off's figures, for its timeout's reason: own altitude (ENU z, m, from the source of
    # height_m), the altitude the take-off climbs to (m), the collective thrust (0..1) of the last
    # setpoint sent, the thrust model's command for hover with the load share (0..1).
    altitude_m: float | None = None
    takeoff_altitude_m: float | None = None
    thrust: float | None = None
    hover_thrust: float | None = None
    own_position_enu_m: Vec3 | None = None  # own mocap position while fresh
    geofence: Geofence | None = None  # the command limits' box, watched in the air
    own_tilt_rad: float | None = None  # own mocap attitude's tilt, before take-off only
    estimate: EstimateComparison | None = None  # before take-off only (None: not compared)
    # The mocap velocity filter has an estimate (False on its first sample and after a restart).
    own_velocity_valid: bool = True
    takeoff_complete: bool = False  # reference at mission altitude and the vehicle close to it
    mocap_missing: tuple[str, ...] = ()  # configured bodies the mocap server does not stream
    mocap_rates_hz: tuple[tuple[str, float], ...] = ()  # per body over the last second
    neighbour_ages_s: tuple[tuple[str, float | None], ...] = ()
    teammates_alive: tuple[tuple[str, bool], ...] = ()  # liveliness per configured teammate
    # Last published phase per teammate (NO_STATE before its first state).
    teammate_phases: tuple[tuple[str, str], ...] = ()
    # When each teammate's latest state came (our monotonic s; None: none yet): in flight a
    # silent one is lost, before take-off it is not ready.
    teammate_state_s: tuple[tuple[str, float | None], ...] = ()
    # Before take-off every teammate's published team-settings digest must equal ours.
    settings_digest: str = ""  # ours (coop_fc.app.config.settings_digest)
    teammate_digests: tuple[tuple[str, str | None], ...] = ()  # last published; None: none yet
    # Before take-off no teammate's published autopilot identity may equal ours (None: not
    # compared, as in flight, where it is not built).
    autopilots: TeamAutopilots | None = None
    # Age of the latest ATTITUDE_TARGET echo that persistently differed from the setpoints sent
    # (armed in the control mode; `coop_fc.adapters.attitude_echo`); None: none yet.
    echo_mismatch_age_s: float | None = None
    # How long the control loop did not run before this tick (s; 0 on the first tick).
    loop_gap_s: float = 0.0
    connect_problems: tuple[str, ...] = ()  # identity / parameter checks done at connect
    link_problem: str = ""  # found later on the link (a second autopilot with our system id)
    command_pending: bool = False
    last_command: Command | None = None
    last_command_accepted: bool | None = None  # None: no ACK
    land_requested: bool = False  # operator land/abort, or SIGTERM/SIGINT
    land_reason: str = ""
    battery_pct: int | None = None  # SYS_STATUS battery_remaining; None: no charge reported
    # The mocap bodies seen jumping at a new pose epoch, latched by the runtime for the rest
    # of its run (None: none).
    pose_jumps: PoseJumps | None = None


@dataclasses.dataclass(frozen=True)
class SupervisorState:
    phase: Phase = Phase.PREFLIGHT
    since_s: float | None = None  # when the phase began
    command_s: float | None = None  # when the last command was issued
    own_mocap_stale: bool = False
    stale_neighbours: frozenset[str] = frozenset()
    # Stale inputs whose age is back within the threshold, and since when (hysteresis).
    own_mocap_fresh_since_s: float | None = None
    neighbours_fresh_since_s: tuple[tuple[str, float], ...] = ()
    lost_teammates: frozenset[str] = frozenset()
    # Airborne: bodies whose receive rate is outside the band (a warning; staleness acts).
    off_rate_bodies: frozenset[str] = frozenset()
    # In the air the charge has been at or below `battery_warn_pct`: said once, and health
    # degraded from then on for the flight (the charge does not come back).
    battery_warned: bool = False
    # The autopilot's ATTITUDE_TARGET differs from what we send (a warning: `_track_echo`).
    echo_mismatch: bool = False
    landed_since_s: float | None = None
    reason: str = ""  # why the current phase was entered
    failsafe: str = ""  # active fail-safe, "" when none
    after_disarm: Phase = Phase.LANDED  # where disarming ends (refused: a check failed)
    # Why the flight was cut short of the mission, set as its landing begins: a fail-safe of
    # ours, or a take-off that did not reach the take-off altitude ("": the landing asked for,
    # or a descent in step with a teammate's landing). Landed, it is exit 6, not 0.
    cut_short: str = ""
    # Airborne with own mocap stale: since when the autopilot's velocity has been stale too.
    no_velocity_since_s: float | None = None
    # Handed back in the air by us: the autopilot's land mode is commanded until it leaves the
    # control mode or disarms ("due"; "rejected" once it has not taken it, said once).
    hand_back_land: Literal["", "due", "rejected"] = ""
    # Streaming: the wait for the teammates' pre-flight checks has been said.
    team_wait_said: bool = False
    check_failing_since_s: float | None = None  # before take-off: a check failing since then
    # When the loop ran again after a pause longer than `max_loop_gap_s` (None: none yet): the
    # heartbeat's age counts only from then, its receive path having been stopped with us.
    resumed_s: float | None = None
    # Before take-off: the teammates whose companion has been seen on the bus (its alive token).
    seen_on_bus: frozenset[str] = frozenset()
    # In the air: the pose jumps said (`PoseJumps.text`), each once whatever began the landing.
    jumps_said: str = ""


@dataclasses.dataclass(frozen=True)
class Decision:
    """What the runtime must do this tick."""

    phase: Phase
    control: Control
    vertical: Vertical
    command: Command | None
    # Damp on LOCAL_POSITION_NED velocity: own mocap stale, or no own velocity estimate.
    use_autopilot_velocity: bool
    stale_neighbours: frozenset[str]
    health: Literal["ok", "degraded", "failsafe"]
    events: tuple[str, ...]  # one readable line per transition, for the log and the bus
    failsafe_law: bool = False  # own mocap stale: no objective terms (damping, gravity only)


def step(
    state: SupervisorState, obs: Observation, params: SupervisorParams
) -> tuple[SupervisorState, Decision]:
    """Advance the lifecycle by one observation."""
    events: list[str] = []
    now = obs.now_s
    if state.since_s is None:
        state = dataclasses.replace(state, since_s=now)
    if obs.loop_gap_s > params.max_loop_gap_s:
        state = dataclasses.replace(state, resumed_s=now)
    state = _track_inputs(state, obs, params, events)
    state = _track_echo(state, obs, params, events)
    state = _advance(state, obs, params, events)
    command = _command(state, obs, params)
    if command is not None:
        state = dataclasses.replace(state, command_s=now)
    return state, _decide(state, command, obs.own_velocity_valid, tuple(events))


# -- inputs that run alongside the phases ------------------------------------------------------


def _track_inputs(
    state: SupervisorState, obs: Observation, params: SupervisorParams, events: list[str]
) -> SupervisorState:
    now, dwell_s = obs.now_s, params.fresh_again_after_s
    limit_s = params.neighbour_stale_s
    stale = _NO_NAMES
    for _, age in obs.neighbour_ages_s:
        if age is None or age > limit_s:
            stale = frozenset(n for n, a in obs.neighbour_ages_s if a is None or a > limit_s)
            break
    if obs.pose_jumps:  # rare: for the rest of the flight, as a stale neighbour's, never fresh
        stale = stale | obs.pose_jumps.neighbours
    fresh_since: tuple[tuple[str, float], ...] = ()
    if state.stale_neighbours:  # the stale ones within the threshold again wait out the dwell
        since = dict(state.neighbours_fresh_since_s)
        waiting = []
        for name in sorted(state.stale_neighbours - stale):
            still, since_s = _still_stale(True, False, since.get(name), now, dwell_s)
            if still and since_s is not None:
                waiting.append((name, since_s))
        fresh_since = tuple(waiting)
        stale = stale | frozenset(name for name, _ in waiting)
    if stale != state.stale_neighbours and state.phase != Phase.PREFLIGHT:
        jumped = obs.pose_jumps.neighbours if obs.pose_jumps else _NO_NAMES
        for name in sorted(stale - state.stale_neighbours):
            events.append(
                f"neighbour {name} jumped: its objective terms dropped for the rest of the "
                "flight, damping kept" if name in jumped
                else f"neighbour {name} stale: its objective terms dropped, damping kept"
            )
        for name in sorted(state.stale_neighbours - stale):
            events.append(
                f"neighbour {name} fresh again (for {dwell_s:g} s): its objective terms restored"
            )
    own_over = obs.own_mocap_age_s is None or obs.own_mocap_age_s > params.own_mocap_stale_s
    own_stale, own_since_s = _still_stale(
        state.own_mocap_stale, own_over, state.own_mocap_fresh_since_s, now, dwell_s
    )
    if state.phase in AIRBORNE and own_stale != state.own_mocap_stale:
        events.append(
            "own mocap stale: damping on the autopilot's velocity estimate"
            if own_stale
            else f"own mocap fresh again (for {dwell_s:g} s): back on mocap"
        )
    airborne = state.phase in AIRBORNE
    lost = state.lost_teammates
    if airborne:
        # A teammate that said `landed` has ended its flight: its companion exits, and its
        # token and states stop, which is no loss (while we fly, its `landed` takes us down).
        for _, alive in obs.teammates_alive:
            if not alive:
                done = _landed_teammates(obs)
                lost = lost | frozenset(
                    n for n, a in obs.teammates_alive if not a and n not in done
                )
                break
        quiet_after_s = now - params.teammate_state_timeout_s
        for name, stamp in obs.teammate_state_s:
            if (stamp is not None and stamp < quiet_after_s and name not in lost
                    and name not in _landed_teammates(obs)):
                lost = lost | {name}
    own_stale = own_stale and airborne
    own_since_s = own_since_s if own_stale else None
    off_rate = _off_rate_bodies(obs, params, state.off_rate_bodies) if airborne else _NO_NAMES
    if off_rate != state.off_rate_bodies and airborne:  # on the ground the watch ends silently
        rates = dict(obs.mocap_rates_hz)
        lo, hi = params.mocap_rate_band_hz
        for name in sorted(off_rate - state.off_rate_bodies):
            events.append(
                f"mocap body {name} at {rates[name]:.0f} Hz in flight, outside {lo:.0f}-{hi:.0f} "
                "Hz: flying on (the staleness fail-safes act if it stops)"
            )
        for name in sorted(state.off_rate_bodies - off_rate):
            rate = f"{rates[name]:.0f} Hz" if name in rates else "no rate measured"
            events.append(f"mocap body {name} back inside the rate band ({rate})")
    unchanged = (stale, own_stale, lost, off_rate, own_since_s, fresh_since) == (
        state.stale_neighbours,
        state.own_mocap_stale,
        state.lost_teammates,
        state.off_rate_bodies,
        state.own_mocap_fresh_since_s,
        state.neighbours_fresh_since_s,
    )
    if unchanged:
        return state
    cut_short = state.cut_short
    if lost != state.lost_teammates and state.phase == Phase.LANDING and not cut_short:
        cut_short = _lost_in_flight(lost - state.lost_teammates, obs)
    return dataclasses.replace(
        state,
        stale_neighbours=stale,
        own_mocap_stale=own_stale,
        lost_teammates=lost,
        off_rate_bodies=off_rate,
        own_mocap_fresh_since_s=own_since_s,
        neighbours_fresh_since_s=fresh_since,
        cut_short=cut_short,
    )


def _lost_in_flight(newly_lost: frozenset[str], obs: Observation) -> str:
    """While landing in step with the team: the teammates lost whose last state said they flew
    (their companion died in the air, e.g. killed), which cuts our flight short all the same (a
    teammate's `landing` may come before the loss that began it shows here); "" when none. A
    teammate whose last state was terminal (handed back, link lost) ended its flight itself."""
    phases = dict(obs.teammate_phases)
    flying = sorted(n for n in newly_lost if phases.get(n) in AIRBORNE)
    return f"{named('teammate', flying)} lost in the landing" if flying else ""


def _track_seen_on_bus(state: SupervisorState, obs: Observation) -> SupervisorState:
    for name, alive in obs.teammates_alive:
        if alive and name not in state.seen_on_bus:
            seen = state.seen_on_bus | {n for n, a in obs.teammates_alive if a}
            return dataclasses.replace(state, seen_on_bus=frozenset(seen))
    return state


def _left_the_bus(state: SupervisorState, obs: Observation) -> list[str]:
    """The teammates seen on the bus that are no longer on it (sorted, with their last phase):
    their companion exited or died without saying it would not fly, or lost the network."""
    alive = dict(obs.teammates_alive)
    phases = dict(obs.teammate_phases)
    gone = []
    for name in sorted(state.seen_on_bus):
        if not alive.get(name, False):
            phase = phases.get(name, NO_STATE)
            gone.append(f"{name} (last: {phase})" if phase != NO_STATE
                        else f"{name} (before its first state)")
    return gone


def _track_echo(
    state: SupervisorState, obs: Observation, params: SupervisorParams, events: list[str]
) -> SupervisorState:
    """The setpoint echo watch: while the autopilot's ATTITUDE_TARGET goes on
    differing from every recent setpoint sent (another program sending it setpoints: one pushed
    a leader 0.86 m off in 1.5 s; or it flies something else), health is degraded, from the
    first mismatch until none has come for `echo_mismatch_hold_s`; one event each way, logged
    and published. A warning, not a landing (docs/companion.md, Fail-safes, says why). In the
    terminal phases, where we command nothing, the watch ends silently."""
    age = obs.echo_mismatch_age_s
    mismatch = (
        age is not None and age <= params.echo_mismatch_hold_s and state.phase not in TERMINAL
    )
    if mismatch == state.echo_mismatch:
        return state
    if mismatch:
        events.append(
            "the autopilot's ATTITUDE_TARGET differs from every recent setpoint sent, echo after "
            "echo: another program may be sending it setpoints, or it flies something else "
            "(check what else talks to it, and its mode); "
            + ("flying on, health degraded" if state.phase in AIRBORNE
               else "no take-off while it lasts")
        )
    elif state.phase not in TERMINAL:
        events.append(
            f"the autopilot's ATTITUDE_TARGET has not differed from the setpoints sent for "
            f"{params.echo_mismatch_hold_s:g} s: the echo warning is over"
        )
    return dataclasses.replace(state, echo_mismatch=mismatch)


def _landed_teammates(obs: Observation) -> frozenset[str]:
    """The teammates whose last reported phase is `landed`: their flight is over."""
    return frozenset(n for n, p in obs.teammate_phases if p == Phase.LANDED)


def _still_stale(
    was_stale: bool, over: bool, fresh_since_s: float | None, now_s: float, dwell_s: float
) -> tuple[bool, float | None]:
    """The staleness hysteresis: (stale, fresh since). Data older than its threshold (`over`)
    is stale at once; stale data is fresh again once it has been within the threshold for
    `dwell_s` (since `fresh_since_s`, or from now)."""
    if over:
        return True, None
    if not was_stale:
        return False, None
    since_s = now_s if fresh_since_s is None else fresh_since_s
    if now_s - since_s >= dwell_s:
        return False, None
    return True, since_s


def _off_rate_bodies(
    obs: Observation, params: SupervisorParams, was_off: frozenset[str]
) -> frozenset[str]:
    """The bodies whose rate is outside the band, with its hysteresis: one outside at once,
    one that was outside (`was_off`) until its rate is inside `mocap_rate_reentry_hz`, and one
    no longer measured no longer. `was_off` itself (no new set) while none of that changes."""
    lo, hi = params.mocap_rate_band_hz
    if not was_off:  # every body in the band so far (the hovering tick): nothing built
        for _, rate in obs.mocap_rates_hz:
            if not lo <= rate <= hi:
                return frozenset(n for n, r in obs.mocap_rates_hz if not lo <= r <= hi)
        return _NO_NAMES
    in_lo, in_hi = params.mocap_rate_reentry_hz
    still_off = 0
    for name, rate in obs.mocap_rates_hz:
        if name in was_off:
            if in_lo <= rate <= in_hi:
                break  # back inside by the margin
            still_off += 1
        elif not lo <= rate <= hi:
            break  # another body out
    else:
        if still_off == len(was_off):  # and none of them gone from the measurements
            return was_off
    return frozenset(
        n for n, r in obs.mocap_rates_hz
        if not (in_lo <= r <= in_hi if n in was_off else lo <= r <= hi)
    )


# -- phase transitions -------------------------------------------------------------------------


def _go(
    state: SupervisorState, phase: Phase, now: float, reason: str, events: list[str], **kw: object
) -> SupervisorState:
    events.append(f"{state.phase} → {phase}: {reason}")
    return dataclasses.replace(
        state,
        phase=phase,
        since_s=now,
        command_s=None,
        reason=reason,
        **kw,  # type: ignore[arg-type]
    )


def _advance(
    state: SupervisorState, obs: Observation, params: SupervisorParams, events: list[str]
) -> SupervisorState:
    now = obs.now_s
    phase = state.phase
    if phase in TERMINAL:
        return _hand_back_land(state, obs, events) if state.hand_back_land else state
    elapsed = now - (state.since_s if state.since_s is not None else now)
    if obs.loop_gap_s > params.max_loop_gap_s and phase in _ENGAGED:
        # Before any other rule: what this tick reads may be the gap's doing (a heartbeat that
        # looks lost, teammates that look silent, telemetry queued before the gap read as new).
        return _loop_gap(state, obs, params, events)
    if link_silent(state, obs, params) and phase != Phase.PREFLIGHT:
        age = "never" if obs.heartbeat_age_s is None else f"{obs.heartbeat_age_s:.1f} s ago"
        return _go(
            state,
            Phase.LINK_LOST,
            now,
            f"autopilot heartbeat lost (last {age}): stopped commanding",
            events,
        )
    if phase in AIRBORNE and (took_over := _autopilot_took_over(phase, obs)):
        return _go(state, Phase.HANDED_BACK, now, took_over, events)
    if phase in AIRBORNE:
        state = _track_no_velocity(state, obs, params)
        since_s = state.no_velocity_since_s
        if since_s is not None and now - since_s >= params.autopilot_velocity_confirm_s:
            # Neither our position nor the autopilot's velocity: the law would hold a thrust
            # open loop (ArduCopter stops LOCAL_POSITION_NED once ExternalNav is lost, PX4 at
            # EKF2_NOAID_TOUT).
            ap_age = obs.fused_estimate_age_s
            when = "never received" if ap_age is None else f"{ap_age:.1f} s old"
            return _go(
                state,
                Phase.HANDED_BACK,
                now,
                f"own mocap stale and the autopilot's velocity estimate (LOCAL_POSITION_NED) "
                f"{when}: nothing to damp on, stopped sending setpoints, the autopilot's land "
                "mode commanded",
                events,
                hand_back_land="due",
            )
    if phase in _BEFORE_OUR_ARM and obs.armed:
        # Someone else's vehicle (we arm in `arming` only): refused as it is, before anything
        # else here could disarm it or stream to it (a stop signal, a settings mismatch).
        before = "engaged" if phase == Phase.PREFLIGHT else "armed it"
        reason = armed_by_another(obs.landed_state_on_ground, before)
        return _go(state, Phase.REFUSED, now, reason, events)
    if obs.land_requested and phase not in (Phase.LANDING, Phase.DISARMING):
        reason = obs.land_reason or "landing requested"
        if phase in _CLIMBING_OR_ACTIVE:
            cut_short = f"take-off aborted: {reason}" if phase == Phase.TAKEOFF else ""
            return _go(state, Phase.LANDING, now, reason, events, cut_short=cut_short)
        if _may_be_armed(obs):
            return _go(state, Phase.DISARMING, now, f"{reason}: on the ground, disarming", events)
        return _go(state, Phase.LANDED, now, f"{reason}: handed back before take-off", events)

    if phase in _CLIMBING_OR_ACTIVE:
        failsafe = _airborne_failsafe(state, obs, params, elapsed)
        if failsafe:
            return _go(state, Phase.LANDING, now, failsafe, events, failsafe=failsafe,
                       cut_short=_cut_short(state, obs, failsafe),
                       jumps_said=_jumps_in(obs, failsafe))
        # No fail-safe: the charge is above `battery_land_pct`, so above 0 too, and a warning
        # turned off (0) never comes. One comparison a tick (the flag only once at or below).
        if ((battery := obs.battery_pct) is not None and battery <= params.battery_warn_pct
                and not state.battery_warned):
            events.append(_battery_warning(battery, params))
            state = dataclasses.replace(state, battery_warned=True)
        if phase == Phase.TAKEOFF:
            if obs.takeoff_complete:
                return _go(state, Phase.ACTIVE, now, "take-off altitude reached", events)
            if elapsed > params.takeoff_timeout_s:
                # Not a flight flown: landed, it ends refused (exit 3), not landed (exit 0).
                return _go(
                    state, Phase.LANDING, now, _takeoff_stalled(obs, params), events,
                    after_disarm=Phase.REFUSED,
                )
        return state
    if phase == Phase.LANDING:
        failsafe = _airborne_failsafe(state, obs, params, elapsed)
        if failsafe and not state.failsafe:
            state = dataclasses.replace(state, failsafe=failsafe,
                                        jumps_said=_jumps_in(obs, failsafe))
            events.append(f"fail-safe while landing: {failsafe}")
        elif obs.pose_jumps and obs.pose_jumps.text != state.jumps_said:
            # A jump seen once the landing began on another fail-safe (a teammate's landing
            # that came first), or a second one: said too, once.
            said, text = state.jumps_said, obs.pose_jumps.text
            new = text.removeprefix(f"{said}; ") if said else text
            events.append(f"fail-safe while landing: {new}; landing with the team")
            state = dataclasses.replace(state, jumps_said=text)
        # Our own height decides (the autopilot's land detector waits for low thrust, which
        # comes only in the disarming phase's idle setpoints); its ON_GROUND also counts.
        on_ground = obs.landed_state_on_ground or (
            obs.height_m is not None and obs.height_m < params.landed_height_m
        )
        if not on_ground:
            state = dataclasses.replace(state, landed_since_s=None)
        elif state.landed_since_s is None:
            state = dataclasses.replace(state, landed_since_s=now)
        elif now - state.landed_since_s >= params.landed_confirm_s:
            return _go(state, Phase.DISARMING, now, "touched down", events)
        if elapsed > params.land_timeout_s:
            if on_ground:
                return _go(state, Phase.DISARMING, now, "landing timed out on the ground", events)
            # Idle thrust would drop the vehicle: the autopilot's own land mode takes it down
            # (ArduCopter's GUIDED_NOGPS would hold it in the air once setpoints stop).
            height = "unknown" if obs.height_m is None else f"{number(obs.height_m)} m"
            return _go(
                state,
                Phase.HANDED_BACK,
                now,
                f"landing timed out after {params.land_timeout_s:g} s in the air (height "
                f"{height}): stopped sending setpoints, the autopilot's land mode commanded",
                events,
                hand_back_land="due",
            )
        return state
    # On the ground from here on (the flying ticks have returned above): who has been on the
    # bus, for `_left_the_bus` (the rules above end in a phase that no longer reads it).
    state = _track_seen_on_bus(state, obs)
    if phase in _BEFORE_TAKEOFF and (differ := _same_autopilot(obs) or _settings_differ(obs)):
        return _refuse(state, obs, differ, events)
    if phase == Phase.PREFLIGHT:
        problems = _preflight_problems(obs, params)
        if obs.own_mocap_latency_unmeasured:  # known before leaving pre-flight: it may refuse
            problems.append(
                "mocap latency not measured yet (the server's clock rate is measured over its "
                "first second of frames)"
            )
        if obs.connect_problems:
            return _go(state, Phase.REFUSED, now, "; ".join(obs.connect_problems), events)
        if not problems:
            unchecked = (
                " (the autopilot reports no battery charge, SYS_STATUS battery_remaining -1 "
                "or none yet: the battery is checked only once it does)"
                if obs.battery_pct is None
                and (params.battery_takeoff_min_pct or params.battery_warn_pct
                     or params.battery_land_pct) else ""
            )
            return _go(state, Phase.STREAMING, now, f"pre-flight checks passed{unchecked}",
                       events)
        if elapsed > params.preflight_timeout_s:
            why = "; ".join(problems)
            return _go(state, Phase.REFUSED, now, f"pre-flight checks failed: {why}", events)
        return state
    if phase in _BEFORE_TAKEOFF and (
        ended := sorted(f"{n} ({p})" for n, p in obs.teammate_phases if p in TERMINAL)
    ):  # it will not take off: no arming beside it (nor waiting armed for it)
        return _refuse(state, obs, _will_not_fly(obs, params, ended), events)
    if phase in _ARMING_STEPS and (gone := _left_the_bus(state, obs)):
        # Latched, as in flight: no mode change, arm or take-off beside a companion that left
        # (waiting for it would only say so `team_ready_timeout_s` later).
        return _refuse(
            state, obs,
            f"{named('teammate', gone)} left the bus: no take-off without "
            f"{agree(len(gone), 'it', 'them')}",
            events,
        )
    if phase in _ARMING_STEPS:
        # A check failing before take-off holds us where we are; failing `check_grace_s` in a
        # row, it refuses: a late frame or a one-off rate dip does not refuse the team.
        if problems := _preflight_problems(obs, params):
            since = state.check_failing_since_s
            if obs.link_problem:  # another autopilot with our id: no grace
                return _refuse(state, obs, f"check failed before take-off: {'; '.join(problems)}",
                               events)
            if since is None:
                return dataclasses.replace(state, check_failing_since_s=now)
            if now - since < params.check_grace_s:
                return state
            why = "; ".join(problems)
            return _refuse(state, obs, f"check failed before take-off (for {now - since:.1f} s): "
                           f"{why}", events)
        if state.check_failing_since_s is not None:
            state = dataclasses.replace(state, check_failing_since_s=None)
        if state.echo_mismatch and phase != Phase.STREAMING:  # engaged: no take-off beside it
            return _refuse(
                state, obs, "the autopilot's ATTITUDE_TARGET differs from every recent setpoint "
                "sent: another program may be sending it setpoints", events,
            )
    if phase == Phase.STREAMING:
        if elapsed < params.stream_before_engage_s:
            return state
        # No mode change, hence no arm, beside a teammate that may not fly.
        unready = _teammates_not_ready(obs, CHECKED_PHASES, params)
        if not unready:
            checked = ", every teammate past its pre-flight checks" if obs.teammate_phases else ""
            return _go(
                state, Phase.ENGAGING, now, f"setpoints streamed {elapsed:.1f} s{checked}", events
            )
        if elapsed > params.team_ready_timeout_s:
            return _refuse(
                state, obs,
                f"teammates not past their pre-flight checks within "
                f"{params.team_ready_timeout_s:g} s (supervisor.team_ready_timeout_s): "
                f"{', '.join(unready)}",
                events,
            )
        if not state.team_wait_said:
            events.append(
                "waiting for every teammate to pass its pre-flight checks before engaging "
                f"(at most {params.team_ready_timeout_s:g} s): {', '.join(unready)}"
            )
            return dataclasses.replace(state, team_wait_said=True)
        return state
    if phase == Phase.ENGAGING:
        if obs.in_control_mode:
            return _go(state, Phase.ARMING, now, "autopilot in companion control mode", events)
        if elapsed > params.engage_timeout_s:
            why = _ack_text(obs, "engage")
            return _refuse(state, obs, f"mode change not taken: {why}", events)
        return state
    if phase == Phase.ARMING:
        if obs.armed:
            return _go(state, Phase.WAITING_TEAM, now, "armed", events)
        if not obs.in_control_mode:
            return _refuse(state, obs, "autopilot left the control mode", events)
        if elapsed > params.arm_timeout_s:
            why = _ack_text(obs, "arm")
            return _refuse(state, obs, f"arming not taken: {why}", events)
        return state
    if phase == Phase.WAITING_TEAM:
        if not obs.armed:
            if elapsed <= ARM_SETTLE_S:
                return state  # a heartbeat sent before the arm: no take-off until one shows it
            # A pilot's switch, a ground station, the autopilot's own pre-flight auto-disarm:
            # someone else disarmed it, and it is not ours to arm again beside them.
            return _refuse(state, obs, "the autopilot disarmed while we waited for the team (a "
                           "pilot, a ground station or its auto-disarm): not arming it again",
                           events)
        if not obs.in_control_mode:  # as in `arming`: no take-off in another's mode
            return _refuse(state, obs, "autopilot left the control mode", events)
        unready = _teammates_not_ready(obs, READY_PHASES, params)
        if not unready:
            return _go(state, Phase.TAKEOFF, now, "every teammate armed: common take-off", events)
        if elapsed > params.team_timeout_s:
            return _refuse(
                state, obs,
                f"teammates not ready to take off within {params.team_timeout_s:g} s "
                f"(supervisor.team_timeout_s): {', '.join(unready)}",
                events,
            )
        return state
    if phase == Phase.DISARMING:
        then = state.after_disarm
        if obs.armed:
            if elapsed > params.disarm_timeout_s:
                return _go(state, then, now, "disarm not taken: handed back", events)
            return state
        if _arm_unsettled(obs) and elapsed <= params.disarm_timeout_s:
            return state  # an arm in flight, or acknowledged and not yet in the heartbeat
        return _go(state, then, now, "disarmed", events)
    raise AssertionError(f"unhandled phase {phase}")


def _cut_short(state: SupervisorState, obs: Observation, failsafe: str) -> str:
    """What a fail-safe landing begun now (at the phase change, not every tick) cuts short:
    the take-off, or the flight. "" for a descent in step with a teammate's landing (one
    landing or back on the ground, none lost): the team's landing, whoever began it; a
    teammate's fail-safe is that teammate's to report."""
    if state.phase == Phase.TAKEOFF:
        return f"take-off aborted: {failsafe}"
    follows_team = not state.lost_teammates and any(
        p == Phase.LANDING or p not in AIRBORNE for _, p in obs.teammate_phases
    )
    return "" if follows_team else failsafe


def _airborne_failsafe(
    state: SupervisorState, obs: Observation, params: SupervisorParams, elapsed_s: float
) -> str:
    if state.lost_teammates:
        alive = dict(obs.teammates_alive)
        who = [
            f"{n} silent (no state for {params.teammate_state_timeout_s:g} s)"
            if alive.get(n, False) else f"{n} gone" for n in sorted(state.lost_teammates)
        ]
        return f"{named('teammate', who)}: descending in step with the team"
    if obs.pose_jumps:
        return f"{obs.pose_jumps.text}; landing with the team"
    if state.phase in _CLIMBING_OR_ACTIVE:  # (not landing: called in the airborne phases)
        # Any teammate not flying (back on the ground, refused, its link lost) leaves the load
        # to us: down together. One still waiting is its view lagging ours, for a moment.
        syncing = elapsed_s <= params.takeoff_sync_s and state.phase == Phase.TAKEOFF
        landing: list[str] = []
        behind: list[str] = []
        for n, p in obs.teammate_phases:
            if p == Phase.LANDING:
                landing.append(n)
            elif p not in AIRBORNE and not (syncing and p == Phase.WAITING_TEAM):
                behind.append(f"{n} in {p}")
        if landing:
            return f"{named('teammate', sorted(landing))} landing: descending in step with the team"
        if behind:
            return (f"{named('teammate', sorted(behind))}, not flying: descending in step with "
                    "the team")
    if obs.link_problem:
        return f"{obs.link_problem}: landing"
    estimate_age = obs.fused_estimate_age_s
    if not state.own_mocap_stale and (
        estimate_age is None or estimate_age > params.fused_estimate_timeout_s
    ):  # its telemetry stopped, our mocap did not: the link (or its estimator) is down
        when = "ever" if estimate_age is None else f"for {estimate_age:.1f} s"
        return (
            f"no LOCAL_POSITION_NED from the autopilot {when}: the link may be down and its "
            "offboard-loss fail-safe have the vehicle; landing with the team"
        )
    if obs.own_mocap_age_s is None or obs.own_mocap_age_s > params.own_mocap_land_after_s:
        age = "never" if obs.own_mocap_age_s is None else f"{obs.own_mocap_age_s:.1f} s"
        return f"own mocap stale for {age}: landing on the autopilot's velocity estimate"
    if (battery := obs.battery_pct) is not None and battery <= params.battery_land_pct:
        return (
            f"battery at {battery} %, at or below supervisor.battery_land_pct "
            f"{params.battery_land_pct:g} %: landing with the team"
        )
    outside = _outside_geofence(obs, params.geofence_margin_m)
    return f"{outside}: landing" if outside else ""


def _jumps_in(obs: Observation, failsafe: str) -> str:
    """The pose jumps a fail-safe line says (`PoseJumps.text`; "": none)."""
    jumps = obs.pose_jumps
    return jumps.text if jumps and jumps.text in failsafe else ""


def _battery_warning(battery: int, params: SupervisorParams) -> str:
    """The warning said once a flight at `battery_warn_pct`: what comes next."""
    land = params.battery_land_pct
    then = (
        f"the team lands at {land:g} % (supervisor.battery_land_pct)" if land
        else "supervisor.battery_land_pct is 0, no landing on the charge: the autopilot's own "
        "low-battery action is next"
    )
    return (
        f"battery at {battery} %, at or below supervisor.battery_warn_pct "
        f"{params.battery_warn_pct:g} %: {then}"
    )


def _loop_gap(
    state: SupervisorState, obs: Observation, params: SupervisorParams, events: list[str]
) -> SupervisorState:
    """The control loop did not run for longer than the autopilot's offboard-loss bound: our
    setpoints stopped, so its fail-safe (PX4 Land; ArduCopter's level hold after GUID_TIMEOUT)
    has had the vehicle, which may have descended, landed or disarmed meanwhile. Setpoints
    resumed now would take PX4 back into OFFBOARD (its fallback lasts only while the signal is
    lost) and fly a reference from before the gap: a vehicle its fail-safe put on the floor
    would climb again. In the air: handed back, its land mode commanded; before take-off:
    refused (disarming first when armed)."""
    gap = (
        f"the control loop did not run for {obs.loop_gap_s:.1f} s, more than "
        f"supervisor.max_loop_gap_s {params.max_loop_gap_s:g} s (the autopilot's offboard-loss "
        "bound): its fail-safe has had the vehicle meanwhile"
    )
    if state.phase == Phase.LANDING and state.landed_since_s is not None:
        # Touched down before the pause, the touch-down being confirmed: on the floor, not in
        # the air; the landing ends as it would have (disarming, then landed).
        return _go(state, Phase.DISARMING, obs.now_s, f"{gap}; touched down before it: "
                   "disarming", events)
    if state.phase in AIRBORNE:
        return _go(
            state, Phase.HANDED_BACK, obs.now_s,
            f"{gap}; stopped sending setpoints (resumed, they would take the vehicle back on a "
            "reference from before the pause), the autopilot's land mode commanded",
            events, hand_back_land="due",
        )
    return _refuse(state, obs, f"{gap}: no take-off after it (the process was stopped, or "
                   "starved of the CPU)", events)


def _takeoff_stalled(obs: Observation, params: SupervisorParams) -> str:
    """Why the take-off timed out, in the figures that tell a wrong thrust calibration (the force
    law owns the vertical axis): where the climb stalled against the altitude it
    climbs to, and the thrust commanded against the thrust model's hover (a vehicle commanding
    more than the model's hover needs more thrust than the model says: its max_thrust_n too
    high, or the masses too low)."""
    where = "" if obs.altitude_m is None else f" at {number(obs.altitude_m)} m"
    if where and obs.takeoff_altitude_m is not None:
        where += f" of {obs.takeoff_altitude_m:.2f} m"
    thrust = ""
    if obs.thrust is not None and obs.hover_thrust is not None:
        thrust = (
            f", commanding {obs.thrust:.2f} of full thrust against the model's hover "
            f"{obs.hover_thrust:.2f}"
        )
    return (
        f"take-off timed out after {params.takeoff_timeout_s:g} s{where}{thrust}: check "
        "vehicle.thrust_model and the load share (vehicle.mass_kg, vehicle.load_share_kg)"
    )


def _outside_geofence(obs: Observation, margin_m: float) -> str:
    """Where the own mocap position is, too far outside the geofence ("" when it is not, or
    when either is unknown). Horizontally and above: the fence's floor bounds targets, and a
    vehicle takes off and lands through it."""
    p, fence = obs.own_position_enu_m, obs.geofence
    if p is None or fence is None:
        return ""
    lo, hi = fence.min_enu_m, fence.max_enu_m
    if (
        lo[0] - margin_m <= p[0] <= hi[0] + margin_m
        and lo[1] - margin_m <= p[1] <= hi[1] + margin_m
        and p[2] <= hi[2] + margin_m
    ):
        return ""
    return (
        f"own position {point(p)} m outside the geofence {point(lo)}..{point(hi)} m by more than "
        f"{margin_m:g} m"
    )


def _track_no_velocity(
    state: SupervisorState, obs: Observation, params: SupervisorParams
) -> SupervisorState:
    """Since when the vehicle, armed and not reported on the ground, has had neither its own
    mocap nor the autopilot's velocity (None while it has either). Only the autopilot's
    ON_GROUND tells the ground here: a height would come from the estimate that stopped."""
    age, own_age = obs.fused_estimate_age_s, obs.own_mocap_age_s
    lost = (
        state.own_mocap_stale
        and (own_age is None or own_age > params.own_mocap_stale_s)  # not back, in the dwell
        and (age is None or age > params.autopilot_velocity_stale_s)
        and obs.armed
        and not obs.landed_state_on_ground
    )
    if lost == (state.no_velocity_since_s is not None):
        return state
    return dataclasses.replace(state, no_velocity_since_s=obs.now_s if lost else None)


def _hand_back_land(
    state: SupervisorState, obs: Observation, events: list[str]
) -> SupervisorState:
    """Follow the land command of a hand-back of ours: a land not taken is said once (it is
    retried every `command_retry_s` while the autopilot stays in the control mode, where,
    with our setpoints stopped, PX4's offboard-loss fail-safe acts too); done once the
    autopilot leaves the control mode (for its land mode, a fail-safe's or a pilot's) or
    disarms."""
    if (
        state.hand_back_land == "due"
        and obs.last_command == "land"
        and obs.last_command_accepted is False
        and not obs.command_pending
    ):
        events.append("the autopilot did not take the land command (rejected or no answer)")
        state = dataclasses.replace(state, hand_back_land="rejected")
    if not obs.armed or not obs.in_control_mode:
        events.append(
            "the autopilot left the companion control mode: it has the vehicle" if obs.armed
            else "the autopilot disarmed: the hand-back ends"
        )
        return dataclasses.replace(state, hand_back_land="")
    return state


def _autopilot_took_over(phase: Phase, obs: Observation) -> str:
    """Why the autopilot has the vehicle now ("" when it has not): it disarmed on its own in
    take-off or flight (its land detector, a fail-safe, a pilot: the flight is over, and never
    re-armed), or it left the control mode while armed (our setpoints no longer fly it). A
    disarm while landing is the expected end: touch-down decides there."""
    if not obs.armed and phase in _CLIMBING_OR_ACTIVE:
        height = "unknown" if obs.height_m is None else f"{number(obs.height_m)} m"
        where = "on the ground" if obs.landed_state_on_ground else "in the air"
        return (
            f"the autopilot disarmed on its own in {phase} (height {height}, {where}): the "
            "flight ends, stopped commanding, never re-arming"
        )
    if obs.armed and not obs.in_control_mode:
        return (
            f"the autopilot left the companion control mode in {phase}, armed: a pilot or its "
            "own fail-safe has the vehicle, stopped commanding"
        )
    return ""


def _refuse(
    state: SupervisorState, obs: Observation, reason: str, events: list[str]
) -> SupervisorState:
    """Refuse to fly: at once, or through disarming when the vehicle is (or may become) armed."""
    if _may_be_armed(obs):
        return _go(state, Phase.DISARMING, obs.now_s, reason, events, after_disarm=Phase.REFUSED)
    return _go(state, Phase.REFUSED, obs.now_s, reason, events)


def _may_be_armed(obs: Observation) -> bool:
    return obs.armed or _arm_unsettled(obs)


def _arm_unsettled(obs: Observation) -> bool:
    """An arm request still in flight, or acknowledged before the heartbeat shows it."""
    return obs.last_command == "arm" and (obs.command_pending or obs.last_command_accepted is True)


def link_silent(state: SupervisorState, obs: Observation, params: SupervisorParams) -> bool:
    """The autopilot's heartbeat lost (`heartbeat_lost`), counting its age only from when the
    loop ran again after a pause of its own (`resumed_s`): the first ticks after a pause read
    the heartbeat of before it, the receive thread stopped with the loop."""
    if not heartbeat_lost(obs, params):  # every tick but a lost link's: decided here
        return False
    resumed_s = state.resumed_s
    return resumed_s is None or obs.now_s - resumed_s > params.heartbeat_timeout_s


def heartbeat_lost(obs: Observation, params: SupervisorParams) -> bool:
    """No autopilot heartbeat yet, or none for longer than `heartbeat_timeout_s`."""
    return obs.heartbeat_age_s is None or obs.heartbeat_age_s > params.heartbeat_timeout_s


def _preflight_problems(obs: Observation, params: SupervisorParams) -> list[str]:
    problems: list[str] = [obs.link_problem] if obs.link_problem else []
    if heartbeat_lost(obs, params):
        problems.append("no autopilot heartbeat")
    if obs.mocap_missing:
        problems.append(f"mocap bodies not streamed: {', '.join(obs.mocap_missing)}")
    lo, hi = params.mocap_rate_band_hz
    for name, rate in obs.mocap_rates_hz:
        if not lo <= rate <= hi and name not in obs.mocap_missing:
            problems.append(f"mocap body {name} at {rate:.0f} Hz, outside {lo:.0f}-{hi:.0f} Hz")
    latency = obs.own_mocap_latency_s
    if latency is not None and latency > params.max_mocap_latency_s:
        problems.append(
            f"mocap latency {latency * 1e3:.0f} ms (the server's own figure, mid-exposure → "
            f"sent), more than supervisor.max_mocap_latency_s "
            f"{params.max_mocap_latency_s * 1e3:.0f} ms: "
            "every pose would be flown that late (Motive reports a few ms; check its latency "
            "settings and the machine it runs on)"
        )
    age = obs.fused_estimate_age_s
    if age is None or age > params.fused_estimate_timeout_s:
        problems.append("no fused position estimate from the autopilot (LOCAL_POSITION_NED)")
    elif age > params.autopilot_velocity_stale_s:
        problems.append(
            f"the autopilot's fused estimate (LOCAL_POSITION_NED) is {age:.2f} s old, more than "
            f"autopilot_velocity_stale_s {params.autopilot_velocity_stale_s:g} s: it must stream "
            "faster (the own-mocap fail-safe damps on it)"
        )
    problems.extend(_ground_pose_problems(obs, params))
    if obs.estimate is not None:
        problems.extend(_estimate_problems(obs.estimate, params))
    if (battery := obs.battery_pct) is not None and battery < params.battery_takeoff_min_pct:
        problems.append(
            f"battery at {battery} %, below supervisor.battery_takeoff_min_pct "
            f"{params.battery_takeoff_min_pct:g} %: charge or change it"
        )
    if outside := _outside_geofence(obs, params.geofence_margin_m):
        problems.append(f"{outside}: no take-off from there")
    if obs.pose_jumps:
        problems.append(f"{obs.pose_jumps.text}: no take-off (the jump is latched until the "
                        "companion restarts)")
    return problems


def _ground_pose_problems(obs: Observation, params: SupervisorParams) -> list[str]:
    """A vehicle waiting for take-off stands level on the floor. A wrong mocap.up_axis turns
    the world by 90° about x: a heading shows as a tilt, the north coordinate as the height."""
    hint = "check mocap.up_axis against Motive's Up Axis setting"
    problems = []
    tilt = obs.own_tilt_rad
    if tilt is not None and tilt > params.max_ground_tilt_rad:
        problems.append(
            f"own body tilted {math.degrees(tilt):.0f}° ({tilt:.2f} rad) on the ground, more "
            f"than max_ground_tilt_rad {params.max_ground_tilt_rad:g} rad: {hint}"
        )
    p = obs.own_position_enu_m
    if p is not None and abs(p[2]) > params.max_ground_height_m:
        problems.append(
            f"own body at height {number(p[2])} m on the ground, more than max_ground_height_m "
            f"{params.max_ground_height_m:g} m from the floor: {hint}"
        )
    return problems


# Why an autopilot's fused position is not the mocap we forward, and what to check.
_ANOTHER_POSE = (
    "(another vehicle's pose on this link: check what else sends it mocap, a MAVLink router's "
    "routes, and link.url and vehicle.sysid of each companion)"
)


def _estimate_problems(est: EstimateComparison, params: SupervisorParams) -> list[str]:
    """The autopilot flies on its fused estimate, which must be the mocap pose this companion
    forwards: a pose of another vehicle on its link (a router, a swapped link.url or sysid), or
    an EKF heading from its compass, would turn or shift every setpoint, and nothing in flight
    shows why. The heights too when the autopilot takes its height from the mocap
    (`EstimateComparison.height_source`), each against `max_estimate_offset_m`."""
    problems = []
    own_p, fused_p = est.own_position_enu_m, est.fused_position_enu_m
    limit_m = params.max_estimate_offset_m
    if fused_p is not None:
        offset = math.hypot(fused_p[0] - own_p[0], fused_p[1] - own_p[1])
        if offset > limit_m:
            problems.append(
                f"the autopilot's fused position (LOCAL_POSITION_NED) {point(fused_p[:2])} m "
                f"is {offset:.2f} m from our mocap position {point(own_p[:2])} m horizontally, "
                f"more than supervisor.max_estimate_offset_m {limit_m:g} m: it fuses another "
                f"pose than the one we forward {_ANOTHER_POSE}"
            )
        height_source = est.height_source
        if height_source is not None and abs(fused_p[2] - own_p[2]) > limit_m:
            problems.append(
                f"the autopilot's fused height (LOCAL_POSITION_NED) {number(fused_p[2])} m is "
                f"{abs(fused_p[2] - own_p[2]):.2f} m from our mocap height {number(own_p[2])} m, "
                f"more than supervisor.max_estimate_offset_m {limit_m:g} m: its height comes "
                f"from the mocap ({height_source}), so it fuses another pose than the one we "
                f"forward {_ANOTHER_POSE}"
            )
    fused_q = est.fused_q_enu_flu
    limit = params.max_estimate_heading_rad
    if fused_q is None:
        age = est.fused_attitude_age_s
        when = "none received" if age is None else f"the latest {age:.1f} s old"
        problems.append(
            f"no attitude from the autopilot (ATTITUDE_QUATERNION; {when}): its heading cannot "
            "be compared with the mocap's"
        )
        return problems
    own_yaw, fused_yaw = quat.yaw_of(est.own_q_enu_flu), quat.yaw_of(fused_q)
    diff = abs(math.remainder(fused_yaw - own_yaw, math.tau))
    if diff > limit:
        problems.append(
            f"the autopilot's heading (ATTITUDE_QUATERNION) {_degrees(fused_yaw)}° is "
            f"{math.degrees(diff):.0f}° from our mocap heading {_degrees(own_yaw)}° "
            f"(ENU, from east), more than supervisor.max_estimate_heading_rad {limit:g} rad "
            f"({math.degrees(limit):.0f}°): every horizontal force would be turned by that much; "
            "its EKF heading is not the mocap's (PX4: EKF2_EV_CTRL bit 3, vision yaw; "
            "ArduPilot: EK3_SRC1_YAW 6, ExternalNav), or another vehicle's pose is on this "
            "link, or mocap.up_axis is wrong (check it against Motive's Up Axis setting)"
        )
    return problems


def _degrees(angle_rad: float) -> str:
    """A heading in whole degrees, as a refusal names it."""
    return number(math.degrees(angle_rad), ".0f")


def armed_by_another(on_ground: bool, before: str) -> str:
    """Why an autopilot found armed before the companion armed it (at connect, in pre-flight,
    or while it streams and engages) is not ours to fly: another program, a pilot or another
    companion armed it, and it may be flying."""
    where = "on the ground" if on_ground else "maybe in the air"
    return (
        f"the autopilot is armed before the companion {before}: another program, a pilot or "
        f"another companion has this vehicle ({where}); refusing to take control"
    )


def _teammates_not_ready(
    obs: Observation, phases: frozenset[Phase], params: SupervisorParams
) -> list[str]:
    """Each teammate not yet ready to go on from here, sorted, with what it lacks: its companion
    on the bus (an alive token), a state, fresh states (a frozen companion keeps its token for
    the bus's lease, and its last phase, `waiting_team` say, would read as ready for ever), a
    phase in `phases`, a team-settings digest (with none yet it is not ready, not different:
    `_settings_differ`) or an autopilot identity (with none, `_same_autopilot` cannot tell that
    it flies another autopilot than ours)."""
    alive = dict(obs.teammates_alive)
    digests = dict(obs.teammate_digests)
    autopilots = dict(obs.autopilots.teammates) if obs.autopilots is not None else {}
    stamps = dict(obs.teammate_state_s)
    timeout_s = params.teammate_state_timeout_s
    unready = []
    for name, phase in sorted(obs.teammate_phases):
        stamp = stamps.get(name)
        if not alive.get(name, False):
            unready.append(f"{name} (not on the bus)" if phase == NO_STATE
                           else f"{name} (gone from the bus, last: {phase})")
        elif stamp is not None and obs.now_s - stamp > timeout_s:
            unready.append(f"{name} (silent: no state for {timeout_s:g} s, last: {phase})")
        elif phase not in phases:
            unready.append(f"{name} (no state yet)" if phase == NO_STATE
                           else f"{name} (in {phase})")
        elif name in digests and digests[name] is None:
            unready.append(f"{name} (no team-settings digest yet)")
        elif name in autopilots and autopilots[name] is None:
            unready.append(f"{name} (no autopilot identity yet; an older coop-fc sends none)")
    return unready


def _will_not_fly(obs: Observation, params: SupervisorParams, ended: list[str]) -> str:
    """The refusal on teammates that will not fly, naming too the others not ready beside them:
    in a team of three or more, a refusal is often another's answer to the real cause (a
    teammate not started, killed or still in its checks), which this companion sees as well."""
    them = agree(len(ended), "it", "them")
    reason = f"{named('teammate', ended)} will not fly: no take-off without {them}"
    rest = tuple((n, p) for n, p in obs.teammate_phases if p not in TERMINAL)
    others = _teammates_not_ready(dataclasses.replace(obs, teammate_phases=rest),
                                  CHECKED_PHASES, params)
    return f"{reason} (not ready beside {them}: {', '.join(others)})" if others else reason


def _settings_differ(obs: Observation) -> str:
    """Why we may not fly with the team: the teammates whose published team-settings digest
    differs from ours ("" when none does; one that has published none is only not ready)."""
    ours = obs.settings_digest
    differ = sorted((n, d) for n, d in obs.teammate_digests if d is not None and d != ours)
    if not differ:
        return ""
    digests = ", ".join(f"{n} {d}" for n, d in differ)
    return (
        f"team settings differ from {named('teammate', [n for n, _ in differ])} (settings "
        f"digest {digests}, ours {ours}): the team's companions must configure the same shared "
        "settings (each logs them at start as 'team settings'; docs/operator.md)"
    )


def _same_autopilot(obs: Observation) -> str:
    """Why we may not fly with the team: the teammates whose published autopilot identity is
    ours ("" when none is). Their companion reaches our autopilot (a configuration copied with
    its link.url and vehicle.sysid, or a MAVLink router routing two endpoints to one
    autopilot): both would stream setpoints to one vehicle, while another under the load gets
    none. Each of the two finds the other, so neither flies."""
    known = obs.autopilots
    if known is None or not known.ours:
        return ""
    ours = known.ours
    same = sorted(n for n, a in known.teammates if a == ours)
    if not same:
        return ""
    return (
        f"same autopilot as {named('teammate', same)} ({ours}): "
        f"{agree(len(same), 'its companion', 'their companions')} and this one would both stream "
        "setpoints to one vehicle, and another vehicle under the load would get none; check "
        "link.url and vehicle.sysid in each companion's configuration (each must reach its own "
        "vehicle's autopilot)"
    )


def _ack_text(obs: Observation, command: Command) -> str:
    if obs.last_command != command:
        return "no answer"
    if obs.last_command_accepted is None:
        return "no COMMAND_ACK"
    return "accepted but not reported" if obs.last_command_accepted else "rejected by autopilot"


# -- commands and outputs ----------------------------------------------------------------------


def _command(state: SupervisorState, obs: Observation, params: SupervisorParams) -> Command | None:
    if state.hand_back_land:  # while the autopilot is ours to hand to its land mode
        wanted: Command | None = "land" if obs.armed and obs.in_control_mode else None
    else:
        wanted = _COMMANDS.get(state.phase)
    if wanted is None or obs.command_pending:
        return None
    if state.phase == Phase.DISARMING and not obs.armed:
        return None
    if state.command_s is not None and obs.now_s - state.command_s < params.command_retry_s:
        return None
    return wanted


_COMMANDS: Mapping[Phase, Command] = {
    Phase.ENGAGING: "engage",
    Phase.ARMING: "arm",
    Phase.DISARMING: "disarm",
}
_CONTROL: Mapping[Phase, Control] = {
    Phase.PREFLIGHT: "none",
    Phase.STREAMING: "idle",
    Phase.ENGAGING: "idle",
    Phase.ARMING: "idle",
    Phase.WAITING_TEAM: "idle",
    Phase.TAKEOFF: "fly",
    Phase.ACTIVE: "fly",
    Phase.LANDING: "fly",
    Phase.DISARMING: "idle",
    Phase.LANDED: "none",
    Phase.REFUSED: "none",
    Phase.LINK_LOST: "none",
    Phase.HANDED_BACK: "none",
}


def _decide(
    state: SupervisorState,
    command: Command | None,
    own_velocity_valid: bool,
    events: tuple[str, ...],
) -> Decision:
    phase = state.phase
    vertical: Vertical = "mission"
    if phase == Phase.LANDING:
        vertical = "blind_descent" if state.own_mocap_stale else "ground"
    degraded = (
        bool(state.stale_neighbours or state.off_rate_bodies)
        or state.own_mocap_stale
        or state.echo_mismatch
        or state.battery_warned
    )
    health: Literal["ok", "degraded", "failsafe"] = (
        "failsafe" if state.failsafe else ("degraded" if degraded else "ok")
    )
    # `record`: the same instance as the constructor's, without its per-field __setattr__.
    return record(Decision, {
        "phase": phase,
        "control": _CONTROL[phase],
        "vertical": vertical,
        "command": command,
        "use_autopilot_velocity": state.own_mocap_stale or not own_velocity_valid,
        "stale_neighbours": state.stale_neighbours,
        "health": health,
        "events": events,
        "failsafe_law": state.own_mocap_stale,
    })
