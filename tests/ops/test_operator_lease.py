"""One operator at a time moves the team: two `coop-fc leader` processes and a companion's gate
over real zenoh sessions, and the mission runner started while another operator holds the
team's lease."""

from __future__ import annotations

import contextlib
import io
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from coop_fc.adapters.team_link import TeamLink
from coop_fc.bus.command_check import CommandLimits, Geofence, current_lease
from coop_fc.bus.command_gate import CommandGate
from coop_fc.bus.schema import StatusEvent
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.ops.leader import interactive
from coop_fc.ops.lease import OperatorLease
from coop_fc.ops.mission import load_mission
from coop_fc.ops.process_group import COOP_FC
from coop_fc.ops.runner import MissionRunner, Progress
from tests.bus.polling import wait_for
from tests.netutil import unique_team
from tests.ops.fake_team import FakeTeam

pytestmark = pytest.mark.process

LIMITS = CommandLimits(Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 2.5)), max_step_m=2.0)


class _Companion:
    """An agent's side as a companion has it: its team link (alive token, the operators'
    leases) and its command gate, polled every 10 ms in a thread; every verdict kept."""

    def __init__(self, link: TeamLink) -> None:
        self.link = link
        self.verdicts: list[StatusEvent] = []
        self._gate = CommandGate(link.poll_commands, self, link.agent_id, LIMITS, leader_id="1",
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
def companion(settings: BusSettings, agent: str = "1") -> Iterator[_Companion]:
    with TeamLink(settings, agent) as link:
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
        assert a.own is not None and b.own is not None
        assert b.own.taken_ns > a.own.taken_ns and a.notice() is None
        assert a.refusal("goto") is None and b.refusal("land") is None
        assert b.refusal("goto") == (
            f"goto not sent: operator 'zz-first' holds the lease of team '{team}', and the "
            "companions would refuse it [another_operator]")


S_NS = 1_000_000_000


def test_a_newcomer_whose_clock_is_behind_waits_in_line_and_is_told_who_holds_the_lease() -> None:
    # The order was the operators' clocks': a lab laptop 60 s behind, started while another
    # operator held the lease, took it at once and displaced the holder mid-mission.
    settings = BusSettings(team=unique_team("lease-clock"))
    team = settings.team
    with (
        companion(settings) as agent,
        open_session(settings) as a_s,
        open_session(settings) as b_s,
        open_session(settings) as c_s,
        contextlib.ExitStack() as first,
    ):
        a_bus, b_bus = TeamBus(a_s, team, sender="first"), TeamBus(b_s, team, sender="behind")
        c_bus = TeamBus(c_s, team, sender="further-behind")
        a = first.enter_context(OperatorLease(a_bus))
        a.settle()
        with OperatorLease(b_bus, wall_clock_ns=lambda: time.time_ns() - 60 * S_NS) as b:
            b.settle()  # then one further behind still, started after it
            with OperatorLease(c_bus, wall_clock_ns=lambda: time.time_ns() - 120 * S_NS) as c:
                assert b.holder() == c.holder() == a.holder() == a.own
                assert b.notice() == (
                    f"operator 'first' holds the lease of team '{team}': the companions take "
                    "goto, spacing and altitude from it alone, and refuse them from this "
                    "operator ('behind') [another_operator]; hold, land and abort are still "
                    "taken from here. This operator holds the lease once every operator started "
                    "before it has exited")
                refusal = b.one_shot_refusal("altitude")
                assert refusal is not None and refusal.startswith(
                    f"altitude not sent: operator 'first' holds the lease of team '{team}'")
                # the companion, whose clock need agree with no operator's, names it too
                wait_for(lambda: agent.link.leases() == {a.own, b.own, c.own})
                cmd = b_bus.command("altitude", altitudes_m={"*": 1.5})
                assert agent.verdict_on("behind", cmd.seq).reason.startswith(
                    "operator 'first' holds the team's lease: ")
                cmd = a_bus.command("altitude", altitudes_m={"*": 1.4})
                assert agent.verdict_on("first", cmd.seq).code == "accepted"

                first.close()  # the holder exits: the one started next holds the lease
                wait_for(lambda: b.holder() == c.holder() == b.own)
                wait_for(lambda: agent.link.leases() == {b.own, c.own})
                cmd = b_bus.command("altitude", altitudes_m={"*": 1.3})
                assert agent.verdict_on("behind", cmd.seq).code == "accepted"
                cmd = c_bus.command("altitude", altitudes_m={"*": 1.2})
                assert agent.verdict_on("further-behind", cmd.seq).reason.startswith(
                    "operator 'behind' holds the team's lease: ")


def test_operators_started_at_the_same_moment_are_ordered_alike_by_every_companion() -> None:
    # neither has heard the other's token when it declares its own: their places, here alike
    # (the same clock), and the sender tie-break order them, the same for everyone
    settings = BusSettings(team=unique_team("lease-tie"))
    team = settings.team
    same_ns = time.time_ns()
    with (
        companion(settings, "1") as one,
        companion(settings, "2") as two,
        open_session(settings) as a_s,
        open_session(settings) as b_s,
        OperatorLease(TeamBus(a_s, team, sender="zz-a"), wall_clock_ns=lambda: same_ns) as a,
        OperatorLease(TeamBus(b_s, team, sender="aa-b"), wall_clock_ns=lambda: same_ns) as b,
    ):
        holder = a.holder()
        assert holder in (a.own, b.own) and b.holder() == holder
        wait_for(lambda: one.link.leases() == two.link.leases() == {a.own, b.own})
        assert current_lease(one.link.leases()) == current_lease(two.link.leases()) == holder
        assert [lease.refusal("goto") is None for lease in (a, b)].count(True) == 1


LEASE_TIMEOUT_S = 1.0  # short, for a quick test: renewed every 0.2 s, held on to for 0.8 s


@contextlib.contextmanager
def stoppable_renewals(bus: TeamBus, monkeypatch: pytest.MonkeyPatch) -> Iterator[threading.Event]:
    """`bus`'s lease renewals, held up in the sending while the event is cleared, as the
    process's stop (SIGSTOP, a computer suspended) holds them up; let go at the end, so that
    the lease's close never waits on one."""
    running = threading.Event()
    running.set()
    renew = bus.renew_lease

    def held_up(taken_ns: int) -> None:
        running.wait()
        renew(taken_ns)

    monkeypatch.setattr(bus, "renew_lease", held_up)
    try:
        yield running
    finally:
        running.set()


def test_a_frozen_holder_is_replaced_after_the_lease_timeout_not_before_and_finds_it_lost(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # A holder whose process stopped (SIGSTOP, a laptop suspended) kept its token, and so the
    # lease, for the bus's 10 s session lease: no other operator could move the team.
    settings = BusSettings(team=unique_team("lease-frozen"), lease_timeout_s=LEASE_TIMEOUT_S)
    team = settings.team
    with (
        companion(settings, "1") as one,
        companion(settings, "2") as two,
        open_session(settings) as a_s,
        open_session(settings) as b_s,
    ):
        team_of_two = (one, two)
        a_bus = TeamBus(a_s, team, sender="first", lease_timeout_s=LEASE_TIMEOUT_S)
        b_bus = TeamBus(b_s, team, sender="second", lease_timeout_s=LEASE_TIMEOUT_S)

        def verdicts(sender: str, seq: int) -> list[str]:
            return [c.verdict_on(sender, seq).code for c in team_of_two]

        def reasons(sender: str, seq: int) -> set[str]:
            return {c.verdict_on(sender, seq).reason for c in team_of_two}

        with (
            OperatorLease(a_bus) as a,
            stoppable_renewals(a_bus, monkeypatch) as running,  # cleared: the first stops
        ):
            time.sleep(0.05)  # the second starts after it
            with OperatorLease(b_bus) as b:
                wait_for(lambda: all(c.link.leases() == {a.own, b.own} for c in team_of_two))
                b.settle()
                assert b.holder() == a.own

                running.clear()  # a stop shorter than the lease lasts changes nothing
                time.sleep(0.3)
                running.set()
                time.sleep(0.3)
                assert a.lost() is None and b.holder() == a.own
                cmd = a_bus.command("altitude", altitudes_m={"*": 1.5})
                assert verdicts("first", cmd.seq) == ["accepted", "accepted"]

                running.clear()  # the holder's process stops for longer
                stopped_s = time.monotonic()
                assert a.refusal("altitude") is None  # not yet: its last renewal is recent
                cmd = a_bus.command("altitude", altitudes_m={"*": 1.4})
                assert verdicts("first", cmd.seq) == ["accepted", "accepted"]
                cmd = b_bus.command("altitude", altitudes_m={"*": 1.3})
                assert verdicts("second", cmd.seq) == ["another_operator"] * 2
                assert all(r.startswith("operator 'first' holds the team's lease")
                           for r in reasons("second", cmd.seq))

                wait_for(lambda: b.holder() == b.own, timeout_s=5.0)
                waited_s = time.monotonic() - stopped_s
                # its last renewal went at most a period before it stopped; the second takes
                # the lease a period after the companions' timeout: not before the timeout,
                # and well before the bus's 10 s
                assert LEASE_TIMEOUT_S <= waited_s < LEASE_TIMEOUT_S + 1.0, waited_s
                assert all(c.link.leases() == {b.own} for c in team_of_two)
                cmd = b_bus.command("altitude", altitudes_m={"*": 1.3})
                assert verdicts("second", cmd.seq) == ["accepted", "accepted"]

                # the first finds out, says so and sends nothing more; sent all the same, its
                # altitude is refused by every companion, naming the new holder
                refusal = a.refusal("altitude")
                assert refusal is not None and refusal.startswith(
                    f"altitude not sent: this operator ('first') lost the lease of team "
                    f"'{team}': it was not renewed for ")
                assert "within bus.lease_timeout_s (1 s) as gone" in refusal
                assert a.refusal("land") is None  # a stop is still sent
                cmd = a_bus.command("altitude", altitudes_m={"*": 1.6})
                assert verdicts("first", cmd.seq) == ["another_operator"] * 2
                assert all(r.startswith("operator 'second' holds the team's lease")
                           for r in reasons("first", cmd.seq))

                running.set()  # its process resumes: its late renewal gives it nothing back
                time.sleep(3 * LEASE_TIMEOUT_S / 5)
                assert all(c.link.leases() == {b.own} for c in team_of_two)
                assert a.holder() == b.holder() == b.own
                assert a.lost() is not None


def test_a_mission_runner_stopped_for_longer_than_its_lease_flies_no_step_more_nor_aborts(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # its next goto, spacing or altitude would be refused, and its abort would land a team
    # that may be another operator's by now
    path = tmp_path / "m.toml"
    path.write_text('schema_version = 1\nname = "stopped"\nagents = ["1", "2"]\nleader_id = "1"\n'
                    'start_timeout_s = 10.0\n[[steps]]\naction = "hold"\nhold_s = 2.0\n'
                    'timeout_s = 5.0\n[[steps]]\naction = "altitude"\n'
                    'altitudes_m = { "1" = 1.2, "2" = 1.1 }\nhold_s = 0.2\ntimeout_s = 5.0\n')
    team = unique_team("lease-stopped")
    stop = threading.Event()

    def stop_in_the_hold(progress: Progress) -> None:  # the runner's process stops 1.2 s
        if progress.phase.startswith("step 1/2") and not stop.is_set():
            stop.set()
            running.clear()
            threading.Timer(1.2, running.set).start()

    with (
        FakeTeam(team, {"1": (0.0, 0.0, 1.0), "2": (0.0, 1.0, 1.0)}) as fake,
        open_session(BusSettings(team=team)) as session,
    ):
        bus = TeamBus(session, team, sender="runner", lease_timeout_s=LEASE_TIMEOUT_S)
        with stoppable_renewals(bus, monkeypatch) as running:
            result = MissionRunner(load_mission(path), bus, on_progress=stop_in_the_hold).run()
    assert not result.success and result.steps_done == 1
    assert result.reason.startswith(
        f"mission 'stopped' stopped before its altitude: this operator ('runner') lost the "
        f"lease of team '{team}': it was not renewed for ")
    assert result.reason.endswith(
        "; no abort is sent, as the team may be another operator's now (land it from the "
        "operator that holds the lease, or from here: land and abort are taken from any "
        "operator)")
    assert sorted(fake.received) == ["1:hold", "2:hold"]


def test_the_prompt_says_once_that_it_lost_the_lease_and_status_says_so_after(
        monkeypatch: pytest.MonkeyPatch) -> None:
    team = unique_team("lease-prompt")

    class Typed:
        """The operator's lines; the process stops (for longer than the lease lasts) while
        the prompt waits for the second."""

        def __init__(self) -> None:
            self.lines = ["status\n", "status\n", "hold\n"]

        def readline(self) -> str:
            if len(self.lines) == 2:
                running.clear()
                time.sleep(1.2)
                running.set()
            return self.lines.pop(0) if self.lines else ""

    said: list[str] = []
    with open_session(BusSettings(team=team)) as session:
        bus = TeamBus(session, team, sender="prompt", lease_timeout_s=LEASE_TIMEOUT_S)
        with stoppable_renewals(bus, monkeypatch) as running:
            typed = Typed()
            assert interactive(bus, stdin=typed, out=said.append, ack_timeout_s=0.2) == 0  # type: ignore[arg-type]
    leases = [line for line in said if line.startswith("lease of team")]
    assert leases[0].startswith(f"lease of team '{team}': held by this operator ('prompt')")
    lost = [line for line in said if line.startswith("this operator ('prompt') lost the lease")]
    assert len(lost) == 1, said  # said once, on the line after it was found out
    assert lost[0].endswith("; no goto, spacing or altitude is sent from here again (start the "
                            "operator again to take a lease anew); hold, land and abort are "
                            "still taken from here")
    assert leases[1] == f"lease of team '{team}': no operator holds it now; {lost[0]}"


def test_the_prompt_at_a_terminal_says_it_lost_the_lease_as_it_waits(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # said only on the line after it was found out: an operator watching the prompt, its
    # computer back from a suspension, went on believing it held the team
    from coop_fc.ops.leader import ERASE_LINE, PROMPT

    team = unique_team("lease-wait")
    screen: list[str] = []
    with open_session(BusSettings(team=team)) as session:
        bus = TeamBus(session, team, sender="prompt", lease_timeout_s=LEASE_TIMEOUT_S)
        with stoppable_renewals(bus, monkeypatch) as running:
            deadline = time.monotonic() + 10.0

            def typed(timeout_s: float) -> bool:
                """No line typed: the renewals stop as the prompt first waits, and a line
                (the end of the input) comes once the loss and the prompt after it are out,
                the process going on (the held renewal let go)."""
                time.sleep(0.01)
                shown = any(line.startswith("this operator ('prompt') lost the lease")
                            for line in screen) and screen[-1] == PROMPT
                if shown or time.monotonic() > deadline:
                    running.set()
                    return True
                running.clear()
                return False

            assert interactive(bus, stdin=io.StringIO(""), out=screen.append,
                               ack_timeout_s=0.2, prompt=screen.append, typed=typed) == 0
    lost = [k for k, line in enumerate(screen)
            if line.startswith("this operator ('prompt') lost the lease")]
    assert len(lost) == 1, screen
    assert screen[lost[0] - 1] == ERASE_LINE and screen[lost[0] + 1] == PROMPT
