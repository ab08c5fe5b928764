"""The battery checks over real sockets: the SITL's emulated PX4 reports a battery that drains
while armed (SYS_STATUS), and the companions read it (real SITL process, two companions)."""

from __future__ import annotations

import pytest

from coop_fc.app.companion import EXIT_CUT_SHORT, EXIT_REFUSED
from coop_fc.bus.schema import AgentState
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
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

pytestmark = [pytest.mark.process, pytest.mark.slow]

MAX_TILT_RAD = 0.6


def test_a_low_battery_refuses_the_take_off_naming_its_charge(tmp_path):
    # The refusal comes at the end of the pre-flight checks' time (10 s by default): 3 s, past
    # the mocap latency's measurement (the first second of frames), leaves the battery alone.
    sitl = start_sitl(tmp_path, "--set", "vehicles[0].battery_start_pct=25")
    c = start_companion(tmp_path, "thesis-leader.toml", api_port=sitl.api_base,
                        natnet_port=sitl.natnet_port, team=unique_team("battery"),
                        extra=("--set", "team.teammates=[]",
                               "--set", "supervisor.preflight_timeout_s=3.0"))
    try:
        assert c.wait_exit(30.0) == EXIT_REFUSED, c.output()
    finally:
        kill_all(c)
        sitl.stop()
    assert ("pre-flight checks failed: battery at 25 %, below "
            "supervisor.battery_takeoff_min_pct 30 %: charge or change it") in c.output()
    assert truth(sitl)[-1]["armed"] == [False, False]


def test_a_battery_running_down_in_flight_warns_then_lands_the_team_together(tmp_path):
    # The leader's at 22 %, 0.1 % a second while armed: the warning charge, 21 %, then the
    # landing charge, 20 %, in flight.
    sitl = start_sitl(tmp_path, "--set", "vehicles[0].battery_start_pct=22",
                      "--set", "vehicles[0].battery_drain_pct_per_min=6")
    team = unique_team("batteryland")
    leader, follower = runs = [
        start_companion(tmp_path, f"thesis-{role}.toml", api_port=sitl.api_base + i,
                        natnet_port=sitl.natnet_port, team=team,
                        extra=("--set", "supervisor.battery_takeoff_min_pct=21",
                               "--set", "supervisor.battery_warn_pct=21"))
        for i, role in enumerate(("leader", "follower"))
    ]
    try:
        with open_session(BusSettings(team=team)) as session:  # the operator's view
            states = TeamBus(session, team).state_inbox()
            for c in runs:
                c.wait_for("takeoff → active", 60.0)
            # the latest states, in flight: each carries its autopilot's charge
            flying = [s for s in states.drain() if isinstance(s, AgentState)]
        codes = [c.wait_exit(90.0) for c in runs]
    finally:
        kill_all(*runs)
        sitl.stop()
    assert codes == [EXIT_CUT_SHORT, 0], [c.output() for c in runs]
    charges = {a: {s.battery_remaining_pct for s in flying if s.agent_id == a}
               for a in ("leader", "follower")}
    assert charges["leader"] and charges["leader"] <= {20, 21, 22}, charges
    assert charges["follower"] == {90}, charges  # not drained: 90 % throughout
    said = events(leader)
    warning = ("battery at 21 %, at or below supervisor.battery_warn_pct 21 %: the team lands at "
               "20 % (supervisor.battery_land_pct)")
    landing = ("active → landing: battery at 20 %, at or below supervisor.battery_land_pct 20 %: "
               "landing with the team")
    assert said.count(warning) == 1 and landing in said, said
    assert said.index(warning) < said.index(landing)
    assert "degraded" in {s.health for s in flying if s.agent_id == "leader"}  # the operator's
    assert "active → landing: teammate leader landing: descending in step with the team" in (
        events(follower))
    for c in runs:
        assert_setpoints_sane(ticks(c), MAX_TILT_RAD)
    samples = truth(sitl)
    assert samples[-1]["armed"] == [False, False]
    assert all(v["position_enu_m"][2] < 0.3 for v in samples[-1]["vehicles"])
