"""The commander's words on a command not every agent took, with a stand-in bus whose agents
answer as told: one agent or several named, each in its number."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest

from coop_fc.bus.schema import LeaderCommand, StatusEvent
from coop_fc.ops.commander import Commander, CommandError

REASON = "spacing 5.0 m is outside [0.3, 3.0] m"


class _Bus:
    """Commands go to agents that answer at once: `verdicts[agent]` is "accepted",
    "rejected" or absent (silent)."""

    team = "t"
    sender = "op"

    def __init__(self, verdicts: dict[str, str]) -> None:
        self.verdicts = verdicts
        self._seq = 0
        self._pending: list[StatusEvent] = []

    def command(self, kind: Any, **fields: Any) -> LeaderCommand:
        self._seq += 1
        cmd = LeaderCommand(kind, self._seq, time.time(), self.sender, **fields)
        for agent, verdict in self.verdicts.items():
            self._pending.append(StatusEvent(
                agent, self._seq, time.time(), f"command_{verdict}",  # type: ignore[arg-type]
                "accepted" if verdict == "accepted" else "out_of_range",
                "spacing accepted" if verdict == "accepted" else REASON,
                command_seq=cmd.seq, command_sender=cmd.sender))
        return cmd

    def status_inbox(self) -> _Bus:
        return self

    def drain(self) -> list[StatusEvent]:
        drained, self._pending = self._pending, []
        return drained

    def close(self) -> None:
        pass


def _refusal(verdicts: dict[str, str], agents: list[str], kind: str = "spacing") -> str:
    commander = Commander(_Bus(verdicts), ack_timeout_s=0.05, poll_s=0.001)  # type: ignore[arg-type]
    fields = {"spacing_m": 5.0} if kind == "spacing" else {}
    with pytest.raises(CommandError) as refused:
        commander.send(kind, fields, agents)
    return str(refused.value)


SPLIT = "the team is split (send a command every agent accepts, or land the team)"
Said = Callable[[dict[str, str], list[str]], str]


@pytest.mark.parametrize(("verdicts", "said"), [
    ({"1": "rejected", "2": "rejected", "3": "accepted"},
     f"agent '1' rejected spacing (seq 1): {REASON} [out_of_range], and so did agent '2'; "
     f"agent 3 accepted it and flies it: {SPLIT}"),
    # once "and so did agent 'b', 'c'; agent d, e accepted it and flies it"
    ({"a": "rejected", "b": "rejected", "c": "rejected", "d": "accepted", "e": "accepted"},
     f"agent 'a' rejected spacing (seq 1): {REASON} [out_of_range], and so did agents 'b', 'c'; "
     f"agents d, e accepted it and fly it: {SPLIT}"),
])
def test_the_agents_rejecting_and_those_flying_a_command_are_named_in_their_number(
        verdicts: dict[str, str], said: str) -> None:
    assert _refusal(verdicts, sorted(verdicts)) == said


@pytest.mark.parametrize(("silent", "said"), [
    (["2"], "no verdict from agent 2"),
    (["2", "3"], "no verdict from agents 2, 3"),  # once "from agent 2, 3"
])
def test_the_agents_silent_on_a_rejected_command_are_named_in_their_number(
        silent: list[str], said: str) -> None:
    assert _refusal({"1": "rejected"}, ["1", *silent]) == (
        f"agent '1' rejected spacing (seq 1): {REASON} [out_of_range]; {said}")


@pytest.mark.parametrize(("silent", "said"), [
    (["1"], "agent 1"),
    (["1", "2"], "agents 1, 2"),  # once "agent(s) 1, 2", also for one
])
def test_the_agents_that_never_answered_are_named_in_their_number(
        silent: list[str], said: str) -> None:
    assert _refusal({}, silent, kind="hold") == (
        f"no acknowledgement of hold from {said} after 3 attempts of 0.05 s")
