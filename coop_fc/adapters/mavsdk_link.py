"""The MAVSDK backend of `AutopilotLink` (native `mavsdk` ≥ 4.1 binding; select `link.backend`).

MAVSDK does the connection, arming (Action), offboard start/stop and setpoint streaming
(Offboard.set_attitude, re-sent by MAVSDK at 20 Hz: type_mask 7, thrust 0..1), mocap forwarding
(Mocap.set_vision_position_estimate) and parameters (Param). Telemetry comes through the
mavlink_direct plugin, which hands over every HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE_QUATERNION,
EXTENDED_SYS_STATE, SYS_STATUS, ATTITUDE_TARGET and STATUSTEXT with its fields, so both backends
fill `Telemetry` the same way (ATTITUDE_QUATERNION is also the measured attitude `coop-fc log
plot` draws, read from either backend's log by `flightlog.mavlink_traffic`); SET_MESSAGE_INTERVAL
goes through it too, as a COMMAND_LONG whose COMMAND_ACK it waits for.

Differences from the pymavlink backend, and why:
- MAVSDK does not expose source addresses, so the identity check (one autopilot with our system
  id, no other) runs first with a pymavlink probe on the same URL, which then hands the port over;
  the pymavlink backend's in-flight duplicate-system-id check cannot be done here.
- Attitude goes as ZYX Euler angles of q NED←FRD; MAVSDK rebuilds the same quaternion (exact
  away from pitch ±90°, which the tilt limit excludes).
- PX4 only: MAVSDK's offboard watchdog stops the stream in GUIDED_NOGPS after 3 s
  (it decodes GUIDED_NOGPS as no offboard mode), so ArduPilot needs the pymavlink backend.
- Raw bytes are not available: the subscribed messages are logged as their JSON fields instead,
  with their sender's system and component id (`"source"`), which a frame's header would carry
  (`{"ATTITUDE_QUATERNION":{"q1":…},"source":[1,1]}`), and nothing sent is logged.
- MAVSDK goes on re-sending the last setpoint on its own thread whatever the caller does, so a
  control loop that stalls (alive but not ticking) would leave PX4 in OFFBOARD on it with no
  offboard-loss fail-safe. A watchdog thread here ends that: in OFFBOARD with no setpoint for
  `setpoint_stall_s` it lands the vehicle if armed (the profile's offboard-loss action, Land), and
  otherwise ends the stream (`Offboard.stop`). With pymavlink the stream simply stops and PX4's
  own fail-safe acts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

import mavsdk
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.mavlink_direct import (
    MavlinkDirect,
    MavlinkDirectError,
    MavlinkDirectResult,
    MavlinkMessage,
)
from mavsdk.plugins.mocap import AngleBody, Covariance, Mocap, PositionBody, VisionPositionEstimate
from mavsdk.plugins.offboard import Attitude, Offboard, OffboardError
from mavsdk.plugins.param import Param, ParamError

from coop_fc.adapters.attitude_echo import EchoCheck
from coop_fc.adapters.link import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_COMP_ID_AUTOPILOT1,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_MODE_FLAG_SAFETY_ARMED,
    AutopilotIdentity,
    CommandResult,
    LinkError,
    Telemetry,
    battery_remaining_pct,
)
from coop_fc.adapters.mavlink_link import MavlinkLink, RawSink, TextSink, UdpUrl
from coop_fc.core import frames, quat
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3

log = logging.getLogger(__name__)

_REJECTED = 1  # MAV_RESULT_TEMPORARILY_REJECTED
# The stall after which the watchdog acts: PX4's COM_OF_LOSS_T bound in the default safety
# profile, so a stalled loop is handled no later than a dead pymavlink stream would be.
SETPOINT_STALL_S = 1.0
_WATCH_PERIOD_S = 0.05
_SUBSCRIBED = (
    "HEARTBEAT",
    "LOCAL_POSITION_NED",
    "ATTITUDE_QUATERNION",
    "EXTENDED_SYS_STATE",
    "SYS_STATUS",
    "ATTITUDE_TARGET",
    "STATUSTEXT",
)


class MavsdkLink:
    """Same constructor and methods as `MavlinkLink` (see there for the parameters)."""

    def __init__(
        self,
        url: str,
        *,
        sysid: int,
        autopilot: str = "px4",
        mocap_message: str = "vision_position_estimate",
        commanding_mode: int = 0,
        command_timeout_s: float = 0.5,
        command_retries: int = 3,
        identity_window_s: float = 1.5,
        heartbeat_timeout_s: float = 3.0,
        on_raw: RawSink | None = None,
        on_statustext: TextSink | None = None,
        setpoint_stall_s: float = SETPOINT_STALL_S,
    ) -> None:
        if autopilot != "px4":
            raise ValueError(
                "the MAVSDK backend flies PX4 only: its offboard watchdog stops setpoints in "
                "ArduPilot's GUIDED_NOGPS after 3 s; use link.backend = 'pymavlink'"
            )
        if mocap_message != "vision_position_estimate":
            raise ValueError("the MAVSDK backend forwards mocap as VISION_POSITION_ESTIMATE only")
        self.url = UdpUrl.parse(url)
        self.sysid = sysid
        self.commanding_mode = commanding_mode
        self._probe = MavlinkLink(
            url,
            sysid=sysid,
            autopilot=autopilot,
            identity_window_s=identity_window_s,
            heartbeat_timeout_s=heartbeat_timeout_s,
        )
        self._on_raw = on_raw
        self._on_statustext = on_statustext
        self._lock = threading.Lock()
        self._telemetry = Telemetry()
        self._echo = EchoCheck()
        self._texts: list[str] = []
        self._mavsdk: Any = None
        self._plugins: dict[str, Any] = {}
        self._param_is_int: dict[str, bool] = {}  # name → its type, as `read_param` found it
        self._setpoint_stall_s = setpoint_stall_s
        self._last_setpoint_s: float | None = None  # None: no stream, or its stall handled
        self._setpoint_lock = threading.Lock()  # the watchdog's check-and-act against a send
        self._closing = threading.Event()
        self._watchdog: threading.Thread | None = None

    def connect(self, timeout_s: float) -> AutopilotIdentity:
        t0 = time.monotonic()
        try:
            identity = self._probe.connect(timeout_s)
        finally:
            self._probe.close()
        scheme = "udpin" if self.url.listen else "udpout"
        # A companion computer's configuration: its heartbeats say MAV_TYPE_ONBOARD_CONTROLLER
        # (18), which PX4's onboard-computer-lost check (COM_OBC_LOSS_T) listens for; a manual
        # one says MAV_TYPE_GENERIC (0).
        config = mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.COMPANION_COMPUTER
        )
        config.system_id = self.sysid
        config.component_id = MAV_COMP_ID_ONBOARD_COMPUTER
        self._mavsdk = mavsdk.Mavsdk(config)
        result = self._mavsdk.add_any_connection(f"{scheme}://{self.url.host}:{self.url.port}")
        if result != mavsdk.ConnectionResult.SUCCESS:
            raise LinkError(
                f"MAVSDK cannot open {scheme}://{self.url.host}:{self.url.port}: {result}"
            )
        remaining = max(1.0, timeout_s - (time.monotonic() - t0))
        system = self._mavsdk.first_autopilot(remaining)
        if system is None:
            raise LinkError(f"MAVSDK found no autopilot on {self.url.host}:{self.url.port}")
        if system.get_system_id() != self.sysid:
            raise LinkError(
                f"MAVSDK connected to system {system.get_system_id()}, not {self.sysid}"
            )
        self._plugins = {
            "action": Action(system),
            "offboard": Offboard(system),
            "mocap": Mocap(system),
            "param": Param(system),
            "direct": MavlinkDirect(system),
        }
        for name in _SUBSCRIBED:
            self._plugins["direct"].subscribe_message(name, self._on_message)
        self._watchdog = threading.Thread(
            target=self._watch_setpoints, name="mavsdk-setpoint-watchdog", daemon=True
        )
        self._watchdog.start()
        return identity

    def close(self) -> None:
        self._probe.close()
        self._closing.set()
        if self._watchdog is not None:
            self._watchdog.join()
            self._watchdog = None
        if self._mavsdk is not None:
            for plugin in self._plugins.values():
                plugin.destroy()
            self._plugins.clear()
            self._mavsdk.destroy()
            self._mavsdk = None

    def telemetry(self) -> Telemetry:
        return self._telemetry

    # MAVSDK reads the link in mavsdk_server (a process of its own) and hands telemetry over on
    # its own threads: there is no reading to move onto the caller's thread.
    def receive_on_caller(self) -> None:
        pass

    def read_waiting(self) -> None:
        pass

    def receive_on_thread(self) -> None:
        pass

    def send_attitude_target(self, q_enu_flu: Quat, thrust: float, time_boot_ms: int) -> None:
        if not (quat.is_finite(q_enu_flu) and abs(quat.norm(q_enu_flu) - 1.0) < 1e-3):
            raise ValueError(f"refusing to send a non-unit or non-finite attitude {q_enu_flu!r}")
        if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            raise ValueError(f"refusing to send thrust {thrust!r} outside 0..1")
        q_ned_frd = frames.q_enu_flu_to_ned_frd(q_enu_flu)
        roll, pitch, yaw = quat.to_euler_zyx(q_ned_frd)
        self._echo.sent(q_ned_frd, thrust)
        with self._setpoint_lock:
            self._last_setpoint_s = time.monotonic()
        self._plugin("offboard").set_attitude(
            Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw), thrust)
        )

    def end_setpoints(self) -> None:
        with self._setpoint_lock:
            self._last_setpoint_s = None

    def send_mocap(
        self, position_enu_m: Vec3, q_enu_flu: Quat, velocity_enu_mps: Vec3 | None, time_usec: int,
        reset_counter: int,
    ) -> None:
        """VISION_POSITION_ESTIMATE: the pose only, so the velocity is not used; its
        `reset_counter` the one given (MAVSDK's field is 32 bits, the message's 8: it is given
        wrapped)."""
        n, e, d = frames.enu_to_ned(position_enu_m)
        roll, pitch, yaw = quat.to_euler_zyx(frames.q_enu_flu_to_ned_frd(q_enu_flu))
        self._plugin("mocap").set_vision_position_estimate(
            VisionPositionEstimate(
                time_usec,
                PositionBody(n, e, d),
                AngleBody(roll, pitch, yaw),
                Covariance([math.nan]),
                reset_counter,
            )
        )

    def command(self, command: int, params: Sequence[float]) -> CommandResult:
        """Arm/disarm and land through Action, OFFBOARD through Offboard.start,
        SET_MESSAGE_INTERVAL as a COMMAND_LONG of mavlink_direct's (others refused)."""
        if command == MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._direct_command(command, params)
        try:
            if command == MAV_CMD_DO_SET_MODE and len(params) > 1 and round(params[1]) == 6:
                self._plugin("offboard").start()
            elif command == MAV_CMD_COMPONENT_ARM_DISARM and params:
                arming = params[0] == 1.0
                if arming:
                    self._plugin("action").arm()
                else:
                    self._plugin("action").disarm()
                # The armed state now, as in the pymavlink backend (`MavlinkLink._note_arming`):
                # the 1 Hz heartbeat says so up to a second later, and until then the disarmed
                # vehicle's echo would count as a setpoint mismatch.
                with self._lock:
                    self._telemetry = dataclasses.replace(self._telemetry, armed=arming)
            elif command == MAV_CMD_NAV_LAND:
                self._land()
            else:
                raise ValueError(f"the MAVSDK backend does not send command {command} {params}")
        except (ActionError, OffboardError) as e:
            timeout = "TIMEOUT" in str(e).upper()
            return CommandResult(command, None if timeout else _REJECTED, 1)
        return CommandResult(command, 0, 1)

    def _direct_command(self, command: int, params: Sequence[float]) -> CommandResult:
        """A COMMAND_LONG to the autopilot through mavlink_direct, which re-sends it until its
        COMMAND_ACK comes (MAV_RESULT in `result`; None: no ACK)."""
        p = [*params, *[0.0] * (7 - len(params))]
        fields = {"target_system": self.sysid, "target_component": MAV_COMP_ID_AUTOPILOT1,
                  "command": command, "confirmation": 0,
                  **{f"param{i + 1}": float(v) for i, v in enumerate(p)}}
        message = MavlinkMessage("COMMAND_LONG", self.sysid, MAV_COMP_ID_ONBOARD_COMPUTER,
                                 self.sysid, MAV_COMP_ID_AUTOPILOT1, json.dumps(fields))
        try:
            ack = self._plugin("direct").send_command(message)
        except MavlinkDirectError as e:
            if e.result == MavlinkDirectResult.TIMEOUT:
                return CommandResult(command, None, 1)
            raise LinkError(f"MAVSDK could not send command {command}: {e}") from None
        return CommandResult(command, int(json.loads(ack.fields_json)["result"]), 1)

    def _land(self) -> None:
        """Action.land; refused (PX4 has no position), MAVSDK's 20 Hz re-sending of the last
        attitude would hold PX4 in OFFBOARD on it, so the offboard stream is stopped
        (Offboard.stop ends it, then asks for Hold, refused without a position) for PX4's
        offboard-loss fail-safe to act. A land taken needs no stop: MAVSDK's offboard
        watchdog ends the stream at the next heartbeat outside OFFBOARD."""
        try:
            self._plugin("action").land()
        except ActionError:
            with contextlib.suppress(OffboardError):
                self._plugin("offboard").stop()
            raise

    def _watch_setpoints(self) -> None:
        """The watchdog thread: once per stall (no `send_attitude_target` for
        `setpoint_stall_s` while the autopilot is in OFFBOARD), land if armed, else end the
        stream. Outside OFFBOARD it does nothing: MAVSDK's own watchdog ends the stream there,
        and a pilot's mode is theirs."""
        while not self._closing.wait(_WATCH_PERIOD_S):
            tel = self._telemetry
            with self._setpoint_lock:
                last = self._last_setpoint_s
                if (last is None or time.monotonic() - last <= self._setpoint_stall_s
                        or tel.custom_mode != self.commanding_mode):
                    continue
                self._last_setpoint_s = None  # the next setpoint re-arms the watchdog
            stalled = (f"no setpoint from the control loop for {self._setpoint_stall_s:.1f} s "
                       "in OFFBOARD while MAVSDK re-sends the last one")
            try:
                if tel.armed:
                    self._watchdog_said(f"{stalled}: landing the vehicle")
                    try:
                        self._land()
                    except ActionError as e:
                        self._watchdog_said(f"land refused ({e}): MAVSDK's stream is ended, "
                                            "for PX4's offboard-loss fail-safe to act")
                else:
                    self._watchdog_said(f"{stalled}: ending that re-sending")
                    self._plugin("offboard").stop()
            except (ActionError, OffboardError, LinkError) as e:
                self._watchdog_said(f"the setpoint watchdog's command failed: {e}")

    def _watchdog_said(self, text: str) -> None:
        """On the terminal at once (the loop may be the one stalled), and in the telemetry for
        the loop to log and publish when it ticks."""
        log.error("%s", text)
        with self._lock:
            self._telemetry = dataclasses.replace(self._telemetry, setpoint_watchdog=text)

    def read_param(self, name: str) -> float:
        """The parameter's value; its type (float or integer, which MAVSDK's reads ask for) is
        kept for `set_param`."""
        param = self._plugin("param")
        try:
            value = float(param.get_param_float(name))
        except ParamError:
            pass
        else:
            self._param_is_int[name] = False
            return value
        try:
            value = float(param.get_param_int(name))
        except ParamError as e:
            raise LinkError(f"autopilot did not answer a read of parameter {name}: {e}") from None
        self._param_is_int[name] = True
        return value

    def set_param(self, name: str, value: float) -> float:
        """Write `name` as the type it was read as (read first if it was not). PX4 drops a
        PARAM_SET of the other type with no answer (so MAVSDK waits out its retries), and old
        PX4 releases copied its four bytes into the parameter."""
        if name not in self._param_is_int:
            self.read_param(name)
        param = self._plugin("param")
        try:
            if self._param_is_int[name]:
                param.set_param_int(name, round(value))
            else:
                param.set_param_float(name, float(value))
        except ParamError as e:
            raise LinkError(f"autopilot refused parameter {name} = {value}: {e}") from None
        return self.read_param(name)

    def unanswered_cause(self) -> str:
        """MAVSDK hands over no frame's signature flags: this link knows of no cause."""
        return ""

    # -- internals -------------------------------------------------------------------------------

    def _plugin(self, name: str) -> Any:
        plugin = self._plugins.get(name)
        if plugin is None:
            raise LinkError("MAVSDK link is not connected")
        return plugin

    def _on_message(self, msg: Any, _user_data: Any) -> None:
        """mavlink_direct callback (MAVSDK's thread): fold one message into the snapshot."""
        now = time.monotonic()
        if msg.system_id != self.sysid:
            return
        if self._on_raw is not None:  # with its sender: the log tools read the autopilot's
            self._on_raw("in", now, (f'{{"{msg.message_name}":{msg.fields_json},"source":'
                                     f'[{msg.system_id},{msg.component_id}]}}').encode())
        name = msg.message_name
        if msg.component_id != MAV_COMP_ID_AUTOPILOT1 and name != "STATUSTEXT":
            return  # another component of the vehicle, as in the pymavlink backend
        f = json.loads(msg.fields_json)
        with self._lock:
            tel = self._telemetry
            if name == "HEARTBEAT":
                tel = dataclasses.replace(
                    tel,
                    heartbeat_s=now,
                    armed=bool(f["base_mode"] & MAV_MODE_FLAG_SAFETY_ARMED),
                    custom_mode=int(f["custom_mode"]),
                    system_status=int(f["system_status"]),
                )
            elif name == "LOCAL_POSITION_NED":
                tel = dataclasses.replace(
                    tel,
                    local_position_s=now,
                    position_enu_m=frames.ned_to_enu((f["x"], f["y"], f["z"])),
                    velocity_enu_mps=frames.ned_to_enu((f["vx"], f["vy"], f["vz"])),
                )
            elif name == "ATTITUDE_QUATERNION":
                tel = dataclasses.replace(
                    tel,
                    attitude_s=now,
                    attitude_q_enu_flu=frames.q_ned_frd_to_enu_flu(
                        (float(f["q1"]), float(f["q2"]), float(f["q3"]), float(f["q4"]))
                    ),
                )
            elif name == "EXTENDED_SYS_STATE":
                tel = dataclasses.replace(tel, landed_state=int(f["landed_state"]))
            elif name == "SYS_STATUS":
                tel = dataclasses.replace(
                    tel, battery_remaining_pct=battery_remaining_pct(int(f["battery_remaining"]))
                )
            elif name == "ATTITUDE_TARGET" and len(f["q"]) == 4:
                w, x, y, z = (float(c) for c in f["q"])
                thrust = float(f["thrust"])
                tel = self._echo.fold(tel, (w, x, y, z), thrust, self.commanding_mode, now)
            elif name == "STATUSTEXT":
                text = str(f.get("text", ""))
                self._texts = [*self._texts[-19:], text]
                tel = dataclasses.replace(tel, statustexts=tuple(self._texts))
                if self._on_statustext is not None:
                    self._on_statustext(text)
            self._telemetry = tel
