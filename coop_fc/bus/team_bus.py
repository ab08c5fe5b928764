"""The team's bus: typed publish and polled subscribe over one zenoh session.

Subscriptions are polled (`Inbox.drain()`) so that a control loop reads them on its own tick
without callbacks running in zenoh's threads. Commands are queued (FIFO, nothing dropped unless
the queue overflows); states keep only the newest samples (ring buffer). The operators' leases
are the exception (`LeaseWatch`): read only when a command arrives, they are kept up to date by
callbacks, as a queue read that seldom could fill and stall zenoh, and a ring could drop a
token's coming or going or a renewal.
"""

from __future__ import annotations

import os
import threading
import time
import uuid
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import zenoh

from coop_fc.bus import keys
from coop_fc.bus.command_check import Lease
from coop_fc.bus.lease_book import LeaseBook
from coop_fc.bus.schema import (
    AgentState,
    LeaderCommand,
    Payload,
    SchemaError,
    StatusEvent,
    decode,
    encode,
)
from coop_fc.bus.session import BusSettings


class Inbox:
    """Samples received on one subscription, read by polling."""

    def __init__(self, subscriber: zenoh.Subscriber[Any]) -> None:
        self._subscriber = subscriber
        self.undecodable = 0  # payloads skipped by `drain` because they did not decode
        # Called by `drain` with (key, error) for each payload it skips: only when one comes.
        self.on_undecodable: Callable[[str, SchemaError], None] | None = None

    def drain_raw(self) -> list[tuple[str, bytes]]:
        """Every (key, payload bytes) received since the last drain, oldest first."""
        out = []
        while (sample := self._subscriber.try_recv()) is not None:
            out.append((str(sample.key_expr), sample.payload.to_bytes()))
        return out

    def drain(self) -> list[Payload]:
        """Every decodable payload received since the last drain (others are counted in
        `undecodable` and handed to `on_undecodable`; a companion checking commands uses
        `drain_raw` to report them)."""
        out = []
        for key, raw in self.drain_raw():
            try:
                out.append(decode(raw))
            except SchemaError as e:
                self.undecodable += 1
                if self.on_undecodable is not None:
                    self.on_undecodable(key, e)
        return out

    def close(self) -> None:
        self._subscriber.undeclare()


class AliveWatch:
    """The team's liveliness tokens as they come and go (the ones already up included), read
    by polling: `poll()` gives the agents alive now, `seen` every agent seen alive so far. A
    token goes when its agent's session closes or dies, so an agent in `seen` but no longer
    alive has left the bus."""

    def __init__(self, subscriber: zenoh.Subscriber[Any]) -> None:
        self._subscriber = subscriber
        self.alive: set[str] = set()
        self.seen: set[str] = set()

    def poll(self) -> set[str]:
        """The agents whose token is up, as of the samples received so far."""
        while (sample := self._subscriber.try_recv()) is not None:
            agent = keys.agent_id_of(str(sample.key_expr))
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(agent)
                self.seen.add(agent)
            else:
                self.alive.discard(agent)
        return self.alive

    def gone(self, agent: str) -> bool:
        """Whether `agent` was seen alive and its token has gone since (as of the last poll)."""
        return agent in self.seen and agent not in self.alive

    def close(self) -> None:
        self._subscriber.undeclare()


class LeaseWatch:
    """The operators' leases of a team as this session hears them (the tokens already up
    included): their liveliness tokens coming and going and their renewals, kept by zenoh's
    callbacks under a lock in a `LeaseBook`, judged on `clock` at each receipt. `leases()` is
    what counts now, at the cost of a copy. A token goes when its operator's session closes or
    dies; a lease whose renewals stop (a frozen operator) lapses after `timeout_s`."""

    def __init__(self, session: zenoh.Session, team: str, timeout_s: float, *,
                 lag_s: float = 0.0, clock: Callable[[], float] = time.monotonic) -> None:
        self._lock = threading.Lock()
        self._book = LeaseBook(timeout_s, lag_s)
        self._clock = clock
        key = keys.all_operator_leases(team)
        self._tokens = session.liveliness().declare_subscriber(key, self._on_token,
                                                               history=True)
        self._renewals = session.declare_subscriber(key, self._on_renewal)

    def _on_token(self, sample: zenoh.Sample) -> None:
        """Runs in a zenoh thread: one token up or gone (a key that names no lease is no
        operator's, and is left out)."""
        lease = _lease_of(sample)
        if lease is None:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._book.token_up(lease, self._clock())
            else:
                self._book.token_gone(lease, self._clock())

    def _on_renewal(self, sample: zenoh.Sample) -> None:
        """Runs in a zenoh thread: one renewal."""
        lease = _lease_of(sample)
        if lease is not None:
            with self._lock:
                self._book.renewed(lease, self._clock())

    def leases(self) -> frozenset[Lease]:
        """The leases that count now, as of the samples received so far."""
        with self._lock:
            return self._book.live(self._clock())

    def close(self) -> None:
        self._renewals.undeclare()
        self._tokens.undeclare()


def _lease_of(sample: zenoh.Sample) -> Lease | None:
    try:
        sender, taken_ns = keys.operator_lease_of(str(sample.key_expr))
    except ValueError:
        return None
    return Lease(taken_ns, sender)


class TeamBus:
    """Publish and subscribe the payloads of one team (`coop/<team>/...`) on a session.

    `sender` names this process in the commands it sends (sequence numbers are per sender);
    by default it is unique per process. `lease_timeout_s` is the team's operator lease timeout
    (the bus settings' `lease_timeout_s`).
    """

    def __init__(self, session: zenoh.Session, team: str, sender: str | None = None, *,
                 lease_timeout_s: float = BusSettings.lease_timeout_s) -> None:
        keys.check_chunk("team", team)
        self.session = session
        self.team = team
        self.lease_timeout_s = lease_timeout_s
        self.sender = sender or f"{os.uname().nodename}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self._seq: defaultdict[str, int] = defaultdict(int)

    def next_seq(self, stream: str) -> int:
        """1, 2, 3, ... per named stream of this process."""
        self._seq[stream] += 1
        return self._seq[stream]

    # --- publishing -------------------------------------------------------------------------

    def command(self, kind: str, **fields: Any) -> LeaderCommand:
        """Build a leader command with the next seq and the current time, publish it, return it."""
        cmd = LeaderCommand(kind=kind, seq=self.next_seq("cmd"), stamp_s=time.time(),  # type: ignore[arg-type]
                            sender=self.sender, **fields)
        self.publish_raw(keys.leader_command(self.team), encode(cmd))
        return cmd

    def publish_state(self, state: AgentState) -> None:
        self.publish_raw(keys.agent_state(self.team, state.agent_id), encode(state))

    def publish_status(self, event: StatusEvent) -> None:
        """Publish on the source agent's status key (`mission` events on the mission key)."""
        key = (keys.mission_status(self.team) if event.kind == "mission"
               else keys.agent_status(self.team, event.source))
        self.publish_raw(key, encode(event))

    def publish_raw(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    def declare_alive(self, agent_id: str) -> zenoh.LivelinessToken:
        """Hold the returned token while the agent runs; others see it in `alive_agents`."""
        return self.session.liveliness().declare_token(keys.alive(self.team, agent_id))

    def declare_lease(self, taken_ns: int) -> zenoh.LivelinessToken:
        """Hold the returned token while this operator runs: its lease on the team, at its
        place `taken_ns` in the team's order (`keys.operator_lease`), seen by every
        `lease_watch`."""
        return self.session.liveliness().declare_token(
            keys.operator_lease(self.team, self.sender, taken_ns))

    def renew_lease(self, taken_ns: int) -> None:
        """Renew this operator's lease at `taken_ns`: a lease not renewed within
        `lease_timeout_s` is gone (`bus.lease_book`)."""
        self.session.put(keys.operator_lease(self.team, self.sender, taken_ns), b"")

    # --- subscribing ------------------------------------------------------------------------

    def command_inbox(self, capacity: int = 256) -> Inbox:
        return self._inbox(keys.leader_command(self.team), zenoh.handlers.FifoChannel(capacity))

    def state_inbox(self, capacity: int = 64, *, remote_only: bool = False) -> Inbox:
        """Every agent's state; `remote_only` leaves out what this session publishes itself (an
        agent's own state, which it would otherwise receive and decode again)."""
        return self._inbox(
            keys.all_agent_states(self.team),
            zenoh.handlers.RingChannel(capacity),
            zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY,
        )

    def status_inbox(self, capacity: int = 256) -> Inbox:
        return self._inbox(keys.all_agent_status(self.team), zenoh.handlers.FifoChannel(capacity))

    def mission_inbox(self, capacity: int = 256) -> Inbox:
        return self._inbox(keys.mission_status(self.team), zenoh.handlers.FifoChannel(capacity))

    def alive_watch(self, capacity: int = 256) -> AliveWatch:
        """Follow the team's liveliness tokens from now (with the ones already up)."""
        return AliveWatch(self.session.liveliness().declare_subscriber(
            keys.all_alive(self.team), zenoh.handlers.FifoChannel(capacity), history=True))

    def lease_watch(self, lag_s: float = 0.0) -> LeaseWatch:
        """Follow the team's operator leases from now (with the tokens already up); `lag_s` as
        `LeaseBook`'s (an operator's view of the others)."""
        return LeaseWatch(self.session, self.team, self.lease_timeout_s, lag_s=lag_s)

    def alive_agents(self, timeout_s: float = 1.0) -> list[str]:
        """Ids of the agents whose liveliness token is visible now, sorted."""
        replies = self.session.liveliness().get(keys.all_alive(self.team), timeout=timeout_s)
        ids = {keys.agent_id_of(str(r.ok.key_expr)) for r in replies if r.ok is not None}
        return sorted(ids)

    def _inbox(self, key: str, handler: Any, origin: Any = zenoh.Locality.ANY) -> Inbox:
        return Inbox(self.session.declare_subscriber(key, handler, allowed_origin=origin))
