"""Closed-loop lockstep flights: inner-loop signs, scenario successes, fault runs, the verb."""

import dataclasses
import json
import math
import time

import numpy as np
import pytest

from coop_fc.cli import main as cli_main
from coop_fc.core import quat
from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.writer import git_revision
from sitl.autopilot import ned
from sitl.autopilot.attitude_control import AttitudeController, AttitudeGains
from sitl.lockstep import autopilot_settings_not_applied, run
from sitl.outcome import summarize
from sitl.physics import LoadSpec, VehicleSpec, World, WorldSpec
from sitl.scenario import build_world_spec, load_scenario


def test_pitch_forward_ned_setpoint_accelerates_north_in_enu_truth():
    v = VehicleSpec()
    world = World(WorldSpec(vehicles=(v,), start_enu_m=((0.0, 0.0, 5.0),), start_yaw_rad=(0.0,),
                            load=LoadSpec(), load_start_enu_m=(9.0, 0.0, 0.0),
                            load_start_yaw_rad=0.0, cables=()))
    ctl = AttitudeController(v, AttitudeGains(), thr_mdl_fac=0.0)
    # Nose north (NED yaw 0), pitch 10° nose down: FRD pitch is negative.
    q_sp = ned.quat_from_euler(0.0, math.radians(-10.0), 0.0)
    thrust = v.mass_kg * 9.81 / v.max_thrust_n / math.cos(math.radians(10.0))
    world.set_rotor_thrusts_n(0, [v.mass_kg * 9.81 / 4] * 4)
    for k in range(1500):
        s = world.vehicle(0)
        if k % 2 == 0:
            cmd = ctl.update(q_sp, thrust, ned.q_ned_frd_from_enu_flu(s.q_enu_flu),
                             ned.flu_to_frd(s.omega_flu_rad_s))
        world.step(0.001, [cmd])
    s = world.vehicle(0)
    assert s.velocity_enu_m_s[1] > 1.0          # north is +y in ENU
    assert abs(s.velocity_enu_m_s[0]) < 0.3    # not east
    _roll, pitch, yaw = ned.euler_from_quat(ned.q_ned_frd_from_enu_flu(s.q_enu_flu))
    assert pitch == pytest.approx(math.radians(-10.0), abs=math.radians(1.0))
    assert abs(yaw) < math.radians(3.0)


def test_miscalibrated_thrust_model_shows_as_altitude_error_not_a_crash():
    # A companion that believes its motors quadratic while they are linear under-thrusts.
    over = ["mission.land=false"]
    good = run(load_scenario("thesis-experiment", tuple(over)))
    loaded = load_scenario("thesis-experiment", tuple(over))
    vehicles = list(loaded.scenario.vehicles)
    vehicles[1] = dataclasses.replace(vehicles[1], companion_quadratic_factor=0.5)
    sc = dataclasses.replace(loaded.scenario, vehicles=tuple(vehicles))
    bad = run(dataclasses.replace(loaded, scenario=sc))
    z_good = good.trace.arrays()["vehicle_p"][-1, 1, 2]
    z_bad = bad.trace.arrays()["vehicle_p"][-1, 1, 2]
    assert 0.05 < abs(z_bad - z_good) < 1.0
    assert np.max(bad.trace.arrays()["vehicle_tilt_rad"]) < 0.3


@pytest.mark.parametrize(("name", "followers"), [
    ("thesis-experiment", []),  # leader-follower: judged on its spacing, no offsets
    ("three-agents-plate", ["left", "right"]),  # a formation: each follower on its offset
])
def test_scenario_succeeds(name, followers):
    summary = summarize(run(load_scenario(name)))
    assert summary["success"], summary["criteria"]
    assert summary["criteria"]["load_position_error_m"]["value"] <= 0.10
    assert summary["criteria"]["cruise_slack_time_s"]["value"] == 0.0
    offsets = {k: c for k, c in summary["criteria"].items() if k.startswith("offset_error_m")}
    assert sorted(offsets) == [f"offset_error_m[leader-{f}]" for f in followers]
    assert sorted(summary["formation"]) == [f"leader-{f}" for f in followers]
    for crit in offsets.values():  # 0.2 mm at the end of the shipped plate's cruise
        assert crit["limit"] == 0.05 and 0.0 <= crit["value"] < 0.005, crit


def test_implicit_follower_completes_the_transport_through_the_cables():
    result = run(load_scenario("implicit-follower"))
    summary = summarize(result)
    assert summary["success"]
    a = result.trace.arrays()
    start = a["vehicle_p"][0, 1, 0]
    end = a["vehicle_p"][a["phase"] == "transport"][-1, 1, 0]
    # The follower had no leader information yet was dragged along x by the cables alone.
    assert end - start > 0.1


def test_implicit_follower_fails_a_flight_that_leaves_the_load_where_it_was():
    # The leader's waypoint at its start: the bar is lifted and set down again 1 m short.
    stay = ("mission.waypoints[0].position_enu_m=[0.0, -0.5, 1.6]",)
    summary = summarize(run(load_scenario("implicit-follower", stay)))
    assert not summary["success"]
    assert not summary["criteria"]["load_position_error_m"]["ok"]


def test_sim_says_lockstep_flies_no_autopilot_of_the_scenario(tmp_path, capsys):
    code = cli_main(["sim", "thesis-experiment-ardupilot", "--out", str(tmp_path), "--no-figures"])
    assert code == 0
    (note,) = [line for line in capsys.readouterr().err.splitlines() if "note:" in line]
    assert "lockstep emulates no autopilot" in note and "sitl.autopilot.attitude_control" in note
    assert 'vehicles[0].autopilot = "ardupilot", vehicles[1].autopilot = "ardupilot"' in note
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["inner_loop"] == "sitl.autopilot.attitude_control"
    assert summary["autopilot_settings_not_applied"] == [
        'vehicles[0].autopilot = "ardupilot"', 'vehicles[1].autopilot = "ardupilot"']
    # A PX4 scenario with a parameter file is named too; one without has nothing to say.
    px4 = load_scenario("thesis-experiment", ("vehicles[1].autopilot_params={THR_MDL_FAC=0.3}",))
    assert autopilot_settings_not_applied(px4.scenario) == ["vehicles[1].autopilot_params"]
    assert autopilot_settings_not_applied(load_scenario("thesis-experiment").scenario) == []
    battery = load_scenario("thesis-experiment", ("vehicles[0].battery_start_pct=25",))
    assert autopilot_settings_not_applied(battery.scenario) == ["vehicles[0].battery_start_pct"]
    key = tmp_path / "lab.key"
    key.write_text("ab" * 32)
    keyed = load_scenario("thesis-experiment", (f'vehicles[0].autopilot_signing_key_file="{key}"',))
    assert autopilot_settings_not_applied(keyed.scenario) == [
        "vehicles[0].autopilot_signing_key_file"]


def _tall_leader_run(leader_first: bool):
    """thesis-experiment with a leader on 0.6 m legs and a follower flying 0.6 m lower, listed
    leader first or follower first."""
    swapped = ('vehicles[0].name="follower"', "vehicles[0].start_xy_m=[0.0, 0.5]",
               'vehicles[1].name="leader"', "vehicles[1].start_xy_m=[0.0, -0.5]",
               "cables[0].anchor=0", "cables[1].anchor=1")
    leader = 0 if leader_first else 1
    loaded = load_scenario("thesis-experiment", (
        "mission.takeoff_altitude_m=2.0", "mission.hover_s=1.0",
        "mission.waypoints=[{position_enu_m=[0.0, -0.5, 2.0], hold_s=0.0}]",
        f"vehicles[{1 - leader}].reference_offset_m=[0.0, 0.0, -0.6]",
        *(() if leader_first else swapped)))
    assert loaded.scenario.vehicles[leader].name == "leader"
    specs = list(loaded.vehicle_specs)
    specs[leader] = dataclasses.replace(specs[leader], leg_height_m=0.6)
    world = build_world_spec(loaded.scenario, tuple(specs), loaded.source)
    return run(dataclasses.replace(loaded, vehicle_specs=tuple(specs), world=world))


def test_landing_is_judged_on_the_leader_wherever_it_is_listed():
    # Both vehicles rest while the landing reference is still above the short follower's
    # resting height: the order of the vehicles in the file must not change when they land.
    first, second = _tall_leader_run(leader_first=True), _tall_leader_run(leader_first=False)
    assert first.completed and second.completed
    landed = first.phase_times_s["landed"], second.phase_times_s["landed"]
    assert landed[1] == pytest.approx(landed[0], abs=0.05)


def test_a_formation_lands_under_mocap_noise():
    """Every vehicle lands on its own ramp and balances a millimetre or two above the floor
    under the noise: down all the same (the run ran to its 300 s cut-off once)."""
    result = run(load_scenario("three-agents-plate", ("sim.mocap_noise_m=0.001",)))
    assert result.completed and "landed" in result.phase_times_s
    assert result.phase_times_s["landed"] - result.phase_times_s["land"] < 15.0
    z = result.trace.arrays()["vehicle_p"][-1, :, 2]
    assert np.all(z < 0.08 + 0.005)


def test_the_plate_team_lands_in_step_and_sets_the_plate_down_level():
    """Each follower on its own landing ramp, seeded from its own height, descends with the
    leader: before (on their offsets from the leader) they lagged it by up to 0.35 m, and the
    plate touched down on the leader's corner first, tilted 17°. While it hangs each cable
    carries a third of it; its touch-down's contact can jerk one cable for a tick (up to 4.5 N
    in the trace, by how the contact falls between the control ticks, at 0.24–0.30 m/s)."""
    result = run(load_scenario("three-agents-plate"))
    assert result.completed and "landed" in result.phase_times_s
    a = result.trace.arrays()
    landing = a["phase"] == "land"
    z = a["vehicle_p"][landing, :, 2]
    assert np.max(z.max(axis=1) - z.min(axis=1)) < 0.01
    tilts = [quat.tilt_rad(q) for q, down in zip(result.trace.load_q, landing, strict=True)
             if down]
    assert max(tilts) < math.radians(1.0)
    hanging = landing & ~a["load_on_ground"]
    assert np.max(a["tension_n"][hanging]) < 1.6  # the plate's weight shared: 1.47 N a cable
    summary = summarize(result)
    assert summary["success"], summary["criteria"]
    assert math.dist(summary["load_final_enu_m"][:2], (1.0, 0.5)) < 0.005


def test_formation_followers_land_on_their_own_ramps_under_a_leader_that_stays_up():
    """The leader's reference held from its waypoint hold on (a leader taken by its pilot, or
    hovering on its autopilot): the followers come down at land_speed_m_s and land beside it
    (before, on their 3D offsets from the leader, they hovered at its height)."""
    held = "mission.faults=[{kind='leader_reference_held', start_s=11.0}]"
    result = run(load_scenario("three-agents-plate", (held,)), max_duration_s=36.0)
    assert not result.completed  # the leader never lands: no `landed`
    a = result.trace.arrays()
    t, p, v = a["t_s"], a["vehicle_p"], a["vehicle_v"]
    t_land = result.phase_times_s["land"]
    land_speed = result.scenario.scenario.mission.land_speed_m_s
    assert np.all(p[t >= t_land, 0, 2] > 1.55)  # the leader stays up, under the plate
    for i in (1, 2):
        # Past its ramp's start and the plate's touch-down, at the ramp's speed.
        late = (t > t_land) & (p[:, i, 2] < 0.8) & (p[:, i, 2] > 0.3)
        assert np.any(late)
        assert np.mean(v[late, i, 2]) == pytest.approx(-land_speed, rel=0.05)
        assert p[-1, i, 2] == pytest.approx(p[0, i, 2], abs=0.005)  # on the floor


def _fast_leader_run(*overrides: str):
    """three-agents-plate from 2.6 m (the plate hangs for most of the landing), the leader's
    landing reference at 0.6 m/s as a leader's own PX4 landing would take it, the followers'
    own ramps at land_speed_m_s (0.25 m/s)."""
    fast = "mission.faults=[{kind='leader_lands_fast', start_s=0.0, speed_m_s=0.6}]"
    high = ("mission.takeoff_altitude_m=2.6",
            "mission.waypoints=[{position_enu_m=[1.5773502691896258, 0.5, 2.6], hold_s=8.0}]")
    result = run(load_scenario("three-agents-plate", (fast, *high, *overrides)))
    assert result.completed and "landed" in result.phase_times_s
    a = result.trace.arrays()
    landing = a["phase"] == "land"
    return result, a, landing


def test_formation_followers_follow_a_leader_landing_faster_than_their_ramps():
    """The followers' references go down with the leader's mocap height where it is below their
    own ramps, at most at land_follow_max_speed_m_s, and each law damps about its reference's
    rate: the followers fly at the leader's height, the plate nearly level (at most 0.18 m
    above it as they take up its pace, 3 cm once they have; the hanging plate tilted 12°).
    Damping their own velocity, they lagged their references by damping × v / gain, 0.59 m
    at 0.6 m/s here (the plate tilted 43°), and on their own ramps they were up to 1.37 m
    above the leader (68°)."""
    result, a, landing = _fast_leader_run()
    cap = result.scenario.scenario.mission.land_follow_max_speed_m_s
    assert cap == 0.7  # the default: PX4's MPC_LAND_SPEED
    z = a["vehicle_p"][landing, :, 2]
    assert np.max(z.max(axis=1) - z.min(axis=1)) < 0.2
    steady = (a["t_s"][landing] > result.phase_times_s["land"] + 3.0) & (z[:, 0] > 0.3)
    assert np.any(steady)
    assert np.max(z[steady, 1:] - z[steady, :1]) < 0.05
    tilts = [quat.tilt_rad(q) for q, down in zip(result.trace.load_q, landing, strict=True)
             if down]
    assert max(tilts) < math.radians(15.0)
    t, ref = a["t_s"][landing], a["reference_p"][landing, :, 2]
    rate = np.diff(ref, axis=0) / np.diff(t)[:, None]
    assert np.min(rate[:, 0]) == pytest.approx(-0.6)  # the leader's, at the fault's speed
    for i in (1, 2):
        assert np.min(rate[:, i]) >= -cap - 1e-9  # the followers' never beyond the cap
        assert np.min(rate[:, i]) < -0.6  # and faster than their own ramps
        # The vehicles close the gap they opened as the leader set off: a little faster than
        # the cap for a moment (0.78 m/s; 0.57 m/s when they lagged their references).
        assert np.min(a["vehicle_v"][landing, i, 2]) > -cap - 0.1


def test_a_lower_follow_cap_holds_the_followers_references_to_it():
    """The cap binds: followers that went down at 0.7 m/s behind the 0.6 m/s leader (above) go
    at 0.4 m/s, no faster."""
    result, a, landing = _fast_leader_run("mission.land_follow_max_speed_m_s=0.4")
    assert result.scenario.scenario.mission.land_follow_max_speed_m_s == 0.4
    t, ref = a["t_s"][landing], a["reference_p"][landing, 1:, 2]
    rate = np.diff(ref, axis=0) / np.diff(t)[:, None]
    assert np.min(rate) == pytest.approx(-0.4)


def test_leader_pose_lost_for_2_s_drops_formation_terms_and_recovers():
    faults = ("mission.faults=[{kind='leader_pose_lost', start_s=2.0, duration_s=2.0}]",
              "mission.waypoints=[{position_enu_m=[1.0, -0.5, 1.6], hold_s=14.0}]")
    result = run(load_scenario("thesis-experiment", faults))
    tr = result.trace
    dropped = [d[1] for d in tr.dropped_terms]
    lost = [k for k, d in enumerate(dropped) if d]
    assert lost, "the follower must have dropped terms"
    span = (tr.t_s[lost[-1]] - tr.t_s[lost[0]])
    assert span == pytest.approx(2.0, abs=0.05)
    assert all("leader" in name for k in lost for name in dropped[k])
    assert not any(d[0] for d in tr.dropped_terms)  # the leader keeps its objective
    summary = summarize(result)
    assert summary["success"], summary["criteria"]


def test_a_1_s_gust_is_dissipated():
    gust = ("wind.gusts=[{start_s=12.0, duration_s=1.0, velocity_enu_m_s=[3.0, 0.0, 0.0]}]",
            "mission.land=false")
    result = run(load_scenario("thesis-experiment", gust))
    a = result.trace.arrays()
    t = a["t_s"]
    speeds = np.linalg.norm(a["vehicle_v"], axis=2).max(axis=1)
    during = speeds[(t > 12.0) & (t < 13.5)].max()
    after = speeds[t > t[-1] - 1.0].max()
    assert during > 0.1, "the gust must disturb the vehicles"
    assert after < 0.05


def test_all_agents_to_failsafe_while_moving_stops_every_vehicle():
    faults = ("mission.faults=[{kind='all_failsafe', start_s=1.5}]", "mission.land=false")
    result = run(load_scenario("thesis-experiment", faults))
    a = result.trace.arrays()
    t = a["t_s"]
    moving = np.linalg.norm(a["vehicle_v"], axis=2).max(axis=1)
    t_fault = result.phase_times_s["transport"] + 1.5
    assert moving[np.argmin(np.abs(t - t_fault))] > 0.1, "vehicles must be moving at the switch"
    assert np.all(np.linalg.norm(a["vehicle_v"][-1], axis=1) < 0.05)
    assert np.linalg.norm(a["load_v"][-1]) < 0.05


def _gust_displacement(*faults: str) -> tuple[float, float, float]:
    """The load's displacement by a 1 s 3 m/s gust at 20 s: at the run's end, 10 s after the
    gust, and 5 s before that (m); and the vehicles' fastest speed at the end (m/s)."""
    over = ("wind.gusts=[{start_s=20.0, duration_s=1.0, velocity_enu_m_s=[3.0, 0.0, 0.0]}]",
            "mission.land=false",
            "mission.waypoints=[{position_enu_m=[1.0, -0.5, 1.6], hold_s=20.0}]", *faults)
    a = run(load_scenario("thesis-experiment", over)).trace.arrays()
    t, load = a["t_s"], a["load_p"]
    before = load[np.argmin(np.abs(t - 19.9))]
    late = load[np.argmin(np.abs(t - (t[-1] - 5.0)))]
    return (float(np.linalg.norm(load[-1] - before)), float(np.linalg.norm(late - before)),
            float(np.linalg.norm(a["vehicle_v"][-1], axis=1).max()))


def test_with_psi_0_the_bar_is_held_only_neutrally_a_gust_moves_it_for_good():
    # With every term dropped (ψ = 0, all_failsafe from 18 s) the damping stops the team where
    # the gust left it: nothing pulls it back (docs/control-core.md, "Neutral hold"). With the
    # objective the same gust is undone.
    shifted, earlier, speed = _gust_displacement(
        "mission.faults=[{kind='all_failsafe', start_s=10.0}]")
    # still moving off as its velocity dies out: never on its way back
    assert shifted > 0.08 and shifted >= earlier and speed < 0.05, (shifted, earlier, speed)
    shifted, earlier, speed = _gust_displacement()
    assert shifted < 0.03 and shifted < earlier and speed < 0.05, (shifted, earlier, speed)


def test_sim_verb_writes_summary_log_figures_and_exit_code(tmp_path):
    before_s = time.time()
    code = cli_main(["sim", "thesis-experiment", "--out", str(tmp_path)])
    after_s = time.time()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert code == 0 and summary["success"] is True
    # every criterion says how its value was judged
    assert {name: sorted(c) for name, c in summary["criteria"].items()} == {
        name: ["limit", "ok", "op", "value"] for name in summary["criteria"]
    }
    for name in ("truth.mcap", "trajectory_3d.png", "positions.png", "spacing.png",
                 "altitudes.png", "tensions.png"):
        assert (tmp_path / name).stat().st_size > 1000
    # The truth log starts with the run (its start was once the host's boot time) and names the
    # revision that wrote it.
    truth = open_log(tmp_path / "truth.mcap")
    assert truth.start_us is not None and before_s <= truth.start_us * 1e-6 <= after_s
    assert truth.header["git_revision"] == (git_revision() or "unknown")
    # A scenario whose criteria cannot hold exits 1.
    code = cli_main(["sim", "thesis-experiment", "--out", str(tmp_path / "strict"),
                     "--no-figures", "--set", "success.load_position_tol_m=0.000001"])
    assert code == 1


def test_a_failed_sim_names_each_failed_criterion_with_its_value_and_limit(tmp_path, capsys):
    # once only the names: the numbers were in summary.json alone
    code = cli_main(["sim", "thesis-experiment", "--out", str(tmp_path), "--no-figures",
                     "--no-progress", "--set", "success.load_position_tol_m=0.000001"])
    assert code == 1
    value = json.loads((tmp_path / "summary.json").read_text())["criteria"][
        "load_position_error_m"]["value"]
    out = capsys.readouterr().out
    assert out.startswith(
        f"thesis-experiment: FAILED (load_position_error_m: {value:.3f} (limit <= 1e-06)); ")
    assert out.endswith(f" s simulated; results in {tmp_path}\n")


def test_sim_progress_counts_simulated_seconds_and_can_be_hidden(tmp_path, capsys):
    assert cli_main(["sim", "thesis-experiment", "--out", str(tmp_path), "--no-figures"]) == 0
    assert " sim s [" in capsys.readouterr().err
    assert cli_main(["sim", "thesis-experiment", "--out", str(tmp_path), "--no-figures",
                     "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def test_the_figures_draw_a_reference_only_on_the_axes_its_objective_reads():
    """The follower of Th. 5.2.1 holds its altitude reference only: its x/y reference (where it
    took off) is not drawn as if it were flown to."""
    from sitl.figures import reference_axes_read

    objective = load_scenario("thesis-experiment").scenario.controller.objective
    assert reference_axes_read(objective, ["leader", "follower"]) == [{0, 1, 2}, {2}]
