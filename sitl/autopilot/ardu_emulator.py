"""The emulated ArduCopter: an `EmulatedAutopilot` with ArduCopter's rules.

The same interface as `Px4Emulator`, so the SITL process runs either per vehicle. Behaviour follows
upstream ArduCopter's source: mode numbers and
base_mode, DO_SET_MODE / SET_MODE answered ACCEPTED or FAILED, arming with the force magic values,
GUIDED / GUIDED_NOGPS reading SET_ATTITUDE_TARGET (`handle_message_set_attitude_target`,
`ModeGuided::set_angle`, `angle_control_run`: thrust as thrust only with GUID_OPTIONS bit 3, else a
climb rate around 0.5; level and zero climb rate after GUID_TIMEOUT), ExternalNav pose ingestion
(VISO_TYPE, EK3 sources, ODOMETRY only in LOCAL_FRD / BODY_FRD), LAND and the land detector, the
GCS fail-safe on SYSID_MYGCS's heartbeats (`failsafe_gcs_check`), SRn_* stream rates and
SET_MESSAGE_INTERVAL. Departures are listed in docs/sitl-process.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from sitl.autopilot import ned
from sitl.autopilot.ardu_modes import Mode, base_mode, mode_from_number
from sitl.autopilot.ardu_params import EXTERNAL_NAV, STREAM_GROUPS
from sitl.autopilot.attitude_control import Command
from sitl.autopilot.battery import Battery
from sitl.autopilot.emulated_autopilot import (
    EmulatedAutopilot,
    EmulatorCounters,
    pose_position_ned_m,
)
from sitl.autopilot.mav_enums import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
)
from sitl.autopilot.mavlink_endpoint import LINK_API, LINK_GCS, int_param
from sitl.autopilot.ned import Quat, Vec3
from sitl.autopilot.px4_estimator import InertialSample, VisionRejectedError
from sitl.autopilot.px4_outer_loop import PositionGains, VelocityController, velocity_for_position
from sitl.autopilot.px4_params import ParamTable

FORCE_ARM_MAGIC, FORCE_DISARM_MAGIC = 2989, 21196
THRUST_AS_THRUST = 8  # GUID_OPTIONS bit 3, SetAttitudeTarget_ThrustAsThrust
THROTTLE_IGNORE, ATTITUDE_IGNORE = 64, 128
RATE_IGNORE_BITS = (1, 2, 4)
UNIT_QUATERNION_TOLERANCE = 1e-3  # Quaternion::is_unit_length on the squared norm
FRAME_LOCAL_FRD, FRAME_BODY_FRD = 20, 12
# Land detector: throttle at its lower limit with ground contact for LAND_DETECTOR_TRIGGER_SEC.
LAND_DETECT_S = 1.0
LOW_THROTTLE = 0.1
AIRBORNE_S = 0.3  # no contact this long: no longer landed
# `set_mode_land_with_pause` (a fail-safe's Land): the altitude is held this long before the
# descent (LAND_WITH_DELAY_MS).
LAND_PAUSE_S = 4.0
FS_GCS_LAND = 5  # FS_GCS_ENABLE: always Land
# The ExternalNav position's innovation gate, in standard deviations, and its noise floor, m:
# EK3_POS_I_GATE's default (500, in percent) and VISO_POS_M_NSE's (ArduPilot's parameter
# reference). A pose gated out is reset to once the position has timed out (1 s, the
# estimator's AID_TIMEOUT_S).
POS_I_GATE_SD = 5.0
VISO_POS_M_NSE = 0.2
STREAM_PREFIX = {LINK_API: "SR1_", LINK_GCS: "SR0_"}
ON_REQUEST_ONLY = ("ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "EXTENDED_SYS_STATE")
# REQUEST_DATA_STREAM ids (MAV_DATA_STREAM) of the groups served.
DATA_STREAMS = {2: "EXT_STAT", 6: "POSITION", 10: "EXTRA1", 12: "EXTRA3"}
# ArduCopter's position controller defaults (PSC_POSXY_P, PSC_POSZ_P, PSC_VELXY_P/I, PSC_VELZ_P;
# WPNAV speeds), in the shared cascade's terms.
GAINS = PositionGains(
    xy_p_1_s=1.0, z_p_1_s=1.0, xy_vel_p_1_s=2.0, xy_vel_i_1_s2=1.0, z_vel_p_1_s=5.0,
    z_vel_i_1_s2=2.0, xy_vel_max_m_s=5.0, z_vel_max_up_m_s=2.5, z_vel_max_down_m_s=1.5,
)


@dataclass
class ArduCounters(EmulatorCounters):
    """Besides the shared counts: setpoints outside a guided mode, poses not fused."""

    ignored_not_guided: int = 0
    dropped_poses: int = 0


@dataclass(frozen=True)
class _AngleTarget:
    """GUIDED's angle sub-mode (`guided_angle_state`): attitude or rates, thrust or climb rate."""

    q_ned_frd: Quat | None  # None: rate-only control
    rates_frd_rad_s: Vec3
    thrust: float  # thrust (use_thrust) or climb rate up in m/s
    use_thrust: bool
    at_s: float


class ArduCopterEmulator(EmulatedAutopilot):
    """One vehicle's emulated ArduCopter (system id SYSID_THISMAV, component 1)."""

    PARAM_REJECTED_TEXT = "Param set rejected"
    ACKS_ON_EVERY_LINK = False
    SET_MODE_ACK_COMMAND = mav.MAVLINK_MSG_ID_SET_MODE
    REQUEST_REFUSED = MAV_RESULT_FAILED
    LAND_MODE = Mode.LAND
    SYS_STATUS_EXTENSION = 0
    BATTERY_FUNCTION = mav.MAV_BATTERY_FUNCTION_UNKNOWN
    BATTERY_TYPE = mav.MAV_BATTERY_TYPE_UNKNOWN
    BATTERY_TEMPERATURE_CDEGC = 32767  # INT16_MAX: unknown
    CAPABILITIES = (
        mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | mav.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
        | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    )
    FLIGHT_SW_VERSION = (4 << 24) | (6 << 16) | (0 << 8) | 255  # 4.6.0 official
    MIDDLEWARE_SW_VERSION = 0
    UID_BASE = 0x4150000000000000

    mode: Mode
    counters: ArduCounters

    def __init__(
        self, params: ParamTable, boot_s: float, battery: Battery | None = None
    ) -> None:
        super().__init__(
            params, params.get_int("SYSID_THISMAV"), 1, boot_s,
            {link: _stream_rates(params, link) for link in (LINK_API, LINK_GCS)}, ArduCounters(),
            battery or Battery(),
        )
        self.mode = Mode.STABILIZE
        self.land_complete = True
        self._contact = True
        self._low_contact_since_s: float | None = boot_s
        self._no_contact_since_s: float | None = None
        self._landed_since_s = boot_s
        self._target: _AngleTarget | None = None
        self._hold_ned_m: Vec3 | None = None
        self._loop = VelocityController(GAINS)
        self._outer: Command | None = None
        self._throttle_in = 0.0
        self._gcs_seen_s: float | None = None  # the last heartbeat from SYSID_MYGCS
        self.gcs_failsafe = False
        self._land_pause_until_s = -math.inf
        self._handlers["REQUEST_DATA_STREAM"] = self._on_request_data_stream
        self._handlers["HEARTBEAT"] = self._on_heartbeat

    # ---- timers -------------------------------------------------------------------------------

    def _advance(self, now_s: float, dt_s: float, on_ground: bool, position_valid: bool) -> None:
        """The land detector, auto-disarm, the EKF failsafe, the guided timeout and the
        autopilot's own controllers."""
        self._detect_land(now_s, on_ground)
        if self.armed:
            self._auto_disarm(now_s)
        if self.armed and self.mode.requires_position and not position_valid:
            self.failsafe = True
            self._switch(Mode.LAND)
            self._statustext(mav.MAV_SEVERITY_CRITICAL, "EKF Failsafe: changed to LAND Mode")
        elif self.failsafe and position_valid:
            self.failsafe = False
        self._check_guided_timeout(now_s)
        self._check_gcs_failsafe(now_s)
        self._run_controllers(dt_s)

    def _check_gcs_failsafe(self, now_s: float) -> None:
        """`failsafe_gcs_check`: with FS_GCS_ENABLE set and SYSID_MYGCS heard once, a heartbeat
        silence longer than FS_GCS_TIMEOUT is the GCS fail-safe (once, until heard again)."""
        action = self.params.get_int("FS_GCS_ENABLE")
        seen_s = self._gcs_seen_s
        if action == 0 or seen_s is None:
            return
        if now_s - seen_s <= self.params["FS_GCS_TIMEOUT"]:
            if self.gcs_failsafe:
                self.gcs_failsafe = False
                self._statustext(mav.MAV_SEVERITY_WARNING, "GCS Failsafe Cleared")
            return
        if self.gcs_failsafe:
            return
        self.gcs_failsafe = True
        self._on_gcs_failsafe(action)

    def _on_gcs_failsafe(self, action: int) -> None:
        """`failsafe_gcs_on_event`: nothing disarmed, a disarm on the ground, a landing goes on;
        else FS_GCS_ENABLE 5 lands (after LAND_PAUSE_S) and the other actions try RTL, then
        land (FS_OPTIONS' exceptions are not emulated)."""
        if not self.armed:
            self._statustext(mav.MAV_SEVERITY_WARNING, "GCS Failsafe")
        elif self.land_complete:
            self._statustext(mav.MAV_SEVERITY_WARNING, "GCS Failsafe - Disarming")
            self._do_disarm("Disarming motors: GCS failsafe")
        elif self.mode is Mode.LAND:
            self._statustext(mav.MAV_SEVERITY_WARNING, "GCS Failsafe - Continuing Landing")
        else:
            self._statustext(mav.MAV_SEVERITY_WARNING, "GCS Failsafe")
            if action == FS_GCS_LAND or self._set_mode(Mode.RTL.value) != MAV_RESULT_ACCEPTED:
                self._switch(Mode.LAND)
                self._land_pause_until_s = self._now_s + LAND_PAUSE_S

    def _on_heartbeat(self, m: Any, link: int) -> None:
        """Traffic from "my GCS" (`handle_heartbeat`): what the GCS fail-safe watches."""
        if m.get_srcSystem() == self.params.get_int("SYSID_MYGCS"):
            self._gcs_seen_s = self._now_s

    # ---- output to the inner loop ---------------------------------------------------------------

    def command(self) -> Command | None:
        """The setpoint the attitude controller tracks now; None when the motors are off."""
        if not self.armed or self.estimator.inertial is None:
            return None
        return self._outer

    def _run_controllers(self, dt_s: float) -> None:
        ins = self.estimator.inertial
        if not self.armed or ins is None:
            self._loop.reset()
            self._outer, self._throttle_in = None, 0.0
            return
        target = self._target if self.mode.is_guided else None
        if target is not None:
            self._run_angle(dt_s, target, ins)
            return
        position = self.estimator.position_ned_m
        yaw = ned.euler_from_quat(ins.q_ned_frd)[2]
        v = ins.velocity_ned_m_s
        holding = self._hold_ned_m is not None and self.estimator.position_valid(self._now_s)
        if self.mode.has_manual_throttle:
            self._ground_idle(ins)  # no pilot here: throttle stays at zero
            return
        if self.mode in (Mode.LAND, Mode.RTL):
            pausing = self.mode is Mode.LAND and self._now_s < self._land_pause_until_s
            down = 0.0 if pausing else self.params["LAND_SPEED"] / 100.0
            if self.land_complete or self._contact:
                # Touched down: ground idle, so the land detector (low throttle) confirms it.
                self._ground_idle(ins)
                return
            vx, vy = (0.0, 0.0)
            if holding and self._hold_ned_m is not None:
                target_ned = (self._hold_ned_m[0], self._hold_ned_m[1], position[2])
                vx, vy, _ = velocity_for_position(target_ned, position, GAINS)
            velocity_sp: Vec3 = (vx, vy, down)
        elif holding and self._hold_ned_m is not None and self.mode is not Mode.ALT_HOLD:
            velocity_sp = velocity_for_position(self._hold_ned_m, position, GAINS)
        else:  # ALT_HOLD: zero climb rate; no horizontal error, so no tilt is asked for
            velocity_sp = (v[0], v[1], 0.0)
        if self.land_complete and velocity_sp[2] >= 0.0:
            self._ground_idle(ins)  # landed and not asked to climb: no take-off
            return
        q, thrust = self._loop.update(
            dt_s, velocity_sp, v, yaw, self.params["MOT_THST_HOVER"],
            math.radians(self.params["ANGLE_MAX"] / 100.0),
        )
        self._set_output(q, None, thrust, ins.q_ned_frd)

    def _run_angle(self, dt_s: float, t: _AngleTarget, ins: InertialSample) -> None:
        """`angle_control_run`: the companion's attitude (or rates), thrust or climb rate."""
        positive = t.thrust > 0.0
        if self.land_complete and not positive:
            self._ground_idle(ins)
            return
        if positive:
            self.land_complete = False
        if t.use_thrust:
            thrust = max(0.0, min(1.0, t.thrust))
        else:
            v = ins.velocity_ned_m_s
            speed_up = self.params["WPNAV_SPEED_UP"] / 100.0
            speed_dn = self.params["WPNAV_SPEED_DN"] / 100.0
            climb = max(-speed_dn, min(speed_up, t.thrust))
            yaw = ned.euler_from_quat(ins.q_ned_frd)[2]
            _, thrust = self._loop.update(
                dt_s, (v[0], v[1], -climb), v, yaw, self.params["MOT_THST_HOVER"],
                math.radians(self.params["ANGLE_MAX"] / 100.0),
            )
        self._set_output(t.q_ned_frd, None if t.q_ned_frd else t.rates_frd_rad_s, thrust,
                         ins.q_ned_frd)

    def _set_output(self, q: Quat | None, rates: Vec3 | None, throttle: float,
                    q_meas: Quat) -> None:
        """`set_throttle_out(throttle, apply_angle_boost=true)`: ATC_ANGLE_BOOST divides by the
        cosine of the current tilt (and fades out beyond ~84°)."""
        self._throttle_in = throttle
        if self.params.get_int("ATC_ANGLE_BOOST"):
            cos_tilt = 1.0 - 2.0 * (q_meas[1] ** 2 + q_meas[2] ** 2)
            inverted = max(0.0, min(1.0, 10.0 * cos_tilt))
            throttle = throttle * inverted / max(0.1, min(1.0, cos_tilt))
        self._outer = Command(q, rates, (0.0, 0.0, -max(0.0, min(1.0, throttle))))

    def _ground_idle(self, ins: InertialSample) -> None:
        """`make_safe_ground_handling`: motors at ground idle, no attitude control wind-up."""
        self._loop.reset()
        self._throttle_in = 0.0
        self._outer = Command(ins.q_ned_frd, None, (0.0, 0.0, 0.0))

    def _check_guided_timeout(self, now_s: float) -> None:
        """Level at the target yaw, zero rates and climb rate once GUID_TIMEOUT has passed."""
        t = self._target
        if t is None or now_s - t.at_s <= self.params["GUID_TIMEOUT"]:
            return
        if t.q_ned_frd is not None:
            yaw = ned.euler_from_quat(t.q_ned_frd)[2]
        elif self.estimator.inertial is not None:
            yaw = ned.euler_from_quat(self.estimator.inertial.q_ned_frd)[2]
        else:
            yaw = 0.0
        level = ned.quat_from_euler(0.0, 0.0, yaw)
        if t.q_ned_frd != level or t.use_thrust or t.thrust != 0.0:
            if t.use_thrust:
                self._loop.reset()  # switches to the climb-rate controller
            self._target = _AngleTarget(level, (0.0, 0.0, 0.0), 0.0, False, t.at_s)

    def _detect_land(self, now_s: float, contact: bool) -> None:
        self._contact = contact
        if not self.armed:
            self.land_complete = True
            self._low_contact_since_s = None
            return
        low = contact and self._throttle_in < LOW_THROTTLE
        if not low:
            self._low_contact_since_s = None
        elif self._low_contact_since_s is None:
            self._low_contact_since_s = now_s
        if contact:
            self._no_contact_since_s = None
        elif self._no_contact_since_s is None:
            self._no_contact_since_s = now_s
        if not self.land_complete and self._low_contact_since_s is not None \
                and now_s - self._low_contact_since_s >= LAND_DETECT_S:
            self.land_complete = True
            self._landed_since_s = now_s
        elif self.land_complete and self._no_contact_since_s is not None \
                and now_s - self._no_contact_since_s >= AIRBORNE_S:
            self.land_complete = False

    def _auto_disarm(self, now_s: float) -> None:
        """LAND disarms once landed; otherwise DISARM_DELAY seconds landed (0 = never)."""
        if not self.land_complete:
            return
        if self.mode is Mode.LAND:
            self._do_disarm("Disarming motors: landed")
            return
        delay = self.params["DISARM_DELAY"]
        if delay > 0 and now_s - self._landed_since_s > delay:
            self._do_disarm("Disarming motors: auto disarm")

    # ---- commands -------------------------------------------------------------------------------

    def _autopilot_command(self, command: int, p: tuple[float, ...], link: int) -> int:
        if command == mav.MAV_CMD_DO_SET_MODE:
            return self._set_mode_encoded(int_param(p[0]), int_param(p[1]))
        if command == mav.MAV_CMD_NAV_LAND:
            return self._set_mode(Mode.LAND.value)
        return MAV_RESULT_UNSUPPORTED

    def _arm_disarm(self, p1: float, p2: float) -> int:
        forced_arm = p2 in (FORCE_ARM_MAGIC, FORCE_DISARM_MAGIC)
        if p1 == 1.0:
            return self._arm(checks=not forced_arm)
        if p1 == 0.0:
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if not self.land_complete and p2 != FORCE_DISARM_MAGIC:
                return MAV_RESULT_FAILED  # Copter refuses a disarm it cannot see landed
            self._do_disarm("Disarming motors")
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_UNSUPPORTED

    def _arm(self, checks: bool) -> int:
        if self.armed:
            return MAV_RESULT_ACCEPTED
        reason = self._prearm_failure() if checks else None
        if reason is not None:
            self._statustext(mav.MAV_SEVERITY_CRITICAL, reason)
            return MAV_RESULT_FAILED
        self.armed = True
        self.land_complete = True
        self._landed_since_s = self._now_s
        self._set_home()
        self._hold_ned_m = self.estimator.position_ned_m
        self._statustext(mav.MAV_SEVERITY_INFO, "Arming motors")
        return MAV_RESULT_ACCEPTED

    def _prearm_failure(self) -> str | None:
        if self.estimator.inertial is None:
            return "PreArm: Gyros not healthy"
        if not self.mode.armable:
            return "Arm: Mode not armable"
        if not self.estimator.position_valid(self._now_s):
            return "PreArm: Need Position Estimate"
        return None

    def _set_mode_encoded(self, base_mode: int, custom_mode: int) -> int:
        """`_set_mode_common`: only CUSTOM_MODE_ENABLED requests are honoured."""
        if not base_mode & 1:
            return MAV_RESULT_FAILED
        return self._set_mode(custom_mode)

    def _set_mode(self, number: int) -> int:
        mode = mode_from_number(number)
        if mode is None:
            self._statustext(mav.MAV_SEVERITY_WARNING, f"No such mode {number}")
            return MAV_RESULT_FAILED
        if mode is self.mode:
            return MAV_RESULT_ACCEPTED
        if mode.requires_position and not self.estimator.position_valid(self._now_s):
            self._statustext(
                mav.MAV_SEVERITY_WARNING, f"Mode change to {mode.name} failed: requires position"
            )
            return MAV_RESULT_FAILED
        self._switch(mode)
        return MAV_RESULT_ACCEPTED

    def _switch(self, mode: Mode) -> None:
        self.mode = mode
        self._land_pause_until_s = -math.inf  # only a fail-safe's Land pauses (set after this)
        self._loop.reset()
        self._hold_ned_m = self.estimator.position_ned_m
        self._target = None
        if mode is Mode.GUIDED_NOGPS:
            self._reset_guided()

    def _reset_guided(self) -> None:
        """`mode_guided.init(true)`: GUIDED holds its position, GUIDED_NOGPS starts angle control
        level at the current yaw with zero climb rate (`angle_control_start`)."""
        self._hold_ned_m = self.estimator.position_ned_m
        if self.mode is Mode.GUIDED and self.estimator.position_valid(self._now_s):
            self._target = None
            return
        ins = self.estimator.inertial
        yaw = ned.euler_from_quat(ins.q_ned_frd)[2] if ins is not None else 0.0
        level = ned.quat_from_euler(0.0, 0.0, yaw)
        self._target = _AngleTarget(level, (0.0, 0.0, 0.0), 0.0, False, self._now_s)

    def _on_request_data_stream(self, m: Any, link: int) -> None:
        """The legacy stream request MAVProxy sends: sets an SRn group's rate on this link."""
        if m.target_system != self.sysid:
            return
        groups = DATA_STREAMS.values() if m.req_stream_id == 0 else (
            [DATA_STREAMS[m.req_stream_id]] if m.req_stream_id in DATA_STREAMS else [])
        rate = float(m.req_message_rate) if m.start_stop else 0.0
        for group in groups:
            for name in STREAM_GROUPS[group]:
                self.streams[link].set_rate(name, rate, self._now_s)

    # ---- setpoints ------------------------------------------------------------------------------

    def _on_set_attitude_target(self, m: Any, link: int) -> None:
        """`handle_message_set_attitude_target`; target ids are not checked."""
        if not self.mode.is_guided:
            self.counters.ignored_not_guided += 1
            return
        mask = m.type_mask
        if mask & THROTTLE_IGNORE or not math.isfinite(m.thrust):
            self._reject()
            return
        q: Quat | None = None
        if not mask & ATTITUDE_IGNORE:
            q = (float(m.q[0]), float(m.q[1]), float(m.q[2]), float(m.q[3]))
            norm_sq = sum(c * c for c in q)
            if not abs(norm_sq - 1.0) < UNIT_QUATERNION_TOLERANCE:
                self._reject()
                return
        ignored = [bool(mask & bit) for bit in RATE_IGNORE_BITS]
        rates: Vec3 = (0.0, 0.0, 0.0)
        if not any(ignored):
            rates = (float(m.body_roll_rate), float(m.body_pitch_rate), float(m.body_yaw_rate))
            if not all(math.isfinite(r) for r in rates):
                self._reject()
                return
        elif not all(ignored):
            self._reject()  # a partial rate mask is ill-defined
            return
        use_thrust = bool(self.params.get_int("GUID_OPTIONS") & THRUST_AS_THRUST)
        if use_thrust:
            value = max(-1.0, min(1.0, float(m.thrust)))
        else:
            value = _climb_rate_m_s(
                float(m.thrust), self.params["WPNAV_SPEED_UP"], self.params["WPNAV_SPEED_DN"]
            )
        previous = self._target
        if previous is not None and previous.use_thrust and not use_thrust:
            self._loop.reset()
        self._target = _AngleTarget(q, rates, value, use_thrust, self._now_s)

    def _reject(self) -> None:
        self.counters.rejected_setpoints += 1
        self._reset_guided()

    # ---- mocap ingestion ------------------------------------------------------------------------

    def _on_att_pos_mocap(self, m: Any, link: int) -> None:
        self._fuse(pose_position_ned_m(m), 0)  # handle_att_pos_mocap passes no reset

    def _on_odometry(self, m: Any, link: int) -> None:
        """Accepted only in LOCAL_FRD with BODY_FRD velocity, else silently dropped."""
        if m.frame_id != FRAME_LOCAL_FRD or m.child_frame_id != FRAME_BODY_FRD:
            self.counters.dropped_poses += 1
            return
        self._fuse(pose_position_ned_m(m), m.reset_counter)

    def _fuse(self, position_ned_m: Vec3, reset_counter: int) -> None:
        """AP_VisualOdom → EKF3: only with VISO_TYPE = 1 and ExternalNav sources; fused at
        arrival (its timestamp correction is not emulated, the stamp is not read). The gate:
        EK3_POS_I_GATE's SDs of VISO_POS_M_NSE, the pose's noise floor (a message without a
        covariance, as the companion sends, gets the floor), both at their defaults."""
        if self.params.get_int("VISO_TYPE") != 1:
            self.counters.dropped_poses += 1
            self._warning("VisualOdom: not enabled (VISO_TYPE)")
            return
        bits = (1 if self.params.get_int("EK3_SRC1_POSXY") == EXTERNAL_NAV else 0) | (
            2 if self.params.get_int("EK3_SRC1_POSZ") == EXTERNAL_NAV else 0)
        try:
            self.estimator.fuse_position(
                self._now_s, position_ned_m, bits, reset_counter, POS_I_GATE_SD * VISO_POS_M_NSE
            )
        except VisionRejectedError:
            self.counters.dropped_poses += 1
            self._warning("EKF3: ExternalNav not a position source (EK3_SRC1_*)")

    # ---- telemetry builders ---------------------------------------------------------------------

    def _boot_ns(self) -> int:
        """`handle_timesync` answers with its µs clock as ns."""
        return max(1, self._boot_us()) * 1000

    def _landed(self) -> bool:
        return self.land_complete

    def system_status(self) -> int:
        if self.failsafe:
            return MAV_STATE_CRITICAL
        return MAV_STATE_STANDBY if self.land_complete else MAV_STATE_ACTIVE

    def _position_control(self) -> bool:
        """Whether the horizontal position controller runs (base_mode's GUIDED flag)."""
        if self.mode.is_guided:
            return self.mode is Mode.GUIDED and self._target is None
        valid = self.estimator.position_valid(self._now_s)
        return self.mode.requires_position or (self.mode is Mode.LAND and valid)

    def _msg_heartbeat(self) -> Any:
        return mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode(self._position_control(), self.armed), self.mode.value,
            self.system_status(), 3,
        )

    def _msg_attitude_target(self) -> Any:
        """The attitude target and `get_throttle_in()` (before angle boost), type_mask 0."""
        cmd = self.command()
        q = (cmd.q_ned_frd if cmd is not None else None) or self._ins().q_ned_frd
        rates = (cmd.rates_frd_rad_s if cmd is not None else None) or (0.0, 0.0, 0.0)
        return mav.MAVLink_attitude_target_message(
            self._boot_ms(), 0, list(q), *rates, self._throttle_in
        )


def _stream_rates(params: ParamTable, link: int) -> dict[str, float]:
    """A link's default rates: its SRn_* group rates, the on-request-only messages off."""
    prefix = STREAM_PREFIX[link]
    rates = {name: float(params[prefix + group])
             for group, names in STREAM_GROUPS.items() for name in names}
    return {**rates, **dict.fromkeys(ON_REQUEST_ONLY, 0.0)}


def _climb_rate_m_s(thrust: float, speed_up_cm_s: float, speed_dn_cm_s: float) -> float:
    """SET_ATTITUDE_TARGET thrust without GUID_OPTIONS bit 3: 0.5 hovers, 1 climbs at
    WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN (m/s, up positive)."""
    t = max(0.0, min(1.0, thrust))
    if t > 0.5:
        return (t - 0.5) * 2.0 * speed_up_cm_s / 100.0
    return -(0.5 - t) * 2.0 * speed_dn_cm_s / 100.0


