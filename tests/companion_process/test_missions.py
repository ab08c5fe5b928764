"""Two companion processes fly the thesis experiment against the SITL process (real time).

Done-when of issue 5: the mission succeeds with the criteria of the world issue, and both
companions' logs replay bit for bit through `coop-fc log replay` (issue 7) and are put on one
timeline by `coop-fc log plot` from the mocap frames both received, one copied onto a clock
ahead; a killed
leader is landed by its autopilot's offboard-loss fail-safe while the follower descends in step;
own-mocap dropouts of 1 s are ridden out and of 5 s end in a landing (a half-rate stream is
only a warning); the SIGKILLed companion's
log is readable; SIGTERM lands and closes the log; no setpoint is ever non-finite; a 2 s drop
of the leader's MAVLink link (shorter than the heartbeat timeout) lands the team.
"""

from __future__ import annotations

import contextlib
import math
import re
import signal
import time

import pytest

from coop_fc.app.companion import EXIT_CUT_SHORT
from tests.companion_process.harness import (
    MavlinkGate,
    MocapGate,
    assert_setpoints_sane,
    assert_thesis_transport,
    events,
    kill_all,
    operator,
    start_companion,
    ticks,
    truth,
)
from tests.companion_process.replay_checks import (
    assert_changed_damping_gain_via_the_verb,
    assert_changed_damping_limit_shows_at_first_affected_tick,
    assert_info_and_plot,
    assert_plot_aligns_a_log_on_a_clock_ahead,
    assert_replays_bit_for_bit,
)
from tests.netutil import unique_team
from tests.sitl_process.conftest import start_sitl

pytestmark = [pytest.mark.process, pytest.mark.slow]

MAX_TILT_RAD = 0.5
TARGET = (1.0, -0.5, 1.6)  # the leader's goal; the load's is then LOAD_GOAL_XY_M
LOAD_GOAL_XY_M = (1.0, 0.0)


def fly_pair(tmp_path, sitl, team, *, follower_port=None, extra=(), leader_extra=(), flavour="",
             leader_link_port=None):
    """The thesis leader and follower companions (configs `thesis-<role><flavour>.toml`)."""
    leader = start_companion(
        tmp_path,
        f"thesis-leader{flavour}.toml",
        api_port=leader_link_port or sitl.api_base,
        natnet_port=sitl.natnet_port,
        team=team,
        extra=(*extra, *leader_extra),
    )
    follower = start_companion(
        tmp_path,
        f"thesis-follower{flavour}.toml",
        api_port=sitl.api_base + 1,
        natnet_port=follower_port or sitl.natnet_port,
        team=team,
        extra=extra,
    )
    return leader, follower


@contextlib.contextmanager
def active_pair_behind_a_gate(tmp_path, name, *, scenario="thesis-experiment", flavour="",
                              sitl_extra=()):
    """The SITL (`sitl_extra`: more of its arguments) and the thesis pair, 2 s into the active
    phase, the follower's NatNet through a MocapGate: (sitl, gate, leader, follower); all
    stopped at the end."""
    sitl = start_sitl(tmp_path, *sitl_extra, scenario=scenario)
    gate = MocapGate(sitl.natnet_port)
    leader, follower = fly_pair(
        tmp_path, sitl, unique_team(name), follower_port=gate.port, flavour=flavour
    )
    try:
        for c in (leader, follower):
            c.wait_for("takeoff → active", 40.0)
        time.sleep(2.0)
        yield sitl, gate, leader, follower
    finally:
        kill_all(leader, follower)
        gate.close()
        sitl.stop()


# The leader spinning the whole period reads its link and mocap on the loop's thread (one
# companion only: a spinning one takes a whole core of the two).
# The pymavlink flight's leader spins the whole period (reading its sockets on the loop thread),
# its follower sleeps between ticks as by default (as every other flight's companions do): both
# loops in one flight.
@pytest.mark.parametrize(("backend", "leader_spins"), [("pymavlink", True), ("mavsdk", False)])
def test_two_companions_fly_the_thesis_experiment(tmp_path, backend, leader_spins, capsys):
    sitl = start_sitl(tmp_path)
    team = unique_team("mission")
    spin = ("--set", "control.spin_whole_period=true") if leader_spins else ()
    leader, follower = fly_pair(
        tmp_path, sitl, team, extra=("--set", f'link.backend="{backend}"'), leader_extra=spin
    )
    try:
        with operator(team) as op:
            for c in (leader, follower):
                c.wait_for("takeoff → active", 40.0)
            op.command("goto", target_enu_m=TARGET, speed_mps=0.3)
            time.sleep(12.0)
            op.command("land")
            assert leader.wait_exit(30.0) == 0, leader.output()
            assert follower.wait_exit(30.0) == 0, follower.output()
    finally:
        kill_all(leader, follower)
        sitl.stop()
    for c in (leader, follower):
        recs = ticks(c)
        assert_setpoints_sane(recs, MAX_TILT_RAD)
        phases = [r["phase"] for r in recs]
        assert phases[-1] == "landed" or "disarming" in phases
        assert "leader command operator#1: goto accepted" in events(c)
        # The emulated Motive's own latency (the SITL's default 5 ms), in seconds in every tick
        # record once the server's clock rate is measured (its first second of frames).
        latencies = [r["mocap_server_latency_s"] for r in recs[-500:]]
        assert all(lat == pytest.approx(0.005, abs=1e-6) for lat in latencies)
        # The landing saw the bar back on the floor and dropped the load share from then on.
        down = [e for e in events(c) if e.startswith("the load (mocap body load) is back on")]
        assert len(down) == 1 and down[0].endswith("load share dropped from the gravity term")
        shares = [p["force_law"]["load_share_kg"] for p in c.flight_log().payloads("/agent/params")]
        assert shares[0] > 0.0 and shares[-1] == 0.0
    # Every forwarded pose within the emulated EKF2's gate of its estimate: none gated out,
    # no reset (the pose never jumped, the reset_counter stayed 0); poses fused all along (6 s
    # of the 50 Hz forwarding at the least: a loaded machine's companions forward fewer).
    for name in ("leader", "follower"):
        assert sitl.counter(name, "vision", "fused") > 300
        assert sitl.counter(name, "vision", "gated") == 0
        assert sitl.counter(name, "vision", "resets") == 0
    # Judge the transport in the ground truth, at the end of the cruise (before the landing).
    samples = truth(sitl)
    assert_thesis_transport(samples, LOAD_GOAL_XY_M)
    # Both companions' logs replay bit for bit; a changed gain shows at its first affected tick.
    for c in (leader, follower):
        assert_replays_bit_for_bit(c)
        assert_changed_damping_limit_shows_at_first_affected_tick(c)
    assert_changed_damping_gain_via_the_verb(follower, tmp_path / "replay", capsys)
    # either backend's raw channel: the battery, the measured attitude and its rates
    assert_info_and_plot([leader, follower], tmp_path / "figures")
    # one timeline by the mocap frames both received, whatever the follower's clock says
    assert_plot_aligns_a_log_on_a_clock_ahead([leader, follower], tmp_path / "aligned", capsys)


def test_a_frozen_follower_is_lost_by_its_silence_not_the_buss_lease(tmp_path):
    """SIGSTOP keeps the frozen companion's liveliness token for the bus's lease (10 s) while
    its PX4 lands the vehicle after COM_OF_LOSS_T: the leader once carried the bar alone 9 s.
    Its states stopping lose it within teammate_state_timeout_s (1 s). Woken 6 s later, its
    PX4 having landed it, the follower hands back (exit 5) without a setpoint: it once took
    PX4 back into OFFBOARD and climbed the landed vehicle to 0.86 m, then exited 0."""
    with active_pair_behind_a_gate(tmp_path, "freeze") as (sitl, _gate, leader, follower):
        frozen_at = time.monotonic()
        follower.proc.send_signal(signal.SIGSTOP)
        try:
            leader.wait_for("teammate follower silent (no state for 1 s): descending in step",
                            6.0)
            detected_s = time.monotonic() - frozen_at
            time.sleep(max(0.0, 6.0 - (time.monotonic() - frozen_at)))
        finally:
            follower.proc.send_signal(signal.SIGCONT)
        assert leader.wait_exit(40.0) == EXIT_CUT_SHORT, leader.output()
        assert follower.wait_exit(30.0) == 5, follower.output()
    assert detected_s < 3.0
    assert re.search(r"active → handed_back: the control loop did not run for 6\.\d s, more "
                     r"than supervisor\.max_loop_gap_s 1 s", follower.output()), follower.output()
    assert "teammate leader silent" not in follower.output()
    recs = ticks(follower)
    woken = next(k for k, r in enumerate(recs) if r["phase"] == "handed_back")
    assert not any(r["sent"] for r in recs[woken:])
    # PX4's fail-safe landed it: from the wake-up on, the follower never climbs again.
    samples = truth(sitl)
    landed = next(k for k, s in enumerate(samples)
                  if s["modes"][1] == "AUTO_LAND" and s["vehicles"][1]["position_enu_m"][2] < 0.2)
    assert max(s["vehicles"][1]["position_enu_m"][2] for s in samples[landed:]) < 0.2
    assert not samples[-1]["armed"][1]


def test_a_pause_past_the_autopilots_own_shorter_timeout_hands_back(tmp_path):
    """The follower's PX4 at COM_OF_LOSS_T 0.5 s, under supervisor.max_loop_gap_s (1 s): the
    bound is lowered to it at connect, so a 0.8 s SIGSTOP, which PX4's fail-safe has answered
    with Land, is a hand-back (exit 5), not setpoints resumed on the reference of before it."""
    loss_t = ("--set", "vehicles[1].autopilot_params.COM_OF_LOSS_T=0.5")
    with active_pair_behind_a_gate(tmp_path, "short", sitl_extra=loss_t) as (
        _sitl, _gate, leader, follower
    ):
        follower.proc.send_signal(signal.SIGSTOP)
        try:
            time.sleep(0.8)
        finally:
            follower.proc.send_signal(signal.SIGCONT)
        assert follower.wait_exit(30.0) == 5, follower.output()
        assert leader.wait_exit(40.0) == 0, leader.output()
    out = follower.output()
    assert ("supervisor.max_loop_gap_s 1 s lowered to the autopilot's COM_OF_LOSS_T 0.5 s" in
            out), out
    assert re.search(r"active → handed_back: the control loop did not run for 0\.\d s, more "
                     r"than supervisor\.max_loop_gap_s 0\.5 s", out), out


def test_leader_killed_follower_descends_in_step_and_log_survives(tmp_path):
    with active_pair_behind_a_gate(tmp_path, "kill") as (sitl, _gate, leader, follower):
        killed_at = time.monotonic()
        leader.proc.send_signal(signal.SIGKILL)
        leader.proc.wait()
        # its state stops at once; its liveliness token goes when the bus sees the peer gone
        follower.wait_for(": descending in step with the team", 10.0)
        detected_s = time.monotonic() - killed_at
        assert re.search(r"teammate leader (gone|silent \(no state for 1 s\)): descending",
                         follower.output()), follower.output()
        assert follower.wait_exit(40.0) == EXIT_CUT_SHORT, follower.output()
    assert detected_s < 8.0
    # The SIGKILLed companion's log is readable up to its last second.
    log = leader.flight_log()
    recs = log.payloads("companion/tick")
    assert recs and recs[-1]["phase"] == "active"
    assert log.duration_s > 5.0
    assert_setpoints_sane(recs, MAX_TILT_RAD)
    assert_setpoints_sane(ticks(follower), MAX_TILT_RAD)
    samples = truth(sitl)
    final = samples[-1]
    for v in final["vehicles"]:
        assert v["position_enu_m"][2] < 0.3  # both on the floor
    # PX4's Land took the leader down at about MPC_LAND_SPEED (0.7 m/s), not in a fall.
    landing = [s["vehicles"][0]["velocity_enu_m_s"][2] for s in samples
               if s["modes"][0] == "AUTO_LAND" and s["vehicles"][0]["position_enu_m"][2] > 0.15]
    assert landing and min(landing) > -1.1
    # Nobody was dragged: each vehicle came down near where it was flying.
    at_kill = next(s for s in samples if s["vehicles"][0]["position_enu_m"][2] > 1.4)
    for before, after in zip(at_kill["vehicles"], final["vehicles"], strict=True):
        shift = math.dist(before["position_enu_m"][:2], after["position_enu_m"][:2])
        assert shift < 0.5


def test_mocap_dropouts_one_second_recovers_five_seconds_lands(tmp_path):
    with active_pair_behind_a_gate(tmp_path, "dropout") as (sitl, gate, leader, follower):
        # A stream at half the rate (60 Hz) is a warning in flight, not a landing.
        gate.thin(2, 2.5)
        follower.wait_for("Hz in flight, outside 80-400 Hz: flying on", 3.0)
        follower.wait_for("mocap body follower back inside the rate band", 4.0)
        assert "mocap body follower at " in follower.output()
        gate.drop(1.0)
        follower.wait_for("own mocap stale: damping on the autopilot's velocity", 3.0)
        follower.wait_for("own mocap fresh again", 4.0)
        time.sleep(3.0)
        assert "landing" not in follower.output()
        gate.drop(5.0)
        follower.wait_for("own mocap stale for", 6.0)
        leader.wait_for("teammate follower landing: descending in step", 5.0)
        assert follower.wait_exit(40.0) == EXIT_CUT_SHORT, follower.output()
        assert leader.wait_exit(40.0) == 0, leader.output()
    recs = ticks(follower)
    assert_setpoints_sane(recs, MAX_TILT_RAD)
    assert any(r["velocity_source"] == "autopilot" for r in recs)
    assert any(r["phase"] == "active" and r["health"] == "degraded" for r in recs)
    # The fail-safe reached the controller as params with no terms, and replays bit for bit.
    params = follower.flight_log().payloads("/agent/params")
    assert [len(p["terms"]) > 0 for p in params][:3] == [True, False, True]
    assert_replays_bit_for_bit(follower)
    assert all(v["position_enu_m"][2] < 0.3 for v in truth(sitl)[-1]["vehicles"])
    # The poses after a drop went with a new reset_counter (the velocity filter restarted on
    # the gap): PX4's estimator reset to them rather than gating them.
    assert sitl.counter("follower", "vision", "resets") >= 1
    assert sitl.counter("follower", "vision", "gated") == 0


def test_own_mocap_lost_past_ekf2s_dead_reckoning_hands_the_vehicle_to_px4s_fail_safe(tmp_path):
    """A follower's mocap gone for longer: its blind landing damps on PX4's velocity until
    PX4 stops LOCAL_POSITION_NED (EKF2_NOAID_TOUT, 5 s); with nothing left to damp on, the
    companion stops its setpoints and commands Land, which PX4 refuses without a position, so
    its offboard-loss fail-safe takes the vehicle down; the leader lands in step."""
    with active_pair_behind_a_gate(tmp_path, "noaid") as (sitl, gate, leader, follower):
        gate.drop(9.0)
        follower.wait_for("own mocap stale for", 4.0)
        leader.wait_for("teammate follower landing: descending in step", 3.0)
        follower.wait_for("the autopilot's velocity estimate (LOCAL_POSITION_NED)", 6.0)
        assert follower.wait_exit(40.0) == 5, follower.output()
        assert leader.wait_exit(40.0) == 0, leader.output()
    said = follower.output()
    assert "the autopilot did not take the land command (rejected or no answer)" in said
    assert "the autopilot left the companion control mode: it has the vehicle" in said
    recs = ticks(follower)
    assert_setpoints_sane(recs, MAX_TILT_RAD)
    # Blind, on PX4's velocity, before the hand-back (no setpoint after it).
    assert any(r["velocity_source"] == "autopilot" and r["phase"] == "landing" for r in recs)
    # The age of PX4's estimate that decided it, in every tick's record: fresh while flying
    # (dead-reckoned after the loss), past autopilot_velocity_stale_s (0.5 s) for the confirm
    # time (0.3 s) at the hand-back.
    back = next(k for k, r in enumerate(recs) if r["phase"] == "handed_back")
    assert all(r["fused_estimate_age_s"] < 0.5 for r in recs[:back] if r["phase"] == "active")
    assert recs[back]["fused_estimate_age_s"] >= 0.8
    samples = truth(sitl)
    landing = next(k for k, s in enumerate(samples) if s["modes"][1] == "AUTO_LAND")
    assert samples[landing]["vehicles"][1]["position_enu_m"][2] > 0.3  # handed back in the air
    assert {s["modes"][1] for s in samples[landing:] if s["armed"][1]} == {"AUTO_LAND"}
    assert samples[-1]["armed"] == [False, False]
    assert all(v["position_enu_m"][2] < 0.3 for v in samples[-1]["vehicles"])


def test_sigterm_lands_and_closes_the_log(tmp_path):
    sitl = start_sitl(tmp_path)
    team = unique_team("sigterm")
    leader, follower = fly_pair(tmp_path, sitl, team)
    try:
        for c in (leader, follower):
            c.wait_for("takeoff → active", 40.0)
        for c in (leader, follower):
            c.proc.send_signal(signal.SIGTERM)
        for c in (leader, follower):
            assert c.wait_exit(40.0) == 0, c.output()
    finally:
        kill_all(leader, follower)
        sitl.stop()
    for c in (leader, follower):
        log = c.flight_log()
        assert log.writer_stats is not None  # close() wrote the summary
        assert "active → landing: stop signal" in events(c)


def test_a_link_drop_shorter_than_the_heartbeat_timeout_lands_the_team(tmp_path):
    # PX4 takes the vehicle after COM_OF_LOSS_T (1 s); the heartbeat's 3 s timeout once left the
    # companion and its team unaware of it. The autopilot's LOCAL_POSITION_NED stopping tells.
    sitl = start_sitl(tmp_path)
    gate = MavlinkGate(sitl.api_base)  # the leader's link, through a relay that can cut it
    leader, follower = fly_pair(tmp_path, sitl, unique_team("linkdrop"),
                                leader_link_port=gate.companion_port)
    try:
        for c in (leader, follower):
            c.wait_for("takeoff → active", 40.0)
        time.sleep(1.0)
        # Longer than COM_OF_LOSS_T and the position's 1 s, and started right after a heartbeat
        # (1 Hz) passed: one heartbeat lost, a 2 s gap, a second short of the heartbeat's 3 s
        # timeout (started anywhere, a 1.5 s drop lost two at times: a 3.0 s gap, the link lost).
        gate.drop_after_heartbeat(1.5)
        leader.wait_for("no LOCAL_POSITION_NED from the autopilot for 1.", 10.0)
        follower.wait_for("teammate leader landing: descending in step with the team", 10.0)
        codes = [c.wait_exit(60.0) for c in (leader, follower)]
    finally:
        kill_all(leader, follower)
        gate.close()
        sitl.stop()
    assert codes[1] == 0, follower.output()
    # 6 (landed by a fail-safe of its own) when the autopilot is back in OFFBOARD, flying our
    # landing, by its next heartbeat; 5 if that heartbeat still shows its own land mode (it then
    # has the vehicle); the follower, descending in step with it, 0
    assert codes[0] in (EXIT_CUT_SHORT, 5), leader.output()
    assert any("active → landing: no LOCAL_POSITION_NED from the autopilot" in e
               for e in events(leader))
    samples = truth(sitl)
    assert not any(samples[-1]["armed"])  # both on the ground, disarmed
