"""PX4's TIMESYNC clock offset on one link (`lib/timesync`): `sync_stamp` of external stamps.

PX4 requests TIMESYNC at 10 Hz on an onboard link; a reply (tc1 > 0: the peer's time, ts1: PX4's
time at the request, both ns) with a round trip under MAX_RTT_US is an offset sample. After
CONVERGENCE_SAMPLES of them `sync_stamp` converts a peer's stamp to PX4's boot clock; until then
it returns the receive time, so a peer that never answers is stamped at reception. Once
converged, a sample more than MAX_DEVIATION_US off the estimate is set aside, and more than
MAX_HIGH_DEVIATION of those in a row (a time jump on the peer) restart the filter. PX4 smooths
the samples with a double exponential filter whose gains fall from 0.05 to 0.003; the emulator
averages them exponentially at PX4's initial gain (the emulated clocks do not drift).
"""

from __future__ import annotations

CONVERGENCE_SAMPLES = 500
MAX_RTT_US = 10_000
MAX_DEVIATION_US = 100_000
MAX_HIGH_DEVIATION = 5
GAIN = 0.05


class Timesync:
    """Offset (own clock − peer's clock, µs) from the replies to one link's requests."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.offset_us = 0.0
        self.samples = 0
        self._high_deviation = 0

    @property
    def converged(self) -> bool:
        return self.samples >= CONVERGENCE_SAMPLES

    def reply(self, now_us: int, tc1_ns: int, ts1_ns: int) -> None:
        """A TIMESYNC reply received at `now_us` (own boot clock)."""
        rtt_us = now_us - ts1_ns // 1000
        if not 0 <= rtt_us < MAX_RTT_US:
            return
        offset_us = (ts1_ns // 1000 + now_us) / 2 - tc1_ns // 1000
        if self.converged and abs(offset_us - self.offset_us) > MAX_DEVIATION_US:
            self._high_deviation += 1
            if self._high_deviation > MAX_HIGH_DEVIATION:
                self.reset()
            return
        if self.samples == 0:
            self.offset_us = offset_us
        else:
            self.offset_us += GAIN * (offset_us - self.offset_us)
        self.samples += 1
        self._high_deviation = 0

    def sync_stamp_us(self, remote_us: int, now_us: int) -> float:
        """A peer's stamp in the own boot clock (µs); the receive time `now_us` until converged."""
        return remote_us + self.offset_us if self.converged else float(now_us)
