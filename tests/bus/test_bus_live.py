"""Real zenoh sessions: commands checked and verdicts published; authentication enforced."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from coop_fc.adapters.team_link import TeamLink
from coop_fc.bus import keys
from coop_fc.bus.command_check import CommandLimits, Geofence
from coop_fc.bus.command_gate import CommandGate
from coop_fc.bus.schema import AgentState, LeaderCommand, StatusEvent, replace
from coop_fc.bus.session import AuthSettings, BusError, BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from tests.bus.polling import wait_for
from tests.netutil import free_tcp_port, unique_team

pytestmark = pytest.mark.process

LIMITS = CommandLimits(Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 2.5)), max_step_m=2.0)


def test_companion_gate_rejects_and_reports_on_its_status_key() -> None:
    settings = BusSettings(team=unique_team("gate"))
    with open_session(settings) as companion_s, open_session(settings) as leader_s:
        companion = TeamBus(companion_s, settings.team)
        leader = TeamBus(leader_s, settings.team, sender="op")
        gate = CommandGate(companion.command_inbox().drain_raw, companion, "1", LIMITS,
                           leader_id="1")
        events = leader.status_inbox()
        accepted: list[LeaderCommand] = []

        def poll_gate() -> list[LeaderCommand]:
            accepted.extend(gate.poll(current_enu_m=(0.0, 0.0, 1.0)))
            return accepted

        # discovery takes a moment: repeat a valid hold until the companion hears one
        wait_for(lambda: leader.command("hold") and poll_gate())
        leader.command("goto", target_enu_m=(0.0, 9.0, 1.0))           # outside the fence
        leader.command("goto", target_enu_m=(1.0, 0.0, 1.2))           # fine
        key = f"coop/{settings.team}/leader/cmd"
        leader.publish_raw(key, b'{"schema_version": 4}')
        nan_spacing = (b'{"type":"leader_command","schema_version":1,"seq":99,"stamp_s":%f,'
                       b'"sender":"op","kind":"spacing","spacing_m":NaN}' % time.time())
        leader.publish_raw(key, nan_spacing)
        received: list[StatusEvent] = []

        def poll_events() -> bool:
            poll_gate()
            received.extend(e for e in events.drain() if isinstance(e, StatusEvent))
            return sum(e.kind == "command_rejected" for e in received) >= 3

        wait_for(poll_events)
        rejected = [e for e in received if e.kind == "command_rejected"]
        assert [e.code for e in rejected] == ["outside_geofence", "unknown_version", "non_finite"]
        assert rejected[0].source == "1" and rejected[0].command_sender == "op"
        assert "outside the geofence" in rejected[0].reason
        assert [c.kind for c in accepted][-1] == "goto"
        assert accepted[-1].target_enu_m == (1.0, 0.0, 1.2)
        assert gate.state.target_enu_m == (1.0, 0.0, 1.2)


def _auth(tmp: Path, user: str, password: str, dictionary: bool) -> AuthSettings:
    secret = tmp / f"{user}-{password}.secret"
    secret.write_text(password + "\n")
    table = tmp / "users.txt"
    table.write_text("companion:c-pass\noperator:o-pass\n")
    return AuthSettings(user=user, password_file=str(secret),
                        dictionary_file=str(table) if dictionary else "")


def test_router_with_authentication_refuses_a_session_without_credentials(
        tmp_path: Path) -> None:
    team = unique_team("auth")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = BusSettings(team=team, mode="router", listen=(endpoint,), multicast_scouting=False,
                         auth=_auth(tmp_path, "companion", "c-pass", dictionary=True))

    def client(auth: AuthSettings | None) -> BusSettings:
        return BusSettings(team=team, mode="client", listen=(), connect=(endpoint,),
                           connect_timeout_s=1.0, auth=auth)

    with open_session(router), \
            open_session(client(_auth(tmp_path, "companion", "c-pass", False))) as comp_s, \
            open_session(client(_auth(tmp_path, "operator", "o-pass", False))) as op_s:
        inbox = TeamBus(comp_s, team).command_inbox()
        operator = TeamBus(op_s, team)
        got = wait_for(lambda: operator.command("hold") and inbox.drain())
        assert got[0].kind == "hold"

        with pytest.raises(BusError, match="cannot open a zenoh client session") as refused, \
                open_session(client(None)):
            pass
        assert ".rs:" not in str(refused.value)  # not the zenoh build's source line
        with pytest.raises(BusError, match="cannot open a zenoh client session"), \
                open_session(client(_auth(tmp_path, "operator", "wrong", False))):
            pass


def test_authenticated_peers_do_not_hear_an_unauthenticated_peer(tmp_path: Path) -> None:
    team = unique_team("peerauth")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    companion = BusSettings(team=team, listen=(endpoint,), multicast_scouting=False,
                            auth=_auth(tmp_path, "companion", "c-pass", dictionary=True))
    operator = BusSettings(team=team, listen=(), connect=(endpoint,), multicast_scouting=False,
                           auth=_auth(tmp_path, "operator", "o-pass", dictionary=True))
    intruder = BusSettings(team=team, listen=(), connect=(endpoint,), multicast_scouting=False,
                           connect_timeout_s=1.0)
    with open_session(companion) as comp_s, open_session(operator) as op_s:
        inbox = TeamBus(comp_s, team).command_inbox()
        wait_for(lambda: TeamBus(op_s, team).command("hold") and inbox.drain())
        time.sleep(0.2)
        inbox.drain()
        with open_session(intruder) as bad_s:
            bad = TeamBus(bad_s, team)
            assert bad_s.info.peers_zid() == []
            for _ in range(10):
                bad.command("abort")
                time.sleep(0.05)
        time.sleep(0.3)
        heard = inbox.drain()
        assert [c for c in heard if isinstance(c, LeaderCommand) and c.kind == "abort"] == []


def test_a_companion_hears_its_teammates_states_but_not_its_own() -> None:
    """The team link subscribes to every agent's state but leaves out its own publications (a
    local session would hand them back, to be decoded again every tick)."""
    settings = BusSettings(team=unique_team("states"))

    def state(agent: str, seq: int) -> AgentState:
        return AgentState(agent_id=agent, seq=seq, stamp_s=time.time(), role="follower",
                          mode="active", health="ok", position_enu_m=(0.0, 0.0, 1.0),
                          velocity_enu_mps=(0.0, 0.0, 0.0), force_enu_n=(0.0, 0.0, 15.0))

    with TeamLink(settings, "leader") as leader, TeamLink(settings, "follower") as follower:
        leader.announce()
        follower.announce()
        wait_for(lambda: "follower" in leader.poll_alive() and "leader" in follower.poll_alive())
        heard: list[AgentState] = []
        for seq in range(5):
            leader.publish_state(state("leader", seq))
            follower.publish_state(state("follower", seq))
            time.sleep(0.05)
            heard.extend(follower.poll_states())
        heard.extend(wait_for(follower.poll_states, 1.0) if len(heard) < 5 else [])
        own = leader.poll_states()
    assert {s.agent_id for s in heard} == {"leader"} and len(heard) == 5
    assert {s.agent_id for s in own} == {"follower"}


def test_a_team_link_hands_on_each_senders_first_undecodable_state_only() -> None:
    """Each sender's first state that does not decode is handed to the companion with its
    code, the later ones of that sender only counted; a good state still comes."""
    settings = BusSettings(team=unique_team("badstates"))
    said: list[tuple[str, str]] = []
    good = AgentState("left", 1, time.time(), "follower", "active", "ok", (0.0, 0.0, 1.0),
                      (0.0, 0.0, 0.0), (0.0, 0.0, 15.0))
    with TeamLink(settings, "leader") as link, open_session(settings) as other_s:
        link.say_undecodable_states(lambda sender, e: said.append((sender, e.code)))
        other = TeamBus(other_s, settings.team)
        wait_for(lambda: other.publish_state(good) or link.poll_states())  # the peers found
        for _ in range(3):
            other.publish_raw(keys.agent_state(settings.team, "left"), b'{"schema_version": 4}')
            other.publish_raw(keys.agent_state(settings.team, "right"), b"{not json")
        last = replace(good, seq=2)
        other.publish_state(last)  # after them: its arrival tells they have come
        heard: list[AgentState] = []
        wait_for(lambda: heard.extend(link.poll_states()) or last in heard, 2.0)
    assert said == [("left", "unknown_version"), ("right", "malformed")]


def test_a_team_link_opened_after_an_agents_first_sees_its_claim() -> None:
    """A link alone with its id sees no other claim once the settle time has passed; its claim,
    held on after it announces, is seen by a second link for that id, not by one for another
    id (which sees the first's alive token only)."""
    settings = BusSettings(team=unique_team("dup"))
    with TeamLink(settings, "leader") as first:
        assert not first.others_claim(0.3)
        first.announce()
        with TeamLink(settings, "leader") as second, TeamLink(settings, "follower") as other:
            assert second.others_claim(2.0)
            assert not other.others_claim(0.3)
            assert wait_for(other.poll_alive) == {"leader"}


def test_a_claim_withdrawn_while_a_link_settles_is_no_claim() -> None:
    """A companion for the same id that exits (its session closed, its claim deleted) while
    another settles leaves no claim: the one settling goes on rather than refusing."""
    settings = BusSettings(team=unique_team("dup"))
    with TeamLink(settings, "leader") as second:
        with TeamLink(settings, "leader"):
            time.sleep(0.3)  # its claim reaches the second link
        assert not second.others_claim(2.0)


def test_team_links_for_one_agent_opened_together_both_see_the_others_claim() -> None:
    """The claim is up from the link's opening, before either checks or announces: two
    companions for one vehicle started together both refuse, neither flies unseen by the
    other; a claim is no alive token."""
    settings = BusSettings(team=unique_team("dup"))
    with (
        TeamLink(settings, "leader") as first,
        TeamLink(settings, "leader") as second,
        TeamLink(settings, "follower") as other,
    ):
        assert first.others_claim(2.0) and second.others_claim(2.0)
        assert not other.others_claim(0.3)
        assert other.poll_alive() == set()
