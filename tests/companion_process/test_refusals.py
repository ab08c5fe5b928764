"""A companion that cannot fly safely refuses before arming and says why (real SITL process)."""

from __future__ import annotations

import base64
import itertools
import json
import re
import signal
import statistics
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from tests.companion_process.harness import events, kill_all, start_companion
from tests.netutil import free_tcp_port, free_udp_port, unique_team
from tests.sitl_process.conftest import start_sitl

pytestmark = pytest.mark.process

EXIT_REFUSED = 3


def refused_output(
    tmp_path, config: str, vehicle: int, *extra: str, sitl_extra: tuple[str, ...] = ()
) -> str:
    """What a companion for SITL vehicle `vehicle` printed before refusing (exit 3) to fly."""
    sitl = start_sitl(tmp_path, *sitl_extra)
    c = start_companion(
        tmp_path,
        config,
        api_port=sitl.api_base + vehicle,
        natnet_port=sitl.natnet_port,
        team=unique_team("refusal"),
        extra=extra,
    )
    try:
        assert c.wait_exit(30.0) == EXIT_REFUSED, c.output()
    finally:
        kill_all(c)
        sitl.stop()
    return c.output()


def test_missing_mocap_body_refuses_to_arm(tmp_path):
    out = refused_output(
        tmp_path, "thesis-follower.toml", 1, "--set", 'mocap.neighbours=["leader", "ghost"]'
    )
    assert "mocap bodies not streamed: ghost (the server streams: follower, leader, load)" in out
    assert "→ refused" in out and "arming" not in out


def test_a_body_libmotioncapture_does_not_stream_refuses_to_arm(tmp_path):
    """The companion builds the configured source: libmotioncapture's OptiTrack client on the
    SITL's multicast stream, whose bodies are checked before take-off like NatNet's."""
    sitl = start_sitl(tmp_path, "--multicast", "--natnet-data-port", str(free_udp_port()))
    c = start_companion(
        tmp_path, "thesis-follower.toml", api_port=sitl.api_base + 1, natnet_port=None,
        team=unique_team("refusal"),
        extra=("--set", 'mocap.source="motioncapture"',
               "--set", 'mocap.motioncapture_type="optitrack"',
               "--set", 'mocap.motioncapture_host="127.0.0.1"',
               "--set", f"mocap.motioncapture_port={sitl.natnet_port}",
               "--set", 'mocap.neighbours=["leader", "ghost"]'),
    )
    try:
        assert c.wait_exit(30.0) == EXIT_REFUSED, c.output()
    finally:
        kill_all(c)
        sitl.stop()
    out = c.output()
    assert "mocap server at 127.0.0.1 (optitrack, through libmotioncapture)" in out
    assert "mocap bodies not streamed: ghost (the server streams: follower, leader, load)" in out
    assert "→ refused" in out and "arming" not in out


def test_a_companion_started_before_its_autopilot_refuses_after_the_connect_timeout(tmp_path):
    port = free_udp_port()  # no simulator yet
    c = start_companion(
        tmp_path,
        "thesis-leader.toml",
        api_port=port,
        natnet_port=free_udp_port(),
        team=unique_team("early"),
        extra=("--set", "link.connect_timeout_s=1.0"),
    )
    try:
        assert c.wait_exit(20.0) == EXIT_REFUSED, c.output()
    finally:
        kill_all(c)
    assert (f"refusing to fly: no autopilot heartbeat with system id 1 on udpin:127.0.0.1:{port}"
            " within 1.0 s (no vehicle heartbeat at all)") in c.output()
    assert any("preflight → refused: no autopilot heartbeat" in e for e in events(c))  # logged
    assert f"flight log {c.log_path}" in c.output()  # where to look, said first


def test_a_companion_whose_router_is_not_up_refuses_to_fly_and_says_why(tmp_path):
    # once a traceback and exit 1; the router of a lab deployment may well start later
    router = f"tcp/127.0.0.1:{free_tcp_port()}"  # nothing listens there
    team = unique_team("norouter")
    c = start_companion(
        tmp_path,
        "thesis-leader.toml",
        api_port=free_udp_port(),
        natnet_port=free_udp_port(),
        team=team,
        extra=("--set", 'bus.mode="client"', "--set", "bus.listen=[]",
               "--set", f'bus.connect=["{router}"]', "--set", "bus.connect_timeout_s=0.5"),
    )
    try:
        assert c.wait_exit(20.0) == EXIT_REFUSED, c.output()
    finally:
        kill_all(c)
    out = c.output()
    assert "Traceback" not in out
    assert (f"refused to fly: cannot join team '{team}': cannot open a zenoh client session to "
            f"{router}: ") in out
    assert [e for e in events(c) if "cannot join team" in e] == [
        line.split("] ", 1)[1] for line in out.splitlines() if "cannot join team" in line
    ]  # the same line in the flight log


def test_a_stop_signal_while_connecting_exits_at_once_with_the_log_closed(tmp_path):
    # it once sat out the whole wait for the heartbeat (or an identity window) first
    c = start_companion(
        tmp_path,
        "thesis-leader.toml",
        api_port=free_udp_port(),  # nothing answers
        natnet_port=free_udp_port(),
        team=unique_team("connecting"),
        extra=("--set", "link.connect_timeout_s=300"),
    )
    try:
        c.wait_for("connecting to the autopilot", 20.0)
        sent_s = time.monotonic()
        c.proc.send_signal(signal.SIGTERM)
        assert c.wait_exit(10.0) == 130, c.output()
        assert time.monotonic() - sent_s < 5.0
    finally:
        kill_all(c)
    assert "SIGTERM: exiting now (still connecting, nothing engaged)" in c.output()
    assert c.flight_log().writer_stats is not None  # closed, not cut short


def test_a_vehicle_the_simulator_does_not_serve_refuses_naming_the_one_that_answers(tmp_path):
    out = refused_output(
        tmp_path, "thesis-leader.toml", 0,
        "--set", "vehicle.sysid=3", "--set", "link.connect_timeout_s=2.0",
    )
    assert "no autopilot heartbeat with system id 3 on udpin:127.0.0.1:" in out
    assert "within 2.0 s (seen: sysid 1 from 127.0.0.1:" in out and "arming" not in out


def test_duplicate_system_id_refuses_to_arm(tmp_path):
    first = start_sitl(tmp_path / "a")
    # A second simulator whose vehicle 0 is also system id 1, on the same companion port.
    second = start_sitl(tmp_path / "b", "--mavlink-base-port", str(first.api_base))
    c = start_companion(
        tmp_path,
        "thesis-leader.toml",
        api_port=first.api_base,
        natnet_port=first.natnet_port,
        team=unique_team("dup"),
    )
    try:
        assert c.wait_exit(30.0) == EXIT_REFUSED, c.output()
    finally:
        kill_all(c)
        first.stop()
        second.stop()
    out = c.output()
    assert "duplicate system id 1: autopilot heartbeats from 127.0.0.1:" in out
    assert "give every vehicle its own MAV_SYS_ID" in out
    assert "arming" not in out


def test_another_boards_uid_refuses_before_its_parameters_are_checked_or_written(tmp_path):
    # The SITL's vehicle 0 is system id 1: its board uid is 0x5349544c00000001.
    out = refused_output(
        tmp_path, "thesis-leader.toml", 0, "--set", 'link.autopilot_uid="0x5349544c00000002"'
    )
    assert "firmware 1.15.0, uid 0x5349544c00000001" in out
    assert ("answers with uid 0x5349544c00000001, not link.autopilot_uid 0x5349544c00000002: "
            "this link reaches another vehicle") in out
    # The profile's set_params = true would write COM_OBL_RC_ACT: refused before that.
    assert "fail-safe parameters match" not in out and "arming" not in out


def test_a_follower_whose_leader_never_joins_streams_disarmed_then_refuses_naming_it(tmp_path):
    # it once armed, and sat armed 5 s, while the leader's companion was still connecting
    out = refused_output(
        tmp_path, "thesis-follower.toml", 1, "--set", "supervisor.team_ready_timeout_s=3.0"
    )
    assert ("waiting for every teammate to pass its pre-flight checks before engaging (at most "
            "3 s): leader (not on the bus)") in out
    assert ("streaming → refused: teammates not past their pre-flight checks within 3 s "
            "(supervisor.team_ready_timeout_s): leader (not on the bus)") in out
    assert "→ engaging" not in out and "→ arming" not in out  # no mode change, no arm asked


def test_two_companions_on_one_autopilot_both_refuse_to_arm_naming_each_other(tmp_path):
    # The follower's configuration reaches the leader's vehicle (system id 1) through the
    # SITL's second MAVLink endpoint of it, as a router routes two endpoints to one autopilot:
    # each companion passes its own link checks, from its own address; the board's uid, which
    # each publishes to the team, is the same.
    sitl = start_sitl(tmp_path)
    team = unique_team("oneautopilot")
    leader = start_companion(tmp_path, "thesis-leader.toml", api_port=sitl.api_base,
                             natnet_port=sitl.natnet_port, team=team)
    follower = start_companion(
        tmp_path, "thesis-follower.toml",
        link_url=f"udpout:127.0.0.1:{sitl.served_gcs_port('leader')}",
        natnet_port=sitl.natnet_port, team=team, extra=("--set", "vehicle.sysid=1"),
    )
    try:
        assert leader.wait_exit(30.0) == EXIT_REFUSED, leader.output()
        assert follower.wait_exit(30.0) == EXIT_REFUSED, follower.output()
    finally:
        kill_all(leader, follower)
        sitl.stop()
    uid = "uid 0x5349544c00000001"
    for run, other in ((leader, "follower"), (follower, "leader")):
        out = run.output()
        assert f"firmware 1.15.0, {uid}" in out  # the same board, reached from two addresses
        assert (f"→ refused: same autopilot as teammate {other} (system 1, {uid}): its companion "
                "and this one would both stream setpoints to one vehicle, and another vehicle "
                "under the load would get none; check link.url and vehicle.sysid in each "
                "companion's configuration") in out, out
        assert "→ engaging" not in out and "arming" not in out  # no mode change, no arm


def test_an_autopilot_fusing_another_pose_and_heading_than_the_mocaps_refuses_and_says_why(
    tmp_path,
):
    # the leader's emulated PX4 as if the follower's pose came in on its link (1 m north), its
    # EKF heading 40° off the mocap's (a compass heading)
    out = refused_output(
        tmp_path, "thesis-leader.toml", 0,
        sitl_extra=("--set", "vehicles[0].autopilot_estimate_offset_m=[0.0, 1.0, 0.0]",
                    "--set", "vehicles[0].autopilot_heading_offset_rad=0.7"),
    )
    assert "preflight → refused: pre-flight checks failed: " in out and "arming" not in out
    assert re.search(
        r"the autopilot's fused position \(LOCAL_POSITION_NED\) \(0\.00, 0\.50\) m is 1\.00 m "
        r"from our mocap position \(0\.00, -0\.50\) m horizontally, more than "
        r"supervisor\.max_estimate_offset_m 0\.3 m: it fuses another pose than the one we "
        r"forward \(another vehicle's pose on this link", out), out
    assert re.search(
        r"the autopilot's heading \(ATTITUDE_QUATERNION\) 4\d° is 4\d° from our mocap heading "
        r"(?:0|-?[1-9])° \(ENU, from east\), more than supervisor\.max_estimate_heading_rad "
        r"0\.26 rad \(15°\): .*EKF2_EV_CTRL bit 3.*EK3_SRC1_YAW 6.*mocap\.up_axis", out), out


def test_an_autopilot_fusing_another_height_than_the_mocaps_refuses_naming_its_reference(
    tmp_path,
):
    # the leader's emulated PX4 takes its height from vision (EKF2_HGT_REF 3, as a mocap lab
    # sets it), and its estimate is 0.5 m above the pose the companion forwards
    out = refused_output(
        tmp_path, "thesis-leader.toml", 0,
        sitl_extra=("--set", "vehicles[0].autopilot_estimate_offset_m=[0.0, 0.0, 0.5]"),
    )
    assert "preflight → refused: pre-flight checks failed: " in out and "arming" not in out
    assert re.search(
        r"the autopilot's fused height \(LOCAL_POSITION_NED\) 0\.5\d m is 0\.5\d m from our "
        r"mocap height 0\.0\d m, more than supervisor\.max_estimate_offset_m 0\.3 m: its height "
        r"comes from the mocap \(EKF2_HGT_REF 3 \(vision\)\), so it fuses another pose", out), out
    assert "fused position (LOCAL_POSITION_NED)" not in out and "horizontally only" not in out


def test_an_autopilot_on_another_height_reference_has_its_height_left_alone_and_says_so(
    tmp_path,
):
    # the same estimate 0.5 m above the mocap, on a GNSS height reference (EKF2_HGT_REF 1,
    # PX4's upstream default): another datum, not compared
    sitl = start_sitl(
        tmp_path, "--set", "vehicles[0].autopilot_estimate_offset_m=[0.0, 0.0, 0.5]",
        "--set", "vehicles[0].autopilot_params={EKF2_HGT_REF=1}",
    )
    c = start_companion(
        tmp_path, "thesis-leader.toml", api_port=sitl.api_base, natnet_port=sitl.natnet_port,
        team=unique_team("heightref"), extra=("--set", "team.teammates=[]"),
    )
    try:
        c.wait_for("preflight → streaming: pre-flight checks passed", 30.0)
        c.proc.send_signal(signal.SIGTERM)  # before any arm: nothing flies
        c.wait_exit(20.0)
    finally:
        kill_all(c)
        sitl.stop()
    out = c.output()
    assert out.count("horizontally only") == 1, out
    assert ("pre-flight compares the autopilot's fused position with the mocap's horizontally "
            "only: EKF2_HGT_REF is 1 (GNSS), not 3 (vision), so its height follows another "
            "reference than the mocap") in out


def test_a_px4_companion_on_a_normal_mode_link_asks_it_for_the_rates_it_reads(tmp_path):
    # The emulated PX4's GCS link runs in NORMAL mode: LOCAL_POSITION_NED at 1 Hz, too slow for
    # the fused-estimate checks, and no ATTITUDE_QUATERNION for the heading check. The
    # companion's SET_MESSAGE_INTERVAL, on that link, brings both up to the onboard rates.
    sitl = start_sitl(tmp_path)
    c = start_companion(
        tmp_path, "thesis-leader.toml",
        link_url=f"udpout:127.0.0.1:{sitl.served_gcs_port('leader')}",
        natnet_port=sitl.natnet_port, team=unique_team("normallink"),
        extra=("--set", "team.teammates=[]"),
    )
    try:
        c.wait_for("preflight → streaming: pre-flight checks passed", 30.0)
        c.proc.send_signal(signal.SIGTERM)  # before any arm: nothing flies
        c.wait_exit(20.0)
    finally:
        kill_all(c)
        sitl.stop()
    parser = mav.MAVLink(None)
    stamps: dict[str, list[int]] = {"LOCAL_POSITION_NED": [], "ATTITUDE_QUATERNION": []}
    for r in c.flight_log().topic_records("/mavlink"):
        frame = json.loads(r.data)
        if frame["direction"] == "rx":
            for m in parser.parse_buffer(base64.b64decode(frame["data"])) or []:
                if m.get_type() in stamps:
                    stamps[m.get_type()].append(r.log_time_us)
    # The median interval of the last 15 received: at NORMAL mode's 1 Hz they would span 15 s,
    # more than the whole run (a few seconds); a median, as a loaded machine delays a few.
    for name, least_hz in (("LOCAL_POSITION_NED", 25.0), ("ATTITUDE_QUATERNION", 40.0)):
        last = stamps[name][-16:]
        assert len(last) == 16, (name, len(last))
        interval_us = statistics.median(b - a for a, b in itertools.pairwise(last))
        assert interval_us <= 1e6 / least_hz, (name, interval_us)
