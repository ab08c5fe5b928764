"""Two companions with the ArduCopter flavour fly the thesis experiment against the SITL's emulated
ArduCopters (GUIDED_NOGPS, ExternalNav, GUID_OPTIONS written by the companion), judged as the PX4
mission is, the follower reading its mocap through libmotioncapture; a companion facing
ArduCopter's default GUID_OPTIONS without `set_params` refuses.
"""

from __future__ import annotations

import base64
import signal
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from coop_fc.flightlog.info import tick_records
from tests.companion_process.harness import (
    CompanionRun,
    assert_setpoints_sane,
    assert_thesis_transport,
    events,
    kill_all,
    operator,
    start_companion,
    ticks,
    truth,
)
from tests.companion_process.test_missions import (
    LOAD_GOAL_XY_M,
    MAX_TILT_RAD,
    TARGET,
    active_pair_behind_a_gate,
)
from tests.netutil import free_udp_port, unique_team
from tests.sitl_process.conftest import start_sitl

pytestmark = [pytest.mark.process, pytest.mark.slow]

SCENARIO = "thesis-experiment-ardupilot"
EXIT_REFUSED = 3
EXIT_HANDED_BACK = 5
EXIT_CUT_SHORT = 6
LAND_SPEED_M_S = 0.5  # ArduCopter's LAND_SPEED default, 50 cm/s


def test_two_ardupilot_companions_fly_the_thesis_experiment(tmp_path):
    """The follower reads its mocap through libmotioncapture (type "optitrack" on the SITL's
    multicast stream) and ticks on each frame; the leader through the NatNet client, multicast
    too (the server streams one way or the other)."""
    data_port = free_udp_port()
    sitl = start_sitl(tmp_path, "--multicast", "--natnet-data-port", str(data_port),
                      scenario=SCENARIO)
    team = unique_team("ardu-mission")
    pair = [
        start_companion(tmp_path, "thesis-leader-ardupilot.toml", api_port=sitl.api_base,
                        natnet_port=sitl.natnet_port, team=team,
                        extra=("--set", "mocap.multicast=true",
                               "--set", f"mocap.data_port={data_port}")),
        start_companion(tmp_path, "thesis-follower-ardupilot.toml", api_port=sitl.api_base + 1,
                        natnet_port=None, team=team,
                        extra=("--set", 'mocap.source="motioncapture"',
                               "--set", 'mocap.motioncapture_type="optitrack"',
                               "--set", 'mocap.motioncapture_host="127.0.0.1"',
                               "--set", f"mocap.motioncapture_port={sitl.natnet_port}",
                               "--set", 'control.trigger="mocap"')),
    ]
    try:
        with operator(team) as op:
            for c in pair:
                c.wait_for("takeoff → active", 40.0)
            op.command("goto", target_enu_m=TARGET, speed_mps=0.3)
            time.sleep(12.0)
            op.command("land")
            for c in pair:
                assert c.wait_exit(30.0) == 0, c.output()
    finally:
        kill_all(*pair)
        sitl.stop()
    for c in pair:
        recs = ticks(c)
        assert_setpoints_sane(recs, MAX_TILT_RAD)
        assert "autopilot in companion control mode" in c.output()
        assert "leader command operator#1: goto accepted" in events(c)
    samples = truth(sitl)
    armed_modes = {m for s in samples for m, a in zip(s["modes"], s["armed"], strict=True) if a}
    assert armed_modes == {"GUIDED_NOGPS"}
    assert_thesis_transport(samples, LOAD_GOAL_XY_M)
    assert_flown_on_motioncapture(pair[1])


def assert_flown_on_motioncapture(run: CompanionRun) -> None:
    """The companion's log shows it on libmotioncapture, reading the server's 120 Hz while the
    machine lets it, and ticking on a frame as it comes (`control.trigger = "mocap"`)."""
    log = run.flight_log()
    assert log.config["mocap"]["source"] == "motioncapture"
    assert log.config["mocap"]["motioncapture_type"] == "optitrack"
    assert "mocap server at 127.0.0.1 (optitrack, through libmotioncapture)" in run.output()
    active = [(t_us, tick) for t_us, tick in tick_records(log) or []
              if tick["phase"] == "active"]
    assert len(active) > 50 * 10, len(active)  # the goto's 12 s
    t_s = np.array([t_us for t_us, _ in active]) * 1e-6
    frames = np.array([tick["own_mocap_frame_number"] for _, tick in active])
    steps = np.diff(frames)
    assert np.all(steps >= 0)
    # The source's count of the frames its thread read. The library's wait returns the newest
    # of the datagrams waiting and drops the others: a reader starved of the CPU, or a server
    # sending late frames in a burst (the SITL starved), loses frames the NatNet client's queue
    # keeps. 120 Hz alone; in this flight 68-117 Hz on two loaded cores, a second as low as 11
    # frames, while the leader's NatNet client read 119-120 Hz.
    per_second = [np.ptp(frames[(t_s >= s) & (t_s < s + 1.0)])
                  for s in np.arange(t_s[0], t_s[-1] - 1.0, 1.0)]
    assert 115 <= max(per_second) <= 121, per_second  # the server's rate, no frame twice
    assert (frames[-1] - frames[0]) / (t_s[-1] - t_s[0]) <= 121.0
    # A tick on a new frame starts as the frame comes (median 0.5-1 ms, loaded or not), not
    # up to a period later as a periodic loop's (a uniform 0-8 ms: about 4 ms).
    ages_s = np.array([tick["own_mocap_age_s"] for _, tick in active])[1:][steps > 0]
    assert np.median(ages_s) < 0.002, np.percentile(ages_s, [50, 90, 99])


def test_a_follower_losing_its_mocap_is_landed_by_arducopters_land_mode(tmp_path):
    """ArduCopter stops LOCAL_POSITION_NED once ExternalNav is gone: with no velocity left to
    damp on, the follower's companion hands the vehicle to LAND, which descends at LAND_SPEED
    on its own altitude estimate; the leader lands in step with its half of the bar."""
    with active_pair_behind_a_gate(
        tmp_path, "ardu-blind", scenario=SCENARIO, flavour="-ardupilot"
    ) as (sitl, gate, leader, follower):
        gate.drop(6.0)
        follower.wait_for("the autopilot's velocity estimate (LOCAL_POSITION_NED)", 4.0)
        leader.wait_for("teammate follower in handed_back, not flying: descending in step", 3.0)
        assert follower.wait_exit(40.0) == EXIT_HANDED_BACK, follower.output()
        assert leader.wait_exit(40.0) == 0, leader.output()
    assert "the autopilot left the companion control mode: it has the vehicle" in (
        follower.output())
    assert_setpoints_sane(ticks(follower), MAX_TILT_RAD)
    samples = truth(sitl)
    lost = next(k for k, s in enumerate(samples) if s["modes"][1] == "LAND")
    follower_zv = [(s["vehicles"][1]["position_enu_m"][2], s["vehicles"][1]["velocity_enu_m_s"][2])
                   for s in samples[lost:]]
    # LAND's rate, not a fall: an overshoot as the bar's pull changes, then LAND_SPEED.
    assert min(v for _, v in follower_zv) > -0.75
    settled = [v for z, v in follower_zv if 0.3 < z < 0.9]
    assert settled and all(abs(v + LAND_SPEED_M_S) < 0.08 for v in settled)
    assert {s["modes"][1] for s in samples[lost:]} == {"LAND"}
    end = samples[-1]
    assert end["armed"] == [False, False]
    assert all(v["position_enu_m"][2] < 0.3 for v in end["vehicles"])


@pytest.fixture(scope="module")
def refused(tmp_path_factory) -> tuple[CompanionRun, int]:
    """The leader's companion without `set_params` against ArduCopter's default GUID_OPTIONS."""
    tmp_path = tmp_path_factory.mktemp("ardu-refusal")
    sitl = start_sitl(tmp_path, scenario=SCENARIO)
    c = start_companion(
        tmp_path, "thesis-leader-ardupilot.toml", api_port=sitl.api_base,
        natnet_port=sitl.natnet_port, team=unique_team("ardu-refusal"),
        extra=("--set", "checks.set_params=false"),
    )
    try:
        code = c.wait_exit(30.0)
    finally:
        kill_all(c)
        sitl.stop()
    return c, code


def test_without_thrust_bit_the_companion_refuses_and_says_why(refused):
    run, code = refused
    out = run.output()
    assert code == EXIT_REFUSED, out
    assert "GUID_OPTIONS is 0: bit 3 (value 8, SetAttitudeTarget_ThrustAsThrust) is clear" in out
    assert "set GUID_OPTIONS to 8 (or checks.set_params = true)" in out
    assert "arming" not in out
    # It asked for GUID_OPTIONS and wrote nothing (the log's own record of the link).
    sent = _sent(run)
    assert any(m.get_type() == "PARAM_REQUEST_READ" and m.param_id == "GUID_OPTIONS" for m in sent)
    assert not any(m.get_type() == "PARAM_SET" for m in sent)


def _sent(run: CompanionRun) -> list:
    """The MAVLink messages the companion sent, decoded from its flight log."""
    parser = mav.MAVLink(None)
    out: list = []
    for frame in run.flight_log().payloads("/mavlink"):
        if frame["direction"] == "tx":
            out.extend(parser.parse_buffer(base64.b64decode(frame["data"])) or [])
    return out


def test_companion_asks_arducopter_for_the_telemetry_it_reads(refused):
    requested = {
        round(m.param1): m.param2 for m in _sent(refused[0])
        if m.get_type() == "COMMAND_LONG" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
    }
    assert requested == {
        mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: pytest.approx(1e6 / 30.0),
        # the heading check before take-off, and the flight log's figures
        mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: pytest.approx(1e6 / 25.0),
        mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: pytest.approx(1e6 / 5.0),
        mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: pytest.approx(1e6 / 10.0),
        mav.MAVLINK_MSG_ID_SYS_STATUS: pytest.approx(1e6 / 2.0),  # the battery
    }


def test_companion_checks_arducopter_angle_boost(refused):
    reads = {
        m.param_id for m in _sent(refused[0]) if m.get_type() == "PARAM_REQUEST_READ"
    }
    assert "ATC_ANGLE_BOOST" in reads
    assert "ATC_ANGLE_BOOST is 1: ArduCopter would divide our thrust by cos(tilt)" in (
        refused[0].output()
    )


def test_a_killed_leaders_arducopter_lands_it_on_its_gcs_fail_safe(tmp_path):
    """GUIDED_NOGPS has no setpoint-loss fail-safe that lands: the companion sets ArduCopter's
    GCS fail-safe on its own heartbeats (FS_GCS_ENABLE 5, SYSID_MYGCS, FS_GCS_TIMEOUT), so a
    SIGKILLed leader's vehicle levels after GUID_TIMEOUT, holds its height through the timeout
    and Land's pause, then lands; the follower descends in step."""
    with active_pair_behind_a_gate(
        tmp_path, "ardu-kill", scenario=SCENARIO, flavour="-ardupilot"
    ) as (sitl, _gate, leader, follower):
        assert "FS_GCS_ENABLE 0 → 5" in leader.output()
        leader.proc.send_signal(signal.SIGKILL)
        leader.proc.wait()
        follower.wait_for(": descending in step with the team", 10.0)
        assert follower.wait_exit(40.0) == EXIT_CUT_SHORT, follower.output()
        deadline = time.monotonic() + 20.0
        while truth(sitl)[-1]["armed"][0] and time.monotonic() < deadline:
            time.sleep(0.5)
    samples = truth(sitl)
    modes = [s["modes"][0] for s in samples]
    assert "LAND" in modes, sorted(set(modes))
    landing = [s["vehicles"][0]["velocity_enu_m_s"][2] for s in samples
               if s["modes"][0] == "LAND" and s["vehicles"][0]["position_enu_m"][2] > 0.3]
    assert landing and min(landing) > -0.9  # LAND_SPEED's descent, not a fall
    end = samples[-1]
    assert end["armed"] == [False, False]
    assert all(v["position_enu_m"][2] < 0.3 for v in end["vehicles"])
