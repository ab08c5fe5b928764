"""The operator's lease on its team: one operator at a time moves the team.

While an operator tool runs (a `coop-fc leader` verb, a mission runner), it holds a liveliness
token naming it and the time it took it (`keys.operator_lease`). The companions take a goto,
spacing or altitude only from the holder of the team's current lease, the earliest of the tokens
up (`command_check.current_lease`), and hold, land and abort from anyone. An operator started
while another holds the lease waits in line: it holds the lease once every operator started
before it has exited. One that runs on (the interactive prompt) says so at its start
(`notice`) and sends no goto, spacing or altitude the companions would refuse (`refusal`); one
that exits at once, and so never comes to hold the lease, says what it did not do, who holds the
lease and what to do instead: a one-shot command (`one_shot_refusal`), a mission runner refused
at its start (`not_run`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from coop_fc.bus.command_check import REFERENCE_KINDS, Lease, current_lease
from coop_fc.bus.team_bus import TeamBus

# A session finds its peers, and their tokens, over a few hundred milliseconds: who holds the
# lease is said once this long has passed since the tool's session joined (as long as the
# agents' settling, `leader.AGENTS_SETTLE_S`).
LEASE_SETTLE_S = 1.0


class OperatorLease:
    """This operator's lease token on `bus`'s team, from construction to `close` (also a
    context manager), and the team's leases as it sees them."""

    def __init__(self, bus: TeamBus, *, settle_s: float = LEASE_SETTLE_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.bus = bus
        self._watch = bus.lease_watch()
        self.own = Lease(time.time_ns(), bus.sender)
        self._token = bus.declare_lease(self.own.taken_ns)
        self._clock = clock
        self._settled_s = clock() + settle_s

    def __enter__(self) -> OperatorLease:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._token.undeclare()
        self._watch.close()

    def holder(self) -> Lease:
        """The team's current lease as this operator sees it (its own among them: its token is
        up from the start, whether or not its watch has heard it yet)."""
        holder = current_lease(self._watch.leases() | {self.own})
        assert holder is not None  # there is our own
        return holder

    def settled(self) -> bool:
        """Whether the leases of the operators already running have had the time to come into
        view."""
        return self._clock() >= self._settled_s

    def settle(self) -> None:
        """Wait until the leases of the operators already running have had the time to come
        into view (returns at once once that time has passed)."""
        left_s = self._settled_s - self._clock()
        if left_s > 0.0:
            time.sleep(left_s)

    def notice(self) -> str | None:
        """What to tell the operator of a tool that runs on (the interactive prompt) at its start
        when another holds the lease (after `settle`): who, and what this operator can still
        do; None when it holds it."""
        held = self._held_elsewhere()
        if held is None:
            return None
        return (f"{held}; hold, land and abort are still taken from here. This operator holds "
                "the lease once every operator started before it has exited")

    def not_run(self, refused: str) -> str | None:
        """Why a tool that exits at once does nothing when another holds the lease (after
        `settle`): `refused` (what is not done, e.g. "mission 'M' not flown"), who holds the
        lease, and what to do; None when this operator holds it. It will not wait in line for
        the lease, so it is not told it will hold it."""
        held = self._held_elsewhere()
        if held is None:
            return None
        return (f"{refused}: {held}; start it again once that operator has exited (hold, land "
                "and abort are taken from any operator)")

    def _held_elsewhere(self) -> str | None:
        """Who holds the lease, when another operator does (after `settle`), and what the
        companions take from it alone; None when this operator holds it."""
        self.settle()
        holder = self.holder()
        if holder == self.own:
            return None
        return (
            f"operator {holder.sender!r} holds the lease of team {self.bus.team!r}: the "
            "companions take goto, spacing and altitude from it alone, and refuse them from this "
            f"operator ({self.own.sender!r}) [another_operator]"
        )

    def holder_line(self) -> str:
        """Who holds the team's lease now, for the operator's `status`: this operator, or
        another one (then what this one does not send until it holds the lease)."""
        holder = self.holder()
        team = self.bus.team
        if holder == self.own:
            return (f"lease of team {team!r}: held by this operator ({self.own.sender!r}): the "
                    "companions take its goto, spacing and altitude")
        return (
            f"lease of team {team!r}: held by operator {holder.sender!r}, not this one "
            f"({self.own.sender!r}): no goto, spacing or altitude is sent from here until every "
            "operator started before this one has exited; hold, land and abort are"
        )

    def refusal(self, kind: str) -> str | None:
        """Why a `kind` command is not sent (None: it may be): a goto, spacing or altitude
        while another operator holds the lease."""
        holder = self.holder()
        if kind not in REFERENCE_KINDS or holder == self.own:
            return None
        return (
            f"{kind} not sent: operator {holder.sender!r} holds the lease of team "
            f"{self.bus.team!r}, and the companions would refuse it [another_operator]"
        )

    def one_shot_refusal(self, kind: str) -> str | None:
        """Why a one-shot `kind` command is not sent (None: it may be), as `refusal` says, and
        what to do: the command's process exits at once, so it never holds the lease."""
        refusal = self.refusal(kind)
        if refusal is None:
            return None
        return (f"{refusal}; send it from that operator, or again once no other operator of the "
                "team is running (hold, land and abort are taken from any operator)")
