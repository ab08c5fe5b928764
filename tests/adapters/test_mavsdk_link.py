"""MAVSDK backend against a scripted autopilot on loopback: what MAVSDK puts on the wire."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from coop_fc.adapters.autopilot import Px4, check_vehicle_type, land
from coop_fc.adapters.mavsdk_link import MavsdkLink
from coop_fc.core import quat
from tests.adapters.fake_autopilot import FakeAutopilot, param_name
from tests.netutil import free_udp_port


@pytest.fixture(scope="module")
def pair():
    port = free_udp_port()
    ap = FakeAutopilot(port)
    # These tests stop sending on purpose; the stall watchdog has tests of its own.
    link = MavsdkLink(
        f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.3, commanding_mode=6 << 16,
        setpoint_stall_s=60.0,
    )
    link.connect(timeout_s=5.0)
    # MAVSDK takes the port over from the identity probe; wait for its first heartbeat.
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and not ap.of_type("HEARTBEAT"):
        time.sleep(0.05)
    yield link, ap
    link.close()
    ap.close()


def test_attitude_setpoint_is_type_mask_7_with_the_same_quaternion(pair):
    link, ap = pair
    q_enu_flu = quat.from_axis_angle((0.0, 1.0, 0.0), 0.3)
    link.send_attitude_target(q_enu_flu, 0.55, 0)
    msg = ap.wait_for("SET_ATTITUDE_TARGET", timeout_s=3.0, where=lambda m: m.thrust > 0.54)
    assert msg.type_mask == 7
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert msg.thrust == pytest.approx(0.55, abs=1e-6)
    down_ned = quat.rotate(tuple(msg.q), (0.0, 0.0, 1.0))
    assert down_ned == pytest.approx((0.0, -math.sin(0.3), math.cos(0.3)), abs=1e-5)


def test_mocap_goes_out_as_vision_position_estimate_in_ned(pair):
    link, ap = pair
    link.send_mocap((1.0, 2.0, 3.0), quat.IDENTITY, (0.0, 0.0, 0.0), 1234, 0)
    msg = ap.wait_for("VISION_POSITION_ESTIMATE", timeout_s=3.0)
    assert (msg.x, msg.y, msg.z) == pytest.approx((2.0, 1.0, -3.0))
    assert msg.yaw == pytest.approx(math.pi / 2, abs=1e-5)


def test_mocap_goes_with_the_reset_counter_given(pair):
    link, ap = pair
    link.send_mocap((1.0, 2.0, 3.0), quat.IDENTITY, None, 1235, 9)
    msg = ap.wait_for("VISION_POSITION_ESTIMATE", timeout_s=3.0, where=lambda m: m.usec == 1235)
    assert msg.reset_counter == 9


def test_its_heartbeat_is_an_onboard_controllers_with_our_ids(pair):
    """PX4 counts HEARTBEATs of MAV_TYPE_ONBOARD_CONTROLLER (18) from its own system id as the
    companion's (COM_OBC_LOSS_T)."""
    _link, ap = pair
    time.sleep(1.1)  # MAVSDK's own, after the probe's
    beat = ap.of_type("HEARTBEAT")[-1]
    assert (beat.get_srcSystem(), beat.get_srcComponent()) == (1, 191)
    assert beat.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER


def test_heartbeat_fills_telemetry(pair):
    link, ap = pair
    ap.base_mode, ap.custom_mode = 1 | 128, 6 << 16
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and not link.telemetry().armed:
        time.sleep(0.05)
    tel = link.telemetry()
    assert tel.armed and tel.custom_mode == 6 << 16
    ap.base_mode, ap.custom_mode = 1, 0


def test_sys_status_gives_the_batterys_charge_as_the_pymavlink_backend_does(pair):
    link, ap = pair
    for sent, kept in ((43, 43), (-1, None)):
        ap.mav.sys_status_send(0, 0, 0, 100, 15800, 500, sent, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and link.telemetry().battery_remaining_pct != kept:
            time.sleep(0.02)
        assert link.telemetry().battery_remaining_pct == kept


def test_attitude_quaternion_gives_the_fused_attitude_as_the_pymavlink_backend_does(pair):
    link, ap = pair
    ap.mav.attitude_quaternion_send(0, *quat.from_euler_zyx(0.1, 0.0, 0.0), 0.0, 0.0, 0.0)
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and link.telemetry().attitude_q_enu_flu is None:
        time.sleep(0.02)
    q = link.telemetry().attitude_q_enu_flu
    assert q is not None
    assert quat.to_euler_zyx(q) == pytest.approx((0.1, 0.0, math.pi / 2), abs=1e-6)


def test_set_message_interval_goes_out_as_a_command_long_and_its_ack_is_read(pair):
    link, ap = pair
    ap.serve_commands([6 << 16])
    try:
        assert Px4().request_telemetry(link) == []
        ap.refused_commands.add(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)
        refused = Px4().request_telemetry(link)
    finally:
        ap.reply.pop("COMMAND_LONG")
        ap.reply.pop("SET_MODE")
        ap.refused_commands.clear()
    asked = {
        (round(m.param1), round(m.param2)) for m in ap.of_type("COMMAND_LONG")
        if m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
        and (m.target_system, m.target_component) == (1, 1)
    }
    assert (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, round(1e6 / 30.0)) in asked
    assert (mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, round(1e6 / 50.0)) in asked
    assert refused[0].startswith(
        "PX4 refused SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED at 30 Hz (MAV_RESULT 4); "
    )


def test_the_logged_messages_name_their_sender_for_the_log_tools(tmp_path):
    # once the text held the fields only: a gimbal's SYS_STATUS was the battery in the log too
    import json
    from types import SimpleNamespace

    from coop_fc.flightlog import mavlink_traffic
    from coop_fc.flightlog.reader import open_log
    from coop_fc.flightlog.records import TOPIC_MAVLINK, MavlinkFrame
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    logged: list[bytes] = []
    link = MavsdkLink("udpin:127.0.0.1:1", sysid=7,
                      on_raw=lambda _way, _t, data: logged.append(data))
    for compid, pct in ((154, 50), (1, 43)):  # a gimbal of the vehicle, then its autopilot
        fields = {"voltage_battery": 15800, "current_battery": 500, "battery_remaining": pct}
        link._on_message(SimpleNamespace(message_name="SYS_STATUS", system_id=7,
                                         component_id=compid, fields_json=json.dumps(fields)),
                         None)
    assert link.telemetry().battery_remaining_pct == 43
    assert [json.loads(text)["source"] for text in logged] == [[7, 154], [7, 1]]
    path = tmp_path / "leader.mcap"
    header = LogHeader(vehicle_id="leader", config={"vehicle": {"sysid": 7}})
    with LogWriter(path, header, fsync=False) as w:
        raw = w.channel(TOPIC_MAVLINK, MavlinkFrame)
        for k, text in enumerate(logged):
            raw.write(k * 1000, MavlinkFrame("rx", text))
    found = mavlink_traffic.read_raw(open_log(path)).batteries
    assert [b.remaining_pct for _, b in found] == [43]


def test_attitude_target_echo_mismatch_is_stamped_when_commanding(pair):
    link, ap = pair
    ap.base_mode, ap.custom_mode = 1 | 128, 6 << 16  # armed in OFFBOARD
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and not link.telemetry().armed:
        time.sleep(0.05)
    link.send_attitude_target(quat.from_yaw(0.4), 0.5, 0)
    time.sleep(0.2)  # MAVSDK re-sends the setpoint: take one of its latest
    sent_q = list(ap.wait_for("SET_ATTITUDE_TARGET").q)

    def echoes(q, count):
        for _ in range(count):
            ap.mav.attitude_target_send(0, 7, q, 0, 0, 0, 0.5)
            time.sleep(0.02)

    echoes(sent_q, 1)
    echoes([1.0, 0.0, 0.0, 0.0], 2)  # two disagreeing in a row: a transition, not counted
    echoes(sent_q, 1)
    time.sleep(0.3)
    tel = link.telemetry()
    assert tel.echo_mismatch_s is None
    assert tel.attitude_target_q_enu_flu == pytest.approx(quat.from_yaw(0.4), abs=1e-5)
    echoes([1.0, 0.0, 0.0, 0.0], 3)  # three in a row: the autopilot flies something else
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and link.telemetry().echo_mismatch_s is None:
        time.sleep(0.02)
    assert link.telemetry().echo_mismatch_s is not None
    ap.base_mode, ap.custom_mode = 1, 0


def test_land_goes_out_as_nav_land_and_a_refused_one_stops_the_setpoint_stream(pair):
    """Land through Action; refused, MAVSDK's 20 Hz re-sending of the last attitude is
    stopped (it would hold PX4 in OFFBOARD on it) so the offboard-loss fail-safe can act."""
    link, ap = pair
    results = {21: 0}  # NAV_LAND: ACCEPTED, then TEMPORARILY_REJECTED

    def answer(msg):
        result = results.get(msg.command, 0)
        ap.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                msg.get_srcComponent())

    ap.reply["COMMAND_LONG"] = answer
    link.send_attitude_target(quat.IDENTITY, 0.5, 0)
    try:
        assert land(link).accepted
        assert [m.command for m in ap.of_type("COMMAND_LONG") if m.command in (21, 176)][-1] == 21
        time.sleep(0.3)
        before = len(ap.of_type("SET_ATTITUDE_TARGET"))
        time.sleep(0.3)
        assert len(ap.of_type("SET_ATTITUDE_TARGET")) > before  # a land taken: no stop
        results[21] = 1
        assert not land(link).accepted
        time.sleep(0.1)
        streamed = len(ap.of_type("SET_ATTITUDE_TARGET"))
        time.sleep(0.5)
        assert len(ap.of_type("SET_ATTITUDE_TARGET")) == streamed  # the stream has ended
    finally:
        ap.reply.pop("COMMAND_LONG")
    modes_and_lands = [m for m in ap.of_type("COMMAND_LONG") if m.command in (21, 176)]
    # The land taken, the refused one, then Offboard.stop's Hold (and nothing in between).
    assert [m.command for m in modes_and_lands][-3:] == [21, 21, 176]
    assert {(m.target_system, m.target_component) for m in modes_and_lands[-3:]} == {(1, 1)}


def test_the_measured_attitude_lands_in_the_flight_log_as_log_plot_reads_it(tmp_path):
    """PX4's ATTITUDE_QUATERNION (q NED←FRD, FRD rates) goes into the raw channel as MAVSDK
    decoded it, and `log plot` reads it back as the attitude of the body FLU in ENU: the roll
    the autopilot's, the pitch its opposite, the yaw 90° minus its heading, rates FRD → FLU.
    (A MAVSDK flight's log once held no measured attitude: its figure was the commanded one.)"""
    from coop_fc.flightlog import mavlink_traffic
    from coop_fc.flightlog.plot import _measured_attitude
    from coop_fc.flightlog.reader import open_log
    from coop_fc.flightlog.records import TOPIC_MAVLINK, MavlinkFrame
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    path = tmp_path / "mavsdk.mcap"
    port = free_udp_port()
    ap = FakeAutopilot(port)
    with LogWriter(path, LogHeader(vehicle_id="leader"), fsync=False) as writer:
        raw = writer.channel(TOPIC_MAVLINK, MavlinkFrame)

        def on_raw(direction, t_s, data):  # as the companion logs the link
            raw.write(int(t_s * 1e6), MavlinkFrame("rx" if direction == "in" else "tx", data))

        link = MavsdkLink(f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.3,
                          on_raw=on_raw, setpoint_stall_s=60.0)
        try:
            link.connect(timeout_s=5.0)
            q_ned_frd = quat.from_euler_zyx(0.2, 0.3, 0.4)  # roll, pitch nose up, heading
            for _ in range(10):
                ap.mav.attitude_quaternion_send(1234, *q_ned_frd, 0.01, -0.02, 0.03, [0.0] * 4)
                time.sleep(0.05)
            time.sleep(0.3)  # MAVSDK hands them over on its own thread
        finally:
            link.close()
            ap.close()
    measured = _measured_attitude(mavlink_traffic.read_raw(open_log(path)))
    assert measured is not None
    _t_us, rpy, omega = measured
    assert len(rpy) >= 3
    assert rpy[-1] == pytest.approx((0.2, -0.3, math.pi / 2 - 0.4), abs=1e-6)
    assert omega[-1] == pytest.approx((0.01, 0.02, -0.03), abs=1e-7)


def test_ardupilot_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="GUIDED_NOGPS after 3 s"):
        MavsdkLink("udpin:127.0.0.1:1", sysid=1, autopilot="ardupilot")


def test_identity_comes_from_the_probe_with_the_heartbeats_vehicle_type():
    port = free_udp_port()
    ap = FakeAutopilot(port, vehicle_type=0)  # MAV_TYPE_GENERIC: PX4 flies at zero thrust
    link = MavsdkLink(f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.3)
    try:
        identity = link.connect(timeout_s=5.0)
    finally:
        link.close()
        ap.close()
    assert identity.vehicle_type == 0
    assert check_vehicle_type(Px4(), identity.vehicle_type)  # the companion refuses it


def test_a_parameter_is_written_as_the_type_it_was_read_as(pair, capfd):
    """An integer parameter goes out as one INT32 PARAM_SET and a float one as REAL32: no write
    of the other type first, which MAVSDK refuses with "Wrong type in param set" on the
    terminal (PX4's COM_OBL_RC_ACT is an int32, COM_OF_LOSS_T a float)."""
    link, ap = pair
    ap.serve_params({"COM_OBL_RC_ACT": (0, mavlink2.MAV_PARAM_TYPE_INT32), "COM_OF_LOSS_T": 1.0})
    assert link.read_param("COM_OBL_RC_ACT") == 0.0
    assert link.read_param("COM_OF_LOSS_T") == 1.0
    capfd.readouterr()
    sets_before = len(ap.of_type("PARAM_SET"))
    assert link.set_param("COM_OBL_RC_ACT", 4) == 4.0
    assert link.set_param("COM_OF_LOSS_T", 0.5) == 0.5
    sets = ap.of_type("PARAM_SET")[sets_before:]
    assert [(param_name(m.param_id), m.param_type) for m in sets] == [
        ("COM_OBL_RC_ACT", mavlink2.MAV_PARAM_TYPE_INT32),
        ("COM_OF_LOSS_T", mavlink2.MAV_PARAM_TYPE_REAL32),
    ]
    said = capfd.readouterr()
    terminal = (said.out + said.err).lower()
    assert "wrong type" not in terminal and "mismatch" not in terminal, said


def test_mavsdk_stops_re_sending_the_last_setpoint_once_the_heartbeat_leaves_offboard(pair):
    """After a hand-back on a mode change (a pilot's, or the autopilot's own land), the
    companion sends no more setpoints, and MAVSDK ends its 20 Hz re-sending of the last one at
    the first heartbeat outside OFFBOARD (but not in the 3 s after the stream began or after
    Offboard.start, whose heartbeats may predate the switch to OFFBOARD); a later switch back
    to OFFBOARD does not fly it."""
    link, ap = pair
    offboard, position = 6 << 16, 3 << 16  # PX4 main modes OFFBOARD and POSCTL
    ap.custom_mode = offboard
    try:
        link.send_attitude_target(quat.IDENTITY, 0.5, 0)
        time.sleep(3.2)  # a flight: heartbeats (5 Hz here) in OFFBOARD, MAVSDK re-sending
        before = len(ap.of_type("SET_ATTITUDE_TARGET"))
        time.sleep(0.3)
        assert len(ap.of_type("SET_ATTITUDE_TARGET")) >= before + 4  # 20 Hz
        ap.custom_mode = position
        time.sleep(0.6)  # the next heartbeats show the pilot's mode
        streamed = len(ap.of_type("SET_ATTITUDE_TARGET"))
        ap.custom_mode = offboard
        time.sleep(0.6)
        assert len(ap.of_type("SET_ATTITUDE_TARGET")) == streamed  # ended, and stays ended
    finally:
        ap.custom_mode = 0


OFFBOARD = 6 << 16
STALL_S = 0.3


@pytest.fixture
def watched():
    """A link whose setpoint watchdog acts after STALL_S, and an autopilot that ACKs every
    COMMAND_LONG (accepted)."""
    port = free_udp_port()
    ap = FakeAutopilot(port)

    def accept(msg):
        ap.mav.command_ack_send(msg.command, 0, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    ap.reply["COMMAND_LONG"] = accept
    link = MavsdkLink(f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.3,
                      commanding_mode=OFFBOARD, setpoint_stall_s=STALL_S)
    link.connect(timeout_s=5.0)
    yield link, ap
    link.close()
    ap.close()


def _in_mode(link, ap, *, custom_mode, armed):
    ap.custom_mode = custom_mode
    ap.base_mode = 1 | 128 if armed else 1
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and (
        link.telemetry().custom_mode != custom_mode or link.telemetry().armed != armed
    ):
        time.sleep(0.02)
    assert link.telemetry().custom_mode == custom_mode


def _lands_and_mode_changes(ap):
    return [m.command for m in ap.of_type("COMMAND_LONG") if m.command in (21, 176)]


def test_a_stalled_loop_in_offboard_armed_is_landed_not_left_on_mavsdks_re_sent_setpoint(
    watched, caplog
):
    """MAVSDK re-sends the last setpoint on its own thread: a loop that stops ticking but lives
    would hold PX4 in OFFBOARD on it for ever. The watchdog lands the vehicle (NAV_LAND)."""
    link, ap = watched
    _in_mode(link, ap, custom_mode=OFFBOARD, armed=True)
    with caplog.at_level("ERROR", logger="coop_fc.adapters.mavsdk_link"):
        for _ in range(10):  # a loop ticking: no watchdog action
            link.send_attitude_target(quat.IDENTITY, 0.5, 0)
            time.sleep(STALL_S / 3)
        assert _lands_and_mode_changes(ap) == []
        time.sleep(STALL_S + 0.5)  # the loop stalls
    assert _lands_and_mode_changes(ap) == [21]
    assert "no setpoint from the control loop for 0.3 s in OFFBOARD" in caplog.text
    assert "landing the vehicle" in caplog.text
    # for the loop to log and publish when it ticks again
    assert link.telemetry().setpoint_watchdog == (
        "no setpoint from the control loop for 0.3 s in OFFBOARD while MAVSDK re-sends the last "
        "one: landing the vehicle"
    )


def test_setpoints_ended_on_purpose_are_no_stall(watched):
    """A hand-back or a lost link stops our setpoints on purpose: no landing for that."""
    link, ap = watched
    _in_mode(link, ap, custom_mode=OFFBOARD, armed=True)
    link.send_attitude_target(quat.IDENTITY, 0.5, 0)
    link.end_setpoints()
    time.sleep(STALL_S + 0.5)
    assert _lands_and_mode_changes(ap) == []
    assert link.telemetry().setpoint_watchdog == ""


def test_a_stalled_loop_in_offboard_disarmed_ends_the_stream(watched):
    link, ap = watched
    _in_mode(link, ap, custom_mode=OFFBOARD, armed=False)
    link.send_attitude_target(quat.IDENTITY, 0.1, 0)
    time.sleep(STALL_S + 0.4)
    assert _lands_and_mode_changes(ap) == [176]  # Offboard.stop: the stream ends, then Hold
    streamed = len(ap.of_type("SET_ATTITUDE_TARGET"))
    time.sleep(0.3)
    assert len(ap.of_type("SET_ATTITUDE_TARGET")) == streamed


def test_outside_offboard_the_watchdog_leaves_the_vehicle_to_its_mode(watched):
    """A pilot's mode (or the autopilot's own land) is not ours to change."""
    link, ap = watched
    _in_mode(link, ap, custom_mode=3 << 16, armed=True)  # POSCTL
    link.send_attitude_target(quat.IDENTITY, 0.5, 0)
    time.sleep(STALL_S + 0.5)
    assert _lands_and_mode_changes(ap) == []
