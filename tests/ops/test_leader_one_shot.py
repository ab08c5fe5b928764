"""A one-shot operator command over real zenoh sessions: every agent of the team gets it, also
when the agents come into view one after the other."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator

import pytest

from coop_fc.bus.command_check import CommandLimits, Geofence
from coop_fc.bus.command_gate import CommandGate
from coop_fc.bus.schema import EventKind, LeaderCommand, StatusEvent
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.ops import leader as ops
from coop_fc.ops.commander import _rejection
from tests.netutil import unique_team

pytestmark = pytest.mark.process

LIMITS = CommandLimits(Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 2.5)), max_step_m=2.0)


@contextlib.contextmanager
def agent(
    settings: BusSettings, agent_id: str, received: list[str], *, answers: bool = True,
    slow_s: float = 0.0, limits: CommandLimits = LIMITS,
) -> Iterator[None]:
    """One agent in a session of its own, as each companion is: its liveliness token and (if it
    `answers`) a command gate answering on its status key, reading its commands every 10 ms
    (or every `slow_s`)."""
    stop = threading.Event()
    with open_session(settings) as session:
        bus = TeamBus(session, settings.team, sender=agent_id)
        gate = CommandGate(bus.command_inbox().drain_raw, bus, agent_id, limits, leader_id="1")
        token = bus.declare_alive(agent_id)

        def answer() -> None:
            while answers and not stop.is_set():
                received.extend(f"{agent_id}:{c.kind}" for c in gate.poll(current_enu_m=None))
                stop.wait(slow_s or 0.01)

        thread = threading.Thread(target=answer, daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join(timeout=2.0)
            token.undeclare()


def test_a_one_shot_command_waits_for_an_agent_that_comes_into_view_after_the_first() -> None:
    # `wait_for_agents` once returned at the first agent seen: the other, found a moment later,
    # never got the command, and the verb still exited 0
    settings = BusSettings(team=unique_team("oneshot"))
    received: list[str] = []
    lines: list[str] = []
    with open_session(settings) as operator_s, agent(settings, "1", received):
        bus = TeamBus(operator_s, settings.team, sender="op")
        # the first agent is in view before the command is typed
        deadline = time.monotonic() + 5.0
        while bus.alive_agents(timeout_s=0.5) != ["1"]:
            assert time.monotonic() < deadline, "agent 1 never came into view"
        with contextlib.ExitStack() as stack:
            # agent 2 opens its session 0.3 s after the command starts waiting
            def second() -> None:
                stack.enter_context(agent(settings, "2", received))

            late = threading.Timer(0.3, second)
            late.start()
            code = ops.send_once(bus, ["hold"], wait_s=5.0, ack_timeout_s=1.0, out=lines.append)
            late.join()
    assert code == 0, lines
    assert [line.split(":")[0] for line in lines] == ["agent 1", "agent 2"]
    assert all("hold" in line for line in lines), lines
    assert sorted(received) == ["1:hold", "2:hold"]


def send_hold_with_agent_2_seen_late(
    monkeypatch: pytest.MonkeyPatch, *, answers: bool, slow_s: float = 0.0
) -> tuple[int, list[str], list[str]]:
    """`hold` to agents 1 and 2, agent 2 hidden from the operator's liveliness queries until
    agent 1 has the command (as an agent found after the wait is); the exit code, the lines
    printed and the commands the agents received."""
    settings = BusSettings(team=unique_team("oneshot"))
    received: list[str] = []
    lines: list[str] = []
    with (
        open_session(settings) as operator_s,
        agent(settings, "1", received),
        agent(settings, "2", received, answers=answers, slow_s=slow_s),
    ):
        bus = TeamBus(operator_s, settings.team, sender="op")
        deadline = time.monotonic() + 5.0
        while bus.alive_agents(timeout_s=0.5) != ["1", "2"]:
            assert time.monotonic() < deadline, "the agents never came into view"
        real_alive = bus.alive_agents

        def alive_agents(timeout_s: float = 1.0) -> list[str]:
            seen = real_alive(timeout_s)
            return seen if "1:hold" in received else [a for a in seen if a != "2"]

        monkeypatch.setattr(bus, "alive_agents", alive_agents)
        code = ops.send_once(bus, ["hold"], wait_s=5.0, ack_timeout_s=1.0, out=lines.append)
    return code, lines, received


def test_an_agent_seen_only_after_the_command_went_out_is_reported_and_fails_the_command(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # settling cannot rule out an agent found later still: then the operator is told (agent 2
    # gives no verdict: it did not get the command)
    code, lines, _ = send_hold_with_agent_2_seen_late(monkeypatch, answers=False)
    assert code == 1
    assert len(lines) == 2 and lines[0].startswith("agent 1: ") and "hold" in lines[0], lines
    assert lines[1] == ("agent 2: came into view after the command went out, and no verdict "
                        "came from it (send the command again)")


def test_the_verdict_of_an_agent_seen_after_the_command_went_out_is_awaited(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # it got the command all the same, and answers after the others: once reported as silent
    code, lines, received = send_hold_with_agent_2_seen_late(monkeypatch, answers=True, slow_s=0.6)
    assert code == 0, lines
    assert [line.split(":")[0] for line in lines] == ["agent 1", "agent 2"]
    assert sorted(received) == ["1:hold", "2:hold"]


def test_a_command_one_agent_rejects_and_another_takes_is_said_to_split_the_team() -> None:
    # The first rejection once ended the command: "refused: agent '2' rejected ...", with no
    # word of agent 1, which had accepted it and flew it.
    settings = BusSettings(team=unique_team("split"))
    received: list[str] = []
    lines: list[str] = []
    narrow = CommandLimits(LIMITS.geofence, max_step_m=2.0, max_spacing_m=1.2)
    with open_session(settings) as operator_s, agent(settings, "1", received), \
            agent(settings, "2", received, limits=narrow):
        bus = TeamBus(operator_s, settings.team, sender="op")
        code = ops.send_once(bus, ["spacing", "1.5"], wait_s=5.0, ack_timeout_s=1.0,
                             out=lines.append)
    assert code == 1, lines
    assert received == ["1:spacing"], lines  # sent once: a rejected command is not sent again
    assert lines == [
        "refused: agent '2' rejected spacing (seq 1): spacing 1.5 m is outside [0.3, 1.2] m "
        "[out_of_range]; agent 1 accepted it and flies it: the team is split (send a command "
        "every agent accepts, or land the team)"
    ]


def test_agents_rejecting_for_one_reason_are_named_in_one_sentence() -> None:
    settings = BusSettings(team=unique_team("alike"))
    received: list[str] = []
    lines: list[str] = []
    with open_session(settings) as operator_s, agent(settings, "1", received), \
            agent(settings, "2", received):
        bus = TeamBus(operator_s, settings.team, sender="op")
        code = ops.send_once(bus, ["spacing", "5"], wait_s=5.0, ack_timeout_s=1.0,
                             out=lines.append)
    assert code == 1 and received == []
    assert lines == ["refused: agent '1' rejected spacing (seq 1): spacing 5.0 m is outside "
                     "[0.3, 3.0] m [out_of_range], and so did agent '2'"]


def test_several_agents_are_named_as_agents_in_a_rejection() -> None:
    cmd = LeaderCommand("spacing", 4, 0.0, "op", spacing_m=1.5)

    def verdict(source: str, kind: EventKind) -> StatusEvent:
        return StatusEvent(source, 1, 0.0, kind, "out_of_range" if kind == "command_rejected"
                           else "ok", "spacing 1.5 m is outside [0.3, 1.2] m", 4, "op")

    verdicts = {"1": verdict("1", "command_rejected"), "2": verdict("2", "command_rejected"),
                "3": verdict("3", "command_rejected"), "4": verdict("4", "command_accepted"),
                "5": verdict("5", "command_accepted")}
    assert _rejection("spacing", cmd, verdicts, ("1", "2", "3", "4", "5", "6", "7")) == (
        "agent '1' rejected spacing (seq 4): spacing 1.5 m is outside [0.3, 1.2] m "
        "[out_of_range], and so did agents '2', '3'; agents 4, 5 accepted it and fly it: the "
        "team is split (send a command every agent accepts, or land the team); no verdict from "
        "agents 6, 7"
    )
    del verdicts["3"], verdicts["5"]
    assert _rejection("spacing", cmd, verdicts, ("1", "2", "4", "6")).endswith(
        "[out_of_range], and so did agent '2'; agent 4 accepted it and flies it: the team is "
        "split (send a command every agent accepts, or land the team); no verdict from agent 6"
    )
