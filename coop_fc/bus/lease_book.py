"""The operators' leases as one receiver hears them, judged on its own clock (no I/O: the
times come in with the tokens and renewals).

An operator holds its lease token while it runs and renews the lease every `lease_period_s`
(`ops.lease`). A receiver counts a lease while its token is up and its renewals keep coming: a
lease not renewed within the timeout, measured on the receiver's clock from the receipt of the
renewal before, has lapsed, and lapsed for good: a renewal that comes later (a holder that was
stopped and resumes) does not bring it back. A holder that resumes finds out itself, as its own
renewals come more than `lease_held_s` apart, and gives its token up.

The companions, which take or refuse the commands, count a lease from its first renewal and
drop it at its timeout or at its token's going. An operator judges the others' leases
`lease_period_s` later than the companions do (`lag_s`), and itself that much sooner
(`lease_held_s`): the companions hear a lease's last renewal within milliseconds of one another
and so judge it gone within milliseconds too, and no operator takes the lease, nor sends on it
as its holder, in that margin, so that every companion takes an operator's goto, spacing or
altitude, or every one refuses it.
"""

from __future__ import annotations

from dataclasses import dataclass

from coop_fc.bus.command_check import Lease

# Renewals in a lease timeout: the period of an operator's renewals, and the margin by which
# the operators' judgements stay clear of the companions'.
RENEWALS_PER_TIMEOUT = 5


def lease_period_s(timeout_s: float) -> float:
    """How often an operator renews its lease, and the margin of the judgements (s)."""
    return timeout_s / RENEWALS_PER_TIMEOUT


def lease_held_s(timeout_s: float) -> float:
    """How far apart an operator's own renewals may come while it holds on to its lease (s):
    a margin less than the companions allow between receipts."""
    return timeout_s - lease_period_s(timeout_s)


@dataclass
class _Heard:
    last_s: float | None  # last renewal heard (receiver's clock); None: none yet
    gone_s: float | None = None  # its token's going, in an operator's view
    lapsed: bool = False


class LeaseBook:
    """The leases one receiver counts. `timeout_s` is the team's lease timeout; `lag_s` (an
    operator's view of the others: `lease_period_s`) counts each lease that much longer, past
    its timeout and its token's going, and from its token's coming (a frozen holder, whose
    renewals an operator started meanwhile never hears, still counts until its timeout)."""

    def __init__(self, timeout_s: float, lag_s: float = 0.0) -> None:
        self.timeout_s = timeout_s + lag_s
        self.lag_s = lag_s
        self._heard: dict[Lease, _Heard] = {}

    def token_up(self, lease: Lease, now_s: float) -> None:
        self._heard.setdefault(lease, _Heard(now_s if self.lag_s > 0.0 else None))

    def token_gone(self, lease: Lease, now_s: float) -> None:
        heard = self._heard.get(lease)
        if heard is None:
            return
        if self.lag_s > 0.0:
            heard.gone_s = now_s
        else:
            del self._heard[lease]

    def renewed(self, lease: Lease, now_s: float) -> None:
        """A renewal of `lease` received at `now_s`: one with no token up (not yet heard, or
        gone) counts for nothing."""
        heard = self._heard.get(lease)
        if heard is None or heard.gone_s is not None:
            return
        if heard.last_s is not None and now_s - heard.last_s > self.timeout_s:
            heard.lapsed = True
        heard.last_s = now_s

    def live(self, now_s: float) -> frozenset[Lease]:
        """The leases counted at `now_s`: token up (or gone less than `lag_s` ago), renewed,
        and no renewal later than the timeout after the one before."""
        for lease, heard in list(self._heard.items()):
            if heard.gone_s is not None and now_s - heard.gone_s > self.lag_s:
                del self._heard[lease]
        return frozenset(
            lease for lease, heard in self._heard.items()
            if heard.last_s is not None and not heard.lapsed
            and now_s - heard.last_s <= self.timeout_s
        )
