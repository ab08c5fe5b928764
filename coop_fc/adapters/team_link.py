"""The companion's side of the team bus: commands in, teammates' states and liveliness in, our
state and status out, all polled from the control loop (no callbacks into our state).

Teammate loss is seen through Zenoh liveliness: every companion holds a token while it runs; a
killed process's token disappears when its session dies, which arrives here as a DELETE sample.
A second companion for one vehicle must not speak for it: from its opening, the link holds a
claim on its agent id (a token of its own session, `keys.claim`), and a companion declares its
alive token (`announce`) only once it has seen no other session's claim (`others_claim`). Two
links opened together both see the other's claim and both refuse. The operators' lease tokens
are followed from the opening (`leases`), read only as a command is checked. A teammate's state
that does not decode (one of another coop-fc version: `unknown_version`) is skipped and counted;
the first of each sender is handed to the companion (`say_undecodable_states`), to be said.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import zenoh

from coop_fc.bus import keys
from coop_fc.bus.command_check import Lease
from coop_fc.bus.schema import AgentState, SchemaError, StatusEvent
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import AliveWatch, Inbox, LeaseWatch, TeamBus


class TeamLink:
    """Open with `with TeamLink(settings, agent_id) as team:`; poll once per tick."""

    def __init__(self, settings: BusSettings, agent_id: str) -> None:
        self.settings = settings
        self.agent_id = agent_id
        self._stack = contextlib.ExitStack()
        self.bus: TeamBus | None = None
        self._commands: Inbox | None = None
        self._states: Inbox | None = None
        self._alive: AliveWatch | None = None
        self._leases: LeaseWatch | None = None
        self._claims: Any = None
        self._own_claim = ""
        self._other_claims: set[str] = set()  # claim keys up, as read by `others_claim`
        self._opened_s = 0.0
        self._announced = False
        self._say_undecodable: Callable[[str, SchemaError], None] | None = None
        self._undecodable_from: set[str] = set()  # senders whose first bad state was handed on

    def __enter__(self) -> TeamLink:
        session = self._stack.enter_context(open_session(self.settings))
        team = self.settings.team
        self.bus = TeamBus(session, team, sender=self.agent_id,
                           lease_timeout_s=self.settings.lease_timeout_s)
        self._commands = self.bus.command_inbox()
        self._states = self.bus.state_inbox(remote_only=True)
        self._alive = self.bus.alive_watch()
        self._stack.callback(self._alive.close)
        self._leases = self.bus.lease_watch()
        self._stack.callback(self._leases.close)
        self._claim(session, team)
        self._opened_s = time.monotonic()
        return self

    def _claim(self, session: zenoh.Session, team: str) -> None:
        """Hold our session's claim on our agent id for the link's life, and listen for every
        session's claim on it (with history: the claims already held). Read once, by
        `others_claim`: a ring, so the claims of later starts never fill it and stall zenoh."""
        self._own_claim = keys.claim(team, self.agent_id, str(session.zid()))
        token = session.liveliness().declare_token(self._own_claim)
        self._stack.callback(token.undeclare)
        self._claims = session.liveliness().declare_subscriber(
            keys.claims(team, self.agent_id), zenoh.handlers.RingChannel(16), history=True
        )
        self._stack.callback(self._claims.undeclare)

    def others_claim(self, settle_s: float) -> bool:
        """Whether another session claims our agent id, as seen once `settle_s` have passed
        since the link opened (the time to hear the claims of peers opened before or with us;
        waits for the rest of it if needed): a claim withdrawn by then (a companion that has
        exited) is none. Before `announce`."""
        claims = self._other_claims
        while True:
            while (sample := self._claims.try_recv()) is not None:
                key = str(sample.key_expr)
                if sample.kind == zenoh.SampleKind.PUT:
                    claims.add(key)
                else:
                    claims.discard(key)
            left_s = self._opened_s + settle_s - time.monotonic()
            if left_s <= 0.0:
                return bool(claims - {self._own_claim})
            time.sleep(min(left_s, 0.02))

    def announce(self) -> None:
        """Declare our liveliness token: teammates see us alive from now until we close."""
        assert self.bus is not None
        if not self._announced:
            token = self.bus.declare_alive(self.agent_id)
            self._stack.callback(token.undeclare)
            self._announced = True

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def poll_commands(self) -> list[tuple[str, bytes]]:
        assert self._commands is not None
        return self._commands.drain_raw()

    def poll_states(self) -> list[AgentState]:
        assert self._states is not None
        states = self._states.drain()
        # Most ticks bring none: no comprehension's frame for an empty list.
        return [s for s in states if isinstance(s, AgentState)] if states else []

    def say_undecodable_states(self, say: Callable[[str, SchemaError], None]) -> None:
        """Have `say(sender, error)` called, as `poll_states` reads it, with the first agent state
        of each sender that does not decode; its later ones are only counted. The good path is
        untouched: the call comes from the decode's failure alone."""
        assert self._states is not None
        self._say_undecodable = say
        self._states.on_undecodable = self._undecodable_state

    def _undecodable_state(self, key: str, error: SchemaError) -> None:
        """One state skipped on `key` (`coop/<team>/agent/<sender>/state`): handed on if it is
        its sender's first."""
        sender = keys.agent_id_of(key)
        if sender not in self._undecodable_from and self._say_undecodable is not None:
            self._undecodable_from.add(sender)
            self._say_undecodable(sender, error)

    def poll_alive(self) -> set[str]:
        """Agent ids whose liveliness token is up, as of the samples received so far."""
        assert self._alive is not None
        return self._alive.poll()

    def leases(self) -> frozenset[Lease]:
        """The operators' leases that count: token up and renewed within the bus's
        `lease_timeout_s` (read as a command is checked)."""
        assert self._leases is not None
        return self._leases.leases()

    def publish_state(self, state: AgentState) -> None:
        assert self.bus is not None
        self.bus.publish_state(state)

    def publish_status(self, event: StatusEvent) -> None:
        assert self.bus is not None
        self.bus.publish_status(event)

    def next_seq(self, stream: str) -> int:
        assert self.bus is not None
        return self.bus.next_seq(stream)
