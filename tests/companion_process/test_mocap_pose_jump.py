"""A mocap pose jump at a Motive restart, end to end (real SITL process): the emulated Motive
restarts streaming the leader's body 0.6 m off where it stands. On the ground before take-off
(one companion), beyond PX4's 0.5 m vision gate: the leader's companion forwards the new pose
with its reset_counter stepped, the emulated PX4's estimate resets to it at once (no pose gated
out, LOCAL_POSITION_NED at the shifted pose), and the companion refuses to take off, saying the
jump. In flight (the thesis pair), toward the follower: the team lands, never closer than the
safety distance."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from coop_fc.app.companion import EXIT_CUT_SHORT, EXIT_REFUSED
from coop_fc.flightlog.records import TOPIC_INPUTS
from tests.companion_process.harness import (
    assert_setpoints_sane,
    events,
    kill_all,
    start_companion,
    ticks,
    truth,
)
from tests.netutil import unique_team
from tests.sitl_process.conftest import start_sitl

pytestmark = pytest.mark.process

RESTART_AT_S = 10.0  # the companion forwarding its poses by then (~2 s in on an idle machine)
# Silent briefly: 0.5 s of silence takes the rate the companion measures over its last second
# below its 80 Hz floor, a refusal before take-off (not what this test is about).
DOWN_S = 0.1
SHIFT_EAST_M = 0.6
LEADER_ENU_M = (0.0, -0.5)  # the thesis scenario's leader, resting


def _local_positions(gcs: mavutil.mavfile, until_s: float) -> list[tuple[float, float, float]]:
    """(receive time, north, east) of the leader's LOCAL_POSITION_NED on its GCS link."""
    out = []
    while time.monotonic() < until_s:
        m = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
        if m is not None and m.get_srcSystem() == 1:
            out.append((time.monotonic(), m.x, m.y))
    return out


def test_a_restart_shifting_the_leaders_body_resets_its_autopilots_estimate_at_once(tmp_path):
    sitl = start_sitl(
        tmp_path, "--mocap-noise-m", "0", "--mocap-rot-noise-rad", "0",
        "--natnet-restart", str(RESTART_AT_S), "--natnet-restart-down-s", str(DOWN_S),
        "--natnet-restart-shift-m", f"leader={SHIFT_EAST_M},0,0",
    )
    sitl_started_s = time.monotonic()  # about its simulated time 0 (it runs at real time)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sitl.gcs_port}", source_system=250)
    # The follower never comes: the leader streams its poses disarmed, waiting for it.
    leader = start_companion(
        tmp_path, "thesis-leader.toml", api_port=sitl.api_base, natnet_port=sitl.natnet_port,
        team=unique_team("posejump"), extra=("--set", "supervisor.team_ready_timeout_s=60"),
    )
    try:
        leader.wait_for("preflight → streaming", 30.0)
        before = _local_positions(gcs, sitl_started_s + RESTART_AT_S - 0.2)[-3:]
        leader.wait_for("own mocap pose jumped", 5.0)
        while gcs.recv_match(blocking=False) is not None:  # sent before the jump
            pass
        after = _local_positions(gcs, time.monotonic() + 3.0)
        assert leader.wait_exit(15.0) == EXIT_REFUSED, leader.output()
    finally:
        kill_all(leader)
        gcs.close()
        printed = sitl.stop()
    assert (f"NatNet restarts at {RESTART_AT_S:g} s: silent {DOWN_S:g} s, then frames from 1, "
            f"rigid bodies re-numbered in reverse, leader shifted ({SHIFT_EAST_M:g}, 0, 0) m ENU"
            in printed)
    # The companion flew (here: streamed) on the shifted pose, and said why the counter stepped.
    own = [t["own_mocap_enu_m"] for t in ticks(leader) if t["own_mocap_enu_m"] is not None]
    assert own[0][:2] == pytest.approx(LEADER_ENU_M, abs=1e-4)
    assert own[-1][:2] == pytest.approx((LEADER_ENU_M[0] + SHIFT_EAST_M, LEADER_ENU_M[1]),
                                        abs=1e-4)
    (jumped,) = [e for e in events(leader) if e.startswith("own mocap pose jumped")]
    assert "reset_counter 1" in jumped, jumped
    refusal = ("streaming → refused: check failed before take-off (for 0.5 s): mocap body leader "
               "jumped 0.60 m (0.60, 0.00, 0.00) at a mocap server restart: the frame it is seen "
               "in moved: no take-off (the jump is latched until the companion restarts)")
    assert refusal in events(leader)
    # Every forwarded pose fused, the jump by a reset (one per new counter), none gated out.
    assert sitl.counter("leader", "", "resets") >= 1
    assert sitl.counter("leader", "", "gated") == 0
    assert sitl.counter("leader", "", "fused") > 100
    # The estimate (NED) before at the truth, after at the shifted pose.
    assert before and after, (before, after)
    for _, north, east in before:
        assert (north, east) == pytest.approx((LEADER_ENU_M[1], LEADER_ENU_M[0]), abs=0.01)
    for _, north, east in after:
        assert (north, east) == pytest.approx(
            (LEADER_ENU_M[1], LEADER_ENU_M[0] + SHIFT_EAST_M), abs=0.01), (before, after)


FLYING_RESTART_AT_S = 30.0  # the pair active by then (~20 s in on an idle machine)
SAFETY_DISTANCE_M = 0.6  # the thesis pair's safety distance


@pytest.mark.slow
def test_a_restart_shifting_the_leader_toward_the_follower_in_flight_lands_the_pair_apart(
    tmp_path,
):
    """Once the leader flew the 0.6 m jump out, north toward its follower, and the two came
    within 0.32 m, unsaid. Now both see the jump: the team lands, the leader on a reference
    shifted by its jump, the follower without the leader's terms."""
    sitl = start_sitl(
        tmp_path, "--mocap-noise-m", "0", "--mocap-rot-noise-rad", "0",
        "--natnet-restart", str(FLYING_RESTART_AT_S), "--natnet-restart-down-s", str(DOWN_S),
        "--natnet-restart-shift-m", "leader=0,-0.6,0",
    )
    team = unique_team("posejumpfly")
    leader, follower = runs = [
        start_companion(tmp_path, f"thesis-{role}.toml", api_port=sitl.api_base + i,
                        natnet_port=sitl.natnet_port, team=team)
        for i, role in enumerate(("leader", "follower"))
    ]
    try:
        codes = [c.wait_exit(FLYING_RESTART_AT_S + 60.0) for c in runs]
    finally:
        kill_all(*runs)
        sitl.stop()
    said = {c.name: events(c) for c in runs}
    for c in runs:  # it flew, active, when Motive restarted
        assert any(e.startswith("takeoff → active") for e in said[c.name]), said[c.name]
    led, followed = said[leader.name], said[follower.name]
    jump = ("mocap body leader jumped 0.60 m (0.00, -0.60, 0.00) at a mocap server restart: the "
            "frame it is seen in moved; landing with the team")
    # Said once by each, as its landing began, or while it landed already in step with the
    # other's (the one that saw the restart a frame sooner).
    for lines in (led, followed):
        assert [e for e in lines if jump in e and "landing: " in e] in (
            [f"active → landing: {jump}"], [f"fail-safe while landing: {jump}"]), lines
    # The follower's law without the leader's terms from the restart on (stale in the gap,
    # then jumped: never restored), to the floor.
    seen = [i["bodies"]["leader"] for i in follower.flight_log().payloads(TOPIC_INPUTS)]
    dropped = seen.index(None)
    assert dropped > 0 and all(p is None for p in seen[dropped:]), seen[dropped:]
    # A fail-safe's landing (6), or the descent in step with it (0: the other's to report).
    assert EXIT_CUT_SHORT in codes and set(codes) <= {0, EXIT_CUT_SHORT}, [
        c.output() for c in runs]
    for c in runs:
        assert_setpoints_sane(ticks(c), 0.6)
    samples = truth(sitl)
    gaps = [math.dist(s["vehicles"][0]["position_enu_m"], s["vehicles"][1]["position_enu_m"])
            for s in samples]
    assert min(gaps) > SAFETY_DISTANCE_M, min(gaps)
    assert samples[-1]["armed"] == [False, False]
    # The leader stayed where it flew in the world: no 0.5 m lurch north after the restart.
    north = [s["vehicles"][0]["position_enu_m"][1] for s in samples
             if s["t_s"] >= FLYING_RESTART_AT_S]
    assert north and max(north) - north[0] < 0.15, (north[0], max(north))
