"""Leader commands as the companion applies them (`_poll_team`), with no bus: what each verdict
leaves behind, what its gate measures the first commands from, and a goto's speed on the
reference ramp."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from coop_fc.adapters.mocap import MocapSample
from coop_fc.app import records
from coop_fc.app.companion import Companion
from coop_fc.app.config import load_config
from coop_fc.app.supervisor import Decision, Phase
from coop_fc.bus.command_check import Lease
from coop_fc.bus.schema import AgentState, LeaderCommand, StatusEvent, encode
from coop_fc.core import quat
from coop_fc.core.vec import Vec3
from coop_fc.flightlog import records as log_records
from tests.app import test_companion_loop as loop

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "companions"


class _Team:
    """The team channel's command side: hands over the payloads sent and the teammates' states,
    keeps the verdicts; operator "op" holds the team's lease."""

    def __init__(self) -> None:
        self._payloads: list[tuple[str, bytes]] = []
        self._seq = 0
        self.verdicts: list[StatusEvent] = []
        self.states: list[AgentState] = []  # the teammates' states the next poll receives
        self.alive: set[str] = set()  # the agents whose alive token is up
        self.leases_up = {Lease(1, "op")}  # the operators' lease tokens up

    def send(self, kind: str, sender: str = "op", **fields: object) -> None:
        self._seq += 1
        # kind and fields as a test gives them, checked by LeaderCommand itself
        cmd = LeaderCommand(kind, self._seq, time.time(), sender, **fields)  # type: ignore[arg-type]
        self._payloads.append(("leader/cmd", encode(cmd)))

    def leases(self) -> set[Lease]:
        return self.leases_up

    def others_claim(self, _settle_s: float) -> bool:
        return False

    def announce(self) -> None:
        pass

    def poll_states(self) -> list[AgentState]:
        states, self.states = self.states, []
        return states

    def say_undecodable_states(self, _say: object) -> None:
        pass

    def poll_alive(self) -> set[str]:
        return self.alive

    def poll_commands(self) -> list[tuple[str, bytes]]:
        payloads, self._payloads = self._payloads, []
        return payloads

    def next_seq(self, _topic: str) -> int:
        return len(self.verdicts)

    def publish_state(self, _state: AgentState) -> None:
        pass

    def publish_status(self, event: StatusEvent) -> None:
        self.verdicts.append(event)


class _Mocap(loop.Mocap):
    """The bodies at fixed positions (`positions`, ENU m); none seen until set."""

    def __init__(self, bodies: tuple[str, ...]) -> None:
        self.bodies = bodies
        self.positions: dict[str, Vec3] = {}

    def latest(self, body: str) -> MocapSample | None:
        p = self.positions.get(body)
        return None if p is None else MocapSample(body, p, quat.IDENTITY, 0, 0.0, 0.0, None, True)


class _Log:
    """The flight log's channels: keeps every (stamp, record) written, per topic."""

    def __init__(self) -> None:
        self.written: dict[str, list[tuple[int, object]]] = {}

    def channel(self, topic: str, _type: type) -> _Channel:
        return _Channel(self.written.setdefault(topic, []))

    def said(self) -> list[str]:
        """The events' lines, as written."""
        lines = []
        for _, event in self.written[log_records.TOPIC_EVENTS]:
            assert isinstance(event, log_records.LogEvent), event
            lines.append(event.text)
        return lines


class _Channel:
    def __init__(self, out: list[tuple[int, object]]) -> None:
        self.out = out

    def write(self, stamp_us: int, rec: object) -> None:
        self.out.append((stamp_us, rec))


def companion(agent: str, *overrides: str, log: _Log | None = None,
              ) -> tuple[Companion, _Team, _Mocap]:
    cfg = load_config(CONFIGS / f"thesis-{agent}.toml", overrides)
    team, mocap = _Team(), _Mocap(cfg.bodies)
    team.alive = {cfg.vehicle.id, *cfg.team.teammates}
    # the mocap and team fakes checked as the ports, on a line of their own; no link (the
    # commands are checked, nothing flies), and the fake stands in for the log writer by the
    # channels the command path writes on
    c = Companion(cfg, mocap=mocap, team=team,
                  link=None, log_writer=log)  # type: ignore[arg-type]
    return c, team, mocap


def codes(c: Companion, team: _Team) -> list[str]:
    """Poll the commands sent: the verdicts' codes."""
    c._poll_team(0.0, c.mocap.latest(c.cfg.vehicle.id))
    got = [e.code for e in team.verdicts]
    team.verdicts.clear()
    return got


def test_each_verdict_is_published_recorded_in_the_flight_log_and_said() -> None:
    log = _Log()
    c, team, mocap = companion("leader", log=log)
    mocap.positions["leader"] = (0.0, 0.0, 1.6)
    team.send("goto", target_enu_m=(0.0, 9.0, 1.6))  # outside the geofence
    team.send("goto", target_enu_m=(0.5, 0.0, 1.6))
    c._poll_team(12.5, c.mocap.latest("leader"))
    assert [(e.source, e.seq, e.kind, e.code, e.command_seq, e.command_sender)
            for e in team.verdicts] == [
        ("leader", 0, "command_rejected", "outside_geofence", 1, "op"),
        ("leader", 1, "command_accepted", "accepted", 2, "op"),
    ]
    reason = team.verdicts[0].reason
    assert log.written[log_records.TOPIC_COMMAND] == [
        (12_500_000, records.CommandRecord(False, "outside_geofence", reason, "goto")),
        (12_500_000, records.CommandRecord(True, "accepted", "goto accepted", "goto")),
    ]
    said = log.said()
    assert said == [f"leader command op#1: goto rejected (outside_geofence): {reason}",
                    "leader command op#2: goto accepted"]
    assert c.state.goto_xy_m == (0.5, 0.0)  # only the accepted goto moved the reference


def test_an_undecodable_command_is_said_without_a_sender_it_does_not_have() -> None:
    log = _Log()
    c, team, _ = companion("leader", log=log)
    team._payloads.append(("leader/cmd", b"{not json"))
    assert codes(c, team) == ["malformed"]
    said = log.said()
    assert len(said) == 1
    assert said[0].startswith("leader command (sender unreadable): command rejected (malformed):")


def test_the_first_spacing_is_measured_from_the_configured_one():
    c, team, _ = companion("leader", "commands.max_step_m=0.5")  # configured spacing 1.0 m
    team.send("spacing", spacing_m=1.6)
    assert codes(c, team) == ["step_too_large"]
    team.send("spacing", spacing_m=1.4)
    assert codes(c, team) == ["accepted"]
    assert c.gate is not None and c.gate.state.spacing_m == 1.4


def test_the_first_altitude_is_measured_from_the_take_off_altitude():
    for agent in ("leader", "follower"):  # both take off to 1.6 m
        c, team, _ = companion(agent, "commands.max_step_m=0.5")
        team.send("altitude", altitudes_m={agent: 2.2})
        team.send("altitude", altitudes_m={"*": 0.9})
        assert codes(c, team) == ["step_too_large", "step_too_large"], agent
        team.send("altitude", altitudes_m={"*": 1.9})
        assert codes(c, team) == ["accepted"], agent
        assert c.state.mission_altitude_m == 1.9


def test_a_leader_and_a_follower_give_the_same_verdicts_from_the_ground() -> None:
    """Every gate measures from the leader's reference in force: before any goto, the take-off
    altitude, wherever the leader's body is (here still on the ground)."""
    verdicts = {}
    for agent in ("leader", "follower"):  # both take off to 1.6 m
        c, team, mocap = companion(agent, "commands.max_step_m=0.5")
        mocap.positions.update(leader=(0.0, 0.0, 0.05), follower=(0.0, 1.0, 0.05))
        got: list[str] = []
        for kind, fields in (
            ("goto", {"target_enu_m": (0.3, 0.0, 1.6)}),
            ("altitude", {"altitudes_m": {"*": 1.9}}),
            ("goto", {"target_enu_m": (0.3, 0.3, 1.9)}),
            ("goto", {"target_enu_m": (0.3, 0.3, 1.2)}),  # 0.7 m below the last target
        ):
            team.send(kind, **fields)
            got += codes(c, team)
        verdicts[agent] = got
    assert verdicts["leader"] == ["accepted"] * 3 + ["step_too_large"]
    assert verdicts["follower"] == verdicts["leader"]


def test_a_first_goto_at_the_step_limit_gets_the_same_verdict_wherever_mocap_sees_the_leader():
    """In flight the first goto is measured from the leader's reference (its own, and as it
    publishes it): not from its mocap body, which each agent reads at another moment. Here
    the follower sees the leader 1 mm behind; measured from the body, the follower would
    reject a goto 0.5 m away that the leader accepts."""
    hover = (0.0, 0.0, 1.6)
    verdicts = {}
    for agent, seen in (("leader", hover), ("follower", (-0.001, 0.0, 1.6))):
        c, team, mocap = companion(agent, "commands.max_step_m=0.5")
        mocap.positions.update(leader=seen, follower=(0.0, 1.0, 1.6))
        if agent == "leader":
            c.state.reference_enu_m = hover
        else:
            team.states.append(AgentState("leader", 7, time.time(), "leader", "active", "ok",
                                          seen, (0.0, 0.0, 0.0), (0.0, 0.0, 14.7), hover))
        team.send("goto", target_enu_m=(0.5, 0.0, 1.6))
        verdicts[agent] = codes(c, team)
    assert verdicts == {"leader": ["accepted"], "follower": ["accepted"]}


def reference_speeds(c: Companion, ticks: int) -> tuple[float, float]:
    """Fly `ticks` control ticks, the vehicle still: the horizontal and vertical speed of the
    reference over them (m/s)."""
    c._update_velocity(c.mocap.latest(c.cfg.vehicle.id))
    flying = Decision(Phase.ACTIVE, "fly", "mission", None, False, frozenset(), "ok", ())
    start = c.state.reference_enu_m or c.state.filter.position_enu_m
    last = c.state.last_inputs
    t0 = 0.0 if last is None else last.time_s  # the controller's clock only goes forward
    for k in range(1, ticks + 1):
        assert c._control(flying, (0.0, 0.0, 0.0), {}, t0 + k * 0.01) is not None
    end = c.state.reference_enu_m
    assert end is not None
    duration_s = ticks / c.cfg.control.rate_hz
    return (
        ((end[0] - start[0]) ** 2 + (end[1] - start[1]) ** 2) ** 0.5 / duration_s,
        abs(end[2] - start[2]) / duration_s,
    )


def test_a_goto_speed_caps_the_leaders_horizontal_reference_speed_until_the_next_goto():
    c, team, mocap = companion("leader")  # reference_speed_mps 0.3, climb_speed_mps 0.3
    mocap.positions["leader"] = (0.0, 0.0, 1.6)
    team.send("goto", target_enu_m=(1.0, 0.0, 2.0), speed_mps=0.1)
    assert codes(c, team) == ["accepted"]
    h, v = reference_speeds(c, 50)
    assert abs(h - 0.1) < 1e-9 and abs(v - 0.3) < 1e-9  # the climb keeps its speed
    team.send("altitude", altitudes_m={"leader": 2.0})
    team.send("hold")
    assert codes(c, team) == ["accepted", "accepted"]
    assert c.state.ramp.max_horizontal_speed_m_s == 0.1
    for fields, speed in (({"speed_mps": 0.8}, 0.3), ({}, 0.3), ({"speed_mps": 0.2}, 0.2)):
        team.send("goto", target_enu_m=(-0.5, 0.0, 2.0), **fields)  # type: ignore[arg-type]  # none is `sender`
        assert codes(c, team) == ["accepted"], fields
        assert abs(reference_speeds(c, 20)[0] - speed) < 1e-9, fields


def test_a_follower_keeps_its_reference_and_speed_on_a_goto():
    c, team, mocap = companion("follower")
    mocap.positions.update(leader=(0.0, 0.0, 1.6), follower=(0.0, 1.0, 1.6))
    team.send("goto", target_enu_m=(1.0, 0.0, 2.0), speed_mps=0.1)
    assert codes(c, team) == ["accepted"]  # measured from the leader's body
    assert c.state.ramp is c.ramp and c.state.mission_altitude_m == 1.6
    h, _ = reference_speeds(c, 10)
    assert h == 0.0  # held over its take-off point



def test_a_follower_is_watched_against_the_geofence_grown_by_the_spacing_in_force():
    """The gate bounds the leader's targets by the fence; a follower flies the spacing away from
    the leader, so its own-position watch allows that much more, horizontally."""
    leader, _, _ = companion("leader")
    assert leader.watch_fence == leader.cfg.commands.geofence
    follower, team, mocap = companion("follower")
    mocap.positions.update(leader=(0.0, 0.0, 1.6), follower=(0.0, 1.0, 1.6))
    assert follower.watch_fence.min_enu_m == (-4.0, -4.0, 0.0)  # ±3 m fence, 1 m spacing
    assert follower.watch_fence.max_enu_m == (4.0, 4.0, 2.5)
    team.send("spacing", spacing_m=1.5)
    assert codes(follower, team) == ["accepted"]
    assert follower.watch_fence.max_enu_m == (4.5, 4.5, 2.5)


def test_a_formation_team_rejects_spacing_and_a_followers_altitude_which_change_nothing():
    """The formation's followers hold offsets from the leader: a spacing (leader_follower's d)
    or a follower's own altitude would be accepted and flown as before."""
    formation = (
        'control.objective.kind="formation"',
        "control.objective.offsets_enu_m={follower=[0.0, 1.0, 0.0]}",
    )
    for agent, other in (("leader", "follower"), ("follower", "leader")):
        c, team, _ = companion(agent, *formation, f'mocap.neighbours=["{other}"]')
        team.send("spacing", spacing_m=1.2)
        team.send("altitude", altitudes_m={"follower": 1.4})
        team.send("altitude", altitudes_m={"*": 1.4})
        assert codes(c, team) == ["not_applicable", "not_applicable", "accepted"], agent


def test_a_formation_follower_is_watched_against_the_geofence_grown_by_its_own_offset():
    """A formation follower flies at its offset from the leader, not at the (unused) spacing:
    with 2.5 m of offset behind a leader sent to the fence's edge, a fence grown by the
    configured spacing (1 m) would land the team on an accepted goto."""
    c, _, _ = companion(
        "follower", 'control.objective.kind="formation"',
        "control.objective.offsets_enu_m={follower=[-2.0, 1.5, 0.4]}",
    )
    assert c.watch_fence.min_enu_m == (-5.5, -5.5, 0.0)  # ±3 m fence, hypot(2.0, 1.5) = 2.5
    assert c.watch_fence.max_enu_m == (5.5, 5.5, 2.9)


def test_an_altitude_for_an_agent_not_in_the_team_is_rejected_by_every_agent() -> None:
    for agent in ("leader", "follower"):
        c, team, _ = companion(agent)
        team.send("altitude", altitudes_m={"leader": 1.5, "folower": 1.5})
        assert codes(c, team) == ["unknown_agent"], agent
        assert c.state.mission_altitude_m == 1.6  # the take-off altitude, unchanged


def test_a_landing_companion_rejects_a_goto_it_would_not_fly_and_takes_a_land() -> None:
    # A team landing on a fail-safe, or handed back, once answered "goto accepted" to the
    # operator, and the leader tool exited 0.
    for phase in (Phase.LANDING, Phase.HANDED_BACK):
        c, team, mocap = companion("leader")
        mocap.positions["leader"] = (0.0, -0.5, 1.2)
        c.state.supervisor = dataclasses.replace(c.state.supervisor, phase=phase)
        team.send("goto", target_enu_m=(0.5, -0.5, 1.6))
        team.send("altitude", altitudes_m={"*": 1.5})
        team.send("land")
        assert codes(c, team) == ["not_flying", "not_flying", "accepted"], phase
        assert c.state.goto_xy_m is None and c.state.mission_altitude_m == 1.6


def test_a_reference_is_rejected_while_a_teammate_is_not_on_the_bus_and_a_stop_taken() -> None:
    # The leader started first once took an altitude of 1.2 m its follower, started later,
    # never saw: they flew at 1.2 m and 1.6 m under the one bar.
    c, team, _ = companion("leader")
    team.alive = {"leader"}
    team.send("altitude", altitudes_m={"*": 1.2})
    team.send("goto", target_enu_m=(0.3, -0.5, 1.6))
    team.send("hold")
    assert codes(c, team) == ["teammate_absent", "teammate_absent", "accepted"]
    assert c.state.mission_altitude_m == 1.6 and c.state.goto_xy_m is None
    team.alive = {"leader", "follower"}
    team.send("altitude", altitudes_m={"*": 1.2})
    assert codes(c, team) == ["accepted"]
    assert c.state.mission_altitude_m == 1.2


def test_a_reference_from_an_operator_without_the_lease_is_rejected_and_its_land_taken() -> None:
    c, team, _ = companion("follower")
    team.leases_up = {Lease(1, "op"), Lease(2, "second")}
    team.send("altitude", sender="second", altitudes_m={"*": 1.2})
    team.send("altitude", altitudes_m={"*": 1.4})
    assert codes(c, team) == ["another_operator", "accepted"]
    assert c.state.mission_altitude_m == 1.4
    team.send("land", sender="second")
    assert codes(c, team) == ["accepted"]
