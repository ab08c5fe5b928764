"""The emulated PX4's protocol state machine, fed decoded messages and a time (no sockets; one
request goes over its UDP endpoint)."""

from __future__ import annotations

import math
import socket
import struct
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav
from pymavlink.generator.mavcrc import x25crc

from coop_fc.adapters import mavlink_signing
from sitl.autopilot import ned
from sitl.autopilot.ardu_emulator import ArduCopterEmulator
from sitl.autopilot.ardu_params import SPECS as ARDU_SPECS
from sitl.autopilot.battery import Battery
from sitl.autopilot.mavlink_endpoint import LINK_API, LINK_GCS, MavlinkEndpoint, Signing
from sitl.autopilot.px4_emulator import Px4Emulator
from sitl.autopilot.px4_estimator import InertialSample
from sitl.autopilot.px4_params import ParamTable, decode_int32, encode_int32
from sitl.autopilot.px4_timesync import CONVERGENCE_SAMPLES, Timesync
from tests.netutil import free_udp_port

CLIENT = (1, 191)  # a companion on the vehicle's own system id
LEVEL = InertialSample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)


def decoded(msg: Any, src: tuple[int, int] = CLIENT) -> Any:
    enc = mav.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return mav.MAVLink(None).parse_buffer(msg.pack(enc))[0]


def with_thrust_body(msg: Any, thrust_body: tuple[float, float, float]) -> Any:
    """A SET_ATTITUDE_TARGET frame carrying the thrust_body extension, re-framed by hand
    (this pymavlink dialect does not know the extension)."""
    enc = mav.MAVLink(None, srcSystem=CLIENT[0], srcComponent=CLIENT[1])
    frame = bytearray(msg.pack(enc))
    payload = bytes(frame[10 : 10 + frame[1]]).ljust(39, b"\0") + struct.pack("<3f", *thrust_body)
    header = bytes([0xFD, len(payload)]) + bytes(frame[2:10])
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([msg.crc_extra]))
    raw = header + payload + struct.pack("<H", crc.crc)
    return mav.MAVLink(None).parse_buffer(raw)[0]


class Rig:
    """An emulator plus a clock; `send` returns the replies."""

    def __init__(self, **params: float) -> None:
        self.ap = Px4Emulator(ParamTable(params), boot_s=0.0)
        self.t = 0.0
        self.ap.update(self.t, LEVEL, on_ground=True)

    def send(self, msg: Any, src: tuple[int, int] = CLIENT, link: int = LINK_API) -> list[Any]:
        return [m for m, _ in self.ap.handle(decoded(msg, src), self.t, link)]

    def advance(self, dt: float, on_ground: bool = True) -> list[Any]:
        out = []
        steps = max(1, round(dt / 0.01))
        for _ in range(steps):
            self.t += dt / steps
            out += [m for m, _ in self.ap.update(self.t, LEVEL, on_ground)]
        return out

    def command(self, cmd: int, *p: float, target: tuple[int, int] = (1, 1)) -> list[Any]:
        params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
        return self.send(mav.MAVLink_command_long_message(*target, cmd, 0, *params))

    def vision(self, n: float = 1.0, e: float = 2.0, d: float = -0.1, usec: int = 0) -> list[Any]:
        return self.send(mav.MAVLink_vision_position_estimate_message(usec, n, e, d, 0, 0, 0))

    def attitude(self, mask: int = 7, q: tuple[float, ...] = (1, 0, 0, 0), thrust: float = 0.4,
                 rates: tuple[float, float, float] = (0, 0, 0), target: int = 1) -> list[Any]:
        msg = mav.MAVLink_set_attitude_target_message(
            0, target, 1, mask, list(q), *rates, thrust)
        return [m for m, _ in self.ap.handle(with_thrust_body(msg, (0.1, 0.2, -0.7)), self.t, 0)]

    def heartbeat(self) -> Any:
        return self.ap._build("HEARTBEAT")


def ack(replies: list[Any], command: int) -> Any:
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK" and m.command == command]
    assert len(acks) == 1, replies
    return acks[0]


def texts(replies: list[Any]) -> list[str]:
    return [m.text for m in replies if m.get_type() == "STATUSTEXT"]


def test_heartbeat_encodes_px4_modes_and_status() -> None:
    rig = Rig()
    hb = rig.heartbeat()
    assert (hb.type, hb.autopilot) == (2, mav.MAV_AUTOPILOT_PX4)
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (29, 50593792, 3)  # HOLD
    rig.vision()
    rig.attitude()
    assert ack(rig.command(176, 1, 6, 0), 176).result == mav.MAV_RESULT_ACCEPTED
    ack(rig.command(400, 1), 400)
    hb = rig.heartbeat()
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (145, 393216, 4)  # OFFBOARD armed


def test_arming_needs_a_fused_vision_pose_and_says_why() -> None:
    rig = Rig()
    replies = rig.command(400, 1, 21196)  # forced: MAVLink arming still runs the checks
    assert ack(replies, 400).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(replies) == ["Arming denied: no vision pose fused"]
    assert ack(replies, 400).target_system == 1 and ack(replies, 400).target_component == 191
    rig.vision()
    assert ack(rig.command(400, 1), 400).result == mav.MAV_RESULT_ACCEPTED
    # The pose goes stale after EKF2_NOAID_TOUT (5 s): HOLD fails over to LAND.
    rig.advance(4.9)
    assert rig.ap.mode.name == "AUTO_LOITER"
    replies = rig.advance(0.2)
    assert rig.ap.mode.name == "AUTO_LAND" and any("Failsafe" in t for t in texts(replies))


def test_local_position_ned_only_while_the_position_is_valid() -> None:
    """PX4's stream sends LOCAL_POSITION_NED only with xy_valid and v_xy_valid: from the first
    fused vision pose until EKF2_NOAID_TOUT after the last."""
    rig = Rig(EKF2_NOAID_TOUT=2_000_000)
    assert rig.ap._build("LOCAL_POSITION_NED") is None
    rig.vision()
    rig.advance(1.9)
    msg = rig.ap._build("LOCAL_POSITION_NED")
    assert (msg.x, msg.y, msg.z) == pytest.approx((1.0, 2.0, -0.1))
    rig.advance(0.2)
    assert rig.ap._build("LOCAL_POSITION_NED") is None
    rig.vision()
    assert rig.ap._build("LOCAL_POSITION_NED") is not None
    # Set over MAVLink, EKF2_NOAID_TOUT takes effect at once.
    rig.send(mav.MAVLink_param_set_message(1, 1, b"EKF2_NOAID_TOUT", encode_int32(500_000),
                                           mav.MAV_PARAM_TYPE_INT32))
    rig.advance(0.6)
    assert rig.ap._build("LOCAL_POSITION_NED") is None


@pytest.mark.parametrize("estimator_type, fused", [(0, True), (2, True), (3, True), (6, False),
                                                    (8, False)])
def test_odometry_is_fused_only_when_vision_typed(estimator_type: int, fused: bool) -> None:
    rig = Rig()
    nan21 = [math.nan] * 21
    replies = rig.send(mav.MAVLink_odometry_message(
        0, mav.MAV_FRAME_LOCAL_FRD, mav.MAV_FRAME_BODY_FRD, 3.0, 4.0, -1.0, [1, 0, 0, 0],
        0, 0, 0, 0, 0, 0, nan21, nan21, 0, estimator_type, 100))
    assert rig.ap.estimator.position_valid(rig.t) is fused
    if fused:
        assert rig.ap.estimator.position_ned_m == (3.0, 4.0, -1.0)
    else:
        assert texts(replies) and "ODOMETRY" in texts(replies)[0]


def test_odometry_enu_frame_is_converted_and_att_pos_mocap_is_not_fused() -> None:
    rig = Rig()
    nan21 = [math.nan] * 21
    rig.send(mav.MAVLink_odometry_message(
        0, mav.MAV_FRAME_LOCAL_ENU, mav.MAV_FRAME_BODY_FRD, 3.0, 4.0, 1.0, [1, 0, 0, 0],
        0, 0, 0, 0, 0, 0, nan21, nan21, 0, 2, 100))
    assert rig.ap.estimator.position_ned_m == (4.0, 3.0, -1.0)
    rig2 = Rig()
    replies = rig2.send(
        mav.MAVLink_att_pos_mocap_message(0, [1, 0, 0, 0], 1, 2, 3, [math.nan] * 21)
    )
    assert not rig2.ap.estimator.position_valid(rig2.t)
    assert texts(replies) == [
        "ATT_POS_MOCAP is not fused by EKF2: send VISION_POSITION_ESTIMATE or ODOMETRY"[:50]
    ]


def test_offboard_needs_a_fresh_stream_and_loss_triggers_the_configured_failsafe() -> None:
    rig = Rig(COM_OBL_RC_ACT=4)  # Land
    rig.vision()
    replies = rig.command(176, 1, 6, 0)
    assert ack(replies, 176).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(replies) == ["Switching to Offboard is currently not available"]
    rig.attitude()  # proof of life counts in any mode
    assert ack(rig.command(176, 1, 6, 0), 176).result == mav.MAV_RESULT_ACCEPTED
    ack(rig.command(400, 1), 400)
    for _ in range(9):  # 0.9 s more of vision only: still within COM_OF_LOSS_T = 1 s
        rig.advance(0.1)
        rig.vision()
    assert rig.ap.mode.name == "OFFBOARD"
    rig.advance(0.15)
    assert rig.ap.mode.name == "AUTO_LAND" and rig.ap.system_status() == mav.MAV_STATE_CRITICAL


def test_set_attitude_target_is_read_as_px4_reads_it() -> None:
    rig = Rig()
    rig.vision()
    rig.attitude()
    rig.command(176, 1, 6, 0)
    ack(rig.command(400, 1), 400)
    q = ned.quat_from_euler(0.1, -0.2, 0.3)
    rig.attitude(mask=7, q=q, thrust=0.6)
    cmd = rig.ap.command()
    assert cmd is not None and cmd.q_ned_frd == pytest.approx(q, abs=1e-6)  # used as is
    assert cmd.thrust_body == pytest.approx((0.0, 0.0, -0.6))  # multicopter: z = -thrust
    rig.attitude(mask=7 | 64, thrust=0.6)
    cmd = rig.ap.command()
    assert cmd is not None and cmd.thrust_body == (0.0, 0.0, 0.0)  # THROTTLE_IGNORE: thrust 0
    rig.attitude(mask=7 | 32, thrust=0.6)
    cmd = rig.ap.command()
    assert cmd is not None and cmd.thrust_body == pytest.approx((0.1, 0.2, -0.7))  # thrust_body
    rig.attitude(mask=128 | 4, rates=(0.1, -0.2, 0.3), thrust=0.5)
    cmd = rig.ap.command()
    assert cmd is not None
    assert cmd.q_ned_frd is None and cmd.rates_frd_rad_s == pytest.approx((0.1, -0.2, 0.0))
    # Attitude ignored and roll rate ignored: nothing, not even proof of life.
    signal_before = rig.ap._signal_at_s
    rig.t += 0.5
    rig.attitude(mask=128 | 1, thrust=0.5)
    assert rig.ap._signal_at_s == signal_before
    # Another system's setpoint is ignored and counted.
    rig.attitude(target=7, thrust=0.9)
    assert rig.ap.counters.ignored_other_target == 1
    rig.attitude(mask=7, q=(math.nan, 0, 0, 0))
    rig.attitude(mask=7, q=(0, 0, 0, 0))
    assert rig.ap.counters.rejected_setpoints == 2


def test_setpoints_act_only_in_offboard() -> None:
    rig = Rig()
    rig.vision()
    ack(rig.command(400, 1), 400)
    rig.attitude(mask=7, q=ned.quat_from_euler(0.0, -0.5, 0.0), thrust=0.9)
    rig.advance(0.02)
    cmd = rig.ap.command()  # HOLD: the emulator's own position hold, level-ish, not 0.9
    assert cmd is not None and cmd.collective < 0.9 and cmd.q_ned_frd is not None
    assert ned.euler_from_quat(cmd.q_ned_frd)[1] == pytest.approx(0.0, abs=0.05)


def test_disarm_refused_in_air_unless_forced_and_auto_disarm_after_preflight_timeout() -> None:
    rig = Rig()
    rig.vision()
    ack(rig.command(400, 1), 400)
    rig.advance(0.2, on_ground=False)  # contact lost briefly: still landed (hysteresis)
    # (as tuples: an assert on the attribute alone would narrow it, for the type check, for the
    # rest of the test)
    assert (rig.ap.armed, rig.ap.on_ground) == (True, True)
    rig.advance(0.2, on_ground=False)
    assert (rig.ap.armed, rig.ap.on_ground) == (True, False)
    rig.vision()
    replies = rig.command(400, 0)
    assert ack(replies, 400).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(replies) == ["Disarming denied: not landed"]
    assert ack(rig.command(400, 0, 21196), 400).result == mav.MAV_RESULT_ACCEPTED
    rig2 = Rig(COM_DISARM_PRFLT=2.0)
    rig2.vision()
    ack(rig2.command(400, 1), 400)
    for _ in range(25):
        rig2.advance(0.1)
        rig2.vision()
    assert not rig2.ap.armed


def test_commands_requests_and_intervals() -> None:
    rig = Rig()
    assert ack(rig.command(31000), 31000).result == mav.MAV_RESULT_UNSUPPORTED
    replies = rig.command(512, 148)
    assert ack(replies, 512).result == mav.MAV_RESULT_ACCEPTED
    version = next(m for m in replies if m.get_type() == "AUTOPILOT_VERSION")
    needed = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
              | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
              | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
    assert version.capabilities & needed == needed
    assert ack(rig.command(520, 1), 520).result == mav.MAV_RESULT_ACCEPTED
    assert ack(rig.command(512, 242), 512).result == mav.MAV_RESULT_DENIED  # no home yet
    rig.vision()
    rig.advance(0.01)
    assert ack(rig.command(512, 242), 512).result == mav.MAV_RESULT_ACCEPTED
    assert ack(rig.command(512, 9999), 512).result == mav.MAV_RESULT_DENIED
    assert ack(rig.command(511, 0, 1e6), 511).result == mav.MAV_RESULT_FAILED  # HEARTBEAT
    assert ack(rig.command(511, 30, 1e6 / 7), 511).result == mav.MAV_RESULT_ACCEPTED
    assert rig.ap.streams[LINK_API].interval_us("ATTITUDE") == round(1e6 / 7)
    assert rig.ap.streams[LINK_GCS].interval_us("ATTITUDE") == round(1e6 / 15)  # per link
    assert rig.command(400, 1, target=(2, 1)) == []  # another system: silently ignored
    hb_base = rig.heartbeat().base_mode
    assert ack(rig.send(mav.MAVLink_set_mode_message(1, 1, 6 << 16)), 176).result == 1
    assert rig.heartbeat().base_mode == hb_base  # OFFBOARD refused: no stream


@pytest.mark.parametrize("request_params", [(512, 300), (519, 1)],
                         ids=["request_message", "request_protocol_version"])
def test_protocol_version_is_answered_as_px4_answers_it(request_params) -> None:
    """PX4's mavlink module sends PROTOCOL_VERSION (version 200, min 100, max 200), then
    ACCEPTED; the emulator once answered DENIED (REQUEST_MESSAGE) and UNSUPPORTED (the legacy
    command). Over its UDP endpoint, read off the wire: pymavlink's dialect has no such
    message, so the frame is checked by hand."""
    ap = Px4Emulator(ParamTable({}), boot_s=0.0)
    ep = MavlinkEndpoint(1, free_udp_port(), 0, free_udp_port(), 0)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(1.0)
    try:
        enc = mav.MAVLink(None, srcSystem=CLIENT[0], srcComponent=CLIENT[1])
        cmd, p1 = request_params
        client.sendto(mav.MAVLink_command_long_message(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0)
                      .pack(enc), ep.links[LINK_API].sock.getsockname())
        msgs: list[Any] = []
        deadline = time.monotonic() + 1.0
        while not msgs and time.monotonic() < deadline:
            msgs = ep.receive(LINK_API)
        ep.send(ap.handle(msgs[0], 0.1, LINK_API))
        frames: list[bytes] = []
        while len(frames) < 2:
            frames.append(client.recv(65535))
    finally:
        client.close()
        ep.close()
    by_id = {f[7] | f[8] << 8 | f[9] << 16: f for f in frames}  # MAVLink 2 only (0xFD)
    assert all(f[0] == 0xFD for f in frames)
    frame = by_id[300]
    length = frame[1]
    crc = x25crc(frame[1:10 + length])
    crc.accumulate(bytes([217]))  # PROTOCOL_VERSION's CRC_EXTRA
    assert struct.unpack("<H", frame[10 + length:12 + length])[0] == crc.crc
    assert (frame[5], frame[6]) == (1, 1)
    payload = frame[10:10 + length].ljust(22, b"\0")
    assert struct.unpack("<HHH", payload[:6]) == (200, 100, 200)
    ack_frame = mav.MAVLink(None).parse_buffer(by_id[mav.MAVLINK_MSG_ID_COMMAND_ACK])[0]
    assert (ack_frame.command, ack_frame.result) == (cmd, mav.MAV_RESULT_ACCEPTED)


def _board_uid(emulator: Any, sysid: int) -> int:
    """The uid of the AUTOPILOT_VERSION `emulator` answers REQUEST_MESSAGE with."""
    ask = mav.MAVLink_command_long_message(sysid, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    replies = [m for m, _ in emulator.handle(decoded(ask, (sysid, 191)), 0.0, LINK_API)]
    return int(next(m for m in replies if m.get_type() == "AUTOPILOT_VERSION").uid)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_every_emulated_vehicle_reports_a_board_uid_of_its_own(flavour: str) -> None:
    # The SITL gives vehicle i system id i + 1: one uid per vehicle, as real boards, so that
    # two companions reaching one vehicle show the team one autopilot and two do not.
    def emulator(sysid: int) -> Any:
        if flavour == "px4":
            return Px4Emulator(ParamTable({"MAV_SYS_ID": sysid}), boot_s=0.0)
        table = ParamTable({"SYSID_THISMAV": sysid}, ARDU_SPECS, bytewise=False)
        return ArduCopterEmulator(table, boot_s=0.0)

    uids = [_board_uid(emulator(sysid), sysid) for sysid in (1, 2, 3)]
    assert len(set(uids)) == 3 and 0 not in uids
    if flavour == "px4":  # what the companion's tests read as vehicle 0's board
        assert uids[0] == 0x5349544C00000001


def test_params_ping_and_timesync() -> None:
    rig = Rig(MAV_SYS_ID=1)
    values = rig.send(mav.MAVLink_param_request_list_message(1, 1))
    assert [v.param_index for v in values] == list(range(len(values)))
    by_name = {v.param_id: v for v in values}
    assert decode_int32(by_name["EKF2_EV_CTRL"].param_value) == 15
    assert by_name["EKF2_EV_CTRL"].param_type == mav.MAV_PARAM_TYPE_INT32
    (v,) = rig.send(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.3, 9))
    assert v.param_value == pytest.approx(0.3, rel=1e-6)
    assert rig.ap.params["COM_OF_LOSS_T"] == pytest.approx(0.3, rel=1e-6)
    replies = rig.send(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 99.0, 9))
    assert rig.ap.params["COM_OF_LOSS_T"] == pytest.approx(0.3, rel=1e-6)
    assert "rejected" in texts(replies)[0]
    # A set of the other type, as PX4 takes it: nothing written, nothing answered.
    assert rig.send(mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 4.0, 9)) == []
    assert rig.ap.params["COM_OBL_RC_ACT"] == 0.0
    (v,) = rig.send(mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", encode_int32(4), 6))
    assert decode_int32(v.param_value) == 4 and rig.ap.params["COM_OBL_RC_ACT"] == 4.0
    (pong,) = rig.send(mav.MAVLink_ping_message(123, 7, 0, 0), src=(42, 3))
    assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (123, 7, 42, 3)
    rig.t = 2.5
    (ts,) = rig.send(mav.MAVLink_timesync_message(0, 555))
    assert (ts.tc1, ts.ts1) == (2_500_000_000, 555)


def test_telemetry_rates_per_link() -> None:
    rig = Rig()
    rig.vision()  # LOCAL_POSITION_NED needs a valid position
    counts: dict[int, dict[str, int]] = {LINK_API: {}, LINK_GCS: {}}
    for k in range(1000):
        for link in (LINK_API, LINK_GCS):
            for m in rig.ap.telemetry(k * 0.001, link):
                counts[link][m.get_type()] = counts[link].get(m.get_type(), 0) + 1
    api, gcs = counts[LINK_API], counts[LINK_GCS]
    assert api["HEARTBEAT"] == gcs["HEARTBEAT"] == 1
    assert api["ATTITUDE"] == 100 and api["ATTITUDE_QUATERNION"] == 50
    assert api["LOCAL_POSITION_NED"] == 30 and api["SYS_STATUS"] == 5
    assert gcs["ATTITUDE"] == 15 and "ODOMETRY" not in gcs


def test_attitude_target_echoes_the_tracked_setpoint_and_sys_status_health() -> None:
    rig = Rig()
    status = rig.ap._build("SYS_STATUS")
    prearm, vision = mav.MAV_SYS_STATUS_PREARM_CHECK, mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    assert status.onboard_control_sensors_present & prearm
    assert not status.onboard_control_sensors_health & (prearm | vision)
    rig.vision()
    status = rig.ap._build("SYS_STATUS")
    assert status.onboard_control_sensors_health & prearm
    assert status.onboard_control_sensors_health & vision
    rig.attitude()
    rig.command(176, 1, 6, 0)
    ack(rig.command(400, 1), 400)
    q = ned.quat_from_euler(0.0, -0.15, 1.0)
    rig.attitude(mask=7, q=q, thrust=0.55)
    echo = rig.ap._build("ATTITUDE_TARGET")
    assert echo.q == pytest.approx(list(q), abs=1e-6) and echo.thrust == pytest.approx(0.55)


def position_target(target: int = 1, n: float = 1.0) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED: position and yaw given (LOCAL_NED)."""
    return mav.MAVLink_set_position_target_local_ned_message(
        0, target, 1, mav.MAV_FRAME_LOCAL_NED, 0b100111111000, n, 0.0, -1.0,
        0, 0, 0, 0, 0, 0, 0.0, 0)


def test_setpoints_addressed_to_system_0_count() -> None:
    rig = Rig()
    rig.vision()
    rig.attitude(target=0)
    assert rig.ap._signal_fresh() and rig.ap.counters.ignored_other_target == 0
    rig.t += 2.0
    rig.vision()
    rig.send(position_target(target=0))
    assert rig.ap._signal_fresh() and rig.ap.counters.ignored_other_target == 0
    assert ack(rig.command(176, 1, 6, 0), 176).result == mav.MAV_RESULT_ACCEPTED


def test_non_finite_values_only_in_fields_the_mask_selects_reject_a_setpoint() -> None:
    rig = Rig()
    nan = math.nan
    rig.attitude(mask=7, rates=(nan, nan, nan))  # rates ignored
    rig.attitude(mask=7 | 64, thrust=nan)  # thrust ignored
    rig.attitude(mask=7 | 32, thrust=nan)  # thrust_body used instead
    rig.attitude(mask=128 | 4, q=(nan, nan, nan, nan), rates=(0.1, 0.2, nan))  # rates branch
    assert rig.ap.counters.rejected_setpoints == 0
    assert rig.ap._setpoint is not None and rig.ap._setpoint.kind == "rates"
    rig.attitude(mask=7, thrust=nan)
    rig.attitude(mask=3, rates=(0, 0, nan))  # attitude with the yaw rate selected
    rig.attitude(mask=128, rates=(nan, 0, 0))
    assert rig.ap.counters.rejected_setpoints == 3


def test_a_position_setpoint_stream_is_no_offboard_signal_without_a_local_position() -> None:
    rig = Rig()
    rig.send(position_target())
    assert not rig.ap._signal_fresh()
    replies = rig.command(176, 1, 6, 0)
    assert ack(replies, 176).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    rig.vision()
    assert rig.ap._signal_fresh()  # the same setpoint counts once the position is valid
    assert ack(rig.command(176, 1, 6, 0), 176).result == mav.MAV_RESULT_ACCEPTED
    ack(rig.command(400, 1), 400)
    for _ in range(52):  # the stream goes on, the pose stops: the signal is lost with it
        rig.advance(0.1)
        rig.send(position_target())
    assert rig.ap.mode.name != "OFFBOARD" and rig.ap.failsafe


def armed_in_offboard(**params: float) -> Rig:
    rig = Rig(**params)
    rig.vision()
    rig.attitude()
    assert ack(rig.command(176, 1, 6, 0), 176).result == mav.MAV_RESULT_ACCEPTED
    ack(rig.command(400, 1), 400)
    return rig


def fly(rig: Rig, seconds: float, setpoints: bool) -> None:
    """`seconds` in the air with the pose forwarded at 10 Hz, and setpoints if asked."""
    for _ in range(round(seconds / 0.1)):
        rig.vision()
        if setpoints:
            rig.attitude()
        rig.advance(0.1, on_ground=False)


def test_a_commanded_land_needs_a_position_as_px4s_mode_requirements() -> None:
    """PX4's Land needs its relaxed local position: without one NAV_LAND is refused (the
    offboard-loss fallback still descends); with one it lands."""
    rig = armed_in_offboard(EKF2_NOAID_TOUT=1_000_000)
    rig.advance(1.2, on_ground=False)  # no pose for longer than EKF2_NOAID_TOUT
    replies = rig.command(mav.MAV_CMD_NAV_LAND)
    assert ack(replies, mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(replies) == ["Switching to AUTO_LAND denied: no position estimate"[:50]]
    assert rig.ap.user_mode.name == "OFFBOARD"
    rig.vision()
    replies = rig.command(mav.MAV_CMD_NAV_LAND)
    assert ack(replies, mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_ACCEPTED
    assert rig.ap.mode.name == "AUTO_LAND"


def test_land_taking_over_from_offboard_starts_from_the_thrust_flown() -> None:
    """Under offboard attitude setpoints PX4's position controller is off (nothing winds up) and
    its hover-thrust estimator follows the thrust flown (a carried load shows in it): the Land
    the offboard loss brings descends from that thrust, not from MPC_THR_HOVER."""
    rig = armed_in_offboard(COM_OBL_RC_ACT=4)
    for _ in range(100):  # 10 s in offboard at 0.62, more than MPC_THR_HOVER (0.5): a load
        rig.vision(d=-1.0)
        rig.attitude(thrust=0.62)
        rig.advance(0.1, on_ground=False)
    assert rig.ap.hover_thrust == pytest.approx(0.62, abs=0.002)
    while rig.ap.mode.name == "OFFBOARD":  # the setpoints stop: COM_OF_LOSS_T, then Land
        rig.vision(d=-1.0)
        rig.advance(0.01, on_ground=False)
    assert rig.ap.mode.name == "AUTO_LAND"
    # At rest, MPC_LAND_SPEED (0.7 m/s) asked: the P term alone (MPC_Z_VEL_P_ACC 4) below hover.
    expected = 0.62 * (1.0 - 4.0 * 0.7 / 9.80665)
    cmd = rig.ap.command()
    assert cmd is not None and cmd.collective == pytest.approx(expected, abs=0.01)


@pytest.mark.parametrize(("action", "fallback"), [(0, "POSCTL"), (4, "AUTO_LAND"),
                                                  (5, "AUTO_LOITER")])
def test_offboard_returns_when_the_setpoints_resume(action: int, fallback: str) -> None:
    rig = armed_in_offboard(COM_OBL_RC_ACT=action)
    fly(rig, 1.5, setpoints=False)
    hb = rig.heartbeat()
    assert rig.ap.mode.name == fallback and hb.system_status == mav.MAV_STATE_CRITICAL
    fly(rig, 0.1, setpoints=True)
    hb = rig.heartbeat()
    assert (hb.custom_mode, hb.system_status) == (393216, mav.MAV_STATE_ACTIVE)  # OFFBOARD
    assert rig.ap.armed and not rig.ap.failsafe


@pytest.mark.parametrize("action", [6, 7])
def test_offboard_loss_terminate_and_disarm_end_the_flight(action: int) -> None:
    rig = armed_in_offboard(COM_OBL_RC_ACT=action)
    fly(rig, 1.5, setpoints=False)
    assert not rig.ap.armed and rig.ap.terminated is (action == 6)
    fly(rig, 1.0, setpoints=True)  # the setpoints resume: the flight stays ended
    assert not rig.ap.armed and rig.ap.terminated is (action == 6)
    assert rig.heartbeat().system_status != mav.MAV_STATE_ACTIVE


def test_com_obl_rc_act_set_in_flight_decides_the_fallback_even_during_the_loss() -> None:
    rig = armed_in_offboard(COM_OBL_RC_ACT=0)  # Position

    def set_action(action: int) -> None:
        rig.send(mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", encode_int32(action),
                                               mav.MAV_PARAM_TYPE_INT32))

    fly(rig, 0.5, setpoints=True)
    set_action(5)  # Hold
    fly(rig, 1.5, setpoints=False)
    assert rig.ap.mode.name == "AUTO_LOITER" and rig.ap.failsafe
    set_action(4)  # Land, while the signal is still lost
    fly(rig, 0.1, setpoints=False)
    assert rig.ap.mode.name == "AUTO_LAND" and rig.ap.failsafe


def test_a_commanded_mode_ends_the_failsafe_and_the_lost_position_fallback_clears() -> None:
    rig = armed_in_offboard()
    fly(rig, 1.5, setpoints=False)
    # (as tuples: an assert on `failsafe` alone would narrow it for the rest of the test)
    assert (rig.ap.mode.name, rig.ap.failsafe) == ("POSCTL", True)
    assert ack(rig.command(176, 1, 4, 3), 176).result == mav.MAV_RESULT_ACCEPTED  # HOLD
    fly(rig, 0.5, setpoints=True)  # the stream no longer brings OFFBOARD back
    assert (rig.ap.mode.name, rig.ap.failsafe) == ("AUTO_LOITER", False)
    rig.advance(5.2, on_ground=False)  # no pose for longer than EKF2_NOAID_TOUT (5 s)
    assert (rig.ap.mode.name, rig.ap.failsafe) == ("AUTO_LAND", True)
    fly(rig, 0.1, setpoints=False)
    assert (rig.ap.mode.name, rig.ap.failsafe) == ("AUTO_LOITER", False)


def answer_timesync(rig: Rig, peer_offset_s: float, replies: int) -> None:
    """Answer the emulator's TIMESYNC requests as a peer whose clock reads boot + offset."""
    for _ in range(replies):
        rig.t += 0.1
        ts1 = round(rig.t * 1e9)  # the emulator's request, sent now
        tc1 = round((rig.t + 0.001 + peer_offset_s) * 1e9)  # read by the peer 1 ms later
        rig.t += 0.002
        rig.send(mav.MAVLink_timesync_message(tc1, ts1))


def test_vision_is_fused_at_its_synced_stamp_only_within_ekf2s_window() -> None:
    rig = Rig()
    peer_s = 1000.0  # the peer's clock reads the emulator's boot clock + 1000 s

    def peer_us(age_s: float = 0.0) -> int:
        return round((rig.t + peer_s - age_s) * 1e6)

    rig.vision(n=1.0, usec=10**15)  # not synced: stamped at reception, as PX4's sync_stamp
    answer_timesync(rig, peer_s, 499)
    rig.vision(n=2.0, usec=peer_us(age_s=0.5))  # PX4 converges after 500 samples
    assert rig.ap.estimator.position_ned_m[0] == 2.0
    answer_timesync(rig, peer_s, 1)
    rig.vision(n=2.25, usec=peer_us(age_s=0.02))  # 20 ms old: fused (inside the gate)
    assert rig.ap.estimator.position_ned_m[0] == 2.25
    for usec in (peer_us(age_s=0.15), peer_us(age_s=-0.2), 10**15, 0):  # old, ahead, absurd
        rig.vision(n=9.0, usec=usec)
    nan21 = [math.nan] * 21
    rig.send(mav.MAVLink_odometry_message(
        peer_us(age_s=0.5), mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, 9.0, 0.0, 0.0,
        [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, nan21, nan21, 0, 2, 100))
    assert rig.ap.estimator.position_ned_m[0] == 2.25 and rig.ap.counters.mistimed_poses == 5
    assert rig.ap.timesync[LINK_API].offset_us == pytest.approx(-peer_s * 1e6, abs=100)
    # The GCS link's peer never answered: its stamps are not read.
    rig.send(mav.MAVLink_vision_position_estimate_message(0, 2.5, 2.0, -0.1, 0, 0, 0),
             link=LINK_GCS)
    assert rig.ap.estimator.position_ned_m[0] == 2.5


def test_timesync_takes_quick_round_trips_and_restarts_after_a_jump() -> None:
    sync = Timesync()

    def round_trip(sent_us: int, peer_ahead_us: int) -> None:  # 2 ms, read by the peer at 1 ms
        sync.reply(sent_us + 2_000, (sent_us + 1_000 + peer_ahead_us) * 1000, sent_us * 1000)

    sync.reply(now_us=50_000, tc1_ns=7 * 10**9, ts1_ns=10_000_000)  # 40 ms round trip: unused
    assert sync.samples == 0
    for k in range(CONVERGENCE_SAMPLES):
        round_trip(1_000_000 + 100_000 * k, peer_ahead_us=5_000_000)
    assert sync.converged and sync.offset_us == pytest.approx(-5_000_000)
    assert sync.sync_stamp_us(5_000_000 + 1234, now_us=0) == pytest.approx(1234)
    for k in range(6):  # the peer's clock jumped by 1 s: the sixth far sample restarts
        round_trip(60_000_000 + 100_000 * k, peer_ahead_us=6_000_000)
        assert sync.converged is (k < 5)
    assert sync.sync_stamp_us(123, now_us=77) == 77.0


def test_the_battery_drains_only_while_armed_and_sys_status_and_battery_status_say_it() -> None:
    rig = Rig()
    rig.ap = Px4Emulator(ParamTable({}), boot_s=0.0, battery=Battery(50.0, 12.0))  # 0.2 %/s
    rig.ap.update(0.0, LEVEL, on_ground=True)
    rig.advance(10.0)  # disarmed: no drain
    assert rig.ap._build("SYS_STATUS").battery_remaining == 50
    rig.vision()
    rig.attitude()
    rig.command(176, 1, 6, 0)
    ack(rig.command(400, 1), 400)
    assert rig.ap.armed
    rig.advance(5.0)  # 1 % armed
    status, pack = rig.ap._build("SYS_STATUS"), rig.ap._build("BATTERY_STATUS")
    assert rig.ap.battery.charge_pct == pytest.approx(49.0, abs=1e-6)
    assert status.battery_remaining == int(rig.ap.battery.charge_pct)  # whole %, rounded down
    cell_mv = int(1000 * (3.5 + 0.55 * rig.ap.battery.charge_pct / 100))  # PX4's linear estimate
    assert status.voltage_battery == 4 * cell_mv
    assert pack.battery_remaining == status.battery_remaining
    assert pack.voltages[:4] == [cell_mv] * 4 and pack.voltages[4] == 65535
    assert pack.charge_state == mav.MAV_BATTERY_CHARGE_STATE_OK
    rig.ap.battery.charge_pct = 10.0
    assert rig.ap._build("BATTERY_STATUS").charge_state == mav.MAV_BATTERY_CHARGE_STATE_LOW
    rig.ap.battery.charge_pct = 5.0
    assert rig.ap._build("BATTERY_STATUS").charge_state == mav.MAV_BATTERY_CHARGE_STATE_CRITICAL


def test_an_update_integrates_over_the_time_since_the_last_update_not_the_last_message() -> None:
    """Messages are handled and telemetry sent between updates, at their own moment's clock: the
    next update's dt still runs from the update before (the battery drained at a quarter of
    its rate while setpoints streamed, and so did the outer loop's integrators)."""
    rig = Rig()
    rig.ap = Px4Emulator(ParamTable({}), boot_s=0.0, battery=Battery(50.0, 60.0))  # 1 %/s
    rig.ap.update(0.0, LEVEL, on_ground=True)
    rig.vision()
    rig.attitude()
    rig.command(176, 1, 6, 0)
    ack(rig.command(400, 1), 400)
    for k in range(1, 101):  # 1 s of updates at 100 Hz, a message and telemetry between each
        rig.t = k * 0.01 - 0.005
        rig.attitude()
        rig.ap.telemetry(rig.t, LINK_API)
        rig.t = k * 0.01
        rig.ap.update(rig.t, LEVEL, on_ground=True)
    assert rig.ap.battery.charge_pct == pytest.approx(49.0, abs=1e-6)


@pytest.mark.parametrize("required", [True, False], ids=["required", "optional"])
def test_a_keyed_endpoint_signs_its_frames_and_drops_the_unsigned_when_required(required):
    """Keyed, both links sign all they send; requiring signing (PX4 MAV_SIGN_CFG 1 or 2 on a
    UDP link), they drop what is not signed with the key, counted, but a radio's RADIO_STATUS;
    with MAV_SIGN_CFG 0 they read everything."""
    key = bytes(range(32))
    ep = MavlinkEndpoint(1, free_udp_port(), 0, free_udp_port(), 0,
                         signing=Signing(key, required))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(1.0)
    encoders = {}
    for name, sign_with in (("signed", key), ("stranger", bytes(32)), ("unsigned", None)):
        encoders[name] = mav.MAVLink(None, srcSystem=CLIENT[0], srcComponent=CLIENT[1])
        if sign_with is not None:
            mavlink_signing.set_up(encoders[name], sign_with, sign_outgoing=True, link_id=2)
    address = ep.links[LINK_API].sock.getsockname()
    try:
        for name, enc in encoders.items():
            client.sendto(mav.MAVLink_statustext_message(6, name.encode()).pack(enc), address)
        client.sendto(mav.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7)
                      .pack(encoders["unsigned"]), address)
        received: list[Any] = []
        deadline = time.monotonic() + 1.0
        while len(received) < (2 if required else 4) and time.monotonic() < deadline:
            received += ep.receive(LINK_API)
        time.sleep(0.05)
        received += ep.receive(LINK_API)
        ep.send_on(LINK_API, [mav.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)])
        frame = client.recv(65535)
    finally:
        client.close()
        ep.close()
    texts = sorted(m.text for m in received if m.get_type() == "STATUSTEXT")
    c = ep.counters()["api"]
    if required:
        assert texts == ["signed"] and (c.unsigned, c.bad_signature) == (1, 1)
    else:
        assert texts == ["signed", "stranger", "unsigned"] and c.unsigned == c.bad_signature == 0
    assert "RADIO_STATUS" in [m.get_type() for m in received]
    assert frame[2] & mav.MAVLINK_IFLAG_SIGNED and frame[-13] == LINK_API
    checker = mav.MAVLink(None)
    mavlink_signing.set_up(checker, key, sign_outgoing=False)
    assert checker.parse_char(frame).get_type() == "HEARTBEAT"  # signed with the key
