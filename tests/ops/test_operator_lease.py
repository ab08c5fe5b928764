"""One operator at a time moves the team: two `coop-fc leader` processes and a companion's gate
over real zenoh sessions, and the mission runner started while another operator holds the
team's lease."""

from __future__ import annotations

import contextlib
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from coop_fc.adapters.team_link import TeamLink
from coop_fc.bus.command_check import CommandLimits, Geofence
from coop_fc.bus.command_gate import CommandGate
from coop_fc.bus.schema import StatusEvent
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.ops.lease import OperatorLease
from coop_fc.ops.mission import load_mission
from coop_fc.ops.process_group import COOP_FC
from coop_fc.ops.runner import MissionRunner
from tests.bus.polling import wait_for
from tests.netutil import unique_team
from tests.ops.fake_team import FakeTeam

pytestmark = pytest.mark.process

LIMITS = CommandLimits(Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 2.5)), max_step_m=2.0)


class _Companion:
    """Agent "1"'s side as a companion has it: its team link (alive token, the operators'
    leases) and its command gate, polled every 10 ms in a thread; every verdict kept."""

    def __init__(self, link: TeamLink) -> None:
        self.link = link
        self.verdicts: list[StatusEvent] = []
        self._gate = CommandGate(link.poll_commands, self, "1", LIMITS, leader_id="1",
                                 leases=link.leases)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def next_seq(self, stream: str) -> int:
        return self.link.next_seq(stream)

    def publish_status(self, event: StatusEvent) -> None:
        self.verdicts.append(event)
        self.link.publish_status(event)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._gate.poll(current_enu_m=(0.0, 0.0, 1.0))
            self._stop.wait(0.01)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def verdict_on(self, sender: str, seq: int) -> StatusEvent:
        """The verdict on `sender`'s command `seq`, once it has come."""
        return wait_for(lambda: next((v for v in self.verdicts if v.command_sender == sender
                                      and v.command_seq == seq), None))


@contextlib.contextmanager
def companion(settings: BusSettings) -> Iterator[_Companion]:
    with TeamLink(settings, "1") as link:
        link.announce()
        c = _Companion(link)
        try:
            yield c
        finally:
            c.stop()


def leader(team: str, *verb: str) -> subprocess.CompletedProcess[str]:
    """`coop-fc leader` for one command, run to its end."""
    return subprocess.run([*COOP_FC, "leader", "--team", team, *verb], capture_output=True,
                          text=True, timeout=60)


def test_a_second_operator_cannot_move_the_team_can_land_it_and_moves_it_once_the_first_exits(
) -> None:
    # Commands of two operators were both taken: an altitude of A's and one of B's could be
    # applied A-then-B by one companion and B-then-A by another, the team split under one load.
    settings = BusSettings(team=unique_team("lease"))
    team = settings.team
    with companion(settings) as agent:
        first = subprocess.Popen([*COOP_FC, "leader", "--team", team, "interactive"],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        try:
            assert first.stdout is not None and first.stdin is not None
            assert first.stdout.readline() == "commands:\n"  # said no other operator held it
            holder = wait_for(lambda: next(iter(agent.link.leases()), None), timeout_s=10.0)
            assert f"-{first.pid}-" in holder.sender  # its token names it
            with open_session(settings) as second_s:
                second = TeamBus(second_s, team, sender="second")
                with OperatorLease(second):
                    wait_for(lambda: len(agent.link.leases()) == 2)
                    # sent all the same, past the tool's own refusal: the companion rejects it
                    cmd = second.command("altitude", altitudes_m={"*": 1.5})
                    verdict = agent.verdict_on("second", cmd.seq)
                    assert verdict.code == "another_operator"
                    assert verdict.reason.startswith(
                        f"operator '{holder.sender}' holds the team's lease: ")
                    assert "send this altitude from" in verdict.reason
                    land = second.command("land")
                    assert agent.verdict_on("second", land.seq).code == "accepted"

                    # the one-shot command started second says so and sends no altitude: it
                    # once promised it would hold the lease once the first had exited, and
                    # exited at once
                    refused = leader(team, "altitude", "1.5")
                    assert refused.returncode == 1, refused
                    assert refused.stdout.splitlines() == [
                        f"refused: altitude not sent: operator '{holder.sender}' holds the lease "
                        f"of team '{team}', and the companions would refuse it [another_operator]"
                        "; send it from that operator, or again once no other operator of the "
                        "team is running (hold, land and abort are taken from any operator)"]
                    # a stop is taken from any operator: the lease is not its business
                    landing = leader(team, "land")
                    assert landing.returncode == 0, landing
                    assert len(landing.stdout.splitlines()) == 1, landing.stdout
                    assert landing.stdout.startswith("agent 1: land accepted")
                    said = [v.command_sender for v in agent.verdicts]
                    assert said.count(holder.sender) == 0 and len(said) == 3, said

                    first.stdin.write("quit\n")
                    first.stdin.flush()
                    assert first.wait(timeout=10) == 0
                    wait_for(lambda: agent.link.leases() and holder not in agent.link.leases())
                    cmd = second.command("altitude", altitudes_m={"*": 1.5})
                    assert agent.verdict_on("second", cmd.seq).code == "accepted"
            wait_for(lambda: not agent.link.leases())
            moved = leader(team, "altitude", "1.4")  # the only operator: it holds the lease
            assert moved.returncode == 0, moved
            assert moved.stdout.startswith("agent 1: altitude accepted"), moved.stdout
        finally:
            first.kill()
            first.wait()


def test_a_mission_started_while_another_operator_holds_the_lease_is_not_flown(
        tmp_path: Path) -> None:
    # and sends no abort: the team in the air is the other operator's
    path = tmp_path / "m.toml"
    path.write_text('schema_version = 1\nname = "second"\nagents = ["1", "2"]\nleader_id = "1"\n'
                    'start_timeout_s = 10.0\n[[steps]]\naction = "altitude"\n'
                    'altitudes_m = { "1" = 1.2, "2" = 1.1 }\nhold_s = 0.2\ntimeout_s = 5.0\n')
    team = unique_team("lease-mission")
    start = {"1": (0.0, 0.0, 1.0), "2": (0.0, 1.0, 1.0)}
    with (
        FakeTeam(team, start) as fake,
        open_session(BusSettings(team=team)) as first_s,
        open_session(BusSettings(team=team)) as second_s,
        OperatorLease(TeamBus(first_s, team, sender="first")),
    ):
        time.sleep(0.2)  # the second starts after it
        result = MissionRunner(load_mission(path), TeamBus(second_s, team, sender="second")).run()
    assert not result.success and result.steps_done == 0
    assert result.reason == (
        f"mission 'second' not flown: operator 'first' holds the lease of team '{team}': the "
        "companions take goto, spacing and altitude from it alone, and refuse them from this "
        "operator ('second') [another_operator]; start it again once that operator has exited "
        "(hold, land and abort are taken from any operator)")
    assert fake.received == []


def test_two_operators_see_the_one_started_first_hold_the_lease() -> None:
    # the earliest taken, whatever the senders' names: a newcomer's token, heard by some agents
    # and not yet by others, changes no one's holder
    team = unique_team("lease-order")
    with (
        open_session(BusSettings(team=team)) as a_s,
        open_session(BusSettings(team=team)) as b_s,
        OperatorLease(TeamBus(a_s, team, sender="zz-first")) as a,
        OperatorLease(TeamBus(b_s, team, sender="aa-second")) as b,
    ):
        wait_for(lambda: a.holder() == b.holder() == a.own)
        assert b.own.taken_ns > a.own.taken_ns and a.notice() is None
        assert a.refusal("goto") is None and b.refusal("land") is None
        assert b.refusal("goto") == (
            f"goto not sent: operator 'zz-first' holds the lease of team '{team}', and the "
            "companions would refuse it [another_operator]")
