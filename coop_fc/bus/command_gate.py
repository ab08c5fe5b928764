"""Companion side of the command path: receive, check, report, hand over.

Every received command gets a verdict from `command_check`, published as a StatusEvent on the
agent's status key (accepted or rejected, with the reason); only accepted commands are returned
to the caller, so nothing rejected can reach the control law.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from coop_fc.bus.command_check import (
    CommandLimits,
    GateState,
    Verdict,
    check_payload,
    verdict_event,
)
from coop_fc.bus.schema import LeaderCommand
from coop_fc.bus.team_bus import TeamBus
from coop_fc.core.vec import Vec3


class CommandGate:
    """Polls the team's command key for one agent and publishes a verdict for each command."""

    def __init__(self, bus: TeamBus, agent_id: str, limits: CommandLimits, *, leader_id: str,
                 on_verdict: Callable[[Verdict], None] | None = None) -> None:
        self.bus = bus
        self.agent_id = agent_id
        self.leader_id = leader_id
        self.limits = limits
        self.state = GateState()
        self._on_verdict = on_verdict
        self._inbox = bus.command_inbox()

    def poll(self, *, current_enu_m: Vec3 | None, now_s: float | None = None,
             ) -> list[LeaderCommand]:
        """Check every command received since the last poll; return the accepted ones in order.

        `current_enu_m` is the leader agent's position now (ENU, m), `now_s` the UNIX time
        (defaults to the wall clock, the clock the senders stamp with).
        """
        accepted = []
        for _key, raw in self._inbox.drain_raw():
            t = time.time() if now_s is None else now_s
            verdict = check_payload(raw, self.state, self.limits, now_s=t,
                                    current_enu_m=current_enu_m, leader_id=self.leader_id)
            self.state = verdict.state
            self.bus.publish_status(verdict_event(
                verdict, source=self.agent_id, seq=self.bus.next_seq("status"), stamp_s=t))
            if self._on_verdict is not None:
                self._on_verdict(verdict)
            if verdict.accepted and verdict.command is not None:
                accepted.append(verdict.command)
        return accepted

    def close(self) -> None:
        self._inbox.close()
