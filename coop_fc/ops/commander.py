"""Send a leader command and collect every agent's verdict (accepted / rejected, with reason).

A command not every agent has answered within `ack_timeout_s` is sent again with a new sequence
number (a lost sample on a lossy link); after `retries` attempts, or on any rejection,
`CommandError` carries the readable reason. A rejection is said once every agent has answered
(or the attempt is over), with the agents that accepted the command and fly it: the team is
then split. With the operator's lease, a goto, spacing or altitude is not sent at all while
another operator holds the team's lease (the companions would refuse it).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

from coop_fc.bus.schema import LeaderCommand, StatusEvent
from coop_fc.bus.team_bus import TeamBus
from coop_fc.bus.text import agree, named
from coop_fc.ops.lease import OperatorLease


class CommandError(RuntimeError):
    """A command was rejected or not acknowledged; the message says by whom and why."""


class Commander:
    """Leader-side command sender over a TeamBus, reading the agents' status keys; `lease` is
    the operator's lease (None: commands are sent whoever holds the team's)."""

    def __init__(
        self,
        bus: TeamBus,
        *,
        ack_timeout_s: float = 1.0,
        retries: int = 3,
        on_wait: Callable[[str], None] | None = None,
        poll_s: float = 0.02,
        clock: Callable[[], float] = time.monotonic,
        lease: OperatorLease | None = None,
    ) -> None:
        self.bus = bus
        self.lease = lease
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self.events: list[StatusEvent] = []
        self._on_wait = on_wait
        self._poll_s = poll_s
        self._clock = clock
        self._inbox = bus.status_inbox()

    def poll(self) -> list[StatusEvent]:
        """Status events received since the last poll (also appended to `events`)."""
        new = [e for e in self._inbox.drain() if isinstance(e, StatusEvent)]
        self.events.extend(new)
        return new

    def send(
        self, kind: str, fields: dict[str, Any], agents: Iterable[str]
    ) -> tuple[LeaderCommand, dict[str, StatusEvent]]:
        """Send until every agent in `agents` has accepted; return the command and verdicts."""
        expected = tuple(agents)
        if not expected:
            raise CommandError("no agent to command (none is alive on the bus)")
        refusal = None if self.lease is None else self.lease.refusal(kind)
        if refusal is not None:
            raise CommandError(refusal)
        for _attempt in range(self.retries):
            cmd = self.bus.command(kind, **fields)
            verdicts: dict[str, StatusEvent] = {}
            deadline = self._clock() + self.ack_timeout_s
            while self._clock() < deadline:
                verdicts.update((e.source, e) for e in self.poll() if _answers(e, cmd))
                if all(a in verdicts for a in expected):
                    break
                if self._on_wait is not None:
                    self._on_wait(f"sent {kind}, waiting for acknowledgement")
                time.sleep(self._poll_s)
            # A rejection is not sent again; it is said once every agent has answered (or the
            # attempt is over): those that accepted took it.
            if any(e.kind == "command_rejected" for e in verdicts.values()):
                raise CommandError(_rejection(kind, cmd, verdicts, expected))
            if all(a in verdicts for a in expected):
                return cmd, verdicts
        silent = [a for a in expected if a not in verdicts]
        raise CommandError(
            f"no acknowledgement of {kind} from {named('agent', silent)} "
            f"after {self.retries} attempts of {self.ack_timeout_s} s"
        )

    def await_verdicts(
        self, cmd: LeaderCommand, agents: Iterable[str]
    ) -> dict[str, StatusEvent]:
        """The verdicts on `cmd` from `agents`, received so far or within `ack_timeout_s` (no
        resend: `cmd` went out, these agents came into view after it)."""
        wanted = set(agents)
        verdicts = {e.source: e for e in self.events if e.source in wanted and _answers(e, cmd)}
        deadline = self._clock() + self.ack_timeout_s
        while len(verdicts) < len(wanted) and self._clock() < deadline:
            time.sleep(self._poll_s)
            verdicts.update(
                (e.source, e) for e in self.poll() if e.source in wanted and _answers(e, cmd)
            )
        return verdicts

    def close(self) -> None:
        self._inbox.close()


def _rejection(kind: str, cmd: LeaderCommand, verdicts: dict[str, StatusEvent],
               expected: tuple[str, ...]) -> str:
    """Every rejection of `cmd`, with the agents that accepted it (the team is then split) and
    those that did not answer."""
    by_reason: dict[tuple[str, str], list[str]] = {}  # agents rejecting alike, said once
    for a, e in sorted(verdicts.items()):
        if e.kind == "command_rejected":
            by_reason.setdefault((e.reason, e.code), []).append(a)
    said = [f"agent '{who[0]}' rejected {kind} (seq {cmd.seq}): {reason} [{code}]"
            + (f", and so did {named('agent', [repr(a) for a in who[1:]])}" if who[1:] else "")
            for (reason, code), who in by_reason.items()]
    accepted = sorted(a for a, e in verdicts.items() if e.kind != "command_rejected")
    if accepted:
        said.append(f"{named('agent', accepted)} accepted it and "
                    f"{agree(len(accepted), 'flies', 'fly')} it: the team is split (send a "
                    "command every agent accepts, or land the team)")
    silent = [a for a in expected if a not in verdicts]
    if silent:
        said.append(f"no verdict from {named('agent', silent)}")
    return "; ".join(said)


def _answers(e: StatusEvent, cmd: LeaderCommand) -> bool:
    """Whether `e` is a verdict on `cmd`."""
    return e.command_sender == cmd.sender and e.command_seq == cmd.seq
