"""`coop-fc demo` end to end: SITL + companions + mission over real sockets, then cleanup."""

from __future__ import annotations

import json
import math
import socket
from pathlib import Path

import pytest

from coop_fc.ops.demo import REPO_CONFIGS, DemoOptions, run_demo
from tests.netutil import unique_team

pytestmark = [pytest.mark.process, pytest.mark.slow]


def test_demo_flies_the_thesis_mission_and_delivers_the_load(tmp_path: Path) -> None:
    """Flown on ports of its own: here the PX4 SITL ports a manual session would hold are
    taken for the whole run."""
    taken = []
    for port in (14540, 14541, 14550, 1510):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:  # held already (another session): taken all the same
            s.close()
            continue
        taken.append(s)
    try:
        code, run_dir = run_demo(DemoOptions(out_root=tmp_path, team=unique_team("demo")),
                                 out=lambda _line: None)
    finally:
        for s in taken:
            s.close()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert code == 0, summary
    assert summary["success"] is True
    assert summary["steps_done"] == 5
    assert all(c["ok"] for c in summary["criteria"].values())
    assert (run_dir / "sitl" / "sitl-truth.mcap").is_file()
    assert (run_dir / "load_track.png").is_file()
    crit = summary["criteria"]
    for name in ("load_position_error_m", "min_vehicle_distance_m", "max_tilt_rad",
                 "spacing_error_m[leader-follower]"):
        assert math.isfinite(crit[name]["value"]) and crit[name]["ok"] is True, (name, crit)
    assert crit["load_position_error_m"]["limit"] == 0.10
    assert crit["spacing_error_m[leader-follower]"]["limit"] == 0.05
    assert not [name for name in crit if name.startswith("offset_error_m")]  # no formation
    assert crit["min_vehicle_distance_m"]["limit"] == 0.6  # the scenario's safety distance
    assert "not_judged" not in summary
    assert crit["no_command_rejected"]["detail"] == "every command accepted"
    # The cables' state is in the SITL's truth log, so slack and tension are judged too.
    assert 0.0 < crit["max_tension_n"]["value"] <= crit["max_tension_n"]["limit"]
    assert 0.0 <= crit["cruise_slack_time_s"]["value"] <= crit["cruise_slack_time_s"]["limit"]
    assert {"positions", "spacing", "altitudes", "speeds", "attitude", "trajectory_3d",
            "force", "cable_tensions"} <= {p.stem for p in (run_dir / "figures").glob("*.png")}
    assert sorted(p.name for p in (run_dir / "flight-logs").iterdir()) == [
        "follower.mcap", "leader.mcap"]


def test_an_unreachable_target_fails_the_demo_with_a_readable_reason(tmp_path: Path) -> None:
    # The shipped mission with its last goto's target outside the geofence, the steps before it
    # left out: the mission fails at that goto whichever step it is, and they would only delay it.
    text = (REPO_CONFIGS / "missions" / "thesis_transport.toml").read_text()
    header, *steps = text.split("[[steps]]")
    bad = tmp_path / "unreachable.toml"
    bad.write_text("[[steps]]".join([header, *steps[3:]]).replace("[1.0, -0.5, 1.6]",
                                                                    "[1.0, -9.5, 1.6]"))
    code, run_dir = run_demo(DemoOptions(mission=bad, out_root=tmp_path,
                                         team=unique_team("demo")), out=lambda _line: None)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert code == 1 and summary["success"] is False
    assert "rejected goto" in summary["reason"] and "outside the geofence" in summary["reason"]
    assert summary["criteria"]["children_stopped_cleanly"]["ok"] is True


def test_demo_flies_the_three_agent_plate_with_its_own_companion_configs(tmp_path: Path) -> None:
    """`--scenario three-agents-plate --mission plate_transport.toml`: the plate team's
    companions (configs/companions/plate-*.toml) are found by themselves and the formation is
    judged as `coop-fc sim` judges it (no leader-follower spacing pair; each follower on its
    offset from the leader)."""
    opts = DemoOptions(scenario="three-agents-plate",
                       mission=REPO_CONFIGS / "missions" / "plate_transport.toml",
                       out_root=tmp_path, team=unique_team("demo"))
    code, run_dir = run_demo(opts, out=lambda _line: None)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert code == 0, summary
    assert summary["success"] is True and summary["steps_done"] == 2
    crit = summary["criteria"]
    assert all(c["ok"] for c in crit.values()), crit
    assert not [name for name in crit if name.startswith("spacing_error_m")]
    for follower in ("left", "right"):  # 1.2-2.2 mm at the end of the cruise
        offset = crit[f"offset_error_m[leader-{follower}]"]
        assert offset["limit"] == 0.05 and 0.0 <= offset["value"] < 0.02, offset
    assert crit["children_stopped_cleanly"]["detail"] == (
        "sitl: 0, companion-leader: 0, companion-left: 0, companion-right: 0")
    assert crit["load_position_error_m"]["limit"] == 0.10
    assert crit["min_vehicle_distance_m"]["limit"] == 0.6
    assert 0.0 < crit["max_tension_n"]["value"] <= crit["max_tension_n"]["limit"]
    assert "(1.0, 0.5)" in crit["load_delivered"]["detail"]
    assert sorted(p.name for p in (run_dir / "flight-logs").iterdir()) == [
        "leader.mcap", "left.mcap", "right.mcap"]
    assert {"positions", "spacing", "trajectory_3d", "cable_tensions"} <= {
        p.stem for p in (run_dir / "figures").glob("*.png")}
    assert (run_dir / "load_track.png").is_file()
