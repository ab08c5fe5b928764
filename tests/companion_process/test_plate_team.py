"""Three companion processes fly the plate team (`coop-fc sitl three-agents-plate`, real time,
real Zenoh) and lose the leader's companion in the transport.

The leader's companion SIGKILLed on its way to the plate's waypoint: its PX4's offboard-loss
fail-safe lands it, faster than `land_speed_mps`; both formation followers lose it within a
bounded time and land on references of their own that go down with the leader's mocap height
(at most at `land_follow_max_speed_mps`), so they stay nearer its height, disarm and exit 6
(landed by a fail-safe); the plate comes down with no cable pulled hard and no setpoint in any
log is non-finite.
"""

from __future__ import annotations

import math
import re
import signal
import time

import pytest
from pymavlink import mavutil

from coop_fc.app.companion import EXIT_CUT_SHORT
from tests.companion_process.harness import (
    assert_setpoints_sane,
    events,
    kill_all,
    operator,
    start_companion,
    ticks,
    truth,
)
from tests.netutil import unique_team
from tests.sitl_process.conftest import SitlRun, start_sitl

pytestmark = [pytest.mark.process, pytest.mark.slow]

ROLES = ("leader", "left", "right")
MAX_TILT_RAD = 0.5
LAND_SPEED_MPS = 0.3  # the plate configs' mission.land_speed_mps
FOLLOW_MAX_SPEED_MPS = 0.7  # and land_follow_max_speed_mps
# The highest height difference between the PX4-landed leader and a follower, from its Land to
# the last disarm: 0.25-0.28 m measured, the leader above them as its PX4 takes it (it rose
# while its companion was gone and theirs began down); past them, they fly at most 0.12 m above
# it, damping about their reference's rate. Damping their own velocity they lagged that
# reference by damping × speed / gain (1 s × the leader's 0.68 m/s with the plate configs'
# gains): 0.63 m, and 0.72-0.77 m while they kept to their own ramps.
MAX_HEIGHT_DIFFERENCE_M = 0.4
WAYPOINT = (1.5773502691896258, 0.5, 1.6)  # plate_transport.toml's: the plate's centre to (1, 0.5)
MAX_TENSION_N = 8.0  # 5.1-5.9 N measured (4.2-4.6 on own ramps; 1.5 N at rest); the limit is 30 N


def _descent_speed(samples: list[dict], vehicle: int) -> float:
    """The vehicle's mean descent speed (m/s) from 1.3 m down to 0.5 m, in the ground truth."""
    down = [s for s in samples if s["armed"][vehicle]]
    top = next(k for k in range(len(down) - 1, -1, -1)
               if down[k]["vehicles"][vehicle]["position_enu_m"][2] > 1.3)
    low = next(k for k in range(top, len(down))
               if down[k]["vehicles"][vehicle]["position_enu_m"][2] < 0.5)
    dz = (down[top]["vehicles"][vehicle]["position_enu_m"][2]
          - down[low]["vehicles"][vehicle]["position_enu_m"][2])
    return dz / (down[low]["t_s"] - down[top]["t_s"])


def _wait_disarmed(sitl: SitlRun, sysid: int, timeout_s: float) -> bool:
    """Whether vehicle `sysid`'s heartbeat on the SITL's GCS port says disarmed within
    timeout_s: the followers, down with the leader, may exit before its PX4 disarms it (its land
    detector and COM_DISARM_LAND, ~3 s after touch-down)."""
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sitl.gcs_port}", source_system=255)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if (hb is not None and hb.get_srcSystem() == sysid
                    and not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
                return True
        return False
    finally:
        gcs.close()


def _height_difference_m(samples: list[dict], start: int) -> float:
    """The highest |z_follower − z_leader| (m) in the ground truth from sample `start` while any
    vehicle is armed."""
    worst = 0.0
    for s in samples[start:]:
        if not any(s["armed"]):
            break
        z = [v["position_enu_m"][2] for v in s["vehicles"]]
        worst = max(worst, abs(z[1] - z[0]), abs(z[2] - z[0]))
    return worst


def test_plate_leader_killed_followers_land_with_it(tmp_path):
    sitl = start_sitl(tmp_path, scenario="three-agents-plate", vehicles=len(ROLES))
    team = unique_team("platekill")
    leader, left, right = runs = [
        start_companion(tmp_path, f"plate-{role}.toml", api_port=sitl.api_base + i,
                        natnet_port=sitl.natnet_port, team=team)
        for i, role in enumerate(ROLES)
    ]
    try:
        with operator(team) as op:
            for c in runs:
                c.wait_for("takeoff → active", 60.0)
            op.command("goto", target_enu_m=WAYPOINT, speed_mps=0.3)
            left.wait_for("goto accepted", 5.0)
            time.sleep(1.5)  # on the way: the plate moving under the team
            killed_at = time.monotonic()
            leader.proc.send_signal(signal.SIGKILL)
            leader.proc.wait()
            detected_s = []
            for c in (left, right):
                c.wait_for(": descending in step with the team", 10.0)
                detected_s.append(time.monotonic() - killed_at)
            codes = [c.wait_exit(60.0) for c in (left, right)]
            leader_disarmed = _wait_disarmed(sitl, 1, 10.0)
    finally:
        kill_all(*runs)
        sitl.stop()
    assert codes == [EXIT_CUT_SHORT, EXIT_CUT_SHORT], [left.output(), right.output()]
    assert leader_disarmed
    assert max(detected_s) < 3.0, detected_s  # its token gone, or its states 1 s silent
    for c in (left, right):
        said = events(c)
        assert any(re.fullmatch(r"active → landing: teammate leader (gone|silent \(no state "
                                r"for 1 s\)): descending in step with the team", e)
                   for e in said), said
        assert any(e.startswith("landing on a reference of its own from ") and
                   e.endswith("at 0.3 m/s, faster with leader up to 0.7 m/s: the offset from "
                              "leader held horizontally only")
                   for e in said), said
        assert_setpoints_sane(ticks(c), MAX_TILT_RAD)
    # The SIGKILLed leader's log is readable up to its last tick, in flight.
    leader_ticks = ticks(leader)
    assert leader_ticks[-1]["phase"] == "active"
    assert_setpoints_sane(leader_ticks, MAX_TILT_RAD)
    samples = truth(sitl)
    # The leader's PX4 took it down (its offboard-loss fail-safe: Land) and disarmed it.
    k_taken, taken = next((k, s) for k, s in enumerate(samples) if s["modes"][0] == "AUTO_LAND")
    assert taken["vehicles"][0]["position_enu_m"][2] > 1.0
    assert samples[-1]["armed"] == [False, False, False]
    assert all(v["position_enu_m"][2] < 0.3 for v in samples[-1]["vehicles"])
    # The leader down faster than land_speed_mps; the followers with it, faster than their own
    # ramps, within the cap, and near its height all the way down.
    leader_speed = _descent_speed(samples, 0)
    assert leader_speed > LAND_SPEED_MPS + 0.2, leader_speed  # 0.68 m/s measured
    for vehicle in (1, 2):
        speed = _descent_speed(samples, vehicle)  # 0.45-0.48 m/s measured, 0.30 on own ramps
        assert LAND_SPEED_MPS + 0.08 < speed < FOLLOW_MAX_SPEED_MPS, (vehicle, speed)
    difference = _height_difference_m(samples, k_taken)
    assert difference < MAX_HEIGHT_DIFFERENCE_M, difference
    assert max(max(s["cable_tensions_n"]) for s in samples) < MAX_TENSION_N
    # Nobody was dragged: the leader came down where its PX4 took it, the followers beside it.
    for before, after in zip(taken["vehicles"], samples[-1]["vehicles"], strict=True):
        assert math.dist(before["position_enu_m"][:2], after["position_enu_m"][:2]) < 0.5
