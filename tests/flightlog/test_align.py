"""Clock offsets between companions' logs from the mocap frames both received (`align`)."""

from __future__ import annotations

import numpy as np
import pytest

from coop_fc.flightlog.align import (
    MIN_SHARED_FRAMES,
    ClockOffset,
    NoOffset,
    Receptions,
    clock_offset,
    clock_offsets,
)

RATE_HZ = 120.0
JITTER_US = 300.0  # each companion's receive delay: 0.2 ms ± 0.3 ms, uniform


def received(rng: np.random.Generator, frames: np.ndarray, clock_offset_us: float,
             *, ticks_per_frame: int = 1) -> Receptions:
    """The frames as one companion logs them: received on a clock `clock_offset_us` ahead of
    true time, after a jittered delay; each named by `ticks_per_frame` tick records."""
    delay = 200.0 + rng.uniform(-JITTER_US, JITTER_US, len(frames))
    receive_us = frames * (1e6 / RATE_HZ) + delay + clock_offset_us
    return Receptions(np.repeat(frames, ticks_per_frame), np.repeat(receive_us, ticks_per_frame))


@pytest.mark.parametrize("offset_us", [-3200.0, 0.0, 41.5, 253_700.0, -12e6])
def test_an_offset_between_two_clocks_is_recovered_within_the_jitter(offset_us):
    rng = np.random.default_rng(7)
    frames = np.arange(50_000, 52_000)
    leader = received(rng, frames, 1.7e15)
    # the follower started later, logs each frame over two ticks (a 240 Hz loop)
    follower = received(rng, frames[300:], 1.7e15 + offset_us, ticks_per_frame=2)
    (est,) = clock_offsets([leader, follower])
    assert isinstance(est, ClockOffset)
    assert est.shared_frames == 1700
    assert est.offset_us == pytest.approx(offset_us, abs=0.1 * JITTER_US)
    # the difference of two uniform delays of ±a is triangular on ±2a: its interquartile range
    # is 2a(2 − √2), 0.35 ms
    assert est.spread_us == pytest.approx(2 * JITTER_US * (2 - np.sqrt(2)), rel=0.1)


def test_each_log_is_put_against_the_first():
    rng = np.random.default_rng(3)
    frames = np.arange(1000, 3000)
    logs = [received(rng, frames, 0.0), received(rng, frames, 5000.0),
            received(rng, frames, -800.0)]
    got = clock_offsets(logs)
    assert [round(o.offset_us, -2) for o in got if isinstance(o, ClockOffset)] == [5000.0, -800.0]


def test_frames_seen_late_after_a_stall_do_not_move_the_estimate():
    rng = np.random.default_rng(11)
    frames = np.arange(0, 1200)
    leader = received(rng, frames, 0.0)
    follower = received(rng, frames, 2500.0)
    (steady,) = clock_offsets([leader, follower])
    # the follower's loop stalled 80 ms five times: the frame it read next had waited that long
    late = follower.receive_us.copy()
    late[[100, 400, 401, 700, 1000]] += 80_000.0
    (stalled,) = clock_offsets([leader, Receptions(follower.frame_numbers, late)])
    assert isinstance(steady, ClockOffset) and isinstance(stalled, ClockOffset)
    assert stalled.offset_us == pytest.approx(steady.offset_us, abs=0.05 * JITTER_US)
    assert stalled.spread_us == pytest.approx(steady.spread_us, rel=0.05)
    # a mean would have moved by 5 × 80 ms / 1200 = 0.33 ms
    mean = float(np.mean(late - leader.receive_us))
    assert abs(mean - stalled.offset_us) > JITTER_US


def test_a_frame_named_again_after_the_numbering_restarted_pairs_its_first_reception():
    # a restarted server numbers from 0 again: each log keeps a number's first frame
    rng = np.random.default_rng(5)
    frames = np.arange(0, 500)
    a, b = received(rng, frames, 0.0), received(rng, frames, 1000.0)
    later = 3_600e6  # the second numbering, an hour on
    a2 = Receptions(np.concatenate([a.frame_numbers, frames]),
                    np.concatenate([a.receive_us, a.receive_us + later]))
    # in any order: the earliest reception of a number is its first frame
    b2 = Receptions(np.concatenate([frames, b.frame_numbers]),
                    np.concatenate([b.receive_us + later, b.receive_us]))
    est = clock_offset(a2, b2)
    assert isinstance(est, ClockOffset) and est.shared_frames == 500
    assert est.offset_us == pytest.approx(1000.0, abs=0.1 * JITTER_US)


def test_logs_with_no_frame_in_common_are_refused_with_the_reason():
    rng = np.random.default_rng(1)
    # another mocap server's numbers, or a log that ends before the other starts
    est = clock_offset(received(rng, np.arange(0, 1000), 0.0),
                       received(rng, np.arange(5000, 6000), 0.0))
    assert est == NoOffset("no mocap frame in common", 0)
    assert clock_offset(received(rng, np.arange(0, 1000), 0.0),
                        Receptions(np.array([], dtype=np.int64), np.array([]))) == est


def test_too_few_shared_frames_are_refused_with_the_reason():
    rng = np.random.default_rng(2)
    few = MIN_SHARED_FRAMES - 1
    est = clock_offset(received(rng, np.arange(0, 1000), 0.0),
                       received(rng, np.arange(1000 - few, 2000), 0.0))
    assert est == NoOffset(
        f"only {few} mocap frames in common (at least {MIN_SHARED_FRAMES} needed)", few)
    enough = clock_offset(received(rng, np.arange(0, 1000), 0.0),
                          received(rng, np.arange(1000 - MIN_SHARED_FRAMES, 2000), 0.0))
    assert isinstance(enough, ClockOffset) and enough.shared_frames == MIN_SHARED_FRAMES


def test_one_log_has_nothing_to_be_aligned_against():
    with pytest.raises(ValueError, match="two logs at least"):
        clock_offsets([Receptions(np.arange(3), np.arange(3.0))])
