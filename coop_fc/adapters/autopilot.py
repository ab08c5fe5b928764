"""Per-autopilot rules for taking control: PX4 OFFBOARD and ArduCopter GUIDED_NOGPS.

The two autopilots read the same SET_ATTITUDE_TARGET differently (the thrust field above all),
so each has its own flavour: the mode that accepts attitude + thrust, how to enter it, the
parameters that must hold before the companion may fly, and the telemetry it must be asked for
(SET_MESSAGE_INTERVAL on the companion's link: PX4 streams what the companion reads on an
onboard link, but LOCAL_POSITION_NED at 1 Hz and ATTITUDE_QUATERNION not at all on a normal one;
ArduCopter streams by its SRn_* rates, LOCAL_POSITION_NED at 1 Hz by default and
EXTENDED_SYS_STATE and ATTITUDE_QUATERNION not at all).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Protocol

from coop_fc.adapters.link import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MULTICOPTER_TYPES,
    AutopilotLink,
    CommandResult,
    LinkError,
)
from coop_fc.core.checks import KeyedValueError, require_positive

FORCE_MAGIC = 21196.0  # COMPONENT_ARM_DISARM p2 that forces a disarm in flight
# (message id, name, Hz) each flavour asks for with SET_MESSAGE_INTERVAL: the fused estimate
# (its freshness checks), the fused attitude (the heading check before take-off, and the flight
# log's measured attitude), the landed state, the setpoint echo and the battery's charge
# (supervisor.battery_*).
ARDUCOPTER_TELEMETRY_HZ = (
    (32, "LOCAL_POSITION_NED", 30.0),
    (31, "ATTITUDE_QUATERNION", 25.0),
    (245, "EXTENDED_SYS_STATE", 5.0),
    (83, "ATTITUDE_TARGET", 10.0),
    (1, "SYS_STATUS", 2.0),
)
# PX4's onboard-mode default rates (protocol facts §4): an onboard link is left as it streams, a
# normal-mode one (LOCAL_POSITION_NED at 1 Hz, no ATTITUDE_QUATERNION) is brought up to them.
PX4_TELEMETRY_HZ = (
    (32, "LOCAL_POSITION_NED", 30.0),
    (31, "ATTITUDE_QUATERNION", 50.0),
    (245, "EXTENDED_SYS_STATE", 5.0),
    (83, "ATTITUDE_TARGET", 10.0),
    (1, "SYS_STATUS", 5.0),
)


# PX4 COM_OBL_RC_ACT, the action when offboard setpoints stop, by value (PX4's commander);
# 6 Terminate and 7 Disarm are left out: either drops the vehicle and the load in the air.
OFFBOARD_LOSS_ACTIONS = {
    0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land", 5: "Hold",
}


# EKF2_EV_CTRL bits the companion needs: 0, 1 and 3.
_VISION_FUSION_BITS = ((1, "horizontal position"), (2, "vertical position"), (8, "yaw"))
EXTERNAL_NAV = 6  # ArduPilot EK3_SRCn_* source value ExternalNav
FS_GCS_LAND = 5  # ArduCopter FS_GCS_ENABLE: always Land
_EXTERNAL_NAV_SOURCES = (
    ("EK3_SRC1_POSXY", "horizontal position"),
    ("EK3_SRC1_POSZ", "height"),
    ("EK3_SRC1_YAW", "heading"),
)


@dataclasses.dataclass(frozen=True)
class HeightSource:
    """The parameter that says where an autopilot's estimate takes its height from: only when
    that is the mocap we forward is its height ours to compare before take-off (a barometer's
    drifts while the vehicle waits, a GNSS one is another datum)."""

    param: str
    mocap: int  # its value for the forwarded mocap (vision, ExternalNav)
    names: Mapping[int, str]

    def value_text(self, value: float) -> str:
        """A value with its meaning: "1 (GNSS)"."""
        number = _integer(value)
        meaning = "unknown" if number is None else self.names.get(number, "unknown")
        return f"{value:g} ({meaning})"

    def from_mocap(self, value: float) -> bool:
        return _integer(value) == self.mocap


# PX4 EKF2_HGT_REF and ArduPilot EK3_SRC1_POSZ, by value.
PX4_HEIGHT_SOURCE = HeightSource(
    "EKF2_HGT_REF", 3, {0: "barometer", 1: "GNSS", 2: "range sensor", 3: "vision"}
)
ARDUCOPTER_HEIGHT_SOURCE = HeightSource(
    "EK3_SRC1_POSZ", EXTERNAL_NAV,
    {0: "none", 1: "barometer", 2: "range finder", 3: "GPS", 4: "beacon", 6: "ExternalNav"},
)


@dataclasses.dataclass(frozen=True)
class SafetyProfile:
    """Autopilot-side fail-safe settings the companion requires before it flies."""

    offboard_loss_timeout_max_s: float = 1.0  # PX4 COM_OF_LOSS_T upper bound
    offboard_loss_actions: tuple[int, ...] = (4,)  # PX4 COM_OBL_RC_ACT allowed (4 = Land)
    # PX4 COM_RCL_EXCEPT bit 2 (value 4) set: losing RC in OFFBOARD is no fail-safe (a lab that
    # flies without a transmitter); false: it is (a safety pilot's RC loss lands the vehicle).
    offboard_ignores_rc_loss: bool = True
    guided_timeout_max_s: float = 1.0  # ArduPilot GUID_TIMEOUT upper bound
    # ArduCopter: its GCS fail-safe lands the vehicle when the companion's heartbeats stop
    # (FS_GCS_ENABLE 5 on SYSID_MYGCS = the companion's system id); GUIDED_NOGPS has no
    # fail-safe of its own that lands. False: a dead companion's vehicle hovers, armed.
    companion_loss_lands: bool = True
    # ArduCopter FS_GCS_TIMEOUT upper bound: heartbeats come at 1 Hz, so two lost in a row are
    # no fail-safe.
    gcs_failsafe_timeout_max_s: float = 3.0
    # Write the profile's values (then verify them by reading back) instead of only checking.
    set_params: bool = False

    def validate(self) -> None:
        require_positive(self, "offboard_loss_timeout_max_s", "guided_timeout_max_s",
                         "gcs_failsafe_timeout_max_s")
        if not self.offboard_loss_actions:
            raise KeyedValueError("offboard_loss_actions",
                                  "must allow at least one action (4 = Land)")
        for i, action in enumerate(self.offboard_loss_actions):
            if action not in OFFBOARD_LOSS_ACTIONS:
                known = ", ".join(f"{k} {v}" for k, v in OFFBOARD_LOSS_ACTIONS.items())
                raise KeyedValueError(
                    f"offboard_loss_actions[{i}]",
                    f"{action} is none of PX4's COM_OBL_RC_ACT values a "
                    f"companion may leave to the autopilot ({known}; 6 Terminate and 7 Disarm "
                    "drop the vehicle)"
                )


class Flavour(Protocol):
    name: str
    mav_autopilot: int
    control_custom_mode: int  # custom_mode of the mode that flies our setpoints
    vehicle_type_fix: str  # what sets the heartbeat's MAV_TYPE, for a refusal
    echo_stream_fix: str  # how to have it send ATTITUDE_TARGET, for the blind echo check
    # The parameter (s) after which, without setpoints, its fail-safe takes the vehicle.
    setpoint_loss_param: str
    height_source: HeightSource  # where its estimate's height comes from

    def check_params(
        self, link: AutopilotLink, profile: SafetyProfile, written: list[str] | None = None
    ) -> list[str]: ...

    def describe_profile(self, profile: SafetyProfile) -> str: ...

    def request_telemetry(self, link: AutopilotLink) -> list[str]: ...

    def engage(self, link: AutopilotLink) -> CommandResult: ...

    def mode_name(self, custom_mode: int) -> str: ...


def arm(link: AutopilotLink) -> CommandResult:
    return link.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0))


def disarm(link: AutopilotLink, *, force: bool = False) -> CommandResult:
    return link.command(MAV_CMD_COMPONENT_ARM_DISARM, (0.0, FORCE_MAGIC if force else 0.0))


def land(link: AutopilotLink) -> CommandResult:
    """The autopilot's own land mode, where the vehicle is (NaN: its current yaw and place): PX4
    AUTO_LAND, ArduCopter LAND, both of which descend on their own altitude estimate when they
    have no position."""
    return link.command(MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan))


def check_vehicle_type(flavour: Flavour, vehicle_type: int) -> list[str]:
    """The heartbeat's MAV_TYPE must be a multicopter's: for any other PX4's offboard thrust goes
    elsewhere, and MAV_TYPE_GENERIC (0) leaves it at 0 while offboard stays alive."""
    if vehicle_type in MULTICOPTER_TYPES:
        return []
    return [
        f"the heartbeat says MAV_TYPE {vehicle_type}, not a multicopter type "
        f"{list(MULTICOPTER_TYPES)}; {flavour.vehicle_type_fix}"
    ]


def _integer(value: float) -> int | None:
    """An integer parameter's value; None when the autopilot sent something not finite."""
    return round(value) if math.isfinite(value) else None


class _ParamCheck:
    """One connect's parameter checks: each reads a parameter, writes the profile's value when
    the profile says so, and collects the problems left (`problems`) and the writes made
    (`written`, as "NAME old → new", the value read back)."""

    def __init__(
        self, link: AutopilotLink, profile: SafetyProfile, written: list[str] | None
    ) -> None:
        self.link = link
        self.profile = profile
        self.written = written
        self.problems: list[str] = []

    def ensure(
        self,
        name: str,
        ok: Callable[[float], bool],
        wanted: Callable[[float], float] | None,
        why: Callable[[float], str],
        unread: str = "",
    ) -> None:
        """Read `name`; when it fails `ok` and the profile says so, write `wanted(value)`
        (`wanted` None: never written, a parameter that takes effect only at boot); a value
        that still fails `ok` is a problem, `why(value)`; one that cannot be read is the link's
        error, then `unread` (what to do about it)."""
        try:
            value = self.link.read_param(name)
        except LinkError as e:
            self.problems.append(f"{e}{unread}")
            return
        if not ok(value) and self.profile.set_params and wanted is not None:
            old = value
            try:
                value = self.link.set_param(name, wanted(value))
            except LinkError as e:
                self.problems.append(str(e))
                return
            if self.written is not None:
                self.written.append(f"{name} {old:g} → {value:g}")
        if not ok(value):
            self.problems.append(why(value))


# PX4's main modes and AUTO sub-modes (px4_custom_mode.h).
_PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                   7: "STABILIZED"}
_PX4_AUTO_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                   8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF"}
# ArduCopter's mode numbers (mode.h).
_ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED",
                     5: "LOITER", 6: "RTL", 7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT",
                     14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
                     19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
                     23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
                     28: "TURTLE"}


class Px4:
    """PX4: OFFBOARD (main mode 6) entered only after setpoints have streamed for > 1 s."""

    name = "px4"
    mav_autopilot = MAV_AUTOPILOT_PX4
    control_custom_mode = 6 << 16
    setpoint_loss_param = "COM_OF_LOSS_T"
    height_source = PX4_HEIGHT_SOURCE
    vehicle_type_fix = (
        "PX4 puts the offboard thrust on body z for these only (MAV_TYPE 0 leaves it at 0 while "
        "OFFBOARD stays on); set PX4's MAV_TYPE to the airframe's (2 = quadrotor)"
    )
    echo_stream_fix = (
        "PX4 sends it at 10 Hz on a MAVLink instance in Onboard mode: set MAV_n_MODE of the "
        "companion's link to Onboard (2)"
    )

    def check_params(
        self, link: AutopilotLink, profile: SafetyProfile, written: list[str] | None = None
    ) -> list[str]:
        """The profile's problems with the autopilot's parameters (after writing the profile's
        values with `set_params`; each write noted in `written`)."""
        check = _ParamCheck(link, profile, written)
        max_t = profile.offboard_loss_timeout_max_s
        actions = profile.offboard_loss_actions
        check.ensure(
            "COM_OF_LOSS_T",
            lambda v: 0.0 < v <= max_t,
            lambda v: max_t,
            lambda v: f"COM_OF_LOSS_T is {v:g} s; the profile needs 0 < it <= {max_t:g} s so a "
            f"dead companion is noticed; set COM_OF_LOSS_T to {max_t:g} (or checks.set_params = "
            "true)",
        )
        check.ensure(
            "COM_OBL_RC_ACT",
            lambda v: _integer(v) in actions,
            lambda v: actions[0],
            lambda v: f"COM_OBL_RC_ACT is {v:g}; the profile allows {list(actions)} (4 = Land) "
            f"as the offboard-loss action; set COM_OBL_RC_ACT to {actions[0]} (or "
            "checks.set_params = true)",
        )
        self._check_rc_loss_exception(check)
        check.ensure(
            "MAV_FWDEXTSP",
            lambda v: _integer(v) == 1,
            lambda v: 1.0,
            lambda v: f"MAV_FWDEXTSP is {v:g}: PX4 drops every SET_ATTITUDE_TARGET, so OFFBOARD "
            "would be refused or lost; set MAV_FWDEXTSP to 1 (or checks.set_params = true)",
        )
        self._check_vision_fusion(check)
        return check.problems

    def describe_profile(self, profile: SafetyProfile) -> str:
        """What `check_params` requires, in PX4's parameter names (for the log)."""
        rc_loss = "set" if profile.offboard_ignores_rc_loss else "clear"
        return (
            f"COM_OF_LOSS_T <= {profile.offboard_loss_timeout_max_s:g} s, COM_OBL_RC_ACT in "
            f"{list(profile.offboard_loss_actions)}, COM_RCL_EXCEPT bit 2 (Offboard) {rc_loss}, "
            "MAV_FWDEXTSP 1, EKF2_EV_CTRL bits 0, 1, 3 (vision horizontal and vertical position, "
            "yaw)"
        )

    def _check_vision_fusion(self, check: _ParamCheck) -> None:
        """EKF2 must fuse the forwarded mocap pose, heading included (PX4's default, 0, fuses
        none). Our setpoint's yaw is in the mocap frame: with a compass heading off by δ, PX4
        turns every horizontal force we command by δ."""
        needed = sum(bit for bit, _ in _VISION_FUSION_BITS)

        def why(v: float) -> str:
            bits = _integer(v) or 0
            missing = [name for bit, name in _VISION_FUSION_BITS if not bits & bit]
            return (
                f"EKF2_EV_CTRL is {v:g}: EKF2 fuses no vision {', '.join(missing)}, so PX4 "
                "would fly on another position or heading than the mocap's; set EKF2_EV_CTRL to "
                f"{bits | needed} (or checks.set_params = true)"
            )

        check.ensure(
            "EKF2_EV_CTRL",
            lambda v: (_integer(v) or 0) & needed == needed,
            lambda v: (_integer(v) or 0) | needed,
            why,
        )

    OFFBOARD_RC_LOSS_BIT = 4  # COM_RCL_EXCEPT bits: 0 Mission, 1 Hold, 2 Offboard

    def _check_rc_loss_exception(self, check: _ParamCheck) -> None:
        """COM_RCL_EXCEPT is a bitmask (2 exempts Hold, not Offboard)."""
        bit = self.OFFBOARD_RC_LOSS_BIT
        exempt = check.profile.offboard_ignores_rc_loss

        def ok(v: float) -> bool:
            bits = _integer(v)
            return bits is not None and bool(bits & bit) == exempt

        def wanted(v: float) -> int:
            bits = _integer(v) or 0
            return bits | bit if exempt else bits & ~bit

        def why(v: float) -> str:
            if exempt:
                return (
                    f"COM_RCL_EXCEPT is {v:g}: bit 2 (value 4, Offboard) is clear, so losing RC "
                    "in OFFBOARD triggers PX4's RC-loss fail-safe (2 exempts Hold, not Offboard); "
                    f"set COM_RCL_EXCEPT to {wanted(v)} (or checks.set_params = true), or "
                    "checks.offboard_ignores_rc_loss = false to keep that fail-safe"
                )
            return (
                f"COM_RCL_EXCEPT is {v:g}: bit 2 (value 4, Offboard) is set, so losing RC in "
                "OFFBOARD is ignored, but checks.offboard_ignores_rc_loss = false wants PX4's "
                f"RC-loss fail-safe there; set COM_RCL_EXCEPT to {wanted(v)} (or "
                "checks.set_params = true)"
            )

        check.ensure("COM_RCL_EXCEPT", ok, wanted, why)

    def request_telemetry(self, link: AutopilotLink) -> list[str]:
        """SET_MESSAGE_INTERVAL, on this link (PX4 sets the rates of the link a request comes
        on), for what the companion reads at PX4's onboard-mode rates (`PX4_TELEMETRY_HZ`); a
        refusal of any is a refusal to fly."""
        return _ask_intervals(
            link, "PX4", PX4_TELEMETRY_HZ,
            "set MAV_n_MODE of the companion's link to Onboard (2), which streams it by default",
        )

    def mode_name(self, custom_mode: int) -> str:
        """The HEARTBEAT's custom_mode ((sub << 24) | (main << 16)) as PX4 names it."""
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = _PX4_MAIN_MODES.get(main, f"main mode {main}")
        if main == 4:
            name += "." + _PX4_AUTO_MODES.get(sub, f"sub mode {sub}")
        elif sub:
            name += f" sub mode {sub}"
        return f"{name} ({custom_mode})"

    def engage(self, link: AutopilotLink) -> CommandResult:
        return link.command(
            MAV_CMD_DO_SET_MODE, (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 6.0, 0.0)
        )


class ArduCopter:
    """ArduCopter: GUIDED_NOGPS (20); thrust must mean thrust (GUID_OPTIONS bit 3, value 8)."""

    name = "ardupilot"
    mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    control_custom_mode = 20
    setpoint_loss_param = "GUID_TIMEOUT"
    height_source = ARDUCOPTER_HEIGHT_SOURCE
    vehicle_type_fix = "set FRAME_CLASS to the multicopter frame (the heartbeat's type follows it)"
    echo_stream_fix = (
        "ArduCopter sends it only when asked, and the companion asked at connect "
        "(SET_MESSAGE_INTERVAL, 10 Hz, accepted): something has reset the interval since (a "
        "ground station's stream request, a reboot); after landing, restart the companion to "
        "ask again"
    )
    THRUST_AS_THRUST_BIT = 8

    def check_params(
        self, link: AutopilotLink, profile: SafetyProfile, written: list[str] | None = None
    ) -> list[str]:
        """The profile's problems with the autopilot's parameters (after writing the profile's
        values with `set_params`; each write noted in `written`)."""
        check = _ParamCheck(link, profile, written)
        bit = self.THRUST_AS_THRUST_BIT
        check.ensure(
            "GUID_OPTIONS",
            lambda v: bool((_integer(v) or 0) & bit),
            lambda v: (_integer(v) or 0) | bit,
            lambda v: f"GUID_OPTIONS is {v:g}: bit 3 (value 8, SetAttitudeTarget_ThrustAsThrust) "
            "is clear, so ArduCopter would read thrust as a climb rate; set GUID_OPTIONS to "
            f"{(_integer(v) or 0) | bit} (or checks.set_params = true)",
        )
        max_g = profile.guided_timeout_max_s
        check.ensure(
            "GUID_TIMEOUT",
            lambda v: 0.0 < v <= max_g,
            lambda v: max_g,
            lambda v: f"GUID_TIMEOUT is {v:g} s; the profile needs 0 < it <= {max_g:g} s, so "
            "that a dead companion's last setpoint is not flown longer; set GUID_TIMEOUT to "
            f"{max_g:g} (or checks.set_params = true)",
        )
        # The companion's thrust already is the whole thrust along the tilted body axis; with
        # angle boost ArduCopter divides it by cos(tilt) again and the vehicle climbs in turns.
        check.ensure(
            "ATC_ANGLE_BOOST",
            lambda v: _integer(v) == 0,
            lambda v: 0.0,
            lambda v: f"ATC_ANGLE_BOOST is {v:g}: ArduCopter would divide our thrust by "
            "cos(tilt); set ATC_ANGLE_BOOST to 0 (or checks.set_params = true)",
        )
        self._check_external_nav(check)
        if profile.companion_loss_lands:
            self._check_gcs_failsafe(check, link.sysid)
        return check.problems

    def describe_profile(self, profile: SafetyProfile) -> str:
        """What `check_params` requires, in ArduCopter's parameter names (for the log)."""
        landing = (
            f", FS_GCS_ENABLE {FS_GCS_LAND} (Land) on SYSID_MYGCS = the companion's system id, "
            f"FS_GCS_TIMEOUT <= {profile.gcs_failsafe_timeout_max_s:g} s"
            if profile.companion_loss_lands else ""
        )
        return (
            "GUID_OPTIONS bit 3 (thrust as thrust) set, GUID_TIMEOUT <= "
            f"{profile.guided_timeout_max_s:g} s, ATC_ANGLE_BOOST 0, VISO_TYPE 1, "
            f"EK3_SRC1_POSXY, EK3_SRC1_POSZ and EK3_SRC1_YAW 6 (ExternalNav){landing}"
        )

    def _check_gcs_failsafe(self, check: _ParamCheck, sysid: int) -> None:
        """The GCS fail-safe as the companion's loss: Land once the heartbeats of our system id
        (SYSID_MYGCS) have stopped for FS_GCS_TIMEOUT. GUIDED_NOGPS itself only levels the
        vehicle after GUID_TIMEOUT and holds its height."""
        fix = "(or checks.set_params = true), or checks.companion_loss_lands = false"
        # Firmware without the parameter (an older ArduCopter) cannot have the fail-safe.
        unread = (": no GCS fail-safe to land a dead companion's vehicle on; "
                  "checks.companion_loss_lands = false leaves it to a safety pilot")
        check.ensure(
            "FS_GCS_ENABLE",
            lambda v: _integer(v) == FS_GCS_LAND,
            lambda v: float(FS_GCS_LAND),
            lambda v: f"FS_GCS_ENABLE is {v:g}: when the companion dies, ArduCopter in "
            "GUIDED_NOGPS levels after GUID_TIMEOUT and hovers where it is, armed; set "
            f"FS_GCS_ENABLE to {FS_GCS_LAND} (Land), so that its GCS fail-safe lands it when the "
            f"companion's heartbeats stop {fix} to leave it to a safety pilot",
            unread,
        )
        check.ensure(
            "SYSID_MYGCS",
            lambda v: _integer(v) == sysid,
            lambda v: float(sysid),
            lambda v: f"SYSID_MYGCS is {v:g}: the GCS fail-safe watches that system id's "
            f"heartbeats, not the companion's ({sysid}); set SYSID_MYGCS to {sysid} (ArduCopter "
            f"then takes RC overrides from that id only) {fix}",
            unread,
        )
        max_s = check.profile.gcs_failsafe_timeout_max_s
        check.ensure(
            "FS_GCS_TIMEOUT",
            lambda v: 0.0 < v <= max_s,
            lambda v: max_s,
            lambda v: f"FS_GCS_TIMEOUT is {v:g} s; the profile needs 0 < it <= {max_s:g} s, so "
            f"that a dead companion's vehicle starts to land soon; set FS_GCS_TIMEOUT to "
            f"{max_s:g} {fix}",
            unread,
        )

    def _check_external_nav(self, check: _ParamCheck) -> None:
        """EKF3 must take the forwarded mocap (VISO_TYPE 1, MAVLink) as its position, height and
        heading source; upstream's defaults are GPS, baro and compass. VISO_TYPE takes effect at
        boot, so it is never written."""
        check.ensure(
            "VISO_TYPE",
            lambda v: _integer(v) == 1,
            None,
            lambda v: f"VISO_TYPE is {v:g}: ArduPilot ignores the mocap we forward; set "
            "VISO_TYPE to 1 (MAVLink) and reboot the autopilot (checks.set_params does not "
            "write it: it takes effect at boot)",
        )
        nav = EXTERNAL_NAV
        for name, what in _EXTERNAL_NAV_SOURCES:

            def why(v: float, name: str = name, what: str = what) -> str:
                return (
                    f"{name} is {v:g}: EKF3 would take its {what} from another source than the "
                    f"mocap; set {name} to {nav} (ExternalNav) (or checks.set_params = true)"
                )

            check.ensure(
                name,
                lambda v: _integer(v) == nav,
                lambda v: float(nav),
                why,
            )

    def request_telemetry(self, link: AutopilotLink) -> list[str]:
        """SET_MESSAGE_INTERVAL for what the companion reads (`ARDUCOPTER_TELEMETRY_HZ`; the
        fused estimate's 1 s freshness check needs more than the 1 Hz default); a refusal of any
        is a refusal to fly."""
        return _ask_intervals(link, "ArduCopter", ARDUCOPTER_TELEMETRY_HZ,
                              "set the SRn_* stream rates of this port")

    def mode_name(self, custom_mode: int) -> str:
        """The HEARTBEAT's custom_mode as ArduCopter names it, with its number."""
        return f"{_ARDUCOPTER_MODES.get(custom_mode, 'unknown mode')} ({custom_mode})"

    def engage(self, link: AutopilotLink) -> CommandResult:
        mode = float(self.control_custom_mode)
        return link.command(MAV_CMD_DO_SET_MODE, (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), mode))


def _ask_intervals(
    link: AutopilotLink, autopilot: str, rates_hz: tuple[tuple[int, str, float], ...], fix: str
) -> list[str]:
    """SET_MESSAGE_INTERVAL for each (message id, name, Hz) of `rates_hz`, each ACK checked:
    what went wrong with each (`fix`: how else to have it streamed)."""
    problems = []
    for msg_id, name, rate_hz in rates_hz:
        try:
            result = link.command(MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), 1e6 / rate_hz))
        except LinkError as e:
            problems.append(f"asking {autopilot} for {name}: {e}")
            continue
        if result.result is None:
            # An autopilot dropping our unsigned frames: no stream setting would help.
            cause = link.unanswered_cause()
            problems.append(f"{autopilot} did not answer SET_MESSAGE_INTERVAL for {name} at "
                            f"{rate_hz:g} Hz (no COMMAND_ACK)"
                            + (f": {cause}" if cause else f"; {fix}"))
        elif not result.accepted:
            problems.append(f"{autopilot} refused SET_MESSAGE_INTERVAL for {name} at "
                            f"{rate_hz:g} Hz (MAV_RESULT {result.result}); {fix}")
    return problems


FLAVOURS: dict[str, Flavour] = {"px4": Px4(), "ardupilot": ArduCopter()}
