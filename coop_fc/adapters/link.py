"""What every autopilot link backend offers the companion (pymavlink default, MAVSDK optional).

Values crossing this interface are in coop-fc's frames: positions and velocities ENU in m and m/s,
attitudes `q_enu_flu`, thrust normalised 0..1. Each backend converts to NED/FRD at its own edge
through `coop_fc.core.frames`.
"""

from __future__ import annotations

import dataclasses
import ipaddress
from collections.abc import Sequence
from typing import Protocol

from coop_fc.bus.schema import MAX_BATTERY_PCT
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3

# MAVLink constants used by both backends (mavlink common.xml).
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
_AUTOPILOT_NAMES = {MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot", MAV_AUTOPILOT_PX4: "PX4"}
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_LANDED_STATE_ON_GROUND = 1
MAV_RESULT_ACCEPTED = 0
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_NAV_LAND = 21
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAVLINK_MSG_ID_AUTOPILOT_VERSION = 148
REPORT_EVERY = 100  # a fault that repeats (an unreadable datagram) is said this often
# Heartbeat MAV_TYPEs for which PX4's offboard `fill_thrust` puts the collective thrust on body z
# (quadrotor, coaxial, helicopter, hexarotor, octorotor, tricopter).
MULTICOPTER_TYPES = (2, 3, 4, 13, 14, 15)
# Attitude + thrust, body rates ignored. THROTTLE_IGNORE (64) is never set: PX4 keeps offboard
# alive without thrust with it (PX4 #27622) and ArduPilot rejects it.
ATTITUDE_TYPE_MASK = 1 | 2 | 4


class LinkError(RuntimeError):
    """The autopilot link cannot be used (no heartbeat, wrong identity, closed)."""


@dataclasses.dataclass(frozen=True)
class AutopilotIdentity:
    """Who answered on the link."""

    sysid: int
    compid: int
    autopilot: int  # MAV_AUTOPILOT_*
    vehicle_type: int  # MAV_TYPE_*
    address: str  # "host:port" the heartbeats came from
    # From AUTOPILOT_VERSION; None when the autopilot did not answer REQUEST_MESSAGE for it.
    uid: int | None = None  # the board's 64-bit unique id (0: the autopilot has none)
    flight_sw_version: int | None = None  # 0xMMmmppTT: major, minor, patch, release type

    def describe(self) -> str:
        """One line for the log: who answered, which firmware, which board."""
        text = f"autopilot system {self.sysid} ({autopilot_text(self.autopilot)}) at {self.address}"
        if self.uid is None or self.flight_sw_version is None:
            return f"{text}, no AUTOPILOT_VERSION answered"
        v = self.flight_sw_version
        return (f"{text}, firmware {v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}, "
                f"uid {uid_text(self.uid)}")

    def autopilot_id(self, host: str) -> str:
        """Which autopilot this is, for the team to compare (two companions must not fly one):
        the system id with the board's uid when the autopilot reports one, the same whatever
        path reaches it (a MAVLink router's other endpoint too); else the system id with the
        address its heartbeats come from, and `host` (this machine's name) when that address
        is a loopback one, an endpoint of this machine only. The system id stays beside the
        uid: PX4 SITL instances all report one uid, each with its own MAV_SYS_ID."""
        if self.uid:  # None: no AUTOPILOT_VERSION answered; 0: a board without a uid
            return f"system {self.sysid}, uid {uid_text(self.uid)}"
        where = f" on {host}" if _is_loopback(self.address.rpartition(":")[0]) else ""
        return f"system {self.sysid} at {self.address}{where}"


def battery_remaining_pct(battery_remaining: int) -> int | None:
    """SYS_STATUS battery_remaining (%) as the telemetry keeps it: None for -1, the value both
    PX4 (no battery connected) and ArduPilot (no monitor, or no capacity set) send when they do
    not know the charge, and for a value above 100, which is no charge either (the field is an
    int8: the agent state the companion publishes carries 0 to 100 only)."""
    if not 0 <= battery_remaining <= MAX_BATTERY_PCT:
        return None
    return int(battery_remaining)


def _is_loopback(host: str) -> bool:
    """Whether `host`, as a heartbeat's source address reads, is a loopback address."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: not an address of this machine alone
        return False


def autopilot_text(autopilot: int) -> str:
    """A heartbeat's autopilot type for a log line: "MAV_AUTOPILOT 12, PX4"."""
    name = _AUTOPILOT_NAMES.get(autopilot)
    return f"MAV_AUTOPILOT {autopilot}" + (f", {name}" if name else "")


def uid_text(uid: int) -> str:
    """A board uid as the companion prints it and `link.autopilot_uid` takes it."""
    return f"0x{uid:016x}"


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """Latest autopilot state seen on the link; `*_s` stamps are the receiver's monotonic clock."""

    heartbeat_s: float | None = None
    armed: bool = False
    custom_mode: int = 0
    system_status: int = 0
    landed_state: int = 0  # MAV_LANDED_STATE_*; 0 = undefined / not reported
    local_position_s: float | None = None
    position_enu_m: Vec3 = (0.0, 0.0, 0.0)
    velocity_enu_mps: Vec3 = (0.0, 0.0, 0.0)
    # The autopilot's fused attitude (ATTITUDE_QUATERNION): compared with the mocap's heading
    # before take-off.
    attitude_s: float | None = None
    attitude_q_enu_flu: Quat | None = None
    attitude_target_s: float | None = None
    attitude_target_q_enu_flu: Quat | None = None
    attitude_target_thrust: float | None = None
    # When the latest ATTITUDE_TARGET that persistently disagrees with what was sent came
    # (`attitude_echo`); None: none yet.
    echo_mismatch_s: float | None = None
    statustexts: tuple[str, ...] = ()  # most recent last, bounded
    identity_conflict: str = ""  # e.g. our system id heard from a second address; "" if none
    # TIMESYNC estimate (pymavlink backend): autopilot clock − companion monotonic clock, ns, and
    # the round trip of the sample it comes from; None until a first reply.
    timesync_offset_ns: int | None = None
    timesync_rtt_ns: int | None = None
    timesync_converged: bool = False
    # What a backend's own setpoint watchdog last did (MAVSDK's, `MavsdkLink`), for the loop to
    # log and publish; "" if nothing.
    setpoint_watchdog: str = ""
    # SYS_STATUS battery_remaining, % (`battery_remaining_pct`); None until one reports a charge.
    battery_remaining_pct: int | None = None


@dataclasses.dataclass(frozen=True)
class CommandResult:
    """Outcome of a COMMAND_LONG: `result` is MAV_RESULT_*, or None when no ACK came."""

    command: int
    result: int | None
    attempts: int

    @property
    def accepted(self) -> bool:
        return self.result == MAV_RESULT_ACCEPTED


class AutopilotLink(Protocol):
    """The link port. Send methods never block; `command` and `read_param` block until answered."""

    sysid: int  # the vehicle's system id: the autopilot's, and ours as a component on it

    def connect(self, timeout_s: float) -> AutopilotIdentity: ...

    def close(self) -> None: ...

    def telemetry(self) -> Telemetry: ...

    def receive_on_caller(self) -> None:
        """Read the autopilot's messages only in `read_waiting`, on the calling thread."""

    def read_waiting(self) -> None:
        """After `receive_on_caller`: handle every message waiting, without blocking."""

    def receive_on_thread(self) -> None:
        """Read the autopilot's messages on the link's own thread again (the default)."""

    def send_attitude_target(self, q_enu_flu: Quat, thrust: float, time_boot_ms: int) -> None: ...

    def end_setpoints(self) -> None:
        """No more setpoints, on purpose (a hand-back, a lost link, the end): a backend that
        re-sends the last one on its own (MAVSDK) stops taking their absence for a stall."""

    def send_mocap(
        self, position_enu_m: Vec3, q_enu_flu: Quat, velocity_enu_mps: Vec3 | None, time_usec: int,
        reset_counter: int,
    ) -> None:
        """Forward a mocap pose; `velocity_enu_mps` None: no velocity estimate (yet).
        `reset_counter` (0..255, the MAVLink field's uint8) changes where the poses jump: the
        estimator resets its position to the pose instead of fusing it as a continuation."""

    def command(self, command: int, params: Sequence[float]) -> CommandResult: ...

    def read_param(self, name: str) -> float: ...

    def set_param(self, name: str, value: float) -> float: ...

    def unanswered_cause(self) -> str:
        """What the link has seen that keeps the autopilot from answering us (its frames signed
        while ours are not), for a text about a request it left unanswered; "" when nothing."""


def report_due(count: int, said: int) -> bool:
    """Whether a growing fault count is to be said again: at its first, then once it has grown
    by REPORT_EVERY since it was last said (`said`), however far it jumped between two looks."""
    return count > said and (said == 0 or count - said >= REPORT_EVERY)
