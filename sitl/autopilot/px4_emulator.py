"""The emulated PX4: an `EmulatedAutopilot` with PX4's rules.

Behaviour follows upstream PX4's source: Commander's arming
and mode rules, the offboard proof-of-life and loss failsafe, mavlink_receiver's
SET_ATTITUDE_TARGET reading, EKF2's choice of what to fuse, PX4's stream rates, PING and the
telemetry only PX4 sends. Departures are listed in docs/sitl-process.md.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from sitl.autopilot import ned, px4_outer_loop
from sitl.autopilot.attitude_control import Command
from sitl.autopilot.battery import Battery
from sitl.autopilot.emulated_autopilot import (
    EmulatedAutopilot,
    EmulatorCounters,
    pose_position_ned_m,
)
from sitl.autopilot.mav_enums import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_FLIGHT_TERMINATION,
    MAV_STATE_STANDBY,
)
from sitl.autopilot.mavlink_endpoint import (
    LINK_API,
    LINK_GCS,
    MAVLINK_MSG_ID_PROTOCOL_VERSION,
    ProtocolVersionMessage,
    int_param,
    message_name,
)
from sitl.autopilot.ned import Quat, Vec3
from sitl.autopilot.px4_estimator import (
    VisionRejectedError,
    check_odometry_type,
    in_fusion_window,
    odometry_position_ned,
)
from sitl.autopilot.px4_modes import Mode, mode_from_base_flags, mode_from_px4
from sitl.autopilot.px4_params import ParamTable
from sitl.autopilot.px4_streams import NORMAL_RATES_HZ, ONBOARD_RATES_HZ
from sitl.autopilot.px4_timesync import Timesync

FORCE_MAGIC = 21196
MULTICOPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15})
# SET_ATTITUDE_TARGET type_mask bits.
ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE = 1, 2, 4
THRUST_BODY_SET, THROTTLE_IGNORE, ATTITUDE_IGNORE = 32, 64, 128
# SET_POSITION_TARGET_LOCAL_NED: position ignore bits and accepted frames.
POSITION_IGNORE = 1 | 2 | 4
POSITION_FRAMES = frozenset({mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED})
# The hover-thrust estimate's time constant: PX4's estimator (MPC_USE_HTE) settles within
# seconds of steady flight.
HOVER_THRUST_TAU_S = 2.0
# EKF2_EVP_GATE's default (PX4's parameter reference, params_external_vision.yaml): the vision
# position's innovation gate, in standard deviations.
EVP_GATE_SD = 5.0
# Land detector hysteresis (PX4's LNDMC_TRIG_TIME is 1 s for "landed").
TAKEOFF_TRIGGER_S, LAND_TRIGGER_S = 0.3, 1.0
# Modes that hold the position (or height) the vehicle is at when they come into effect.
HOLD_MODES = (Mode.AUTO_LOITER, Mode.POSCTL, Mode.ALTCTL)
# COM_OBL_RC_ACT: the fallback modes, and the two actions that end the flight instead.
OFFBOARD_LOSS_MODES = {0: Mode.POSCTL, 1: Mode.ALTCTL, 2: Mode.STABILIZED, 3: Mode.AUTO_RTL,
                       4: Mode.AUTO_LAND, 5: Mode.AUTO_LOITER}
OBL_TERMINATE, OBL_DISARM = 6, 7


@dataclass
class Px4Counters(EmulatorCounters):
    """Besides the shared counts: vision poses timed outside EKF2's fusion window."""

    mistimed_poses: int = 0


@dataclass(frozen=True)
class _Setpoint:
    kind: str  # "attitude" | "rates" | "position"
    command: Command | None
    position_ned_m: Vec3 | None
    yaw_rad: float


class Px4Emulator(EmulatedAutopilot):
    """One vehicle's emulated PX4 (system id `MAV_SYS_ID`, component `MAV_COMP_ID`)."""

    PARAM_REJECTED_TEXT = "param set rejected"
    ACKS_ON_EVERY_LINK = True  # vehicle_command_ack goes out on every MAVLink instance
    BROADCAST_COMMANDS = frozenset(
        {mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mav.MAV_CMD_REQUEST_PROTOCOL_VERSION}
    )
    SET_MODE_ACK_COMMAND = mav.MAV_CMD_DO_SET_MODE  # SET_MODE is converted into that command
    REQUEST_REFUSED = MAV_RESULT_DENIED
    # PX4's mavlink module sends PROTOCOL_VERSION on request (MAV_CMD_REQUEST_MESSAGE 300 or
    # the legacy MAV_CMD_REQUEST_PROTOCOL_VERSION), from no stream.
    ON_REQUEST = frozenset({"AUTOPILOT_VERSION", "PROTOCOL_VERSION"})
    LAND_MODE = Mode.AUTO_LAND
    SYS_STATUS_EXTENSION = mav.MAV_SYS_STATUS_EXTENSION_USED
    BATTERY_FUNCTION = mav.MAV_BATTERY_FUNCTION_ALL
    BATTERY_TYPE = mav.MAV_BATTERY_TYPE_LIPO
    BATTERY_TEMPERATURE_CDEGC = 2500
    CAPABILITIES = (
        mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    )
    FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 release
    MIDDLEWARE_SW_VERSION = FLIGHT_SW_VERSION
    UID_BASE = 0x5349544C00000000  # PX4 SITL: uid offset by the system id

    counters: Px4Counters
    mode: Mode  # in effect (nav_state): the user's, or a failsafe's fallback
    user_mode: Mode  # the mode last commanded (PX4's user_intended_mode)

    def __init__(
        self, params: ParamTable, boot_s: float, battery: Battery | None = None
    ) -> None:
        super().__init__(
            params, params.get_int("MAV_SYS_ID"), params.get_int("MAV_COMP_ID"), boot_s,
            {LINK_API: ONBOARD_RATES_HZ, LINK_GCS: NORMAL_RATES_HZ}, Px4Counters(),
            battery or Battery(),
        )
        self.timesync = {LINK_API: Timesync(), LINK_GCS: Timesync()}  # one per MAVLink link
        self.user_mode = self.mode = Mode.AUTO_LOITER
        self.terminated = False
        self.on_ground = True  # the land detector's state
        self._contact = True
        self._contact_since_s = boot_s
        self._armed_at_s = 0.0
        self._landed_since_s = boot_s
        self._took_off = False
        self._signal_at_s = -math.inf
        self._offboard_lost = False
        self._setpoint: _Setpoint | None = None
        self._hold_ned_m: Vec3 | None = None
        self._velocity_loop = px4_outer_loop.VelocityController(px4_outer_loop.PositionGains())
        self.hover_thrust = params["MPC_THR_HOVER"]  # the outer loop's, estimated in flight
        self._outer_command: Command | None = None
        self._ping_seq = 0
        self._apply_params()
        self._handlers.update({
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target,
            "PING": self._on_ping,
        })

    def _apply_params(self) -> None:
        """Parameters the emulation reads outside the parameter table: EKF2_NOAID_TOUT (µs),
        how long EKF2 dead-reckons without aiding before the horizontal position is invalid
        (and LOCAL_POSITION_NED stops)."""
        self.estimator.aid_timeout_s = self.params["EKF2_NOAID_TOUT"] * 1e-6

    def _on_param_set(self, m: Any, link: int) -> None:
        super()._on_param_set(m, link)
        self._apply_params()

    # ---- Commander's timers ---------------------------------------------------------------------

    def _advance(self, now_s: float, dt_s: float, on_ground: bool, position_valid: bool) -> None:
        """Land detector, auto-disarm, offboard-loss and position failsafes, the outer loop.

        The land detector changes state only once the contact sense has held for
        TAKEOFF_TRIGGER_S (in air) or LAND_TRIGGER_S (landed), as PX4's hysteresis.
        """
        if on_ground != self._contact:
            self._contact, self._contact_since_s = on_ground, now_s
        held = now_s - self._contact_since_s
        trigger = LAND_TRIGGER_S if on_ground else TAKEOFF_TRIGGER_S
        if on_ground != self.on_ground and held >= trigger:
            self.on_ground = on_ground
            self._landed_since_s = now_s
        if self.armed:
            if not self.on_ground:
                self._took_off = True
            self._check_auto_disarm(now_s)
        self._update_failsafe(position_valid)
        self._estimate_hover_thrust(dt_s)
        self._run_outer_loop(dt_s)

    def _estimate_hover_thrust(self, dt_s: float) -> None:
        """PX4's hover-thrust estimator (MPC_USE_HTE, on by default) in any mode while flying:
        the vertical part of the collective thrust, low-passed (a carried load shows in it);
        MPC_THR_HOVER on the ground or with the estimator off. The outer loop hovers on it, so
        a mode taking over from offboard starts from the thrust the vehicle flies with."""
        if not self.params["MPC_USE_HTE"] or self.on_ground or not self.armed:
            self.hover_thrust = self.params["MPC_THR_HOVER"]
            return
        ins, command = self.estimator.inertial, self.command()
        if ins is None or command is None:  # a mode just taken over: its loop starts next update
            return
        x, y = ins.q_ned_frd[1], ins.q_ned_frd[2]
        vertical = command.collective * (1.0 - 2.0 * (x * x + y * y))  # × cos(tilt)
        self.hover_thrust += (vertical - self.hover_thrust) * min(1.0, dt_s / HOVER_THRUST_TAU_S)

    # ---- output to the inner loop ---------------------------------------------------------------

    def command(self) -> Command | None:
        """The setpoint the attitude controller tracks now; None when the motors are off.

        An offboard attitude/rate setpoint is passed through as received; otherwise the
        emulator's own outer loop's latest output (computed in `update`).
        """
        if not self.armed or self.estimator.inertial is None:
            return None
        sp = self._setpoint
        if self.mode is Mode.OFFBOARD and sp is not None and sp.command is not None:
            return sp.command
        return self._outer_command

    def _run_outer_loop(self, dt_s: float) -> None:
        """HOLD/POSCTL/OFFBOARD-position: position hold; ALTCTL: height hold, level;
        LAND (and RTL/STABILIZED, which descend here): down at MPC_LAND_SPEED. Idle, and reset,
        while offboard attitude setpoints fly the vehicle (PX4's position controller is off
        then: nothing winds up for the mode that takes over)."""
        ins = self.estimator.inertial
        sp = self._setpoint
        offboard_attitude = self.mode is Mode.OFFBOARD and sp is not None and sp.command is not None
        if not self.armed or ins is None or offboard_attitude:
            self._velocity_loop.reset()
            self._outer_command = None
            return
        position = self.estimator.position_ned_m
        yaw = ned.euler_from_quat(ins.q_ned_frd)[2]
        gains = self._velocity_loop.gains
        if self.mode is Mode.OFFBOARD and sp is not None and sp.position_ned_m is not None:
            yaw = sp.yaw_rad
            velocity_sp = px4_outer_loop.velocity_for_position(sp.position_ned_m, position, gains)
        elif self.mode in (Mode.AUTO_LAND, Mode.AUTO_RTL, Mode.STABILIZED, Mode.MANUAL):
            velocity_sp = (0.0, 0.0, self.params["MPC_LAND_SPEED"])
            if self._hold_ned_m is not None and self.estimator.position_valid(self._now_s):
                target = (self._hold_ned_m[0], self._hold_ned_m[1], position[2])
                vx, vy, _ = px4_outer_loop.velocity_for_position(target, position, gains)
                velocity_sp = (vx, vy, velocity_sp[2])
        elif self.mode is Mode.ALTCTL or self._hold_ned_m is None:
            target_down = self._hold_ned_m[2] if self._hold_ned_m is not None else position[2]
            _, _, vz = px4_outer_loop.velocity_for_position(
                (position[0], position[1], target_down), position, gains
            )
            velocity_sp = (0.0, 0.0, vz)
        else:
            velocity_sp = px4_outer_loop.velocity_for_position(self._hold_ned_m, position, gains)
        if self.on_ground and velocity_sp[2] > 0.0:
            self._velocity_loop.reset()  # landed and descending: idle, no integral wind-up
            self._outer_command = Command(ins.q_ned_frd, None, (0.0, 0.0, 0.0))
            return
        q, thrust = self._velocity_loop.update(
            dt_s, velocity_sp, ins.velocity_ned_m_s, yaw, self.hover_thrust,
            math.radians(self.params["MPC_TILTMAX_AIR"]),
        )
        self._outer_command = Command(q, None, (0.0, 0.0, -thrust))

    # ---- commands -------------------------------------------------------------------------------

    def _autopilot_command(self, command: int, p: tuple[float, ...], link: int) -> int | None:
        if command == mav.MAV_CMD_DO_SET_MODE:
            return self._set_mode(int_param(p[0]), int_param(p[1]), int_param(p[2]))
        if command == mav.MAV_CMD_NAV_LAND:
            return self._command_mode(Mode.AUTO_LAND)
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self._get_message_interval(int_param(p[0]), link)
        if command == mav.MAV_CMD_GET_HOME_POSITION:
            return self._request_message(mav.MAVLINK_MSG_ID_HOME_POSITION, link)
        if command == mav.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            return self._request_message(MAVLINK_MSG_ID_PROTOCOL_VERSION, link)
        return MAV_RESULT_UNSUPPORTED

    def _arm_disarm(self, p1: float, p2: float) -> int | None:
        forced = math.isfinite(p2) and round(p2) == FORCE_MAGIC  # MAVSDK sends p2 = NaN
        if math.isfinite(p1) and round(p1) == 1:
            # MAVLink arming is always external: checks run even when forced (upstream ~v1.15+).
            return self._arm()
        if math.isfinite(p1) and round(p1) == 0:
            return self._disarm(forced)
        return None  # PX4 leaves a malformed p1 unacknowledged

    def _arm(self) -> int:
        if self.armed:
            return MAV_RESULT_ACCEPTED
        reason = self._prearm_failure()
        if reason is not None:
            self._statustext(mav.MAV_SEVERITY_CRITICAL, f"Arming denied: {reason}")
            return MAV_RESULT_TEMPORARILY_REJECTED
        self.armed = True
        self.terminated = False
        self._armed_at_s = self._now_s
        self._landed_since_s = self._now_s
        self._took_off = False
        self._set_home()
        self._hold_ned_m = self.estimator.position_ned_m
        self._statustext(mav.MAV_SEVERITY_INFO, "Armed by external command")
        return MAV_RESULT_ACCEPTED

    def _prearm_failure(self) -> str | None:
        if self.estimator.inertial is None:
            return "sensors not ready"
        if not self.estimator.position_valid(self._now_s):
            return "no vision pose fused"
        if self.mode is Mode.OFFBOARD and not self._signal_fresh():
            return "no offboard signal"
        return None

    def _disarm(self, forced: bool) -> int:
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.on_ground and not forced:
            self._statustext(mav.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return MAV_RESULT_TEMPORARILY_REJECTED
        self._do_disarm("Disarmed by external command")
        return MAV_RESULT_ACCEPTED

    def _set_mode_encoded(self, base_mode: int, custom_mode: int) -> int:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return self._set_mode(base_mode, main, sub)

    def _set_mode(self, base_mode: int, main_mode: int, sub_mode: int) -> int:
        if base_mode & 1:
            target = mode_from_px4(main_mode, sub_mode)
            if target is None:
                return MAV_RESULT_ACCEPTED  # PX4: an unknown main mode is a no-op
        else:
            target = mode_from_base_flags(base_mode)
            if target is None:
                return MAV_RESULT_ACCEPTED
        return self._command_mode(target)

    def _command_mode(self, target: Mode) -> int:
        """A commanded mode change, refused as PX4's mode requirements refuse it: OFFBOARD
        without a fresh setpoint stream; the position modes, and Land (its relaxed local
        position), without a valid position (the fail-safe fallbacks still descend)."""
        if target is Mode.OFFBOARD and not self._signal_fresh():
            self._statustext(
                mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available"
            )
            return MAV_RESULT_TEMPORARILY_REJECTED
        if target.needs_position_when_commanded and not self.estimator.position_valid(self._now_s):
            self._statustext(
                mav.MAV_SEVERITY_CRITICAL,
                f"Switching to {target.name} denied: no position estimate",
            )
            return MAV_RESULT_TEMPORARILY_REJECTED
        self._switch(target)
        return MAV_RESULT_ACCEPTED

    def _switch(self, mode: Mode) -> None:
        """A commanded mode change: the user's mode, in effect at once (the next update
        re-evaluates the failsafes for it)."""
        self.user_mode = mode
        self._take_mode(mode)
        self.failsafe = False

    def _take_mode(self, mode: Mode) -> None:
        if mode is not self.mode and mode in HOLD_MODES:
            self._hold_ned_m = self.estimator.position_ned_m
        self.mode = mode

    def _message_interval_refused(self, p: tuple[float, ...]) -> bool:
        """PX4 fails a request with p3, p4 or p7 non-zero (HEARTBEAT fails as no stream)."""
        return any(v != 0.0 for v in (p[2], p[3], p[6]) if math.isfinite(v))

    def _get_message_interval(self, msg_id: int, link: int) -> int:
        name = message_name(msg_id)
        if name is None:
            return MAV_RESULT_FAILED
        schedule = self.streams[link]
        interval = 1_000_000 if name == "HEARTBEAT" else schedule.interval_us(name)
        if name != "HEARTBEAT" and not schedule.known(name):
            interval = 0
        self._out.append((mav.MAVLink_message_interval_message(msg_id, interval), link))
        return MAV_RESULT_ACCEPTED

    # ---- setpoints ------------------------------------------------------------------------------

    def _on_set_attitude_target(self, m: Any, link: int) -> None:
        if not self.params.get_int("MAV_FWDEXTSP") or not self._targets_me(m, allow_sys0=True):
            return
        mask = m.type_mask
        yaw_rate = 0.0 if mask & YAW_RATE_IGNORE else float(m.body_yaw_rate)
        if not mask & ATTITUDE_IGNORE:
            if mask & THRUST_BODY_SET:
                thrust_body = _thrust_body_extension(m)
            elif mask & THROTTLE_IGNORE:
                thrust_body = (0.0, 0.0, 0.0)
            else:
                thrust_body = self._fill_thrust(m.thrust)
            q = tuple(float(c) for c in m.q)
            norm = math.sqrt(sum(c * c for c in q))
            # Not a rotation (e.g. all zeros): PX4's controller would misbehave.
            if not _finite(*q, yaw_rate, *thrust_body) or norm < 0.5:
                self.counters.rejected_setpoints += 1
                return
            cmd = Command((q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm), None, thrust_body)
            self._offboard_signal(_Setpoint("attitude", cmd, None, 0.0))
        elif not mask & ROLL_RATE_IGNORE and not mask & PITCH_RATE_IGNORE:
            thrust = (0.0, 0.0, 0.0) if mask & THROTTLE_IGNORE else self._fill_thrust(m.thrust)
            rates = (float(m.body_roll_rate), float(m.body_pitch_rate), yaw_rate)
            if not _finite(*rates, *thrust):
                self.counters.rejected_setpoints += 1
                return
            self._offboard_signal(_Setpoint("rates", Command(None, rates, thrust), None, 0.0))
        # else: neither attitude nor roll+pitch rates: nothing published, not even proof of life

    def _fill_thrust(self, thrust: float) -> Vec3:
        """mavlink_receiver's fill_thrust: switches on the MAV_TYPE parameter."""
        mav_type = self.params.get_int("MAV_TYPE")
        if mav_type in MULTICOPTER_TYPES:
            return (0.0, 0.0, -thrust)
        if mav_type == 0:
            return (0.0, 0.0, 0.0)  # MAV_TYPE_GENERIC fills nothing
        return (thrust, 0.0, 0.0)

    def _on_set_position_target(self, m: Any, link: int) -> None:
        if not self.params.get_int("MAV_FWDEXTSP") or not self._targets_me(m, allow_sys0=True):
            return
        if m.coordinate_frame not in POSITION_FRAMES or m.type_mask & POSITION_IGNORE:
            self.counters.rejected_setpoints += 1
            return
        target = (float(m.x), float(m.y), float(m.z))
        if not _finite(*target):
            self.counters.rejected_setpoints += 1
            return
        yaw = float(m.yaw) if math.isfinite(m.yaw) else 0.0
        self._offboard_signal(_Setpoint("position", None, target, yaw))

    def _offboard_signal(self, sp: _Setpoint) -> None:
        """Proof of life in any mode; the setpoint is acted on only in OFFBOARD."""
        self._signal_at_s = self._now_s
        self._setpoint = sp

    def _signal_fresh(self) -> bool:
        """offboardCheck: the latest setpoint is recent, and a position one has a valid local
        position to act on."""
        sp = self._setpoint
        position_sp = sp is not None and sp.kind == "position"
        if position_sp and not self.estimator.position_valid(self._now_s):
            return False
        return self._now_s - self._signal_at_s <= self.params["COM_OF_LOSS_T"]

    # ---- failsafes and auto-disarm --------------------------------------------------------------

    def _update_failsafe(self, position_valid: bool) -> None:
        """Re-evaluated every update, as PX4's checkModeFallback: a fallback replaces the user's
        mode only while its condition holds, so the user's mode (OFFBOARD) returns once the
        setpoints resume or the position comes back. Terminate and Disarm act once, when the
        offboard signal is lost, and end the flight (a Land ends it with the auto-disarm).
        COM_OBL_RC_ACT is read only while the signal is lost, and then on every update, so a
        PARAM_SET takes effect as in PX4."""
        lost = self.user_mode is Mode.OFFBOARD and not self._signal_fresh()
        action = self.params.get_int("COM_OBL_RC_ACT") if lost else None
        if action is not None and not self._offboard_lost and self.armed:
            if action == OBL_DISARM:
                self._statustext(mav.MAV_SEVERITY_CRITICAL, "Failsafe: offboard lost, disarming")
                self._do_disarm("Disarmed by failsafe")
            elif action == OBL_TERMINATE:
                self._statustext(mav.MAV_SEVERITY_EMERGENCY, "Failsafe: offboard lost, terminating")
                self.terminated = True
                self._do_disarm("Flight termination")
        self._offboard_lost = lost
        fallback = self._fallback(action, position_valid)
        self.failsafe = fallback is not None and self.armed
        if fallback is None:
            self._take_mode(self.user_mode)
        elif fallback[0] is not self.mode:
            self._enter_failsafe(*fallback)

    def _fallback(self, offboard_loss_action: int | None, position_valid: bool
                  ) -> tuple[Mode, str] | None:
        """The mode that replaces the user's now, and why; None when none does.
        `offboard_loss_action` is COM_OBL_RC_ACT while the offboard signal is lost, else None."""
        if offboard_loss_action is not None:
            target = OFFBOARD_LOSS_MODES.get(offboard_loss_action)
            if target is None:
                return None  # Terminate, Disarm: no mode to fall back to
            if target.needs_position and not position_valid:
                target = Mode.AUTO_LAND  # position fallback without a position: descend
            return target, "no offboard signal"
        if self.armed and self.user_mode.needs_position and not position_valid:
            return Mode.AUTO_LAND, "no valid position estimate"
        return None

    def _enter_failsafe(self, target: Mode, reason: str) -> None:
        if target is Mode.AUTO_LAND:
            self._hold_ned_m = self.estimator.position_ned_m  # lands where it is
        self._take_mode(target)
        self._statustext(
            mav.MAV_SEVERITY_CRITICAL, f"Failsafe activated: {reason}, switching to {target.name}"
        )

    def _check_auto_disarm(self, now_s: float) -> None:
        if not self.on_ground:
            return
        landed_for = now_s - self._landed_since_s
        if self._took_off:
            limit = self.params["COM_DISARM_LAND"]
            text = "Disarmed by landing"
        else:
            limit = self.params["COM_DISARM_PRFLT"]
            landed_for = now_s - self._armed_at_s
            text = "Disarmed by auto preflight disarming"
        if limit > 0 and landed_for > limit:
            self._do_disarm(text)

    # ---- mocap ingestion ------------------------------------------------------------------------

    def _on_odometry(self, m: Any, link: int) -> None:
        try:
            check_odometry_type(m.estimator_type)
            position = odometry_position_ned(m.frame_id, m.x, m.y, m.z)
        except VisionRejectedError as e:
            self._warning(str(e))
            return
        self._fuse_at(position, int(m.time_usec), link, m.reset_counter)

    def _on_vision_position(self, m: Any, link: int) -> None:
        self._fuse_at(pose_position_ned_m(m), int(m.usec), link, m.reset_counter)

    def _on_att_pos_mocap(self, m: Any, link: int) -> None:
        self._warning(
            "ATT_POS_MOCAP is not fused by EKF2: send VISION_POSITION_ESTIMATE or ODOMETRY"
        )

    def _fuse_at(
        self, position_ned_m: Vec3, stamp_us: int, link: int, reset_counter: int
    ) -> None:
        """EKF2 takes the sample, stamped `stamp_us` by its sender on `link`, at `sync_stamp` of
        that stamp; outside its fusion window it is not fused (and counted)."""
        sample_us = self.timesync[link].sync_stamp_us(stamp_us, self._boot_us())
        if not in_fusion_window(self.boot_s + sample_us * 1e-6, self._now_s):
            self.counters.mistimed_poses += 1
            return
        self._fuse(position_ned_m, reset_counter)

    def _fuse(self, position_ned_m: Vec3, reset_counter: int) -> None:
        """EKF2_EV_CTRL says which axes of the pose are fused. The gate: EKF2_EVP_GATE's SDs of
        EKF2_EVP_NOISE (EKF2_EV_NOISE_MD 0 takes the message's variance with the parameter as
        its floor; the companion sends it unknown, and the emulator does not read it)."""
        try:
            self.estimator.fuse_position(
                self._now_s, position_ned_m, self.params.get_int("EKF2_EV_CTRL"), reset_counter,
                EVP_GATE_SD * self.params["EKF2_EVP_NOISE"],
            )
        except VisionRejectedError as e:
            self._warning(str(e))

    # ---- ping, timesync -------------------------------------------------------------------------

    def _on_ping(self, m: Any, link: int) -> None:
        if m.target_system == 0 and m.target_component == 0:
            reply = mav.MAVLink_ping_message(
                m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()
            )
            self._out.append((reply, link))

    def _on_timesync(self, m: Any, link: int) -> None:
        """Requests are answered; a reply (tc1 > 0) feeds that link's offset (the round-trip
        check leaves out replies to requests it did not send just now)."""
        super()._on_timesync(m, link)
        if m.tc1 > 0:
            self.timesync[link].reply(self._boot_us(), m.tc1, m.ts1)

    # ---- telemetry builders ---------------------------------------------------------------------

    def _landed(self) -> bool:
        return self.on_ground

    def system_status(self) -> int:
        if self.terminated:
            return MAV_STATE_FLIGHT_TERMINATION
        if not self.armed:
            return MAV_STATE_STANDBY
        return MAV_STATE_CRITICAL if self.failsafe else MAV_STATE_ACTIVE

    def _msg_protocol_version(self) -> Any:
        """As PX4's `send_protocol_version`: version = the link's protocol × 100 (200: the
        emulator speaks MAVLink 2 only), min 100, max 200; the hashes left zero (PX4 leaves the
        spec's so, and fills the library's from its build)."""
        return ProtocolVersionMessage(200, 100, 200)

    def _msg_heartbeat(self) -> Any:
        mode = Mode.MANUAL if self.terminated else self.mode
        return mav.MAVLink_heartbeat_message(
            self.params.get_int("MAV_TYPE"), mav.MAV_AUTOPILOT_PX4, mode.base_mode(self.armed),
            mode.custom_mode, self.system_status(), 3,
        )

    def _msg_highres_imu(self) -> Any:
        ins = self._ins()
        return mav.MAVLink_highres_imu_message(
            self._boot_us(), 0.0, 0.0, -px4_outer_loop.G_M_S2, *ins.rates_frd_rad_s,
            0.2, 0.0, 0.4, 1013.25, 0.0, -ins.baro_down_m, 25.0, 0x1FFF, 0,
        )

    def _msg_odometry(self) -> Any:
        ins, p = self._ins(), self.estimator.position_ned_m
        nan21 = [math.nan] * 21
        pose_cov, vel_cov = list(nan21), list(nan21)
        for i in (0, 6, 11, 15, 18, 20):
            pose_cov[i] = vel_cov[i] = 0.01
        v_body = ned.rotate(_conj(ins.q_ned_frd), ins.velocity_ned_m_s)
        return mav.MAVLink_odometry_message(
            self._boot_us(), mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, *p,
            list(ins.q_ned_frd), *v_body, *ins.rates_frd_rad_s, pose_cov, vel_cov, 0,
            mav.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100,
        )

    def _msg_altitude(self) -> Any:
        ins, down = self._ins(), self.estimator.position_ned_m[2]
        home_down = self._home_ned_m[2] if self._home_ned_m is not None else 0.0
        return mav.MAVLink_altitude_message(
            self._boot_us(), -ins.baro_down_m, -ins.baro_down_m, -down, home_down - down,
            math.nan, math.nan,
        )

    def _msg_attitude_target(self) -> Any:
        cmd = self.command() or Command((1.0, 0.0, 0.0, 0.0), None, (0.0, 0.0, 0.0))
        q = cmd.q_ned_frd or self._ins().q_ned_frd
        rates = cmd.rates_frd_rad_s or (0.0, 0.0, 0.0)
        thrust = math.sqrt(sum(c * c for c in cmd.thrust_body))
        return mav.MAVLink_attitude_target_message(self._boot_ms(), 0, list(q), *rates, thrust)

    def _msg_home_position(self) -> Any:
        home = self._home_ned_m or (0.0, 0.0, 0.0)
        return mav.MAVLink_home_position_message(
            0, 0, 0, *home, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self._boot_us()
        )

    def _msg_estimator_status(self) -> Any:
        valid = self.estimator.position_valid(self._now_s)
        flags = mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_HORIZ | mav.ESTIMATOR_VELOCITY_VERT
        if valid:
            flags |= mav.ESTIMATOR_POS_HORIZ_REL | mav.ESTIMATOR_POS_VERT_ABS
        return mav.MAVLink_estimator_status_message(
            self._boot_us(), flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.05, 0.05
        )

    def _msg_timesync(self) -> Any:
        return mav.MAVLink_timesync_message(0, self._boot_ns())

    def _msg_ping(self) -> Any:
        self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
        return mav.MAVLink_ping_message(self._boot_us(), self._ping_seq, 0, 0)


def _thrust_body_extension(m: Any) -> Vec3:
    """SET_ATTITUDE_TARGET's `thrust_body` extension read from the wire payload (offset 39).

    The pymavlink dialect used here predates the extension, so its decoder drops those bytes.
    MAVLink 2 trims trailing zero bytes, hence the padding; a MAVLink 1 frame carries none.
    """
    frame = bytes(m.get_msgbuf())
    if frame[0] != mav.PROTOCOL_MARKER_V2:
        return (0.0, 0.0, 0.0)
    payload = frame[10 : 10 + frame[1]].ljust(51, b"\0")
    x, y, z = struct.unpack_from("<3f", payload, 39)
    return (x, y, z)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])
