"""Reference ramps and the mocap velocity filter."""

import math
import random

import pytest

from coop_fc.core.reference import RampLimits, ramp_toward
from coop_fc.core.velocity_filter import VelocityFilterParams, VelocityFilterState, update

RAMP = RampLimits(max_horizontal_speed_m_s=1.0, max_vertical_speed_m_s=0.5)


def test_ramp_moves_at_bounded_speed_and_arrives_exactly():
    ref, arrived = ramp_toward((0.0, 0.0, 0.0), (3.0, 4.0, 1.0), RAMP, 1.0)
    assert ref == pytest.approx((0.6, 0.8, 0.5)) and not arrived
    t = 0.0
    while not arrived:
        ref, arrived = ramp_toward(ref, (3.0, 4.0, 1.0), RAMP, 0.1)
        t += 0.1
    assert ref == (3.0, 4.0, 1.0)
    assert t == pytest.approx(4.0, abs=0.11)  # 5 m at 1 m/s, less the first second


def test_ramp_descends_and_rejects_negative_dt():
    ref, _ = ramp_toward((0.0, 0.0, 2.0), (0.0, 0.0, 0.0), RAMP, 0.2)
    assert ref == pytest.approx((0.0, 0.0, 1.9))
    assert ramp_toward(ref, (0.0, 0.0, 0.0), RAMP, 0.0) == (ref, False)
    with pytest.raises(ValueError, match="dt_s"):
        ramp_toward(ref, (0.0, 0.0, 0.0), RAMP, -0.1)


PARAMS = VelocityFilterParams(position_noise_m=0.001, accel_noise_m_s2=2.0, max_gap_s=0.25)


def run(samples):
    state = VelocityFilterState()
    for t, p in samples:
        state = update(state, t, p, PARAMS)
    return state


def test_filter_beats_raw_differences_on_noisy_constant_velocity():
    rng = random.Random(1)
    vel = (0.5, -0.3, 0.1)
    dt = 1.0 / 120.0
    samples = []
    for i in range(240):
        t = i * dt
        x, y, z = (vel[k] * t + rng.gauss(0.0, 0.001) for k in range(3))
        samples.append((t, (x, y, z)))
    state = VelocityFilterState()
    filt_err, raw_err = [], []
    for i, (t, p) in enumerate(samples):
        state = update(state, t, p, PARAMS)
        if i >= 120:
            filt_err.append(math.dist(state.velocity_enu_m_s, vel))
            prev = samples[i - 1][1]
            raw = tuple((p[k] - prev[k]) / dt for k in range(3))
            raw_err.append(math.dist(raw, vel))
    filt_rms = math.sqrt(sum(e * e for e in filt_err) / len(filt_err))
    raw_rms = math.sqrt(sum(e * e for e in raw_err) / len(raw_err))
    assert filt_rms < raw_rms / 5.0
    assert filt_rms < 0.05


def test_repeated_and_out_of_order_samples_are_ignored():
    samples = [(i * 0.01, (0.2 * i * 0.01, 0.0, 0.0)) for i in range(50)]
    state = run(samples)
    repeated = update(state, samples[-1][0], (5.0, 5.0, 5.0), PARAMS)
    older = update(repeated, 0.1, (5.0, 5.0, 5.0), PARAMS)
    assert older.position_enu_m == state.position_enu_m
    assert older.velocity_enu_m_s == state.velocity_enu_m_s
    assert older.ignored_samples == 2


def test_dropped_samples_keep_the_estimate_and_long_gaps_restart():
    samples = [(i * 0.01, (1.0 * i * 0.01, 0.0, 0.0)) for i in range(100) if i % 3 != 0]
    state = run(samples)
    assert state.velocity_enu_m_s[0] == pytest.approx(1.0, abs=1e-3)
    assert state.restarts == 1
    late = update(state, state.stamp_s + 1.0, (3.0, 0.0, 0.0), PARAMS)
    assert late.restarts == 2 and late.velocity_enu_m_s == (0.0, 0.0, 0.0)
    assert late.position_enu_m == (3.0, 0.0, 0.0)


def test_velocity_is_valid_from_the_second_sample_after_each_restart():
    first = update(VelocityFilterState(), 0.0, (0.0, 0.0, 0.0), PARAMS)
    assert not VelocityFilterState().velocity_valid and not first.velocity_valid
    second = update(first, 0.01, (0.01, 0.0, 0.0), PARAMS)
    assert second.velocity_valid
    assert update(second, 0.01, (9.0, 0.0, 0.0), PARAMS).velocity_valid  # ignored: kept
    after_gap = update(second, 0.5, (0.5, 0.0, 0.0), PARAMS)
    assert after_gap.restarts == 2 and not after_gap.velocity_valid
    again = update(after_gap, 0.51, (0.51, 0.0, 0.0), PARAMS)
    assert again.velocity_valid and again.velocity_enu_m_s[0] == pytest.approx(1.0, abs=0.05)


def test_bad_parameters_name_the_key():
    with pytest.raises(ValueError, match="max_vertical_speed_m_s: must be positive"):
        RampLimits(1.0, 0.0).validate()
    with pytest.raises(ValueError, match="max_gap_s: must be positive"):
        VelocityFilterParams(max_gap_s=math.inf).validate()


def test_a_jump_of_metres_in_one_frame_is_rejected_not_a_velocity():
    """A body mislabelled for one frame, 2 m away: without the gate, a 55 m/s velocity at 120 Hz."""
    dt = 1.0 / 120.0
    samples = [(i * dt, (0.5 * i * dt, 0.0, 1.0)) for i in range(240)]
    state = run(samples)
    t = samples[-1][0]
    jumped = update(state, t + dt, (2.5, 0.0, 1.0), PARAMS)
    assert jumped.rejected_samples == 1 and jumped.rejected_in_row == 1
    assert jumped.velocity_enu_m_s == state.velocity_enu_m_s
    assert jumped.position_enu_m == state.position_enu_m and jumped.stamp_s == state.stamp_s
    back = update(jumped, t + 2 * dt, (0.5 * (t + 2 * dt), 0.0, 1.0), PARAMS)
    assert back.rejected_in_row == 0 and back.velocity_valid
    assert back.velocity_enu_m_s == pytest.approx((0.5, 0.0, 0.0), abs=0.01)
    # A non-unit quaternion's cousin, an absurd position: rejected the same way.
    far = update(back, t + 3 * dt, (1e6, -1e6, 1e6), PARAMS)
    assert far.rejected_samples == 2 and far.velocity_enu_m_s == back.velocity_enu_m_s


def test_a_body_that_stays_where_it_jumped_restarts_the_filter_there():
    dt = 1.0 / 120.0
    state = run([(i * dt, (0.0, 0.0, 1.0)) for i in range(120)])
    t = state.stamp_s
    speeds = []
    for k in range(1, 8):
        state = update(state, t + k * dt, (2.0, 0.0, 1.0), PARAMS)
        speeds.append(abs(state.velocity_enu_m_s[0]))
    assert max(speeds) < 0.01  # never the jump's velocity
    assert state.rejected_samples == PARAMS.max_rejected_in_row
    assert state.restarts == 2 and state.position_enu_m[0] == pytest.approx(2.0)
    assert state.velocity_valid  # estimating again from the restart on


def test_the_gate_passes_a_hard_manoeuvre_and_a_restart_at_speed():
    """3 g of acceleration at 120 Hz, noise 1 mm, and the first samples after a restart of a body
    moving at 2 m/s are not rejected."""
    rng = random.Random(3)
    dt = 1.0 / 120.0
    state = VelocityFilterState()
    for i in range(360):
        t = i * dt
        x = 0.5 * 30.0 * t * t if i < 120 else 0.5 * 30.0 + 30.0 * (t - 1.0) - 15.0 * (t - 1.0) ** 2
        state = update(state, t, (x + rng.gauss(0.0, 0.001), 0.0, 1.0), PARAMS)
    assert state.rejected_samples == 0
    moving = VelocityFilterState()
    for i in range(10):
        moving = update(moving, i * dt, (2.0 * i * dt, 0.0, 1.0), PARAMS)
    assert moving.rejected_samples == 0
