"""Companion side of the command path: receive, check, report, hand over.

Every received command gets a verdict from `command_check`, published as a StatusEvent on the
agent's status key (accepted or rejected, with the reason); only accepted commands are handed
over, so nothing rejected can reach the control law. The companion and the test teams use this
one gate.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection
from typing import Protocol

from coop_fc.bus.command_check import (
    CommandLimits,
    GateState,
    Lease,
    Verdict,
    check_payload,
    verdict_event,
)
from coop_fc.bus.schema import LeaderCommand, StatusEvent
from coop_fc.core.vec import Vec3


class StatusPublisher(Protocol):
    """Where verdicts go: a `TeamBus` or the companion's `TeamLink`."""

    def next_seq(self, stream: str) -> int: ...

    def publish_status(self, event: StatusEvent) -> None: ...


class CommandGate:
    """Checks one agent's received commands and publishes a verdict for each.

    `receive` returns the (key, payload) pairs received since its last call (an inbox's
    `drain_raw`); `state` is what the gate starts from; `members`, the team's agent ids, are
    the agents an `altitude` may name (None: any); `phase`, read as each command is checked,
    the agent's phase (None: references taken in any); `absent`, read so too, the teammates
    not on the bus (None: none known); `leases`, read so too, the operators' lease tokens up
    (None: not known, references taken from any sender). Each is read only when a command
    arrives, never on a poll that brings none.
    """

    def __init__(self, receive: Callable[[], list[tuple[str, bytes]]],
                 publisher: StatusPublisher, agent_id: str, limits: CommandLimits, *,
                 leader_id: str, state: GateState | None = None,
                 objective_kind: str = "leader_follower",
                 members: Collection[str] | None = None,
                 phase: Callable[[], str] | None = None,
                 absent: Callable[[], Collection[str]] | None = None,
                 leases: Callable[[], Collection[Lease]] | None = None) -> None:
        self.agent_id = agent_id
        self._phase = phase
        self._absent = absent
        self._leases = leases
        self.members = None if members is None else frozenset(members)
        self.leader_id = leader_id
        self.objective_kind = objective_kind
        self.limits = limits
        self.state = GateState() if state is None else state
        self._receive = receive
        self._publisher = publisher

    def poll(self, *, current_enu_m: Vec3 | None, now_s: float | None = None,
             on_verdict: Callable[[Verdict], None] | None = None) -> list[LeaderCommand]:
        """Check every command received since the last poll; return the accepted ones in order.

        `current_enu_m` is where the leader agent is meant to be now (ENU, m: the companion
        passes the leader's reference while it flies one, else its mocap body), `now_s` the
        UNIX time (defaults to the wall clock, the clock the senders stamp with); `on_verdict`
        sees each verdict after its status event is published and the gate state updated.
        """
        accepted = []
        for _key, raw in self._receive():
            t = time.time() if now_s is None else now_s
            verdict = check_payload(raw, self.state, self.limits, now_s=t,
                                    current_enu_m=current_enu_m, leader_id=self.leader_id,
                                    objective_kind=self.objective_kind, members=self.members,
                                    phase=None if self._phase is None else self._phase(),
                                    absent_teammates=() if self._absent is None
                                    else self._absent(),
                                    leases=None if self._leases is None else self._leases())
            self.state = verdict.state
            self._publisher.publish_status(verdict_event(
                verdict, source=self.agent_id, seq=self._publisher.next_seq("status"),
                stamp_s=t))
            if on_verdict is not None:
                on_verdict(verdict)
            if verdict.accepted and verdict.command is not None:
                accepted.append(verdict.command)
        return accepted
