"""Autopilot flavours over the pymavlink link against a scripted PX4 / ArduCopter on loopback.

The parameter checks decide whether the companion may fly: what matters
is the verdict, its text, and what went on the wire (PARAM_SET, DO_SET_MODE, arm).
"""

from __future__ import annotations

import contextlib
import dataclasses
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from coop_fc.adapters.autopilot import ArduCopter, Px4, SafetyProfile, arm, check_vehicle_type
from coop_fc.adapters.link import REPORT_EVERY
from coop_fc.adapters.mavlink_link import MavlinkLink
from coop_fc.adapters.natnet_source import NatNetSource
from coop_fc.app.companion import EXIT_REFUSED, Companion, _FaultsSaid
from coop_fc.app.config import load_config
from coop_fc.app.records import TickRecord
from coop_fc.core import quat
from coop_fc.core.agent_controller import Reference, TickInputs
from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.records import TOPIC_TICK
from coop_fc.flightlog.writer import LogHeader, LogWriter
from sitl.mocap import natnet_codec
from tests.adapters.fake_autopilot import FakeAutopilot, arducopter, connected
from tests.adapters.test_natnet_source import _Serve
from tests.netutil import free_udp_port

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "companions"

INT32 = mavlink2.MAV_PARAM_TYPE_INT32
INT8 = mavlink2.MAV_PARAM_TYPE_INT8
INT16 = mavlink2.MAV_PARAM_TYPE_INT16
ARDU = ArduCopter()
PX4 = Px4()


# A mocap lab's EKF3 set-up: MAVLink vision, source set 1 on ExternalNav (6).
EXTERNAL_NAV = {
    "VISO_TYPE": (1, INT8),
    "EK3_SRC1_POSXY": (6, INT8),
    "EK3_SRC1_POSZ": (6, INT8),
    "EK3_SRC1_YAW": (6, INT8),
}


# The GCS fail-safe landing a vehicle whose companion (system id 1) has died.
GCS_FAILSAFE: dict[str, float | tuple[float, int]] = {
    "FS_GCS_ENABLE": (5, INT8),
    "SYSID_MYGCS": (1, INT16),
    "FS_GCS_TIMEOUT": 3.0,
}


def ardu_params(
    options: float, timeout_s: float = 1.0, boost: int = 0, **nav: int
) -> dict[str, float | tuple[float, int]]:
    """ArduCopter's parameters as the checks read them; `nav` overrides EXTERNAL_NAV values."""
    return {
        "GUID_OPTIONS": (options, INT32),
        "GUID_TIMEOUT": timeout_s,
        "ATC_ANGLE_BOOST": (boost, INT8),
        **EXTERNAL_NAV,
        **GCS_FAILSAFE,
        **{name: (value, INT8) for name, value in nav.items()},
    }


# -- ArduCopter ------------------------------------------------------------------------------


@pytest.mark.parametrize(("options", "needed"), [(0, 8), (1 | 4, 13), (16, 24), (256, 264)])
def test_arducopter_without_thrust_bit_refuses_and_names_the_value(options, needed):
    with connected("ardupilot", ardu_params(options)) as (link, ap):
        problems = ARDU.check_params(link, SafetyProfile())
        assert len(problems) == 1
        assert f"GUID_OPTIONS is {options}" in problems[0]
        assert "bit 3 (value 8" in problems[0] and "climb rate" in problems[0]
        assert f"set GUID_OPTIONS to {needed}" in problems[0]
        # Checking only reads: nothing written, no mode change, no arm (only the connect's
        # request for AUTOPILOT_VERSION went out as a command).
        assert not ap.of_type("PARAM_SET")
        assert {m.command for m in ap.of_type("COMMAND_LONG")} == {
            mavlink2.MAV_CMD_REQUEST_MESSAGE
        }
        assert ap.params["GUID_OPTIONS"][0] == options


@pytest.mark.parametrize("options", [8, 8 | 1, 8 | 1 | 4 | 128])
def test_arducopter_with_thrust_bit_passes(options):
    with connected("ardupilot", ardu_params(options)) as (link, ap):
        assert ARDU.check_params(link, SafetyProfile()) == []
        reads = {m.param_id for m in ap.of_type("PARAM_REQUEST_READ")}
        assert reads == {"GUID_OPTIONS", "GUID_TIMEOUT", "ATC_ANGLE_BOOST", *EXTERNAL_NAV,
                         *GCS_FAILSAFE}


@pytest.mark.parametrize(("timeout_s", "max_s"), [(3.0, 1.0), (0.5, 0.2), (0.0, 1.0)])
def test_arducopter_guided_timeout_outside_profile_refuses(timeout_s, max_s):
    with connected("ardupilot", ardu_params(8, timeout_s)) as (link, _ap):
        problems = ARDU.check_params(link, SafetyProfile(guided_timeout_max_s=max_s))
        assert problems == [
            f"GUID_TIMEOUT is {timeout_s:g} s; the profile needs 0 < it <= {max_s:g} s, so that "
            "a dead companion's last setpoint is not flown longer; set GUID_TIMEOUT to "
            f"{max_s:g} (or checks.set_params = true)"
        ]


def test_arducopter_unanswered_parameter_is_a_refusal():
    params = {"GUID_OPTIONS": (8, INT32), "ATC_ANGLE_BOOST": 0, **EXTERNAL_NAV, **GCS_FAILSAFE}
    with connected("ardupilot", params) as (link, _ap):
        problems = ARDU.check_params(link, SafetyProfile())
        assert problems == ["autopilot did not answer a read of parameter GUID_TIMEOUT"]


def test_arducopter_without_a_gcs_fail_safe_on_the_companion_refuses_naming_each_fix():
    params = {**ardu_params(8), "FS_GCS_ENABLE": (0, INT8), "SYSID_MYGCS": (255, INT16),
              "FS_GCS_TIMEOUT": 5.0}
    with connected("ardupilot", params) as (link, _ap):
        problems = ARDU.check_params(link, SafetyProfile())
    assert len(problems) == 3
    assert problems[0].startswith(
        "FS_GCS_ENABLE is 0: when the companion dies, ArduCopter in GUIDED_NOGPS levels after "
        "GUID_TIMEOUT and hovers where it is, armed; set FS_GCS_ENABLE to 5 (Land)")
    assert problems[1].startswith(
        "SYSID_MYGCS is 255: the GCS fail-safe watches that system id's heartbeats, not the "
        "companion's (1); set SYSID_MYGCS to 1")
    assert problems[2].startswith(
        "FS_GCS_TIMEOUT is 5 s; the profile needs 0 < it <= 3 s")
    assert all("or checks.companion_loss_lands = false" in p for p in problems)
    # Left to a safety pilot: not read at all.
    with connected("ardupilot", params) as (link, ap):
        assert ARDU.check_params(link, SafetyProfile(companion_loss_lands=False)) == []
        assert not {m.param_id for m in ap.of_type("PARAM_REQUEST_READ")} & set(GCS_FAILSAFE)


def test_arducopter_firmware_without_the_gcs_fail_safe_is_refused_saying_what_to_do():
    params = {k: v for k, v in ardu_params(8).items() if k != "FS_GCS_TIMEOUT"}
    with connected("ardupilot", params) as (link, _ap):
        problems = ARDU.check_params(link, SafetyProfile())
    assert problems == [
        "autopilot did not answer a read of parameter FS_GCS_TIMEOUT: no GCS fail-safe to land "
        "a dead companion's vehicle on; checks.companion_loss_lands = false leaves it to a "
        "safety pilot"
    ]


def test_arducopter_gcs_fail_safe_is_written_on_the_companions_id_with_set_params():
    params = {**ardu_params(8), "FS_GCS_ENABLE": (1, INT8), "SYSID_MYGCS": (255, INT16),
              "FS_GCS_TIMEOUT": 5.0}
    with connected("ardupilot", params) as (link, ap):
        written: list[str] = []
        assert ARDU.check_params(link, SafetyProfile(set_params=True), written) == []
        assert written == ["FS_GCS_ENABLE 1 → 5", "SYSID_MYGCS 255 → 1", "FS_GCS_TIMEOUT 5 → 3"]
        assert ap.params["SYSID_MYGCS"] == (1.0, INT16)


def test_arducopter_engage_requests_guided_nogps_then_arms():
    with connected("ardupilot", ardu_params(8)) as (link, ap):
        result = ARDU.engage(link)
        assert result.accepted
        cmd = ap.of_type("COMMAND_LONG")[-1]
        assert cmd.command == mavlink2.MAV_CMD_DO_SET_MODE
        assert (cmd.target_system, cmd.target_component) == (1, 1)
        assert round(cmd.param1) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert cmd.param2 == 20.0 == ARDU.control_custom_mode
        # The heartbeat now reports GUIDED_NOGPS: the companion's "in control mode" test.
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and link.telemetry().custom_mode != 20:
            time.sleep(0.02)
        assert link.telemetry().custom_mode == ARDU.control_custom_mode
        assert arm(link).accepted
        armed = ap.of_type("COMMAND_LONG")[-1]
        assert (armed.command, armed.param1) == (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)


def test_arducopter_set_params_writes_and_reads_back():
    with connected("ardupilot", ardu_params(1, 3.0)) as (link, ap):
        written: list[str] = []
        assert ARDU.check_params(link, SafetyProfile(set_params=True), written) == []
        assert written == ["GUID_OPTIONS 1 → 9", "GUID_TIMEOUT 3 → 1"]  # each write, for the log
        sets = {m.param_id: m for m in ap.of_type("PARAM_SET")}
        # The thrust bit is added to the options already set, by value (ArduPilot's encoding).
        assert sets["GUID_OPTIONS"].param_value == 9.0
        assert sets["GUID_OPTIONS"].param_type == INT32
        assert sets["GUID_TIMEOUT"].param_value == pytest.approx(1.0)
        assert ap.params["GUID_OPTIONS"] == (9.0, INT32)
        assert link.read_param("GUID_OPTIONS") == 9.0


def test_arducopter_write_that_does_not_take_is_refused():
    with connected("ardupilot", ardu_params(0)) as (link, ap):
        ap.read_only.add("GUID_OPTIONS")
        problems = ARDU.check_params(link, SafetyProfile(set_params=True))
        assert ap.of_type("PARAM_SET")
        assert len(problems) == 1 and "GUID_OPTIONS is 0" in problems[0]


def test_arducopter_non_finite_options_is_refused_not_raised():
    params = {
        "GUID_OPTIONS": float("nan"), "GUID_TIMEOUT": 1.0, "ATC_ANGLE_BOOST": 0.0,
        **EXTERNAL_NAV, **GCS_FAILSAFE,
    }
    with connected("ardupilot", params) as (link, _):
        problems = ARDU.check_params(link, SafetyProfile())
        assert len(problems) == 1 and "GUID_OPTIONS is nan" in problems[0]


def test_arducopter_angle_boost_refuses_and_is_written_off_with_set_params():
    with connected("ardupilot", ardu_params(8, boost=1)) as (link, ap):
        assert ARDU.check_params(link, SafetyProfile()) == [
            "ATC_ANGLE_BOOST is 1: ArduCopter would divide our thrust by cos(tilt); set "
            "ATC_ANGLE_BOOST to 0 (or checks.set_params = true)"
        ]
        assert ARDU.check_params(link, SafetyProfile(set_params=True)) == []
        assert ap.params["ATC_ANGLE_BOOST"] == (0.0, INT8)


def test_arducopter_without_mavlink_vision_refuses_and_never_writes_it():
    """VISO_TYPE takes effect at boot: written in flight it would read back right while EKF3
    still ignored the mocap, so the check names it and the reboot, set_params or not."""
    with connected("ardupilot", ardu_params(8, VISO_TYPE=0)) as (link, ap):
        assert ARDU.check_params(link, SafetyProfile(set_params=True)) == [
            "VISO_TYPE is 0: ArduPilot ignores the mocap we forward; set VISO_TYPE to 1 "
            "(MAVLink) and reboot the autopilot (checks.set_params does not write it: it takes "
            "effect at boot)"
        ]
        assert not ap.of_type("PARAM_SET")


def test_arducopter_ekf3_sources_off_the_mocap_refuse_and_are_written_with_set_params():
    # upstream's defaults: GPS (3) for position, baro (1) for height, compass (1) for heading
    params = ardu_params(8, EK3_SRC1_POSXY=3, EK3_SRC1_POSZ=1, EK3_SRC1_YAW=1)
    with connected("ardupilot", params) as (link, ap):
        problems = ARDU.check_params(link, SafetyProfile())
        assert problems == [
            f"{name} is {value}: EKF3 would take its {what} from another source than the mocap; "
            f"set {name} to 6 (ExternalNav) (or checks.set_params = true)"
            for name, value, what in (
                ("EK3_SRC1_POSXY", 3, "horizontal position"),
                ("EK3_SRC1_POSZ", 1, "height"),
                ("EK3_SRC1_YAW", 1, "heading"),
            )
        ]
        written: list[str] = []
        assert ARDU.check_params(link, SafetyProfile(set_params=True), written) == []
        assert written == ["EK3_SRC1_POSXY 3 → 6", "EK3_SRC1_POSZ 1 → 6", "EK3_SRC1_YAW 1 → 6"]
        assert ap.params["EK3_SRC1_YAW"] == (6.0, INT8)


def test_arducopter_is_asked_for_the_telemetry_the_companion_reads():
    with connected("ardupilot", ardu_params(8)) as (link, ap):
        assert ARDU.request_telemetry(link) == []
        asked = {
            round(m.param1): m.param2 for m in ap.of_type("COMMAND_LONG")
            if m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
        }
        assert asked == {
            mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: pytest.approx(1e6 / 30.0),
            # the heading check before take-off, and the flight log's attitude figures
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: pytest.approx(1e6 / 25.0),
            mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: pytest.approx(1e6 / 5.0),
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: pytest.approx(1e6 / 10.0),
            mavlink2.MAVLINK_MSG_ID_SYS_STATUS: pytest.approx(1e6 / 2.0),  # the battery
        }
        ap.refused_commands.add(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)
        problems = ARDU.request_telemetry(link)
        assert len(problems) == 5
        assert problems[0] == (
            "ArduCopter refused SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED at 30 Hz "
            "(MAV_RESULT 4); set the SRn_* stream rates of this port"
        )


def test_px4_is_asked_on_this_link_for_the_telemetry_the_companion_reads_at_onboard_rates():
    # a NORMAL-mode link streams LOCAL_POSITION_NED at 1 Hz and no ATTITUDE_QUATERNION
    with connected("px4", px4_params(0.5, 4)) as (link, ap):
        unanswered = PX4.request_telemetry(link)  # nothing answers COMMAND_LONG yet
        assert unanswered[0] == (
            "PX4 did not answer SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED at 30 Hz (no "
            "COMMAND_ACK); set MAV_n_MODE of the companion's link to Onboard (2), which streams "
            "it by default"
        )
        ap.serve_commands([6 << 16])
        ap.received.clear()
        assert PX4.request_telemetry(link) == []
        asked = {
            round(m.param1): m.param2 for m in ap.of_type("COMMAND_LONG")
            if m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
        }
        assert asked == {
            mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: pytest.approx(1e6 / 30.0),
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: pytest.approx(1e6 / 50.0),
            mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: pytest.approx(1e6 / 5.0),
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: pytest.approx(1e6 / 10.0),
            mavlink2.MAVLINK_MSG_ID_SYS_STATUS: pytest.approx(1e6 / 5.0),
        }
        ap.refused_commands.add(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)
        problems = PX4.request_telemetry(link)
        assert len(problems) == 5
        assert problems[1] == (
            "PX4 refused SET_MESSAGE_INTERVAL for ATTITUDE_QUATERNION at 50 Hz (MAV_RESULT 4); "
            "set MAV_n_MODE of the companion's link to Onboard (2), which streams it by default"
        )


def test_unanswered_interval_requests_of_an_autopilot_that_signs_name_signing_not_streams():
    """An autopilot enforcing MAVLink 2 signing drops our unsigned COMMAND_LONGs: its frames
    are signed and ours are not, so the stream-rate setting is no fix."""
    with connected("px4", px4_params(0.5, 4)) as (link, ap):
        ap.mav.signing.secret_key = bytes(range(32))
        ap.mav.signing.sign_outgoing = True
        ap.mav.signing.link_id = 1
        time.sleep(0.5)  # signed heartbeats
        problems = PX4.request_telemetry(link)
    assert len(problems) == 5
    assert problems[0] == (
        "PX4 did not answer SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED at 30 Hz (no "
        "COMMAND_ACK): its frames are signed, MAVLink 2 signing, and the companion's are not: a "
        "link with signing enforced drops them; set link.signing_key_file to the autopilot's key"
    )
    assert not any("MAV_n_MODE" in p for p in problems)


# -- PX4 -------------------------------------------------------------------------------------


def px4_params(
    loss_t: float, action: int, rc_except: int = 4, ev_ctrl: int = 15, fwdextsp: int = 1
) -> dict[str, float | tuple[float, int]]:
    return {
        "COM_OF_LOSS_T": loss_t,
        "COM_OBL_RC_ACT": (action, INT32),
        "COM_RCL_EXCEPT": (rc_except, INT32),
        "MAV_FWDEXTSP": (fwdextsp, INT32),
        "EKF2_EV_CTRL": (ev_ctrl, INT32),
    }


def test_px4_that_drops_external_setpoints_refuses_and_is_written_with_set_params():
    """MAV_FWDEXTSP = 0: PX4's receiver drops SET_ATTITUDE_TARGET."""
    with connected("px4", px4_params(1.0, 4, fwdextsp=0)) as (link, ap):
        assert PX4.check_params(link, SafetyProfile()) == [
            "MAV_FWDEXTSP is 0: PX4 drops every SET_ATTITUDE_TARGET, so OFFBOARD would be "
            "refused or lost; set MAV_FWDEXTSP to 1 (or checks.set_params = true)"
        ]
        assert PX4.check_params(link, SafetyProfile(set_params=True)) == []
        assert ap.params["MAV_FWDEXTSP"] == (1.0, INT32)


@pytest.mark.parametrize(("ev_ctrl", "missing", "fix"), [
    (0, "horizontal position, vertical position, yaw", 11),  # PX4's default
    (7, "yaw", 15),  # position and velocity: the heading from the compass
    (9, "vertical position", 11),
])
def test_px4_without_vision_fusion_refuses_naming_what_ekf2_does_not_fuse(ev_ctrl, missing, fix):
    with connected("px4", px4_params(1.0, 4, ev_ctrl=ev_ctrl)) as (link, ap):
        assert PX4.check_params(link, SafetyProfile()) == [
            f"EKF2_EV_CTRL is {ev_ctrl}: EKF2 fuses no vision {missing}, so PX4 would fly on "
            f"another position or heading than the mocap's; set EKF2_EV_CTRL to {fix} (or "
            "checks.set_params = true)"
        ]
        written: list[str] = []
        assert PX4.check_params(link, SafetyProfile(set_params=True), written) == []
        assert written == [f"EKF2_EV_CTRL {ev_ctrl} → {fix}"]
        assert ap.params["EKF2_EV_CTRL"] == (float(fix), INT32)


@pytest.mark.parametrize(("loss_t", "action"), [(1.0, 4), (0.5, 4)])
def test_px4_profile_values_pass(loss_t, action):
    with connected("px4", px4_params(loss_t, action)) as (link, ap):
        assert PX4.check_params(link, SafetyProfile()) == []
        assert not ap.of_type("PARAM_SET")


def test_px4_offboard_loss_action_outside_profile_refuses():
    with connected("px4", px4_params(1.0, 0)) as (link, _ap):
        problems = PX4.check_params(link, SafetyProfile())
        assert problems == [
            "COM_OBL_RC_ACT is 0; the profile allows [4] (4 = Land) as the offboard-loss action; "
            "set COM_OBL_RC_ACT to 4 (or checks.set_params = true)"
        ]


def test_px4_offboard_loss_timeout_outside_profile_refuses():
    with connected("px4", px4_params(5.0, 4)) as (link, _ap):
        problems = PX4.check_params(link, SafetyProfile(offboard_loss_timeout_max_s=1.0))
        assert problems == [
            "COM_OF_LOSS_T is 5 s; the profile needs 0 < it <= 1 s so a dead companion is "
            "noticed; set COM_OF_LOSS_T to 1 (or checks.set_params = true)"
        ]


def test_px4_set_params_writes_bytewise_and_reads_back():
    with connected("px4", px4_params(5.0, 0)) as (link, ap):
        written: list[str] = []
        assert PX4.check_params(link, SafetyProfile(set_params=True), written) == []
        assert written == ["COM_OF_LOSS_T 5 → 1", "COM_OBL_RC_ACT 0 → 4"]  # each write, for the log
        sets = {m.param_id: m for m in ap.of_type("PARAM_SET")}
        assert sets["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
        assert sets["COM_OBL_RC_ACT"].param_type == INT32
        assert ap.params == {
            "COM_OF_LOSS_T": (pytest.approx(1.0), mavlink2.MAV_PARAM_TYPE_REAL32),
            "COM_OBL_RC_ACT": (4.0, INT32),
            "COM_RCL_EXCEPT": (4.0, INT32),
            "MAV_FWDEXTSP": (1.0, INT32),
            "EKF2_EV_CTRL": (15.0, INT32),
        }
        assert link.read_param("COM_OBL_RC_ACT") == 4.0


def test_px4_rc_loss_exception_of_hold_only_refuses_and_names_the_value_that_exempts_offboard():
    # COM_RCL_EXCEPT = 2 is bit 1 (Hold); Offboard is bit 2 (value 4).
    with connected("px4", px4_params(1.0, 4, rc_except=2)) as (link, ap):
        (problem,) = PX4.check_params(link, SafetyProfile())
        assert problem.startswith(
            "COM_RCL_EXCEPT is 2: bit 2 (value 4, Offboard) is clear, so losing RC in OFFBOARD "
            "triggers PX4's RC-loss fail-safe (2 exempts Hold, not Offboard); set COM_RCL_EXCEPT "
            "to 6 (or checks.set_params = true)"
        )
        assert not ap.of_type("PARAM_SET")


@pytest.mark.parametrize(("exempt", "before", "after"), [(True, 3, 7), (False, 5, 1)])
def test_px4_set_params_sets_or_clears_only_the_offboard_bit(exempt, before, after):
    profile = SafetyProfile(offboard_ignores_rc_loss=exempt, set_params=True)
    with connected("px4", px4_params(1.0, 4, rc_except=before)) as (link, ap):
        assert PX4.check_params(link, profile) == []
        (written,) = ap.of_type("PARAM_SET")
        assert written.param_id == "COM_RCL_EXCEPT" and written.param_type == INT32
        assert ap.params["COM_RCL_EXCEPT"] == (float(after), INT32)


def test_px4_rc_loss_fail_safe_wanted_but_offboard_exempt_refuses():
    with connected("px4", px4_params(1.0, 4, rc_except=4)) as (link, _ap):
        problems = PX4.check_params(link, SafetyProfile(offboard_ignores_rc_loss=False))
        assert problems == [
            "COM_RCL_EXCEPT is 4: bit 2 (value 4, Offboard) is set, so losing RC in OFFBOARD is "
            "ignored, but checks.offboard_ignores_rc_loss = false wants PX4's RC-loss fail-safe "
            "there; set COM_RCL_EXCEPT to 0 (or checks.set_params = true)"
        ]


def test_px4_engage_requests_offboard():
    with connected("px4", px4_params(1.0, 4)) as (link, ap):
        ap.reply["COMMAND_LONG"] = lambda m: ap.mav.command_ack_send(m.command, 0, 0, 0, 1, 191)
        assert PX4.engage(link).accepted
        cmd = ap.of_type("COMMAND_LONG")[-1]
        assert (cmd.command, cmd.param1, cmd.param2, cmd.param3) == (176, 1.0, 6.0, 0.0)


# -- either autopilot ------------------------------------------------------------------------

PX4_NO_MULTICOPTER = (
    "the heartbeat says MAV_TYPE 0, not a multicopter type [2, 3, 4, 13, 14, 15]; PX4 puts the "
    "offboard thrust on body z for these only (MAV_TYPE 0 leaves it at 0 while OFFBOARD stays "
    "on); set PX4's MAV_TYPE to the airframe's (2 = quadrotor)"
)


@pytest.mark.parametrize(("vehicle_type", "problems"), [(0, [PX4_NO_MULTICOPTER]), (2, [])])
def test_px4_heartbeat_type_must_be_a_multicopter(vehicle_type, problems):
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.15,
                       command_timeout_s=0.1)
    ap = FakeAutopilot(port, vehicle_type=vehicle_type)
    try:
        identity = link.connect(timeout_s=3.0)
    finally:
        link.close()
        ap.close()
    assert identity.vehicle_type == vehicle_type
    assert check_vehicle_type(PX4, identity.vehicle_type) == problems


# -- the companion ---------------------------------------------------------------------------


def natnet_source(companion: Companion) -> NatNetSource:
    """The companion's mocap source as `ardupilot_companion` builds it: its client, its sockets."""
    assert isinstance(companion.mocap, NatNetSource)
    return companion.mocap


@contextlib.contextmanager
def ardupilot_companion(
    options: int, *overrides: str, log_writer: LogWriter | None = None,
    guided_timeout_s: float = 1.0,
) -> Iterator[tuple[Companion, FakeAutopilot]]:
    """The shipped ArduCopter example's companion against a scripted ArduCopter and mocap."""
    port = free_udp_port()
    ap = arducopter(port, ardu_params(options, guided_timeout_s))
    serve = _Serve(["leader", "follower"], [((0.0, 0.0, 0.0), quat.IDENTITY)] * 2)
    cfg = load_config(
        CONFIGS / "ardupilot-example.toml",
        (
            f'link.url="udpin:127.0.0.1:{port}"',
            'mocap.server_ip="127.0.0.1"',
            'mocap.local_ip="127.0.0.1"',
            f"mocap.command_port={serve.server.command_port}",
            f"mocap.data_port={free_udp_port()}",
            "link.connect_timeout_s=3.0",
            *overrides,
        ),
    )
    link = MavlinkLink(cfg.link.url, sysid=cfg.vehicle.sysid, autopilot="ardupilot",
                       identity_window_s=0.15)
    mocap = NatNetSource(
        cfg.bodies,
        command_port=cfg.mocap.command_port,
        data_port=cfg.mocap.data_port,
        up_axis=cfg.mocap.up_axis,
    )
    try:
        yield Companion(cfg, link=link, mocap=mocap, team=None, log_writer=log_writer), ap
    finally:
        mocap.close()
        link.close()
        serve.close()
        ap.close()


def test_companion_refuses_to_fly_without_thrust_bit_and_never_arms():
    with ardupilot_companion(options=1) as (companion, ap):
        assert companion.run(threading.Event()) == EXIT_REFUSED
        assert len(companion.connect_problems) == 1
        assert "set GUID_OPTIONS to 9" in companion.connect_problems[0]
        commands = {m.command for m in ap.of_type("COMMAND_LONG")}
        assert mavlink2.MAV_CMD_COMPONENT_ARM_DISARM not in commands
        assert mavlink2.MAV_CMD_DO_SET_MODE not in commands
        assert ap.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED == 0


def test_companion_refuses_a_vehicle_whose_heartbeat_is_no_multicopter_and_reads_nothing():
    with ardupilot_companion(options=8) as (companion, ap):
        ap.vehicle_type = mavlink2.MAV_TYPE_GENERIC
        assert companion.run(threading.Event()) == EXIT_REFUSED
        assert companion.connect_problems == (
            "the heartbeat says MAV_TYPE 0, not a multicopter type [2, 3, 4, 13, 14, 15]; set "
            "FRAME_CLASS to the multicopter frame (the heartbeat's type follows it)",
        )
        assert not ap.of_type("PARAM_REQUEST_READ") and not ap.of_type("PARAM_SET")
        commands = {m.command for m in ap.of_type("COMMAND_LONG")}
        assert mavlink2.MAV_CMD_COMPONENT_ARM_DISARM not in commands


def test_companion_connects_when_the_thrust_bit_is_set(caplog):
    with ardupilot_companion(options=8) as (companion, _ap), caplog.at_level("INFO"):
        assert companion.connect() == ()
    assert (
        "autopilot fail-safe parameters match the profile: GUID_OPTIONS bit 3 (thrust as thrust) "
        "set, GUID_TIMEOUT <= 1 s, ATC_ANGLE_BOOST 0, VISO_TYPE 1, EK3_SRC1_POSXY, EK3_SRC1_POSZ "
        "and EK3_SRC1_YAW 6 (ExternalNav)" in caplog.text
    )


@pytest.mark.parametrize("guided_timeout_s", [0.5, 1.0])
def test_the_loop_pause_rule_acts_at_the_autopilots_own_setpoint_timeout(
    guided_timeout_s, caplog
):
    """A pause of the loop past GUID_TIMEOUT (or PX4's COM_OF_LOSS_T) has had the autopilot's
    fail-safe take the vehicle, even when it is shorter than supervisor.max_loop_gap_s."""
    with ardupilot_companion(8, guided_timeout_s=guided_timeout_s) as (companion, _ap), \
            caplog.at_level("INFO"):
        assert companion.connect() == ()
    assert companion.supervisor_params.max_loop_gap_s == min(guided_timeout_s, 1.0)
    lowered = ("supervisor.max_loop_gap_s 1 s lowered to the autopilot's GUID_TIMEOUT 0.5 s: a "
               "longer pause of the loop has had its fail-safe take the vehicle")
    assert (lowered in caplog.text) == (guided_timeout_s < 1.0)


def test_a_parameter_written_before_a_stop_signal_ends_the_connecting_is_logged(
    monkeypatch, caplog
):
    # a first signal while connecting now exits at once: the writes made by then must be said
    with ardupilot_companion(options=8) as (companion, _ap), caplog.at_level("INFO"):
        def interrupted(_link, _profile, written):
            written.append("GUID_TIMEOUT 3 → 1")
            raise KeyboardInterrupt  # the signal, between two parameters

        monkeypatch.setattr(companion.flavour, "check_params", interrupted)
        with pytest.raises(KeyboardInterrupt):
            companion.connect()
    assert "autopilot parameter written (checks.set_params): GUID_TIMEOUT 3 → 1" in caplog.text


def test_px4_profile_is_described_in_its_parameter_names():
    profile = SafetyProfile(offboard_loss_timeout_max_s=0.5, offboard_ignores_rc_loss=False)
    assert PX4.describe_profile(profile) == (
        "COM_OF_LOSS_T <= 0.5 s, COM_OBL_RC_ACT in [4], COM_RCL_EXCEPT bit 2 (Offboard) clear, "
        "MAV_FWDEXTSP 1, EKF2_EV_CTRL bits 0, 1, 3 (vision horizontal and vertical position, yaw)"
    )


def test_arducopter_profile_is_described_in_its_parameter_names():
    base = (
        "GUID_OPTIONS bit 3 (thrust as thrust) set, GUID_TIMEOUT <= 1 s, ATC_ANGLE_BOOST 0, "
        "VISO_TYPE 1, EK3_SRC1_POSXY, EK3_SRC1_POSZ and EK3_SRC1_YAW 6 (ExternalNav)"
    )
    assert ARDU.describe_profile(SafetyProfile()) == base + (
        ", FS_GCS_ENABLE 5 (Land) on SYSID_MYGCS = the companion's system id, FS_GCS_TIMEOUT "
        "<= 3 s"
    )
    assert ARDU.describe_profile(SafetyProfile(companion_loss_lands=False)) == base


def test_the_loop_sleeps_to_spin_s_before_each_deadline(monkeypatch):
    from coop_fc.app import companion as companion_module

    waits: list[float] = []
    monkeypatch.setattr(companion_module, "sleep_until", lambda d, s, clock: (
        waits.append(s), time.sleep(max(0.0, d - clock()))))
    with ardupilot_companion(8, "control.rate_hz=100.0") as (companion, _ap):
        assert companion.connect() == ()
        stop = threading.Event()
        loop = threading.Thread(target=companion.loop, args=(stop,))
        loop.start()
        time.sleep(0.3)
        stop.set()  # on the ground: the companion hands the vehicle back and ends
        loop.join(timeout=10.0)
    assert not loop.is_alive()
    assert len(waits) > 10 and set(waits) == {0.0003}


@pytest.mark.parametrize("trigger", ["periodic", "mocap"])
def test_spinning_the_whole_period_the_loop_reads_link_and_mocap_itself(trigger, monkeypatch):
    from coop_fc.app import companion as companion_module

    sleeps: list[float] = []
    monkeypatch.setattr(companion_module, "sleep_until", lambda d, s, clock: (
        sleeps.append(s), time.sleep(max(0.0, d - clock()))))
    overrides = ("control.rate_hz=100.0", "control.spin_whole_period=true",
                 f'control.trigger="{trigger}"')
    with ardupilot_companion(8, *overrides) as (companion, _ap):
        assert companion.connect() == ()
        stop = threading.Event()
        loop = threading.Thread(target=companion.loop, args=(stop,))
        loop.start()
        time.sleep(0.3)  # the threads that read until now are gone
        readers = {t.name for t in threading.enumerate()} & {"mavlink-rx", "natnet-reader"}
        heartbeat_s = companion.link.telemetry().heartbeat_s
        pose = companion.mocap.latest("leader")
        time.sleep(0.5)
        # What came meanwhile was read: the autopilot beats at 5 Hz, the mocap streams.
        beat, later = companion.link.telemetry().heartbeat_s, companion.mocap.latest("leader")
        assert heartbeat_s is not None and beat is not None and beat > heartbeat_s
        assert pose is not None and later is not None and later.received_s > pose.received_s
        stop.set()
        loop.join(timeout=10.0)
        after = {t.name for t in threading.enumerate()}
    assert not loop.is_alive()
    assert readers == set() and sleeps == []
    assert "mavlink-rx" in after  # once the loop ends, for a pending command's ACK


def _hover_inputs() -> TickInputs:
    reference = Reference((0.0, 0.0, 1.2), 0.0)
    return TickInputs(1.0, (0.0, 0.0, 1.1), (0.1, 0.0, 0.0), 0.01, reference, {})


def test_the_warm_up_runs_the_core_on_the_last_inputs_and_changes_nothing(monkeypatch):
    from coop_fc.app import supervisor
    from coop_fc.core import agent_controller

    calls: list[str] = []

    def counted(step, name):
        def run(*args):
            calls.append(name)
            return step(*args)
        return run

    for module, name in ((agent_controller, "controller"), (supervisor, "supervisor")):
        monkeypatch.setattr(module, "step", counted(module.step, name))
    with ardupilot_companion(8) as (companion, _ap):
        assert companion.connect() == ()
        companion.tick(companion.clock())  # on the ground: the observation, no control
        st = companion.state
        st.last_inputs = _hover_inputs()
        before = dataclasses.replace(st)
        calls.clear()
        for _ in range(5):
            companion._warm_up()
        fields = [f.name for f in dataclasses.fields(st)]
        assert [n for n in fields if getattr(st, n) is not getattr(before, n)] == []
    assert calls == ["supervisor", "controller"] * 5


def test_a_failing_warm_up_is_said_once_and_the_loop_goes_on(monkeypatch, caplog):
    from coop_fc.core import agent_controller

    def broken(*_args):
        raise RuntimeError("boom")

    with ardupilot_companion(8) as (companion, _ap):
        assert companion.connect() == ()
        companion.state.last_inputs = _hover_inputs()
        monkeypatch.setattr(agent_controller, "step", broken)
        with caplog.at_level("INFO", logger="coop_fc"):
            assert companion._read_until(companion.clock() + 0.05, on_frame=False) is False
    assert companion.state.warming is False
    said = [r.getMessage() for r in caplog.records if "warm-up" in r.getMessage()]
    assert len(said) == 1 and said[0].endswith(
        "warm-up of the control core stopped: RuntimeError: boom"
    )


@pytest.mark.parametrize("trigger", ["periodic", "mocap"])
def test_the_periodic_loop_alone_keeps_the_log_writer_off_the_time_around_each_tick(
    tmp_path, monkeypatch, trigger
):
    writer = LogWriter(tmp_path / "pauses.mcap", LogHeader("leader"), fsync=False)
    pauses: list[tuple[float, float]] = []
    pause_in = writer.pause_in
    monkeypatch.setattr(writer, "pause_in", lambda d, s: (pauses.append((d, s)), pause_in(d, s)))
    overrides = ("control.rate_hz=100.0", f'control.trigger="{trigger}"')
    with ardupilot_companion(8, *overrides, log_writer=writer) as (companion, _ap):
        assert companion.connect() == ()
        tick, ticks_run = companion.tick, []
        monkeypatch.setattr(companion, "tick", lambda now: (ticks_run.append(now), tick(now))[1])
        stop = threading.Event()
        loop = threading.Thread(target=companion.loop, args=(stop,))
        loop.start()
        time.sleep(0.3)
        stop.set()
        loop.join(timeout=10.0)
    assert not loop.is_alive()
    writer.close()
    if trigger == "periodic":
        # From 0.5 ms before each deadline to 0.5 ms after; the deadline is at most a period away.
        assert len(pauses) > 10 and {s for _, s in pauses} == {0.001}
        assert all(-0.0005 <= d <= 0.01 - 0.0005 for d, _ in pauses)
    else:
        assert pauses == []  # a tick on each frame: when the next is due is not known
    assert len(pauses) < len(ticks_run)  # none after the last tick or an overrun
    logged = list(open_log(tmp_path / "pauses.mcap").decoded(TOPIC_TICK, TickRecord))
    assert len(logged) == len(ticks_run)  # the pauses delay records, they lose none


def test_the_mocap_triggered_loop_reads_each_frame_on_its_own_thread_and_ticks_on_it(
    monkeypatch, caplog
):
    """With `control.trigger = "mocap"` the loop's thread parses the frames itself (no hand-off
    from a receive thread) and ticks once per 120 Hz frame, above its 20 Hz watchdog rate; an
    unreadable datagram is skipped and said."""
    overrides = ("control.rate_hz=20.0", 'control.trigger="mocap"')
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with (
        contextlib.closing(sender),
        ardupilot_companion(8, *overrides) as (companion, _ap),
        caplog.at_level("INFO"),
    ):
        assert companion.connect() == ()
        readers: list[int] = []
        natnet_source(companion)._client.on_data_frame_received_event.handlers.append(
            lambda _frame: readers.append(threading.get_ident())
        )
        tick, ticks_run = companion.tick, []
        monkeypatch.setattr(companion, "tick", lambda now: (ticks_run.append(now), tick(now))[1])
        stop = threading.Event()
        loop = threading.Thread(target=companion.loop, args=(stop,))
        loop.start()
        while not ticks_run:
            time.sleep(0.001)
        first_reader = len(readers)
        truncated = natnet_codec.packet(natnet_codec.NAT_FRAMEOFDATA, b"\x01\x00")
        sender.sendto(truncated, natnet_source(companion)._sockets()[0].getsockname())
        time.sleep(0.5)
        stop.set()
        loop.join(timeout=10.0)
    assert not loop.is_alive()
    assert len(readers) - first_reader > 30 and set(readers[first_reader:]) == {loop.ident}
    span_s = ticks_run[-1] - ticks_run[0]
    assert 90.0 < (len(ticks_run) - 1) / span_s < 150.0
    assert "mocap datagrams skipped, unreadable (1 so far); last: message 7: error:" in caplog.text


def test_an_unreadable_mocap_datagram_is_said_and_the_periodic_loop_keeps_its_mocap(caplog):
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with (
        contextlib.closing(sender),
        ardupilot_companion(8, "control.rate_hz=100.0") as (companion, _ap),
        caplog.at_level("INFO"),
    ):
        assert companion.connect() == ()
        stop = threading.Event()
        loop = threading.Thread(target=companion.loop, args=(stop,))
        loop.start()
        truncated = natnet_codec.packet(natnet_codec.NAT_FRAMEOFDATA, b"\x01\x00")
        sender.sendto(truncated, natnet_source(companion)._sockets()[0].getsockname())
        time.sleep(0.3)
        sample = companion.mocap.latest("leader")
        age_s = None if sample is None else time.monotonic() - sample.received_s
        stop.set()
        loop.join(timeout=10.0)
    assert not loop.is_alive()
    assert "mocap datagrams skipped, unreadable (1 so far); last: message 7: error:" in caplog.text
    assert age_s is not None and age_s < 0.05  # frames still arrive, at 120 Hz


@pytest.mark.parametrize(
    ("flavour", "custom_mode", "name"),
    [
        (Px4(), 6 << 16, "OFFBOARD (393216)"),
        (Px4(), 3 << 16, "POSCTL (196608)"),
        (Px4(), (6 << 24) | (4 << 16), "AUTO.LAND (100925440)"),
        (Px4(), (3 << 24) | (4 << 16), "AUTO.LOITER (50593792)"),
        (Px4(), 9 << 16, "main mode 9 (589824)"),
        (ArduCopter(), 20, "GUIDED_NOGPS (20)"),
        (ArduCopter(), 5, "LOITER (5)"),
        (ArduCopter(), 9, "LAND (9)"),
        (ArduCopter(), 99, "unknown mode (99)"),
    ],
)
def test_a_heartbeats_mode_is_named_as_its_autopilot_names_it(flavour, custom_mode, name):
    assert flavour.mode_name(custom_mode) == name


def test_the_mocap_inputs_repeating_faults_are_said_at_the_first_and_every_hundred_more(caplog):
    """Between ticks the loop says each repeating mocap fault at its first, then once it has
    grown by REPORT_EVERY, with the count and the last reason; a fault that stops growing is
    not said again."""
    with ardupilot_companion(8) as (companion, _ap), caplog.at_level("INFO"):
        said = _FaultsSaid()
        mocap = companion.mocap
        mocap.bad_samples, mocap.last_bad_sample = 1, "leader in frame 7: quaternion not finite"
        companion.state.filter = dataclasses.replace(companion.state.filter, rejected_samples=2)
        companion._say_input_faults(said)
        mocap.bad_samples = REPORT_EVERY  # 99 more since the first: not yet
        companion._say_input_faults(said)
        mocap.bad_samples = REPORT_EVERY + 1
        companion._say_input_faults(said)
    lines = [r.getMessage() for r in caplog.records]
    skipped = [line for line in lines if "rigid-body samples skipped" in line]
    text = "[leader] mocap rigid-body samples skipped, no pose ({} so far; each a missing sample)"
    last = "; last: leader in frame 7: quaternion not finite"
    assert skipped == [text.format(1) + last, text.format(REPORT_EVERY + 1) + last]
    rejected = [line for line in lines if "samples rejected" in line]
    assert len(rejected) == 1 and rejected[0].endswith("neither flown nor forwarded): 2 so far")
    assert not any("datagrams skipped" in line for line in lines)
