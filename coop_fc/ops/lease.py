"""The operator's lease on its team: one operator at a time moves the team.

While an operator tool runs (a `coop-fc leader` verb, a mission runner), it holds a liveliness
token naming it and its place in the team's order (`keys.operator_lease`), and renews the lease
on that key every fifth of the bus's `lease_timeout_s`. The companions take a goto, spacing or
altitude only from the holder of the team's current lease, the first in that order of the
leases that count (`command_check.current_lease`; `bus.lease_book`: token up, renewed within the
timeout), and hold, land and abort from anyone. The order is the one in which the operators
joined, as the team saw it, whatever their computers' clocks: a newcomer first listens for the
leases already up (`LEASE_SETTLE_S`), and only then declares its token, placed one past the
latest of them when its own clock would place it earlier (`place_after`), so that it ranks after
every lease up; then it waits a renewal period more, for every companion to have heard its token
and for any operator's that came at the same moment to come into view (two such are ordered by
their places, a tie going to the lower sender, alike for every companion). An operator started
while another holds the lease waits in line: it holds the lease once every operator ahead of it
has exited or stopped renewing, a margin after the companions have seen that. One that runs on
(the interactive prompt) says so at its start (`notice`) and sends no goto, spacing or altitude
the companions would refuse (`refusal`); one that exits at once, and so never comes to hold the
lease, says what it did not do, who holds the lease and what to do instead: a one-shot command
(`one_shot_refusal`), a mission runner refused at its start (`not_run`). An operator whose own
renewals came too far apart (its process stopped, its computer suspended) has lost its lease
(`lost`): it gives its token up, says so, and sends no goto, spacing or altitude again. One
whose token the bus would not declare (a zenoh error, its session closed) holds no lease either,
and says so alike, naming the error.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterable

import zenoh

from coop_fc.bus.command_check import REFERENCE_KINDS, Lease, current_lease
from coop_fc.bus.lease_book import lease_held_s, lease_period_s
from coop_fc.bus.team_bus import TeamBus

# A session finds its peers, and their tokens, over a few hundred milliseconds: an operator
# declares its own token once it has listened this long for the leases already up (as long as
# the agents' settling, `leader.AGENTS_SETTLE_S`), and says who holds the lease a renewal period
# after that.
LEASE_SETTLE_S = 1.0


def place_after(own_ns: int, leases: Iterable[Lease]) -> int:
    """A newcomer's place in the team's order (its lease's `taken_ns`): its own clock's UNIX
    time (ns), or one past the latest of the `leases` it heard up when that is later, so that
    it ranks after every one of them whatever the operators' clocks (a Lamport clock)."""
    return max([own_ns, *(lease.taken_ns + 1 for lease in leases)])


def since_boot() -> float:
    """Seconds on a clock that counts a computer's suspension too (Linux's CLOCK_BOOTTIME;
    elsewhere the monotonic clock): a holder suspended for longer than its lease lasts finds
    out on resuming."""
    return time.monotonic() if _BOOT_CLOCK is None else time.clock_gettime(_BOOT_CLOCK)


_BOOT_CLOCK: int | None = getattr(time, "CLOCK_BOOTTIME", None)


class OperatorLease:
    """This operator's lease token on `bus`'s team, declared and renewed by a thread of its own
    from construction to `close` (also a context manager) or its loss, and the team's leases as
    it sees them: the others' a renewal period after the companions would (`LeaseBook`'s
    `lag_s`). The token is declared once the operator has listened `settle_s` for the leases
    already up, placed after them (`place_after`, from `wall_clock_ns`: the UNIX time, ns);
    who holds the lease is judged a renewal period after that (`settle`), on `clock`."""

    def __init__(self, bus: TeamBus, *, settle_s: float = LEASE_SETTLE_S,
                 clock: Callable[[], float] = time.monotonic,
                 wall_clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.bus = bus
        period_s = lease_period_s(bus.lease_timeout_s)
        self._watch = bus.lease_watch(lag_s=period_s)
        # this operator's lease, once its token is declared (None before: see `settle`)
        self.own: Lease | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._clock = clock
        self._wall_clock_ns = wall_clock_ns
        self._settled_s = 0.0  # on `clock`, set at the token's declaring
        self._declared = threading.Event()
        # why this operator holds no lease, once it lost it or its token could not be declared
        self._lost: str | None = None
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._renewed_s = 0.0  # the last renewal's start (`since_boot`), from the declaring on
        self._renewer = threading.Thread(target=self._run, args=(settle_s, period_s),
                                         daemon=True, name="operator-lease")
        self._renewer.start()

    def __enter__(self) -> OperatorLease:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._closed.set()
        self._renewer.join()
        with self._lock:
            if self._lost is None and self._token is not None:
                self._token.undeclare()
        self._watch.close()

    def _run(self, settle_s: float, period_s: float) -> None:
        """Listen `settle_s` for the leases already up, then declare this operator's token
        after them and renew it until `close` or its loss (`settle` waits no longer once this
        has ended, whether or not the token was declared). A token the bus would not declare
        is kept as a loss, with the error (`lost`), not raised on this thread."""
        try:
            if self._closed.wait(settle_s):
                return
            own = Lease(place_after(self._wall_clock_ns(), self._watch.leases()),
                        self.bus.sender)
            with self._lock:
                try:
                    self._token = self.bus.declare_lease(own.taken_ns)
                except Exception as e:  # a zenoh error, the session closed meanwhile
                    self._lost = (
                        f"this operator ({self.bus.sender!r}) could not declare its lease of "
                        f"team {self.bus.team!r} on the bus: {type(e).__name__}: {e}")
                    return
                self._renewed_s = since_boot()
                self.own = own
            if not self._put_renewal(own.taken_ns):
                return
            self._settled_s = self._clock() + period_s
        finally:
            self._declared.set()
        self._renew(own.taken_ns, period_s)

    def _renew(self, taken_ns: int, period_s: float) -> None:
        """Renew the lease every `period_s` until `close`, or until renewals come too far
        apart for every companion to have heard each within the lease timeout of the one
        before: a renewal is not sent then, and one sent late (the process stopped in the
        sending) gives the lease up at once, before a command could follow it."""
        while not self._closed.wait(period_s):
            previous_s = self._renewed_s
            if self._lapsed(since_boot(), previous_s):
                return
            self._renewed_s = since_boot()
            if not self._put_renewal(taken_ns) or self._lapsed(since_boot(), previous_s):
                return

    def _put_renewal(self, taken_ns: int) -> bool:
        """Put one renewal; a renewal the bus would not put (a zenoh error, the session closed)
        loses the lease at once, the token given up and the error kept (`lost`), rather than
        raised on this thread with the lease still counted as held (False then)."""
        try:
            self.bus.renew_lease(taken_ns)
        except Exception as e:  # the companions would take the lease as gone soon anyway
            with self._lock:
                self._lost = (
                    f"this operator ({self.bus.sender!r}) lost the lease of team "
                    f"{self.bus.team!r}: a renewal could not be put on the bus: "
                    f"{type(e).__name__}: {e}")
                if self._token is not None:
                    with contextlib.suppress(Exception):  # the same session: likely refused too
                        self._token.undeclare()
            return False
        return True

    def _lapsed(self, now_s: float, renewed_s: float | None = None) -> bool:
        """Whether the lease is lost at `now_s` (`since_boot`), the last renewal sent from
        `renewed_s` (the last one's start by default): lost once, for good, the token given up,
        and why kept in `lost`; never before the token is declared."""
        timeout_s = self.bus.lease_timeout_s
        with self._lock:
            gap_s = now_s - (self._renewed_s if renewed_s is None else renewed_s)
            if (self._lost is None and self._token is not None
                    and gap_s > lease_held_s(timeout_s)):
                self._lost = (
                    f"this operator ({self.bus.sender!r}) lost the lease of team "
                    f"{self.bus.team!r}: it was not renewed for {gap_s:.1f} s, and the companions "
                    f"take a lease not renewed within bus.lease_timeout_s ({timeout_s:g} s) as "
                    "gone (this operator's process was stopped, or its computer suspended)"
                )
                self._token.undeclare()
            return self._lost is not None

    def lost(self) -> str | None:
        """Why this operator lost its lease (judged now), or could not declare it; None while
        it holds on to it."""
        self._lapsed(since_boot())
        return self._lost

    def holder(self) -> Lease | None:
        """The team's current lease as this operator sees it, once settled (`settle` first):
        its own among them while it holds on to it, whether or not its watch has heard it yet;
        None when it has lost its own (or could not declare it) and no other counts."""
        self.settle()
        own = self.own
        # its own lease in the watch's view too, for a margin after it was lost
        counted = {lease for lease in self._watch.leases() if lease != own}
        if own is not None and not self.lost():
            counted.add(own)
        return current_lease(counted)

    def settled(self) -> bool:
        """Whether this operator's token is declared, after the leases already up, and the
        leases of the operators running, its own in every companion's view, have had the time
        to come into view."""
        return self._declared.is_set() and self._clock() >= self._settled_s

    def settle(self) -> None:
        """Wait until `settled` (returns at once once it is): `settle_s` and a renewal period
        after the construction."""
        self._declared.wait()
        left_s = self._settled_s - self._clock()
        if left_s > 0.0:
            time.sleep(left_s)

    def notice(self) -> str | None:
        """What to tell the operator of a tool that runs on (the interactive prompt) at its start
        when another holds the lease (after `settle`): who, and what this operator can still
        do; None when it holds it."""
        held = self._held_elsewhere()
        if held is None or self._lost is not None:
            return held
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
        if self._lost is not None:
            return f"{refused}: {held}"
        return (f"{refused}: {held}; start it again once that operator has exited (hold, land "
                "and abort are taken from any operator)")

    def _held_elsewhere(self) -> str | None:
        """Who holds the lease, when another operator does (after `settle`), and what the
        companions take from it alone, or that this operator lost its own; None when this
        operator holds it."""
        holder = self.holder()
        if self._lost is not None:
            return self.lost_line()
        if holder == self.own:
            return None
        assert holder is not None  # ours counts while not lost
        return (
            f"operator {holder.sender!r} holds the lease of team {self.bus.team!r}: the "
            "companions take goto, spacing and altitude from it alone, and refuse them from this "
            f"operator ({self.bus.sender!r}) [another_operator]"
        )

    def lost_line(self) -> str:
        """That this operator lost its lease, why, and what it still sends (once `lost`)."""
        return (f"{self._lost}; no goto, spacing or altitude is sent from here again (start the "
                "operator again to take a lease anew); hold, land and abort are still taken "
                "from here")

    def holder_line(self) -> str:
        """Who holds the team's lease now, for the operator's `status`: this operator, or
        another one (then what this one does not send until it holds the lease), or none since
        this one lost it."""
        holder = self.holder()
        team = self.bus.team
        if self._lost is not None:
            now = ("no operator holds it now" if holder is None
                   else f"operator {holder.sender!r} holds it now")
            return f"lease of team {team!r}: {now}; {self.lost_line()}"
        if holder == self.own:
            return (f"lease of team {team!r}: held by this operator ({self.bus.sender!r}): the "
                    "companions take its goto, spacing and altitude")
        assert holder is not None  # ours counts while not lost
        return (
            f"lease of team {team!r}: held by operator {holder.sender!r}, not this one "
            f"({self.bus.sender!r}): no goto, spacing or altitude is sent from here until every "
            "operator started before this one has exited; hold, land and abort are"
        )

    def refusal(self, kind: str) -> str | None:
        """Why a `kind` command is not sent (None: it may be): a goto, spacing or altitude
        while another operator holds the lease, or once this one has lost its own (or could
        not declare it)."""
        holder = self.holder()
        if kind not in REFERENCE_KINDS:
            return None
        if self._lost is not None:
            return f"{kind} not sent: {self.lost_line()}"
        if holder == self.own:
            return None
        assert holder is not None  # ours counts while not lost
        return (
            f"{kind} not sent: operator {holder.sender!r} holds the lease of team "
            f"{self.bus.team!r}, and the companions would refuse it [another_operator]"
        )

    def one_shot_refusal(self, kind: str) -> str | None:
        """Why a one-shot `kind` command is not sent (None: it may be), as `refusal` says, and
        what to do: the command's process exits at once, so it never holds the lease."""
        refusal = self.refusal(kind)
        if refusal is None or self._lost is not None:
            return refusal
        return (f"{refusal}; send it from that operator, or again once no other operator of the "
                "team is running (hold, land and abort are taken from any operator)")
