"""A mocap body's jump across a break of its pose stream (pure)."""

from __future__ import annotations

import pytest

from coop_fc.core.pose_jump import PoseBreak, jump_beyond_enu_m, jump_enu_m, old_velocity_enu_m_s

RESTART = "at a mocap server restart"


def _break(first_new, *, last=(1.0, 2.0, 1.5), velocity=(0.0, 0.0, 0.0), gap_s=2.0, cause=RESTART):
    window_s = 0.2
    start = tuple(p - v * window_s for p, v in zip(last, velocity, strict=True))
    return PoseBreak("leader", start, 10.0 - window_s, last, 10.0, first_new, 10.0 + gap_s, cause)


def test_the_jump_is_the_new_pose_less_where_the_old_epochs_velocity_put_it():
    # Moving 0.2 m/s east, the body is 0.4 m on after a 2 s gap: there is no jump there.
    moving = _break((1.4, 2.0, 1.5), velocity=(0.2, 0.0, 0.0))
    assert old_velocity_enu_m_s(moving) == pytest.approx((0.2, 0.0, 0.0))
    assert jump_enu_m(moving) == pytest.approx((0.0, 0.0, 0.0))
    assert jump_beyond_enu_m(moving, 0.15) is None
    # Seen where it was, it jumped back by what it would have flown.
    assert jump_enu_m(_break((1.0, 2.0, 1.5), velocity=(0.2, 0.0, 0.0))) == pytest.approx(
        (-0.4, 0.0, 0.0))


def test_a_jump_is_one_beyond_the_threshold():
    brk = _break((1.0, 1.4, 1.5 - 1e-4))
    jump = jump_beyond_enu_m(brk, 0.15)
    assert jump is not None and jump == pytest.approx((0.0, -0.6, -1e-4))
    assert jump_beyond_enu_m(_break((1.0, 1.5, 1.5)), 0.5) is None  # at the threshold: none
    assert jump_beyond_enu_m(_break((1.1, 2.0, 1.5)), 0.15) is None  # a restart without a shift


def test_a_window_of_one_sample_has_no_velocity():
    brk = PoseBreak("leader", (1.0, 0.0, 1.0), 5.0, (1.0, 0.0, 1.0), 5.0, (1.0, 0.3, 1.0), 6.0,
                    RESTART)
    assert old_velocity_enu_m_s(brk) == (0.0, 0.0, 0.0)
    assert jump_enu_m(brk) == pytest.approx((0.0, 0.3, 0.0))
