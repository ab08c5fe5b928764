"""What the emulated autopilots share: one vehicle's MAVLink protocol state machine, no sockets.

`EmulatedAutopilot` is fed decoded pymavlink messages and the time (`handle`), and the vehicle's
sensor view (`update`); it answers with messages to send (`Outgoing`: a message and the link it
goes to, None = every link), builds the telemetry due on a link (`telemetry`) and produces the
setpoint its inner loop tracks (`command`). It holds what PX4 and ArduCopter answer alike:
command dispatch and COMMAND_ACK, the parameter protocol, SET_MESSAGE_INTERVAL and
REQUEST_MESSAGE, TIMESYNC, vision pose ingestion, home, and the telemetry messages both fill the
same way. `Px4Emulator` and `ArduCopterEmulator` add their modes, arming, setpoints, failsafes and
controllers through the abstract hooks, and name their differences in class attributes.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mav

from sitl.autopilot import battery, ned
from sitl.autopilot.attitude_control import Command
from sitl.autopilot.battery import Battery
from sitl.autopilot.mav_enums import MAV_RESULT_ACCEPTED, MAV_RESULT_FAILED
from sitl.autopilot.mavlink_endpoint import Outgoing, int_param, message_name
from sitl.autopilot.ned import Vec3
from sitl.autopilot.px4_estimator import Estimator, InertialSample
from sitl.autopilot.px4_params import ParamError, ParamTable, ParamTypeMismatchError
from sitl.autopilot.px4_streams import StreamSchedule

SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
# PX4's BAT_LOW_THR and BAT_CRIT_THR defaults (%): BATTERY_STATUS's charge state below them.
BATTERY_LOW_PCT, BATTERY_CRITICAL_PCT = 15, 7
WARNING_PERIOD_S = 5.0  # a repeated warning (e.g. each rejected pose) at most this often


def _charge_state(remaining_pct: int) -> int:
    if remaining_pct < BATTERY_CRITICAL_PCT:
        return int(mav.MAV_BATTERY_CHARGE_STATE_CRITICAL)
    if remaining_pct < BATTERY_LOW_PCT:
        return int(mav.MAV_BATTERY_CHARGE_STATE_LOW)
    return int(mav.MAV_BATTERY_CHARGE_STATE_OK)


def pose_position_ned_m(m: Any) -> Vec3:
    """The NED position (x, y, z) of a mocap pose message."""
    return float(m.x), float(m.y), float(m.z)


@dataclass
class EmulatorCounters:
    """Messages the autopilot dropped: addressed to another system/component, or unusable."""

    ignored_other_target: int = 0
    rejected_setpoints: int = 0


class EmulatedAutopilot(ABC):
    """One vehicle's emulated autopilot: the protocol both flavours share."""

    # What differs between the autopilots, set by each subclass.
    PARAM_REJECTED_TEXT: ClassVar[str]  # STATUSTEXT prefix of a refused PARAM_SET
    ACKS_ON_EVERY_LINK: ClassVar[bool]  # COMMAND_ACK to every link, or only the request's
    BROADCAST_COMMANDS: ClassVar[frozenset[int]] = frozenset()  # accepted with target system 0
    SET_MODE_ACK_COMMAND: ClassVar[int]  # the `command` field of SET_MODE's COMMAND_ACK
    REQUEST_REFUSED: ClassVar[int]  # MAV_RESULT of a REQUEST_MESSAGE it cannot serve
    # Messages a request is answered with though no stream sends them.
    ON_REQUEST: ClassVar[frozenset[str]] = frozenset({"AUTOPILOT_VERSION"})
    LAND_MODE: ClassVar[enum.Enum]  # the mode EXTENDED_SYS_STATE reports as LANDING
    SYS_STATUS_EXTENSION: ClassVar[int]  # sensor bits added to present, enabled and health
    BATTERY_FUNCTION: ClassVar[int]
    BATTERY_TYPE: ClassVar[int]
    BATTERY_TEMPERATURE_CDEGC: ClassVar[int]
    CAPABILITIES: ClassVar[int]
    FLIGHT_SW_VERSION: ClassVar[int]  # packed major, minor, patch, release type
    MIDDLEWARE_SW_VERSION: ClassVar[int]
    UID_BASE: ClassVar[int]  # AUTOPILOT_VERSION's uid is this plus the system id

    mode: enum.Enum
    counters: EmulatorCounters

    def __init__(
        self, params: ParamTable, sysid: int, compid: int, boot_s: float,
        rates_hz: Mapping[int, dict[str, float]], counters: EmulatorCounters, battery: Battery,
    ) -> None:
        """`rates_hz`: each link's default stream rates by message name."""
        self.params = params
        self.battery = battery
        self.sysid = sysid
        self.compid = compid
        self.boot_s = boot_s
        self.estimator = Estimator()
        self.streams = {link: StreamSchedule(rates, boot_s) for link, rates in rates_hz.items()}
        self.armed = False
        self.failsafe = False
        self.counters = counters
        self._home_ned_m: Vec3 | None = None
        self._last_warning_s = -math.inf
        self._now_s = boot_s
        self._updated_s = boot_s  # the last `update`'s time: its own dt's origin
        self._out: list[Outgoing] = []
        self._handlers: dict[str, Callable[[Any, int], None]] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "VISION_POSITION_ESTIMATE": self._on_vision_position,
            "ODOMETRY": self._on_odometry,
            "ATT_POS_MOCAP": self._on_att_pos_mocap,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "TIMESYNC": self._on_timesync,
        }

    # ---- inputs -------------------------------------------------------------------------------

    def handle(self, msg: Any, now_s: float, link: int) -> list[Outgoing]:
        """Process one decoded message from `link`; returns what to send in reply."""
        self._now_s = now_s
        handler = self._handlers.get(msg.get_type())
        own = msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid
        if handler is not None and not own:  # its own (looped-back) messages are ignored
            handler(msg, link)
        return self._take()

    def update(self, now_s: float, sensors: InertialSample, on_ground: bool) -> list[Outgoing]:
        """Advance the estimator, take home at the first valid position, then the autopilot's
        own timers and controllers (`_advance`); `on_ground` is the raw contact sense. Its dt is
        from the last update, not from the last message handled or telemetry sent (those come in
        between, at the clock of their own moment)."""
        dt_s = max(0.0, now_s - self._updated_s)
        self._now_s = self._updated_s = now_s
        self.estimator.update(now_s, sensors)
        valid = self.estimator.position_valid(now_s)
        if valid and self._home_ned_m is None:
            self._set_home()
        self.battery.advance(dt_s, self.armed)
        self._advance(now_s, dt_s, on_ground, valid)
        return self._take()

    def telemetry(self, now_s: float, link: int) -> list[Any]:
        """Messages due on `link` at `now_s`; a builder's None (nothing to report) is skipped."""
        self._now_s = now_s
        built = (self._build(name) for name in self.streams[link].due(now_s))
        return [m for m in built if m is not None]

    @abstractmethod
    def command(self) -> Command | None:
        """The setpoint the attitude controller tracks now; None when the motors are off."""

    @abstractmethod
    def _advance(self, now_s: float, dt_s: float, on_ground: bool, position_valid: bool) -> None:
        """The autopilot's land detector, failsafes, auto-disarm and controllers, each update."""

    # ---- commands -------------------------------------------------------------------------------

    def _on_command_long(self, m: Any, link: int) -> None:
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command(m, m.command, p, link)

    def _on_command_int(self, m: Any, link: int) -> None:
        p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        self._command(m, m.command, p, link)

    def _command(self, m: Any, command: int, p: tuple[float, ...], link: int) -> None:
        if not self._targets_me(m, allow_sys0=command in self.BROADCAST_COMMANDS):
            return
        result = self._run_command(command, p, link)
        if result is not None:
            self._ack(command, result, m, link)

    def _run_command(self, command: int, p: tuple[float, ...], link: int) -> int | None:
        """The commands both autopilots serve; the rest go to `_autopilot_command`."""
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1])
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_message_interval(p, link)
        if command == mav.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int_param(p[0]), link)
        if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, link)
        return self._autopilot_command(command, p, link)

    @abstractmethod
    def _autopilot_command(self, command: int, p: tuple[float, ...], link: int) -> int | None:
        """A command only this autopilot serves (mode, land...): its MAV_RESULT, None = no ack."""

    @abstractmethod
    def _arm_disarm(self, p1: float, p2: float) -> int | None:
        """MAV_CMD_COMPONENT_ARM_DISARM: its MAV_RESULT, None = no ack."""

    def _ack(self, command: int, result: int, m: Any, link: int) -> None:
        """COMMAND_ACK addressed to the sender of `m`."""
        ack = mav.MAVLink_command_ack_message(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()
        )
        self._out.append((ack, None if self.ACKS_ON_EVERY_LINK else link))

    def _do_disarm(self, text: str) -> None:
        self.armed = False
        self.failsafe = False
        self._statustext(mav.MAV_SEVERITY_INFO, text)

    def _on_set_mode(self, m: Any, link: int) -> None:
        """SET_MODE: only the target system is checked; acknowledged as a command."""
        if m.target_system != self.sysid:
            self.counters.ignored_other_target += 1
            return
        result = self._set_mode_encoded(m.base_mode, m.custom_mode)
        self._ack(self.SET_MODE_ACK_COMMAND, result, m, link)

    @abstractmethod
    def _set_mode_encoded(self, base_mode: int, custom_mode: int) -> int:
        """A mode change asked for as HEARTBEAT encodes modes; its MAV_RESULT."""

    def _set_message_interval(self, p: tuple[float, ...], link: int) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on `link`, for the messages the link can stream."""
        name = message_name(int_param(p[0]))
        schedule = self.streams[link]
        if (name is None or not schedule.known(name) or not math.isfinite(p[1])
                or self._message_interval_refused(p)):
            return MAV_RESULT_FAILED
        schedule.set_interval_us(name, p[1], self._now_s)
        return MAV_RESULT_ACCEPTED

    def _message_interval_refused(self, p: tuple[float, ...]) -> bool:
        """Whether the autopilot refuses SET_MESSAGE_INTERVAL's other parameters."""
        return False

    def _request_message(self, msg_id: int, link: int) -> int:
        """One message now on `link`: those of `ON_REQUEST` (AUTOPILOT_VERSION) always,
        HOME_POSITION once home is set, any other that the link can stream and that has
        something to report."""
        name = message_name(msg_id)
        if name is None or (name not in self.ON_REQUEST and not self.streams[link].known(name)):
            return self.REQUEST_REFUSED
        if name == "HOME_POSITION" and self._home_ned_m is None:
            return self.REQUEST_REFUSED
        msg = self._build(name)
        if msg is None:
            return self.REQUEST_REFUSED
        self._out.append((msg, link))
        return MAV_RESULT_ACCEPTED

    # ---- setpoints and mocap ingestion ---------------------------------------------------------

    @abstractmethod
    def _on_set_attitude_target(self, m: Any, link: int) -> None: ...

    def _on_vision_position(self, m: Any, link: int) -> None:
        self._fuse(pose_position_ned_m(m), m.reset_counter)

    @abstractmethod
    def _on_odometry(self, m: Any, link: int) -> None: ...

    @abstractmethod
    def _on_att_pos_mocap(self, m: Any, link: int) -> None: ...

    @abstractmethod
    def _fuse(self, position_ned_m: Vec3, reset_counter: int) -> None:
        """Hand a mocap position to the estimator now, as the autopilot's settings allow, with
        its innovation gate."""

    def _warning(self, text: str) -> None:
        """A WARNING STATUSTEXT at most once per WARNING_PERIOD_S, not at a pose stream's rate."""
        if self._now_s - self._last_warning_s >= WARNING_PERIOD_S:
            self._last_warning_s = self._now_s
            self._statustext(mav.MAV_SEVERITY_WARNING, text)

    # ---- parameters, timesync -------------------------------------------------------------------

    def _on_param_request_list(self, m: Any, link: int) -> None:
        if self._targets_me(m):
            self._out.extend((self.params.value_message(n), link) for n in self.params.names)

    def _on_param_request_read(self, m: Any, link: int) -> None:
        if not self._targets_me(m):
            return
        name = self.params.lookup(m.param_id, m.param_index)
        if name is not None:
            self._out.append((self.params.value_message(name), link))

    def _on_param_set(self, m: Any, link: int) -> None:
        """The value after the set goes to every link, also when the set was refused (but for
        PX4's type mismatch, which gets no answer)."""
        if not self._targets_me(m) or m.param_id not in self.params.names:
            return
        try:
            self.params.set_from_wire(m.param_id, m.param_value, m.param_type)
        except ParamTypeMismatchError:  # PX4: nothing written, nothing answered
            return
        except ParamError as e:
            self._statustext(mav.MAV_SEVERITY_ERROR, f"{self.PARAM_REJECTED_TEXT}: {e}"[:50])
        self._out.append((self.params.value_message(m.param_id), None))

    def _on_timesync(self, m: Any, link: int) -> None:
        """A request (tc1 = 0) is answered with the boot clock in ns and its ts1 echoed."""
        if m.tc1 == 0:
            self._out.append((mav.MAVLink_timesync_message(self._boot_ns(), m.ts1), link))

    # ---- telemetry builders ---------------------------------------------------------------------

    def _build(self, name: str) -> Any:
        return getattr(self, f"_msg_{name.lower()}")()

    def _boot_ms(self) -> int:
        return int((self._now_s - self.boot_s) * 1e3) & 0xFFFFFFFF

    def _boot_us(self) -> int:
        return int((self._now_s - self.boot_s) * 1e6)

    def _boot_ns(self) -> int:
        return max(1, int((self._now_s - self.boot_s) * 1e9))

    def _ins(self) -> InertialSample:
        """The latest inertial sample, or level and at rest before the first."""
        ins = self.estimator.inertial
        if ins is None:
            return InertialSample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
        return ins

    @abstractmethod
    def _prearm_failure(self) -> str | None:
        """Why arming would be refused now; None when the pre-arm checks pass."""

    @abstractmethod
    def _landed(self) -> bool:
        """The land detector's state."""

    def _msg_attitude(self) -> Any:
        ins = self._ins()
        roll, pitch, yaw = ned.euler_from_quat(ins.q_ned_frd)
        return mav.MAVLink_attitude_message(self._boot_ms(), roll, pitch, yaw, *ins.rates_frd_rad_s)

    def _msg_attitude_quaternion(self) -> Any:
        ins = self._ins()
        return mav.MAVLink_attitude_quaternion_message(
            self._boot_ms(), *ins.q_ned_frd, *ins.rates_frd_rad_s, [0.0, 0.0, 0.0, 0.0]
        )

    def _msg_local_position_ned(self) -> Any:
        """Only with a valid position estimate, as both autopilots send it (PX4's stream needs
        xy_valid and v_xy_valid; ArduPilot's a position from its EKF). None: not sent, and a
        REQUEST_MESSAGE for it fails."""
        if not self.estimator.position_valid(self._now_s):
            return None
        p = self.estimator.position_ned_m
        v = self._ins().velocity_ned_m_s
        return mav.MAVLink_local_position_ned_message(self._boot_ms(), *p, *v)

    def _msg_sys_status(self) -> Any:
        present = SENSORS | mav.MAV_SYS_STATUS_PREARM_CHECK
        health = SENSORS
        if self.estimator.vision.fused:
            present |= mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        if self.estimator.position_valid(self._now_s):
            health |= mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        if self._prearm_failure() is None:
            health |= mav.MAV_SYS_STATUS_PREARM_CHECK
        ext = self.SYS_STATUS_EXTENSION
        b = self.battery
        return mav.MAVLink_sys_status_message(
            present | ext, present | ext, health | ext, 100, b.voltage_mv, 500, b.remaining_pct,
            0, 0, 0, 0, 0, 0, 0, 0, 0,
        )

    def _msg_extended_sys_state(self) -> Any:
        if self._landed():
            landed = mav.MAV_LANDED_STATE_ON_GROUND
        elif self.mode is self.LAND_MODE:
            landed = mav.MAV_LANDED_STATE_LANDING
        else:
            landed = mav.MAV_LANDED_STATE_IN_AIR
        return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)

    def _msg_battery_status(self) -> Any:
        b = self.battery
        cells = [b.cell_mv] * battery.CELLS + [65535] * (10 - battery.CELLS)
        return mav.MAVLink_battery_status_message(
            0, self.BATTERY_FUNCTION, self.BATTERY_TYPE, self.BATTERY_TEMPERATURE_CDEGC, cells,
            500, -1, -1, b.remaining_pct, 0, _charge_state(b.remaining_pct), [0, 0, 0, 0], 0, 0,
        )

    def _msg_autopilot_version(self) -> Any:
        return mav.MAVLink_autopilot_version_message(
            self.CAPABILITIES, self.FLIGHT_SW_VERSION, self.MIDDLEWARE_SW_VERSION, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0, 0, self.UID_BASE + self.sysid, [0] * 18,
        )

    # ---- helpers --------------------------------------------------------------------------------

    def _targets_me(self, m: Any, allow_sys0: bool = False) -> bool:
        """Whether `m` is addressed to this vehicle (component 0 = any); counts it if not."""
        ok_sys = m.target_system == self.sysid or (allow_sys0 and m.target_system == 0)
        ok_comp = m.target_component in (self.compid, 0)
        if not (ok_sys and ok_comp):
            self.counters.ignored_other_target += 1
        return ok_sys and ok_comp

    def _set_home(self) -> None:
        self._home_ned_m = self.estimator.position_ned_m

    def _statustext(self, severity: int, text: str) -> None:
        self._out.append((mav.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0), None))

    def _take(self) -> list[Outgoing]:
        out, self._out = self._out, []
        return out
