"""The operators' leases as a receiver hears them, judged on its own clock: a frozen holder's
lease lapses after the timeout (and not before), for good; an operator judges the others' a
margin later than the companions, so that it takes the lease only once every companion has let
the last holder's go."""

from __future__ import annotations

from coop_fc.bus.command_check import Lease, current_lease
from coop_fc.bus.lease_book import LeaseBook, lease_period_s

A = Lease(100, "first")
B = Lease(200, "second")
T = 2.5  # the team's lease timeout (s)


def renewed_every(book: LeaseBook, lease: Lease, start_s: float, end_s: float) -> None:
    t = start_s
    while t <= end_s:
        book.renewed(lease, t)
        t += lease_period_s(T)


def test_a_frozen_holders_lease_lapses_at_the_timeout_not_before_and_for_good() -> None:
    # a holder whose process stopped once kept its token, so the lease, for the bus's 10 s
    book = LeaseBook(T)
    book.token_up(A, 0.0)
    book.token_up(B, 0.0)
    assert book.live(0.1) == frozenset()  # counted from its first renewal on
    renewed_every(book, A, 0.0, 3.0)  # its last at 3.0 s, then it stops
    renewed_every(book, B, 0.0, 9.0)
    assert current_lease(book.live(3.0 + T)) == A  # not before the timeout
    assert current_lease(book.live(3.0 + T + 0.01)) == B
    book.renewed(A, 9.0)  # it resumes: too late, its lease stays lapsed
    assert book.live(9.1) == frozenset({B})
    book.token_gone(B, 9.2)
    assert book.live(9.2) == frozenset()


def test_renewals_that_come_within_the_timeout_keep_the_lease() -> None:
    book = LeaseBook(T)
    book.token_up(A, 0.0)
    for t in (0.0, T, 2 * T):  # the last renewal a whole timeout after the one before
        book.renewed(A, t)
    assert book.live(2 * T + 1.0) == frozenset({A})


def test_a_renewal_without_its_token_counts_for_nothing() -> None:
    book = LeaseBook(T)
    book.renewed(A, 0.0)  # before the token came into view: a renewal comes every period
    book.token_up(A, 0.1)
    assert book.live(0.1) == frozenset()
    book.token_gone(A, 0.2)
    book.renewed(A, 0.3)  # a late one, after the token went
    assert book.live(0.3) == frozenset()


def test_an_operator_judges_the_others_leases_a_margin_after_the_companions() -> None:
    # the companions hear a holder's last renewal within milliseconds of one another and let it
    # go then; an operator waiting in line must not take the lease in that moment, nor when
    # the holder's token goes, or its first goto is taken by some companions and not others
    margin_s = lease_period_s(T)
    companion = LeaseBook(T)
    operator = LeaseBook(T, lag_s=margin_s)
    for book in (companion, operator):
        book.token_up(A, 0.0)
        book.renewed(A, 1.0)
    assert companion.live(1.0 + T + 0.01) == frozenset()
    assert operator.live(1.0 + T + margin_s) == frozenset({A})
    assert operator.live(1.0 + T + margin_s + 0.01) == frozenset()
    for book in (companion, operator):
        book.token_up(B, 3.9)
        book.renewed(B, 4.0)
        book.token_gone(B, 5.0)  # its operator has exited
    assert companion.live(5.0) == frozenset()
    assert operator.live(5.0 + margin_s) == frozenset({B})
    assert operator.live(5.0 + margin_s + 0.01) == frozenset()


def test_an_operator_counts_a_token_already_up_whose_renewals_it_never_heard() -> None:
    # started while the holder is frozen: until the timeout, the companions may still count
    # the holder's lease from its last renewal, which this operator never heard
    operator = LeaseBook(T, lag_s=lease_period_s(T))
    operator.token_up(A, 10.0)
    assert operator.live(10.0 + T) == frozenset({A})
    assert operator.live(10.0 + T + lease_period_s(T) + 0.01) == frozenset()

