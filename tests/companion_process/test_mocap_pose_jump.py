"""A mocap pose jump at a Motive restart, end to end (real SITL process, one companion): the
emulated Motive restarts streaming the leader's body 0.6 m east of where it stands (beyond
PX4's 0.5 m vision gate), the leader's companion, on the ground before take-off, forwards the
new pose with its reset_counter stepped, and the emulated PX4's estimate resets to it at once:
no pose gated out, LOCAL_POSITION_NED at the shifted pose."""

from __future__ import annotations

import signal
import time

import pytest
from pymavlink import mavutil

from tests.companion_process.harness import events, kill_all, start_companion, ticks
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
        leader.proc.send_signal(signal.SIGTERM)
        assert leader.wait_exit(15.0) == 0, leader.output()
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
