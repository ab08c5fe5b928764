"""Clock offset and drift between companions' logs from the mocap frames they received (arrays
in, values out: no log is read here).

Every companion of a team receives the same frames of one mocap server, each numbered by the
server; a frame's receive time on each companion's log timeline is one event seen on both clocks.
The difference of those receive times over the frames two logs share is their clocks' offset,
which drifts at the difference of their crystals' rates (tens of ppm between two computers: 30 ms
over a 10-minute flight at 50 ppm), plus the difference of the two receive paths' delays (on one
switch, tens of µs). A minority of frames is received late (a loop that stalled, then read a frame
waiting since), in either log: the differences have outliers that a least-squares line would
follow. So the line is fitted robustly: the median difference in each of `DRIFT_BINS` spans of
time, a Theil–Sen line through those medians (the median of their pairwise slopes), its level the
median of the differences less the slope; the uncertainty is the residuals' interquartile range.
Over less than `MIN_DRIFT_SPAN_S` the slope is not determined: the offset alone is estimated.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

MIN_SHARED_FRAMES = 20
"""Fewer frames in common give no offset: another mocap server's numbers, logs that hardly
overlap (at 100 Hz and more, a flight's logs share thousands)."""

MIN_DRIFT_SPAN_S = 10.0
"""Shared frames over less time give the offset only: a rate of tens of ppm is then a fraction of
a late frame's delay (at 50 ppm, 0.5 ms over 10 s)."""

MAX_DRIFT_PPM = 1000.0
"""Two computers' clocks differ in rate by tens of ppm (crystals of ±20 to ±100 ppm); a larger
slope is not a drift: frames numbered alike by two servers at different rates, a clock that
stepped while a log was written. Such a log is not aligned."""

DRIFT_BINS = 50
"""Spans of time the shared frames are split into for the robust line: one median each."""

MIN_BIN_FRAMES = 5
"""A span with fewer shared frames (a gap in the reception) gives no median to the line."""


@dataclasses.dataclass(frozen=True)
class Receptions:
    """The mocap frames one log received: frame numbers and their receive times (µs on the
    log's timeline), one pair per record that names a frame, in any order and repeating."""

    frame_numbers: np.ndarray
    receive_us: np.ndarray


@dataclasses.dataclass(frozen=True)
class ClockOffset:
    """A log's clock against the reference log's: at reference time t (µs), its clock reads
    t + offset_us + drift_ppm · 1e-6 · (t − at_us)."""

    offset_us: float
    """Its clock minus the reference's at `at_us`."""
    drift_ppm: float | None
    """How much faster its clock runs than the reference's, µs per s; None when the shared
    frames do not determine it (`no_drift` says why): the offset alone is then estimated."""
    no_drift: str
    """Why the drift is not estimated ("the shared frames span 4.0 s, under the 10 s a drift
    needs"); empty when it is."""
    at_us: float
    """The reference time the offset is of: the middle of the shared frames' receptions."""
    span_s: float
    """The reference time from the first shared frame to the last."""
    shared_frames: int
    spread_us: float
    """Interquartile range of the receive-time differences less the fitted offset and drift."""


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


def robust_slope(t_s: np.ndarray, differences_us: np.ndarray) -> float | None:
    """The slope (µs per s) of a line through `differences_us` against `t_s` that a minority of
    outliers does not move: a Theil–Sen line through the median of each of `DRIFT_BINS` equal
    spans of time holding `MIN_BIN_FRAMES` at least. None when fewer than two spans do."""
    edges = np.linspace(t_s.min(), t_s.max(), DRIFT_BINS + 1)
    bins = np.clip(np.searchsorted(edges, t_s, side="right") - 1, 0, DRIFT_BINS - 1)
    medians = [(float(np.median(t_s[b])), float(np.median(differences_us[b])))
               for i in range(DRIFT_BINS) if np.count_nonzero(b := bins == i) >= MIN_BIN_FRAMES]
    if len(medians) < 2:
        return None
    x, y = np.array(medians).T
    i, j = np.triu_indices(len(x), 1)
    return float(np.median((y[j] - y[i]) / (x[j] - x[i])))


def clock_offset(reference: Receptions, other: Receptions) -> ClockOffset | NoOffset:
    """`other`'s clock against `reference`'s, from the frames both received; `NoOffset` when
    they share fewer than `MIN_SHARED_FRAMES` or their drift is beyond `MAX_DRIFT_PPM`."""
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
    t_ref_us = ref_us[in_ref]
    differences = us[in_other] - t_ref_us
    at_us = 0.5 * (float(t_ref_us.min()) + float(t_ref_us.max()))
    t_s = (t_ref_us - at_us) * 1e-6
    span_s = float(t_s.max() - t_s.min())
    drift_ppm, no_drift = None, (f"the shared frames span {span_s:.1f} s, under the "
                                 f"{MIN_DRIFT_SPAN_S:.0f} s a drift needs")
    if span_s >= MIN_DRIFT_SPAN_S:
        drift_ppm = robust_slope(t_s, differences)
        no_drift = "" if drift_ppm is not None else (
            f"the shared frames are too sparse for a drift (fewer than {MIN_BIN_FRAMES} in all "
            f"but one of {DRIFT_BINS} equal spans of their {span_s:.1f} s)")
    if drift_ppm is not None and abs(drift_ppm) > MAX_DRIFT_PPM:
        return NoOffset(
            f"the receive times drift apart by {drift_ppm:+.1f} ppm over the {n} shared mocap "
            f"frames, beyond the {MAX_DRIFT_PPM:.0f} ppm two computers' clocks differ by: not "
            "the same frames (another server's, numbered alike), or a clock that stepped", n)
    residuals = differences - (drift_ppm or 0.0) * t_s
    q25, median, q75 = np.percentile(residuals, (25.0, 50.0, 75.0))
    return ClockOffset(float(median), drift_ppm, no_drift, at_us, span_s, n, float(q75 - q25))


def to_reference_us(clock: ClockOffset, t_us: np.ndarray) -> np.ndarray:
    """Stamps of a log (µs, integers) on the reference's timeline: less its clock's offset and
    drift there, rounded to the µs."""
    t = np.asarray(t_us, dtype=np.int64)
    rate = 1.0 + (clock.drift_ppm or 0.0) * 1e-6
    # the reference time of each stamp, from its own clock's reading (differences stay small)
    since_at_s = ((t - round(clock.at_us)) - clock.offset_us) * 1e-6 / rate
    correction = clock.offset_us + (clock.drift_ppm or 0.0) * since_at_s
    return t - np.rint(correction).astype(np.int64)


def clock_offsets(logs: Sequence[Receptions]) -> list[ClockOffset | NoOffset]:
    """The clock of each log after the first against the first's (one result per log after it)."""
    if len(logs) < 2:
        raise ValueError("two logs at least: the first is the reference")
    return [clock_offset(logs[0], other) for other in logs[1:]]
