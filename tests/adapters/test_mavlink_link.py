"""pymavlink link against a scripted autopilot on loopback: the encoded fields are what matter."""

from __future__ import annotations

import math
import re
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from coop_fc.adapters import mavlink_signing
from coop_fc.adapters.autopilot import land
from coop_fc.adapters.link import REPORT_EVERY, AutopilotIdentity, LinkError
from coop_fc.adapters.mavlink_link import MavlinkLink, UdpUrl
from coop_fc.core import quat
from tests.adapters.fake_autopilot import FakeAutopilot, connected
from tests.netutil import free_udp_port


@pytest.fixture
def pair():
    port = free_udp_port()
    raw: list[tuple[str, bytes]] = []
    link = MavlinkLink(
        f"udpin:127.0.0.1:{port}",
        sysid=1,
        identity_window_s=0.15,
        command_timeout_s=0.15,
        command_retries=2,
        commanding_mode=6 << 16,
        on_raw=lambda d, _t, data: raw.append((d, data)),
    )
    ap = FakeAutopilot(port)
    link.connect(timeout_s=3.0)
    yield link, ap, raw
    link.close()
    ap.close()


def test_url_parsing_rejects_unknown_schemes():
    assert UdpUrl.parse("udpin:0.0.0.0:14540") == UdpUrl(True, "0.0.0.0", 14540)
    assert UdpUrl.parse("udpout:10.0.0.2:14580") == UdpUrl(False, "10.0.0.2", 14580)
    with pytest.raises(ValueError, match="udpin:HOST:PORT"):
        UdpUrl.parse("tcp:127.0.0.1:5760")


def test_companion_heartbeat_identifies_as_onboard_controller(pair):
    _link, ap, _raw = pair
    hb = ap.wait_for("HEARTBEAT")
    assert hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.get_srcSystem() == 1
    assert hb.get_srcComponent() == mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER


def test_attitude_target_fields_are_ned_frd_with_type_mask_7(pair):
    link, ap, raw = pair
    # Body tilted 0.3 rad about world north (ENU y): the FLU thrust axis points up and east.
    q_enu_flu = quat.from_axis_angle((0.0, 1.0, 0.0), 0.3)
    link.send_attitude_target(q_enu_flu, 0.62, 1234)
    msg = ap.wait_for("SET_ATTITUDE_TARGET")
    assert msg.type_mask == 7 and not msg.type_mask & 64
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert msg.time_boot_ms == 1234
    assert msg.thrust == pytest.approx(0.62)
    q = tuple(msg.q)
    assert q[0] >= 0.0
    # Thrust (FRD -z) points up and east, so FRD +z points down and west: NED (0, -sin, +cos).
    down_ned = quat.rotate(q, (0.0, 0.0, 1.0))
    assert down_ned == pytest.approx((0.0, -math.sin(0.3), math.cos(0.3)), abs=1e-6)
    # Body forward (FLU x, initially east) pitched down: NED (0, cos .3, sin .3).
    fwd_ned = quat.rotate(q, (1.0, 0.0, 0.0))
    assert fwd_ned == pytest.approx((0.0, math.cos(0.3), math.sin(0.3)), abs=1e-6)
    assert any(d == "out" for d, _ in raw) and any(d == "in" for d, _ in raw)


def test_yaw_north_is_identity_in_ned(pair):
    link, ap, _ = pair
    link.send_attitude_target(quat.from_yaw(math.pi / 2), 0.5, 1)
    q = ap.wait_for("SET_ATTITUDE_TARGET").q
    assert tuple(q) == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)


@pytest.mark.parametrize(
    ("q", "thrust"),
    [((math.nan, 0.0, 0.0, 0.0), 0.5), ((1.0, 0.0, 0.0, 0.0), 1.2), ((2.0, 0.0, 0.0, 0.0), 0.5)],
)
def test_bad_setpoint_is_refused_before_the_wire(pair, q, thrust):
    link, ap, _ = pair
    with pytest.raises(ValueError, match="refusing"):
        link.send_attitude_target(q, thrust, 1)
    time.sleep(0.1)
    assert not ap.of_type("SET_ATTITUDE_TARGET")


def test_vision_position_estimate_in_ned(pair):
    link, ap, _ = pair
    link.send_mocap((1.0, 2.0, 3.0), quat.IDENTITY, (0.0, 0.0, 0.0), 5_000_000, 0)
    msg = ap.wait_for("VISION_POSITION_ESTIMATE")
    assert (msg.x, msg.y, msg.z) == pytest.approx((2.0, 1.0, -3.0))
    assert msg.usec == 5_000_000
    # Facing east (ENU yaw 0) is NED yaw +90°.
    assert (msg.roll, msg.pitch, msg.yaw) == pytest.approx((0.0, 0.0, math.pi / 2), abs=1e-6)


def test_ardupilot_odometry_frames_and_vision_type():
    with connected("ardupilot") as (link, ap):
        link.send_mocap((1.0, 0.0, 2.0), quat.from_yaw(math.pi / 2), (0.0, 1.0, 0.0), 7, 0)
        msg = ap.wait_for("ODOMETRY")
        assert msg.frame_id == mavlink2.MAV_FRAME_LOCAL_FRD
        assert msg.child_frame_id == mavlink2.MAV_FRAME_BODY_FRD
        assert msg.estimator_type == mavlink2.MAV_ESTIMATOR_TYPE_VISION
        assert (msg.x, msg.y, msg.z) == pytest.approx((0.0, 1.0, -2.0))
        # Facing north, moving north at 1 m/s: body forward 1 m/s.
        assert (msg.vx, msg.vy, msg.vz) == pytest.approx((1.0, 0.0, 0.0), abs=1e-6)


def test_px4_odometry_without_a_velocity_estimate_goes_as_the_pose_alone():
    with connected(mocap_message="odometry") as (link, ap):
        link.send_mocap((1.0, 2.0, 3.0), quat.IDENTITY, None, 11, 0)
        msg = ap.wait_for("VISION_POSITION_ESTIMATE")
        assert (msg.x, msg.y, msg.z, msg.usec) == pytest.approx((2.0, 1.0, -3.0, 11))
        link.send_mocap((1.0, 2.0, 3.0), quat.IDENTITY, (1.0, 0.0, 0.0), 12, 0)
        assert ap.wait_for("ODOMETRY").time_usec == 12
        assert len(ap.of_type("VISION_POSITION_ESTIMATE")) == 1


def test_ardupilot_gets_no_odometry_without_a_velocity_estimate():
    with connected("ardupilot") as (link, ap):
        link.send_mocap((1.0, 0.0, 2.0), quat.IDENTITY, None, 21, 0)
        link.send_mocap((1.0, 0.0, 2.0), quat.IDENTITY, (0.0, 1.0, 0.0), 22, 0)
        assert ap.wait_for("ODOMETRY").time_usec == 22
        time.sleep(0.1)
        assert [m.time_usec for m in ap.of_type("ODOMETRY")] == [22]
        assert not ap.of_type("VISION_POSITION_ESTIMATE")


def test_command_is_retried_until_acknowledged(pair):
    link, ap, _ = pair
    attempts: list[int] = []

    def ack(msg):
        attempts.append(msg.confirmation)
        if msg.confirmation >= 1:
            ap.mav.command_ack_send(msg.command, 0, 0, 0, 1, 191)

    ap.reply["COMMAND_LONG"] = ack
    result = link.command(400, (1.0, 0.0))
    assert result.accepted and result.attempts == 2
    assert attempts == [0, 1]
    cmd = ap.of_type("COMMAND_LONG")[-1]
    assert (cmd.target_system, cmd.target_component, cmd.param1) == (1, 1, 1.0)


def test_an_ack_for_another_program_on_our_system_id_is_not_taken_for_ours(pair):
    """PX4 and ArduPilot send each COMMAND_ACK on every link, addressed to the requester: one
    for a second program on our system id (MAVROS, a GCS tool: another component) must not
    answer our command, nor must telemetry of another component of the vehicle be read."""
    link, ap, _ = pair
    other = mavlink2.MAVLink(ap, 1, 154)  # a second component of system 1 (a gimbal)

    def ack(msg):
        ap.mav.command_ack_send(msg.command, 0, 0, 0, 1, 240)  # for component 240, not 191
        if msg.confirmation >= 1:
            ap.mav.command_ack_send(msg.command, 4, 0, 0, 1, 191)  # ours: FAILED

    ap.reply["COMMAND_LONG"] = ack
    result = link.command(400, (1.0, 0.0))
    assert result.result == 4 and result.attempts == 2
    other.local_position_ned_send(0, 9.0, 9.0, -9.0, 0.0, 0.0, 0.0)
    time.sleep(0.2)
    assert link.telemetry().position_enu_m != (9.0, 9.0, 9.0)


def test_land_is_nav_land_where_the_vehicle_is(pair):
    link, ap, _ = pair
    ap.reply["COMMAND_LONG"] = lambda msg: ap.mav.command_ack_send(msg.command, 0, 0, 0, 1, 191)
    assert land(link).accepted
    cmd = ap.of_type("COMMAND_LONG")[-1]
    assert (cmd.command, cmd.target_system, cmd.target_component) == (21, 1, 1)
    assert (cmd.param1, cmd.param2, cmd.param3) == (0.0, 0.0, 0.0)
    # Yaw, latitude, longitude, altitude: NaN, the vehicle's own (no place of ours).
    assert all(math.isnan(v) for v in (cmd.param4, cmd.param5, cmd.param6, cmd.param7))


def test_command_without_ack_reports_timeout(pair):
    link, _ap, _ = pair
    result = link.command(176, (1.0, 6.0, 0.0))
    assert result.result is None and result.attempts == 3 and not result.accepted


def test_px4_integer_parameter_is_decoded_bytewise(pair):
    link, ap, _ = pair
    import struct

    def answer(msg):
        as_float = struct.unpack("<f", struct.pack("<i", 4))[0]
        ap.mav.param_value_send(b"COM_OBL_RC_ACT", as_float, mavlink2.MAV_PARAM_TYPE_INT32, 2, 0)

    ap.reply["PARAM_REQUEST_READ"] = answer
    assert link.read_param("COM_OBL_RC_ACT") == 4.0


def test_unanswered_parameter_read_names_the_parameter(pair):
    link, _ap, _ = pair
    with pytest.raises(LinkError, match="COM_OF_LOSS_T"):
        link.read_param("COM_OF_LOSS_T")


def test_an_autopilot_that_signs_its_frames_gets_its_silence_explained(pair):
    """The companion sends unsigned MAVLink 2; an autopilot enforcing signing drops it, and its
    first symptom is an unanswered parameter read: the refusal says why."""
    link, ap, _ = pair
    with pytest.raises(LinkError) as unsigned:
        link.read_param("COM_OF_LOSS_T")
    assert "signed" not in str(unsigned.value)
    ap.mav.signing.secret_key = bytes(range(32))
    ap.mav.signing.sign_outgoing = True
    ap.mav.signing.link_id = 1
    time.sleep(0.5)  # signed heartbeats
    with pytest.raises(LinkError) as signed:
        link.read_param("COM_OF_LOSS_T")
    assert str(signed.value) == (
        "autopilot did not answer a read of parameter COM_OF_LOSS_T (its frames are signed, "
        "MAVLink 2 signing, and the companion's are not: a link with signing enforced drops "
        "them; set link.signing_key_file to the autopilot's key)"
    )


KEY = bytes(range(32))


def _signing_autopilot(port: int, key: bytes) -> FakeAutopilot:
    """A scripted PX4 keyed with `key`: it signs all it sends and reads only frames signed
    with its key (a robust parser: the others become BAD_DATA, not recorded as messages)."""
    ap = FakeAutopilot(port, autopilot=mavlink2.MAV_AUTOPILOT_PX4)
    mavlink_signing.set_up(ap.parser, key, sign_outgoing=False)
    ap.parser.robust_parsing = True
    mavlink_signing.set_up(ap.mav, key, sign_outgoing=True, link_id=1)
    return ap


def _signing_link(port: int, key: bytes, faults: list[str], raw: list[tuple[str, bytes]]
                  ) -> MavlinkLink:
    return MavlinkLink(
        f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.15, command_timeout_s=0.15,
        command_retries=1, signing_key=key, on_fault=faults.append,
        on_raw=lambda d, _t, data: raw.append((d, data)),
    )


def test_a_keyed_link_signs_every_frame_and_reads_the_autopilots_signed_ones():
    port = free_udp_port()
    faults: list[str] = []
    raw: list[tuple[str, bytes]] = []
    link = _signing_link(port, KEY, faults, raw)
    ap = _signing_autopilot(port, KEY)
    ap.serve_params({"COM_OF_LOSS_T": 1.0})
    try:
        link.connect(timeout_s=3.0)
        assert link.read_param("COM_OF_LOSS_T") == 1.0  # the autopilot read our signed request
        link.send_attitude_target(quat.from_yaw(0.2), 0.4, 77)
        link.send_mocap((1.0, 2.0, 0.5), quat.from_yaw(0.2), (0.1, 0.0, 0.0), 123, 0)
        assert ap.wait_for("SET_ATTITUDE_TARGET").time_boot_ms == 77
        assert ap.wait_for("VISION_POSITION_ESTIMATE").usec == 123
        ap.wait_for("TIMESYNC")
    finally:
        link.close()
        ap.close()
    out = [data for d, data in raw if d == "out"]
    assert out and all(data[2] & mavlink2.MAVLINK_IFLAG_SIGNED for data in out)
    stamps = [int.from_bytes(data[-12:-6], "little") for data in out]
    assert stamps == sorted(set(stamps))  # one rising sequence, framed and pymavlink-sent
    assert abs(stamps[0] - mavlink_signing.wall_clock_timestamp()) < 10 * 100_000  # from the clock
    assert ap.parser.signing.badsig_count == ap.parser.signing.reject_count == 0
    assert link.dropped_unsigned == link.dropped_bad_signature == 0 and faults == []


def test_a_keyed_link_to_an_autopilot_signing_with_another_key_says_so():
    port = free_udp_port()
    faults: list[str] = []
    link = _signing_link(port, KEY, faults, [])
    ap = _signing_autopilot(port, bytes(32))
    try:
        with pytest.raises(LinkError) as refused:
            link.connect(timeout_s=2.0)  # ~10 heartbeats at 5 Hz: 3 on a loaded machine
    finally:
        link.close()
        ap.close()
    n = link.dropped_bad_signature  # the heartbeats, maybe one more after the refusal
    assert n >= 3 and link.dropped_unsigned == 0
    said = re.search(
        r"within 2.0 s \(no vehicle heartbeat at all\) \((\d+) frames with a bad MAVLink 2 "
        r"signature dropped: the autopilot signs with another key than "
        r"link.signing_key_file's\)$", str(refused.value))
    assert said is not None and n - 1 <= int(said[1]) <= n
    assert faults[0] == (
        "MAVLink frames with a bad signature dropped (1 so far): signed with another key than "
        "link.signing_key_file's, or replayed"
    )
    assert len(faults) == 1 + (n - 1) // REPORT_EVERY


def test_a_keyed_link_drops_and_counts_unsigned_frames():
    """An autopilot with a key signs all it sends: an unsigned frame is not its own (or it has
    no key), dropped and said at the first and every REPORT_EVERY more."""
    port = free_udp_port()
    faults: list[str] = []
    link = _signing_link(port, KEY, faults, [])
    ap = FakeAutopilot(port, autopilot=mavlink2.MAV_AUTOPILOT_PX4)  # no key
    try:
        with pytest.raises(LinkError) as refused:
            link.connect(timeout_s=0.5)
        for _ in range(REPORT_EVERY + 1):
            ap.mav.radio_status_send(200, 190, 80, 50, 40, 0, 0)  # a radio's own: let through
            ap.mav.statustext_send(6, b"not ours")
        time.sleep(0.5)
    finally:
        link.close()
        ap.close()
    assert "unsigned frames dropped: the autopilot does not sign; give it " in str(refused.value)
    assert "link.signing_key_file's key (SETUP_SIGNING, MAVProxy's signing setup) or leave the "\
        "setting out)" in str(refused.value)
    # the statustexts and heartbeats, not the RADIO_STATUS
    assert link.dropped_bad_signature == 0
    assert REPORT_EVERY + 1 < link.dropped_unsigned < 2 * REPORT_EVERY
    assert "not ours" not in link.telemetry().statustexts
    said = [int(f.split("(")[1].split()[0]) for f in faults]
    assert said[:2] == [1, 1 + REPORT_EVERY] and faults[0] == (
        "unsigned MAVLink frames dropped (1 so far): the link signs (link.signing_key_file) "
        "and a keyed autopilot signs all it sends, so these are not its frames, or it has no key"
    )


def test_telemetry_converted_to_enu(pair):
    link, ap, _ = pair
    texts: list[str] = []
    link._on_statustext = texts.append
    ap.mav.local_position_ned_send(10, 1.0, 2.0, -3.0, 1.0, 0.0, -0.5)
    ap.mav.extended_sys_state_send(0, mavlink2.MAV_LANDED_STATE_IN_AIR)
    ap.mav.statustext_send(4, b"Arming denied: test")
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and not texts:
        time.sleep(0.01)
    tel = link.telemetry()
    assert tel.position_enu_m == pytest.approx((2.0, 1.0, 3.0))
    assert tel.velocity_enu_mps == pytest.approx((0.0, 1.0, 0.5))
    assert tel.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR
    assert texts == ["Arming denied: test"] and tel.statustexts[-1] == "Arming denied: test"


def _sys_status(ap, battery_remaining: int) -> None:
    ap.mav.sys_status_send(0, 0, 0, 100, 15800, 500, battery_remaining, 0, 0, 0, 0, 0, 0)


def test_sys_status_gives_the_batterys_charge_and_minus_one_none(pair):
    # above 100 no charge either: the agent state, 0 to 100 only, could not be built with it
    link, ap, _ = pair
    for sent, kept in ((57, 57), (-1, None), (0, 0), (101, None), (100, 100)):
        _sys_status(ap, sent)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and link.telemetry().battery_remaining_pct != kept:
            time.sleep(0.01)
        assert link.telemetry().battery_remaining_pct == kept


def test_attitude_quaternion_gives_the_fused_attitude_in_enu_flu(pair):
    # NED←FRD heading 0 (north) → ENU heading π/2; the world and body frames both converted
    link, ap, _ = pair
    q_ned_frd = quat.from_euler_zyx(0.1, 0.0, 0.0)
    ap.mav.attitude_quaternion_send(0, *q_ned_frd, 0.0, 0.0, 0.0)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and link.telemetry().attitude_q_enu_flu is None:
        time.sleep(0.01)
    tel = link.telemetry()
    assert tel.attitude_s is not None and tel.attitude_q_enu_flu is not None
    roll, pitch, yaw = quat.to_euler_zyx(tel.attitude_q_enu_flu)
    assert (roll, pitch, yaw) == pytest.approx((0.1, 0.0, math.pi / 2), abs=1e-6)


def test_attitude_target_echo_mismatch_is_stamped_when_commanding(pair):
    link, ap, _ = pair
    ap.base_mode, ap.custom_mode = 1 | 128, 6 << 16
    time.sleep(0.3)
    link.send_attitude_target(quat.IDENTITY, 0.5, 1)
    sent_q = list(ap.wait_for("SET_ATTITUDE_TARGET").q)
    ap.mav.attitude_target_send(1, 7, sent_q, 0, 0, 0, 0.5)
    for k in range(2):  # two disagreeing echoes in a row: a transition, not counted
        ap.mav.attitude_target_send(2 + k, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
    ap.mav.attitude_target_send(4, 7, sent_q, 0, 0, 0, 0.5)
    time.sleep(0.2)
    assert link.telemetry().echo_mismatch_s is None
    before_s = time.monotonic()
    for k in range(3):  # three in a row: the autopilot flies something else
        ap.mav.attitude_target_send(5 + k, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and link.telemetry().echo_mismatch_s is None:
        time.sleep(0.01)
    stamp_s = link.telemetry().echo_mismatch_s
    assert stamp_s is not None and before_s < stamp_s <= time.monotonic()


def test_duplicate_system_id_is_refused():
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.5)
    a, b = FakeAutopilot(port), FakeAutopilot(port)
    try:
        with pytest.raises(LinkError, match="duplicate system id 1"):
            link.connect(timeout_s=3.0)
    finally:
        link.close()
        a.close()
        b.close()


def test_an_autopilot_with_our_id_appearing_in_flight_is_flagged_and_never_read():
    # its disarmed heartbeat was once taken for our autopilot's: the companion handed back and
    # stopped commanding a vehicle armed in the air
    with connected() as (link, ours):
        ours.base_mode, ours.custom_mode = 1 | 128, 6 << 16  # armed, OFFBOARD
        ours.mav.local_position_ned_send(0, 1.0, 2.0, -1.5, 0.0, 0.0, 0.0)
        deadline = time.monotonic() + 2.0
        while not link.telemetry().armed:
            assert time.monotonic() < deadline, "our autopilot's armed heartbeat never came"
            time.sleep(0.02)
        impostor = FakeAutopilot(link.url.port)  # disarmed, in mode 0
        try:
            impostor.mav.local_position_ned_send(0, 9.0, 9.0, 0.0, 0.0, 0.0, 0.0)
            while link.telemetry().identity_conflict is None:
                assert time.monotonic() < deadline + 3.0, "the duplicate was never flagged"
                time.sleep(0.02)
            time.sleep(0.5)  # several of its heartbeats
            tel = link.telemetry()
        finally:
            impostor.close()
    assert "duplicate system id 1: autopilot heartbeats from 127.0.0.1:" in tel.identity_conflict
    assert tel.armed and tel.custom_mode == 6 << 16  # still ours
    assert tel.position_enu_m == pytest.approx((2.0, 1.0, 1.5))  # ours, not the impostor's


def test_a_second_listener_on_the_same_port_is_refused_not_fed(pair):
    """A second companion pointed at the port a first one listens on must fail to open, not
    bind beside it and take the autopilot's datagrams from the flying one."""
    link, _ap, _raw = pair
    url = f"udpin:127.0.0.1:{link.url.port}"
    second = MavlinkLink(url, sysid=1)
    try:
        with pytest.raises(LinkError, match=(
                f"cannot open {url}: .*Address already in use.* \\(another companion or "
                "MAVLink program already listens there\\)")):
            second.connect(timeout_s=1.0)
    finally:
        second.close()
    before = link.telemetry().heartbeat_s
    deadline = time.monotonic() + 3.0
    while link.telemetry().heartbeat_s == before and time.monotonic() < deadline:
        time.sleep(0.02)
    assert link.telemetry().heartbeat_s != before  # the first still hears the autopilot


def test_other_system_id_is_refused_with_what_was_seen():
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.2)
    ap = FakeAutopilot(port, sysid=2)
    try:
        with pytest.raises(LinkError, match="sysid 2"):
            link.connect(timeout_s=0.8)
    finally:
        link.close()
        ap.close()


@pytest.mark.parametrize("answers", [True, False])
def test_identity_carries_the_autopilot_version_when_the_autopilot_answers(answers):
    port = free_udp_port()
    link = MavlinkLink(
        f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.15, command_timeout_s=0.2
    )
    ap = FakeAutopilot(port)
    if answers:
        ap.version = (0x0036_0031_3251_4701, 0x010F_02FF)  # 1.15.2, release
    try:
        identity = link.connect(timeout_s=3.0)
    finally:
        link.close()
        ap.close()
    asks = [m for m in ap.of_type("COMMAND_LONG") if m.command == 512]
    assert all((m.param1, m.target_system, m.target_component) == (148, 1, 1) for m in asks)
    if answers:
        assert (identity.uid, identity.flight_sw_version) == (0x0036_0031_3251_4701, 0x010F_02FF)
        assert identity.describe() == (
            f"autopilot system 1 (MAV_AUTOPILOT 12, PX4) at {identity.address}, firmware "
            "1.15.2, uid 0x0036003132514701")
        assert len(asks) == 1
    else:
        assert identity.uid is None and identity.flight_sw_version is None
        assert identity.describe().endswith(", no AUTOPILOT_VERSION answered")
        assert [m.confirmation for m in asks] == [0, 1]  # asked twice, then heartbeat-only


@pytest.mark.parametrize(
    ("uid", "address", "expected"),
    [
        # A uid names the board whatever path reaches it (a router's endpoint, another host).
        (0x5349544C00000001, "127.0.0.1:14580", "system 1, uid 0x5349544c00000001"),
        (0x5349544C00000001, "10.0.0.7:14550", "system 1, uid 0x5349544c00000001"),
        # No uid: the heartbeats' address, a loopback one on this machine only.
        (None, "127.0.0.1:14580", "system 1 at 127.0.0.1:14580 on lab-pc-2"),
        (0, "10.0.0.7:14550", "system 1 at 10.0.0.7:14550"),  # 0: a board without a uid
    ],
    ids=["uid", "uid_elsewhere", "no_version_loopback", "zero_uid_network"],
)
def test_the_autopilot_id_the_team_compares(uid, address, expected):
    identity = AutopilotIdentity(1, 1, 12, 2, address, uid=uid, flight_sw_version=0x010F0000)
    assert identity.autopilot_id("lab-pc-2") == expected


def test_an_accepted_arm_or_disarm_is_the_armed_state_before_the_next_heartbeat(pair):
    link, ap, _raw = pair
    ap.serve_commands(())
    ap.beating = False  # PX4 beats at 1 Hz: the ACK comes well before the next heartbeat
    time.sleep(0.3)
    assert link.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0)).accepted
    assert link.telemetry().armed
    assert link.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 0.0)).accepted
    assert not link.telemetry().armed


def _threads_named(name: str) -> int:
    import threading

    return sum(t.name == name for t in threading.enumerate())


def test_received_on_the_caller_nothing_is_handled_until_it_reads(pair):
    link, ap, raw = pair
    link.receive_on_caller()
    assert _threads_named("mavlink-rx") == 0
    ap.mav.local_position_ned_send(10, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0)
    time.sleep(0.2)  # delivered to the socket, and nobody reads it
    assert link.telemetry().local_position_s is None
    logged = len(raw)
    t0 = time.monotonic()
    link.read_waiting()
    assert time.monotonic() - t0 < 0.05  # never waits for more
    assert link.telemetry().position_enu_m == pytest.approx((2.0, 1.0, 3.0))
    # The raw frames read are handed on as the receive thread hands them (message id 32).
    assert (
        "in", 32) in [(d, int.from_bytes(data[7:10], "little")) for d, data in raw[logged:]]


def test_a_command_from_another_thread_is_acknowledged_while_the_caller_reads(pair):
    import threading

    link, ap, _ = pair
    ap.reply["COMMAND_LONG"] = lambda msg: ap.mav.command_ack_send(msg.command, 0, 0, 0, 1, 191)
    link.receive_on_caller()
    results = []
    worker = threading.Thread(target=lambda: results.append(link.command(400, (1.0, 0.0))))
    worker.start()
    while worker.is_alive():
        link.read_waiting()
    assert results[0].accepted and results[0].attempts == 1


def test_reading_goes_back_to_the_link_thread(pair):
    link, ap, _ = pair
    link.receive_on_caller()
    link.receive_on_thread()
    assert _threads_named("mavlink-rx") == 1
    ap.mav.local_position_ned_send(10, 4.0, 5.0, -6.0, 0.0, 0.0, 0.0)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and link.telemetry().local_position_s is None:
        time.sleep(0.01)
    assert link.telemetry().position_enu_m == pytest.approx((5.0, 4.0, 6.0))
    link.close()
    assert _threads_named("mavlink-rx") == 0


@pytest.mark.parametrize(("autopilot", "mocap_message", "message"), [
    ("px4", "vision_position_estimate", "VISION_POSITION_ESTIMATE"),
    ("px4", "odometry", "ODOMETRY"),
    ("ardupilot", "odometry", "ODOMETRY"),
])
def test_the_mocap_goes_with_the_reset_counter_given(autopilot, mocap_message, message):
    """PX4 copies it into the vision odometry EKF2 resets its position on; ArduPilot's EKF3
    resets to the external navigation's pose when it changes."""
    with connected(autopilot, mocap_message=mocap_message) as (link, ap):
        for stamp_us, counter in ((31, 0), (32, 7), (33, 255)):
            link.send_mocap((1.0, 0.0, 2.0), quat.IDENTITY, (0.0, 1.0, 0.0), stamp_us, counter)
        ap.wait_for(message, where=lambda m: m.reset_counter == 255)
        field = "usec" if message == "VISION_POSITION_ESTIMATE" else "time_usec"
        assert [(getattr(m, field), m.reset_counter) for m in ap.of_type(message)] == [
            (31, 0), (32, 7), (33, 255)]
