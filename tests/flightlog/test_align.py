"""Clock offsets and drifts between companions' logs from the mocap frames both received
(`align`)."""

from __future__ import annotations

import numpy as np
import pytest

from coop_fc.flightlog.align import (
    MAX_DRIFT_PPM,
    MIN_DRIFT_SPAN_S,
    MIN_SHARED_FRAMES,
    ClockOffset,
    NoOffset,
    Receptions,
    clock_offset,
    clock_offsets,
    to_reference_us,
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


def drifting(rng: np.random.Generator, frames: np.ndarray, clock_offset_us: float,
             drift_ppm: float) -> Receptions:
    """The frames as one companion logs them on a clock `clock_offset_us` ahead of true time at
    frame 0 and `drift_ppm` fast, each after a delay of 0.2 ms and more, one-sided: an
    exponential scatter of 0.15 ms, and one frame in twenty late by up to 30 ms (a late tick)."""
    true_us = frames * (1e6 / RATE_HZ)
    delay = 200.0 + rng.exponential(150.0, len(frames))
    late = rng.random(len(frames)) < 0.05
    delay[late] += rng.uniform(0.0, 30_000.0, np.count_nonzero(late))
    clock_us = true_us + clock_offset_us + drift_ppm * 1e-6 * true_us
    return Receptions(frames, clock_us + delay)


@pytest.mark.parametrize("drift_ppm", [-50.0, 0.0, 41.8, 900.0])
def test_an_offset_and_a_drift_are_recovered_through_late_receptions(drift_ppm):
    # ten minutes at 120 Hz, late frames in both logs: 41.8 ppm is 25 ms over the flight
    rng = np.random.default_rng(17)
    frames = np.arange(0, 72_000)
    leader = drifting(rng, frames, 1.7e15, 0.0)
    follower = drifting(rng, frames[500:], 1.7e15 + 3200.0, drift_ppm)
    est = clock_offset(leader, follower)
    assert isinstance(est, ClockOffset) and est.no_drift == ""
    assert est.drift_ppm == pytest.approx(drift_ppm, abs=0.2)
    # the offset at the middle of the shared frames (on the leader's clock, 1.7e15 ahead)
    middle_s = (est.at_us - 1.7e15) * 1e-6
    assert est.offset_us == pytest.approx(3200.0 + drift_ppm * middle_s, abs=5.0)
    assert est.span_s == pytest.approx((72_000 - 501) / RATE_HZ, abs=0.1)
    # the spread is what the line leaves: the delays' scatter, whatever the drift (the
    # differences themselves spread over drift × 10 min)
    assert est.spread_us < 400.0


def test_a_drift_beyond_two_clocks_crystals_is_refused_with_the_reason():
    # frames numbered alike by two servers whose rates differ by 0.15 %
    rng = np.random.default_rng(4)
    frames = np.arange(0, 6000)
    est = clock_offset(drifting(rng, frames, 0.0, 0.0), drifting(rng, frames, 0.0, 1500.0))
    assert isinstance(est, NoOffset) and est.shared_frames == 6000
    assert est.reason.startswith("the receive times drift apart by +1500."), est.reason
    assert est.reason.endswith(
        f"ppm over the 6000 shared mocap frames, beyond the {MAX_DRIFT_PPM:.0f} ppm two "
        "computers' clocks differ by: not the same frames (another server's, numbered alike), "
        "or a clock that stepped"), est.reason
    ok = clock_offset(drifting(rng, frames, 0.0, 0.0), drifting(rng, frames, 0.0, 950.0))
    assert isinstance(ok, ClockOffset) and ok.drift_ppm == pytest.approx(950.0, abs=5.0)


def test_a_short_overlap_gives_the_offset_alone_saying_why():
    rng = np.random.default_rng(8)
    short = np.arange(0, int(MIN_DRIFT_SPAN_S * RATE_HZ) - 12)  # 9.9 s
    est = clock_offset(drifting(rng, short, 0.0, 0.0), drifting(rng, short, 2500.0, 50.0))
    assert isinstance(est, ClockOffset) and est.drift_ppm is None
    assert est.no_drift == "the shared frames span 9.9 s, under the 10 s a drift needs"
    # the offset at the middle, where the drift has added 50 ppm × 5 s
    assert est.offset_us == pytest.approx(2500.0 + 50.0 * 4.95, abs=0.1 * JITTER_US)
    longer = np.arange(0, int(MIN_DRIFT_SPAN_S * RATE_HZ) + 1)
    est = clock_offset(drifting(rng, longer, 0.0, 0.0), drifting(rng, longer, 2500.0, 50.0))
    assert isinstance(est, ClockOffset) and est.drift_ppm is not None and est.no_drift == ""


def test_shared_frames_too_sparse_for_a_line_give_the_offset_alone():
    # 30 frames over a minute: no span of time holds enough for its median
    rng = np.random.default_rng(9)
    sparse = np.arange(0, 60 * int(RATE_HZ), 2 * int(RATE_HZ))
    est = clock_offset(drifting(rng, sparse, 0.0, 0.0), drifting(rng, sparse, 700.0, 0.0))
    assert isinstance(est, ClockOffset) and est.drift_ppm is None
    assert est.no_drift.startswith("the shared frames are too sparse for a drift"), est.no_drift


def test_a_clock_step_is_not_a_drift_and_shows_in_the_spread():
    # one clock stepped 5 ms forward a third into the flight: no line fits both levels
    rng = np.random.default_rng(12)
    frames = np.arange(0, 36_000)
    leader = drifting(rng, frames, 0.0, 0.0)
    follower = drifting(rng, frames, 1000.0, 0.0)
    steady = clock_offset(leader, follower)
    stepped_us = follower.receive_us.copy()
    stepped_us[12_000:] += 5000.0
    stepped = clock_offset(leader, Receptions(frames, stepped_us))
    assert isinstance(steady, ClockOffset) and isinstance(stepped, ClockOffset)
    assert steady.spread_us < 400.0 < 4000.0 < stepped.spread_us


def test_a_logs_stamps_go_back_on_the_reference_timeline():
    # without delays: each frame's receive time on the follower's clock is put back on the
    # leader's to the µs, at the ends of a ten-minute flight as in its middle
    frames = np.arange(0, 72_000)
    true_us = 1.7e15 + frames * (1e6 / RATE_HZ)
    follower_us = true_us + 3200.0 + 41.8e-6 * (true_us - true_us[0])
    est = clock_offset(Receptions(frames, true_us), Receptions(frames, follower_us))
    assert isinstance(est, ClockOffset) and est.drift_ppm == pytest.approx(41.8, abs=1e-3)
    stamps = np.rint(follower_us).astype(np.int64)
    back = to_reference_us(est, stamps)
    assert back.dtype == np.int64
    np.testing.assert_allclose(back - np.rint(true_us), 0.0, atol=1.0)
