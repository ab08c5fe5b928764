"""Clock offsets between companions' logs from the mocap frames they received (arrays in, values
out: no log is read here).

Every companion of a team receives the same frames of one mocap server, each numbered by the
server; a frame's receive time on each companion's log timeline is one event seen on both clocks.
The difference of those receive times over the frames two logs share is their clocks' offset plus
the difference of the two receive paths' delays (on one switch, tens of µs). The estimate is the
median of the differences, which a minority of frames received late (a loop that stalled, then
read a frame waiting since) does not move; its uncertainty is their interquartile range (which
also holds the clocks' drift over the flight: one constant offset is estimated, not a rate).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

MIN_SHARED_FRAMES = 20
"""Fewer frames in common give no offset: another mocap server's numbers, logs that hardly
overlap (at 100 Hz and more, a flight's logs share thousands)."""


@dataclasses.dataclass(frozen=True)
class Receptions:
    """The mocap frames one log received: frame numbers and their receive times (µs on the
    log's timeline), one pair per record that names a frame, in any order and repeating."""

    frame_numbers: np.ndarray
    receive_us: np.ndarray


@dataclasses.dataclass(frozen=True)
class ClockOffset:
    """A log's clock against the reference log's."""

    offset_us: float
    """Its clock minus the reference's: its times less this are on the reference's timeline."""
    shared_frames: int
    spread_us: float
    """Interquartile range of the receive-time differences the offset is the median of."""


@dataclasses.dataclass(frozen=True)
class NoOffset:
    """Why a log's clock could not be put against the reference's."""

    reason: str
    shared_frames: int


def first_receptions(receptions: Receptions) -> tuple[np.ndarray, np.ndarray]:
    """Each frame number once, sorted, with its earliest receive time: a frame a log names over
    several ticks was received once; after a server's numbering restarted, the earlier frame of
    a number is kept (by every log that saw both, so they still pair)."""
    numbers = np.asarray(receptions.frame_numbers, dtype=np.int64)
    times = np.asarray(receptions.receive_us, dtype=float)
    order = np.argsort(times, kind="stable")
    unique, first = np.unique(numbers[order], return_index=True)
    return unique, times[order][first]


def clock_offset(reference: Receptions, other: Receptions) -> ClockOffset | NoOffset:
    """`other`'s clock against `reference`'s, from the frames both received; `NoOffset` when
    they share fewer than `MIN_SHARED_FRAMES`."""
    ref_numbers, ref_us = first_receptions(reference)
    numbers, us = first_receptions(other)
    shared, in_ref, in_other = np.intersect1d(ref_numbers, numbers, assume_unique=True,
                                              return_indices=True)
    n = len(shared)
    if n == 0:
        return NoOffset("no mocap frame in common", 0)
    if n < MIN_SHARED_FRAMES:
        return NoOffset(f"only {n} mocap frames in common (at least {MIN_SHARED_FRAMES} needed)",
                        n)
    differences = us[in_other] - ref_us[in_ref]
    q25, median, q75 = np.percentile(differences, (25.0, 50.0, 75.0))
    return ClockOffset(float(median), n, float(q75 - q25))


def clock_offsets(logs: Sequence[Receptions]) -> list[ClockOffset | NoOffset]:
    """The clock of each log after the first against the first's (one result per log after it)."""
    if len(logs) < 2:
        raise ValueError("two logs at least: the first is the reference")
    return [clock_offset(logs[0], other) for other in logs[1:]]
