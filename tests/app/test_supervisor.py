"""Lifecycle and fail-safe rules of the companion, driven by scripted observations (pure)."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from coop_fc.app.supervisor import (
    Decision,
    EstimateComparison,
    Observation,
    Phase,
    PoseJumps,
    SupervisorParams,
    SupervisorState,
    TeamAutopilots,
    describe_pose_jump,
    step,
)
from coop_fc.bus.command_check import Geofence
from coop_fc.core import quat

P = SupervisorParams()
DT = 0.01


def healthy(now_s: float, **changes) -> Observation:
    base = Observation(
        now_s=now_s,
        heartbeat_age_s=0.2,
        armed=False,
        in_control_mode=False,
        landed_state_on_ground=True,
        fused_estimate_age_s=0.05,
        own_mocap_age_s=0.005,
        height_m=0.0,
        mocap_rates_hz=(("leader", 120.0), ("follower", 120.0)),
        neighbour_ages_s=(("leader", 0.01),),
        teammates_alive=(("leader", True),),
        teammate_phases=(("leader", "waiting_team"),),
    )
    return dataclasses.replace(base, **changes)


class Flight:
    """Feeds observations tick by tick and remembers decisions."""

    def __init__(self, params: SupervisorParams = P) -> None:
        self.state = SupervisorState()
        self.params = params
        self.t = 0.0
        self.decisions: list[Decision] = []
        self.world: dict[str, Any] = {}

    def run(self, seconds: float, **changes) -> Decision:
        end = self.t + seconds
        while self.t < end - 1e-9:
            obs = healthy(self.t, **{**self.world, **changes})
            self.state, d = step(self.state, obs, self.params)
            self.decisions.append(d)
            self.t += DT
        return self.decisions[-1]

    def commands(self):
        return [d.command for d in self.decisions if d.command is not None]

    def events(self):
        return [e for d in self.decisions for e in d.events]


def take_off(f: Flight) -> None:
    """Checks, mode, arm, common take-off (the teammate reporting waiting_team)."""
    assert f.run(0.05).phase == Phase.STREAMING
    d = f.run(1.3)
    assert d.phase == Phase.ENGAGING and f.commands() == ["engage"]
    f.world.update(in_control_mode=True)
    assert f.run(0.05).phase == Phase.ARMING
    f.world.update(armed=True)
    f.run(0.2)
    assert f.commands() == ["engage", "arm"]
    assert f.state.phase == Phase.TAKEOFF


def fly_to_active(f: Flight) -> None:
    take_off(f)
    f.world.update(
        landed_state_on_ground=False,
        height_m=1.0,
        takeoff_complete=True,
        teammate_phases=(("leader", "active"),),
    )
    assert f.run(0.05).phase == Phase.ACTIVE


def test_nominal_lifecycle_from_checks_to_disarm():
    f = Flight()
    fly_to_active(f)
    d = f.run(1.0)
    assert (d.control, d.vertical, d.health) == ("fly", "mission", "ok")
    f.world.update(land_requested=True, land_reason="operator land")
    d = f.run(0.05)
    assert (d.phase, d.vertical) == (Phase.LANDING, "ground")
    f.world.update(land_requested=False, height_m=0.02)
    d = f.run(1.2)
    assert d.phase == Phase.DISARMING and d.control == "idle"
    assert f.commands()[-1] == "disarm"
    f.world.update(armed=False)
    assert f.run(0.05).phase == Phase.LANDED
    phases = [e.split(":")[0] for e in f.events()]
    assert phases == [
        "preflight → streaming",
        "streaming → engaging",
        "engaging → arming",
        "arming → waiting_team",
        "waiting_team → takeoff",
        "takeoff → active",
        "active → landing",
        "landing → disarming",
        "disarming → landed",
    ]


def test_setpoints_stream_before_the_mode_change_is_asked():
    f = Flight()
    f.run(1.0)
    assert f.state.phase == Phase.STREAMING and f.commands() == []
    assert f.decisions[-1].control == "idle"
    f.run(0.3)
    assert f.commands() == ["engage"]


def test_missing_mocap_body_refuses_and_never_arms():
    f = Flight()
    d = f.run(
        P.preflight_timeout_s + 0.5,
        mocap_missing=("follower",),
        mocap_rates_hz=(("leader", 120.0), ("follower", 0.0)),
    )
    assert d.phase == Phase.REFUSED and d.control == "none"
    assert "mocap bodies not streamed: follower" in f.state.reason
    assert "arm" not in f.commands()


def test_mocap_rate_outside_band_is_named():
    f = Flight()
    f.run(P.preflight_timeout_s + 0.5, mocap_rates_hz=(("leader", 30.0), ("follower", 120.0)))
    assert f.state.phase == Phase.REFUSED
    assert "mocap body leader at 30 Hz, outside 80-400 Hz" in f.state.reason


def test_no_fused_estimate_refuses():
    f = Flight()
    f.run(P.preflight_timeout_s + 0.5, fused_estimate_age_s=None)
    assert "LOCAL_POSITION_NED" in f.state.reason and f.state.phase == Phase.REFUSED


def test_connect_problem_refuses_at_once():
    f = Flight()
    d = f.run(0.02, connect_problems=("duplicate system id 1: heartbeats from a and b",))
    assert d.phase == Phase.REFUSED and "duplicate system id 1" in f.state.reason


def test_engage_is_retried_and_times_out_with_the_reason():
    f = Flight()
    f.run(1.3)
    f.run(P.engage_timeout_s + 0.2, last_command="engage", last_command_accepted=False)
    assert f.state.phase == Phase.REFUSED
    assert "rejected by autopilot" in f.state.reason
    assert f.commands().count("engage") >= 4


def test_no_command_while_one_is_pending():
    f = Flight()
    f.run(3.0, command_pending=True)
    assert f.commands() == []


def armed_waiting_for_the_leader() -> Flight:
    """Armed in waiting_team, the teammate still arming."""
    f = Flight()
    f.world.update(teammate_phases=(("leader", "arming"),))
    f.run(1.3)
    f.world.update(in_control_mode=True)
    f.run(0.05)  # engaged: the arm goes out in `arming`
    f.world.update(armed=True)
    f.run(0.5)
    assert f.state.phase == Phase.WAITING_TEAM
    return f


def test_take_off_waits_for_every_teammate():
    f = armed_waiting_for_the_leader()
    f.run(P.team_timeout_s)
    assert f.state.phase == Phase.DISARMING
    assert f.state.reason == (
        "teammates not ready to take off within 8 s (supervisor.team_timeout_s): leader (in "
        "arming)"
    )
    f.world.update(armed=False)
    assert f.run(0.05).phase == Phase.REFUSED  # never took off: a refusal (exit code 3)


@pytest.mark.parametrize(
    ("teammate", "said"),
    [
        ({"teammates_alive": (("leader", False),), "teammate_phases": (("leader", "unknown"),)},
         "leader (not on the bus)"),
        ({"teammates_alive": (("leader", False),), "teammate_phases": (("leader", "streaming"),)},
         "leader (gone from the bus, last: streaming)"),
        ({"teammate_phases": (("leader", "unknown"),)}, "leader (no state yet)"),
        ({"teammate_phases": (("leader", "preflight"),)}, "leader (in preflight)"),
        ({"teammate_digests": (("leader", None),)}, "leader (no team-settings digest yet)"),
        ({"autopilots": TeamAutopilots("system 2, uid 0x5349544c00000002", (("leader", None),))},
         "leader (no autopilot identity yet; an older coop-fc sends none)"),
    ],
    ids=["connecting", "gone", "no_state", "in_preflight", "no_digest", "no_autopilot"],
)
def test_no_mode_change_nor_arm_until_every_teammate_has_passed_its_checks(teammate, said):
    # The follower once armed and sat armed 5 s while the leader's companion was connecting.
    f = Flight()
    f.world.update(teammate)
    d = f.run(P.team_ready_timeout_s - 0.1)
    assert d.phase == Phase.STREAMING and d.control == "idle"
    assert f.commands() == []  # neither the mode change nor the arm
    waiting = [e for e in f.events() if e.startswith("waiting for every teammate")]
    assert waiting == [
        "waiting for every teammate to pass its pre-flight checks before engaging (at most "
        f"30 s): {said}"
    ]
    d = f.run(0.2)
    assert d.phase == Phase.REFUSED and f.commands() == []
    assert f.state.reason == (
        f"teammates not past their pre-flight checks within 30 s "
        f"(supervisor.team_ready_timeout_s): {said}"
    )


def test_a_teammate_passing_its_checks_within_the_wait_lets_the_mode_change_go_out():
    f = Flight()
    f.world.update(teammate_phases=(("leader", "preflight"),))
    assert f.run(5.0).phase == Phase.STREAMING and f.commands() == []
    f.world.update(teammate_phases=(("leader", "streaming"),))
    d = f.run(DT)
    assert d.phase == Phase.ENGAGING and d.command == "engage"
    assert d.events == (
        "streaming → engaging: setpoints streamed 5.0 s, every teammate past its pre-flight "
        "checks",
    )


class Autopilot:
    """Takes the mode change and the arm on the tick after they are asked."""

    def __init__(self) -> None:
        self.in_control_mode = False
        self.armed = False

    def carry_out(self, command: str | None) -> None:
        if command == "engage":
            self.in_control_mode = True
        elif command == "arm":
            self.armed = True


def test_two_companions_started_apart_wait_for_each_other_and_take_off_together():
    """Each waits, streaming, for the other's checks; each has reached `streaming` when it
    waits, so neither waits for ever. The second is started 4 s after the first and its
    checks take 2 s; each sees the other's phase of the tick before."""
    names = ("leader", "follower")
    sups = {n: SupervisorState() for n in names}
    aps = {n: Autopilot() for n in names}
    started_s = {"leader": 0.0, "follower": 4.0}
    checks_pass_s = {"leader": 0.0, "follower": 6.0}
    engaged_s: dict[str, float] = {}
    t = 0.0
    while t < 15.0 and not all(s.phase == Phase.TAKEOFF for s in sups.values()):
        seen = {n: s.phase.value for n, s in sups.items()}  # published last tick
        for me, other in (names, names[::-1]):
            if t < started_s[me]:
                continue
            obs = healthy(
                t,
                fused_estimate_age_s=0.05 if t >= checks_pass_s[me] else None,
                in_control_mode=aps[me].in_control_mode,
                armed=aps[me].armed,
                teammates_alive=((other, t >= started_s[other]),),
                teammate_phases=((other, seen[other] if t >= started_s[other] else "unknown"),),
            )
            sups[me], d = step(sups[me], obs, P)
            aps[me].carry_out(d.command)
            if d.command == "engage":
                engaged_s.setdefault(me, t)
        t += DT
    assert {n: s.phase for n, s in sups.items()} == {n: Phase.TAKEOFF for n in names}
    # The first waited for the second's checks (6 s), not only its own 1.2 s of streaming.
    assert checks_pass_s["follower"] < engaged_s["leader"] < checks_pass_s["follower"] + 0.1
    assert engaged_s["follower"] >= checks_pass_s["follower"] + P.stream_before_engage_s
    assert t < checks_pass_s["follower"] + P.stream_before_engage_s + 0.5


@pytest.mark.parametrize("when", ["streaming", "waiting_team"])
def test_a_teammate_that_refused_stops_our_arming_at_once(when):
    # we once armed beside it and waited armed `team_timeout_s` (8 s) before disarming
    if when == "waiting_team":
        f = armed_waiting_for_the_leader()
    else:
        f = Flight()
        f.run(0.5)
        assert f.state.phase == Phase.STREAMING
    f.world.update(teammate_phases=(("leader", "refused"),))
    f.run(0.05)
    assert f.state.reason == "teammate leader (refused) will not fly: no take-off without it"
    assert f.state.phase == (Phase.DISARMING if when == "waiting_team" else Phase.REFUSED)
    assert f.commands().count("arm") == (1 if when == "waiting_team" else 0)


@pytest.mark.parametrize(
    ("right", "said"),
    [
        ((False, "unknown"), "right (not on the bus)"),
        ((False, "engaging"), "right (gone from the bus, last: engaging)"),
        ((True, "preflight"), "right (in preflight)"),
    ],
    ids=["never_started", "killed", "in_preflight"],
)
def test_a_teammates_refusal_names_the_others_that_keep_the_team_down_beside_it(right, said):
    """Three companions: the one that refuses first names the real cause (a teammate not
    started, killed, still in its checks); the third, which refuses on that refusal, names the
    same teammate too, not only the refusal it followed."""
    alive, phase = right
    f = Flight()
    f.world.update(
        teammates_alive=(("leader", True), ("right", alive)),
        teammate_phases=(("leader", "streaming"), ("right", phase)),
    )
    assert f.run(1.0).phase == Phase.STREAMING
    f.world.update(teammate_phases=(("leader", "refused"), ("right", phase)))
    f.run(0.05)
    assert f.state.phase == Phase.REFUSED
    assert f.state.reason == (
        "teammate leader (refused) will not fly: no take-off without it (not ready beside it: "
        f"{said})"
    )


def test_teammates_that_refused_are_named_in_the_plural():
    f = Flight()
    f.world.update(
        teammates_alive=(("leader", True), ("right", True), ("left", True)),
        teammate_phases=(("leader", "streaming"), ("right", "streaming"), ("left", "streaming")),
    )
    assert f.run(1.0).phase == Phase.STREAMING
    f.world.update(teammate_phases=(("leader", "refused"), ("right", "refused"),
                                    ("left", "preflight")))
    f.run(0.05)
    assert f.state.phase == Phase.REFUSED
    assert f.state.reason == (
        "teammates leader (refused), right (refused) will not fly: no take-off without them "
        "(not ready beside them: left (in preflight))"
    )


def test_stale_neighbour_drops_terms_and_recovers():
    f = Flight()
    fly_to_active(f)
    d = f.run(1.0, neighbour_ages_s=(("leader", 0.5),))
    assert d.stale_neighbours == {"leader"} and d.health == "degraded"
    assert d.phase == Phase.ACTIVE
    d = f.run(P.fresh_again_after_s - 0.05)  # fresh, for less than the hysteresis dwell
    assert d.stale_neighbours == {"leader"}
    d = f.run(0.1)
    assert d.stale_neighbours == frozenset() and d.health == "ok"
    assert any("neighbour leader stale" in e for e in f.events())
    assert any("neighbour leader fresh again" in e for e in f.events())


def test_short_own_mocap_dropout_damps_on_autopilot_velocity_then_recovers():
    f = Flight()
    fly_to_active(f)
    d = f.run(1.0, own_mocap_age_s=0.9)
    assert d.use_autopilot_velocity and d.phase == Phase.ACTIVE
    d = f.run(P.fresh_again_after_s - 0.05)  # fresh, for less than the hysteresis dwell
    assert d.use_autopilot_velocity
    d = f.run(0.1)
    assert not d.use_autopilot_velocity and d.phase == Phase.ACTIVE


def test_a_restarted_own_velocity_estimate_damps_on_autopilot_velocity_for_that_tick():
    f = Flight()
    fly_to_active(f)
    d = f.run(DT, own_velocity_valid=False)  # the first sample after a gap restarts the filter
    assert d.use_autopilot_velocity and not d.failsafe_law and d.health == "ok"
    assert d.phase == Phase.ACTIVE and d.vertical == "mission"
    d = f.run(DT)
    assert not d.use_autopilot_velocity and not d.failsafe_law
    d = f.run(1.0, own_mocap_age_s=0.9)
    assert d.use_autopilot_velocity and d.failsafe_law  # own mocap stale: the fail-safe law


def test_no_own_velocity_estimate_damps_on_autopilot_velocity_on_the_ground_too():
    d = Flight().run(DT, own_velocity_valid=False)
    assert d.phase == Phase.STREAMING and d.use_autopilot_velocity and not d.failsafe_law


def jittering(threshold_s: float, ticks: int) -> list[float]:
    """Ages that cross `threshold_s` every tick, a millisecond either side."""
    return [threshold_s + (0.001 if k % 2 else -0.001) for k in range(ticks)]


def _leader_age(age: float) -> dict[str, object]:
    return {"neighbour_ages_s": (("leader", age),)}


@pytest.mark.parametrize(
    ("threshold_s", "observe", "is_stale", "event"),
    [
        (P.neighbour_stale_s, _leader_age, lambda d: d.stale_neighbours == {"leader"},
         "neighbour leader"),
        (P.own_mocap_stale_s, lambda age: {"own_mocap_age_s": age},
         lambda d: d.use_autopilot_velocity, "own mocap"),
    ],
    ids=["neighbour", "own mocap"],
)
def test_an_age_jittering_around_the_threshold_drops_and_restores_once(
    threshold_s, observe, is_stale, event
):
    f = Flight()
    fly_to_active(f)
    start = len(f.decisions)
    for age in jittering(threshold_s, 100):
        f.run(DT, **observe(age))
    # Stale from the first crossing on, while the age jitters; still flying.
    assert all(is_stale(d) for d in f.decisions[start + 1:])
    assert f.state.phase == Phase.ACTIVE
    d = f.run(P.fresh_again_after_s + 0.05)
    assert not is_stale(d) and d.health == "ok"
    dropped = [e for e in f.events() if e.startswith(f"{event} stale")]
    restored = [e for e in f.events() if e.startswith(f"{event} fresh again")]
    assert (len(dropped), len(restored)) == (1, 1)


def test_long_own_mocap_dropout_lands_blind():
    f = Flight()
    fly_to_active(f)
    start = f.t
    for _ in range(500):
        d = f.run(DT, own_mocap_age_s=f.t - start + 0.01)
    assert d.phase == Phase.LANDING and d.vertical == "blind_descent" and d.health == "failsafe"
    assert "own mocap stale" in f.state.reason
    f.world.update(own_mocap_age_s=None, landed_state_on_ground=True)
    d = f.run(1.2)
    assert d.phase == Phase.DISARMING


def test_lost_teammate_makes_everyone_descend_in_step():
    f = Flight()
    fly_to_active(f)
    d = f.run(0.05, teammates_alive=(("leader", False),))
    assert d.phase == Phase.LANDING and d.vertical == "ground"
    assert "teammate leader gone" in f.state.reason
    # The loss is latched: a token that reappears does not restart the mission.
    d = f.run(0.5)
    assert d.phase == Phase.LANDING


def test_a_landing_teammate_takes_the_team_down():
    f = Flight()
    fly_to_active(f)
    d = f.run(0.05, teammate_phases=(("leader", "landing"),))
    assert d.phase == Phase.LANDING and "teammate leader landing" in f.state.reason


@pytest.mark.parametrize(("phases", "said"), [
    ((("leader", "landing"), ("right", "landing")),
     "teammates leader, right landing: descending in step with the team"),
    ((("leader", "landed"), ("right", "refused")),
     "teammates leader in landed, right in refused, not flying: descending in step with the team"),
])
def test_several_teammates_down_are_named_in_the_plural(phases, said):
    f = Flight()
    f.world.update(teammates_alive=(("leader", True), ("right", True)),
                   teammate_phases=(("leader", "waiting_team"), ("right", "waiting_team")))
    fly_to_active(f)
    assert f.run(0.05, teammate_phases=phases).phase == Phase.LANDING
    assert f.state.reason == said


def test_several_teammates_lost_are_named_in_the_plural():
    f = Flight()
    f.world.update(teammates_alive=(("leader", True), ("right", True)),
                   teammate_phases=(("leader", "waiting_team"), ("right", "waiting_team")))
    fly_to_active(f)
    f.world.update(teammate_phases=(("leader", "active"), ("right", "active")))
    f.run(0.05, teammates_alive=(("leader", False), ("right", False)))
    assert f.state.reason == "teammates leader gone, right gone: descending in step with the team"


def test_heartbeat_loss_stops_commanding():
    f = Flight()
    fly_to_active(f)
    d = f.run(0.05, heartbeat_age_s=P.heartbeat_timeout_s + 0.1)
    assert d.phase == Phase.LINK_LOST and d.control == "none"
    d = f.run(1.0)
    assert d.phase == Phase.LINK_LOST


def test_stop_before_take_off_hands_back_or_disarms():
    f = Flight()
    d = f.run(0.5, land_requested=True, land_reason="SIGTERM")
    assert d.phase == Phase.LANDED and "handed back" in f.state.reason
    g = Flight()
    g.run(1.3)
    g.world.update(in_control_mode=True, teammate_phases=(("leader", "arming"),))
    g.run(0.05)
    g.world.update(armed=True)
    g.run(0.5)
    d = g.run(0.05, land_requested=True, land_reason="SIGINT")
    assert d.phase == Phase.DISARMING and g.commands()[-1] == "disarm"


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("mocap_rate_band_hz", (100.0, 50.0)),
        ("own_mocap_land_after_s", 0.05),
        ("fresh_again_after_s", 6.0),
        ("geofence_margin_m", -0.1),
        ("geofence_margin_m", float("nan")),
        ("max_ground_tilt_rad", 0.0),
        ("max_ground_tilt_rad", 1.5708),
        ("max_ground_tilt_rad", float("nan")),
        ("max_ground_height_m", 0.0),
        ("max_ground_height_m", float("inf")),
    ],
)
def test_params_validation(field, bad):
    with pytest.raises(ValueError):
        dataclasses.replace(P, **{field: bad}).validate()


def test_second_autopilot_with_our_system_id_blocks_take_off_and_lands_in_flight():
    dup = "duplicate system id 1: autopilot heartbeats from a and b"
    f = Flight()
    f.run(1.3)
    f.run(0.05, link_problem=dup)
    assert f.state.phase == Phase.REFUSED and dup in f.state.reason
    g = Flight()
    fly_to_active(g)
    d = g.run(0.05, link_problem=dup)
    assert d.phase == Phase.LANDING and dup in g.state.reason


ECHO_DIFFERS = (
    "the autopilot's ATTITUDE_TARGET differs from every recent setpoint sent, echo after echo: "
    "another program may be sending it setpoints, or it flies something else (check what else "
    "talks to it, and its mode); flying on, health degraded"
)
ECHO_BACK = (
    "the autopilot's ATTITUDE_TARGET has not differed from the setpoints sent for 2 s: the echo "
    "warning is over"
)


def test_an_echo_that_goes_on_differing_degrades_health_until_none_has_come_for_the_hold():
    """A second program sent SET_ATTITUDE_TARGET for 1.5 s: health degraded from the first
    mismatch until the hold has passed after the last, one line each way, flying on."""
    f = Flight()
    fly_to_active(f)
    start = f.t
    while f.t < start + 1.5 - 1e-9:  # a mismatching echo every 0.1 s (10 Hz)
        d = f.run(DT, echo_mismatch_age_s=(f.t - start) % 0.1)
        assert d.health == "degraded" and d.phase == Phase.ACTIVE  # flying on
    last_s = f.t - DT
    while f.t < last_s + P.echo_mismatch_hold_s - 1e-9:
        d = f.run(DT, echo_mismatch_age_s=f.t - last_s)
        assert d.health == "degraded"
    f.run(DT, echo_mismatch_age_s=f.t - last_s)
    d = f.run(DT, echo_mismatch_age_s=f.t - last_s)
    assert d.health == "ok" and d.phase == Phase.ACTIVE
    echo_lines = [e for e in f.events() if "ATTITUDE_TARGET" in e]
    assert echo_lines == [ECHO_DIFFERS, ECHO_BACK]


def test_mocap_rate_outside_band_in_flight_warns_and_recovers_without_landing():
    f = Flight()
    fly_to_active(f)
    d = f.run(1.0, mocap_rates_hz=(("leader", 120.0), ("follower", 45.0)))
    assert d.phase == Phase.ACTIVE and d.health == "degraded"
    assert f.state.off_rate_bodies == {"follower"}
    assert (
        "mocap body follower at 45 Hz in flight, outside 80-400 Hz: flying on (the staleness "
        "fail-safes act if it stops)" in f.events()
    )
    d = f.run(0.1)
    assert d.phase == Phase.ACTIVE and d.health == "ok"
    assert "mocap body follower back inside the rate band (120 Hz)" in f.events()
    assert len([e for e in f.events() if "rate band" in e or "in flight, outside" in e]) == 2


@pytest.mark.parametrize(
    "teammate", ["arming", "disarming", "refused", "landed", "link_lost", "handed_back"]
)
def test_a_teammate_not_flying_takes_the_team_down(teammate):
    f = Flight()
    fly_to_active(f)
    d = f.run(0.05, teammate_phases=(("leader", teammate),))
    assert d.phase == Phase.LANDING and d.health == "failsafe"
    assert f.state.reason == (
        f"teammate leader in {teammate}, not flying: descending in step with the team"
    )


def test_a_take_off_that_times_out_says_where_it_stalled_and_what_it_commanded():
    """A wrong thrust calibration (max_thrust_n 34 N for a 29.44 N vehicle) stalled the leader at
    1.11 m of 1.6 m; it said only "take-off timed out", and exited 0 once landed."""
    f = Flight()
    f.world.update(teammate_phases=(("leader", "takeoff"),))
    take_off(f)
    f.world.update(landed_state_on_ground=False, height_m=1.03, altitude_m=1.11,
                   takeoff_altitude_m=1.6, thrust=0.7123, hover_thrust=0.5496)
    d = f.run(P.takeoff_timeout_s + 0.1)
    assert d.phase == Phase.LANDING and d.vertical == "ground"
    assert f.state.reason == (
        "take-off timed out after 20 s at 1.11 m of 1.60 m, commanding 0.71 of full thrust "
        "against the model's hover 0.55: check vehicle.thrust_model and the load share "
        "(vehicle.mass_kg, vehicle.load_share_kg)"
    )
    assert f"takeoff → landing: {f.state.reason}" in f.events()
    f.world.update(height_m=0.02, altitude_m=0.1, landed_state_on_ground=True)
    assert f.run(1.2).phase == Phase.DISARMING
    f.world.update(armed=False)
    # Landed safely, but not a flight flown: refused (exit 3), not landed (exit 0).
    assert f.run(0.05).phase == Phase.REFUSED


def test_a_take_off_timeout_without_figures_says_what_it_knows():
    f = Flight()
    f.world.update(teammate_phases=(("leader", "takeoff"),))
    take_off(f)
    f.world.update(landed_state_on_ground=False, height_m=None)
    f.run(P.takeoff_timeout_s + 0.1)
    assert f.state.reason == (
        "take-off timed out after 20 s: check vehicle.thrust_model and the load share "
        "(vehicle.mass_kg, vehicle.load_share_kg)"
    )


def test_a_teammate_still_waiting_gets_the_take_off_sync_then_the_team_lands():
    f = Flight()
    take_off(f)  # the teammate still reports waiting_team
    started_s = f.state.since_s
    assert started_s is not None
    assert f.run(started_s + P.takeoff_sync_s - 0.05 - f.t).phase == Phase.TAKEOFF
    d = f.run(0.1)
    assert d.phase == Phase.LANDING
    assert "teammate leader in waiting_team, not flying" in f.state.reason


def test_a_landing_that_times_out_in_the_air_hands_back_instead_of_idling():
    f = Flight()
    fly_to_active(f)
    f.run(0.05, land_requested=True, land_reason="operator land")
    f.world.update(height_m=0.6)
    d = f.run(P.land_timeout_s + 0.1)
    assert d.phase == Phase.HANDED_BACK and d.control == "none"
    assert "landing timed out after 30 s in the air (height 0.60 m)" in f.state.reason
    assert not any(x.control == "idle" for x in f.decisions if x.phase != Phase.STREAMING
                   and x.phase not in (Phase.ENGAGING, Phase.ARMING, Phase.WAITING_TEAM))
    # The autopilot's own land mode takes it down (GUIDED_NOGPS would hold it in the air).
    assert f.commands() == ["engage", "arm", "land"]


def lose_own_mocap(f: Flight, seconds: float, estimate_lost_after_s: float) -> None:
    """Own mocap stops; the autopilot's LOCAL_POSITION_NED stops this long after it (as
    ArduCopter's does once ExternalNav is gone)."""
    start = f.t
    while f.t < start + seconds - 1e-9:
        lost = f.t - start
        estimate_age = max(0.03, lost - estimate_lost_after_s)
        f.run(DT, own_mocap_age_s=lost + 0.01, fused_estimate_age_s=estimate_age)


def test_own_mocap_lost_with_the_autopilots_velocity_stale_too_hands_back_to_its_land_mode():
    f = Flight()
    fly_to_active(f)
    start = f.t
    lose_own_mocap(f, 1.6, estimate_lost_after_s=0.6)
    handed = next(k for k, d in enumerate(f.decisions) if d.phase == Phase.HANDED_BACK)
    # Damping on the autopilot's velocity while it is fresh enough, then its land mode.
    assert all(d.phase == Phase.ACTIVE for d in f.decisions[handed - 50:handed])
    assert f.decisions[handed - 1].use_autopilot_velocity
    assert f.decisions[handed].command == "land" and f.decisions[handed].control == "none"
    lost_s = 0.6 + P.autopilot_velocity_stale_s + P.autopilot_velocity_confirm_s
    assert start + lost_s <= DT * handed <= start + lost_s + 2 * DT
    assert f.state.reason == (
        "own mocap stale and the autopilot's velocity estimate (LOCAL_POSITION_NED) 0.8 s old: "
        "nothing to damp on, stopped sending setpoints, the autopilot's land mode commanded"
    )
    # Retried at the command period while the autopilot stays in the control mode.
    f.run(1.05, own_mocap_age_s=None, fused_estimate_age_s=None)
    assert f.commands() == ["engage", "arm", "land", "land"]
    assert all(d.control == "none" for d in f.decisions[handed:])
    f.run(2.0, own_mocap_age_s=None, fused_estimate_age_s=None, in_control_mode=False)
    assert f.commands() == ["engage", "arm", "land", "land"]  # in its land mode: no more
    assert f.events()[-1] == (
        "the autopilot left the companion control mode: it has the vehicle"
    )


def test_one_late_tick_of_both_estimates_is_no_hand_back():
    """A loop that stalled half a second sees both ages old on one tick, then fresh data."""
    f = Flight()
    fly_to_active(f)
    f.run(DT, own_mocap_age_s=0.6, fused_estimate_age_s=0.6)
    d = f.run(1.0)
    assert d.phase == Phase.ACTIVE and f.commands() == ["engage", "arm"]


def test_a_vehicle_on_the_ground_or_disarmed_is_not_handed_to_its_land_mode():
    """Touched down (and disarmed) with the markers hidden and the estimate gone: the landing
    ends as usual, no land command to a vehicle on the floor."""
    f = Flight()
    fly_to_active(f)
    lose_own_mocap(f, 1.0, estimate_lost_after_s=10.0)  # blind: own mocap stale
    d = f.run(0.05, land_requested=True, land_reason="operator land",
              own_mocap_age_s=1.1, fused_estimate_age_s=0.03)
    assert d.phase == Phase.LANDING
    f.run(1.5, own_mocap_age_s=None, fused_estimate_age_s=None, landed_state_on_ground=True,
          height_m=0.02, armed=False)
    assert f.state.phase == Phase.LANDED
    assert "land" not in f.commands()


def both_lost(f: Flight, seconds: float, **changes) -> None:
    """Own mocap and the autopilot's estimate stopped together, 0.2 s before this call."""
    start = f.t
    while f.t < start + seconds - 1e-9:
        age = f.t - start + 0.2
        f.run(DT, own_mocap_age_s=age, fused_estimate_age_s=age, **changes)


def test_no_hand_back_while_the_autopilot_reports_the_vehicle_on_the_ground():
    f = Flight()
    fly_to_active(f)
    both_lost(f, 1.5, landed_state_on_ground=True)
    assert f.state.phase == Phase.ACTIVE and "land" not in f.commands()
    both_lost(f, 1.0)  # in the air again: the hand-back follows
    assert f.state.phase == Phase.HANDED_BACK


def test_no_hand_back_of_a_disarmed_vehicle_while_landing():
    f = Flight()
    fly_to_active(f)
    f.run(0.05, land_requested=True, land_reason="operator land")
    both_lost(f, 1.5, armed=False)  # a disarm while landing is the expected end
    assert f.state.phase == Phase.LANDING and "land" not in f.commands()


def test_a_height_from_the_stopped_estimate_does_not_hold_off_the_hand_back():
    """Mocap lost while lifting off: the estimate's last height reads below landed_height_m,
    but only the autopilot's ON_GROUND tells the ground here."""
    f = Flight()
    take_off(f)
    f.world.update(landed_state_on_ground=False, height_m=0.05)
    both_lost(f, 1.0)
    assert f.state.phase == Phase.HANDED_BACK and f.commands()[-1] == "land"


def test_mocap_back_within_the_dwell_is_no_hand_back():
    """Own mocap fresh again is still 'stale' for the hysteresis dwell; an autopilot estimate
    slow to resume then is no reason to hand the vehicle back."""
    f = Flight()
    fly_to_active(f)
    f.run(0.2, own_mocap_age_s=0.5)
    f.run(P.fresh_again_after_s - 0.05, fused_estimate_age_s=None)
    assert f.state.own_mocap_stale and f.state.phase == Phase.ACTIVE


def test_a_land_timeout_with_the_vehicle_disarmed_sends_no_land():
    f = Flight()
    fly_to_active(f)
    f.run(0.05, land_requested=True, land_reason="operator land")
    f.world.update(height_m=0.6)
    f.run(P.land_timeout_s - 0.05)
    f.run(0.2, armed=False)  # disarmed in the air (a kill switch) as the landing times out
    assert f.state.phase == Phase.HANDED_BACK and "land" not in f.commands()


@pytest.mark.parametrize(("seen", "reason"), [
    # A LOCAL_POSITION_NED at 1 Hz (a NORMAL-mode link) is there, but too slow for the
    # own-mocap fail-safe to damp on.
    ({"fused_estimate_age_s": 0.7},
     "the autopilot's fused estimate (LOCAL_POSITION_NED) is 0.70 s old, more than "
     "autopilot_velocity_stale_s 0.5 s: it must stream faster"),
    # A pose 150 ms late reads fresh at its arrival; the server says how late.
    ({"own_mocap_latency_s": 0.150},
     "mocap latency 150 ms (the server's own figure, mid-exposure → sent), more than "
     "supervisor.max_mocap_latency_s 50 ms: every pose would be flown that late"),
], ids=["slow_estimate", "mocap_latency"])
def test_a_pre_flight_check_that_keeps_failing_refuses_the_take_off_naming_it(seen, reason):
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.1, **seen)
    assert d.phase == Phase.REFUSED
    assert reason in f.state.reason


def test_a_land_command_the_autopilot_rejects_is_said_once_and_retried():
    f = Flight()
    fly_to_active(f)
    lose_own_mocap(f, 1.0, estimate_lost_after_s=0.0)
    assert f.state.phase == Phase.HANDED_BACK and f.commands() == ["engage", "arm", "land"]
    f.run(3.0, own_mocap_age_s=None, last_command="land", last_command_accepted=False)
    assert f.commands() == ["engage", "arm", "land", "land", "land", "land"]
    said = "the autopilot did not take the land command (rejected or no answer)"
    assert f.events().count(said) == 1
    f.run(0.1, own_mocap_age_s=None, armed=False)
    assert f.events()[-1] == "the autopilot disarmed: the hand-back ends"


def test_the_autopilots_telemetry_stopping_in_flight_lands_the_team_though_own_mocap_is_fresh():
    # A link down for 1–3 s: PX4 had the vehicle in its offboard-loss landing after
    # COM_OF_LOSS_T (1 s) while the heartbeat's 3 s timeout had not run out, and nobody knew.
    # Its LOCAL_POSITION_NED (tens of Hz) stops first.
    f = Flight()
    fly_to_active(f)
    start = f.t
    while f.t < start + 1.5 and f.state.phase == Phase.ACTIVE:
        f.run(DT, fused_estimate_age_s=f.t - start + DT)
    assert f.state.phase == Phase.LANDING
    assert P.fused_estimate_timeout_s < f.t - start <= P.fused_estimate_timeout_s + 2 * DT
    assert f.state.reason == (
        "no LOCAL_POSITION_NED from the autopilot for 1.0 s: the link may be down and its "
        "offboard-loss fail-safe have the vehicle; landing with the team")
    assert not f.decisions[-1].use_autopilot_velocity  # damping on own mocap, which is fresh


def test_a_landing_that_times_out_on_the_ground_disarms():
    f = Flight()
    fly_to_active(f)
    f.run(0.05, land_requested=True)
    landing_s = f.state.since_s
    assert landing_s is not None
    # The autopilot's ON_GROUND flickers, so touch-down is never confirmed for 1 s.
    while f.t < landing_s + P.land_timeout_s - 0.6:
        f.run(0.3, landed_state_on_ground=True, height_m=0.5)
        f.run(0.2, landed_state_on_ground=False, height_m=0.5)
    f.run(0.8, landed_state_on_ground=True, height_m=0.5)
    assert f.state.phase == Phase.DISARMING
    assert "landing timed out on the ground" in f.state.reason


def test_a_stop_while_the_arm_is_in_flight_disarms_once_it_lands():
    f = Flight()
    f.run(1.3)
    f.world.update(in_control_mode=True)
    f.run(0.05)
    assert f.state.phase == Phase.ARMING and f.commands()[-1] == "arm"
    f.world.update(command_pending=True, last_command="arm")
    d = f.run(0.05, land_requested=True, land_reason="stop signal")
    assert d.phase == Phase.DISARMING and d.control == "idle"
    d = f.run(0.5, land_requested=True)
    assert d.phase == Phase.DISARMING and f.commands()[-1] == "arm"  # waits for the ACK
    # Accepted; the heartbeat still says disarmed: wait for it, not "disarmed".
    f.world.update(command_pending=False, last_command_accepted=True)
    assert f.run(0.3, land_requested=True).phase == Phase.DISARMING
    f.world.update(armed=True)
    f.run(0.05, land_requested=True)
    assert f.commands()[-1] == "disarm"
    f.world.update(armed=False, last_command="disarm")
    assert f.run(0.05, land_requested=True).phase == Phase.LANDED


def test_a_rejected_arm_does_not_hold_up_the_stop():
    f = Flight()
    f.run(1.3)
    f.world.update(in_control_mode=True, last_command="arm", last_command_accepted=False)
    d = f.run(0.05, land_requested=True, land_reason="stop signal")
    assert d.phase == Phase.LANDED and "handed back before take-off" in f.state.reason


def test_a_check_failing_after_arming_disarms_then_refuses():
    f = armed_waiting_for_the_leader()
    d = f.run(P.check_grace_s + 0.05, fused_estimate_age_s=None)
    assert d.phase == Phase.DISARMING and "LOCAL_POSITION_NED" in f.state.reason
    assert f.commands()[-1] == "disarm"
    f.world.update(armed=False)
    assert f.run(0.05, fused_estimate_age_s=None).phase == Phase.REFUSED


def test_the_rate_watch_ends_silently_on_the_ground():
    f = Flight()
    fly_to_active(f)
    slow = (("leader", 120.0), ("follower", 45.0))
    f.run(0.5, mocap_rates_hz=slow)
    f.run(0.05, mocap_rates_hz=slow, land_requested=True)
    f.world.update(height_m=0.02)
    f.run(1.2, mocap_rates_hz=slow)
    assert f.state.phase == Phase.DISARMING and f.state.off_rate_bodies == frozenset()
    assert not any("back inside the rate band" in e for e in f.events())


OURS, THEIRS = "0123456789ab", "ba9876543210"


def test_a_teammate_with_other_team_settings_is_refused_naming_it():
    f = Flight()
    f.world.update(settings_digest=OURS, teammate_digests=(("leader", THEIRS),))
    assert f.run(0.05).phase == Phase.REFUSED
    assert f.state.reason.startswith("team settings differ from teammate leader (")
    assert f"settings digest leader {THEIRS}, ours {OURS}" in f.state.reason
    assert f.commands() == []


def test_a_settings_digest_that_differs_once_armed_disarms_and_refuses():
    f = armed_waiting_for_the_leader()
    f.world.update(settings_digest=OURS, teammate_digests=(("leader", THEIRS),))
    assert f.run(0.05).phase == Phase.DISARMING and "team settings differ" in f.state.reason
    f.world.update(armed=False)
    assert f.run(0.05).phase == Phase.REFUSED


def test_teammates_with_the_same_team_settings_take_off():
    f = Flight()
    f.world.update(settings_digest=OURS, teammate_digests=(("leader", OURS),))
    take_off(f)


def test_a_teammate_without_a_settings_digest_is_not_ready_not_different():
    f = armed_waiting_for_the_leader()
    f.world.update(teammate_phases=(("leader", "waiting_team"),), settings_digest=OURS,
                   teammate_digests=(("leader", None),))
    assert f.run(P.team_timeout_s - 1.0).phase == Phase.WAITING_TEAM
    f.run(1.0)
    assert f.state.phase == Phase.DISARMING
    assert f.state.reason == ("teammates not ready to take off within 8 s "
                              "(supervisor.team_timeout_s): leader (no team-settings digest yet)")


def test_a_settings_digest_that_differs_in_flight_changes_nothing():
    f = Flight()
    f.world.update(settings_digest=OURS, teammate_digests=(("leader", OURS),))
    fly_to_active(f)
    d = f.run(1.0, teammate_digests=(("leader", THEIRS),))
    assert d.phase == Phase.ACTIVE and d.events == () and d.health == "ok"


OUR_AP, THEIR_AP = "system 1, uid 0x5349544c00000001", "system 2, uid 0x5349544c00000002"


def test_a_teammate_flying_our_autopilot_is_refused_naming_it_the_autopilot_and_the_fix():
    # Two companions whose configurations reach one autopilot each passed their own checks.
    f = Flight()
    f.world.update(autopilots=TeamAutopilots(OUR_AP, (("leader", OUR_AP),)))
    assert f.run(0.05).phase == Phase.REFUSED
    assert f.state.reason == (
        "same autopilot as teammate leader (system 1, uid 0x5349544c00000001): its companion "
        "and this one would both stream setpoints to one vehicle, and another vehicle under the "
        "load would get none; check link.url and vehicle.sysid in each companion's "
        "configuration (each must reach its own vehicle's autopilot)"
    )
    assert f.commands() == [] and {d.control for d in f.decisions} == {"none"}


def test_every_teammate_on_our_autopilot_is_named():
    f = Flight()
    f.world.update(
        teammates_alive=(("leader", True), ("left", True), ("right", True)),
        teammate_phases=(("leader", "streaming"), ("left", "streaming"), ("right", "streaming")),
        autopilots=TeamAutopilots(OUR_AP, (("right", OUR_AP), ("leader", OUR_AP),
                                           ("left", "system 3, uid 0x5349544c00000003"))),
    )
    assert f.run(0.05).phase == Phase.REFUSED
    assert f.state.reason.startswith(
        f"same autopilot as teammates leader, right ({OUR_AP}): their companions and this one "
    )


def test_a_teammate_found_on_our_autopilot_once_armed_disarms_and_refuses():
    f = armed_waiting_for_the_leader()
    f.world.update(autopilots=TeamAutopilots(OUR_AP, (("leader", OUR_AP),)))
    assert f.run(0.05).phase == Phase.DISARMING
    assert f.state.reason.startswith("same autopilot as teammate leader")
    f.world.update(armed=False)
    assert f.run(0.05).phase == Phase.REFUSED


def test_teammates_on_their_own_autopilots_take_off():
    f = Flight()
    f.world.update(autopilots=TeamAutopilots(OUR_AP, (("leader", THEIR_AP),)))
    take_off(f)


def test_a_companion_not_connected_compares_no_autopilot():
    # Its own refusal (the link's) is what stops it; no teammate is taken for ours.
    f = Flight()
    f.world.update(autopilots=TeamAutopilots("", (("leader", THEIR_AP),)))
    take_off(f)


def test_an_autopilot_identity_in_flight_changes_nothing():
    # Compared before take-off only: the companion does not even build it in flight.
    f = Flight()
    f.world.update(autopilots=TeamAutopilots(OUR_AP, (("leader", THEIR_AP),)))
    fly_to_active(f)
    d = f.run(1.0, autopilots=TeamAutopilots(OUR_AP, (("leader", OUR_AP),)))
    assert d.phase == Phase.ACTIVE and d.events == () and d.health == "ok"


def test_an_autopilot_armed_before_the_companion_engaged_is_refused_untouched():
    f = Flight()
    d = f.run(0.05, armed=True, in_control_mode=True, landed_state_on_ground=False)
    assert d.phase == Phase.REFUSED and d.control == "none"
    assert f.state.reason.startswith("the autopilot is armed before the companion engaged: ")
    assert f.state.reason.endswith("refusing to take control")
    # Never streamed, never commanded: someone else's vehicle is not disarmed either.
    assert f.commands() == [] and {x.control for x in f.decisions} == {"none"}


@pytest.mark.parametrize("phase", [Phase.STREAMING, Phase.ENGAGING])
def test_an_autopilot_armed_while_the_companion_streams_or_engages_is_refused_untouched(phase):
    """The companion arms in `arming` only: an arm before that is someone else's."""
    f = Flight()
    assert f.run(0.05).phase == Phase.STREAMING
    if phase == Phase.ENGAGING:
        assert f.run(1.3).phase == Phase.ENGAGING
    commands = f.commands()
    d = f.run(DT, armed=True)
    assert d.phase == Phase.REFUSED and d.control == "none" and d.command is None
    assert f.state.reason.startswith("the autopilot is armed before the companion armed it: ")
    assert f.commands() == commands  # no disarm, no arm: left as it is


@pytest.mark.parametrize("phase", [Phase.PREFLIGHT, Phase.STREAMING, Phase.ENGAGING])
@pytest.mark.parametrize("also", [
    {"land_requested": True, "land_reason": "stop signal"},
    {"teammate_digests": (("leader", "ffffffffffff"),)},
], ids=["stop_signal", "settings_differ"])
def test_an_autopilot_armed_by_another_is_refused_untouched_whatever_else_is_due(phase, also):
    """A stop signal or a settings mismatch, due the same tick, would disarm it (they go
    through disarming when armed): the armed check comes first."""
    f = Flight()
    if phase != Phase.PREFLIGHT:
        assert f.run(0.05).phase == Phase.STREAMING
    if phase == Phase.ENGAGING:
        assert f.run(1.3).phase == Phase.ENGAGING
    commands = f.commands()
    d = f.run(DT, armed=True, **also)
    assert d.phase == Phase.REFUSED and d.control == "none" and d.command is None
    assert "armed before the companion" in f.state.reason
    assert f.commands() == commands


def test_an_autopilot_that_leaves_the_control_mode_while_the_team_waits_is_refused():
    """Armed and waiting for the team, the mode is left (a pilot, a fail-safe): no take-off in
    it, refused as in `arming`, through disarming."""
    f = Flight()
    f.world.update(teammate_phases=(("leader", "arming"),))  # the team is not ready yet
    assert f.run(0.05).phase == Phase.STREAMING
    f.run(1.3)
    f.world.update(in_control_mode=True)
    f.run(0.05)
    f.world.update(armed=True)
    assert f.run(0.2).phase == Phase.WAITING_TEAM
    d = f.run(DT, in_control_mode=False)
    assert d.phase == Phase.DISARMING
    assert d.events == ("waiting_team → disarming: autopilot left the control mode",)


@pytest.mark.parametrize("fly", [take_off, fly_to_active], ids=["takeoff", "active"])
def test_an_autopilot_that_disarms_on_its_own_in_flight_ends_the_flight_at_once(fly):
    f = Flight()
    fly(f)
    flying = f.state.phase
    commands = f.commands()
    d = f.run(DT, armed=False)  # e.g. PX4's "Disarmed by landing" during the take-off
    assert d.phase == Phase.HANDED_BACK and d.control == "none" and d.command is None
    assert f.state.reason.startswith(f"the autopilot disarmed on its own in {flying} (")
    assert d.events == (f"{flying} → handed_back: {f.state.reason}",)
    f.run(2.0, armed=False)
    assert f.commands() == commands  # never re-armed


@pytest.mark.parametrize("fly", [take_off, fly_to_active], ids=["takeoff", "active"])
def test_an_autopilot_that_leaves_the_control_mode_in_flight_is_handed_back_at_once(fly):
    f = Flight()
    fly(f)
    flying = f.state.phase
    d = f.run(DT, in_control_mode=False)  # a pilot switched mode, or its own fail-safe did
    assert d.phase == Phase.HANDED_BACK and d.control == "none"
    assert f.state.reason.startswith(
        f"the autopilot left the companion control mode in {flying}, armed: ")


def test_an_autopilot_that_leaves_the_control_mode_while_landing_is_handed_back():
    f = Flight()
    fly_to_active(f)
    f.run(0.05, land_requested=True)
    d = f.run(DT, land_requested=True, in_control_mode=False)
    assert d.phase == Phase.HANDED_BACK
    assert "left the companion control mode in landing" in f.state.reason


def test_an_autopilot_that_disarms_after_touch_down_ends_the_landing_as_expected():
    f = Flight()
    fly_to_active(f)
    f.run(0.05, land_requested=True)
    f.world.update(land_requested=False, height_m=0.02, landed_state_on_ground=True)
    d = f.run(0.3, armed=False)  # its land detector disarmed first, mode kept or not
    assert d.phase == Phase.LANDING and d.health == "ok"
    f.run(1.0, armed=False, in_control_mode=False)
    assert f.state.phase == Phase.LANDED and f.state.reason == "disarmed"
    assert "disarm" not in f.commands()


FENCE = Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 2.5))


def test_leaving_the_geofence_by_more_than_the_margin_in_flight_lands():
    f = Flight()
    f.world.update(geofence=FENCE, own_position_enu_m=(0.0, 0.0, 0.0))
    fly_to_active(f)
    d = f.run(0.5, own_position_enu_m=(3.0 + P.geofence_margin_m - 0.01, -1.0, 1.0))
    assert d.phase == Phase.ACTIVE and d.health == "ok"  # within the margin: flying on
    d = f.run(DT, own_position_enu_m=(3.6, -1.0, 1.0))
    assert d.phase == Phase.LANDING and d.health == "failsafe"
    assert f.state.failsafe == (
        "own position (3.60, -1.00, 1.00) m outside the geofence (-3.00, -3.00, 0.00).."
        "(3.00, 3.00, 2.50) m by more than 0.5 m: landing"
    )
    assert d.events == (f"active → landing: {f.state.failsafe}",)


def test_a_vehicle_standing_outside_the_geofence_does_not_take_off():
    """On the ground too: it would take off and land at once (through disarming once armed)."""
    f = armed_waiting_for_the_leader()
    d = f.run(P.check_grace_s + 0.05, geofence=FENCE, own_position_enu_m=(0.0, 3.6, 0.08))
    assert d.phase == Phase.DISARMING  # past the +y side
    assert f.state.reason == (
        "check failed before take-off (for 0.5 s): own position (0.00, 3.60, 0.08) m outside the "
        "geofence (-3.00, -3.00, 0.00)..(3.00, 3.00, 2.50) m by more than 0.5 m: no take-off from "
        "there")


def test_the_geofence_floor_bounds_targets_not_the_vehicle_taking_off_or_landing():
    """A fence whose floor is 1 m up (targets at least that high): the vehicle climbs from the
    ground and lands through it."""
    high_floor = Geofence((-3.0, -3.0, 1.0), (3.0, 3.0, 2.5))
    f = Flight()
    f.world.update(geofence=high_floor, own_position_enu_m=(0.0, 0.0, 0.08))
    fly_to_active(f)
    assert f.run(0.5).phase == Phase.ACTIVE
    assert f.run(DT, own_position_enu_m=(0.0, 0.0, 3.1)).phase == Phase.LANDING  # above: out


def test_no_own_position_is_not_outside_the_geofence():
    f = Flight()
    f.world.update(geofence=FENCE, own_position_enu_m=None)
    fly_to_active(f)
    assert f.run(0.5).phase == Phase.ACTIVE


UP_AXIS_HINT = "check mocap.up_axis against Motive's Up Axis setting"


def test_an_own_body_tilted_on_the_ground_refuses_naming_the_up_axis():
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.5, own_tilt_rad=1.5708)  # heading 90°, axes swapped
    assert d.phase == Phase.REFUSED and "arm" not in f.commands()
    assert (
        "own body tilted 90° (1.57 rad) on the ground, more than max_ground_tilt_rad 0.35 rad: "
        + UP_AXIS_HINT
    ) in f.state.reason


def test_an_own_body_off_the_floor_before_take_off_refuses_naming_the_up_axis():
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.5, own_position_enu_m=(0.0, -0.08, -0.5))
    assert d.phase == Phase.REFUSED
    assert (
        "own body at height -0.50 m on the ground, more than max_ground_height_m 0.3 m from "
        "the floor: " + UP_AXIS_HINT
    ) in f.state.reason


def test_a_level_body_on_the_floor_takes_off():
    f = Flight()
    f.world.update(own_tilt_rad=P.max_ground_tilt_rad - 0.01,
                   own_position_enu_m=(0.0, -0.5, P.max_ground_height_m - 0.01))
    take_off(f)


def test_a_ground_pose_check_failing_after_arming_disarms_then_refuses():
    f = armed_waiting_for_the_leader()
    d = f.run(P.check_grace_s + 0.05, own_tilt_rad=0.5)
    assert d.phase == Phase.DISARMING and "own body tilted 29°" in f.state.reason


def estimate(
    fused_xy_m: tuple[float, float] = (0.0, -0.5), fused_yaw_rad: float | None = 0.3
) -> EstimateComparison:
    """Our mocap pose at (0, -0.5) m, heading 0.3 rad (ENU), beside the autopilot's fused one."""
    return EstimateComparison(
        own_position_enu_m=(0.0, -0.5, 0.08), own_q_enu_flu=quat.from_yaw(0.3),
        # its height is compared only with `height_source` set (EKF2_HGT_REF 3, vision)
        fused_position_enu_m=(*fused_xy_m, -0.4),
        fused_q_enu_flu=None if fused_yaw_rad is None else quat.from_yaw(fused_yaw_rad),
        fused_attitude_age_s=None if fused_yaw_rad is None else 0.02,
    )


def test_an_autopilot_estimate_within_the_tolerances_of_the_mocap_takes_off():
    f = Flight()
    f.world.update(estimate=estimate((0.2, -0.6), 0.3 - P.max_estimate_heading_rad + 0.01))
    take_off(f)


def test_an_autopilot_fusing_another_position_refuses_naming_both_the_key_and_the_causes():
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.5, estimate=estimate((0.0, 0.5)))  # the leader's place
    assert d.phase == Phase.REFUSED and "arm" not in f.commands()
    assert (
        "the autopilot's fused position (LOCAL_POSITION_NED) (0.00, 0.50) m is 1.00 m from our "
        "mocap position (0.00, -0.50) m horizontally, more than supervisor.max_estimate_offset_m "
        "0.3 m: it fuses another pose than the one we forward (another vehicle's pose on this "
        "link: check what else sends it mocap, a MAVLink router's routes, and link.url and "
        "vehicle.sysid of each companion)"
    ) in f.state.reason


VISION_HEIGHT = "EKF2_HGT_REF 3 (vision)"


def test_an_autopilot_whose_height_is_the_mocaps_but_off_refuses_naming_it_and_both_heights():
    f = Flight()
    est = dataclasses.replace(estimate(), height_source=VISION_HEIGHT)  # 0.48 m below ours
    d = f.run(P.preflight_timeout_s + 0.5, estimate=est)
    assert d.phase == Phase.REFUSED and "arm" not in f.commands()
    assert (
        "the autopilot's fused height (LOCAL_POSITION_NED) -0.40 m is 0.48 m from our mocap "
        "height 0.08 m, more than supervisor.max_estimate_offset_m 0.3 m: its height comes from "
        "the mocap (EKF2_HGT_REF 3 (vision)), so it fuses another pose than the one we forward "
        "(another vehicle's pose on this link: check what else sends it mocap, a MAVLink "
        "router's routes, and link.url and vehicle.sysid of each companion)"
    ) in f.state.reason
    assert "horizontally" not in f.state.reason  # its horizontal position is ours


def test_an_autopilot_height_off_the_mocaps_on_another_reference_takes_off():
    f = Flight()
    f.world.update(estimate=estimate())  # 0.48 m below ours, its height_source None
    take_off(f)


def test_an_autopilot_height_from_the_mocap_within_the_tolerance_takes_off():
    est = estimate()
    own_z = est.own_position_enu_m[2]
    f = Flight()
    f.world.update(estimate=dataclasses.replace(
        est, height_source=VISION_HEIGHT,
        fused_position_enu_m=(0.0, -0.5, own_z + P.max_estimate_offset_m - 0.01),
    ))
    take_off(f)


def test_a_refusal_names_a_mocap_position_a_hair_off_the_origin_without_a_sign():
    # once "from our mocap position (-0.00, -0.50) m" on a machine whose mocap x read -0.001
    f = Flight()
    own = dataclasses.replace(estimate((0.0, 0.5)), own_position_enu_m=(-0.001, -0.5, 0.08))
    d = f.run(P.preflight_timeout_s + 0.5, estimate=own)
    assert d.phase == Phase.REFUSED
    assert ("the autopilot's fused position (LOCAL_POSITION_NED) (0.00, 0.50) m is 1.00 m from "
            "our mocap position (0.00, -0.50) m horizontally") in f.state.reason


def test_an_autopilot_heading_off_the_mocaps_refuses_naming_both_the_key_and_the_causes():
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.5, estimate=estimate(fused_yaw_rad=0.3 - 3.0))
    assert d.phase == Phase.REFUSED
    assert (
        "the autopilot's heading (ATTITUDE_QUATERNION) -155° is 172° from our mocap heading 17° "
        "(ENU, from east), more than supervisor.max_estimate_heading_rad 0.26 rad (15°): every "
        "horizontal force would be turned by that much; its EKF heading is not the mocap's (PX4: "
        "EKF2_EV_CTRL bit 3, vision yaw; ArduPilot: EK3_SRC1_YAW 6, ExternalNav), or another "
        "vehicle's pose is on this link, or mocap.up_axis is wrong (check it against Motive's Up "
        "Axis setting)"
    ) in f.state.reason


def test_headings_either_side_of_the_half_turn_are_close():
    own = dataclasses.replace(estimate(), own_q_enu_flu=quat.from_yaw(3.1))
    f = Flight()
    f.world.update(estimate=dataclasses.replace(own, fused_q_enu_flu=quat.from_yaw(-3.1)))
    take_off(f)


def test_no_attitude_from_the_autopilot_holds_the_take_off_and_says_why():
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.5, estimate=estimate(fused_yaw_rad=None))
    assert d.phase == Phase.REFUSED
    assert ("no attitude from the autopilot (ATTITUDE_QUATERNION; none received): its heading "
            "cannot be compared with the mocap's") in f.state.reason


def test_an_estimate_that_drifts_off_after_arming_disarms_then_refuses():
    f = armed_waiting_for_the_leader()
    d = f.run(P.check_grace_s + 0.05, estimate=estimate((0.5, -0.5)))
    assert d.phase == Phase.DISARMING
    assert "fused position (LOCAL_POSITION_NED) (0.50, -0.50) m is 0.50 m" in f.state.reason


@pytest.mark.parametrize(("key", "value"), [
    ("max_estimate_offset_m", 0.0), ("max_estimate_offset_m", float("inf")),
    ("max_estimate_heading_rad", 0.0), ("max_estimate_heading_rad", 3.2),
])
def test_estimate_tolerances_are_validated_naming_the_key(key, value):
    with pytest.raises(ValueError, match=key):
        SupervisorParams(**{key: value}).validate()


def test_a_mocap_latency_of_a_few_ms_passes():
    assert Flight().run(1.0, own_mocap_latency_s=0.005).phase == Phase.STREAMING


def test_pre_flight_waits_for_the_mocap_latency_to_be_measured():
    """A server that stamps its frames has its latency judged before take-off: pre-flight does
    not pass in the second before its clock rate is known."""
    f = Flight()
    d = f.run(1.0, own_mocap_latency_unmeasured=True)
    assert d.phase == Phase.PREFLIGHT
    d = f.run(DT, own_mocap_latency_unmeasured=False, own_mocap_latency_s=0.150)
    assert d.phase == Phase.PREFLIGHT  # measured, and too late: still no pass
    f.run(P.preflight_timeout_s, own_mocap_latency_s=0.150)
    assert f.state.phase == Phase.REFUSED and "mocap latency 150 ms" in f.state.reason
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.1, own_mocap_latency_unmeasured=True)
    assert d.phase == Phase.REFUSED
    assert "mocap latency not measured yet" in f.state.reason


def test_a_check_failing_before_take_off_holds_and_refuses_only_if_it_lasts():
    """Maybe waiting long for the team: a late frame or a one-off rate dip holds us where we
    are (it once refused the vehicle, and with it the team); one that lasts refuses."""
    f = Flight()
    f.world.update(teammate_phases=(("leader", "preflight"),))
    assert f.run(3.0).phase == Phase.STREAMING
    f.run(P.check_grace_s - 0.05, fused_estimate_age_s=None)  # a stall of the estimate
    f.world.update(teammate_phases=(("leader", "streaming"),))
    d = f.run(DT, fused_estimate_age_s=None)  # still failing: held, not engaged
    assert d.phase == Phase.STREAMING and f.commands() == []
    assert f.run(DT).phase == Phase.ENGAGING  # back: on we go
    f = Flight()
    f.world.update(teammate_phases=(("leader", "preflight"),))
    assert f.run(3.0).phase == Phase.STREAMING
    f.run(P.check_grace_s + 0.05, fused_estimate_age_s=None)
    assert f.state.phase == Phase.REFUSED and f.commands() == []
    assert f.state.reason == (
        "check failed before take-off (for 0.5 s): no fused position estimate from the "
        "autopilot (LOCAL_POSITION_NED)"
    )


def test_an_echo_mismatch_once_engaged_stops_the_take_off():
    """On the ground a refusal costs nothing: no common take-off beside another program's
    setpoints (in flight it is a warning)."""
    f = armed_waiting_for_the_leader()
    d = f.run(DT, echo_mismatch_age_s=0.0)
    assert f.state.phase == Phase.DISARMING
    assert f.state.reason == (
        "the autopilot's ATTITUDE_TARGET differs from every recent setpoint sent: another "
        "program may be sending it setpoints"
    )
    assert any(e.endswith("no take-off while it lasts") for e in d.events)


def test_a_teammate_gone_from_the_bus_while_we_wait_armed_is_refused_at_once():
    f = armed_waiting_for_the_leader()
    f.world.update(teammates_alive=(("leader", False),))
    f.run(DT)
    assert f.state.phase == Phase.DISARMING
    assert f.state.reason == "teammate leader (last: arming) left the bus: no take-off without it"


def test_an_echo_hold_shorter_than_a_few_echoes_is_refused():
    with pytest.raises(ValueError, match=r"echo_mismatch_hold_s: must be at least 0\.5 s"):
        SupervisorParams(echo_mismatch_hold_s=0.1).validate()


def test_a_teammate_whose_state_stops_in_flight_is_lost_though_its_token_stays():
    """A frozen companion (SIGSTOP, a hung process) keeps its liveliness token for the bus's
    lease, 10 s, while its autopilot takes it down after COM_OF_LOSS_T: the leader once carried
    the bar alone 9 s. Its silence loses it after teammate_state_timeout_s."""
    f = Flight()
    fly_to_active(f)
    last = f.t
    f.world.update(teammate_state_s=(("leader", last),))
    d = f.run(P.teammate_state_timeout_s - 0.05)
    assert d.phase == Phase.ACTIVE
    d = f.run(0.1)
    assert d.phase == Phase.LANDING
    assert f.state.reason == (
        "teammate leader silent (no state for 1 s): descending in step with the team"
    )


@pytest.mark.parametrize("airborne", [Phase.TAKEOFF, Phase.ACTIVE, Phase.LANDING])
def test_a_loop_pause_longer_than_the_offboard_loss_bound_in_the_air_hands_back(airborne):
    """SIGSTOP in flight: the autopilot's fail-safe (PX4 Land) has had the vehicle, maybe to the
    floor. The tick after the pause reads telemetry queued before it as new (armed, OFFBOARD),
    its teammates' states as old and its heartbeat maybe as lost: none of that is acted on.
    No setpoint goes out (it would take PX4 back into OFFBOARD on the reference of before the
    pause and lift a vehicle its fail-safe landed); its land mode is commanded."""
    f = Flight()
    if airborne == Phase.TAKEOFF:
        take_off(f)
        f.world.update(landed_state_on_ground=False, height_m=0.5)
    else:
        fly_to_active(f)
        if airborne == Phase.LANDING:
            f.run(0.05, land_requested=True, land_reason="operator land")
    assert f.state.phase == airborne
    f.world.update(teammate_state_s=(("leader", f.t),))
    f.t += 6.0
    d = f.run(DT, loop_gap_s=6.0, heartbeat_age_s=6.2, own_mocap_age_s=6.0)
    assert (d.phase, d.control, d.command) == (Phase.HANDED_BACK, "none", "land")
    assert f.state.reason == (
        "the control loop did not run for 6.0 s, more than supervisor.max_loop_gap_s 1 s (the "
        "autopilot's offboard-loss bound): its fail-safe has had the vehicle meanwhile; "
        "stopped sending setpoints (resumed, they would take the vehicle back on a reference "
        "from before the pause), the autopilot's land mode commanded"
    )
    # The autopilot's own land mode has it, then it disarms: the hand-back ends (exit 5).
    d = f.run(0.5, in_control_mode=False)
    assert d.phase == Phase.HANDED_BACK and d.control == "none"
    f.run(0.5, in_control_mode=False, armed=False, landed_state_on_ground=True, height_m=0.0)
    assert f.state.phase == Phase.HANDED_BACK
    assert all(d.control == "none" for d in f.decisions[-100:])


@pytest.mark.parametrize(
    "engaged", [Phase.STREAMING, Phase.ENGAGING, Phase.ARMING, Phase.WAITING_TEAM]
)
def test_a_loop_pause_longer_than_the_offboard_loss_bound_before_take_off_refuses(engaged):
    f = Flight()
    f.run(0.5 if engaged == Phase.STREAMING else 1.3)
    assert f.state.phase in (engaged, Phase.ENGAGING)
    if engaged not in (Phase.STREAMING, Phase.ENGAGING):
        f.world.update(in_control_mode=True)
        f.run(DT)
    if engaged == Phase.WAITING_TEAM:
        f.world.update(armed=True, teammate_phases=(("leader", "arming"),))
        f.run(DT)
    assert f.state.phase == engaged
    f.t += 3.0  # the heartbeat read on the tick after it is from before the pause
    d = f.run(DT, loop_gap_s=3.0, heartbeat_age_s=3.2)
    assert d.phase == (Phase.DISARMING if engaged == Phase.WAITING_TEAM else Phase.REFUSED)
    assert f.state.reason.startswith(
        "the control loop did not run for 3.0 s, more than supervisor.max_loop_gap_s 1 s"
    )
    if engaged == Phase.WAITING_TEAM:  # armed: refused once disarmed
        assert f.state.after_disarm == Phase.REFUSED and f.commands()[-1] == "disarm"


def test_a_loop_pause_within_the_offboard_loss_bound_flies_on():
    f = Flight()
    fly_to_active(f)
    f.t += 0.8
    d = f.run(DT, loop_gap_s=0.8)
    assert d.phase == Phase.ACTIVE and d.control == "fly"
    g = Flight()  # in pre-flight the checks wait for fresh data as at start
    g.run(DT, mocap_rates_hz=(("leader", 0.0), ("follower", 0.0)))
    g.t += 5.0
    assert g.run(DT, loop_gap_s=5.0).phase == Phase.STREAMING


def test_a_loop_pause_on_the_ground_is_no_lost_link_from_the_heartbeat_of_before_it():
    """Disarming after the landing, a pause leaves the heartbeat of before it in the telemetry
    until the receive thread, stopped with the loop, catches up: not a lost link (exit 4)."""
    f = Flight(dataclasses.replace(P, disarm_timeout_s=10.0))  # PX4's land detector is slow
    fly_to_active(f)
    f.run(0.05, land_requested=True, land_reason="operator land")
    f.run(1.2, land_requested=False, height_m=0.02)
    assert f.state.phase == Phase.DISARMING
    f.t += 4.0
    f.run(DT, loop_gap_s=4.0, heartbeat_age_s=4.2)
    f.run(0.5, heartbeat_age_s=0.3)
    assert f.state.phase == Phase.DISARMING
    d = f.run(3.1, heartbeat_age_s=None)  # the link is gone: counted from the pause's end
    assert d.phase == Phase.LINK_LOST


@pytest.mark.parametrize("when", [Phase.STREAMING, Phase.ENGAGING, Phase.ARMING])
def test_a_teammate_that_leaves_the_bus_before_take_off_is_refused_at_once(when):
    """Its companion died or was killed without saying it would not fly: said and refused at
    once, not waited out for team_ready_timeout_s (30 s) with the cause named only then, nor
    armed beside in `engaging` and `arming`."""
    f = Flight()
    if when == Phase.STREAMING:  # the teammate appears, then leaves, while we wait for it
        f.world.update(teammate_phases=(("leader", "preflight"),))
        f.run(3.0)
    else:
        f.run(1.3)
        if when == Phase.ARMING:
            f.world.update(in_control_mode=True)
            f.run(DT)
    assert f.state.phase == when
    f.world.update(teammates_alive=(("leader", False),))
    d = f.run(DT)
    assert d.phase == Phase.REFUSED
    assert f.commands() == (["engage", "arm"] if when == Phase.ARMING
                            else ["engage"] if when == Phase.ENGAGING else [])
    last = "preflight" if when == Phase.STREAMING else "waiting_team"
    assert f.state.reason == (
        f"teammate leader (last: {last}) left the bus: no take-off without it"
    )


def test_teammates_that_leave_the_bus_before_take_off_are_named_in_the_plural():
    f = Flight()
    f.world.update(teammates_alive=(("leader", True), ("right", True)),
                   teammate_phases=(("leader", "preflight"), ("right", "preflight")))
    assert f.run(3.0).phase == Phase.STREAMING
    f.world.update(teammates_alive=(("leader", False), ("right", False)))
    f.run(DT)
    assert f.state.phase == Phase.REFUSED
    assert f.state.reason == (
        "teammates leader (last: preflight), right (last: preflight) left the bus: no take-off "
        "without them"
    )


def test_a_teammate_on_the_bus_before_its_first_state_that_leaves_is_named_so():
    f = Flight()
    f.world.update(teammate_phases=(("leader", "unknown"),))
    f.run(2.0)
    f.world.update(teammates_alive=(("leader", False),))
    f.run(DT)
    assert f.state.phase == Phase.REFUSED
    assert f.state.reason == (
        "teammate leader (before its first state) left the bus: no take-off without it"
    )


def test_a_teammate_not_yet_on_the_bus_is_waited_for():
    """Never seen on the bus (its companion still connecting): waited for, as before."""
    f = Flight()
    d = f.run(5.0, teammates_alive=(("leader", False),), teammate_phases=(("leader", "streaming"),))
    assert d.phase == Phase.STREAMING


def test_no_common_take_off_beside_a_teammate_whose_states_stopped():
    """A companion frozen just after it reported `waiting_team` keeps its token for the bus's
    lease: its last phase read as ready, and we once took off alone (landing only once its
    silence showed in flight, takeoff_sync_s later)."""
    f = armed_waiting_for_the_leader()
    frozen_s = f.t
    f.world.update(teammate_phases=(("leader", "waiting_team"),),
                   teammate_state_s=(("leader", frozen_s - P.teammate_state_timeout_s - 0.1),))
    f.run(P.team_timeout_s)
    assert Phase.TAKEOFF not in {d.phase for d in f.decisions}
    assert f.state.phase == Phase.DISARMING
    assert f.state.reason == (
        "teammates not ready to take off within 8 s (supervisor.team_timeout_s): leader "
        "(silent: no state for 1 s, last: waiting_team)"
    )


def test_a_teammate_whose_states_come_is_ready_before_take_off():
    f = armed_waiting_for_the_leader()
    d = f.run(DT, teammate_phases=(("leader", "waiting_team"),),
              teammate_state_s=(("leader", f.t - 0.05),))
    assert d.phase == Phase.TAKEOFF


def test_no_mode_change_beside_a_silent_teammate():
    f = Flight()
    f.world.update(teammate_phases=(("leader", "streaming"),),
                   teammate_state_s=(("leader", -2.0),))
    f.run(3.0)
    assert f.state.phase == Phase.STREAMING and f.commands() == []
    assert f.events()[-1] == (
        "waiting for every teammate to pass its pre-flight checks before engaging (at most "
        "30 s): leader (silent: no state for 1 s, last: streaming)"
    )


def test_a_teammate_that_landed_and_left_is_no_failsafe_in_our_landing():
    """Landing with the team, a teammate that touched down first says `landed` and its companion
    exits (its token deleted, its states stop): a flight ended as planned, not a teammate lost."""
    f = Flight()
    fly_to_active(f)
    f.world.update(land_requested=True, land_reason="operator land",
                   teammate_phases=(("leader", "landing"),))
    assert f.run(0.05).phase == Phase.LANDING
    f.world.update(teammate_phases=(("leader", "landed"),), teammates_alive=(("leader", False),),
                   teammate_state_s=(("leader", f.t),))
    d = f.run(2.0)
    assert d.phase == Phase.LANDING and d.health != "failsafe"
    assert not [e for e in f.events() if "fail-safe" in e or "gone" in e], f.events()
    assert f.state.lost_teammates == frozenset()


def test_a_teammate_gone_mid_landing_before_it_landed_is_still_said():
    f = Flight()
    fly_to_active(f)
    f.world.update(land_requested=True, land_reason="operator land",
                   teammate_phases=(("leader", "landing"),))
    assert f.run(0.05).phase == Phase.LANDING
    f.run(0.05, teammates_alive=(("leader", False),))
    assert "fail-safe while landing: teammate leader gone: descending in step with the team" in (
        f.events())


def test_a_teammate_landed_and_gone_while_we_fly_still_takes_us_down():
    f = Flight()
    fly_to_active(f)
    d = f.run(0.05, teammate_phases=(("leader", "landed"),), teammates_alive=(("leader", False),))
    assert d.phase == Phase.LANDING
    assert "teammate leader" in f.state.reason


def _armed_waiting_for_the_team() -> Flight:
    f = Flight()
    f.world.update(teammate_phases=(("leader", "arming"),))  # not ready: we wait, armed
    f.run(0.05)
    f.run(1.3)
    f.world.update(in_control_mode=True)
    f.run(0.05)
    f.world.update(armed=True, last_command="arm", last_command_accepted=True)
    f.run(0.3)
    assert f.state.phase == Phase.WAITING_TEAM and f.commands() == ["engage", "arm"]
    return f


def test_a_disarm_by_someone_else_while_waiting_for_the_team_is_a_refusal_not_a_re_arm():
    """A pilot's disarm switch (or a ground station's, or the autopilot's auto-disarm) while we
    wait armed for the team: the vehicle is not armed again beside them."""
    f = _armed_waiting_for_the_team()
    f.run(1.5)  # past the arm's settling
    f.world.update(armed=False)
    f.run(0.5)
    f.world.update(last_command="disarm", last_command_accepted=True)
    f.run(0.1)
    assert f.state.phase == Phase.REFUSED
    assert "arm" not in f.commands()[2:], f.commands()
    assert any(e.startswith("waiting_team → disarming: the autopilot disarmed while we waited "
                            "for the team") for e in f.events()), f.events()


def test_a_disarmed_heartbeat_just_after_the_arm_is_not_a_disarm():
    f = _armed_waiting_for_the_team()
    f.run(0.3, armed=False)  # one heartbeat sent before the arm, read after its ACK
    f.run(0.5)
    assert f.state.phase == Phase.WAITING_TEAM and f.commands() == ["engage", "arm"]


def test_no_common_take_off_on_a_disarmed_heartbeat_just_after_the_arm():
    """The team ready while the heartbeat read still says disarmed (sent before the arm): the
    take-off waits for one that shows the arm, instead of climbing into a disarm hand-back."""
    f = _armed_waiting_for_the_team()
    f.world.update(teammate_phases=(("leader", "waiting_team"),))
    f.run(0.1, armed=False)
    assert f.state.phase == Phase.WAITING_TEAM
    f.run(0.1, armed=True)
    assert f.state.phase == Phase.TAKEOFF


def test_a_loop_pause_after_touch_down_ends_the_landing_on_the_floor_not_in_a_hand_back():
    """Touched down, the touch-down being confirmed, when the loop paused: the vehicle is on
    the floor, so the landing ends as it would have (disarming, landed: exit 0), not handed
    back "in the air" with its land mode commanded."""
    f = Flight()
    fly_to_active(f)
    f.run(0.05, land_requested=True, land_reason="operator land")
    assert f.state.phase == Phase.LANDING
    f.world.update(landed_state_on_ground=True, height_m=0.01)
    f.run(DT)  # the touch-down seen; its confirmation under way
    assert f.state.phase == Phase.LANDING and f.state.landed_since_s is not None
    f.t += 3.0
    d = f.run(DT, loop_gap_s=3.0, heartbeat_age_s=3.2)
    assert d.phase == Phase.DISARMING and "land" not in f.commands()
    assert f.state.reason.endswith("; touched down before it: disarming")
    f.run(0.3, armed=False)
    assert f.state.phase == Phase.LANDED


RATE_PERIOD_S = 0.5  # the companion measures the rates this often in flight


def rate_lines(f: Flight) -> list[str]:
    return [e for e in f.events() if "rate band" in e or "in flight, outside" in e]


def fly_follower_at(f: Flight, rates_hz: list[float]) -> None:
    """One measurement of the follower's rate per period, the leader's nominal."""
    for rate in rates_hz:
        f.run(RATE_PERIOD_S, mocap_rates_hz=(("leader", 120.0), ("follower", rate)))


@pytest.mark.parametrize("below, above", [(79.0, 81.0), (401.0, 399.0)])
def test_a_rate_hovering_about_a_band_edge_is_one_warning_not_a_flicker(below, above):
    """Heavy dropout at the edge: the rate measured outside, then just inside, by turns."""
    f = Flight()
    fly_to_active(f)
    fly_follower_at(f, [below, above] * 5)
    assert rate_lines(f) == [
        f"mocap body follower at {below:.0f} Hz in flight, outside 80-400 Hz: flying on (the "
        "staleness fail-safes act if it stops)"
    ]
    assert f.state.off_rate_bodies == {"follower"}
    assert f.decisions[-1].health == "degraded" and f.state.phase == Phase.ACTIVE


@pytest.mark.parametrize("below, near, well_inside", [(79.0, 86.0, 90.0), (401.0, 370.0, 350.0)])
def test_a_rate_back_well_inside_the_band_is_said_once(below, near, well_inside):
    f = Flight()
    fly_to_active(f)
    fly_follower_at(f, [below, near, near])
    assert f.decisions[-1].health == "degraded"  # inside, but not by the margin
    fly_follower_at(f, [well_inside, well_inside, 120.0])
    assert rate_lines(f)[1:] == [
        f"mocap body follower back inside the rate band ({well_inside:.0f} Hz)"
    ]
    assert f.state.off_rate_bodies == frozenset() and f.decisions[-1].health == "ok"


def test_leaving_the_band_is_said_on_the_first_measurement_outside_every_time():
    f = Flight()
    fly_to_active(f)
    slow = (("leader", 120.0), ("follower", 79.0))
    d = f.run(DT, mocap_rates_hz=slow)
    assert d.health == "degraded" and d.events == (
        "mocap body follower at 79 Hz in flight, outside 80-400 Hz: flying on (the staleness "
        "fail-safes act if it stops)",
    )
    fly_follower_at(f, [120.0])
    d = f.run(DT, mocap_rates_hz=slow)  # out again just after it was back: said at once
    assert d.health == "degraded" and len(d.events) == 1 and "at 79 Hz" in d.events[0]
    # Another body leaving while the follower is still out is said at once too.
    d = f.run(DT, mocap_rates_hz=(("leader", 70.0), ("follower", 81.0)))
    assert d.events == (
        "mocap body leader at 70 Hz in flight, outside 80-400 Hz: flying on (the staleness "
        "fail-safes act if it stops)",
    )
    assert f.state.off_rate_bodies == {"leader", "follower"}


def test_the_reentry_band_is_a_tenth_of_each_edge_inside_and_never_empty():
    assert P.mocap_rate_reentry_hz == pytest.approx((88.0, 360.0))
    narrow = SupervisorParams(mocap_rate_band_hz=(100.0, 110.0))  # a quarter of its width
    assert narrow.mocap_rate_reentry_hz == pytest.approx((102.5, 107.5))


def test_a_body_out_of_the_band_no_longer_measured_is_no_longer_off():
    f = Flight()
    fly_to_active(f)
    fly_follower_at(f, [45.0])
    f.run(DT, mocap_rates_hz=(("leader", 120.0),))
    assert f.state.off_rate_bodies == frozenset()
    assert rate_lines(f)[-1] == "mocap body follower back inside the rate band (no rate measured)"


def touch_down(f: Flight) -> None:
    """From `landing`: on the floor, disarmed by the companion's idle, `landed`."""
    f.world.update(land_requested=False, height_m=0.02, landed_state_on_ground=True)
    assert f.run(1.2).phase == Phase.DISARMING
    f.world.update(armed=False)
    assert f.run(0.05).phase == Phase.LANDED


def climbing(f: Flight) -> None:
    """In `takeoff`, off the floor, the teammate climbing too."""
    take_off(f)
    f.world.update(landed_state_on_ground=False, height_m=0.5,
                   teammate_phases=(("leader", "takeoff"),))
    assert f.run(0.05).phase == Phase.TAKEOFF


@pytest.mark.parametrize(("cut", "said"), [
    (dict(teammates_alive=(("leader", False),)),
     "take-off aborted: teammate leader gone: descending in step with the team"),
    (dict(teammate_phases=(("leader", "landing"),)),
     "take-off aborted: teammate leader landing: descending in step with the team"),
    (dict(land_requested=True, land_reason="operator land"), "take-off aborted: operator land"),
])
def test_a_take_off_cut_short_lands_saying_so(cut, said):
    """A landing begun before the take-off altitude ends `landed` with what cut it short (the
    companion's exit 6): once the same `landed` as a flown mission, exit 0."""
    f = Flight()
    climbing(f)
    f.world.update(cut)
    assert f.run(0.05).phase == Phase.LANDING
    touch_down(f)
    assert f.state.cut_short == said


@pytest.mark.parametrize(("cut", "said"), [
    (dict(teammates_alive=(("leader", False),)),
     "teammate leader gone: descending in step with the team"),
    (dict(fused_estimate_age_s=5.0), "no LOCAL_POSITION_NED from the autopilot for 5.0 s: the "
     "link may be down and its offboard-loss fail-safe have the vehicle; landing with the team"),
    (dict(teammate_phases=(("leader", "landing"),)), ""),  # the team's landing: followed
    (dict(teammate_phases=(("leader", "landed"),)), ""),
    (dict(land_requested=True, land_reason="operator land"), ""),  # the landing asked for
])
def test_a_fail_safe_landing_in_flight_is_told_from_the_landing_asked_for(cut, said):
    f = Flight()
    fly_to_active(f)
    f.world.update(cut)
    assert f.run(0.05).phase == Phase.LANDING
    touch_down(f)
    assert f.state.cut_short == said


def test_a_teammate_lost_while_landing_in_step_cuts_the_flight_short():
    """A teammate's `landing` state can come before the loss of the teammate whose fail-safe
    began it (the plate's followers, its leader's companion killed): the descent in step is
    then the team's fail-safe all the same, exit 6, not a flown mission's 0."""
    f = Flight()
    fly_to_active(f)
    f.world.update(teammate_phases=(("leader", "landing"),))
    assert f.run(0.05).phase == Phase.LANDING
    assert f.state.cut_short == ""
    f.world.update(teammates_alive=(("leader", False),))
    f.run(0.05)
    touch_down(f)
    assert f.state.cut_short == "teammate leader lost in the landing"


def test_teammates_lost_while_landing_in_step_are_named_in_the_plural():
    f = Flight()
    fly_to_active(f)
    f.world.update(teammates_alive=(("leader", True), ("right", True)),
                   teammate_phases=(("leader", "landing"), ("right", "active")))
    assert f.run(0.05).phase == Phase.LANDING
    f.world.update(teammates_alive=(("leader", False), ("right", False)))
    f.run(0.05)
    touch_down(f)
    assert f.state.cut_short == "teammates leader, right lost in the landing"


def test_a_teammate_that_ended_its_flight_itself_cuts_no_landing_short_when_it_goes():
    """A teammate handed back (its last state terminal) takes the team down; its companion then
    exits, and its token goes: not a loss in flight, the landing in step stays the team's."""
    f = Flight()
    fly_to_active(f)
    f.world.update(teammate_phases=(("leader", "handed_back"),))
    assert f.run(0.05).phase == Phase.LANDING
    f.world.update(teammates_alive=(("leader", False),))
    f.run(0.05)
    touch_down(f)
    assert f.state.cut_short == ""


def test_a_battery_below_the_take_off_minimum_refuses_naming_its_charge():
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.1, battery_pct=25)
    assert d.phase == Phase.REFUSED
    assert f.state.reason == (
        "pre-flight checks failed: battery at 25 %, below supervisor.battery_takeoff_min_pct "
        "30 %: charge or change it"
    )
    assert "engage" not in f.commands()


def test_a_battery_that_falls_below_the_minimum_before_take_off_refuses():
    f = armed_waiting_for_the_leader()
    d = f.run(P.check_grace_s + 0.05, battery_pct=29)
    assert d.phase == Phase.DISARMING
    assert "battery at 29 %, below supervisor.battery_takeoff_min_pct 30 %" in f.state.reason


def test_pre_flight_says_when_the_battery_cannot_be_checked():
    unknown, known = Flight(), Flight()
    unknown.run(0.05)
    known.run(0.05, battery_pct=80)
    assert unknown.events()[0] == (
        "preflight → streaming: pre-flight checks passed (the autopilot reports no battery "
        "charge, SYS_STATUS battery_remaining -1 or none yet: the battery is checked only once it "
        "does)"
    )
    assert known.events()[0] == "preflight → streaming: pre-flight checks passed"
    off = Flight(dataclasses.replace(P, battery_takeoff_min_pct=0.0, battery_warn_pct=0.0,
                                     battery_land_pct=0.0))
    off.run(0.05)
    assert off.events()[0] == "preflight → streaming: pre-flight checks passed"
    warn_only = Flight(dataclasses.replace(P, battery_takeoff_min_pct=0.0, battery_land_pct=0.0))
    warn_only.run(0.05)
    assert warn_only.events()[0] == unknown.events()[0]  # the warning reads the charge too


def test_a_battery_at_the_landing_charge_in_flight_lands_the_team_as_a_fail_safe():
    f = Flight()
    f.world.update(battery_pct=80)
    fly_to_active(f)
    d = f.run(1.0, battery_pct=21)
    assert d.phase == Phase.ACTIVE  # warned at 21 (degraded), flying on
    d = f.run(DT, battery_pct=20)
    assert d.phase == Phase.LANDING and d.health == "failsafe"
    assert f.state.failsafe == (
        "battery at 20 %, at or below supervisor.battery_land_pct 20 %: landing with the team"
    )
    assert f.state.cut_short  # a landing that was not the mission's: exit 6
    assert d.events == (f"active → landing: {f.state.failsafe}",)


BATTERY_WARNING = ("battery at 25 %, at or below supervisor.battery_warn_pct 25 %: the team "
                   "lands at 20 % (supervisor.battery_land_pct)")


def battery_lines(f: Flight) -> list[str]:
    return [e for e in f.events() if e.startswith("battery")]


def test_a_battery_at_the_warning_charge_in_flight_is_said_once_and_degrades_health():
    f = Flight()
    f.world.update(battery_pct=80)
    fly_to_active(f)
    d = f.run(1.0, battery_pct=26)
    assert (d.phase, d.health, battery_lines(f)) == (Phase.ACTIVE, "ok", [])  # above: nothing
    d = f.run(DT, battery_pct=25)
    assert d.events == (BATTERY_WARNING,)
    assert (d.phase, d.health) == (Phase.ACTIVE, "degraded")  # flying on
    for charge in (26, 25, 26, 25, 24):  # a charge read about the threshold: said once
        d = f.run(0.5, battery_pct=charge)
        assert (d.phase, d.health) == (Phase.ACTIVE, "degraded")
    assert battery_lines(f) == [BATTERY_WARNING]
    f.world.update(land_requested=True, land_reason="operator land")
    d = f.run(0.05, battery_pct=26)
    assert (d.phase, d.health) == (Phase.LANDING, "degraded")  # for the rest of the flight
    assert battery_lines(f) == [BATTERY_WARNING]


def test_the_battery_warning_comes_in_the_take_off_too_and_says_a_landing_turned_off():
    f = Flight(dataclasses.replace(P, battery_land_pct=0.0))
    take_off(f)
    d = f.run(DT, battery_pct=22)
    assert d.phase == Phase.TAKEOFF and d.health == "degraded"
    assert d.events == ("battery at 22 %, at or below supervisor.battery_warn_pct 25 %: "
                        "supervisor.battery_land_pct is 0, no landing on the charge: the "
                        "autopilot's own low-battery action is next",)


def test_no_battery_warning_on_the_ground_it_comes_on_the_first_tick_in_the_air():
    f = Flight(dataclasses.replace(P, battery_takeoff_min_pct=0.0))  # 25 % takes off
    f.world.update(battery_pct=25)
    take_off(f)
    lifted = next(i for i, d in enumerate(f.decisions)
                  if any(e.startswith("waiting_team → takeoff") for e in d.events))
    on_the_ground = f.decisions[:lifted + 1]
    assert {d.health for d in on_the_ground} == {"ok"}
    assert not any(e.startswith("battery") for d in on_the_ground for e in d.events)
    assert f.decisions[lifted + 1].events == (BATTERY_WARNING,)
    assert f.decisions[lifted + 1].health == "degraded"
    assert battery_lines(f) == [BATTERY_WARNING]


def test_no_battery_warning_when_turned_off():
    off = Flight(dataclasses.replace(P, battery_warn_pct=0.0))
    off.world.update(battery_pct=80)
    fly_to_active(off)
    d = off.run(1.0, battery_pct=21)
    assert (d.phase, d.health, battery_lines(off)) == (Phase.ACTIVE, "ok", [])
    d = off.run(DT, battery_pct=20)
    assert d.phase == Phase.LANDING  # the landing charge acts all the same
    assert battery_lines(off) == []  # said as the transition, not as a warning


@pytest.mark.parametrize(("changes", "said"), [
    ({"battery_land_pct": 101.0}, "battery_land_pct: must be in 0..100 %, got 101.0"),
    ({"battery_warn_pct": -1.0}, "battery_warn_pct: must be in 0..100 %, got -1.0"),
    ({"battery_warn_pct": 20.0},
     "battery_warn_pct: must be above battery_land_pct (20 %; or 0, no warning): the landing "
     "would come before the warning, got 20.0"),
    ({"battery_warn_pct": 31.0},
     "battery_warn_pct: must be at most battery_takeoff_min_pct (30 %; or 0, no warning): a "
     "take-off that charge allows would be warned of at once, got 31.0"),
    ({"battery_takeoff_min_pct": -1.0}, "battery_takeoff_min_pct: must be in 0..100 %, got -1.0"),
    ({"battery_takeoff_min_pct": 20.0},
     "battery_takeoff_min_pct: must be above battery_land_pct (20 %; or 0, no check): a take-off "
     "at that charge would land at once, got 20.0"),
])
def test_battery_thresholds_are_checked_at_load(changes, said):
    with pytest.raises(ValueError) as e:
        dataclasses.replace(P, **changes).validate()
    assert str(e.value) == said
    dataclasses.replace(P, battery_takeoff_min_pct=0.0).validate()  # both checks may be off
    dataclasses.replace(P, battery_warn_pct=30.0).validate()  # at the take-off minimum
    dataclasses.replace(P, battery_warn_pct=0.0).validate()  # off
    # with the landing or the take-off check off, nothing to be above or below
    dataclasses.replace(P, battery_land_pct=0.0, battery_warn_pct=5.0).validate()
    dataclasses.replace(P, battery_takeoff_min_pct=0.0, battery_warn_pct=90.0).validate()


LEADER_JUMP = ("mocap body leader jumped 0.60 m (0.00, -0.60, 0.00) at a mocap server restart: "
               "the frame it is seen in moved")


def test_a_pose_jump_is_said_with_its_size_vector_and_cause():
    assert describe_pose_jump("leader", (0.0, -0.6, -1e-4), "at a mocap server restart") == (
        LEADER_JUMP)


def test_a_neighbours_pose_jump_in_flight_lands_the_team_without_its_terms_for_good():
    f = Flight()
    fly_to_active(f)
    jumps = PoseJumps(LEADER_JUMP, frozenset({"leader"}))
    d = f.run(DT, pose_jumps=jumps)
    assert d.phase == Phase.LANDING and d.health == "failsafe"
    assert d.stale_neighbours == {"leader"}  # its terms dropped, damping kept
    assert f.state.failsafe == f"{LEADER_JUMP}; landing with the team"
    assert d.events == (
        "neighbour leader jumped: its objective terms dropped for the rest of the flight, "
        "damping kept",
        f"active → landing: {LEADER_JUMP}; landing with the team",
    )
    assert f.state.cut_short
    d = f.run(P.fresh_again_after_s + 0.5, pose_jumps=jumps)  # its poses fresh all along
    assert d.stale_neighbours == {"leader"} and d.phase == Phase.LANDING
    assert not [e for e in f.events() if "fresh again" in e]  # not restored, nor said twice
    assert sum(LEADER_JUMP in e for e in f.events()) == 1


def test_our_own_pose_jump_in_flight_lands_the_team_keeping_every_neighbour():
    f = Flight()
    fly_to_active(f)
    own = ("mocap body follower jumped 0.30 m (0.30, 0.00, 0.00) as the mocap server described "
           "it anew: the frame it is seen in moved")
    d = f.run(DT, pose_jumps=PoseJumps(own, frozenset()))
    assert (d.phase, d.stale_neighbours, d.health) == (Phase.LANDING, frozenset(), "failsafe")
    assert d.events == (f"active → landing: {own}; landing with the team",)


def test_a_pose_jump_while_landing_is_said_once_as_a_fail_safe():
    f = Flight()
    fly_to_active(f)
    f.world.update(land_requested=True, land_reason="operator land")
    assert f.run(0.05).phase == Phase.LANDING
    d = f.run(0.1, pose_jumps=PoseJumps(LEADER_JUMP, frozenset({"leader"})))
    assert d.stale_neighbours == {"leader"}
    assert [e for e in f.events() if LEADER_JUMP in e] == [
        f"fail-safe while landing: {LEADER_JUMP}; landing with the team"
    ]


def test_a_pose_jump_before_take_off_refuses_saying_it():
    f = Flight()
    d = f.run(P.preflight_timeout_s + 0.1, pose_jumps=PoseJumps(LEADER_JUMP, frozenset({"leader"})))
    assert d.phase == Phase.REFUSED
    assert f.state.reason == (
        f"pre-flight checks failed: {LEADER_JUMP}: no take-off (the jump is latched until the "
        "companion restarts)"
    )
    g = armed_waiting_for_the_leader()
    d = g.run(P.check_grace_s + 0.05, pose_jumps=PoseJumps(LEADER_JUMP, frozenset({"leader"})))
    assert d.phase == Phase.DISARMING and LEADER_JUMP in g.state.reason


def test_a_pose_jump_after_a_teammates_landing_began_ours_is_said_each_once():
    """The teammate saw the restart a frame earlier and landed: our landing, in step with it,
    had begun when our own jump came (once unsaid)."""
    f = Flight()
    fly_to_active(f)
    f.run(DT, teammate_phases=(("leader", "landing"),))
    assert f.state.phase == Phase.LANDING
    own = ("mocap body follower jumped 0.30 m (0.30, 0.00, 0.00) at a mocap server restart: the "
           "frame it is seen in moved")
    f.world.update(teammate_phases=(("leader", "landing"),))
    f.run(0.1, pose_jumps=PoseJumps(own, frozenset()))
    f.run(0.1, pose_jumps=PoseJumps(f"{own}; {LEADER_JUMP}", frozenset({"leader"})))
    assert [e for e in f.events() if "jumped" in e and "neighbour" not in e] == [
        f"fail-safe while landing: {own}; landing with the team",
        f"fail-safe while landing: {LEADER_JUMP}; landing with the team",
    ]


@pytest.mark.parametrize("value", [0.0, -0.1, float("inf"), float("nan")])
def test_max_pose_jump_is_checked_at_load(value):
    with pytest.raises(ValueError) as e:
        dataclasses.replace(P, max_pose_jump_m=value).validate()
    assert str(e.value) == f"max_pose_jump_m: must be finite and > 0, got {value}"
